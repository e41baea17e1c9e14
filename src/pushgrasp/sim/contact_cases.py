"""Canonical contact scenes and the grasps tried on them: what the work cell's contact physics is checked
against (``benchmarks/physics/bench_contact.py``, ``tests/sim/test_contact_cases.py``).

Each row is one grasp kind on one scene of VPG's 5 cm cubes (``4.obj``) and 50×50×100 mm cuboids lying on
a long side (``6.obj``), beside the outcome a real UR5 + Robotiq 2F-85 would have. Geometry the rows rely
on (``GripperSpec``): the open pads' inner faces are 42.5 mm from the grasp point, their outer faces
54.5 mm, each pad 22 mm wide across the closing axis. A trial jitters the scene as a whole (its centre by up
to ``jitter`` metres, its yaw by up to ``yaw_jitter`` radians), lays it out in a :class:`WorkCell`, observes
it and runs the grasp through ``WorkCell.execute`` — the path training and evaluation take — recording what
the grasp removed, how far the other blocks moved and turned, the peak force on the open gripper (the
approach's press, not the grip) and the top speed of any block left behind.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pybullet_utils.bullet_client import BulletClient

from pushgrasp.sim.arranged import layout_case, placed
from pushgrasp.sim.robots.base import Robot
from pushgrasp.sim.scenes import turn_angle
from pushgrasp.sim.workcell import WorkCell

CUBE, CUBOID = "4.obj", "6.obj"
"""VPG's 50 mm cube and its 50×50×100 mm cuboid (in the ``blocks`` set)."""
TOUCH = 0.0005
"""Gap between "flush" neighbours as laid out (arranged scenes draw 0.5–2 mm)."""
HALF = 0.025
"""Half the cubes' side."""
PAD_CENTRE = 0.0485
"""Distance from the grasp point to an open pad's centre: (stroke + pad thickness) / 2."""
PAD_THICKNESS = 0.012
CHANGE_SHIFT = 0.003
"""A block left behind that moved more than this (metres) changed the scene."""
CHANGE_TURN = math.radians(5.0)
"""... or turned more than this."""
THROWN_SPEED = 1.0
"""m/s: a block left behind moving this fast was thrown."""


@dataclass(frozen=True)
class ContactScene:
    """Objects by mesh name, footprint centre in the scene frame (metres) and quarter turns; ``target`` is the
    object the grasps aim at."""

    name: str
    objects: tuple[tuple[str, tuple[float, float], int], ...]
    target: int = 0
    edge: bool = False
    """Placed against the workspace's +y edge instead of at its centre."""


def _pair(gap: float, name: str) -> ContactScene:
    c = HALF + gap / 2
    return ContactScene(name, ((CUBE, (-c, 0.0), 0), (CUBE, (c, 0.0), 0)))


SCENES: dict[str, ContactScene] = {
    s.name: s
    for s in (
        ContactScene("lone", ((CUBE, (0.0, 0.0), 0),)),
        _pair(TOUCH, "flush-pair"),
        ContactScene(
            "pack-2x2",
            tuple(
                (CUBE, (sx * (HALF + TOUCH / 2), sy * (HALF + TOUCH / 2)), 0)
                for sx, sy in ((-1, -1), (1, -1), (-1, 1), (1, 1))
            ),
        ),
        ContactScene(
            "cuboids-side-by-side",
            # lying along x (100 mm), long sides flush across y
            tuple((CUBOID, (0.0, s * (HALF + TOUCH / 2)), 1) for s in (-1, 1)),
        ),
        _pair(0.005, "gap-5"),
        _pair(0.015, "gap-15"),
        _pair(0.030, "gap-30"),
        ContactScene("edge", ((CUBE, (0.0, 0.0), 0),), edge=True),
    )
}


@dataclass(frozen=True)
class ContactRow:
    """One grasp kind on one scene: the grasp point relative to the target's centre and the closing angle,
    both in the scene frame, and the outcome a real cell would have."""

    scene: str
    kind: str
    offset: tuple[float, float]
    angle: float
    expect_success: bool | None
    """``None``: either outcome is physical."""
    expectation: str
    max_shift: float = CHANGE_SHIFT
    """Blocks left behind move less than this (metres) during the grasp, grasp or not; and none is thrown
    (:data:`THROWN_SPEED`), in any row."""
    push: tuple[tuple[float, float], float] | None = None
    """A push first (start relative to the target's centre, heading; scene frame); the grasp then aims at
    the target where the push left it, ``offset`` and ``angle`` turned with it."""

    @property
    def name(self) -> str:
        return f"{self.scene}/{self.kind}"


def _gap_row(gap: float) -> ContactRow:
    # The grasp point set so the pad on the neighbour's side hangs centred in the gap.
    dx = -(PAD_CENTRE - HALF - gap / 2)
    side = (gap - PAD_THICKNESS) / 2  # clearance on each side of the pad
    if side <= 0:
        expect, text = False, "the pad is thicker than the gap and lands on the edges: fails"
    elif side < 0.005:  # the 2 mm jitter and the 3 mm floor margin
        expect, text = None, f"{side * 1000:.1f} mm each side of the pad: enters or stops on an edge"
    else:
        expect, text = True, "the far pad enters the gap and the grasp holds"
    return ContactRow(f"gap-{round(gap * 1000)}", "pad-in-gap", (dx, 0.0), 0.0, expect, text)


ROWS: tuple[ContactRow, ...] = (
    ContactRow("lone", "centred", (0.0, 0.0), 0.0, True, "succeeds"),
    ContactRow("lone", "diagonal", (0.0, 0.0), math.pi / 4, True, "succeeds across the corners (71 mm)"),
    ContactRow("flush-pair", "across", (0.0, 0.0), 0.0, False, "a pad lands on the neighbour: fails"),
    ContactRow("flush-pair", "along", (0.0, 0.0), math.pi / 2, True, "pads clear the seam: succeeds"),
    ContactRow(
        "flush-pair",
        "on-seam",
        (HALF + TOUCH / 2, 0.0),
        math.pi / 2,
        None,
        "both blocks between the pads: both carried, or nothing",
    ),
    ContactRow("pack-2x2", "across", (0.0, 0.0), 0.0, False, "a pad lands on the neighbour: fails"),
    ContactRow("pack-2x2", "along", (0.0, 0.0), math.pi / 2, False, "a pad lands on the neighbour: fails"),
    ContactRow("pack-2x2", "diagonal", (0.0, 0.0), math.pi / 4, False, "a pad lands on the far block: fails"),
    ContactRow(
        "cuboids-side-by-side", "across", (0.0, 0.0), math.pi / 2, False, "a pad lands on the neighbour"
    ),
    ContactRow("cuboids-side-by-side", "along", (0.0, 0.0), 0.0, False, "100 mm is wider than the stroke"),
    ContactRow(
        "cuboids-side-by-side",
        "corner-diagonal",
        (-0.032, -0.011),
        3 * math.pi / 4,
        None,
        "both pads clear, closing on a 90° corner of a bar 106 mm across the diagonal: the pads press the"
        " two faces and push the bar into its neighbour, or lift it by the corner and let it slip; nothing"
        " thrown",
        max_shift=math.inf,
    ),
    ContactRow(
        "pack-2x2",
        "corner-diagonal",
        (-0.004, -0.004),
        3 * math.pi / 4,
        None,
        "across the outer corner cube's diagonal (71 mm), pads 1–3 mm clear of the neighbours: with 2 mm of"
        " jitter a pad may graze a neighbour's corner and push it by a few mm",
        max_shift=0.01,
    ),
    ContactRow("gap-5", "centred-in-gap", (HALF + 0.0025, 0.0), 0.0, False, "pads land on both tops"),
    ContactRow(
        "gap-5",
        "along-gap",
        (HALF + 0.0025, 0.0),
        math.pi / 2,
        None,
        "each 22 mm pad spans the gap, on both blocks' faces: both carried, or nothing",
    ),
    _gap_row(0.005),
    _gap_row(0.015),
    _gap_row(0.030),
    ContactRow("edge", "towards-edge", (0.0, 0.0), math.pi / 2, True, "the table goes on past the edge"),
    ContactRow(
        "flush-pair",
        "push-along-seam-then-across",
        (0.0, 0.0),
        0.0,
        True,
        "a push along the seam slides the block clear of its neighbour: the grasp across then holds",
        push=((0.0, -(HALF + 0.015)), math.pi / 2),
    ),
)
"""Every row of the contact bench."""


class StepWatch:
    """While active (``with``), every simulation step of ``client`` records the net force on ``robot``'s
    open gripper (the approach's press, not the grip: ``approach_loads``) and each of ``bodies``' top speed,
    top downward speed and top speed across the table (m/s)."""

    def __init__(self, client: BulletClient, robot: Robot, bodies: Sequence[int]) -> None:
        self.client, self.robot, self.bodies = client, robot, list(bodies)
        self.approach_loads: list[float] = []
        self.speed = dict.fromkeys(self.bodies, 0.0)
        self.fall = dict.fromkeys(self.bodies, 0.0)
        self.sideways = dict.fromkeys(self.bodies, 0.0)

    @property
    def peak_force(self) -> float:
        return max(self.approach_loads, default=0.0)

    def pressing(self, force: float) -> int:
        """Steps of the approach at or above ``force`` newtons."""
        return sum(load >= force for load in self.approach_loads)

    def __enter__(self) -> StepWatch:
        client, robot, step = self.client, self.robot, self.client.stepSimulation
        open_width = robot.spec.stroke - 0.002

        def watched_step() -> None:
            step()
            if robot.gripper_width() >= open_width:
                self.approach_loads.append(robot.contact_load())
            for b in self.bodies:
                velocity = client.getBaseVelocity(b)[0]
                self.speed[b] = max(self.speed[b], float(np.linalg.norm(velocity)))
                self.fall[b] = max(self.fall[b], -float(velocity[2]))
                self.sideways[b] = max(self.sideways[b], math.hypot(velocity[0], velocity[1]))

        client.stepSimulation = watched_step  # an instance attribute shadows BulletClient's __getattr__
        return self

    def __exit__(self, *_: object) -> None:
        del self.client.stepSimulation


def _yaw(client: object, body: int) -> float:
    return float(client.getEulerFromQuaternion(client.getBasePositionAndOrientation(body)[1])[2])


def _rotate(v: Sequence[float], yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def contact_trial(
    cell: WorkCell,
    row: ContactRow,
    rng: np.random.Generator,
    jitter: float = 0.002,
    yaw_jitter: float = math.radians(3.0),
    num_rotations: int = 16,
) -> dict:
    """One jittered grasp of ``row`` in ``cell``: success, blocks removed, the other blocks' shift (m) and
    turn (rad), the peak force on the open gripper (N) and the top speed of a block left behind (m/s)."""
    scene = SCENES[row.scene]
    ws = cell.workspace
    yaw = float(rng.uniform(-yaw_jitter, yaw_jitter))
    shift = rng.uniform(-jitter, jitter, size=2)
    if scene.edge:  # the target's outer face 2 mm inside the +y edge
        center = np.array([ws.center[0] + shift[0], ws.y_max - 0.002 - HALF - abs(shift[1])])
    else:
        center = np.asarray(ws.center) + shift
    specs = cell.object_set
    layout = placed([(specs.get(m), xy, q) for m, xy, q in scene.objects], center, yaw)
    cell.reset_scene(rng, scene="case", case_objects=layout_case(layout))
    target_xy = center + _rotate(scene.objects[scene.target][1], yaw)
    client, robot = cell.client, cell.robot
    ids = cell.object_ids()
    pushed = None
    if row.push is not None:
        (start, heading), target = row.push, ids[scene.target]
        turn0 = _yaw(client, target)
        _, depth = cell.observe()
        push_xy = target_xy + _rotate(start, yaw)
        k = round((heading + yaw) / (2 * math.pi / num_rotations)) % num_rotations
        pushed = cell.execute(
            0, k, *ws.world_to_pixel(float(push_xy[0]), float(push_xy[1])), depth, num_rotations
        )
        if target not in cell.object_ids():  # pushed out of the workspace
            return {
                "success": False,
                "removed": 0,
                "fault": "target pushed out",
                "shift": 0.0,
                "turn": 0.0,
                "force": 0.0,
                "speed": 0.0,
            }
        yaw += _yaw(client, target) - turn0
        target_xy = np.array(client.getBasePositionAndOrientation(target)[0][:2])
        ids = cell.object_ids()
    spot = target_xy + _rotate(row.offset, yaw)
    rotation = round((row.angle + (yaw if row.push is not None else 0.0)) / (2 * math.pi / num_rotations))
    rotation %= num_rotations
    row_px, col_px = ws.world_to_pixel(float(spot[0]), float(spot[1]))
    _, depth = cell.observe()
    before = {b: client.getBasePositionAndOrientation(b) for b in ids}
    with StepWatch(client, robot, ids) as watch:
        outcome = cell.execute(1, rotation, int(row_px), int(col_px), depth, num_rotations)
    left = set(cell.object_ids())
    shifts, turns, speeds = [], [], []
    for b in ids:
        if b not in left:
            continue
        (p0, q0), (p1, q1) = before[b], client.getBasePositionAndOrientation(b)
        shifts.append(float(np.linalg.norm(np.subtract(p1[:2], p0[:2]))))
        turns.append(turn_angle(q0, q1))
        speeds.append(watch.speed[b])
    return {
        "success": bool(outcome.grasp_success),
        "removed": len(ids) - len(left),
        "fault": outcome.sim_fault or (pushed.sim_fault if pushed is not None else None),
        "shift": max(shifts, default=0.0),
        "turn": max(turns, default=0.0),
        "force": watch.peak_force,
        "speed": max(speeds, default=0.0),
    }


def run_row(cell: WorkCell, row: ContactRow, trials: int, seed: int = 0, **jitter: float) -> dict:
    """``trials`` jittered grasps of ``row``: rates, the other blocks' shift and turn, peak force and speed,
    and whether every trial lies within the row's expectation."""
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials!r}")
    rng = np.random.default_rng(seed)
    runs = [contact_trial(cell, row, rng, **jitter) for _ in range(trials)]
    changed = [r["shift"] > CHANGE_SHIFT or r["turn"] > CHANGE_TURN for r in runs]
    success = [r["success"] for r in runs]
    within = all(
        (row.expect_success is None or s == row.expect_success)
        and r["shift"] < row.max_shift
        and r["speed"] < THROWN_SPEED
        for s, r in zip(success, runs)
    )
    shifts = np.array([r["shift"] for r in runs])
    return {
        "row": row.name,
        "expectation": row.expectation,
        "expect_success": row.expect_success,
        "trials": trials,
        "success_rate": float(np.mean(success)),
        "change_rate": float(np.mean(changed)),
        "removed_max": max(r["removed"] for r in runs),
        "shift_median_mm": float(np.median(shifts) * 1000),
        "shift_max_mm": float(shifts.max() * 1000),
        "turn_max_deg": math.degrees(max(r["turn"] for r in runs)),
        "force_max_n": max(r["force"] for r in runs),
        "speed_max": max(r["speed"] for r in runs),
        "thrown": sum(r["speed"] >= THROWN_SPEED for r in runs),
        "faults": sum(r["fault"] is not None for r in runs),
        "within": within,
    }
