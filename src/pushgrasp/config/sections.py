"""The sections of the training configuration that are the trainer's own: the replay (:class:`ReplayConfig`),
the loop (:class:`TrainingConfig`) and the Ray actor–learner (:class:`DistributedConfig`);
:mod:`pushgrasp.config.schema` assembles them with the work cell's (:class:`~pushgrasp.sim.settings.EnvConfig`),
the network's and the agent's into a :class:`~pushgrasp.config.schema.TrainConfig`. Every field has a
docstring (``pushgrasp train --list-keys`` prints them)."""

from __future__ import annotations

from dataclasses import dataclass

from pushgrasp.checks import int_at_least, one_of
from pushgrasp.replay import DEPTH_DTYPES, PRIORITY_MODES

__all__ = ["DEVICES", "DistributedConfig", "ReplayConfig", "TrainingConfig"]

DEVICES = ("cpu", "cuda", "auto")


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
        one_of("replay.mode", self.mode, PRIORITY_MODES)
        one_of("replay.depth_dtype", self.depth_dtype, DEPTH_DTYPES)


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
    """Iterations between runs of the value probe (``pushgrasp.agents.probe``: greedy episodes on fixed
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
        one_of("training.device", self.device, DEVICES)
        if self.torch_threads is not None:
            int_at_least("training.torch_threads", self.torch_threads, 1)


@dataclass(frozen=True)
class DistributedConfig:
    """The Ape-X actor–learner (``pushgrasp train --workers N``, :mod:`pushgrasp.distributed.apex`): actors
    act and simulate, the learner owns the replay, the optimizer, the target network, checkpoints and logs.
    The replay ratio is the serial loop's: the learner takes ``training.gradient_steps`` gradient steps
    (and, with ``train_on_current``, one on the new transition) per environment step it receives, so a
    distributed run learns from its data as a serial run does."""

    actors: int = 0
    """Actor processes (``--workers``); 0: the serial loop. Actor *i* plays episodes *i*, *i* + N, *i* + 2N,
    … of the run's episode seeds, so one actor sees the serial run's scenes."""
    chunk_steps: int = 2
    """Environment steps an actor sends in one message (it acts on the next chunk while the learner learns
    from this one)."""
    publish_every: int = 4
    """Learner gradient steps between publications of the online weights (``ray.put``); actors pick them up
    between chunks."""
    epsilon_spread: float = 7.0
    """Ape-X's α (Horgan et al. use 7): actor *i* of N > 1 explores with ε(t)^(1 + α·i/(N−1)), so the
    actors span from the schedule's ε to near-greedy (the Boltzmann policy still samples); 0: every actor
    uses the schedule's ε. A single actor always uses the schedule's: the serial run's."""
    max_restarts: int = 3
    """Times an actor that died (killed, a simulator crash) is restarted before the run fails; the learner
    logs the restarts and the transitions lost with them."""

    def __post_init__(self) -> None:
        int_at_least("distributed.actors", self.actors, 0)
        int_at_least("distributed.chunk_steps", self.chunk_steps, 1)
        int_at_least("distributed.publish_every", self.publish_every, 1)
        int_at_least("distributed.max_restarts", self.max_restarts, 0)
        if isinstance(self.epsilon_spread, bool) or not self.epsilon_spread >= 0:
            raise ValueError(f"distributed.epsilon_spread must be >= 0, got {self.epsilon_spread!r}")
