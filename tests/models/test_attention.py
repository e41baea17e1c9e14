"""CBAM (ME-DQN Eq. 9–11)."""

from __future__ import annotations

import pytest
import torch

from pushgrasp.models.attention import CBAM, ChannelAttention, SpatialAttention


def test_shapes_and_ranges() -> None:
    torch.manual_seed(0)
    x = torch.randn(3, 64, 9, 7)
    mc = ChannelAttention(64)(x)
    ms = SpatialAttention()(x)
    assert mc.shape == (3, 64, 1, 1)
    assert ms.shape == (3, 1, 9, 7)
    assert 0 < mc.min() and mc.max() < 1 and 0 < ms.min() and ms.max() < 1
    cbam = CBAM(64)
    assert cbam(x).shape == x.shape
    assert cbam.channel.mlp[0].out_features == 64 // 16  # reduction r = 16


def test_matches_equations_9_to_11() -> None:
    torch.manual_seed(1)
    cbam = CBAM(32, reduction=16)
    x = torch.randn(2, 32, 6, 5)
    w0 = cbam.channel.mlp[0].weight  # [C/r, C]
    w1 = cbam.channel.mlp[2].weight  # [C, C/r]

    def mlp(v: torch.Tensor) -> torch.Tensor:
        return torch.relu(v @ w0.T) @ w1.T

    mc = torch.sigmoid(mlp(x.mean(dim=(2, 3))) + mlp(x.amax(dim=(2, 3))))[:, :, None, None]  # Eq. 10
    f1 = mc * x  # Eq. 9, first line
    pooled = torch.cat([f1.mean(dim=1, keepdim=True), f1.amax(dim=1, keepdim=True)], dim=1)
    conv = cbam.spatial.conv
    assert conv.kernel_size == (7, 7)
    ms = torch.sigmoid(torch.nn.functional.conv2d(pooled, conv.weight, conv.bias, padding=3))  # Eq. 11
    expected = ms * f1  # Eq. 9, second line
    torch.testing.assert_close(cbam(x), expected)


def test_changes_features_and_passes_gradients() -> None:
    torch.manual_seed(2)
    cbam = CBAM(16, reduction=4)
    x = torch.randn(2, 16, 8, 8, requires_grad=True)
    y = cbam(x)
    assert (y - x).abs().mean() > 0.1
    # Attention is input dependent: the ratio y / x is not one constant.
    ratio = (y / x).detach()
    assert ratio.std() > 1e-3
    y.square().sum().backward()
    assert x.grad is not None and x.grad.abs().sum() > 0
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in cbam.parameters())


def test_channels_last_same_result() -> None:
    torch.manual_seed(3)
    cbam = CBAM(32)
    x = torch.randn(2, 32, 5, 5)
    torch.testing.assert_close(cbam(x.contiguous(memory_format=torch.channels_last)), cbam(x))


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        ChannelAttention(0)
    with pytest.raises(ValueError):
        SpatialAttention(kernel_size=6)
