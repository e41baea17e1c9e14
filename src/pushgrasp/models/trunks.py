"""Feature trunks for the Q-network, keyed by name in ``TRUNKS``.

Every trunk maps ``[N, 3, S, S]`` to ``[N, out_channels, S / stride, S / stride]`` and records ``offset``: the
input-pixel coordinate (pixel ``i``'s centre at ``i``) of output cell 0's centre, so output cell ``j`` is
centred on input pixel ``stride·j + offset``. The Q-network needs it to put upsampled Q-values on the right
pixels (a stride-2 3×3 conv centres output ``j`` on input ``2j``, not on ``2j + 0.5``).

- ``densenet121`` / ``densenet169`` / ``densenet201``: torchvision's ``DenseNet.features`` rebuilt with the
  same module names, so ``trunk.features.state_dict()`` has exactly torchvision's keys and
  :func:`load_imagenet_weights` loads a torchvision checkpoint. CBAM modules live beside ``features`` (in
  ``attention``) so they never change those names.
- ``fast``: a small residual network for CPUs (≈1.2 M parameters and stride 16 by default; the ``fast``
  preset uses widths 16/32/64, blocks 1/2: stride 8; the shipped model 32/64/128).

Every trunk takes ``norm`` (:data:`NORMS`): ``"batch"`` (BatchNorm, torchvision's layout, needed for
ImageNet weights) or ``"group"`` (``GroupNorm(1, C)``: per-image statistics, so acting, targets and
training compute the same function whatever the batch — a BatchNorm trunk trained on batches of one state
but acting on running statistics valued sparse scenes far above any reachable return).
"""

from __future__ import annotations

import re
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import Tensor, nn

from pushgrasp.checks import one_of
from pushgrasp.models.attention import CBAM

NORMS = ("batch", "group")
"""Normalisation layers by name (see the module docstring)."""
ATTENTION_AT = ("stage", "branch")
"""Where a trunk's CBAM sits. ``"stage"``: on each stage's (dense block's) output, in the main path, so a gate
that closes scales the features *and their gradients* to nothing for every layer after it. ``"branch"``: on
each residual branch before the shortcut adds (Woo et al. 2018's CBAM-ResNet; the ME-DQN paper: attention
"employed in the residual cascade within the attention blocks"), in a dense block on the features the block
adds, so the shortcut (the block's input) always passes."""


def check_attention_at(attention_at: str) -> None:
    """Refuse a placement that :data:`ATTENTION_AT` does not name."""
    one_of("attention_at", attention_at, ATTENTION_AT)


def norm_layer(norm: str, channels: int) -> nn.Module:
    """A 2-D normalisation layer of kind ``norm`` (:data:`NORMS`) over ``channels`` channels."""
    if norm == "batch":
        return nn.BatchNorm2d(channels)
    if norm == "group":
        return nn.GroupNorm(1, channels)
    raise ValueError(f"norm must be one of {NORMS}, got {norm!r}")


class Trunk(nn.Module):
    """Base class: a fully convolutional feature extractor."""

    out_channels: int
    """Channels of the output feature map."""
    stride: int
    """Input pixels per output cell."""
    offset: float
    """Input-pixel coordinate of output cell 0's centre."""


def _init_weights(module: nn.Module) -> None:
    # torchvision's DenseNet initialisation; used for every trunk so training from scratch starts alike.
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.BatchNorm2d | nn.GroupNorm):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Linear):
            if m.bias is not None:
                nn.init.zeros_(m.bias)


# ----------------------------------------------------------------------------------------------- DenseNet


class _DenseLayer(nn.Module):
    """BN-ReLU-conv1×1 (bn_size·growth) then BN-ReLU-conv3×3 (growth); torchvision's names."""

    def __init__(
        self, num_input_features: int, growth_rate: int, bn_size: int, drop_rate: float, norm: str = "batch"
    ) -> None:
        super().__init__()
        self.norm1 = norm_layer(norm, num_input_features)
        self.relu1 = nn.ReLU(inplace=True)
        self.conv1 = nn.Conv2d(num_input_features, bn_size * growth_rate, kernel_size=1, bias=False)
        self.norm2 = norm_layer(norm, bn_size * growth_rate)
        self.relu2 = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(bn_size * growth_rate, growth_rate, kernel_size=3, padding=1, bias=False)
        self.drop_rate = float(drop_rate)

    def forward(self, features: list[Tensor]) -> Tensor:
        x = torch.cat(features, dim=1)
        x = self.conv1(self.relu1(self.norm1(x)))
        x = self.conv2(self.relu2(self.norm2(x)))
        if self.drop_rate > 0:
            x = nn.functional.dropout(x, p=self.drop_rate, training=self.training)
        return x


class _DenseBlock(nn.ModuleDict):
    def __init__(
        self,
        num_layers: int,
        num_input_features: int,
        bn_size: int,
        growth_rate: int,
        drop_rate: float,
        norm: str = "batch",
    ) -> None:
        super().__init__()
        for i in range(num_layers):
            layer = _DenseLayer(num_input_features + i * growth_rate, growth_rate, bn_size, drop_rate, norm)
            self.add_module(f"denselayer{i + 1}", layer)

    def forward(self, x: Tensor) -> Tensor:
        features = [x]
        for layer in self.values():
            features.append(layer(features))
        return torch.cat(features, dim=1)


class _Transition(nn.Sequential):
    def __init__(self, num_input_features: int, num_output_features: int, norm: str = "batch") -> None:
        super().__init__()
        self.add_module("norm", norm_layer(norm, num_input_features))
        self.add_module("relu", nn.ReLU(inplace=True))
        self.add_module("conv", nn.Conv2d(num_input_features, num_output_features, kernel_size=1, bias=False))
        self.add_module("pool", nn.AvgPool2d(kernel_size=2, stride=2))


class DenseNetTrunk(Trunk):
    """torchvision's ``DenseNet.features`` (stem conv7×7/2 + maxpool, 4 dense blocks, final BN; stride 32),
    optionally with CBAM after each dense block (ME-DQN's "attention blocks", Table 1)."""

    def __init__(
        self,
        block_config: tuple[int, int, int, int],
        growth_rate: int = 32,
        num_init_features: int = 64,
        bn_size: int = 4,
        drop_rate: float = 0.0,
        attention: bool = True,
        reduction: int = 16,
        in_channels: int = 3,
        norm: str = "batch",
        attention_at: str = "stage",
    ) -> None:
        super().__init__()
        check_attention_at(attention_at)
        self.norm = norm
        self.attention_at = attention_at
        self.features = nn.Sequential(
            OrderedDict(
                [
                    ("conv0", nn.Conv2d(in_channels, num_init_features, 7, stride=2, padding=3, bias=False)),
                    ("norm0", norm_layer(norm, num_init_features)),
                    ("relu0", nn.ReLU(inplace=True)),
                    ("pool0", nn.MaxPool2d(kernel_size=3, stride=2, padding=1)),
                ]
            )
        )
        attn: dict[str, nn.Module] = {}
        num_features = num_init_features
        for i, num_layers in enumerate(block_config):
            block = _DenseBlock(num_layers, num_features, bn_size, growth_rate, drop_rate, norm)
            self.features.add_module(f"denseblock{i + 1}", block)
            added = num_layers * growth_rate
            num_features += added
            if attention:
                attn[f"denseblock{i + 1}"] = CBAM(
                    added if attention_at == "branch" else num_features, reduction
                )
            if i != len(block_config) - 1:
                self.features.add_module(
                    f"transition{i + 1}", _Transition(num_features, num_features // 2, norm)
                )
                num_features //= 2
        self.features.add_module("norm5", norm_layer(norm, num_features))
        # Kept outside ``features`` so the torchvision key names stay exact.
        self.attention = nn.ModuleDict(attn)
        self.out_channels = num_features
        self.stride = 32
        # conv0 and pool0 centre output j on input 2j; each 2×2 avg-pool on 2j + 0.5:
        # j → 2j+.5 → 4j+1.5 → 8j+3.5 → 16j+7 → 32j+14.
        self.offset = 14.0
        _init_weights(self)

    def forward(self, x: Tensor) -> Tensor:
        for name, module in self.features.named_children():
            kept = x.shape[1]
            x = module(x)
            if name in self.attention:
                if self.attention_at == "branch":  # the block's input passes; what it added is weighed
                    x = torch.cat([x[:, :kept], self.attention[name](x[:, kept:])], dim=1)
                else:
                    x = self.attention[name](x)
        return x


def densenet121(**kw: object) -> DenseNetTrunk:
    """DenseNet-121 features: blocks 6-12-24-16, 1024 channels, ≈6.95 M parameters."""
    return DenseNetTrunk((6, 12, 24, 16), **kw)  # type: ignore[arg-type]


def densenet169(**kw: object) -> DenseNetTrunk:
    """DenseNet-169 features: blocks 6-12-32-32, 1664 channels, ≈12.48 M parameters."""
    return DenseNetTrunk((6, 12, 32, 32), **kw)  # type: ignore[arg-type]


def densenet201(**kw: object) -> DenseNetTrunk:
    """DenseNet-201 features: blocks 6-12-48-32, 1920 channels, ≈18.09 M parameters."""
    return DenseNetTrunk((6, 12, 48, 32), **kw)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------------------ fast residual


class BasicBlock(nn.Module):
    """ResNet basic block: two 3×3 convs and a (projected, when the shape changes) shortcut."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        stride: int = 1,
        norm: str = "batch",
        attention: nn.Module | None = None,
    ) -> None:
        super().__init__()
        self.attention = attention  # on the branch, before the shortcut adds (CBAM-ResNet)
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)
        self.bn1 = norm_layer(norm, out_channels)
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, padding=1, bias=False)
        self.bn2 = norm_layer(norm, out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or in_channels != out_channels:
            # A 1×1 stride-s conv centres output j on input s·j, like the 3×3 stride-s conv: paths agree.
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False),
                norm_layer(norm, out_channels),
            )

    def forward(self, x: Tensor) -> Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        if self.attention is not None:
            out = self.attention(out)
        return self.relu(out + self.shortcut(x))


class FastTrunk(Trunk):
    """Small residual trunk for CPUs: conv3×3/2 stem, then one stage per entry of ``blocks``, each starting
    with a stride-2 block; CBAM after each stage. Default: stride 16, 160 channels, ≈1.2 M parameters;
    widths are multiples of 32, which the bf16 (AMX) kernels run markedly faster than 48 or 96."""

    def __init__(
        self,
        widths: tuple[int, ...] = (32, 64, 128, 160),
        blocks: tuple[int, ...] = (1, 1, 2),
        attention: bool = True,
        reduction: int = 16,
        in_channels: int = 3,
        norm: str = "batch",
        attention_at: str = "stage",
    ) -> None:
        super().__init__()
        check_attention_at(attention_at)
        if len(widths) != len(blocks) + 1 or min(widths) < 1 or min(blocks) < 1:
            raise ValueError(
                f"widths needs one entry per stage plus the stem and blocks >= 1; got widths={widths}, "
                f"blocks={blocks}"
            )
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, widths[0], 3, stride=2, padding=1, bias=False),
            norm_layer(norm, widths[0]),
            nn.ReLU(inplace=True),
        )
        stages = []
        on_branch = attention and attention_at == "branch"
        for i, n in enumerate(blocks):
            width = widths[i + 1]
            layers: list[nn.Module] = [
                BasicBlock(widths[i] if j == 0 else width, width, stride=2 if j == 0 else 1, norm=norm,
                           attention=CBAM(width, reduction) if on_branch else None)
                for j in range(n)
            ]  # fmt: skip
            if attention and not on_branch:
                layers.append(CBAM(width, reduction))
            stages.append(nn.Sequential(*layers))
        self.stages = nn.Sequential(*stages)
        self.out_channels = widths[-1]
        self.stride = 2 ** (len(blocks) + 1)
        # Every downsampling is a stride-2 conv with "same" padding: output j sits on input 2j, so 0 overall.
        self.offset = 0.0
        _init_weights(self)

    def forward(self, x: Tensor) -> Tensor:
        return self.stages(self.stem(x))


# --------------------------------------------------------------------------------------------- registry

TRUNKS: dict[str, Callable[..., Trunk]] = {
    "fast": FastTrunk,
    "densenet121": densenet121,
    "densenet169": densenet169,
    "densenet201": densenet201,
}
"""Trunk factories by name; each takes ``attention``, ``reduction``, ``in_channels``, ``norm`` and
``attention_at`` keywords."""


def make_trunk(name: str, **kw: object) -> Trunk:
    """Build the trunk registered as ``name`` with keyword arguments ``kw``."""
    if name not in TRUNKS:
        raise ValueError(f"unknown trunk {name!r}; expected one of {sorted(TRUNKS)}")
    return TRUNKS[name](**kw)


# ------------------------------------------------------------------------------------ ImageNet weights

# torchvision's remapping of pre-0.4 checkpoints: "denselayer1.norm.1.weight" → "denselayer1.norm1.weight".
_OLD_KEY = re.compile(
    r"^(.*denselayer\d+\.(?:norm|relu|conv))\.((?:[12])\.(?:weight|bias|running_mean|running_var))$"
)


@dataclass(frozen=True)
class WeightLoadReport:
    """What :func:`load_imagenet_weights` did."""

    path: str
    loaded: int
    """Tensors copied into ``trunk.features``."""
    ignored: tuple[str, ...]
    """Keys of the file that belong to the classifier, not to ``features``."""


def _list(keys: list[str], limit: int = 8) -> str:
    more = f" … (+{len(keys) - limit} more)" if len(keys) > limit else ""
    return ", ".join(keys[:limit]) + more


def load_imagenet_weights(trunk: Trunk, path: str | Path) -> WeightLoadReport:
    """Load a torchvision DenseNet state-dict file (``torch.save(model.state_dict())``) into ``trunk.features``.

    Accepts full-model keys (``features.conv0.weight``, ``classifier.*`` ignored), features-only keys
    (``conv0.weight``) and pre-0.4 keys (``norm.1.weight``). Every ``features`` tensor must be present with
    the right shape (``num_batches_tracked`` may be absent, as in old files); CBAM weights are untouched.
    """
    path = Path(path)
    features = getattr(trunk, "features", None)
    if not isinstance(trunk, DenseNetTrunk) or not isinstance(features, nn.Module):
        raise ValueError(f"ImageNet weights load into a DenseNet trunk only, got {type(trunk).__name__}")
    if trunk.norm != "batch":
        raise ValueError(
            f"ImageNet weights are BatchNorm weights; the trunk has norm={trunk.norm!r} (set network.norm=batch)"
        )
    if not path.is_file():
        raise FileNotFoundError(f"no weight file at {path}")
    state = torch.load(path, map_location="cpu", weights_only=True)
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
        raise ValueError(f"{path} does not hold a state dict of tensors")

    mapped: dict[str, Tensor] = {}
    ignored: list[str] = []
    for key, value in state.items():
        new = key.removeprefix("module.")
        match = _OLD_KEY.match(new)
        if match:
            new = match.group(1) + match.group(2)
        if new.startswith("classifier."):
            ignored.append(key)
            continue
        mapped[new.removeprefix("features.")] = value

    expected = features.state_dict()
    missing = [k for k in expected if k not in mapped and not k.endswith("num_batches_tracked")]
    unexpected = [k for k in mapped if k not in expected]
    wrong = [
        f"{k} {tuple(mapped[k].shape)} vs {tuple(v.shape)}"
        for k, v in expected.items()
        if k in mapped and mapped[k].shape != v.shape
    ]
    if missing or unexpected or wrong:
        problems = []
        if missing:
            problems.append(f"missing {len(missing)}: {_list(missing)}")
        if unexpected:
            problems.append(f"unexpected {len(unexpected)}: {_list(unexpected)}")
        if wrong:
            problems.append(f"shape mismatch (file vs trunk) {len(wrong)}: {_list(wrong)}")
        raise ValueError(
            f"{path} does not match this {type(trunk).__name__} ({trunk.out_channels} channels): "
            + "; ".join(problems)
        )
    result = features.load_state_dict(mapped, strict=False)
    # Only num_batches_tracked can be missing here; anything else would be a bug in the checks above.
    assert all(k.endswith("num_batches_tracked") for k in result.missing_keys), result
    return WeightLoadReport(path=str(path), loaded=len(mapped), ignored=tuple(ignored))
