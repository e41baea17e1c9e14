"""Is the work cell's contact honest? Canonical grasps on canonical scenes beside what a real cell would do.

    python -m benchmarks.physics.bench_contact [--trials 20] [--rows flush-pair/across,...] [--robot floating]
        [--pad-friction 1.2] [--vpg-runs 2] [--out benchmarks/results/contact.json]

Every row of :data:`pushgrasp.sim.contact_cases.ROWS` (a lone cube, a flush pair, a 2×2 pack, long cuboids
side by side, cubes 5 / 15 / 30 mm apart, a cube against the workspace edge; grasps across a seam, along
it, diagonal, centred in a gap, a pad hung in a gap) ``--trials`` times, the scene jittered by ±2 mm and
±3°, through ``WorkCell.execute`` on the ortho heightmap at VPG's 2 mm. Per row: success rate,
scene-change rate (a block left behind moved > 3 mm or turned > 5°), median / max shift and max turn of the
blocks left behind, the peak force on the gripper, the top speed of a block left behind (thrown: ≥ 1 m/s)
and whether every trial lies within the row's written expectation (a block left behind at ≥ 1 m/s is outside
every row's). Exits 1 when a row does not.

Then the force of a descent meeting what the heightmap missed, per robot and approach speed. Then VPG's
heuristic on VPG's 11 test cases, ``--vpg-runs`` each: how many of its failed grasps changed the
scene (an object moved > 3 mm or turned > 5°; a run of identical misses on an unchanged scene counted once),
against the issue's bound of 20 %, and its completion. ``--rows none`` runs only this part, also on a checkout
of an earlier simulator (``PYTHONPATH=OLD/src``), for the figure before.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from benchmarks.common import write_report
from pushgrasp.agents.heuristic import HeuristicPolicy
from pushgrasp.agents.policy import GRASP
from pushgrasp.sim.env import PushGraspEnv
from pushgrasp.sim.robots import DEFAULT_GRIPPER, ROBOTS
from pushgrasp.sim.testcases import vpg_test_case_paths
from pushgrasp.sim.workcell import SIMULATOR_VERSION, WorkCell, WorkCellConfig

CHANGE_SHIFT = 0.003
"""As ``pushgrasp.sim.contact_cases.CHANGE_SHIFT``, repeated so the VPG-case part runs on a checkout from
before that module (``--rows none``): the earlier simulator's figure by the same count."""
CHANGE_TURN = math.radians(5.0)


def _poses(env: PushGraspEnv) -> dict[int, tuple]:
    client = env.cell.client
    return {b: client.getBasePositionAndOrientation(b) for b in env.cell.object_ids()}


def _change(before: dict[int, tuple], after: dict[int, tuple]) -> tuple[float, float]:
    """Largest shift (m) and turn (rad) of the objects present before and after."""
    shift = turn = 0.0
    for b, (p1, q1) in after.items():
        if b in before:
            p0, q0 = before[b]
            shift = max(shift, float(np.linalg.norm(np.subtract(p1[:2], p0[:2]))))
            turn = max(turn, 2.0 * math.acos(min(1.0, abs(float(np.dot(q0, q1))))))
    return shift, turn


def vpg_case_grasps(runs: int, seed: int) -> dict:
    """VPG's heuristic on VPG's 11 test cases, ``runs`` each: its failed grasps and how many changed the scene
    (an object moved > 3 mm or turned > 5°; a run of identical misses on an unchanged scene counted once)."""
    env = PushGraspEnv(
        scene="case",
        case_file=str(vpg_test_case_paths()[0]),
        object_set="blocks",
        resolution=0.002,
        max_actions=30,
    )
    policy = HeuristicPolicy(0.002, 16)
    failed = changed = grasps = cleared = 0
    shifts: list[float] = []
    per_case = {}
    try:
        for case_index, path in enumerate(vpg_test_case_paths()):
            case_failed = case_changed = 0
            for run in range(runs):
                obs, info = env.reset(seed=seed + 100 * case_index + run, options={"case_file": str(path)})
                rng = np.random.default_rng(seed + run)
                previous = None
                for _ in range(env.max_actions):
                    action = policy.act(obs, rng)
                    before = _poses(env)
                    obs, _, terminated, truncated, info = env.step(action.as_array())
                    if action.primitive != GRASP:
                        previous = None
                    else:
                        grasps += 1
                        if not info["grasp_success"]:
                            shift, turn = _change(before, _poses(env))
                            moved = shift > CHANGE_SHIFT or turn > CHANGE_TURN
                            key = tuple(action.as_array())
                            if moved or key != previous:  # a repeat of an identical miss counts once
                                failed += 1
                                case_failed += 1
                                changed += moved
                                case_changed += moved
                                shifts.append(shift)
                            previous = None if moved else key
                        else:
                            previous = None
                    if terminated or truncated:
                        break
                cleared += int(info["objects_left"] == 0)
            per_case[path.stem] = {"failed_grasps": case_failed, "changed": case_changed}
    finally:
        env.close()
    return {
        "runs": runs,
        "grasps": grasps,
        "failed_grasps": failed,
        "changed": changed,
        "changed_share": changed / failed if failed else 0.0,
        "shift_median_mm": float(np.median(shifts) * 1000) if shifts else 0.0,
        "completion": cleared / (runs * len(per_case)),
        "per_case": per_case,
    }


def approach_impacts(speeds: tuple[float, ...] = (0.05, 0.1, 0.4)) -> list[dict]:
    """The force of a descent meeting what the heightmap missed: a 5 cm cube under the +x pad of a grasp
    planned on a bare heightmap, approached at each speed by each robot; the peak net force on the open
    gripper and the steps at or above ``contact_force``."""
    from dataclasses import replace

    from pushgrasp.geometry.workspace import VPG_WORKSPACE as ws
    from pushgrasp.sim import primitives
    from pushgrasp.sim.client import create_client
    from pushgrasp.sim.contact_cases import StepWatch
    from pushgrasp.sim.robots import make_robot
    from pushgrasp.sim.table import create_table

    out = []
    for name in sorted(ROBOTS):
        for speed in speeds:
            client = create_client()
            try:
                create_table(client, ws)
                robot = make_robot(name)
                robot.load(client, ws)
                pad = 0.5 * (robot.spec.stroke + robot.spec.finger_thickness)
                shape = client.createCollisionShape(client.GEOM_BOX, halfExtents=[0.025] * 3)
                cube = client.createMultiBody(0.1, shape, -1, [-0.5 + pad, 0.0, 0.025])
                for _ in range(30):
                    client.stepSimulation()
                config = replace(
                    primitives.DEFAULT_PRIMITIVES, clearance=0.08, descend_speed=speed, approach_speed=speed
                )
                with StepWatch(client, robot, []) as watch:
                    result = primitives.grasp(
                        client, robot, ws, np.zeros(ws.shape), (-0.5, 0.0), 0.0, [cube], config
                    )
                out.append(
                    {
                        "robot": name,
                        "speed": speed,
                        "peak_n": watch.peak_force,
                        "steps_pressing": watch.pressing(config.contact_force),
                        "stopped": result.contact_stop,
                    }
                )
            finally:
                client.disconnect()
    return out


def run_rows(
    names: list[str], robot: str, trials: int, seed: int, pad_friction: float | None = None
) -> list[dict]:
    """The contact rows called ``names``, printed as they finish; ``pad_friction`` replaces the pads'
    lateral friction (``GripperSpec.finger_friction``)."""
    from pushgrasp.sim.contact_cases import CHANGE_SHIFT as shift
    from pushgrasp.sim.contact_cases import CHANGE_TURN as turn
    from pushgrasp.sim.contact_cases import ROWS, run_row

    if (shift, turn) != (CHANGE_SHIFT, CHANGE_TURN):
        raise SystemExit("bench_contact.py's scene-change thresholds differ from contact_cases'")
    gripper = (
        DEFAULT_GRIPPER if pad_friction is None else replace(DEFAULT_GRIPPER, finger_friction=pad_friction)
    )
    cell = WorkCell(WorkCellConfig(robot=robot, gripper=gripper, object_set="blocks", resolution=0.002))
    results = []
    start = time.perf_counter()
    print(
        f"{'row':44} {'expect':>6} {'succ':>5} {'chg':>5} {'med mm':>7} {'max mm':>7} {'turn°':>6} "
        f"{'F N':>6} {'v m/s':>6} ok"
    )
    try:
        for row in (r for r in ROWS if r.name in names):
            result = run_row(cell, row, trials, seed=seed)
            results.append(result)
            expect = {True: "grasp", False: "fail", None: "either"}[row.expect_success]
            print(
                f"{row.name:44} {expect:>6} {result['success_rate']:5.2f} {result['change_rate']:5.2f} "
                f"{result['shift_median_mm']:7.2f} {result['shift_max_mm']:7.2f} {result['turn_max_deg']:6.1f} "
                f"{result['force_max_n']:6.0f} {result['speed_max']:6.2f} {'yes' if result['within'] else 'NO'}",
                flush=True,
            )
    finally:
        cell.close()
    failed = [r["row"] for r in results if not r["within"]]
    print(
        f"{len(results) - len(failed)}/{len(results)} rows within expectation ({time.perf_counter() - start:.0f} s)"
    )
    if failed:
        print("outside expectation: " + ", ".join(failed))
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument(
        "--rows", help="comma-separated row names (scene/kind); default: all; none: only VPG's cases"
    )
    parser.add_argument("--robot", default="floating", choices=sorted(ROBOTS))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--vpg-runs", type=int, default=2, help="runs of VPG's heuristic per VPG test case (0: skip)"
    )
    parser.add_argument(
        "--pad-friction",
        type=float,
        help="the pads' lateral friction for the rows (default the gripper's; Bullet multiplies it by the"
        " object's 0.8): how much a row's outcome owes to it",
    )
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    if args.trials < 1 or args.vpg_runs < 0:
        parser.error(f"--trials must be >= 1 and --vpg-runs >= 0, got {args.trials}, {args.vpg_runs}")
    if args.pad_friction is not None and not 0 < args.pad_friction <= 5:
        parser.error(f"--pad-friction must be in (0, 5], got {args.pad_friction}")
    names: list[str] = []
    if args.rows != "none":
        from pushgrasp.sim.contact_cases import ROWS

        known = [r.name for r in ROWS]
        names = known if not args.rows else args.rows.split(",")
        unknown = sorted(set(names) - set(known))
        if unknown:
            parser.error(f"unknown rows {unknown}; rows are {known}")
    results = run_rows(names, args.robot, args.trials, args.seed, args.pad_friction) if names else []
    impacts = approach_impacts() if names else []  # simulator 3's config: not on an older checkout
    for i in impacts:
        print(
            f"approach meeting an unseen cube, {i['robot']} at {i['speed']} m/s: peak {i['peak_n']:.0f} N,"
            f" {i['steps_pressing']} step(s) at or above the contact force"
        )
    cases = None
    if args.vpg_runs > 0:
        cases = vpg_case_grasps(args.vpg_runs, args.seed)
        print(
            f"VPG's heuristic on VPG's 11 cases × {cases['runs']}: {cases['failed_grasps']} failed grasps "
            f"(of {cases['grasps']}), {cases['changed']} changed the scene ({100 * cases['changed_share']:.0f} %, "
            f"target ≤ 20 %), median shift {cases['shift_median_mm']:.1f} mm; completion "
            f"{100 * cases['completion']:.1f} %"
        )
    if args.out:
        write_report(
            args.out,
            simulator_version=SIMULATOR_VERSION,
            robot=args.robot,
            pad_friction=DEFAULT_GRIPPER.finger_friction if args.pad_friction is None else args.pad_friction,
            trials=args.trials,
            seed=args.seed,
            rows=results,
            approach_impacts=impacts,
            vpg_cases=cases,
        )
    return 1 if any(not r["within"] for r in results) else 0


if __name__ == "__main__":
    raise SystemExit(main())
