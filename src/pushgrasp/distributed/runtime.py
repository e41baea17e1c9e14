"""Starting (or joining) Ray for one parallel job, sized for a small machine and checked before work starts.

:func:`ray_session` is a context manager: with no ``address`` it starts a local Ray of all the CPUs this
process may use (``os.sched_getaffinity``), without the dashboard, with a bounded object store and its
workers not niced, and shuts it down afterwards; with an ``address`` (``auto`` or ``HOST:PORT`` of
``ray start --head``) it joins that cluster and leaves it running (start its nodes with
``RAY_worker_niceness=0`` for the same worker priority). Either way it refuses, naming the figures, a job
whose workers need more CPUs than Ray reports (a Ray actor–learner's learner runs in this process, beside
them: leave it ``training.torch_threads`` CPUs of its own).
A Ray already initialised in this process (a test fixture, a notebook) is used as it is.
"""

from __future__ import annotations

import importlib
import os
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import ModuleType

from pushgrasp.checks import int_at_least

__all__ = ["RayNotInstalledError", "RayOptions", "import_ray", "local_cpus", "ray_session"]

INSTALL_HINT = "pip install -e '.[ray]'"


class RayNotInstalledError(ImportError):
    """A parallel job was asked for and ``ray`` is not installed."""


@dataclass(frozen=True)
class RayOptions:
    """How a parallel job uses Ray."""

    workers: int = 2
    """Ray actors working at once (each a process with its own simulator)."""
    address: str | None = None
    """An existing cluster (``auto``, or ``HOST:PORT`` of ``ray start --head``); ``None``: a local Ray
    started for this job and stopped after it."""
    cpus_per_worker: float = 1.0
    """CPUs reserved per actor (one torch thread each)."""
    object_store_mb: int = 512
    """Object store of a local Ray (Ray's default takes 30 % of the memory)."""
    max_restarts: int = 2
    """Times Ray restarts an actor that died (killed, a simulator crash) before the job fails."""

    def __post_init__(self) -> None:
        int_at_least("workers", self.workers, 1)
        int_at_least("object_store_mb", self.object_store_mb, 64)
        int_at_least("max_restarts", self.max_restarts, 0)
        if self.address is not None and not self.address.strip():
            raise ValueError("address must be auto or HOST:PORT of `ray start --head`, got an empty string")
        if isinstance(self.cpus_per_worker, bool) or not self.cpus_per_worker > 0:
            raise ValueError(f"cpus_per_worker must be > 0, got {self.cpus_per_worker!r}")

    @property
    def cpus(self) -> float:
        """CPUs the job needs at once."""
        return self.workers * self.cpus_per_worker


def local_cpus() -> int:
    """The CPUs this process may use (containers, taskset): what a local Ray is started with."""
    return len(os.sched_getaffinity(0))


def import_ray() -> ModuleType:
    """The ``ray`` module; :class:`RayNotInstalledError` saying how to install it."""
    try:
        return importlib.import_module("ray")
    except ImportError as error:
        raise RayNotInstalledError(
            f"parallel jobs (--workers, --ray-address) need Ray, which is not installed: {INSTALL_HINT}"
        ) from error


def check_reachable(address: str, timeout: float = 5.0) -> None:
    """``ValueError`` naming ``address`` (``HOST:PORT`` of ``ray start --head``) unless something listens
    there: Ray itself would wait, then blame its token authentication. ``auto`` is left to Ray."""
    if address == "auto" or address.startswith("ray://"):
        return
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"--ray-address {address!r}: expected auto or HOST:PORT of `ray start --head`")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout):
            pass
    except OSError as error:
        raise ValueError(
            f"cannot join the Ray cluster at {address!r}: nothing answers there ({error.strerror or error}); "
            "is `ray start --head` running on that machine, and is the port the one it printed?"
        ) from error


@contextmanager
def ray_session(options: RayOptions) -> Iterator[ModuleType]:
    """Ray, started or joined for ``options`` (see the module docstring); yields the ``ray`` module."""
    ray = import_ray()
    started = False
    if not ray.is_initialized():
        if options.address is None:
            local = local_cpus()
            _check_cpus(options, local, "this machine has")  # before a Ray process starts
            ray.init(
                num_cpus=local,
                include_dashboard=False,
                object_store_memory=options.object_store_mb * 1024 * 1024,
                log_to_driver=False,
                configure_logging=False,
                # Ray nices its workers to 15; here they do the job's work, and beside any other load
                # (a training run) a niced simulator gets what is left of the CPU, many times slower.
                _system_config={"worker_niceness": 0},
            )
        else:
            check_reachable(options.address)
            try:
                ray.init(address=options.address, log_to_driver=False, configure_logging=False)
            except ConnectionError as error:
                raise ValueError(f"cannot join the Ray cluster at {options.address!r}: {error}") from error
        started = True
    try:
        _check_cpus(options, float(ray.cluster_resources().get("CPU", 0.0)), "Ray reports")
        yield ray
    finally:
        if started:
            ray.shutdown()


def _check_cpus(options: RayOptions, have: float, where: str) -> None:
    if options.cpus > have:
        raise ValueError(
            f"{options.workers} workers × {options.cpus_per_worker:g} CPU need {options.cpus:g} CPUs, but "
            f"{where} {have:g}; ask for at most {int(have // options.cpus_per_worker)} workers"
        )
