"""A real local Ray for the distributed tests (Ray ≥ 2.54 has no ``local_mode``), started once per module
and stopped after it; skipped with the reason when Ray is not installed."""

import os
from pathlib import Path

import pytest

# The actors unpickle the tests' worker classes by module name: put the test folders on their path.
TEST_PATH = os.pathsep.join(str(p) for p in (Path(__file__).parent, Path(__file__).parents[1]))


@pytest.fixture(scope="module")
def ray_local():
    ray = pytest.importorskip("ray", reason="the distributed tests need Ray: pip install -e '.[ray]'")
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        object_store_memory=256 * 1024 * 1024,
        log_to_driver=False,
        configure_logging=False,
        _system_config={"worker_niceness": 0},
        runtime_env={"env_vars": {"PYTHONPATH": TEST_PATH}},
    )
    yield ray
    ray.shutdown()
