"""A two-node local Ray cluster (``ray.cluster_utils.Cluster``, one CPU per node), as a user's cluster of
two machines: a short evaluation and a short training run, each with two workers — which, one CPU each,
Ray can only place one per node."""

import os
from pathlib import Path

import pytest

from cli_helpers import TINY_TRAINING, without_wall_times
from pushgrasp.config.presets import make_config
from pushgrasp.distributed import RayOptions
from pushgrasp.distributed.apex import train_distributed
from pushgrasp.evaluation.evaluate import EvaluationConfig, evaluate
from pushgrasp.runs.logs import read_csv_rows

pytestmark = pytest.mark.slow

# The actors unpickle test helpers by module name (as in conftest.py's local Ray).
TEST_PATH = os.pathsep.join(str(p) for p in (Path(__file__).parent, Path(__file__).parents[1]))


@pytest.fixture(scope="module")
def two_nodes():
    ray = pytest.importorskip("ray", reason="the distributed tests need Ray: pip install -e '.[ray]'")
    from ray.cluster_utils import Cluster

    node = {"num_cpus": 1, "object_store_memory": 128 * 1024 * 1024}
    cluster = Cluster(
        initialize_head=True,
        head_node_args={**node, "include_dashboard": False, "_system_config": {"worker_niceness": 0}},
    )
    cluster.add_node(**node)
    cluster.wait_for_nodes()
    ray.init(
        address=cluster.address, runtime_env={"env_vars": {"PYTHONPATH": TEST_PATH}}, log_to_driver=False
    )
    yield ray, cluster
    ray.shutdown()
    cluster.shutdown()


def test_the_cluster_has_two_nodes_of_one_cpu(two_nodes):
    ray, _ = two_nodes
    assert len([n for n in ray.nodes() if n["Alive"]]) == 2
    assert ray.cluster_resources()["CPU"] == 2


def test_an_evaluation_across_both_nodes_equals_the_serial_one(two_nodes):
    config = EvaluationConfig(
        protocol="clutter", agent="heuristic", trials=3, objects=2, seed=4, progress=False
    )
    serial = evaluate(config)
    across = evaluate(config, ray=RayOptions(workers=2, address="auto"))
    assert without_wall_times(across) == without_wall_times(serial)


def test_a_training_run_across_both_nodes(two_nodes, tmp_path):
    config = make_config("fast", overrides=[*TINY_TRAINING, "distributed.actors=2"], iterations=8, seed=2)
    result = train_distributed(
        config, tmp_path / "run", ray=RayOptions(workers=2, address="auto"), progress=False
    )
    rows = read_csv_rows(tmp_path / "run" / "log.csv")
    assert result.iterations == 8 and len(rows) == 8
    assert result.actor_nodes == 2  # one actor on each node
    # both nodes' chunks reach the learner: the first chunks go out once both actors have started
    assert {int(r["episode"]) % 2 for r in rows} == {0, 1}
