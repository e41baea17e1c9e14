"""The evaluation runner: a policy through every trial of a protocol, into one result document.

:func:`evaluate` builds the protocol's plan (every setting checked before a simulator starts), the
policy (``--agent`` by name, or a trained agent from ``--checkpoint`` via
:func:`pushgrasp.runs.loading.load_policy`, acting greedily), and a :class:`TrialRunner` (the policy
and one environment) that runs the trials in order (:func:`run_trial`, on the shared
:func:`pushgrasp.agents.rollout.run_episode`) with a progress bar on stderr — or, given Ray options
(``--workers``), one runner per Ray actor taking the trials as they come
(:func:`pushgrasp.distributed.pool.map_ordered`) — and returns the result of
:func:`pushgrasp.evaluation.report.build_result`, the trials in the plan's order either way.

Per trial, ``wall_seconds`` is the time spent deciding, executing primitives and rendering heightmaps;
the scene reset and picture making are excluded, so it measures the agent and robot, not the set-up;
``outcomes`` has one letter per action (push or grasp, grasp success, whether the scene changed, from the
environment's ``info``), from which VPG's rules are computed (:mod:`pushgrasp.evaluation.metrics`).
With ``save_pictures`` the first trial of each group is written as a GIF of heightmaps with the
actions drawn, and, for a policy with a ``q_maps(obs)`` method, the first trial's Q-maps as one PNG
per decision (the runner calls ``q_maps`` on the observation it has just passed to ``act``).
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable
from dataclasses import dataclass, fields
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from PIL import Image
from tqdm import tqdm

from pushgrasp.agents import POLICIES, make_policy
from pushgrasp.agents.policy import Action, Policy
from pushgrasp.agents.rollout import EpisodeStats, completion, grasp_success, run_episode
from pushgrasp.checks import one_of
from pushgrasp.distributed.pool import map_ordered
from pushgrasp.distributed.runtime import RayOptions
from pushgrasp.evaluation.metrics import vpg_session
from pushgrasp.evaluation.pictures import draw_action, label_frame, outcome_text
from pushgrasp.evaluation.protocols import EvalSettings, Plan, TrialSpec, make_plan
from pushgrasp.evaluation.qmaps import episode_gif, qmap_picture, save_picture
from pushgrasp.evaluation.report import build_result, group_of
from pushgrasp.geometry.workspace import Workspace, resolution_for_shape
from pushgrasp.numerics import check_precision
from pushgrasp.perception.action_masks import check_action_mask
from pushgrasp.perception.depth_filter import DEPTH_FILTERS, NO_FILTER
from pushgrasp.runs.loading import load_policy
from pushgrasp.runs.vpg_session import evaluate_py_cannot_read, write_vpg_session
from pushgrasp.sim.appearance import NOMINAL, get_appearance
from pushgrasp.sim.env import PushGraspEnv
from pushgrasp.sim.robots import ROBOTS
from pushgrasp.sim.settings import EnvConfig, env_from
from pushgrasp.sim.workcell import HEIGHTMAP_SOURCES


@dataclass(frozen=True)
class EvaluationConfig(EvalSettings):
    """One evaluation: the protocol's settings (:class:`EvalSettings`), then the agent, the simulator and the
    output options."""

    agent: str | None = None
    """``heuristic`` or ``random``; exactly one of ``agent`` and ``checkpoint``."""
    checkpoint: str | None = None
    """A checkpoint directory, a run directory (its newest verified checkpoint) or an agent state file."""
    robot: str | None = None
    """Robot by name; ``None``: the checkpoint's training robot, else ``floating``."""
    resolution: float | None = None
    """Heightmap cell in metres; ``None``: the checkpoint's, else 0.002."""
    heightmap: str | None = None
    """Heightmap source; ``None``: the checkpoint's, else ``ortho``."""
    device: str = "cpu"
    torch_threads: int | None = None
    """``torch.set_num_threads`` for a checkpoint's network; ``None`` leaves torch's default (on a shared
    2-core machine 1 thread is ~4× faster than 2 competing with another process)."""
    repeat_radius: float = 0.02
    """A checkpoint's policy skips actions within this many metres of those it already tried on an unchanged
    scene (:class:`GreedyAgentPolicy`); 0: the plain argmax."""
    action_mask: str | None = None
    """A checkpoint's action set (``MEDQNConfig.action_mask``); ``None``: the one it was trained with."""
    precision: str | None = None
    """A checkpoint's network precision (``fp32``, ``bf16``, ``auto``); ``None``: fp32 if saved so, else auto
    (``pushgrasp.runs.loading.loaded_precision``)."""
    appearance: str = NOMINAL
    """The work cell's appearance by name (:data:`pushgrasp.sim.appearance.APPEARANCES`): ``none`` the
    simulator's own; a held-out one (``wood``, ``dark``, …) to measure a policy's transfer. The result's
    ``protocol`` then reads ``PROTOCOL@APPEARANCE`` (``clutter@wood``)."""
    depth_filter: str | None = None
    """What each observation's depth goes through (:data:`pushgrasp.perception.depth_filter.DEPTH_FILTERS`);
    ``None``: the checkpoint's training run's, else ``none``. Any other than ``none`` is named in the result's
    ``protocol``: ``PROTOCOL[@APPEARANCE]+FILTER`` (``clutter@noisy-depth+median-level``)."""
    save_pictures: str | None = None
    vpg_logs: str | None = None
    """Also write the trials in VPG's session layout here (:func:`write_vpg_logs`), so VPG's ``evaluate.py``
    and ``plot.py`` read them."""
    progress: bool = True

    def settings(self) -> EvalSettings:
        """The protocol's settings alone."""
        return EvalSettings(**{f.name: getattr(self, f.name) for f in fields(EvalSettings)})


# ------------------------------------------------------------------------------------------ running


def make_env(
    plan: Plan,
    robot: str,
    resolution: float,
    num_rotations: int,
    heightmap: str,
    appearance: str = NOMINAL,
    depth_filter: str = NO_FILTER,
) -> PushGraspEnv:
    """The environment every trial of ``plan`` runs in (random drops unless a trial's reset options name
    its scene), in ``appearance``, its depth through ``depth_filter``."""
    spec = plan.env
    settings = EnvConfig(
        robot=robot,
        object_set=spec.object_set,
        scene="random",
        num_objects=spec.num_objects,
        resolution=resolution,
        max_actions=spec.max_actions,
        heightmap_source=heightmap,
        appearance=appearance,
        depth_filter=depth_filter,
    )
    return env_from(settings, num_rotations, mesh_dir=spec.mesh_dir)


def make_policy_env(plan: Plan, policy: Any, appearance: str = NOMINAL) -> PushGraspEnv:
    """:func:`make_env` with the settings a loaded policy brings (``env_defaults``: robot, resolution,
    heightmap source, depth filter; the resolution its heightmap shape implies when it says none), in
    ``appearance``."""
    defaults = policy.env_defaults
    resolution = defaults.get("resolution") or resolution_for_shape(policy.heightmap_shape)
    return make_env(
        plan,
        defaults.get("robot") or "floating",
        resolution,
        policy.num_rotations,
        defaults.get("heightmap") or "ortho",
        appearance,
        defaults.get("depth_filter") or NO_FILTER,
    )


def run_trial(
    env: Any,
    policy: Policy,
    trial: TrialSpec,
    frames: list[Image.Image] | None = None,
    qmaps: list[Image.Image] | None = None,
    on_step: Callable[[Action, dict[str, np.ndarray], float, dict[str, Any]], None] | None = None,
    on_decision: Callable[[int, dict[str, np.ndarray], Action], None] | None = None,
) -> EpisodeStats:
    """Run one trial of a plan (:func:`pushgrasp.agents.rollout.run_episode` from the trial's seeds and
    reset options).

    ``frames`` collects a picture per action (and the final heightmap); ``qmaps`` one Q-map picture per
    decision when the policy has ``q_maps`` (:func:`save_qmap_pictures` writes them); ``on_step(action, obs, reward, info)`` is called after
    each step (progress bars); ``on_decision(step, obs, action)`` after each decision, before it executes.
    """
    resolution = env.workspace.resolution
    q_maps_of = getattr(policy, "q_maps", None) if qmaps is not None else None

    def picture(step: int, obs: dict[str, np.ndarray], action: Action) -> None:
        if q_maps_of is not None:
            qmaps.append(qmap_picture(obs["color"], q_maps_of(obs), action, resolution))
        if frames is not None:
            frames.append(
                draw_action(
                    obs["color"],
                    action.primitive,
                    action.rotation,
                    action.row,
                    action.col,
                    resolution,
                    env.num_rotations,
                )
            )

    pictures = frames is not None or q_maps_of is not None

    def decided(step: int, obs: dict[str, np.ndarray], action: Action) -> None:
        if pictures:
            picture(step, obs, action)
        if on_decision is not None:
            on_decision(step, obs, action)

    def stepped(action: Action, obs: dict[str, np.ndarray], reward: float, info: dict[str, Any]) -> None:
        if frames:  # the frame of this decision learns how it went
            label_frame(frames[-1], outcome_text(len(frames), info))
        if on_step is not None:
            on_step(action, obs, reward, info)

    stats, obs = run_episode(
        env,
        policy,
        seed=trial.seed,
        options=trial.reset_options,
        policy_seed=trial.policy_seed,
        scene=trial.scene,
        on_decision=decided if pictures or on_decision is not None else None,
        on_step=stepped if frames is not None else on_step,
    )
    if frames is not None:
        color = obs["color"]
        last = Image.fromarray(color).resize((color.shape[1] * 2, color.shape[0] * 2), Image.NEAREST)
        left = stats.objects - stats.grasp_successes - stats.pushed_out
        frames.append(label_frame(last, f"end: {stats.grasp_successes} grasped, {left} left"))
    return stats


def save_qmap_pictures(pictures: list[Image.Image], directory: Path) -> list[Path]:
    """Write :func:`run_trial`'s Q-map pictures as ``directory/step-NN.png``."""
    return [
        save_picture(picture, directory / f"step-{step:02d}.png") for step, picture in enumerate(pictures)
    ]


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name)


@dataclass(frozen=True)
class Setup:
    """What the run needs besides the plan: the policy and the simulator settings it fixes."""

    policy: Policy
    robot: str
    resolution: float
    num_rotations: int
    heightmap: str
    appearance: str = NOMINAL
    depth_filter: str = NO_FILTER


def make_setup(config: EvaluationConfig, policy: Policy | None) -> Setup:
    """The policy and the simulator settings: the user's, else the checkpoint's training run's, else defaults."""
    if policy is None and config.checkpoint is not None:
        if config.torch_threads is not None:
            torch.set_num_threads(config.torch_threads)
        policy = load_policy(
            config.checkpoint,
            device=config.device,
            repeat_radius=config.repeat_radius,
            action_mask=config.action_mask,
            precision=config.precision,
        )
    defaults = dict(getattr(policy, "env_defaults", None) or {})
    robot = config.robot or defaults.get("robot") or "floating"
    heightmap = config.heightmap or defaults.get("heightmap") or "ortho"
    shape = getattr(policy, "heightmap_shape", None)
    if shape is not None:
        own = defaults.get("resolution") or resolution_for_shape(shape)
        resolution = config.resolution or own
        if Workspace(resolution=resolution).shape != tuple(shape):
            raise ValueError(
                f"resolution {resolution} gives {Workspace(resolution=resolution).shape} heightmaps, "
                f"the checkpoint's agent takes {tuple(shape)} (resolution {own:g})"
            )
    else:
        resolution = config.resolution or 0.002
    num_rotations = int(getattr(policy, "num_rotations", 16))
    if policy is None:
        policy = make_policy(config.agent, resolution=resolution, num_rotations=num_rotations)
    depth_filter = config.depth_filter or defaults.get("depth_filter") or NO_FILTER
    return Setup(policy, robot, resolution, num_rotations, heightmap, config.appearance, depth_filter)


def check_config(config: EvaluationConfig, policy_given: bool = False) -> None:
    """``ValueError`` for a bad agent, robot, resolution or heightmap choice."""
    if not policy_given and (config.agent is None) == (config.checkpoint is None):
        raise ValueError(f"give exactly one of agent ({' | '.join(POLICIES)}) and checkpoint")
    if config.agent is not None and config.agent not in POLICIES:
        raise ValueError(f"unknown agent {config.agent!r}; expected one of {tuple(POLICIES)}")
    if config.robot is not None and config.robot not in ROBOTS:
        raise ValueError(f"unknown robot {config.robot!r}; expected one of {sorted(ROBOTS)}")
    if config.torch_threads is not None and (
        isinstance(config.torch_threads, bool) or config.torch_threads < 1
    ):
        raise ValueError(f"torch_threads must be an integer >= 1, got {config.torch_threads!r}")
    if isinstance(config.repeat_radius, bool) or not config.repeat_radius >= 0:
        raise ValueError(f"repeat_radius must be >= 0 metres, got {config.repeat_radius!r}")
    if config.action_mask is not None:
        check_action_mask(config.action_mask)
    if config.precision is not None:
        check_precision(config.precision)
    if config.resolution is not None and not config.resolution > 0:
        raise ValueError(f"resolution must be > 0 metres, got {config.resolution}")
    if config.heightmap is not None:
        one_of("heightmap", config.heightmap, HEIGHTMAP_SOURCES)
    get_appearance(config.appearance)
    if config.depth_filter is not None:
        one_of("depth_filter", config.depth_filter, DEPTH_FILTERS)


@dataclass(frozen=True)
class TrialJob:
    """One trial of a plan and the pictures to make of it."""

    trial: TrialSpec
    frames: bool = False
    """A picture per action (the GIF of the first trial of each group)."""
    qmaps: bool = False
    """The Q-maps of each decision (the first trial, when the policy has them)."""


@dataclass(frozen=True)
class TrialOutput:
    """What a trial gives back: its statistics and the pictures its job asked for."""

    stats: EpisodeStats
    frames: list[Image.Image] | None = None
    qmaps: list[Image.Image] | None = None


class TrialRunner:
    """One process's side of an evaluation: the policy and the environment, built once, then any trial of
    the plan (in this process, or in a Ray actor: :func:`pushgrasp.distributed.pool.map_ordered`). A trial
    depends only on its own spec (scene and policy seeds, reset options), not on the trials run before it
    — which is what lets the parallel result equal the serial one."""

    def __init__(self, plan: Plan, setup: Setup, torch_threads: int | None = None) -> None:
        if torch_threads is not None:
            torch.set_num_threads(torch_threads)
        self.policy = setup.policy
        self.env = make_env(
            plan,
            setup.robot,
            setup.resolution,
            setup.num_rotations,
            setup.heightmap,
            setup.appearance,
            setup.depth_filter,
        )

    def __call__(
        self,
        job: TrialJob,
        on_step: Callable[[Action, dict[str, np.ndarray], float, dict[str, Any]], None] | None = None,
    ) -> TrialOutput:
        """Run ``job``'s trial; ``on_step(action, obs, reward, info)`` after each of its actions (progress)."""
        frames: list[Image.Image] | None = [] if job.frames else None
        qmaps: list[Image.Image] | None = [] if job.qmaps and hasattr(self.policy, "q_maps") else None
        stats = run_trial(self.env, self.policy, job.trial, frames=frames, qmaps=qmaps, on_step=on_step)
        return TrialOutput(stats, frames, qmaps)

    def close(self) -> None:
        self.env.close()


def trial_jobs(plan: Plan, pictures: bool) -> list[TrialJob]:
    """Every trial of ``plan`` in order; with ``pictures``, frames of the first trial of each group and the
    Q-maps of the first trial."""
    if not pictures:
        return [TrialJob(trial) for trial in plan.trials]
    jobs, pictured = [], set()
    for number, trial in enumerate(plan.trials):
        jobs.append(TrialJob(trial, frames=trial.group not in pictured, qmaps=number == 0))
        pictured.add(trial.group)
    return jobs


def evaluate(
    config: EvaluationConfig, policy: Policy | None = None, ray: RayOptions | None = None
) -> dict[str, Any]:
    """Run every trial of ``config.protocol`` and return the result document.

    ``policy``, if given, is used instead of ``config.agent`` / ``config.checkpoint`` (which then only label
    the result). ``ray`` spreads the trials over Ray actors (each with its own simulator and a copy of the
    policy, one torch thread unless ``config.torch_threads`` says otherwise); the result equals the serial
    one except the trials' wall times.
    """
    check_config(config, policy_given=policy is not None)
    if ray is not None and config.device != "cpu":
        raise ValueError(f"Ray workers evaluate on their CPUs; device {config.device!r} needs the serial run")
    plan = make_plan(config.settings())  # every protocol setting is checked before a simulator starts
    setup = make_setup(config, policy)  # and the checkpoint is loaded before Ray starts
    agent_name = config.agent or getattr(setup.policy, "name", "policy")
    pictures = Path(config.save_pictures) if config.save_pictures else None
    jobs = trial_jobs(plan, pictures is not None)
    outputs: list[TrialOutput | None] = [None] * len(jobs)
    bar = tqdm(
        total=len(jobs),
        desc=f"{plan.protocol} ({agent_name})",
        unit="trial",
        file=sys.stderr,
        disable=not config.progress,
        leave=False,
    )

    def finished(number: int, output: TrialOutput) -> None:
        outputs[number] = output
        trial = jobs[number].trial
        if output.frames:
            episode_gif(output.frames, pictures / f"trial-{trial.index:03d}-{_safe(trial.group)}.gif")
        if output.qmaps:
            save_qmap_pictures(output.qmaps, pictures / f"trial-{trial.index:03d}-qmaps")
        if output.stats.sim_faults:  # not a result key: said here so a broken simulator does not pass unseen
            tqdm.write(
                f"pushgrasp evaluate: trial {trial.index} ({trial.scene}): {output.stats.sim_faults} simulator "
                "fault(s), each undone and counted as a failed action",
                file=sys.stderr,
            )
        done = [o.stats for o in outputs if o is not None]
        bar.update(1)
        bar.set_postfix(completion=f"{completion(done):.0f}%", gs=f"{grasp_success(done):.0f}%")

    try:
        if ray is None:
            runner = TrialRunner(plan, setup)
            try:
                for number, job in enumerate(jobs):
                    finished(number, runner(job, on_step=_action_progress(bar, number, len(jobs), outputs)))
            finally:
                runner.close()
        else:
            factory = partial(TrialRunner, plan, setup, config.torch_threads or 1)
            map_ordered(factory, jobs, ray, on_result=finished)
    finally:
        bar.close()
    trials = [output.stats for output in outputs if output is not None]
    protocol = plan.protocol if config.appearance == NOMINAL else f"{plan.protocol}@{config.appearance}"
    if setup.depth_filter != NO_FILTER:
        protocol += f"+{setup.depth_filter}"
    result = build_result(protocol, agent_name, config.checkpoint, config.seed, trials, plan.groups)
    if config.vpg_logs is not None:
        write_vpg_logs(config.vpg_logs, trials, result)
    return result


def _action_progress(
    bar: tqdm, number: int, total: int, outputs: list[TrialOutput | None]
) -> Callable[[Action, dict[str, np.ndarray], float, dict[str, Any]], None]:
    """An ``on_step`` that shows, on the trial bar, the trial and action under way and the grasps so far, so a
    serial evaluation moves once per action rather than once per trial (a minute apart)."""
    before = sum(o.stats.grasp_successes for o in outputs if o is not None)
    count = {"actions": 0, "grasps": 0}

    def on_step(action: Action, obs: dict[str, np.ndarray], reward: float, info: dict[str, Any]) -> None:
        count["actions"] += 1
        count["grasps"] += int(bool(info.get("grasp_success")))
        bar.set_postfix(
            trial=f"{number + 1}/{total}",
            action=count["actions"],
            grasps=before + count["grasps"],
            refresh=True,
        )

    return on_step


def vpg_session_parts(trials: list[EpisodeStats]) -> dict[str, list[EpisodeStats]]:
    """The sessions :func:`write_vpg_logs` writes, by folder name under its directory (``""``: the directory
    itself): one, or one per group when the trials' object counts differ."""
    parts: dict[str, list[EpisodeStats]] = {}
    if len({t.objects for t in trials}) <= 1:
        parts[""] = list(trials)
    else:
        for trial in trials:
            parts.setdefault(_safe(group_of(trial.scene)), []).append(trial)
    return parts


def write_vpg_logs(directory: str | Path, trials: list[EpisodeStats], result: dict[str, Any]) -> list[Path]:
    """``trials`` in VPG's session layout under ``directory`` (:func:`pushgrasp.evaluation.metrics.vpg_session`:
    each cut where VPG's no-change rule would have ended it), with what was evaluated as the model note; the
    session directories written. VPG's ``evaluate.py`` takes one ``--num_obj_complete`` per session, so trials
    of different object counts (VPG's test cases) go one session per group, ``directory/<group>/``, as VPG ran
    one session per case (:func:`vpg_session_parts`)."""
    parts = vpg_session_parts(trials)
    for name, part in parts.items():
        objects = sorted({t.objects for t in part})
        session = vpg_session(part)
        about = {
            "what": "pushgrasp evaluate",
            **{key: result[key] for key in ("protocol", "agent", "checkpoint", "seed")},
            "group": name or None,
            "objects_per_trial": objects,
            "vpg_evaluate": "python evaluate.py --session_directory DIR --method reinforcement "
            f"--num_obj_complete {objects[0] if len(objects) == 1 else 'N'}",
            "vpg_evaluate_cannot_read": evaluate_py_cannot_read(session),
        }
        write_vpg_session(Path(directory) / name, session, about)
    return [Path(directory) / name for name in parts]
