"""The fully convolutional Q-network of VPG / ME-DQN: heightmaps in, push and grasp Q-maps out.

For each requested rotation ``k`` (see :mod:`pushgrasp.models.rotation` for the convention) the colour and
depth heightmaps are rotated onto the canvas, normalised as VPG does, passed through one colour and one depth
trunk (features concatenated), and through a push head and a grasp head (BN-ReLU-conv1×1, BN-ReLU-dropout-
conv1×1). Each head gives one advantage channel, which is rotated back and sampled at every heightmap pixel.
That is ``rotate="input"``, VPG's and the paper's network: the trunks run once per rotation. With
``rotate="features"`` the trunks run once per state on the plain canvas, each head reduces their output
(BN-ReLU-conv1×1) once, and that map is rotated into the requested frames (``rotation.rotate_features``),
where the head finishes (:class:`FeatureHead`): a decision costs one trunk pass instead of ``R``.

Trunk layouts (``QNetworkConfig.inputs`` × ``separate_trunks``):

==========  ===================  ===========================================================================
``inputs``  ``separate_trunks``  trunks (attribute names) and what each head sees
==========  ===================  ===========================================================================
``rgbd``    False                ``color_trunk`` + ``depth_trunk``, shared by both heads (ME-DQN)
``rgbd``    True                 push: ``color_trunk`` + ``depth_trunk``; grasp: ``grasp_color_trunk`` +
                                 ``grasp_depth_trunk`` (VPG's code: four DenseNets)
``depth``   False                ``depth_trunk`` only (``color_trunk`` is ``None``); colour is ignored
``depth``   True                 push: ``depth_trunk``; grasp: ``grasp_depth_trunk``
==========  ===================  ===========================================================================

With ``inputs="depth"`` the colour argument is still checked (one call signature for every network) but
never read. With separate trunks the dueling value head sees both heads' features, concatenated.

Dueling (ME-DQN Eq. 22): ``Q = V + A − mean(A)``. ``V`` is a small MLP on the globally pooled features of
that rotation's forward pass (with ``rotate="features"``: of the plain canvas, one value per state), and the
mean runs over both primitives and all ``H×W`` pixels of that rotation's
map, so a training step that forwards only the executed rotation gets the same Q-values as a decision that
forwards all ``R`` (averaging over all 16 would make every step a 16-rotation forward and backward).
"""

from __future__ import annotations

import functools
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from pushgrasp.checks import one_of
from pushgrasp.models.feature_heads import FeatureHead
from pushgrasp.models.rotation import CanvasGeometry, minimal_canvas, rotate_features, rotate_in, rotate_out
from pushgrasp.models.trunks import (
    NORMS,
    Trunk,
    WeightLoadReport,
    check_attention_at,
    load_imagenet_weights,
    make_trunk,
    norm_layer,
)
from pushgrasp.numerics import check_precision

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
DEPTH_MEAN = 0.01
"""VPG's depth normalisation, metres: depth replicated to three channels, ``(d − 0.01) / 0.03``."""
DEPTH_STD = 0.03

INPUTS = ("rgbd", "depth")
INTERPOLATIONS = ("bilinear", "nearest")
ROTATE_MODES = ("input", "features")
"""What is rotated for the ``R`` action frames (``QNetworkConfig.rotate``): ``input``, the heightmaps, so the
trunks run once per rotation (VPG's and the paper's network); ``features``, the trunks' output, so the trunks
run once per state and only the heads per rotation."""


@dataclass(frozen=True)
class QNetworkConfig:
    """Everything that fixes a :class:`QNetwork`'s architecture and numerics (not its device)."""

    trunk: str = "fast"
    """Name in ``trunks.TRUNKS``; one instance for colour, one for depth."""
    rotations: int = 16
    attention: bool = True
    """CBAM inside the trunks."""
    attention_at: str = "stage"
    """Where the trunks' CBAM sits (``trunks.ATTENTION_AT``): ``"stage"``, on each stage's output (files written
    before this field existed), or ``"branch"``, on each residual branch before the shortcut adds, as Woo et al.
    and the ME-DQN paper place it. In the main path a gate can close for good: in 10 ``fast`` runs the last
    depth stage's spatial gate averaged 0.85-1.00 on every seed that learned and 0.06-0.23 on every one that
    did not (BENCHMARKS.md, "Why some seeds do not learn")."""
    dueling: bool = True
    """``Q = V + A − mean A``; off: ``Q = A``."""
    canvas: int | None = None
    """Side of the square canvas in (zoomed) pixels; ``None``: the smallest multiple of the trunk stride
    that holds the heightmap under rotation (112² → 160)."""
    zoom: int = 1
    """Integer upscaling of the heightmap before padding (VPG: 2, with canvas 640 for 224²)."""
    head_hidden: int = 64
    dropout: float = 0.2
    value_hidden: int = 128
    precision: str = "fp32"
    """``"fp32"``, ``"bf16"`` (autocast; outputs stay fp32) or ``"auto"`` (bf16 where the device computes it
    natively, else fp32: :func:`resolve_precision`)."""
    channels_last: bool = False
    interpolation: str = "bilinear"
    """``grid_sample`` mode for rotating the inputs (VPG used ``"nearest"``)."""
    trunk_kwargs: dict[str, Any] = field(default_factory=dict)
    """Extra keyword arguments for the trunk factory (e.g. ``widths`` for ``fast``)."""
    inputs: str = "rgbd"
    """``"rgbd"``: colour and depth trunks; ``"depth"``: depth trunk(s) only, colour ignored."""
    separate_trunks: bool = False
    """One set of trunks per primitive (VPG's code) instead of one set shared by both heads (2× compute)."""
    norm: str = "group"
    """Normalisation in trunks and heads (``trunks.NORMS``): ``"group"`` (``GroupNorm(1, C)``, the same function
    in acting, targets and training) or ``"batch"`` (BatchNorm; ImageNet weights; files written before this
    field existed)."""
    rotate: str = "input"
    """``"input"``: each rotation's heightmaps go through the trunks (VPG, the paper, every preset; files
    written before this field existed). ``"features"``: the trunks see the unrotated canvas once and their
    stride-``s`` output is rotated into the ``R`` frames, where each head runs a 3×3 conv with a learned
    per-rotation bias (:class:`~pushgrasp.models.feature_heads.FeatureHead`): the trunks' cost is paid once per
    state instead of ``R`` times (a ``fast`` decision 1.27 GFLOP instead of 5.22), but the network is no longer
    rotation-equivariant and learns far slower (BENCHMARKS.md)."""
    depth_median: int = 1
    """Side in cells of the median filter the depth heightmap passes before the network sees it (odd; 1: none,
    files written before this field existed): each cell becomes the median of the cells around it that depth
    reached (a hole, black at height 0, counts for nothing). A D4xx's noise and scattered holes differ from
    cell to cell while a block spans many cells, so the filter keeps the blocks, drops the speckle and fills
    the holes, as the RealSense SDK's spatial and hole-filling filters do on a real cell. In the network, so
    the simulated and the real cell decide on the same input; the primitives still plan on the raw map."""

    def __post_init__(self) -> None:
        if (
            isinstance(self.depth_median, bool)
            or not isinstance(self.depth_median, int)
            or self.depth_median < 1
            or self.depth_median % 2 == 0
        ):
            raise ValueError(f"depth_median must be an odd integer >= 1 cells, got {self.depth_median!r}")
        check_attention_at(self.attention_at)
        one_of("norm", self.norm, NORMS)
        one_of("inputs", self.inputs, INPUTS)
        if not isinstance(self.separate_trunks, bool):
            raise ValueError(f"separate_trunks must be a bool, got {self.separate_trunks!r}")
        if self.rotations < 1:
            raise ValueError(f"rotations must be >= 1, got {self.rotations}")
        if self.zoom < 1:
            raise ValueError(f"zoom must be an integer >= 1, got {self.zoom}")
        if self.canvas is not None and self.canvas < 1:
            raise ValueError(f"canvas must be None or >= 1 pixels, got {self.canvas}")
        check_precision(self.precision)
        one_of("rotate", self.rotate, ROTATE_MODES)
        one_of("interpolation", self.interpolation, INTERPOLATIONS)
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"dropout must lie in [0, 1), got {self.dropout}")
        if self.head_hidden < 1 or self.value_hidden < 1:
            raise ValueError(f"hidden sizes must be >= 1, got {self.head_hidden}, {self.value_hidden}")


def median_filter(image: Tensor, size: int, valid: Tensor | None = None) -> Tensor:
    """``image`` (``[B, C, H, W]``) through a ``size`` × ``size`` median (odd ``size``), its border cells
    repeated outwards; with ``valid`` (boolean, ``image``'s shape) the median of each window's valid cells only
    (the lower of the two middle ones for an even count), so a hole takes its neighbours' value and holes do
    not erase what they speckle; a window with no valid cell reads 0. ``size`` 1 returns ``image`` as it is."""
    if size == 1:
        return image
    pad = size // 2
    if valid is not None:
        image = torch.where(valid, image, torch.nan)
    windows = (
        nn.functional.pad(image, (pad, pad, pad, pad), mode="replicate").unfold(2, size, 1).unfold(3, size, 1)
    )
    windows = windows.reshape(*image.shape, size * size)
    if valid is None:
        return windows.median(dim=-1).values
    return torch.nan_to_num(windows.nanmedian(dim=-1).values, nan=0.0)


@functools.cache
def _native_bf16(device_type: str) -> bool:
    if device_type == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported(including_emulation=False))
    if device_type == "cpu":
        # Private but stable probes of the CPU's instruction set (torch.cpu); absent ones count as "no".
        probes = ("_is_avx512_bf16_supported", "_is_amx_tile_supported")
        return any(bool(getattr(torch.cpu, name, lambda: False)()) for name in probes)
    return False


def native_bf16(device: str | torch.device) -> bool:
    """Whether ``device`` computes bfloat16 in hardware: a CUDA GPU that supports it, or a CPU with
    AVX-512 BF16 or AMX."""
    return _native_bf16(torch.device(device).type)


def resolve_precision(precision: str, device: str | torch.device) -> str:
    """``precision`` as run on ``device``: ``"auto"`` becomes ``"bf16"`` where :func:`native_bf16`, else
    ``"fp32"``; ``"fp32"`` and ``"bf16"`` are kept."""
    check_precision(precision)
    if precision == "auto":
        return "bf16" if native_bf16(device) else "fp32"
    return precision


def check_device(device: str) -> str:
    """``device`` if torch can run a network on it; ``ValueError`` naming it otherwise — an unknown name, or
    CUDA on a machine (or a torch build) without it — before any file is read."""
    try:
        kind = torch.device(device).type
    except (RuntimeError, TypeError) as error:
        raise ValueError(f"device {device!r} is not a torch device (expected cpu, cuda or cuda:N)") from error
    if kind == "cuda" and not torch.cuda.is_available():
        build = (
            "a CPU-only build" if torch.version.cuda is None else f"CUDA {torch.version.cuda}, no GPU visible"
        )
        raise ValueError(f"device {device!r}: torch sees no CUDA device ({build}); use --device cpu")
    return device


@dataclass(frozen=True)
class QOutput:
    """A forward pass, in parts. ``B`` images, ``n`` rotations."""

    q: Tensor
    """``[B, 2, n, H, W]``: channel 0 push, 1 grasp."""
    advantage: Tensor
    """``[B, 2, n, H, W]``: the heads' output (equal to ``q`` without dueling)."""
    value: Tensor | None
    """``[B, n]`` state values, ``None`` without dueling."""


def _head(in_channels: int, hidden: int, dropout: float, norm: str) -> nn.Sequential:
    # VPG's push/grasp head (2048→64→1 for two DenseNet-121), with ME-DQN's dropout before the last conv.
    # The last conv has a bias so that Q = A (dueling off) can shift freely.
    return nn.Sequential(
        OrderedDict(
            [
                ("norm0", norm_layer(norm, in_channels)),
                ("relu0", nn.ReLU(inplace=True)),
                ("conv0", nn.Conv2d(in_channels, hidden, kernel_size=1, bias=False)),
                ("norm1", norm_layer(norm, hidden)),
                ("relu1", nn.ReLU(inplace=True)),
                ("drop", nn.Dropout(dropout)),
                ("conv1", nn.Conv2d(hidden, 1, kernel_size=1)),
            ]
        )
    )


def select_q(
    q: Tensor,
    primitive: Tensor | Sequence[int],
    row: Tensor | Sequence[int],
    col: Tensor | Sequence[int],
    rotation: int = 0,
) -> Tensor:
    """``[B]`` Q-values of each batch element's executed pixel, picked by indexing so that a loss on them
    sends gradient to those pixels only. ``q`` is ``[B, 2, n, H, W]``; ``rotation`` indexes its ``n`` axis."""
    b = q.shape[0]
    idx = [torch.as_tensor(v, dtype=torch.long, device=q.device).reshape(-1) for v in (primitive, row, col)]
    if any(v.numel() != b for v in idx):
        raise ValueError(
            f"primitive, row and col need one entry per batch element ({b}), got {[v.numel() for v in idx]}"
        )
    return q[torch.arange(b, device=q.device), idx[0], rotation, idx[1], idx[2]]


class QNetwork(nn.Module):
    """Push and grasp Q-maps for ``rotations`` orientations from a colour and a depth heightmap."""

    def __init__(self, device: str | torch.device = "cpu", **settings: Any) -> None:
        """``settings``: the fields of :class:`QNetworkConfig` (its defaults for the rest)."""
        super().__init__()
        settings["trunk_kwargs"] = dict(settings.get("trunk_kwargs") or {})
        self.config = QNetworkConfig(**settings)
        cfg = self.config

        def trunk() -> Trunk:
            return make_trunk(
                cfg.trunk,
                attention=cfg.attention,
                attention_at=cfg.attention_at,
                norm=cfg.norm,
                **cfg.trunk_kwargs,
            )

        # Creation order fixes the seeded initialisation: colour, depth, (grasp colour, grasp depth), heads;
        # the default layout creates exactly what it always did.
        use_color = cfg.inputs == "rgbd"
        self.color_trunk: Trunk | None = trunk() if use_color else None
        """Colour trunk (the push head's with ``separate_trunks``); ``None`` with ``inputs="depth"``."""
        self.depth_trunk: Trunk = trunk()
        """Depth trunk (the push head's with ``separate_trunks``)."""
        self.grasp_color_trunk: Trunk | None = trunk() if use_color and cfg.separate_trunks else None
        self.grasp_depth_trunk: Trunk | None = trunk() if cfg.separate_trunks else None
        features = self.depth_trunk.out_channels * (2 if use_color else 1)
        self.push_head: nn.Module
        self.grasp_head: nn.Module
        if cfg.rotate == "features":
            self.push_head = FeatureHead(features, cfg.head_hidden, cfg.dropout, cfg.norm, cfg.rotations)
            self.grasp_head = FeatureHead(features, cfg.head_hidden, cfg.dropout, cfg.norm, cfg.rotations)
        else:
            self.push_head = _head(features, cfg.head_hidden, cfg.dropout, cfg.norm)
            self.grasp_head = _head(features, cfg.head_hidden, cfg.dropout, cfg.norm)
        self.value_head: nn.Module | None = None
        if cfg.dueling:
            value_in = features * (2 if cfg.separate_trunks else 1)
            self.value_head = nn.Sequential(
                nn.AdaptiveAvgPool2d(1),
                nn.Flatten(),
                nn.Linear(value_in, cfg.value_hidden),
                nn.ReLU(inplace=True),
                nn.Linear(cfg.value_hidden, 1),
            )
        for head in (self.push_head, self.grasp_head):
            for m in head.modules():
                if isinstance(m, nn.Conv2d):
                    nn.init.kaiming_normal_(m.weight)  # as VPG
                    if m.bias is not None:
                        nn.init.zeros_(m.bias)
        self.register_buffer("color_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("color_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        self.to(torch.device(device))
        if cfg.channels_last:
            self.to(memory_format=torch.channels_last)
        self._geometries: dict[tuple[int, int], CanvasGeometry] = {}

    @classmethod
    def from_config(cls, config: QNetworkConfig, device: str | torch.device = "cpu") -> QNetwork:
        """Build from a :class:`QNetworkConfig` (e.g. one stored with a checkpoint)."""
        return cls(**asdict(config), device=device)

    @property
    def device(self) -> torch.device:
        """Where the parameters live (inputs are moved there)."""
        return self.push_head.conv0.weight.device

    @property
    def num_rotations(self) -> int:
        return self.config.rotations

    @property
    def trunks(self) -> dict[str, Trunk]:
        """The trunks this layout has, by attribute name (colour first, push before grasp)."""
        names = ("color_trunk", "depth_trunk", "grasp_color_trunk", "grasp_depth_trunk")
        return {n: t for n in names if (t := getattr(self, n)) is not None}

    def geometry(self, height: int, width: int) -> CanvasGeometry:
        """Canvas placement for ``height×width`` heightmaps (raises ``ValueError`` if the canvas is too small)."""
        key = (height, width)
        if key not in self._geometries:
            cfg = self.config
            canvas = cfg.canvas
            if canvas is None:
                canvas = minimal_canvas(height, width, cfg.zoom, multiple=self.depth_trunk.stride)
            self._geometries[key] = CanvasGeometry(height, width, canvas, cfg.zoom)
        return self._geometries[key]

    def load_imagenet_weights(self, path: str) -> tuple[WeightLoadReport, ...]:
        """Load a torchvision DenseNet checkpoint into every trunk (VPG starts all from ImageNet); one report
        per trunk, in :attr:`trunks` order (colour, depth for the default layout)."""
        reports = tuple(load_imagenet_weights(t, path) for t in self.trunks.values())
        if self.config.channels_last:
            self.to(memory_format=torch.channels_last)
        return reports

    # ------------------------------------------------------------------------------------------- forward

    def _inputs(self, color: Tensor | np.ndarray, depth: Tensor | np.ndarray) -> tuple[Tensor, Tensor]:
        color = torch.as_tensor(color)
        depth = torch.as_tensor(depth)
        if color.dtype != torch.uint8 or color.ndim != 4 or color.shape[-1] != 3:
            raise ValueError(f"color must be uint8 [B, H, W, 3], got {color.dtype} {tuple(color.shape)}")
        if not depth.is_floating_point() or tuple(depth.shape) != tuple(color.shape[:3]):
            raise ValueError(
                f"depth must be floating-point metres [B, H, W] = {tuple(color.shape[:3])}, "
                f"got {depth.dtype} {tuple(depth.shape)}"
            )
        color = color.to(self.device).permute(0, 3, 1, 2).float().div_(255.0)
        depth = torch.nan_to_num(depth.to(self.device, torch.float32), nan=0.0).unsqueeze(1)
        if self.config.depth_median > 1:
            # A cell no depth reached is black and at height 0 (the heightmap's convention for a hole).
            seen = (color.amax(dim=1, keepdim=True) > 0) | (depth > 0)
            depth = median_filter(depth, self.config.depth_median, seen)
        return color, depth

    def _rotation_list(self, rotations: Sequence[int] | None) -> list[int]:
        r = self.config.rotations
        if rotations is None:
            return list(range(r))
        ks = list(rotations)
        bad = [k for k in ks if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 0 <= k < r]
        if not ks or bad:
            raise ValueError(f"rotations must be a non-empty list of ints in [0, {r}), got {rotations!r}")
        return [int(k) for k in ks]

    def forward_parts(
        self, color: Tensor | np.ndarray, depth: Tensor | np.ndarray, rotations: Sequence[int] | None = None
    ) -> QOutput:
        """Like :meth:`forward`, also returning the advantage maps and state values."""
        ks = self._rotation_list(rotations)
        color, depth = self._inputs(color, depth)
        b, _, h, w = color.shape
        n = len(ks)
        geom = self.geometry(h, w)
        cfg = self.config

        # Rotating the raw heightmaps with zero fill, then normalising, pads with VPG's black / zero depth.
        # With rotate="features" the trunks see rotation 0 only (the plain canvas) and the heads rotate.
        rotated_input = cfg.rotate == "input"
        fmt = torch.channels_last if cfg.channels_last else torch.contiguous_format
        raw = depth if self.color_trunk is None else torch.cat([color, depth], dim=1)  # depth only: no colour
        canvas = rotate_in(raw, ks if rotated_input else [0], cfg.rotations, geom, cfg.interpolation)
        color_in: Tensor | None = None
        if self.color_trunk is not None:
            color_in = ((canvas[:, :3] - self.color_mean) / self.color_std).contiguous(memory_format=fmt)
        depth_in = ((canvas[:, -1:] - DEPTH_MEAN) / DEPTH_STD).expand(-1, 3, -1, -1)
        depth_in = depth_in.contiguous(memory_format=fmt)

        def features(color_trunk: Trunk | None, depth_trunk: Trunk) -> Tensor:
            if color_trunk is None or color_in is None:
                return depth_trunk(depth_in)
            return torch.cat([color_trunk(color_in), depth_trunk(depth_in)], dim=1)

        bf16 = resolve_precision(cfg.precision, self.device) == "bf16"
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=bf16):
            feat = features(self.color_trunk, self.depth_trunk)
            grasp_feat = feat
            if self.grasp_depth_trunk is not None:
                grasp_feat = features(self.grasp_color_trunk, self.grasp_depth_trunk)
            if rotated_input:
                adv_low = torch.cat([self.push_head(feat), self.grasp_head(grasp_feat)], dim=1)
            else:
                adv_low = self._rotated_heads(feat, grasp_feat, ks, geom)
            value = None
            if self.value_head is not None:
                value_feat = feat if grasp_feat is feat else torch.cat([feat, grasp_feat], dim=1)
                value = self.value_head(value_feat)
                if not rotated_input:  # one state value per image, the same in every rotation's frame
                    value = value.repeat_interleave(n, dim=0)

        trunk = self.depth_trunk
        adv = rotate_out(adv_low.float().contiguous(), ks, cfg.rotations, geom, trunk.stride, trunk.offset)
        if value is not None:
            value = value.float()  # [B·n, 1]
            q = value.view(-1, 1, 1, 1) + adv - adv.mean(dim=(1, 2, 3), keepdim=True)
        else:
            q = adv

        def layout(x: Tensor) -> Tensor:  # [B·n, 2, H, W] → [B, 2, n, H, W]
            return x.view(b, n, 2, h, w).transpose(1, 2)

        return QOutput(
            q=layout(q), advantage=layout(adv), value=value.view(b, n) if value is not None else None
        )

    def _rotated_heads(self, feat: Tensor, grasp_feat: Tensor, ks: list[int], geom: CanvasGeometry) -> Tensor:
        """``rotate="features"``: the heads' reduced maps of ``[B, C, f, f]`` unrotated features, rotated into
        the frames ``ks`` and finished there → ``[B·n, 2, f, f]`` (push, grasp) in :func:`rotate_in`'s layout."""
        push, grasp = self.push_head, self.grasp_head
        assert isinstance(push, FeatureHead) and isinstance(grasp, FeatureHead)
        low = torch.cat([push.reduce(feat), grasp.reduce(grasp_feat)], dim=1)  # one resampling for both heads
        trunk = self.depth_trunk
        rotated = rotate_features(low, ks, self.config.rotations, geom, trunk.stride, trunk.offset)
        index = torch.as_tensor(ks, device=rotated.device).repeat(feat.shape[0])
        hidden = self.config.head_hidden
        return torch.cat(
            [
                push.per_rotation(rotated[:, :hidden], index),
                grasp.per_rotation(rotated[:, hidden:], index),
            ],
            dim=1,
        )

    def forward(
        self, color: Tensor | np.ndarray, depth: Tensor | np.ndarray, rotations: Sequence[int] | None = None
    ) -> Tensor:
        """Q-maps ``[B, 2, n, H, W]`` (fp32) for colour ``uint8 [B, H, W, 3]`` and depth ``[B, H, W]`` metres,
        at rotation indices ``rotations`` (default all ``R``, as one batch). Train on ``rotations=[k]``."""
        return self.forward_parts(color, depth, rotations).q

    @torch.no_grad()
    def q_maps(self, color_hm: np.ndarray, depth_hm: np.ndarray, max_batch: int | None = None) -> np.ndarray:
        """``[2, R, H, W]`` float32 Q-maps of one state for action selection (eval mode, no gradients).
        ``max_batch`` caps the rotations per forward pass (memory); default all at once."""
        if max_batch is not None and max_batch < 1:
            raise ValueError(f"max_batch must be None or >= 1, got {max_batch}")
        color = np.asarray(color_hm)[None]
        depth = np.asarray(depth_hm)[None]
        r = self.config.rotations
        step = r if max_batch is None else max_batch
        was_training = self.training
        self.eval()
        try:
            parts = [
                self.forward(color, depth, list(range(i, min(i + step, r))))[0] for i in range(0, r, step)
            ]
        finally:
            self.train(was_training)
        return torch.cat(parts, dim=1).cpu().numpy()
