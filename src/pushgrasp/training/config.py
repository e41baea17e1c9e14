"""The training configuration: nested, typed, frozen dataclasses; ``section.key=value`` parsing; JSON.

``TrainConfig`` has five sections — ``env`` (:class:`EnvConfig`), ``network``
(:class:`~pushgrasp.models.QNetworkConfig`), ``agent`` (:class:`~pushgrasp.agents.medqn.MEDQNConfig`,
whose own ``network`` field is kept equal to the ``network`` section and not listed as a key), ``replay``
(:class:`ReplayConfig`) and ``training`` (:class:`TrainingConfig`) — plus the agent variant's name.
Every field has a docstring; :func:`key_table` lists them (``pushgrasp train --list-keys``).

A config is built (:mod:`pushgrasp.training.presets`) as: preset (``PRESETS``) → agent variant
(``with_agent_variant``, which sets what the ablation fixes: attention, dueling, η, double) → overrides
(``apply_overrides``: :func:`parse_overrides`, then :func:`with_updates`), and is saved as ``config.json``
in the run directory (:func:`config_to_dict` / :func:`config_from_dict` round-trip).
"""

from __future__ import annotations

import ast
import difflib
import inspect
import json
import textwrap
import types
import typing
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from pushgrasp.agents.medqn import MEDQN_VARIANTS, MEDQNConfig
from pushgrasp.checks import int_at_least
from pushgrasp.geometry.workspace import Workspace
from pushgrasp.io import atomic_write_json
from pushgrasp.models.qnetwork import QNetworkConfig
from pushgrasp.replay import DEPTH_DTYPES, PRIORITY_MODES

__all__ = [
    "CONFIG_FORMAT",
    "SECTIONS",
    "ConfigError",
    "EnvConfig",
    "ReplayConfig",
    "TrainConfig",
    "TrainingConfig",
    "config_from_dict",
    "config_to_dict",
    "key_table",
    "load_config",
    "parse_override",
    "parse_overrides",
    "save_config",
    "valid_keys",
    "with_updates",
]

CONFIG_FORMAT = "pushgrasp.train-config/1"
DEVICES = ("cpu", "cuda", "auto")


class ConfigError(ValueError):
    """A bad preset name, override key or value; the message lists what would be valid."""


@dataclass(frozen=True)
class EnvConfig:
    """The simulated work cell the agent trains in (``pushgrasp.sim.env.PushGraspEnv`` arguments)."""

    robot: str = "floating"
    """Robot by name (``floating`` gripper, fast; or ``ur5``)."""
    object_set: str = "blocks"
    """Object set by name (``blocks``: VPG's toy blocks)."""
    scene: str = "random"
    """Scene kind: ``random`` clutter of mixed shapes (``same``: one shape; ``different``); ``arranged``
    (or ``arranged-<kind>``, ``pushgrasp.sim.arranged.ARRANGEMENTS``) generated arrangements only."""
    num_objects: int = 10
    """Objects dropped per scene (paper: 10)."""
    resolution: float = 0.002
    """Heightmap cell in metres: 0.002 → 224×224 (paper), 0.004 → 112×112."""
    max_actions: int = 10
    """Actions before a training episode is cut off (truncated, still bootstrapped). The paper performs
    "a maximum of 10 operations in each scenario" in training; VPG instead resets only when the table is
    clear (or nothing changes for a while). Here an episode ends when the table is clear (terminated) or
    after ``max_actions`` actions, whichever comes first."""
    reward: str = "paper"
    """Reward function by name (``paper``: Eq. 7 + 8; ``paper-multi``: −2 per step; ``paper-sparse``; ``vpg``)."""
    heightmap_source: str = "ortho"
    """``ortho``: one orthographic render (fast); ``camera``: the simulated RGB-D camera."""
    fresh_sim_per_episode: bool = True
    """Build a new simulator for every episode. PyBullet carries state across scene resets (measured: the
    same seed lays out a different scene depending on the episodes before it), so only a fresh build makes
    an episode a function of its seed — which exact resume needs. Costs ≈ 0.3 s per episode."""
    min_objects: int | None = None
    """If set, each training episode drops a number of objects drawn uniformly from ``min_objects`` …
    ``num_objects`` (a function of the episode's seed). Episodes that start at 10 objects and stop after
    ``max_actions`` rarely reach a sparse table, so a network of local features values one last block like
    a grasp in clutter (≈ 20 where at most 10 is possible); sparse scenes, and the exact targets of their
    final grasps, teach it the difference. ``None``: always ``num_objects``."""
    arranged_fraction: float = 0.0
    """Fraction of training episodes that are generated arranged scenes (tight packs, rows against the
    edge, blocks side by side: ``pushgrasp.sim.arranged``) instead of random drops, chosen per episode from
    the env's seeded RNG (so a scene stays a function of its episode seed). 0 keeps VPG's drops only."""

    def __post_init__(self) -> None:
        int_at_least("env.num_objects", self.num_objects, 1)
        if self.min_objects is not None:
            int_at_least("env.min_objects", self.min_objects, 1)
            if self.min_objects > self.num_objects:
                raise ValueError(
                    f"env.min_objects ({self.min_objects}) must not exceed env.num_objects ({self.num_objects})"
                )
        if not (
            isinstance(self.arranged_fraction, int | float)
            and not isinstance(self.arranged_fraction, bool)
            and 0.0 <= self.arranged_fraction <= 1.0
        ):
            raise ValueError(f"env.arranged_fraction must be in [0, 1], got {self.arranged_fraction!r}")
        if self.num_objects > 30:
            raise ValueError(f"env.num_objects must be in 1..30, got {self.num_objects}")
        int_at_least("env.max_actions", self.max_actions, 1)
        if not (isinstance(self.resolution, int | float) and 0 < self.resolution <= 0.05):
            raise ValueError(f"env.resolution must be in (0, 0.05] metres, got {self.resolution!r}")

    @property
    def heightmap_shape(self) -> tuple[int, int]:
        """(H, W) of the heightmaps at this resolution."""
        return Workspace(resolution=self.resolution).shape


@dataclass(frozen=True)
class ReplayConfig:
    """Prioritized experience replay (ME-DQN Eq. 5–6) on memory-mapped files."""

    capacity: int = 580_000
    """Transitions kept (paper: 580,000). Disk: ≈ 250 kB per transition at 224², 63 kB at 112² (sparse
    files, reserved up front)."""
    mode: str = "proportional"
    """``proportional`` (p = |δ| + ε) or ``rank`` (p = 1/rank)."""
    alpha: float = 0.6
    """Priority exponent α (0: uniform sampling)."""
    beta0: float = 0.4
    """Initial importance-sampling exponent β, annealed linearly to 1."""
    beta_steps: int = 100_000
    """Batches sampled over which β reaches 1."""
    eps: float = 1e-6
    """ε added to |δ| so no transition gets zero priority."""
    depth_dtype: str = "uint16"
    """Stored depth: ``uint16`` (0.1 mm units) or ``float16`` (metres)."""
    directory: str | None = None
    """Where the live replay files go; ``None``: ``RUN_DIR/replay``. Checkpoints copy them."""

    def __post_init__(self) -> None:
        int_at_least("replay.capacity", self.capacity, 1)
        int_at_least("replay.beta_steps", self.beta_steps, 0)
        if self.mode not in PRIORITY_MODES:
            raise ValueError(f"replay.mode must be one of {PRIORITY_MODES}, got {self.mode!r}")
        if self.depth_dtype not in DEPTH_DTYPES:
            raise ValueError(f"replay.depth_dtype must be one of {DEPTH_DTYPES}, got {self.depth_dtype!r}")


@dataclass(frozen=True)
class TrainingConfig:
    """The loop: how long, when learning starts, checkpoints, evaluation, device, logging."""

    iterations: int = 10_000
    """Total iterations (one iteration = one environment step, plus gradient steps once learning started);
    a resumed run continues up to this count. Paper: "10,000 epochs" (Sec. 4), curves over 4,000."""
    seed: int = 0
    """Seeds everything: network initialisation, scenes, exploration, replay sampling."""
    learning_starts: int = 5000
    """Transitions in the replay before the first gradient step (paper: 5,000)."""
    gradient_steps: int = 1
    """Gradient steps per iteration once learning has started, each on a batch of ``agent.batch_size``."""
    train_on_current: bool = False
    """Before those, one gradient step on the just-executed transition (VPG; set by the ``vpg`` variants),
    also from ``learning_starts`` on."""
    checkpoint_every: int = 100
    """Iterations between checkpoints (a killed run loses at most this many); 0: only at the end."""
    keep_checkpoints: int = 3
    """Newest checkpoints kept."""
    eval_every: int = 0
    """Iterations between evaluation hooks (default: greedy episodes on fixed seeds); 0: none."""
    eval_episodes: int = 2
    """Episodes per default evaluation."""
    eval_seed: int = 1_000_000
    """Seed of the default evaluation's scenes (the same scenes every time)."""
    eval_max_actions: int = 30
    """Action budget of an evaluation episode (the paper's test trials: 30)."""
    probe_every: int = 0
    """Iterations between runs of the value probe (``pushgrasp.training.probe``: greedy episodes on fixed
    sparse and cluttered scenes, max Q against the achieved discounted return by objects left), written to
    ``RUN_DIR/probe/iter-NNNNNN.json``; 0: never. ≈ 20 s each with the ``fast`` preset."""
    bound_targets: bool = True
    """Clamp each bootstrapped ``V(s′)`` into the return range the reward function and γ allow from
    ``s′``'s objects left (``sim.rewards.return_bounds``): no target above what any policy could collect."""
    device: str = "cpu"
    """``cpu``, ``cuda`` or ``auto`` (CUDA if available)."""
    torch_threads: int | None = None
    """``torch.set_num_threads`` for the run; ``None`` leaves torch's default."""
    deterministic: bool = True
    """``torch.use_deterministic_algorithms(True)`` (CUDA needs ``CUBLAS_WORKSPACE_CONFIG=:4096:8``)."""
    tensorboard: bool = True
    """Write TensorBoard scalars to ``RUN_DIR/tensorboard``."""
    init_from: str | None = None
    """Start the networks from these weights (a pretrained file, a checkpoint or run directory — anything
    ``--checkpoint`` takes): a fine-tune. Online and target networks are loaded; optimizer, replay,
    counters and schedules start fresh. ``None``: random initialisation."""

    def __post_init__(self) -> None:
        int_at_least("training.iterations", self.iterations, 1)
        int_at_least("training.seed", self.seed, 0)
        for name in ("learning_starts", "checkpoint_every", "eval_every", "eval_seed", "probe_every"):
            int_at_least(f"training.{name}", getattr(self, name), 0)
        for name in ("gradient_steps", "keep_checkpoints", "eval_episodes", "eval_max_actions"):
            int_at_least(f"training.{name}", getattr(self, name), 1)
        if self.device not in DEVICES:
            raise ValueError(f"training.device must be one of {DEVICES}, got {self.device!r}")
        if self.torch_threads is not None:
            int_at_least("training.torch_threads", self.torch_threads, 1)


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run is built from; saved as ``config.json`` in its run directory."""

    preset: str = "custom"
    """The preset this config started from (informational)."""
    agent_name: str = "medqn"
    """Agent variant (``pushgrasp.agents.medqn.MEDQN_VARIANTS``): medqn, medqn-noattention,
    medqn-noadvantage, dqn, medqn-auto, vpg, vpg-depth, grasp-only. Set with ``--agent``, which also sets
    what the variant fixes (:func:`with_agent_variant`)."""
    env: EnvConfig = field(default_factory=EnvConfig)
    network: QNetworkConfig = field(default_factory=QNetworkConfig)
    agent: MEDQNConfig = field(default_factory=MEDQNConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    training: TrainingConfig = field(default_factory=TrainingConfig)

    def __post_init__(self) -> None:
        if self.agent_name not in MEDQN_VARIANTS:
            raise ValueError(f"agent_name must be one of {sorted(MEDQN_VARIANTS)}, got {self.agent_name!r}")
        if self.agent.network != self.network:  # one source of truth: the network section
            object.__setattr__(self, "agent", replace(self.agent, network=self.network))

    @property
    def heightmap_shape(self) -> tuple[int, int]:
        return self.env.heightmap_shape

    def check_names(self) -> None:
        """Check the names that registries resolve (robot, object set, reward, scene, trunk) before any
        work starts; raises ``ValueError`` listing the valid ones."""
        from pushgrasp.models.trunks import TRUNKS
        from pushgrasp.sim.objects import OBJECT_SETS
        from pushgrasp.sim.rewards import REWARDS
        from pushgrasp.sim.robots import ROBOTS
        from pushgrasp.sim.workcell import HEIGHTMAP_SOURCES, SCENES

        checks = [
            ("env.robot", self.env.robot, ROBOTS),
            ("env.object_set", self.env.object_set, OBJECT_SETS),
            ("env.reward", self.env.reward, REWARDS),
            ("env.scene", self.env.scene, [s for s in SCENES if s != "case"]),
            ("env.heightmap_source", self.env.heightmap_source, HEIGHTMAP_SOURCES),
            ("network.trunk", self.network.trunk, TRUNKS),
        ]
        for key, value, valid in checks:
            if value not in valid:
                raise ValueError(f"{key} must be one of {sorted(valid)}, got {value!r}")


SECTIONS: dict[str, type] = {
    "env": EnvConfig,
    "network": QNetworkConfig,
    "agent": MEDQNConfig,
    "replay": ReplayConfig,
    "training": TrainingConfig,
}
"""Section name → dataclass; keys are ``section.field`` (``agent.network`` is not a key: use ``network.*``)."""
_TOP_LEVEL = ("preset", "agent_name")
_HIDDEN = {("agent", "network")}


# ------------------------------------------------------------------------------------- keys and their docs


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def valid_keys(section: str | None = None) -> list[str]:
    """Every overridable key (``section.field``), or those of one section."""
    names = [section] if section else list(SECTIONS)
    keys = [] if section else list(_TOP_LEVEL)
    for name in names:
        keys += [f"{name}.{f.name}" for f in fields(SECTIONS[name]) if (name, f.name) not in _HIDDEN]
    return keys


def _field_docs(cls: type) -> dict[str, str]:
    """Field docstrings (the string literal after each annotated field) read from the class's source."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    except (OSError, TypeError):
        return {}
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docs = {}
    for node, after in zip(body, [*body[1:], None]):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def _type_name(annotation: Any) -> str:
    if annotation is type(None):
        return "None"
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation).replace("typing.", "")


def key_table(config: TrainConfig) -> str:
    """A table of every key: type, current value (of ``config``), docstring (``describe_keys`` in
    :mod:`pushgrasp.training.presets` defaults ``config`` to the ``fast`` preset)."""
    lines = []
    top_docs = _field_docs(TrainConfig)
    for key in _TOP_LEVEL:
        lines.append(f"{key} (str) = {getattr(config, key)!r}\n    {top_docs.get(key, '')}")
    for section, cls in SECTIONS.items():
        docs, hints = _field_docs(cls), _hints(cls)
        for f in fields(cls):
            if (section, f.name) in _HIDDEN:
                continue
            value = getattr(getattr(config, section), f.name)
            doc = docs.get(f.name, "")
            lines.append(
                f"{section}.{f.name} ({_type_name(hints[f.name])}) = {value!r}"
                + (f"\n    {doc}" if doc else "")
            )
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------ value parsing

_TRUE = {"true", "yes", "on", "1"}
_FALSE = {"false", "no", "off", "0"}
_NONE = {"none", "null"}


def _convert(key: str, value: Any, annotation: Any) -> Any:
    """``value`` (a command-line string, or a JSON value) as type ``annotation``; ``ConfigError`` if not."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        if (value is None or (isinstance(value, str) and value.lower() in _NONE)) and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _convert(key, value, arg)
            except ConfigError as error:
                errors.append(str(error))
        raise ConfigError(f"{key}: expected {_type_name(annotation)}, got {value!r}")
    if annotation is Any:
        return json.loads(value) if isinstance(value, str) and value[:1] in "[{" else value
    if annotation is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in _TRUE | _FALSE:
            return value.lower() in _TRUE
        raise ConfigError(f"{key}: expected a bool (true/false), got {value!r}")
    if annotation is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        if isinstance(value, str):
            try:
                return int(value)
            except ValueError:
                pass
        raise ConfigError(f"{key}: expected an int, got {value!r}")
    if annotation is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if isinstance(value, str):
            try:
                return float(value)
            except ValueError:
                pass
        raise ConfigError(f"{key}: expected a float, got {value!r}")
    if annotation is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"{key}: expected a string, got {value!r}")
    if origin in (tuple, list, dict):
        if isinstance(value, str):
            try:
                value = json.loads(value)
            except json.JSONDecodeError:
                if origin is dict:
                    raise ConfigError(f"{key}: expected a JSON object, got {value!r}") from None
                value = [v for v in value.split(",") if v.strip()]  # "32,64,128" for a tuple
        if origin is dict:
            if not isinstance(value, dict):
                raise ConfigError(f"{key}: expected a JSON object, got {value!r}")
            # JSON has no tuples; the trunks are declared with them (e.g. the fast trunk's widths).
            return {str(k): tuple(v) if isinstance(v, list) else v for k, v in value.items()}
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: expected a list, got {value!r}")
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise ConfigError(f"{key}: expected {len(args)} values, got {value!r}")
            items = [_convert(key, v, a) for v, a in zip(value, args)]
        else:
            item_type = args[0] if args else Any
            items = [_convert(key, v, item_type) for v in value]
        return tuple(items) if origin is tuple else items
    raise ConfigError(f"{key}: values of type {_type_name(annotation)} cannot be set from the command line")


def _suggest(word: str, choices: list[str]) -> str:
    close = difflib.get_close_matches(word, choices, n=3)
    return f" (did you mean {', '.join(close)}?)" if close else ""


def parse_override(text: str) -> tuple[str, str]:
    """``"agent.lr=3e-4"`` → ``("agent.lr", "3e-4")``; ``ConfigError`` without an ``=``."""
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise ConfigError(f"override {text!r} must look like section.key=value, e.g. agent.lr=3e-4")
    return key.strip(), value.strip()


def _resolve(key: str) -> tuple[str | None, str, Any]:
    """(section, field, annotation) of ``key``; ``ConfigError`` listing valid keys if it names none."""
    if key in _TOP_LEVEL:
        return None, key, str
    section, dot, name = key.partition(".")
    if not dot or section not in SECTIONS:
        raise ConfigError(
            f"unknown config key {key!r}{_suggest(key, valid_keys())}; keys are section.field with "
            f"sections {list(SECTIONS)} (or {list(_TOP_LEVEL)}); valid keys: {', '.join(valid_keys())}"
        )
    cls = SECTIONS[section]
    names = [f.name for f in fields(cls) if (section, f.name) not in _HIDDEN]
    if name not in names:
        hint = " (set the network section instead: network.*)" if (section, name) in _HIDDEN else ""
        raise ConfigError(
            f"unknown config key {key!r}{hint}{_suggest(name, names)}; valid {section} keys: "
            + ", ".join(f"{section}.{n}" for n in names)
        )
    return section, name, _hints(cls)[name]


def parse_overrides(overrides: list[str] | dict[str, Any]) -> dict[str | None, dict[str, Any]]:
    """Each ``key=value`` (or mapping entry) checked and converted to its field's type, grouped by section
    (``None``: the top-level keys); :class:`ConfigError` for an unknown key or a value of the wrong type."""
    pairs = list(overrides.items()) if isinstance(overrides, dict) else [parse_override(o) for o in overrides]
    updates: dict[str | None, dict[str, Any]] = {}
    for key, raw in pairs:
        section, name, annotation = _resolve(key)
        updates.setdefault(section, {})[name] = _convert(key, raw, annotation)
    return updates


def with_updates(config: TrainConfig, updates: dict[str | None, dict[str, Any]]) -> TrainConfig:
    """``config`` with converted values (:func:`parse_overrides`) set as they are; an ``agent_name`` under
    ``None`` only renames (``presets.apply_overrides`` switches the variant first). ``ConfigError`` (from
    the sections' checks) for a value out of range."""
    top = updates.get(None, {})
    new_sections = {}
    for section, values in updates.items():
        if section is None:
            continue
        try:
            new_sections[section] = replace(getattr(config, section), **values)
        except ValueError as error:
            message = str(error)
            raise ConfigError(message if message.startswith(section) else f"{section}: {message}") from error
    network = new_sections.get("network", config.network)
    agent = new_sections.get("agent", config.agent)
    try:
        new_sections["agent"] = replace(agent, network=network)  # re-checks agent fields against the network
        return replace(config, **top, **new_sections)
    except ValueError as error:
        raise ConfigError(str(error)) from error


# ---------------------------------------------------------------------------------------- serialisation


def _plain(value: Any) -> Any:
    if is_dataclass(value):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    return value


def config_to_dict(config: TrainConfig) -> dict[str, Any]:
    """JSON-able form with a ``format`` tag; ``agent`` omits its copy of ``network``."""
    data = {"format": CONFIG_FORMAT, **_plain(config)}
    data["agent"].pop("network", None)
    return data


def _section_from_dict(section: str, values: Any) -> Any:
    if not isinstance(values, dict):
        raise ConfigError(f"config section {section!r} must be an object, got {values!r}")
    cls = SECTIONS[section]
    hints = _hints(cls)
    names = {f.name for f in fields(cls)} - {n for s, n in _HIDDEN if s == section}
    unknown = sorted(set(values) - names)
    if unknown:
        raise ConfigError(f"unknown {section} keys {unknown}; valid: {sorted(names)}")
    return {k: _convert(f"{section}.{k}", v, hints[k]) for k, v in values.items()}


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """Inverse of :func:`config_to_dict`; missing keys take the dataclass defaults, unknown ones fail."""
    data = dict(data)
    fmt = data.pop("format", CONFIG_FORMAT)
    if fmt != CONFIG_FORMAT:
        raise ConfigError(f"config format {fmt!r}, expected {CONFIG_FORMAT!r}")
    unknown = sorted(set(data) - set(SECTIONS) - set(_TOP_LEVEL))
    if unknown:
        raise ConfigError(f"unknown config entries {unknown}; expected {list(_TOP_LEVEL) + list(SECTIONS)}")
    try:
        sections = {s: _section_from_dict(s, data.get(s, {})) for s in SECTIONS}
        if "network" in data:  # written before network.norm existed: those networks had BatchNorm
            sections["network"].setdefault("norm", "batch")
        network = QNetworkConfig(**sections.pop("network"))
        return TrainConfig(
            **{k: data[k] for k in _TOP_LEVEL if k in data},
            env=EnvConfig(**sections["env"]),
            network=network,
            agent=MEDQNConfig(network=network, **sections["agent"]),
            replay=ReplayConfig(**sections["replay"]),
            training=TrainingConfig(**sections["training"]),
        )
    except (TypeError, ValueError) as error:
        raise ConfigError(f"invalid config: {error}") from error


def save_config(config: TrainConfig, path: str | Path) -> Path:
    """Write ``config`` as JSON (atomically)."""
    return atomic_write_json(path, config_to_dict(config))


def load_config(path: str | Path) -> TrainConfig:
    """Read a config written by :func:`save_config` (or an exported preset)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"config file {str(path)!r} does not exist") from None
    except json.JSONDecodeError as error:
        raise ConfigError(f"config file {str(path)!r} is not valid JSON: {error}") from error
    return config_from_dict(data)
