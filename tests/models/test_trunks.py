"""Trunk registry, shapes, parameter counts, torchvision key names, cell centres and weight loading."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from pushgrasp.models.attention import CBAM
from pushgrasp.models.trunks import (
    ATTENTION_AT,
    TRUNKS,
    DenseNetTrunk,
    FastTrunk,
    load_imagenet_weights,
    make_trunk,
)

# torchvision DenseNet(...).features parameter counts (model total minus the 1000-way classifier).
TORCHVISION_FEATURE_PARAMS = {"densenet121": 6_953_856, "densenet169": 12_484_480, "densenet201": 18_092_928}
CHANNELS = {"densenet121": 1024, "densenet169": 1664, "densenet201": 1920}
BLOCKS = {"densenet121": (6, 12, 24, 16), "densenet169": (6, 12, 32, 32), "densenet201": (6, 12, 48, 32)}


def _n_params(m: nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


def _torchvision_feature_keys(blocks: tuple[int, ...]) -> set[str]:
    """The state-dict keys of torchvision's ``DenseNet.features``, written out from its naming scheme."""
    bn = ("weight", "bias", "running_mean", "running_var", "num_batches_tracked")
    keys = {"conv0.weight"} | {f"norm0.{s}" for s in bn} | {f"norm5.{s}" for s in bn}
    for b, n in enumerate(blocks, start=1):
        for i in range(1, n + 1):
            p = f"denseblock{b}.denselayer{i}"
            keys |= {f"{p}.norm1.{s}" for s in bn} | {f"{p}.norm2.{s}" for s in bn}
            keys |= {f"{p}.conv1.weight", f"{p}.conv2.weight"}
        if b < len(blocks):
            keys |= {f"transition{b}.norm.{s}" for s in bn} | {f"transition{b}.conv.weight"}
    return keys


def test_registry_and_error() -> None:
    assert set(TRUNKS) == {"fast", "densenet121", "densenet169", "densenet201"}
    with pytest.raises(ValueError, match=r"unknown trunk 'resnet50'.*densenet121.*fast"):
        make_trunk("resnet50")


@pytest.mark.parametrize(("name", "size"), [("fast", 64), ("fast", 80), ("densenet121", 64)])
def test_forward_shapes(name: str, size: int) -> None:
    torch.manual_seed(0)
    trunk = make_trunk(name).eval()
    with torch.no_grad():
        out = trunk(torch.randn(2, 3, size, size))
    assert out.shape == (2, trunk.out_channels, size // trunk.stride, size // trunk.stride)
    assert trunk.stride in (16, 32)
    assert torch.isfinite(out).all()


@pytest.mark.parametrize("name", ["densenet121", "densenet169", "densenet201"])
def test_densenet_matches_torchvision(name: str) -> None:
    trunk = make_trunk(name, attention=False)
    assert isinstance(trunk, DenseNetTrunk)
    assert trunk.out_channels == CHANNELS[name]
    assert trunk.stride == 32
    assert _n_params(trunk) == TORCHVISION_FEATURE_PARAMS[name]
    assert set(trunk.features.state_dict()) == _torchvision_feature_keys(BLOCKS[name])
    with_attention = make_trunk(name)
    assert _n_params(with_attention.features) == TORCHVISION_FEATURE_PARAMS[name]
    assert len(with_attention.attention) == 4  # one CBAM per dense block
    assert _n_params(with_attention) > _n_params(trunk)


def test_fast_trunk_size() -> None:
    trunk = make_trunk("fast")
    assert 1.0e6 <= _n_params(trunk) <= 1.5e6
    assert sum(isinstance(m, nn.Module) and type(m).__name__ == "CBAM" for m in trunk.modules()) == 3
    plain = make_trunk("fast", attention=False)
    assert not any(type(m).__name__ == "CBAM" for m in plain.modules())
    with pytest.raises(ValueError, match="widths"):
        FastTrunk(widths=(32, 64), blocks=(1, 1))


def _averaging(trunk: nn.Module) -> nn.Module:
    # Positive, symmetric kernels and identity BN: the network is linear on positive inputs and its
    # Jacobian for one output cell is symmetric about that cell's centre.
    with torch.no_grad():
        for m in trunk.modules():
            if isinstance(m, nn.Conv2d):
                m.weight.fill_(1.0 / m.weight[0].numel())
    return trunk.eval()


def _grad_centroid(trunk: nn.Module, size: int, cell: int) -> tuple[float, float]:
    x = torch.ones(1, 3, size, size, requires_grad=True)
    trunk(x)[0, :, cell, cell].sum().backward()
    g = x.grad[0].sum(0).double()
    idx = torch.arange(size, dtype=torch.float64)
    return float((g.sum(1) * idx).sum() / g.sum()), float((g.sum(0) * idx).sum() / g.sum())


def test_fast_trunk_cell_centres() -> None:
    trunk = _averaging(make_trunk("fast", attention=False))
    for cell in (6, 8, 10):  # receptive fields (151 px) lie inside the image: no truncation bias
        r, c = _grad_centroid(trunk, 256, cell)
        expected = trunk.stride * cell + trunk.offset
        assert r == pytest.approx(expected, abs=0.05) and c == pytest.approx(expected, abs=0.05)


def test_densenet_cell_centres() -> None:
    trunk = make_trunk("densenet121", attention=False)
    # Max-pooling's gradient goes to one arbitrary tie; an average pool of the same window has the same centre.
    trunk.features.pool0 = nn.AvgPool2d(kernel_size=3, stride=2, padding=1)
    trunk = _averaging(trunk)
    r, c = _grad_centroid(trunk, 256, 4)
    expected = 32 * 4 + trunk.offset
    assert r == pytest.approx(expected, abs=0.1) and c == pytest.approx(expected, abs=0.1)


# ----------------------------------------------------------------------------------------- weight loading


@pytest.fixture(scope="module")
def source() -> DenseNetTrunk:
    torch.manual_seed(10)
    trunk = make_trunk("densenet121")
    assert isinstance(trunk, DenseNetTrunk)
    with torch.no_grad():  # non-default BN statistics so that buffers are checked too
        for m in trunk.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.running_mean.uniform_(-1, 1)
                m.running_var.uniform_(0.5, 2)
    return trunk


def _assert_features_equal(a: DenseNetTrunk, b: DenseNetTrunk) -> None:
    sa, sb = a.features.state_dict(), b.features.state_dict()
    for k in sa:
        if not k.endswith("num_batches_tracked"):
            torch.testing.assert_close(sa[k], sb[k], msg=k)


def _full_model_state(trunk: DenseNetTrunk) -> dict[str, torch.Tensor]:
    """What ``torch.save(torchvision.models.densenet121().state_dict())`` holds."""
    state = {f"features.{k}": v.clone() for k, v in trunk.features.state_dict().items()}
    state["classifier.weight"] = torch.zeros(1000, trunk.out_channels)
    state["classifier.bias"] = torch.zeros(1000)
    return state


def test_load_full_model_keys(source: DenseNetTrunk, tmp_path: Path) -> None:
    path = tmp_path / "densenet121.pth"
    torch.save(_full_model_state(source), path)
    torch.manual_seed(11)
    target = make_trunk("densenet121")
    assert isinstance(target, DenseNetTrunk)
    cbam_before = {k: v.clone() for k, v in target.attention.state_dict().items()}
    with pytest.raises(AssertionError):
        _assert_features_equal(source, target)
    report = load_imagenet_weights(target, path)
    _assert_features_equal(source, target)
    assert report.ignored == ("classifier.weight", "classifier.bias")
    assert report.loaded == len(source.features.state_dict())
    for k, v in target.attention.state_dict().items():  # CBAM keeps its own (fresh) weights
        torch.testing.assert_close(v, cbam_before[k])


def test_load_old_style_keys_without_batch_counters(source: DenseNetTrunk, tmp_path: Path) -> None:
    # Pre-0.4 torchvision files: "denselayer1.norm.1.weight" and no num_batches_tracked.
    state = {}
    for k, v in _full_model_state(source).items():
        if k.endswith("num_batches_tracked"):
            continue
        for part in ("norm1", "norm2", "conv1", "conv2"):
            k = k.replace(f".{part}.", f".{part[:-1]}.{part[-1]}.") if ".denselayer" in k else k
        state[k] = v
    assert "features.denseblock1.denselayer1.norm.1.weight" in state
    path = tmp_path / "old.pth"
    torch.save(state, path)
    target = make_trunk("densenet121")
    assert isinstance(target, DenseNetTrunk)
    load_imagenet_weights(target, path)
    _assert_features_equal(source, target)


def test_load_features_only_keys(source: DenseNetTrunk, tmp_path: Path) -> None:
    path = tmp_path / "features.pth"
    torch.save(source.features.state_dict(), path)
    target = make_trunk("densenet121", attention=False)
    assert isinstance(target, DenseNetTrunk)
    load_imagenet_weights(target, path)
    _assert_features_equal(source, target)


def test_load_mismatch_errors(source: DenseNetTrunk, tmp_path: Path) -> None:
    target = make_trunk("densenet121")
    assert isinstance(target, DenseNetTrunk)
    state = _full_model_state(source)
    state["features.conv0.weight"] = torch.zeros(64, 3, 3, 3)
    del state["features.norm5.weight"]
    state["features.extra.weight"] = torch.zeros(1)
    path = tmp_path / "broken.pth"
    torch.save(state, path)
    with pytest.raises(ValueError, match=r"broken\.pth") as info:
        load_imagenet_weights(target, path)
    message = str(info.value)
    assert "conv0.weight (64, 3, 3, 3) vs (64, 3, 7, 7)" in message
    assert "missing 1: norm5.weight" in message
    assert "unexpected 1: extra.weight" in message
    with pytest.raises(FileNotFoundError, match=r"nowhere\.pth"):
        load_imagenet_weights(target, tmp_path / "nowhere.pth")
    with pytest.raises(ValueError, match="DenseNet"):
        load_imagenet_weights(make_trunk("fast"), path)


def test_load_wrong_architecture(source: DenseNetTrunk, tmp_path: Path) -> None:
    path = tmp_path / "121.pth"
    torch.save(_full_model_state(source), path)
    with pytest.raises(ValueError, match=r"121\.pth.*missing"):
        load_imagenet_weights(make_trunk("densenet169", attention=False), path)


def _close_every_spatial_gate(trunk: nn.Module) -> None:
    """Set every CBAM's spatial gate to σ(−1e4) = 0, as a trunk that learned to shut its attention."""
    for module in trunk.modules():
        if isinstance(module, CBAM):
            nn.init.zeros_(module.spatial.conv.weight)
            nn.init.constant_(module.spatial.conv.bias, -1e4)


@pytest.mark.parametrize("name", ["fast", "densenet121"])
def test_a_closed_gate_on_the_branch_leaves_the_shortcut_open(name: str) -> None:
    """``attention_at="stage"`` gates the main path: closed, nothing and no gradient passes. ``"branch"``
    gates what each block adds: closed, the block's input still passes, and the layers below still learn."""
    x = torch.randn(2, 3, 64, 64)
    grads = {}
    for at in ATTENTION_AT:
        torch.manual_seed(0)
        trunk = make_trunk(name, norm="group", attention_at=at)
        _close_every_spatial_gate(trunk)
        out = trunk(x)
        # a fixed random read-out (the mean square of a normalised output is constant: no gradient)
        (out * torch.randn(out.shape, generator=torch.Generator().manual_seed(1))).mean().backward()
        stem = next(p for n, p in trunk.named_parameters() if n.endswith("weight") and p.dim() == 4)
        grads[at] = (float(out.abs().mean()), float(stem.grad.norm()))
    assert grads["stage"][0] < 1e-6 and grads["stage"][1] < 1e-6
    assert grads["branch"][0] > 1e-2 and grads["branch"][1] > 1e-3


def test_branch_attention_weighs_what_each_block_adds() -> None:
    fast = make_trunk("fast", attention_at="branch", widths=(16, 32, 64), blocks=(1, 2))
    assert [n for n, m in fast.named_modules() if isinstance(m, CBAM)] == [
        "stages.0.0.attention",
        "stages.1.0.attention",
        "stages.1.1.attention",
    ]
    dense = make_trunk("densenet121", attention_at="branch")
    added = [n * 32 for n in BLOCKS["densenet121"]]  # growth rate 32
    assert [dense.attention[f"denseblock{i + 1}"].channels for i in range(4)] == added
    # the default is the placement every file written before the choice existed has
    plain, stage = make_trunk("fast"), make_trunk("fast", attention_at="stage")
    assert plain.state_dict().keys() == stage.state_dict().keys()
    with pytest.raises(ValueError, match=r"attention_at must be one of \('stage', 'branch'\), got 'block'"):
        make_trunk("fast", attention_at="block")
