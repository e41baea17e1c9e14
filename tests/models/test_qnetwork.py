"""QNetwork: shapes, dueling identity, rotation batching, one-pixel gradients, bf16, inputs, weights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from pushgrasp.models import qnetwork
from pushgrasp.models.qnetwork import QNetwork, QNetworkConfig, native_bf16, resolve_precision, select_q
from pushgrasp.models.trunks import DenseNetTrunk

H = W = 32


def _state(
    rng: np.random.Generator, b: int | None = None, h: int = H, w: int = W
) -> tuple[np.ndarray, np.ndarray]:
    """A colour/depth heightmap pair with a few boxes on a table."""
    shape = (h, w) if b is None else (b, h, w)
    color = np.full((*shape, 3), 40, dtype=np.uint8)
    depth = np.zeros(shape, dtype=np.float32)
    for _ in range(3):
        r, c = rng.integers(2, h - 10), rng.integers(2, w - 10)
        color[..., r : r + 8, c : c + 6, :] = rng.integers(0, 256, 3, dtype=np.uint8)
        depth[..., r : r + 8, c : c + 6] = rng.uniform(0.02, 0.06)
    color = (color.astype(np.int16) + rng.integers(-10, 10, color.shape)).clip(0, 255).astype(np.uint8)
    return color, depth


@pytest.fixture(scope="module")
def net() -> QNetwork:
    torch.manual_seed(0)
    return QNetwork(trunk="fast", rotations=4).eval()


def test_q_maps_shape_and_determinism(net: QNetwork) -> None:
    color, depth = _state(np.random.default_rng(0))
    q = net.q_maps(color, depth)
    assert q.shape == (2, 4, H, W) and q.dtype == np.float32
    assert np.isfinite(q).all() and q.std() > 0
    np.testing.assert_allclose(net.q_maps(color, depth, max_batch=3), q, rtol=1e-4, atol=1e-5)
    assert not net.training


def test_q_maps_restores_training_mode() -> None:
    torch.manual_seed(1)
    net = QNetwork(rotations=2).train()
    net.q_maps(*_state(np.random.default_rng(1)))
    assert net.training


def test_one_rotation_equals_batched(net: QNetwork) -> None:
    # Training forwards rotation k alone, decisions forward all R: in eval mode they must agree.
    color, depth = _state(np.random.default_rng(2))
    q_all = net.q_maps(color, depth)
    with torch.no_grad():
        for k in (1, 3):
            q_k = net(color[None], depth[None], [k])
            assert q_k.shape == (1, 2, 1, H, W)
            np.testing.assert_allclose(q_k[0, :, 0].numpy(), q_all[:, k], rtol=1e-4, atol=1e-4)


def test_forward_batch_layout(net: QNetwork) -> None:
    rng = np.random.default_rng(3)
    color, depth = _state(rng, b=2)
    with torch.no_grad():
        q = net(torch.from_numpy(color), torch.from_numpy(depth), [2, 0])
        assert q.shape == (2, 2, 2, H, W) and q.dtype == torch.float32
        single = net(color[1:], depth[1:], [0])
    torch.testing.assert_close(q[1:, :, 1:], single, rtol=1e-4, atol=1e-4)


def test_rotations_actually_differ(net: QNetwork) -> None:
    q = net.q_maps(*_state(np.random.default_rng(4)))
    assert np.abs(q[:, 0] - q[:, 1]).mean() > 1e-3


def test_dueling_identity(net: QNetwork) -> None:
    color, depth = _state(np.random.default_rng(5), b=2)
    with torch.no_grad():
        out = net.forward_parts(color, depth, [0, 1, 3])
    assert out.value is not None and out.value.shape == (2, 3)
    centred = out.q - out.value[:, None, :, None, None]
    # mean of Q − V over both primitives and all pixels of each rotation's map is 0
    mean = centred.mean(dim=(1, 3, 4))
    torch.testing.assert_close(mean, torch.zeros_like(mean), atol=1e-5, rtol=0)
    assert centred.abs().mean() > 1e-4  # and the maps are not trivially flat
    # Q − V is the advantage minus its per-rotation mean
    adv = out.advantage
    torch.testing.assert_close(centred, adv - adv.mean(dim=(1, 3, 4), keepdim=True), atol=1e-5, rtol=1e-5)


def test_dueling_off() -> None:
    torch.manual_seed(2)
    net = QNetwork(rotations=2, dueling=False).eval()
    assert net.value_head is None
    color, depth = _state(np.random.default_rng(6), b=1)
    with torch.no_grad():
        out = net.forward_parts(color, depth)
    assert out.value is None
    torch.testing.assert_close(out.q, out.advantage)
    assert out.q.mean(dim=(1, 3, 4)).abs().max() > 1e-4  # no centring without dueling


def test_attention_switch() -> None:
    with_cbam = QNetwork(rotations=2)
    without = QNetwork(rotations=2, attention=False)
    names = {type(m).__name__ for m in without.modules()}
    assert "CBAM" not in names and "CBAM" in {type(m).__name__ for m in with_cbam.modules()}
    assert without.q_maps(*_state(np.random.default_rng(7))).shape == (2, 2, H, W)


def test_gradient_only_from_executed_pixel() -> None:
    torch.manual_seed(3)
    net = QNetwork(rotations=4).train()
    color, depth = _state(np.random.default_rng(8), b=1)
    q = net(color, depth, [2])
    q.retain_grad()
    value = select_q(q, primitive=[1], row=[11], col=[19])
    assert value.shape == (1,)
    loss = torch.nn.functional.smooth_l1_loss(value, torch.ones(1))
    loss.backward()
    assert q.grad is not None
    mask = torch.zeros_like(q, dtype=torch.bool)
    mask[0, 1, 0, 11, 19] = True
    assert q.grad[mask].abs().item() > 0
    assert (q.grad[~mask] == 0).all()
    for module in (net.color_trunk.stem, net.depth_trunk.stem, net.grasp_head, net.value_head):
        assert module is not None
        grads = [p.grad for p in module.parameters()]
        assert all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0
    with pytest.raises(ValueError, match="one entry per batch element"):
        select_q(q, [0, 1], [1], [1])


def test_training_after_inference_mode() -> None:
    # Rotation grids are cached; one first built under inference mode must still work for a training step.
    torch.manual_seed(9)
    net = QNetwork(rotations=2)
    color, depth = _state(np.random.default_rng(15), b=1)
    with torch.inference_mode():
        net(color, depth, [1])
    net.train()
    net(color, depth, [1]).sum().backward()
    assert net.push_head.conv1.weight.grad is not None


@pytest.mark.parametrize("channels_last", [False, True])
def test_bf16_close_to_fp32(channels_last: bool) -> None:
    torch.manual_seed(4)
    ref = QNetwork(rotations=2).eval()
    fast = QNetwork(rotations=2, precision="bf16", channels_last=channels_last).eval()
    fast.load_state_dict(ref.state_dict())
    color, depth = _state(np.random.default_rng(9))
    q32 = ref.q_maps(color, depth)
    q16 = fast.q_maps(color, depth)
    assert q16.dtype == np.float32
    corr = np.corrcoef(q32.ravel(), q16.ravel())[0, 1]
    assert corr > 0.98
    assert np.abs(q16 - q32).max() < 0.1 * (q32.max() - q32.min())
    assert not np.array_equal(q16, q32)  # bf16 really ran


@pytest.mark.parametrize("native", [False, True])
def test_auto_precision_is_bf16_only_where_the_device_computes_it(monkeypatch, native: bool) -> None:
    monkeypatch.setattr(qnetwork, "_native_bf16", lambda device_type: native)
    assert resolve_precision("auto", "cpu") == ("bf16" if native else "fp32")
    assert resolve_precision("fp32", "cpu") == "fp32" and resolve_precision("bf16", "cpu") == "bf16"
    torch.manual_seed(4)
    ref = QNetwork(rotations=2, precision="bf16" if native else "fp32").eval()
    auto = QNetwork(rotations=2, precision="auto").eval()
    auto.load_state_dict(ref.state_dict())
    color, depth = _state(np.random.default_rng(9))
    np.testing.assert_array_equal(auto.q_maps(color, depth), ref.q_maps(color, depth))


def test_native_bf16_probe() -> None:
    # The private probes auto relies on: renamed ones would silently turn AMX machines to fp32.
    assert hasattr(torch.cpu, "_is_avx512_bf16_supported") and hasattr(torch.cpu, "_is_amx_tile_supported")
    assert native_bf16("meta") is False
    assert isinstance(native_bf16("cpu"), bool)
    with pytest.raises(ValueError, match="'fp16'"):
        resolve_precision("fp16", "cpu")
    with pytest.raises(ValueError, match="'fp16'"):
        QNetworkConfig(precision="fp16")


def test_densenet121_small_forward() -> None:
    torch.manual_seed(5)
    net = QNetwork(trunk="densenet121", rotations=2)
    assert net.push_head.conv0.in_channels == 2048 and net.push_head.conv0.out_channels == 64
    assert net.geometry(H, W).canvas == 64  # smallest multiple of 32 ≥ 32·√2
    q = net.q_maps(*_state(np.random.default_rng(10)))
    assert q.shape == (2, 2, H, W) and np.isfinite(q).all()


def test_canvas_and_zoom() -> None:
    torch.manual_seed(6)
    net = QNetwork(rotations=2, canvas=96, zoom=2)
    assert net.geometry(H, W).canvas == 96
    assert net.q_maps(*_state(np.random.default_rng(11))).shape == (2, 2, H, W)
    small = QNetwork(rotations=2, canvas=40)
    with pytest.raises(ValueError, match="too small"):
        small.q_maps(*_state(np.random.default_rng(12)))
    assert QNetwork(rotations=2).geometry(112, 112).canvas == 160  # CPU preset


def test_input_validation(net: QNetwork) -> None:
    color, depth = _state(np.random.default_rng(13), b=1)
    with pytest.raises(ValueError, match="uint8"):
        net(color.astype(np.float32), depth)
    with pytest.raises(ValueError, match="depth"):
        net(color, depth[:, :-1])
    with pytest.raises(ValueError, match="depth"):
        net(color, (depth * 1000).astype(np.int32))
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        net(color, depth, [4])
    with pytest.raises(ValueError, match=r"\[0, 4\)"):
        net(color, depth, [])
    with pytest.raises(ValueError, match="precision"):
        QNetwork(precision="fp16")
    with pytest.raises(ValueError, match="unknown trunk"):
        QNetwork(trunk="vgg")


def test_nan_depth_is_zero(net: QNetwork) -> None:
    color, depth = _state(np.random.default_rng(14))
    holes = depth.copy()
    holes[holes == 0] = np.nan
    np.testing.assert_allclose(net.q_maps(color, holes), net.q_maps(color, depth), rtol=1e-5, atol=1e-6)


def test_median_filter_takes_the_median_of_the_cells_depth_reached() -> None:
    """The lower middle of each window's valid cells (border cells repeated outwards), 0 where none is valid:
    checked cell by cell against numpy."""
    rng = np.random.default_rng(3)
    image = rng.random((2, 1, 9, 8)).astype(np.float32)
    valid = rng.random(image.shape) > 0.4
    valid[0, 0, :4, :4] = False  # a patch with no valid cell near its corner
    out = qnetwork.median_filter(torch.from_numpy(image), 3, torch.from_numpy(valid)).numpy()
    padded = np.pad(np.where(valid, image, np.nan), ((0, 0), (0, 0), (1, 1), (1, 1)), mode="edge")
    for b, i, j in np.ndindex(2, 9, 8):
        window = padded[b, 0, i : i + 3, j : j + 3].ravel()
        window = np.sort(window[~np.isnan(window)])
        assert out[b, 0, i, j] == (window[(len(window) - 1) // 2] if len(window) else 0.0)
    assert out[0, 0, 0, 0] == 0.0
    plain = qnetwork.median_filter(torch.from_numpy(image), 3).numpy()
    np.testing.assert_array_equal(plain[0, 0, 4, 4], np.median(image[0, 0, 3:6, 3:6]))
    tensor = torch.from_numpy(image)
    assert qnetwork.median_filter(tensor, 1) is tensor


def test_depth_median_removes_speckle_and_holes_the_blocks_survive() -> None:
    """With ``depth_median=3`` the network decides on the same input whether or not the depth carries
    single-cell noise spikes and holes (black, height 0) inside the blocks; with 1 it does not."""
    color, depth = _state(np.random.default_rng(21))
    spoilt, spoilt_color = depth.copy(), color.copy()
    for r, c in ((10, 10), (20, 5), (5, 25)):
        spoilt[r, c] = 0.0 if depth[r, c] > 0 else 0.03  # a hole in a block, or a spike on the table
        if depth[r, c] > 0:
            spoilt_color[r, c] = 0
    torch.manual_seed(5)
    filtered = QNetwork(trunk="fast", rotations=2, depth_median=3).eval()
    clean_in = filtered._inputs(color[None], depth[None])[1]
    spoilt_in = filtered._inputs(spoilt_color[None], spoilt[None])[1]
    # at each spoilt cell the filter restores what the clean map gives there
    for r, c in ((10, 10), (20, 5), (5, 25)):
        assert abs(float(spoilt_in[0, 0, r, c]) - float(clean_in[0, 0, r, c])) < 1e-6
    torch.manual_seed(5)
    raw = QNetwork(trunk="fast", rotations=2).eval()
    assert not torch.equal(
        raw._inputs(color[None], depth[None])[1], raw._inputs(spoilt_color[None], spoilt[None])[1]
    )
    with pytest.raises(ValueError, match="depth_median must be an odd integer"):
        QNetworkConfig(depth_median=2)


def test_config_round_trip() -> None:
    torch.manual_seed(7)
    net = QNetwork(rotations=2, trunk_kwargs={"widths": (16, 32, 32, 64), "blocks": (1, 1, 1)})
    clone = QNetwork.from_config(net.config)
    assert isinstance(clone.config, QNetworkConfig) and clone.config == net.config
    clone.load_state_dict(net.state_dict())  # same architecture, same keys


def test_imagenet_weights_into_both_trunks(tmp_path: Path) -> None:
    torch.manual_seed(8)
    donor = QNetwork(trunk="densenet121", rotations=1, attention=False, norm="batch")
    state = {f"features.{k}": v for k, v in donor.color_trunk.features.state_dict().items()}
    state["classifier.weight"] = torch.zeros(1000, 1024)
    path = tmp_path / "densenet121.pth"
    torch.save(state, path)
    with pytest.raises(ValueError, match="BatchNorm weights"):  # GroupNorm trunks cannot take them
        QNetwork(trunk="densenet121", rotations=1).load_imagenet_weights(str(path))
    net = QNetwork(trunk="densenet121", rotations=1, channels_last=True, norm="batch")
    reports = net.load_imagenet_weights(str(path))
    assert [r.loaded for r in reports] == [len(donor.color_trunk.features.state_dict())] * 2
    for trunk in (net.color_trunk, net.depth_trunk):
        assert isinstance(trunk, DenseNetTrunk)
        torch.testing.assert_close(trunk.features.conv0.weight, donor.color_trunk.features.conv0.weight)
    assert net.color_trunk.features.conv0.weight.is_contiguous(memory_format=torch.channels_last)


# ------------------------------------------------------------------------- inputs and trunk layouts


def test_depth_only_ignores_colour() -> None:
    torch.manual_seed(10)
    net = QNetwork(rotations=4, inputs="depth").eval()
    assert net.color_trunk is None and set(net.trunks) == {"depth_trunk"}
    assert not any(k.startswith("color_trunk") for k in net.state_dict())
    rgbd = QNetwork(rotations=4)
    assert net.push_head.conv0.in_channels * 2 == rgbd.push_head.conv0.in_channels
    color, depth = _state(np.random.default_rng(16))
    q = net.q_maps(color, depth)
    assert q.shape == (2, 4, H, W) and np.isfinite(q).all()
    other_color = np.random.default_rng(17).integers(0, 256, color.shape, dtype=np.uint8)
    np.testing.assert_array_equal(net.q_maps(other_color, depth), q)
    _, other_depth = _state(np.random.default_rng(18))
    assert np.abs(net.q_maps(color, other_depth) - q).max() > 1e-4  # depth still matters
    # ... whereas the RGB-D network does read the colour (so the check above can fail).
    assert np.abs(rgbd.eval().q_maps(other_color, depth) - rgbd.q_maps(color, depth)).max() > 1e-4
    with torch.no_grad():
        out = net(color[None], depth[None], [1, 3])
    assert out.shape == (1, 2, 2, H, W)
    np.testing.assert_allclose(out[0, :, 1].numpy(), q[:, 3], rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("inputs", ["rgbd", "depth"])
def test_separate_trunks_per_primitive(inputs: str) -> None:
    torch.manual_seed(11)
    net = QNetwork(rotations=2, inputs=inputs, separate_trunks=True, dueling=False).train()
    expected = {"depth_trunk", "grasp_depth_trunk"} | (
        {"color_trunk", "grasp_color_trunk"} if inputs == "rgbd" else set()
    )
    assert set(net.trunks) == expected
    color, depth = _state(np.random.default_rng(19), b=1)
    q = net(color, depth, [1])
    assert q.shape == (1, 2, 1, H, W)
    # A loss on a push pixel reaches the push trunks only, one on a grasp pixel the grasp trunks only.
    select_q(q, [0], [5], [6]).sum().backward()
    for name, trunk in net.trunks.items():
        grads = [p.grad for p in trunk.parameters() if p.grad is not None]
        assert (sum(g.abs().sum() for g in grads) > 0) == (not name.startswith("grasp")), name
    dueling = QNetwork(rotations=2, inputs=inputs, separate_trunks=True).eval()
    assert dueling.q_maps(color[0], depth[0]).shape == (2, 2, H, W)


def test_default_layout_unchanged() -> None:
    cfg = QNetworkConfig()
    assert (cfg.inputs, cfg.separate_trunks) == ("rgbd", False)
    net = QNetwork(rotations=2)
    assert set(net.trunks) == {"color_trunk", "depth_trunk"}
    assert net.grasp_color_trunk is None and net.grasp_depth_trunk is None
    prefixes = {k.split(".")[0] for k in net.state_dict()}
    assert prefixes == {"color_trunk", "depth_trunk", "push_head", "grasp_head", "value_head"}
    with pytest.raises(ValueError, match="inputs"):
        QNetworkConfig(inputs="rgb")
    with pytest.raises(ValueError, match="separate_trunks"):
        QNetworkConfig(separate_trunks=1)
    clone = QNetwork.from_config(QNetwork(rotations=2, inputs="depth", separate_trunks=True).config)
    assert (clone.config.inputs, clone.config.separate_trunks) == ("depth", True)


def test_group_norm_computes_one_function_in_train_and_eval_mode() -> None:
    # Acting (eval, all rotations of one state), targets (eval, a batch) and the loss (train, one or two
    # canvases) must see the same network: with GroupNorm and no dropout, modes and batches agree exactly.
    torch.manual_seed(3)
    net = QNetwork(trunk="fast", rotations=2, dropout=0.0)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())
    rng = np.random.default_rng(3)
    color, depth = _state(rng, b=2)
    with torch.no_grad():
        train_one = net.train()(color[:1], depth[:1], [1])
        eval_batch = net.eval()(color, depth)
    torch.testing.assert_close(train_one[0, :, 0], eval_batch[0, :, 1], rtol=1e-5, atol=1e-5)
    bn = QNetwork(trunk="fast", rotations=2, dropout=0.0, norm="batch")
    with torch.no_grad():
        differs = bn.train()(color[:1], depth[:1], [1])[0, :, 0] - bn.eval()(color, depth)[0, :, 1]
    assert float(differs.abs().max()) > 1e-3  # BatchNorm: batch statistics in train mode, running in eval
