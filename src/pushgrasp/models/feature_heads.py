"""The head a ``rotate="features"`` Q-network runs per rotation (:class:`~pushgrasp.models.QNetwork`).

The trunks run once per state on the plain canvas; their features are rotated into each action frame
(``rotation.rotate_features``) and :class:`FeatureHead` finishes each frame. Rotating a feature map moves its
cells but not what its channels mean (a channel that detects an edge along world x does so in every frame),
so such a network is not rotation-equivariant the way VPG's is, where each frame's canvas goes through the
trunks: it must learn each orientation apart, and on 3.2 cm cells a 45° frame is resampled more coarsely than
a 90° one. Measured on the ``fast`` preset it learns far slower than rotating the input (BENCHMARKS.md), so it
is an option, not a preset's default.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from pushgrasp.models.trunks import norm_layer


class FeatureHead(nn.Module):
    """A push or grasp head for ``rotate="features"``. :meth:`reduce` (norm-ReLU-conv1×1 to ``hidden``, VPG's
    first head layer) runs once on the unrotated trunk features; :meth:`per_rotation` runs in each frame on
    them, rotated: norm-ReLU-conv3×3 (the rotated neighbourhood; one cell is 8 px = 3.2 cm at the CPU presets'
    4 mm and stride 8, so ±1 cell spans the 2F-85's 85 mm stroke), plus rotation ``k``'s learned bias (which
    world direction the frame's +col is, which the trunk's channels cannot tell), then
    norm-ReLU-dropout-conv1×1 to one channel. A 1×1 head would give every frame the same map, un-rotated."""

    def __init__(self, in_channels: int, hidden: int, dropout: float, norm: str, rotations: int) -> None:
        super().__init__()
        self.norm0 = norm_layer(norm, in_channels)
        self.relu0 = nn.ReLU(inplace=True)
        self.conv0 = nn.Conv2d(in_channels, hidden, kernel_size=1, bias=False)
        self.norm1 = norm_layer(norm, hidden)
        self.relu1 = nn.ReLU(inplace=True)
        self.conv_rot = nn.Conv2d(hidden, hidden, kernel_size=3, padding=1, bias=False)
        self.rotation_bias = nn.Parameter(torch.zeros(rotations, hidden))
        self.norm2 = norm_layer(norm, hidden)
        self.relu2 = nn.ReLU(inplace=True)
        self.drop = nn.Dropout(dropout)
        self.conv1 = nn.Conv2d(hidden, 1, kernel_size=1)

    def reduce(self, features: Tensor) -> Tensor:
        """``[B, C, f, f]`` unrotated trunk features → ``[B, hidden, f, f]``."""
        return self.conv0(self.relu0(self.norm0(features)))

    def per_rotation(self, x: Tensor, rotation_index: Tensor) -> Tensor:
        """Rotated reduced features ``[N, hidden, f, f]`` and each frame's rotation index ``[N]`` →
        ``[N, 1, f, f]``."""
        x = self.conv_rot(self.relu1(self.norm1(x)))
        x = x + self.rotation_bias[rotation_index].to(x.dtype)[:, :, None, None]
        return self.conv1(self.drop(self.relu2(self.norm2(x))))
