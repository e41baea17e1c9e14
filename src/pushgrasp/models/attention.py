"""Convolutional block attention (CBAM, Woo et al. 2018), as ME-DQN uses it (Zhang & Mo 2024, Eq. 9–11).

``F' = Mc(F) ⊗ F`` and ``F'' = Ms(F') ⊗ F'`` with

- channel attention ``Mc(F) = σ(W1·ReLU(W0·AvgPool(F)) + W1·ReLU(W0·MaxPool(F)))`` (Eq. 10), one MLP shared
  by both pooled descriptors, hidden size ``C / r`` (``r`` = 16);
- spatial attention ``Ms(F) = σ(f7×7([mean_c(F); max_c(F)]))`` (Eq. 11).
"""

from __future__ import annotations

import torch
from torch import Tensor, nn


class ChannelAttention(nn.Module):
    """``Mc`` of Eq. 10: a ``[B, C, 1, 1]`` map in (0, 1)."""

    def __init__(self, channels: int, reduction: int = 16) -> None:
        super().__init__()
        if channels < 1 or reduction < 1:
            raise ValueError(f"channels and reduction must be >= 1, got {channels}, {reduction}")
        hidden = max(channels // reduction, 1)
        # W0 and W1 of Eq. 10 carry no bias terms.
        self.mlp = nn.Sequential(
            nn.Linear(channels, hidden, bias=False),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, channels, bias=False),
        )

    def forward(self, x: Tensor) -> Tensor:
        b, c = x.shape[:2]
        # Both descriptors go through the shared MLP as one [2B, C] batch: one matmul instead of two.
        pooled = torch.cat([x.mean(dim=(2, 3)), x.amax(dim=(2, 3))], dim=0)
        logits = self.mlp(pooled)
        return torch.sigmoid(logits[:b] + logits[b:]).view(b, c, 1, 1)


class SpatialAttention(nn.Module):
    """``Ms`` of Eq. 11: a ``[B, 1, H, W]`` map in (0, 1)."""

    def __init__(self, kernel_size: int = 7) -> None:
        super().__init__()
        if kernel_size < 1 or kernel_size % 2 == 0:
            raise ValueError(f"kernel_size must be odd and >= 1, got {kernel_size}")
        self.conv = nn.Conv2d(2, 1, kernel_size, padding=kernel_size // 2)

    def forward(self, x: Tensor) -> Tensor:
        pooled = torch.cat([x.mean(dim=1, keepdim=True), x.amax(dim=1, keepdim=True)], dim=1)
        return torch.sigmoid(self.conv(pooled))


class CBAM(nn.Module):
    """Channel then spatial attention (Eq. 9); output has the input's shape."""

    def __init__(self, channels: int, reduction: int = 16, kernel_size: int = 7) -> None:
        super().__init__()
        self.channels = channels
        self.channel = ChannelAttention(channels, reduction)
        self.spatial = SpatialAttention(kernel_size)

    def forward(self, x: Tensor) -> Tensor:
        x = x * self.channel(x)
        return x * self.spatial(x)
