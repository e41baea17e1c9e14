"""The ordered map over Ray actors and the Ray runtime's checks."""

import os
import subprocess
import sys
from functools import partial
from pathlib import Path

import pytest

from pushgrasp.distributed import RayNotInstalledError, RayOptions, ray_session
from pushgrasp.distributed.pool import map_ordered
from pushgrasp.distributed.runtime import import_ray


class Square:
    """A worker whose result says which process computed it."""

    def __call__(self, x: int) -> tuple[int, int]:
        return x * x, os.getpid()


class DiesOnce:
    """A worker whose process exits (as a crashed simulator would) on item 3, the first time only."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __call__(self, x: int) -> int:
        if x == 3 and not self.marker.exists():
            self.marker.write_text("died")
            os._exit(1)
        return x + 100


class Fails:
    def __call__(self, x: int) -> int:
        raise ValueError(f"bad item {x}")


def test_results_come_back_in_item_order_from_every_actor(ray_local):
    seen = []
    results = map_ordered(
        Square, list(range(12)), RayOptions(workers=2), on_result=lambda i, r: seen.append(i)
    )
    assert [r[0] for r in results] == [x * x for x in range(12)]
    assert sorted(seen) == list(range(12))
    assert len({pid for _, pid in results}) == 2  # both actors worked
    assert os.getpid() not in {pid for _, pid in results}


def test_an_actor_that_dies_is_restarted_and_its_item_retried(ray_local, tmp_path):
    marker = tmp_path / "died"
    results = map_ordered(partial(DiesOnce, marker), list(range(6)), RayOptions(workers=2, max_restarts=1))
    assert marker.exists()  # it did die
    assert results == [x + 100 for x in range(6)]


def test_a_workers_error_reaches_the_caller_as_itself(ray_local):
    with pytest.raises(ValueError, match="bad item"):
        map_ordered(Fails, [1, 2], RayOptions(workers=2))


def test_more_workers_than_cpus_is_refused_naming_both(ray_local):
    with pytest.raises(ValueError, match=r"3 workers × 1 CPU need 3 CPUs, but Ray reports 2"):
        with ray_session(RayOptions(workers=3)):
            pass


def test_options_are_checked():
    with pytest.raises(ValueError, match="workers must be an integer >= 1"):
        RayOptions(workers=0)
    with pytest.raises(ValueError, match="address must be auto or HOST:PORT"):
        RayOptions(address=" ")
    with pytest.raises(ValueError, match="cpus_per_worker must be > 0"):
        RayOptions(cpus_per_worker=0)


def test_without_ray_the_error_says_how_to_install_it(monkeypatch):
    import importlib

    real = importlib.import_module

    def no_ray(name, *args):
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", no_ray)
    with pytest.raises(RayNotInstalledError, match=r"pip install -e '\.\[ray\]'"):
        import_ray()


def test_worker_processes_do_not_print_pybullets_banner():
    """A factory from a module that imports the simulator: the spawned workers import PyBullet quietly before
    unpickling it, so the command's stderr stays clear of the build-time line."""
    script = (
        "from functools import partial\n"
        "from pushgrasp.distributed.pool import map_processes\n"
        "from pushgrasp.quiet_import import import_pybullet_quietly\n"
        "import_pybullet_quietly()\n"
        "from pushgrasp.sim.workcell import WorkCell\n"
        "if __name__ == '__main__':\n"
        "    print(map_processes(partial(partial, issubclass, WorkCell), [object, int], workers=2))\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[True, False]"
    assert "pybullet build time" not in result.stderr
