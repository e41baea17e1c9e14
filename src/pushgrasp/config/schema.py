"""The training configuration: nested, typed, frozen dataclasses; ``section.key=value`` parsing; JSON.

``TrainConfig`` has six sections — ``env`` (:class:`EnvConfig`), ``network``
(:class:`~pushgrasp.models.QNetworkConfig`), ``agent`` (:class:`~pushgrasp.agents.medqn.MEDQNConfig`,
whose own ``network`` field is kept equal to the ``network`` section and not listed as a key), ``replay``
(:class:`ReplayConfig`), ``training`` (:class:`TrainingConfig`) and ``distributed``
(:class:`DistributedConfig`) — plus the agent variant's name (the sections of the trainer's own live in
:mod:`pushgrasp.config.sections`).
Every field has a docstring; :func:`key_table` lists them (``pushgrasp train --list-keys``).

A config is built (:mod:`pushgrasp.config.presets`) as: preset (``PRESETS``) → agent variant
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
from pushgrasp.checks import one_of
from pushgrasp.config.sections import DistributedConfig, ReplayConfig, TrainingConfig
from pushgrasp.io import atomic_write_json, check_writable
from pushgrasp.models.qnetwork import QNetworkConfig
from pushgrasp.sim.settings import EnvConfig

__all__ = [
    "CONFIG_FORMAT",
    "SECTIONS",
    "ConfigError",
    "DistributedConfig",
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


class ConfigError(ValueError):
    """A bad preset name, override key or value; the message lists what would be valid."""


@dataclass(frozen=True)
class TrainConfig:
    """Everything a training run is built from; saved as ``config.json`` in its run directory."""

    preset: str = "custom"
    """The preset this config started from (informational)."""
    agent_name: str = "medqn"
    """Agent variant, a name of ``pushgrasp.agents.medqn.MEDQN_VARIANTS``. Set with ``--agent``, which also
    sets what the variant fixes (:func:`with_agent_variant`)."""
    env: EnvConfig = field(default_factory=EnvConfig)
    network: QNetworkConfig = field(default_factory=QNetworkConfig)
    agent: MEDQNConfig = field(default_factory=MEDQNConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    training: TrainingConfig = field(default_factory=TrainingConfig)
    distributed: DistributedConfig = field(default_factory=DistributedConfig)

    def __post_init__(self) -> None:
        one_of("agent_name", self.agent_name, sorted(MEDQN_VARIANTS))
        if self.agent.network != self.network:  # one source of truth: the network section
            object.__setattr__(self, "agent", replace(self.agent, network=self.network))

    @property
    def heightmap_shape(self) -> tuple[int, int]:
        return self.env.heightmap_shape

    def check_names(self) -> None:
        """Check the names that registries resolve (robot, object set, reward, scene, trunk) before any
        work starts; raises ``ValueError`` listing the valid ones."""
        from pushgrasp.models.trunks import TRUNKS
        from pushgrasp.sim.appearance import APPEARANCES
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
            ("env.appearance", self.env.appearance, list(APPEARANCES)),
            ("network.trunk", self.network.trunk, TRUNKS),
        ]
        for key, value, valid in checks:
            one_of(key, value, sorted(valid))

    def check_learning(self) -> None:
        """``ValueError`` for a learned run that could never take a gradient step — its replay keeps fewer
        transitions than learning waits for, or than one batch — or whose ``replay.directory`` cannot be
        written."""
        if self.replay.directory:
            check_writable(self.replay.directory, "replay.directory", directory=True)
        need = max(self.training.learning_starts, self.agent.batch_size)
        if self.replay.capacity < need:
            which = (
                "training.learning_starts" if need == self.training.learning_starts else "agent.batch_size"
            )
            raise ValueError(
                f"replay.capacity={self.replay.capacity} keeps fewer transitions than {which}={need}: "
                f"learning would never start; set replay.capacity >= {need}"
            )


SECTIONS: dict[str, type] = {
    "env": EnvConfig,
    "network": QNetworkConfig,
    "agent": MEDQNConfig,
    "replay": ReplayConfig,
    "training": TrainingConfig,
    "distributed": DistributedConfig,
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
    :mod:`pushgrasp.config.presets` defaults ``config`` to the ``fast`` preset)."""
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
    if annotation is int or annotation is float:
        # A float key takes an int too; neither takes a bool.
        if isinstance(value, int | annotation) and not isinstance(value, bool):
            return annotation(value)
        if isinstance(value, str):
            try:
                return annotation(value)
            except ValueError:
                pass
        raise ConfigError(f"{key}: expected {'an int' if annotation is int else 'a float'}, got {value!r}")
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
            distributed=DistributedConfig(**sections["distributed"]),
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
