"""``rotate="features"``: the trunks run once per state on the plain canvas, their output is rotated into the
action frames (``rotate_features``), and only the heads run per rotation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pushgrasp.models.feature_heads import FeatureHead
from pushgrasp.models.qnetwork import QNetwork, QNetworkConfig, select_q
from pushgrasp.models.rotation import CanvasGeometry, rotate_features, rotate_in, rotate_out

H = W = 32


def _state(rng: np.random.Generator, b: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """``b`` colour/depth heightmaps with a few boxes on a table."""
    color = np.full((b, H, W, 3), 40, dtype=np.uint8)
    depth = np.zeros((b, H, W), dtype=np.float32)
    for i in range(b):
        for _ in range(3):
            r, c = rng.integers(2, H - 10), rng.integers(2, W - 10)
            color[i, r : r + 8, c : c + 6] = rng.integers(0, 256, 3, dtype=np.uint8)
            depth[i, r : r + 8, c : c + 6] = rng.uniform(0.02, 0.06)
    return color, depth


@pytest.fixture(scope="module")
def net() -> QNetwork:
    torch.manual_seed(0)
    net = QNetwork(trunk="fast", rotations=8, rotate="features").eval()
    with torch.no_grad():  # a trained network's per-rotation biases are not zero
        for head in (net.push_head, net.grasp_head):
            head.rotation_bias.normal_(0.0, 1.0)
    return net


@pytest.mark.parametrize(("stride", "offset"), [(8, 0.0), (4, 1.5), (32, 14.0)])
def test_feature_rotation_moves_each_cell_where_the_input_rotation_would(stride, offset) -> None:
    # A map linear in the canvas coordinates of its cell centres (cell j centred on pixel stride·j + offset),
    # rotated into frame k, must hold at rotated-frame cell j' the value of the canvas pixel
    # p = c + Rot(θ)(q' − c) that the input rotation samples there (bilinear is exact on linear maps).
    geom = CanvasGeometry(96, 96, 160)
    f = geom.canvas // stride
    centres = stride * torch.arange(f, dtype=torch.float64) + offset
    a, b = 0.7, -0.4
    field = (a * centres[None, :] + b * centres[:, None]).float()[None, None]  # [1, 1, f, f]
    c = (geom.canvas - 1) / 2
    for k in (0, 3, 4, 11):
        theta = 2 * math.pi * k / 16
        out = rotate_features(field, [k], 16, geom, stride, offset)[0, 0].double()
        qr, qc = torch.meshgrid(centres - c, centres - c, indexing="ij")
        pc = c + math.cos(theta) * qc - math.sin(theta) * qr
        pr = c + math.sin(theta) * qc + math.cos(theta) * qr
        expected = a * pc + b * pr
        # where the source lies inside the map (border padding elsewhere)
        inside = ((pc - offset) / stride).abs().le(f - 1) & ((pr - offset) / stride).abs().le(f - 1)
        inside &= (pc >= offset) & (pr >= offset)
        assert inside.sum() > f * f // 3
        assert float((out - expected)[inside].abs().max()) < 1e-3, k


def test_rotating_the_plain_canvas_cells_equals_sampling_the_rotated_canvas() -> None:
    # What the input rotation puts on the canvas cells, the feature rotation of the plain canvas's cells must
    # put there too: the two modes share one convention (a linear heightmap, so bilinear is exact).
    geom = CanvasGeometry(112, 112, 160)
    idx = torch.arange(112, dtype=torch.float32)
    heightmap = (0.7 * idx[None, :] - 0.4 * idx[:, None] + 100.0)[None, None]
    plain = rotate_in(heightmap, [0], 16, geom)[:, :, ::8, ::8]  # cell j on canvas pixel 8j (offset 0)
    for k in (1, 4, 5, 10):
        direct = rotate_in(heightmap, [k], 16, geom)[:, :, ::8, ::8]
        rotated = rotate_features(plain, [k], 16, geom, 8, 0.0)
        inner = np.s_[..., 6:14, 6:14]  # cells whose sources lie on the heightmap in both
        assert float((direct - rotated)[inner].abs().max()) < 1e-3, k
        if k not in (0, 8):
            mirrored = rotate_features(plain, [(16 - k) % 16], 16, geom, 8, 0.0)  # the other way round
            assert float((direct - mirrored)[inner].abs().max()) > 1.0, k


def test_feature_rotation_batch_layout_and_round_trip() -> None:
    geom = CanvasGeometry(64, 64, 96)
    rng = np.random.default_rng(0)
    rows, cols = np.mgrid[0:12, 0:12] / 12
    smooth = np.sin(2 * np.pi * (0.6 * rows + 0.3 * cols)) + np.cos(2 * np.pi * 0.4 * cols)
    maps = torch.from_numpy(np.stack([smooth, smooth.T + rng.normal(0, 0.01, smooth.shape)])).float()
    maps = maps[:, None]  # [2, 1, 12, 12]
    both = rotate_features(maps, [1, 5], 8, geom, 8, 0.0)
    assert both.shape == (4, 1, 12, 12)
    torch.testing.assert_close(both[3:4], rotate_features(maps[1:2], [5], 8, geom, 8, 0.0))
    torch.testing.assert_close(both[0:1], rotate_features(maps[0:1], [1], 8, geom, 8, 0.0))
    # Into frame k and back out (rotate_out) lands where the unrotated map (frame 0) does, up to one more
    # bilinear resampling on the coarse grid; the wrong frame does not.
    plain = rotate_out(maps[:1], [0], 8, geom, 8, 0.0)
    inner = np.s_[..., 16:48, 16:48]
    for k in (1, 2, 5):
        back = rotate_out(rotate_features(maps[:1], [k], 8, geom, 8, 0.0), [k], 8, geom, 8, 0.0)
        assert float((back - plain)[inner].abs().mean()) < 0.05, k
    wrong = rotate_out(rotate_features(maps[:1], [1], 8, geom, 8, 0.0), [3], 8, geom, 8, 0.0)
    assert float((wrong - plain)[inner].abs().mean()) > 0.2


def test_the_trunks_run_once_per_state_whatever_the_rotations(net: QNetwork) -> None:
    batches: list[int] = []
    hooks = [
        t.register_forward_hook(lambda _m, args, _out: batches.append(args[0].shape[0]))
        for t in net.trunks.values()
    ]
    try:
        color, depth = _state(np.random.default_rng(1), b=2)
        with torch.no_grad():
            q = net(color, depth)
    finally:
        for h in hooks:
            h.remove()
    assert q.shape == (2, 2, 8, H, W)
    assert batches == [2, 2]  # colour and depth trunk, once each, on the 2 states (not 2 × 8 canvases)
    input_net = QNetwork(trunk="fast", rotations=8)
    seen: list[int] = []
    hook = input_net.depth_trunk.register_forward_hook(lambda _m, args, _out: seen.append(args[0].shape[0]))
    with torch.no_grad():
        input_net(color, depth)
    hook.remove()
    assert seen == [16]  # the paper's network: every rotation through the trunk


def test_one_rotation_equals_batched_and_rotations_differ(net: QNetwork) -> None:
    color, depth = _state(np.random.default_rng(2))
    q_all = net.q_maps(color[0], depth[0])
    assert q_all.shape == (2, 8, H, W) and np.isfinite(q_all).all()
    np.testing.assert_allclose(net.q_maps(color[0], depth[0], max_batch=3), q_all, rtol=1e-4, atol=1e-5)
    with torch.no_grad():
        for k in (1, 6):
            q_k = net(color, depth, [k])
            np.testing.assert_allclose(q_k[0, :, 0].numpy(), q_all[:, k], rtol=1e-4, atol=1e-4)
        two = net(np.repeat(color, 2, 0), np.repeat(depth, 2, 0), [6, 1])
    np.testing.assert_allclose(two[1, :, 0].numpy(), q_all[:, 6], rtol=1e-4, atol=1e-4)
    # Each frame's map is its own: not the same map un-rotated eight times.
    for k in (1, 2, 4):
        assert np.abs(q_all[:, 0] - q_all[:, k]).mean() > 1e-2 * np.abs(q_all).mean(), k


def test_a_zero_rotation_bias_still_sees_the_rotated_neighbourhood() -> None:
    # Fresh heads (bias 0): the 3×3 conv alone sees each frame's own layout, so frames still differ.
    torch.manual_seed(1)
    fresh = QNetwork(trunk="fast", rotations=4, rotate="features").eval()
    assert all(float(h.rotation_bias.detach().abs().max()) == 0 for h in (fresh.push_head, fresh.grasp_head))
    q = fresh.q_maps(*(x[0] for x in _state(np.random.default_rng(3))))
    assert np.abs(q[:, 0] - q[:, 1]).mean() > 1e-3


def test_one_state_value_and_the_dueling_identity(net: QNetwork) -> None:
    color, depth = _state(np.random.default_rng(4), b=2)
    with torch.no_grad():
        out = net.forward_parts(color, depth, [0, 3, 5])
    assert out.value is not None and out.value.shape == (2, 3)
    torch.testing.assert_close(out.value, out.value[:, :1].expand(-1, 3))  # V(s), not V per frame
    centred = out.q - out.value[:, None, :, None, None]
    mean = centred.mean(dim=(1, 3, 4))
    torch.testing.assert_close(mean, torch.zeros_like(mean), atol=1e-5, rtol=0)


def test_gradient_reaches_the_trunks_and_only_the_trained_rotations_bias() -> None:
    torch.manual_seed(3)
    net = QNetwork(trunk="fast", rotations=4, rotate="features").train()
    color, depth = _state(np.random.default_rng(5))
    q = net(color, depth, [2])
    loss = (select_q(q, primitive=[1], row=[11], col=[19]) - 1.0).pow(2).sum()
    loss.backward()
    for module in (net.color_trunk, net.depth_trunk, net.value_head):
        assert module is not None
        assert sum(float(p.grad.abs().sum()) for p in module.parameters() if p.grad is not None) > 0
    bias = net.grasp_head.rotation_bias.grad
    assert bias is not None
    rows_with_grad = [k for k in range(4) if float(bias[k].abs().sum()) > 0]
    assert rows_with_grad == [2]


def test_config_names_the_mode_and_old_files_mean_input() -> None:
    assert QNetworkConfig().rotate == "input"  # files written before the field: the paper's network
    with pytest.raises(ValueError, match=r"rotate must be one of \('input', 'features'\), got 'image'"):
        QNetworkConfig(rotate="image")
    net = QNetwork(rotations=2, rotate="features")
    assert isinstance(net.push_head, FeatureHead) and isinstance(net.grasp_head, FeatureHead)
    clone = QNetwork.from_config(net.config)
    clone.load_state_dict(net.state_dict())  # same modules, same names
    with pytest.raises(RuntimeError):
        QNetwork(rotations=2).load_state_dict(net.state_dict())  # another head: refused, not half-loaded


def test_bf16_and_channels_last_agree_with_fp32() -> None:
    torch.manual_seed(4)
    fp32 = QNetwork(rotations=4, rotate="features").eval()
    color, depth = (x[0] for x in _state(np.random.default_rng(6)))
    reference = fp32.q_maps(color, depth)
    for precision, channels_last in (("fp32", True), ("bf16", False)):
        other = QNetwork(rotations=4, rotate="features", precision=precision, channels_last=channels_last)
        other.load_state_dict(fp32.state_dict())
        q = other.eval().q_maps(color, depth)
        scale = float(np.abs(reference).max())
        tolerance = 1e-4 if precision == "fp32" else 5e-2
        assert float(np.abs(q - reference).max()) / scale < tolerance, (precision, channels_last)


def test_every_trunk_runs_with_rotated_features() -> None:
    for trunk in ("fast", "densenet121"):  # stride 8, offset 0 and stride 32, offset 14
        net = QNetwork(trunk=trunk, rotations=2, rotate="features").eval()
        color, depth = _state(np.random.default_rng(7))
        with torch.no_grad():
            q = net(color, depth)
        assert q.shape == (1, 2, 2, H, W) and torch.isfinite(q).all(), trunk


@pytest.mark.parametrize(("inputs", "separate"), [("depth", False), ("rgbd", True), ("depth", True)])
def test_every_trunk_layout_rotates_features(inputs, separate) -> None:
    net = QNetwork(rotations=4, rotate="features", inputs=inputs, separate_trunks=separate).eval()
    color, depth = _state(np.random.default_rng(8))
    q = net.q_maps(color[0], depth[0])
    assert q.shape == (2, 4, H, W) and np.isfinite(q).all()
    if inputs == "depth":  # colour is never read
        other = net.q_maps(np.zeros_like(color[0]), depth[0])
        np.testing.assert_array_equal(q, other)
