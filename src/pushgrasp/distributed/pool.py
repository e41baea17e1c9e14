"""An ordered map over Ray actors: each actor builds its worker once (a simulator, a network), then takes
the next item each time it finishes one; results come back in the items' order.

The driver keeps one task in flight per actor and collects them with ``ray.wait`` as they finish — never
a blocking ``ray.get`` over everything — so a slow item holds up only its own actor. An actor that dies
(killed, a simulator crash) is restarted by Ray and its item retried, up to ``RayOptions.max_restarts``
times; a worker's exception reaches the caller as itself (Ray's error is a subclass of it). Work must
not depend on which actor ran it, or on what it ran before: that is what makes a parallel result equal
the serial one.

:func:`map_processes` is the same map over local worker processes, without Ray (a study's ``--jobs``): no
restarts there — a worker process that dies fails the map.
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any, Generic, TypeVar

from pushgrasp.distributed.runtime import RayOptions, ray_session
from pushgrasp.quiet_import import import_pybullet_quietly

__all__ = ["WorkerHost", "map_ordered", "map_processes"]

Item = TypeVar("Item")
Result = TypeVar("Result")


class WorkerHost(Generic[Item, Result]):
    """The actor's body (wrapped with ``ray.remote`` when a job starts, so Ray stays optional): its worker
    built by the first call from the factory that call brings, then ``work(item)`` per call.

    The factory comes with each call, as a reference the driver keeps alive (in a list, so Ray does not
    fetch it every time), not as a constructor argument: Ray warns, at error level, that a restart of an
    actor whose constructor arguments live in its object store may fail — a restarted actor here simply
    builds its worker again on its next call."""

    def __init__(self) -> None:
        self.work: Callable[[Item], Result] | None = None

    def run(self, item: Item, factory: list[Any]) -> Result:
        if self.work is None:
            import ray

            self.work = ray.get(factory[0])()
        return self.work(item)

    def pid(self) -> int:
        """The actor's process id (tests kill it)."""
        return os.getpid()


def map_ordered(
    factory: Callable[[], Callable[[Item], Result]],
    items: Sequence[Item],
    options: RayOptions,
    on_result: Callable[[int, Result], None] | None = None,
) -> list[Result]:
    """``[factory()(item) for item in items]``, spread over ``options.workers`` Ray actors (each calls
    ``factory`` once); ``on_result(index, result)`` as each item finishes, in finishing order."""
    if not items:
        return []
    with ray_session(options) as ray:
        host_class = ray.remote(WorkerHost)
        factory_ref = ray.put(factory)  # one copy in the object store, however many actors
        hosts = [
            host_class.options(
                num_cpus=options.cpus_per_worker,
                max_restarts=options.max_restarts,
                max_task_retries=options.max_restarts,
            ).remote()
            for _ in range(min(options.workers, len(items)))
        ]
        queue = iter(enumerate(items))
        pending: dict[Any, tuple[Any, int]] = {}

        def give(host: Any) -> None:
            nxt = next(queue, None)
            if nxt is not None:
                pending[host.run.remote(nxt[1], [factory_ref])] = (host, nxt[0])

        results: list[Any] = [None] * len(items)
        try:
            for host in hosts:
                give(host)
            while pending:
                (ref,), _ = ray.wait(list(pending), num_returns=1)
                host, index = pending.pop(ref)
                try:
                    results[index] = ray.get(ref)
                except ray.exceptions.RayActorError as error:
                    raise RuntimeError(
                        f"a Ray actor died more than {options.max_restarts} times (item {index}): {error}"
                    ) from error
                if on_result is not None:
                    on_result(index, results[index])
                give(host)
        finally:
            for host in hosts:
                ray.kill(host)
        return results


_WORK: Callable[[Any], Any] | None = None
"""A local worker process's worker, built once by :func:`_build_worker` (the executor's initializer: one per
process, as an actor's is per actor)."""


def _build_worker(pickled_factory: bytes) -> None:
    # The factory comes pickled, so that unpickling it — which imports its module, and with it the simulator —
    # happens after PyBullet was imported with its banner silenced.
    global _WORK
    import_pybullet_quietly()
    _WORK = pickle.loads(pickled_factory)()


def _work(item: Any) -> Any:
    assert _WORK is not None, "the worker process was started without its factory"
    return _WORK(item)


def map_processes(
    factory: Callable[[], Callable[[Item], Result]],
    items: Sequence[Item],
    workers: int,
    on_result: Callable[[int, Result], None] | None = None,
) -> list[Result]:
    """:func:`map_ordered` on this machine without Ray: ``workers`` fresh processes (spawned, so none inherits
    a simulator or torch's threads), each calling ``factory`` once, one item in flight each."""
    if not items:
        return []
    results: list[Any] = [None] * len(items)
    context = multiprocessing.get_context("spawn")
    count = min(workers, len(items))
    with ProcessPoolExecutor(
        count, mp_context=context, initializer=_build_worker, initargs=(pickle.dumps(factory),)
    ) as pool:
        queue = iter(enumerate(items))
        pending = {}
        for _ in range(count):
            index, item = next(queue)
            pending[pool.submit(_work, item)] = index
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                index = pending.pop(future)
                results[index] = future.result()
                if on_result is not None:
                    on_result(index, results[index])
                nxt = next(queue, None)
                if nxt is not None:
                    pending[pool.submit(_work, nxt[1])] = nxt[0]
    return results
