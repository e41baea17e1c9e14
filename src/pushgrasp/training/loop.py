"""The training loop: one iteration = one environment step (+ the learner's gradient steps).

One loop for every agent: a learning agent (:class:`~pushgrasp.training.learners.AgentLearner`, through
:func:`train`) and a rule agent that learns nothing (:class:`~pushgrasp.training.learners.RuleLearner`,
through :func:`train_rule_agent`, so its curve can be overlaid with the learned agents'). Read
:func:`_run` top to bottom: set up (fresh, or from the newest usable checkpoint), then per iteration

1. start an episode if none is open (a fresh simulator, ``reset(seed=episode_seed(seed, episode))``);
2. ``learner.act`` → ``env.step`` → ``learner.record`` (a learning agent's replay);
3. ``learner.learn``: once the replay holds ``learning_starts`` transitions, (with ``train_on_current``,
   VPG's, one ``train_step`` on the just-executed transition, then) ``gradient_steps`` × (sample,
   ``train_step``, ``update_priorities``);
4. one CSV row and TensorBoard scalars; every ``eval_every`` iterations the evaluation hook and every
   ``probe_every`` the value probe (learning agents); every ``checkpoint_every`` iterations a checkpoint.

**Exact resume.** Every random draw comes from a stream that is checkpointed (the learner's, and the
episode seeds, a pure function of (seed, episode index)). The simulator is the one piece whose state cannot
be saved exactly (Bullet's contact caches, body order), so a checkpoint taken mid-episode stores the
episode's seed and the actions taken so far; resuming builds a fresh simulator, resets it with that seed
and re-executes those actions, which reproduces the scene bit for bit because every episode is run in a
freshly built simulator (``env.fresh_sim_per_episode``) in the first place. A hash of the observation is
stored and checked after the replay, so a simulator that stops being deterministic is reported instead of
silently breaking exactness.
"""

from __future__ import annotations

import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

from pushgrasp.agents.registry import RULE, get_agent
from pushgrasp.config.schema import TrainConfig
from pushgrasp.runs.checkpoint import remove_stale_temporaries
from pushgrasp.runs.directory import RunPaths, newest_checkpoint, run_lock
from pushgrasp.runs.loading import check_init_from
from pushgrasp.runs.logs import CsvLog, TensorBoardLog
from pushgrasp.runs.vpg_session import session_from_training_log, write_vpg_session
from pushgrasp.training.episodes import (
    LoopState,
    Step,
    checkpoint_due,
    close_run,
    count_step,
    log_step,
    postfix,
    progress_bar,
    replay_episode,
    start_episode,
    step_row,
    timed_checkpoint,
)
from pushgrasp.training.hooks import EvalContext, EvalHook, greedy_evaluation, probe_hook
from pushgrasp.training.learners import AgentLearner, Learner, RuleLearner
from pushgrasp.training.resume import (
    TrainResult,
    align_csv,
    open_logs,
    reporter,
    resolve_learned_config,
    resolve_rule_config,
    resume_point,
)

__all__ = ["RunLogs", "learner_hooks", "open_run", "train", "train_rule_agent"]


def train(
    config: TrainConfig,
    run_dir: str | os.PathLike[str],
    resume: bool = False,
    eval_hook: EvalHook | None = None,
    progress: bool = True,
    report: Callable[[str], None] | None = None,
    from_scratch: bool = False,
) -> TrainResult:
    """Train ``config.training.iterations`` iterations in ``run_dir`` (or, with ``resume``, continue the run
    there from its newest usable checkpoint up to that count).

    ``eval_hook`` defaults to :func:`~pushgrasp.training.hooks.greedy_evaluation` (when
    ``training.eval_every`` > 0). ``report`` receives notices (corrupt checkpoints, resume point; default:
    stderr).

    A resume refuses (``ResumeError``, nothing changed) a run without a usable checkpoint unless
    ``from_scratch`` (then it starts over from iteration 0) or the directory holds no run at all (then it is
    a new run), and a run that already has the iterations (:func:`~pushgrasp.training.resume.resume_point`).
    ``config.json`` is written once the start succeeded: a failed start does not block the retry."""
    say = reporter(report)
    paths = RunPaths(Path(run_dir))
    config.check_learning()  # before the run directory (and its lock) is made
    if config.training.init_from is not None and not resume:
        check_init_from(config.training.init_from)
    with run_lock(paths):
        config = resolve_learned_config(config, paths, resume)
        config.check_names()
        if config.distributed.actors:
            raise ValueError(
                f"distributed.actors is {config.distributed.actors}: train it on Ray "
                "(pushgrasp.distributed.apex.train_distributed, `pushgrasp train --workers N`)"
            )
        learner = AgentLearner(config)
        hooks = learner_hooks(learner, config, paths, eval_hook)
        return _run(learner, config, paths, resume, hooks, progress, say, from_scratch)


def learner_hooks(
    learner: AgentLearner, config: TrainConfig, paths: RunPaths, eval_hook: EvalHook | None = None
) -> Callable[[int], dict[str, float] | None]:
    """A learning run's hooks: every ``eval_every`` iterations the evaluation (``eval_hook``, default
    :func:`~pushgrasp.training.hooks.greedy_evaluation`), every ``probe_every`` the value probe."""
    cfg_t = config.training
    if eval_hook is None and cfg_t.eval_every:
        eval_hook = greedy_evaluation(cfg_t.eval_episodes, cfg_t.eval_seed, cfg_t.eval_max_actions)
    probe = probe_hook()

    def hooks(iteration: int) -> dict[str, float] | None:
        """The evaluation's scalars when one is due (after the probe, if that is due too)."""
        ctx = EvalContext(iteration, learner.agent, config, paths.root)
        result = None
        if eval_hook is not None and cfg_t.eval_every and iteration % cfg_t.eval_every == 0:
            result = {k: float(v) for k, v in eval_hook(ctx).items()}
        if cfg_t.probe_every and iteration % cfg_t.probe_every == 0:
            probe(ctx)
        return result

    return hooks


def train_rule_agent(
    agent: str,
    config: TrainConfig,
    run_dir: str | os.PathLike[str],
    resume: bool = False,
    progress: bool = True,
    report: Callable[[str], None] | None = None,
    from_scratch: bool = False,
) -> TrainResult:
    """Run rule agent ``agent`` for ``config.training.iterations`` iterations in ``run_dir`` (with ``resume``,
    continue the run there from its newest usable checkpoint), logging as a training run does. The config
    is a full :class:`TrainConfig` from the same preset and overrides (its learning sections are recorded
    and unused; ``training.eval_every`` and ``probe_every`` are ignored).

    Raises ``ValueError`` for a learned or unknown agent, ``FileExistsError`` / ``ResumeError`` as
    :func:`train` does (``from_scratch`` as there)."""
    if get_agent(agent).kind != RULE:
        raise ValueError(f"agent {agent!r} learns: train it with pushgrasp.training.loop.train")
    say = reporter(report)
    paths = RunPaths(Path(run_dir))
    with run_lock(paths):
        config = resolve_rule_config(agent, config, paths, resume)
        config.check_names()
        return _run(RuleLearner(agent, config), config, paths, resume, None, progress, say, from_scratch)


def _run(
    learner: Learner,
    config: TrainConfig,
    paths: RunPaths,
    resume: bool,
    hooks: Callable[[int], dict[str, float] | None] | None,
    progress: bool,
    say: Callable[[str], None],
    from_scratch: bool = False,
) -> TrainResult:
    cfg_t = config.training
    state, resumed_from = open_run(learner, config, paths, resume, say, from_scratch)
    run = RunLogs.open(learner, config, paths, state, hooks, progress, say)
    env = None
    try:
        if state.episode_open:  # re-create the open episode's scene by re-executing its actions
            env, obs = replay_episode(config, state, say)
        # Only now, the start having succeeded: a failed one leaves no run behind to refuse the retry.
        learner.write_run_config(paths)
        while state.iteration < cfg_t.iterations:
            t0 = time.perf_counter()
            # 1. an episode: a fresh simulator and the episode's own seed
            if not state.episode_open:
                env, obs = start_episode(config, state, env, learner.begin_episode)
            # 2. act, step, record
            t1 = time.perf_counter()
            action, act_info = learner.act(obs, state.iteration)
            t2 = time.perf_counter()
            next_obs, reward, terminated, truncated, info = env.step(action.as_array())
            t3 = time.perf_counter()
            learner.record(state, Step(obs, action, act_info, reward, next_obs, terminated, truncated, info))
            count_step(state, action, reward, info)
            obs = next_obs
            # 3. learn
            t4 = time.perf_counter()
            learn = learner.learn(state, say)
            t5 = time.perf_counter()
            # 4. log, hooks, checkpoint
            row = step_row(
                state,
                action,
                reward,
                terminated,
                truncated,
                info,
                learner_columns=learner.columns(state, act_info, terminated or truncated),
                gradient_steps=state.gradient_steps,
                seconds=t5 - t0,
                act_seconds=t2 - t1,
                env_seconds=(t3 - t2) + (t1 - t0),
                learn_seconds=t5 - t4,
            )
            log_step(
                {**row, **learn}, state, obs, action, terminated, truncated, info, run.csv, run.tb, run.recent
            )
            run.end_iteration(state, act_info, learn, t5 - t0)
    finally:
        run.close()
        if env is not None:
            env.close()
        learner.close()
    return run.result(state, resumed_from)


def open_run(
    learner: Learner,
    config: TrainConfig,
    paths: RunPaths,
    resume: bool,
    say: Callable[[str], None],
    from_scratch: bool = False,
) -> tuple[LoopState, int | None]:
    """Set a run up: fresh, or from the newest checkpoint that verifies and parses (refused before anything
    is changed when there is none to resume, or it is already at ``training.iterations``); the CSV cut
    back to the checkpoint. Returns the loop's state and the iteration resumed from (``None``: fresh)."""
    paths.root.mkdir(parents=True, exist_ok=True)
    state = LoopState()
    remove_stale_temporaries(paths.checkpoints)
    found = None
    if resume:
        parse, errors = learner.parse_checkpoint, learner.parse_errors
        found = resume_point(paths, say, parse, errors, config.training.iterations, from_scratch)
    ckpt = None
    if found is not None:
        ckpt, parsed = found
        state = learner.restore(ckpt, parsed, paths)
    else:
        learner.start_fresh(paths, say)
    align_csv(paths, state, ckpt, resume, say)
    return state, (state.iteration if ckpt is not None else None)


@dataclass
class RunLogs:
    """What an iteration ends with, whoever produced its step (this loop or a Ray actor): the CSV and
    TensorBoard logs, the progress bar, the hooks (evaluation before the checkpoint, so a resume never
    skips one it owes) and the checkpoints."""

    learner: Learner
    config: TrainConfig
    paths: RunPaths
    hooks: Callable[[int], dict[str, float] | None] | None
    csv: CsvLog
    tb: TensorBoardLog | None
    bar: tqdm
    start_iteration: int
    last_checkpoint: Path | None = None
    recent: deque[tuple[float, int, int]] = field(default_factory=lambda: deque(maxlen=100))
    """(reward, grasp attempt, grasp success) of the latest 100 iterations (the progress bar)."""
    evaluations: list[dict[str, float]] = field(default_factory=list)
    checkpoint_seconds: list[float] = field(default_factory=list)
    seconds_total: float = 0.0
    say: Callable[[str], None] | None = None
    """Without a progress bar: where a line goes at the checkpoints that close each tenth of the run."""
    said_at: int = 0

    @classmethod
    def open(
        cls,
        learner: Learner,
        config: TrainConfig,
        paths: RunPaths,
        state: LoopState,
        hooks: Callable[[int], dict[str, float] | None] | None,
        progress: bool,
        say: Callable[[str], None] | None = None,
    ) -> RunLogs:
        csv_log, tb = open_logs(paths, config, state)
        bar = progress_bar(config, state, learner.name, progress)
        return cls(learner, config, paths, hooks, csv_log, tb, bar, state.iteration, newest_checkpoint(paths),
                   say=None if progress else say, said_at=state.iteration)  # fmt: skip

    def _say_progress(self, state: LoopState) -> None:
        """One line for a log (a study's worker, ``--no-progress``): iteration, recent grasp success, pace."""
        total = self.config.training.iterations
        if self.say is None or (
            state.iteration - self.said_at < max(1, total // 10) and state.iteration < total
        ):
            return
        self.said_at = state.iteration
        attempts = sum(a for _, a, _ in self.recent)
        success = f"{100 * sum(s for _, _, s in self.recent) / attempts:.0f} %" if attempts else "–"
        pace = self.seconds_total / max(1, state.iteration - self.start_iteration)
        self.say(
            f"{self.paths.root.name}: iteration {state.iteration:,} of {total:,}, grasp success {success} over "
            f"the last {len(self.recent)} iterations, {pace:.2f} s an iteration, about "
            f"{pace * (total - state.iteration) / 60:.0f} min to go"
        )

    def end_iteration(
        self,
        state: LoopState,
        act_info: dict[str, Any] | None,
        learn: dict[str, float],
        seconds: float,
        extra_postfix: dict[str, Any] | None = None,
    ) -> None:
        """After the iteration's row was logged: the progress bar, the hooks when due, a checkpoint when due."""
        self.seconds_total += seconds
        self.bar.update(1)
        self.bar.set_postfix(
            {**postfix(state, self.recent, act_info, learn), **(extra_postfix or {})}, refresh=False
        )
        result = self.hooks(state.iteration) if self.hooks is not None else None
        if result is not None:
            self.evaluations.append({"iteration": float(state.iteration), **result})
            if self.tb is not None:
                self.tb.scalars(result, state.iteration, "eval/")
            self.bar.write(
                f"eval @ {state.iteration}: " + ", ".join(f"{k} {v:.3g}" for k, v in result.items())
            )
        if checkpoint_due(self.config, state):
            self.last_checkpoint, saved_in = timed_checkpoint(
                self.csv, self.tb, lambda: self.learner.save(self.paths, self.config, state)
            )
            self.checkpoint_seconds.append(saved_in)
            if self.tb is not None:
                self.tb.scalars({"seconds": saved_in}, state.iteration, "checkpoint/")
            # From the synced CSV, so a resumed run's VPG logs are its CSV's, cut at the checkpoint too.
            about = {
                "what": "pushgrasp train",
                "agent": self.config.agent_name,
                "iterations": state.iteration,
            }
            write_vpg_session(self.paths.vpg, session_from_training_log(self.paths.csv), about)
            self._say_progress(state)

    def close(self) -> None:
        close_run(self.bar, self.csv, self.tb, None)

    def result(self, state: LoopState, resumed_from: int | None) -> TrainResult:
        done = state.iteration - self.start_iteration
        return TrainResult(
            run_dir=self.paths.root,
            iterations=state.iteration,
            episodes=state.episode,
            resumed_from=resumed_from,
            last_checkpoint=self.last_checkpoint,
            mean_seconds_per_iteration=self.seconds_total / done if done else float("nan"),
            evaluations=self.evaluations,
            checkpoint_seconds=self.checkpoint_seconds,
        )
