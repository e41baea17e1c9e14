"""Building a training config: the presets, the agent variant, overrides — what ``pushgrasp train`` does.

:data:`PRESETS` (``paper``, ``cpu``, ``fast``) are the starting points; :func:`make_config` goes preset
(:func:`preset`) → agent variant (:func:`with_agent_variant`, which sets what the variant fixes) →
overrides (:func:`apply_overrides`) → ``--iterations`` / ``--seed``. :func:`export_presets` writes the
repository's ``configs/*.json``. The typed sections, their parsing and JSON form live in
:mod:`pushgrasp.config.schema` (this module builds on it; it does not import this one).
"""

from __future__ import annotations

import typing
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from pushgrasp.agents.medqn import MEDQN_VARIANTS, MEDQNConfig, medqn_config
from pushgrasp.config.schema import (
    ConfigError,
    ReplayConfig,
    TrainConfig,
    TrainingConfig,
    key_table,
    load_config,
    parse_overrides,
    save_config,
    with_updates,
)
from pushgrasp.models.qnetwork import QNetworkConfig
from pushgrasp.sim.settings import EnvConfig

__all__ = [
    "PRESETS",
    "apply_overrides",
    "describe_keys",
    "export_presets",
    "make_config",
    "preset",
    "with_agent_variant",
]


_CPU_EXPLORATION: dict[str, typing.Any] = {
    "epsilon_action": "occupied",
    "epsilon_start": 0.5,
    "epsilon_end": 0.1,
    "epsilon_decay_fraction": 0.25,
}
"""ε of the CPU presets: a random primitive and rotation on a random occupied cell, from 0.5 to VPG's floor
0.1 over the first quarter of the run. VPG's ε, which only picks the primitive at its argmax, never explores
space; the paper's 0.99 spends most of a short CPU run acting at random."""


def _paper() -> TrainConfig:
    network = QNetworkConfig(trunk="densenet121", rotations=16, zoom=2, precision="fp32")
    return TrainConfig(
        preset="paper",
        env=EnvConfig(resolution=0.002),
        network=network,
        # The paper's ε (0.99 → 0.01), over 80 % of the run, on occupied cells.
        agent=MEDQNConfig(network=network, epsilon_action="occupied", epsilon_decay_fraction=0.8),
        replay=ReplayConfig(capacity=580_000, beta_steps=5_000),
        training=TrainingConfig(
            iterations=10_000, learning_starts=5000, checkpoint_every=500, device="auto", eval_every=0
        ),
    )


def _cpu() -> TrainConfig:
    network = QNetworkConfig(trunk="densenet121", precision="auto", channels_last=True)
    return TrainConfig(
        preset="cpu",
        env=EnvConfig(resolution=0.004),
        network=network,
        agent=MEDQNConfig(network=network, **_CPU_EXPLORATION),
        replay=ReplayConfig(capacity=20_000, beta_steps=4000),
        training=TrainingConfig(iterations=4000, learning_starts=200, checkpoint_every=100),
    )


def _fast() -> TrainConfig:
    # Measured on 10-block clutter, 1,000 iterations, seed 1 (BENCHMARKS.md "ME-DQN learning curve"):
    # the default stride-16 fast trunk at lr 1e-4 with uniform ε-actions plateaued near 30 % grasp success;
    # a stride-8 trunk (3.2 cm feature cells at 4 mm, as VPG's 3.2 cm at 1 mm × stride 32), lr 1e-3 and
    # ε that only picks the primitive (VPG's) reached ~75 % in the same budget.
    # precision "auto": bf16 where the CPU computes it natively (AVX-512 BF16 / AMX: 2.4-2.5× faster than fp32),
    # fp32 elsewhere (on an AVX2-only CPU bf16 is emulated: 7.1-7.8× slower; BENCHMARKS.md "Learning").
    # widths 16/32/64: a decision is 5.2 GFLOP instead of 20.1 at widths 32/64/128 (16 rotations through
    # both trunks), a training step 24.5 instead of 94.1 (the soft double target's four 16-rotation passes), an
    # iteration ×2.2 cheaper on one thread of a 2-core AVX2 CPU. Their learning against the wide trunks' (3 seeds
    # × 2,000 iterations each, clutter-10 at 30 trials): 93.8 ± 2.7 % grasp success against 95.2 ± 1.4, within the
    # wide range (BENCHMARKS.md, "A cheaper learning iteration"). Rotating the trunks' features instead of their input
    # (network.rotate="features") costs less still but learned far slower: the network is no longer
    # rotation-equivariant.
    # attention_at "branch" (CBAM on each residual branch, as the paper and Woo et al.) and a 3 x 3 median over
    # the depth: with the camouflage look below, three seeds of three learned, where CBAM on the stage output
    # closed its spatial gate over depth on some seeds (BENCHMARKS.md, "Why some seeds do not learn"); the
    # branch attention costs x1.04 a training step.
    network = QNetworkConfig(
        trunk="fast",
        precision="auto",
        channels_last=True,
        trunk_kwargs={"widths": (16, 32, 64), "blocks": (1, 2)},
        attention_at="branch",
        depth_median=3,
    )
    return TrainConfig(
        preset="fast",
        # 30 % generated arrangements (packs, rows at the edge, blocks side by side, and in 4 of 9 tight packs
        # wider than the stroke: 13 % of all scenes): scenes where a push can pay, which random drops of 10
        # blocks almost never are.
        # appearance "camouflage": table, objects' colours, light, camera error, D435-like depth, mass and
        # friction drawn per episode, in a drifted cell's ranges, one object in five the table's colour. With the
        # network above, three seeds x 2,500 iterations against "randomized"'s three: held-out looks wood,
        # dark, bright-specular, noisy-depth, camera-off cleared 60, 59, 59, 57, 57 of 60 tables (against 60,
        # 60, 58, 36, 57 at 2,000 iterations), clutter-10 argmax grasp success 74.1 % (72.8), VPG's cases 100 % completion, the
        # depth-only block grasped by all three, by a rule written before the seeds started; on 50 more tables
        # a look, noisy-depth and camera-off still cost about 7 points of grasp success (BENCHMARKS.md,
        # "Objects the table's colour").
        env=EnvConfig(resolution=0.004, arranged_fraction=0.3, min_objects=1, appearance="camouflage"),
        network=network,
        # lr 1e-3 falling to the paper's 1e-4 over the run: at a constant 1e-3 one seed of four ended at 72 %
        # (argmax) and a 4,000-iteration run's validation fell from 80 % to 62 %; with the decay the five
        # seeds ended at 84.7-94.4 % (argmax) and that run's validation rose (BENCHMARKS.md, "The learning rate falls over the run").
        # action_mask "occupied" (grasps on objects, pushes near them): on seeds 2-5 every final checkpoint
        # reached 91.4-95.4 % argmax grasp success and >= 96.7 % completion, where the decay alone gave
        # 84.7-94.4 % and 90 % (BENCHMARKS.md, "The action set"); with env.object_set=mixed-train too it
        # gained nothing, so the objects stay VPG's blocks.
        agent=MEDQNConfig(network=network, lr=1e-3, lr_end=1e-4, action_mask="occupied", **_CPU_EXPLORATION),
        replay=ReplayConfig(capacity=20_000, beta_steps=1000),
        training=TrainingConfig(
            iterations=1000, learning_starts=100, checkpoint_every=100, eval_every=250, eval_episodes=2
        ),
    )


PRESETS: dict[str, typing.Callable[[], TrainConfig]] = {"paper": _paper, "cpu": _cpu, "fast": _fast}
"""Named starting points. ``paper``: DenseNet-121 at 224² (2 mm) zoomed ×2 onto a 640 canvas as VPG,
fp32, 16 rotations, capacity 580,000, learning starts 5,000 — for a GPU. ``cpu``: DenseNet-121 at 112²
(4 mm), channels_last, bf16 where the CPU computes it natively (``precision="auto"``). ``fast``: the small
residual trunk (widths 16/32/64, blocks 1/2: stride 8) at 112², the same numerics, trained on 30 % generated
arrangements in randomised looks and physics (``env.appearance="camouflage"``), CBAM on the residual branches and
a 3 × 3 median over the depth, lr 1e-3 → 1e-4 over the run, actions on and near objects
(``agent.action_mask="occupied"``).
All use GroupNorm (``network.norm``). The CPU presets keep 20,000 transitions and start learning after 200 / 100; their ε
(``_CPU_EXPLORATION``) falls from 0.5 to 0.1 over the first 25 % of the run, on occupied cells. The paper
preset's ε falls from 0.99 to 0.01 over the first 80 % (the paper: "gradually"). Exported copies:
``configs/*.json`` (:func:`export_presets`)."""


def preset(name: str) -> TrainConfig:
    """The preset called ``name``, or the config in the JSON file ``name`` (a path ending in ``.json``)."""
    if name.endswith(".json"):
        return load_config(name)
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; expected one of {sorted(PRESETS)} or a .json file")
    return PRESETS[name]()


def with_agent_variant(config: TrainConfig, name: str) -> TrainConfig:
    """``config`` with agent variant ``name``: every field the variant fixes comes from
    ``MEDQN_VARIANTS[name]``, each group to its part — ``network_overrides`` (attention, dueling, …) to the
    network and ``agent_overrides`` (η, γ, optimizer, …) to the agent (both through ``medqn_config``), the
    loop fields ``reward``, ``replay_mode``, ``train_on_current`` and ``heightmap_source`` (where given) to
    ``env.reward``, ``replay.mode``, ``training.train_on_current`` and ``env.heightmap_source``; everything
    else (trunk, rotations, precision, ε decay steps, capacity, …) is kept."""
    if name not in MEDQN_VARIANTS:
        raise ConfigError(f"unknown agent {name!r}; expected one of {sorted(MEDQN_VARIANTS)}")
    variant = MEDQN_VARIANTS[name]
    fixed = set(variant.agent_overrides) | {"network"}
    kept = {f.name: getattr(config.agent, f.name) for f in fields(MEDQNConfig) if f.name not in fixed}
    previous = MEDQN_VARIANTS.get(config.agent_name)
    network = config.network
    if previous is not None:
        # What the previous variant fixed and this one leaves to the preset goes back to the preset's value.
        base = None
        for key in set(previous.agent_overrides) - fixed:
            base = base or preset(config.preset)
            kept[key] = getattr(base.agent, key)
        for key in set(previous.network_overrides) - set(variant.network_overrides):
            base = base or preset(config.preset)
            network = replace(network, **{key: getattr(base.network, key)})
    agent = medqn_config(name, network=network, **kept)
    heightmap = variant.heightmap_source
    if heightmap is None:  # the preset's, unless the config's is the previous variant's own
        fixed_before = previous is not None and previous.heightmap_source is not None
        heightmap = (
            preset(config.preset).env.heightmap_source if fixed_before else config.env.heightmap_source
        )
    return replace(
        config,
        agent_name=name,
        network=agent.network,
        agent=agent,
        env=replace(config.env, reward=variant.reward, heightmap_source=heightmap),
        replay=replace(config.replay, mode=variant.replay_mode),
        training=replace(config.training, train_on_current=variant.train_on_current),
    )


def apply_overrides(config: TrainConfig, overrides: list[str] | dict[str, Any]) -> TrainConfig:
    """``config`` with each ``key=value`` (or mapping entry) applied; validates every key and value first.

    Raises :class:`~pushgrasp.config.schema.ConfigError` for an unknown key or a value of the wrong type,
    and ``ValueError`` (from the sections' checks) for a value out of range; nothing is applied then. An
    ``agent_name`` that changes switches the variant (:func:`with_agent_variant`) before the other keys."""
    updates = parse_overrides(overrides)
    top = updates.get(None, {})
    if "agent_name" in top and top["agent_name"] != config.agent_name:
        config = with_agent_variant(config, top.pop("agent_name"))
    return with_updates(config, updates)


def with_trunk(config: TrainConfig, trunk: str) -> TrainConfig:
    """``config`` with another trunk, the one change Table 2 makes: ``config``'s network with ``trunk`` at its
    own defaults (no ``trunk_kwargs``: the ``cpu`` preset's DenseNet settings) and everything else as it was (the
    attention's place, the depth median, numerics); ``config``'s own trunk keeps its network as it is."""
    if trunk == config.network.trunk:
        return config
    # TrainConfig keeps agent.network equal to the network section itself
    return replace(config, network=replace(config.network, trunk=trunk, trunk_kwargs={}))


def make_config(
    preset_name: str = "fast",
    agent: str | None = None,
    overrides: list[str] | dict[str, Any] | None = None,
    iterations: int | None = None,
    seed: int | None = None,
    trunk: str | None = None,
) -> TrainConfig:
    """Preset → trunk (:func:`with_trunk`) → agent variant → overrides → ``--iterations`` / ``--seed``: what
    ``pushgrasp train`` builds (and a study's Table 2 runs, with ``trunk``)."""
    config = preset(preset_name)
    if trunk is not None:
        config = with_trunk(config, trunk)
    if agent is not None:
        config = with_agent_variant(config, agent)
    config = apply_overrides(config, overrides or [])
    extra = {}
    if iterations is not None:
        extra["training.iterations"] = iterations
    if seed is not None:
        extra["training.seed"] = seed
    return apply_overrides(config, extra) if extra else config


def describe_keys(config: TrainConfig | None = None) -> str:
    """A table of every key: type, current value (of ``config``, default the ``fast`` preset), docstring."""
    return key_table(config or preset("fast"))


def export_presets(directory: str | Path) -> list[Path]:
    """Write every preset as ``DIRECTORY/<name>.json`` (the repository's ``configs/`` holds these copies;
    a test checks that they match the code)."""
    return [save_config(make(), Path(directory) / f"{name}.json") for name, make in PRESETS.items()]
