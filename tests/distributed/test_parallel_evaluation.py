"""``evaluate`` over Ray actors gives the serial result, wall times apart, pictures included."""

import pytest

from cli_helpers import without_wall_times
from pushgrasp.distributed import RayOptions
from pushgrasp.evaluation.evaluate import EvaluationConfig, evaluate


@pytest.mark.parametrize("who", ["heuristic", "checkpoint"])
def test_parallel_result_equals_the_serial_one(ray_local, trained_run, tmp_path, who):
    config = EvaluationConfig(
        protocol="clutter",
        trials=4,
        objects=3,
        seed=5,
        max_actions=6,
        agent="heuristic" if who == "heuristic" else None,
        checkpoint=None if who == "heuristic" else str(trained_run),
        torch_threads=1,
        save_pictures=str(tmp_path / "serial"),
        progress=False,
    )
    serial = evaluate(config)
    parallel = evaluate(
        EvaluationConfig(**{**config.__dict__, "save_pictures": str(tmp_path / "parallel")}),
        ray=RayOptions(workers=2),
    )
    assert len(serial["trials"]) == 4
    assert without_wall_times(parallel) == without_wall_times(serial)
    names = sorted(p.relative_to(tmp_path / "serial") for p in (tmp_path / "serial").rglob("*.*"))
    assert names and names == sorted(
        p.relative_to(tmp_path / "parallel") for p in (tmp_path / "parallel").rglob("*.*")
    )
    if who == "checkpoint":
        assert any(name.suffix == ".png" for name in names)  # the first trial's Q-maps came back too
