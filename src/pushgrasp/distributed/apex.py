"""Ape-X training on Ray (Horgan et al. 2018): N actors act and simulate, one learner learns.

The learner is this process: the run directory, its lock, the prioritized replay, the optimizer, the target
network, checkpoints, the CSV and TensorBoard logs and the hooks — everything the serial loop
(:mod:`pushgrasp.training.loop`) owns, set up and ended by the same functions (:func:`open_run`,
:class:`RunLogs`). What differs is where a step comes from: not ``env.step`` here, but a chunk of
``distributed.chunk_steps`` steps from an actor (:class:`~pushgrasp.distributed.actors.ApexActor`), each
with its initial priority. Per chunk the learner

1. collects the next finished chunk with ``ray.wait`` (never a blocking ``ray.get`` over all actors);
2. hands that actor its next chunk at once — with the newest weights if it has not got them — so it acts
   while the learner learns;
3. per step: stores it (:meth:`AgentLearner.record_remote`), takes the serial loop's gradient steps
   (:meth:`AgentLearner.learn`: the replay ratio is the serial run's), logs the row, runs the hooks and
   checkpoints when due; every ``distributed.publish_every`` gradient steps it publishes the online weights
   (``ray.put``), which the actors load between chunks.

An actor that dies is restarted by Ray (``distributed.max_restarts`` times each) and the chunk it was acting
is lost (counted, with the restarts, in TensorBoard's ``distributed/`` and the result); Ctrl-C stops the
actors and leaves the newest checkpoint usable. ``--resume`` continues the learner exactly (replay,
networks, optimizer, counters, its random streams) and restarts the actors, each from the episode it would
have started next; the actors' own exploration streams start over, so a resumed distributed run is not
bit-for-bit the uninterrupted one (a serial run is).
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from pushgrasp.config.schema import TrainConfig
from pushgrasp.distributed.actors import ActorChunk, ActorStep, ApexActor
from pushgrasp.distributed.runtime import RayOptions, ray_session
from pushgrasp.runs.directory import RunPaths, run_lock
from pushgrasp.runs.loading import check_init_from
from pushgrasp.training.episodes import LoopState, Step, end_episode, step_row, write_row
from pushgrasp.training.hooks import EvalHook
from pushgrasp.training.learners import AgentLearner
from pushgrasp.training.loop import RunLogs, learner_hooks, open_run
from pushgrasp.training.resume import TrainResult, reporter, resolve_learned_config

__all__ = ["actor_name", "train_distributed"]


def actor_name(run_dir: str | os.PathLike[str], start: int, index: int) -> str:
    """The Ray name of actor ``index`` of the run in ``run_dir`` started (or resumed) at iteration ``start``:
    one run per directory (its lock), and a resumed run's actors never meet the names of its earlier ones,
    which Ray may still be taking down."""
    token = hashlib.sha1(str(Path(run_dir).resolve()).encode()).hexdigest()[:12]
    return f"pushgrasp-apex-{token}-{start}-{index}"


def train_distributed(
    config: TrainConfig,
    run_dir: str | os.PathLike[str],
    ray: RayOptions | None = None,
    resume: bool = False,
    eval_hook: EvalHook | None = None,
    progress: bool = True,
    report: Callable[[str], None] | None = None,
    from_scratch: bool = False,
) -> TrainResult:
    """Train ``config`` with ``config.distributed.actors`` Ray actors and this process as the learner, in
    ``run_dir`` (arguments as :func:`pushgrasp.training.loop.train`); ``ray`` says where Ray runs (its
    ``workers`` must equal the actors; default: a local Ray sized for them). Actor restarts follow
    ``distributed.max_restarts`` (the run's config), not ``ray.max_restarts``."""
    actors = config.distributed.actors
    if actors < 1:
        raise ValueError(f"distributed.actors must be >= 1 for a Ray run, got {actors} (0 trains serially)")
    ray = ray or RayOptions(workers=actors)
    if ray.workers != actors:
        raise ValueError(f"Ray options ask for {ray.workers} workers, distributed.actors is {actors}")
    say = reporter(report)
    paths = RunPaths(Path(run_dir))
    config.check_learning()
    if config.training.init_from is not None and not resume:
        check_init_from(config.training.init_from)
    # Ray first: more actors than CPUs is refused before the run directory is touched.
    with ray_session(ray) as ray_module, run_lock(paths):
        config = resolve_learned_config(config, paths, resume)
        config.check_names()
        learner = AgentLearner(config)
        hooks = learner_hooks(learner, config, paths, eval_hook)
        state, resumed_from = open_run(learner, config, paths, resume, say, from_scratch)
        # the actors start their own episodes: nothing of the loop's single open episode carries over
        state.episode_open, state.episode_actions = False, []
        run: RunLogs | None = None
        loop: _ApexLoop | None = None
        try:
            run = RunLogs.open(learner, config, paths, state, hooks, progress, say)
            loop = _ApexLoop(ray_module, config, paths, learner, state, run, say)
            learner.write_run_config(paths)
            loop.run()
        finally:
            if loop is not None:
                loop.stop()
            if run is not None:
                run.close()
            learner.close()
        result = run.result(state, resumed_from)
    nodes = len(set(loop.nodes))
    say(
        f"pushgrasp train: {actors} actor(s) on {nodes} node(s); {loop.restarts} restart(s), {loop.lost} "
        f"transition(s) lost; replay ratio {state.gradient_steps / max(state.iteration, 1):.2f} gradient "
        "steps per environment step"
    )
    return replace(result, actor_restarts=loop.restarts, lost_transitions=loop.lost, actor_nodes=nodes)


_RESTART_POLLS = 600
_RESTART_POLL_SECONDS = 0.5  # a restart builds a network and imports torch: seconds, not minutes
_START_SECONDS = 600.0  # a new Ray worker imports torch and builds a network and a work cell


def _next_episode(chunk: ActorChunk, used: int, actors: int) -> int:
    """The episode actor ``chunk.actor`` starts next after the learner used ``used`` of the chunk's steps:
    the actor's own answer when all were used, else the first unused step's episode — or the one after
    it, if that episode had already begun (its first steps are in the log: a resume must not replay it)."""
    if used == len(chunk.steps):
        return chunk.next_episode
    first = chunk.steps[used]
    return first.episode if first.episode_step == 0 else first.episode + actors


class _ApexLoop:
    """The learner's side of the actors: dispatching chunks, collecting them, publishing weights."""

    def __init__(
        self,
        ray: Any,
        config: TrainConfig,
        paths: RunPaths,
        learner: AgentLearner,
        state: LoopState,
        run: RunLogs,
        say: Callable[[str], None],
    ) -> None:
        self.ray, self.config, self.learner, self.state, self.run_logs, self.say = (
            ray, config, learner, state, run, say
        )  # fmt: skip
        dist = config.distributed
        self.n = dist.actors
        if len(state.actor_episodes) != self.n:  # a fresh run: actor i starts at episode i
            state.actor_episodes = list(range(self.n))
        self.version = 0
        self.weights_ref = self._publish()
        self.published_at = state.gradient_steps
        actor_class = ray.remote(ApexActor)
        self.handles = [
            actor_class.options(
                name=actor_name(paths.root, state.iteration, i),
                num_cpus=1,  # one torch thread each
                max_restarts=dist.max_restarts,
                max_task_retries=0,  # a lost chunk is counted, not silently redone
            ).remote(config, i, self.n)
            for i in range(self.n)
        ]
        self.nodes = self._started()
        self.has_version = [-1] * self.n  # the weights go with each actor's first chunk
        self.pending: dict[Any, int] = {}
        self.in_flight = [0] * self.n
        self.restarts = self.lost = 0
        self.deaths = [0] * self.n

    def _started(self) -> list[str]:
        """Each actor's node, once all have started: the first chunks go out together, so an actor on a
        node slow to start a worker is not left behind by one that was warm (and a constructor that fails
        fails the run here, before any learning)."""
        try:
            return self.ray.get([h.node.remote() for h in self.handles], timeout=_START_SECONDS)
        except BaseException as error:
            self.stop()  # the loop does not exist yet for train_distributed to stop
            if isinstance(error, self.ray.exceptions.GetTimeoutError):
                raise RuntimeError(
                    f"the {self.n} actors did not all start within {_START_SECONDS:.0f} s: does the cluster "
                    f"have a free CPU for each (distributed.actors = {self.n})?"
                ) from error
            raise

    def _publish(self) -> Any:
        weights = {k: v.detach().cpu() for k, v in self.learner.agent.online.state_dict().items()}
        return self.ray.put(weights)

    def _dispatch(self, i: int, unlearned: int = 0) -> None:
        """Give actor ``i`` its next chunk; ``unlearned``: steps received but not yet learned from, which
        with the chunks other actors are acting count towards the run's step that sets the actor's ε."""
        steps = self.config.distributed.chunk_steps
        ahead = sum(self.in_flight) + unlearned
        new = self.has_version[i] != self.version
        ref = self.handles[i].run.remote(
            steps,
            self.state.iteration + ahead,
            self.state.actor_episodes[i],
            self.weights_ref if new else None,
            self.version if new else None,
        )
        self.has_version[i] = self.version
        self.in_flight[i] = steps
        self.pending[ref] = i

    def run(self) -> None:
        cfg_t = self.config.training
        for i in range(self.n):
            self._dispatch(i)
        while self.state.iteration < cfg_t.iterations:
            (ref,), _ = self.ray.wait(list(self.pending), num_returns=1)
            i = self.pending.pop(ref)
            self.in_flight[i] = 0
            try:
                chunk: ActorChunk = self.ray.get(ref)
            except self.ray.exceptions.RayActorError as error:
                self._restarted(i, error)
                continue
            self._dispatch(i, len(chunk.steps))  # it acts on while the learner learns from this chunk
            for used, step in enumerate(chunk.steps[: cfg_t.iterations - self.state.iteration], start=1):
                # before the step's checkpoint, if one is due: where this actor goes on after a resume
                self.state.actor_episodes[i] = _next_episode(chunk, used, self.n)
                self._learn_from(step, chunk)

    def _restarted(self, i: int, error: Exception) -> None:
        self.deaths[i] += 1
        if self.deaths[i] > self.config.distributed.max_restarts:
            raise RuntimeError(
                f"actor {i} died {self.deaths[i]} times (distributed.max_restarts = "
                f"{self.config.distributed.max_restarts}); the newest checkpoint is kept: --resume continues"
            ) from error
        self.restarts += 1
        self.lost += self.config.distributed.chunk_steps
        self.has_version[i] = -1  # a restarted actor has no weights: send the newest
        if self.run_logs.tb is not None:
            counts = {"actor_restarts": self.restarts, "lost_transitions": self.lost}
            self.run_logs.tb.scalars(counts, self.state.iteration, "distributed/")
        self.say(
            f"pushgrasp train: actor {i} died ({type(error).__name__}); Ray restarts it, its chunk is lost"
        )
        self._await_restart(i)
        self._dispatch(i)

    def _await_restart(self, i: int) -> None:
        """Until actor ``i`` answers again: a task sent while it restarts fails at once (no task retries),
        which must not count as another death."""
        for _ in range(_RESTART_POLLS):
            try:
                self.ray.get(self.handles[i].pid.remote())
                return
            except self.ray.exceptions.RayActorError:
                time.sleep(_RESTART_POLL_SECONDS)
        raise RuntimeError(
            f"actor {i} did not come back within {_RESTART_POLLS * _RESTART_POLL_SECONDS:.0f} s of its death; "
            "the newest checkpoint is kept: --resume continues"
        )

    def _learn_from(self, step: ActorStep, chunk: ActorChunk) -> None:
        state, learner, run = self.state, self.learner, self.run_logs
        t0 = time.perf_counter()
        learner.record_remote(
            Step(step.obs, step.action, step.act_info, step.reward, step.next_obs, step.terminated,
                 step.truncated, step.info),
            step.priority,
        )  # fmt: skip
        learn = learner.learn(state, self.say)
        learn_seconds = time.perf_counter() - t0
        over = step.terminated or step.truncated
        row = step_row(
            state,
            step.action,
            step.reward,
            step.terminated,
            step.truncated,
            step.info,
            learner_columns=learner.columns(state, step.act_info, False),
            gradient_steps=state.gradient_steps,
            seconds=step.act_seconds + step.env_seconds + learn_seconds,
            act_seconds=step.act_seconds,
            env_seconds=step.env_seconds,
            learn_seconds=learn_seconds,
        )
        row.update(episode=step.episode, episode_step=step.episode_step, **learn)
        row["episode_value_error"] = step.episode_value_error
        write_row(row, state, step.action, step.info, run.csv, run.tb, run.recent)
        if over and step.episode_summary is not None:
            end_episode(state, step.episode_summary, run.tb)
        if state.gradient_steps - self.published_at >= self.config.distributed.publish_every:
            self.version += 1
            self.weights_ref = self._publish()
            self.published_at = state.gradient_steps
        if run.tb is not None:
            lag = self.version - chunk.weights_version
            figures = {"replay_ratio": state.gradient_steps / max(state.iteration, 1), "weights_lag": lag}
            run.tb.scalars(figures, state.iteration, "distributed/")
        run.end_iteration(state, step.act_info, learn, row["seconds"], {"actors": self.n})

    def stop(self) -> None:
        """Stop the actors (Ctrl-C, an error, the end): their chunks in flight are dropped."""
        for handle in self.handles:
            try:
                self.ray.kill(handle, no_restart=True)
            except ValueError:  # an actor already gone is stopped
                pass
