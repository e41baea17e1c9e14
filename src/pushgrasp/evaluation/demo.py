"""``pushgrasp demo``: the shipped model clears a random table in the simulator, with pictures.

The newcomer's first job. It loads a trained model (``default``: the one shipped in the package), drops
10 objects at random (the clutter protocol's scenes, so trial ``i`` of seed ``s`` is the scene
``pushgrasp evaluate --protocol clutter --seed s`` meets at trial ``i``), lets the model act greedily for
at most 30 actions per table, and writes to ``OUT`` (default ``./pushgrasp-demo/``):

- ``episode.gif`` (and ``episode-<i>.gif`` for further tables): the heightmaps with each action drawn;
- ``qmaps/step-NN.png``: for each decision of the first table, the push and grasp Q-maps (best rotation
  per pixel) over the heightmap, the chosen action marked;
- ``result.json``: the evaluation result document (``pushgrasp evaluate``'s format).

It prints the metrics table (completion, grasp success, action efficiency) at the end; a progress bar
counts actions on stderr.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from tqdm import tqdm

from pushgrasp.agents.policy import Action
from pushgrasp.agents.rollout import EpisodeStats
from pushgrasp.evaluation.evaluate import make_policy_env, run_trial, save_qmap_pictures
from pushgrasp.evaluation.pictures import save_gif
from pushgrasp.evaluation.protocols import EvalSettings, make_plan
from pushgrasp.evaluation.report import build_result
from pushgrasp.io import atomic_write_json
from pushgrasp.numerics import check_precision
from pushgrasp.runs.loading import load_policy


@dataclass(frozen=True)
class DemoConfig:
    """One demo run."""

    checkpoint: str = "default"
    """A shipped model by name, a pretrained file, or a training checkpoint / run directory."""
    out: str = "pushgrasp-demo"
    """Output folder for the GIF(s), Q-map pictures and result JSON."""
    tables: int = 1
    """Tables to clear, one after the other (pictures: a GIF each; Q-maps of the first)."""
    objects: int = 10
    object_set: str | None = None
    """Objects by set name; ``None``: the set the model was trained on (``blocks``), else ``blocks``."""
    max_actions: int = 30
    seed: int = 0
    torch_threads: int | None = None
    precision: str | None = None
    """The network's precision (``fp32``, ``bf16``, ``auto``); ``None``: fp32 if saved so, else auto."""
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("tables", "objects", "max_actions"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not 1 <= self.objects <= 30:
            raise ValueError(f"objects must be 1..30, got {self.objects}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        if self.precision is not None:
            check_precision(self.precision)
        if self.torch_threads is not None and (
            isinstance(self.torch_threads, bool) or self.torch_threads < 1
        ):
            raise ValueError(f"torch_threads must be an integer >= 1, got {self.torch_threads!r}")


@dataclass(frozen=True)
class DemoResult:
    result: dict[str, Any]
    """The evaluation result document of the tables cleared."""
    gifs: list[Path]
    qmaps: list[Path]
    result_path: Path


def run_demo(config: DemoConfig) -> DemoResult:
    """Clear ``config.tables`` random tables with the model; write pictures and the result to ``config.out``."""
    if config.torch_threads is not None:
        torch.set_num_threads(config.torch_threads)
    policy = load_policy(config.checkpoint, precision=config.precision)
    defaults = policy.env_defaults
    object_set = config.object_set or defaults.get("object_set") or "blocks"
    plan = make_plan(  # checks the object set before a simulator starts or a file is written
        EvalSettings(
            protocol="clutter",
            trials=config.tables,
            objects=config.objects,
            seed=config.seed,
            object_set=object_set,
            max_actions=config.max_actions,
        )
    )
    env = make_policy_env(plan, policy)
    out = Path(config.out)
    out.mkdir(parents=True, exist_ok=True)
    qmap_dir = out / "qmaps"
    for stale in [*qmap_dir.glob("step-*.png"), *out.glob("episode-*.gif")]:  # an earlier, longer demo's
        stale.unlink()
    trials: list[EpisodeStats] = []
    gifs: list[Path] = []
    bar = tqdm(
        total=config.tables * config.max_actions,
        desc="clearing the table",
        unit="action",
        file=sys.stderr,
        disable=not config.progress,
        leave=False,
    )

    def on_step(action: Action, _obs: Any, _reward: float, info: dict[str, Any]) -> None:
        bar.update(1)
        outcome = "ok" if action.primitive == 0 or info["grasp_success"] else "missed"
        bar.set_postfix(
            last=f"{'grasp' if action.primitive == 1 else 'push'} {outcome}", left=info["objects_left"]
        )

    try:
        for number, trial in enumerate(plan.trials):
            frames: list = []
            qmaps: list | None = [] if number == 0 else None
            stats = run_trial(env, policy, trial, frames=frames, qmaps=qmaps, on_step=on_step)
            if qmaps:
                save_qmap_pictures(qmaps, qmap_dir)
            # a cleared table ends early: the bar's total shrinks to what is left, rather than jumping ahead
            bar.total = bar.n + (config.tables - number - 1) * config.max_actions
            bar.refresh()
            trials.append(stats)
            name = "episode.gif" if number == 0 else f"episode-{number + 1}.gif"
            gifs.append(save_gif(frames, out / name))
    finally:
        bar.close()
        env.close()
    result = build_result("clutter", policy.name, config.checkpoint, config.seed, trials, plan.groups)
    result_path = atomic_write_json(out / "result.json", result, allow_nan=False)
    return DemoResult(result, gifs, sorted(qmap_dir.glob("step-*.png")), result_path)
