"""Every bad command is refused before anything is sent, naming the value and the limit it breaks."""

import math

import pytest

from pushgrasp.real.safety import SafetyLimits, UnsafeCommand, check_motion, check_path, check_pose

LIMITS = SafetyLimits()
GOOD = (-0.5, 0.0, 0.1, 0.0, math.pi, 0.0)


def test_good_commands_pass():
    check_pose(GOOD, LIMITS)
    check_pose((-0.5, 0.0, LIMITS.table_margin, 0, math.pi, 0), LIMITS)  # a grasp at the table
    check_motion(0.1, 0.5, LIMITS)
    check_path([GOOD, (-0.6, 0.1, 0.02, 0, math.pi, 0)], LIMITS)


@pytest.mark.parametrize(
    ("pose", "message"),
    [
        (
            (-0.9, 0.0, 0.1, 0, math.pi, 0),
            r"x = -0\.9000 m is outside the workspace box \[-0\.7500, -0\.2500\]",
        ),
        ((-0.5, 0.5, 0.1, 0, math.pi, 0), r"y = 0\.5000 m is outside the workspace box"),
        ((-0.5, 0.0, 0.5, 0, math.pi, 0), r"z = 0\.5000 m is outside the workspace box"),
        ((-0.5, 0.0, -0.01, 0, math.pi, 0), r"z = -0\.0100 m is outside"),
        (
            (-0.5, 0.0, 0.001, 0, math.pi, 0),
            r"z = 0\.0010 m is below the table \(0\.0000 m\) plus its margin",
        ),
        ((-0.5, math.nan, 0.1, 0, math.pi, 0), r"not finite"),
        ((-0.5, 0.0, 0.1, math.inf, math.pi, 0), r"not finite"),
        ((-0.5, 0.0, 0.1), r"got 3 numbers"),
    ],
)
def test_bad_poses_are_refused(pose, message):
    with pytest.raises(UnsafeCommand, match=message):
        check_pose(pose, LIMITS)


def test_unreachable_poses_are_refused_by_the_arms_answer():
    asked = []
    with pytest.raises(UnsafeCommand, match="not reachable within the arm's joint limits"):
        check_pose(GOOD, LIMITS, reachable=lambda p: asked.append(p) or False)
    assert len(asked) == 1  # asked only after the cheap checks passed
    check_pose(GOOD, LIMITS, reachable=lambda p: True)


@pytest.mark.parametrize(
    ("speed", "acceleration", "message"),
    [
        (0.5, 0.5, r"speed 0\.5 m/s is over the cap of 0\.25 m/s"),
        (0.1, 3.0, r"acceleration 3 m/s² is over the cap of 1\.2 m/s²"),
        (math.nan, 0.5, r"speed must be a finite number > 0"),
        (0.1, -1.0, r"acceleration must be a finite number > 0"),
        (0.0, 0.5, r"speed must be a finite number > 0"),
    ],
)
def test_bad_speeds_are_refused(speed, acceleration, message):
    with pytest.raises(UnsafeCommand, match=message):
        check_motion(speed, acceleration, LIMITS)


def test_a_push_leaving_the_box_is_refused_at_the_pose_that_leaves():
    push = [
        (-0.5, 0.0, 0.1, 0, math.pi, 0),
        (-0.5, 0.0, 0.02, 0, math.pi, 0),
        (-0.5, 0.45, 0.02, 0, math.pi, 0),
    ]
    with pytest.raises(UnsafeCommand, match=r"pose 3 of 3 of the path: y = 0\.4500 m is outside"):
        check_path(push, LIMITS)


def test_bad_limits_are_refused():
    with pytest.raises(ValueError, match="box_max must exceed box_min"):
        SafetyLimits(box_min=(0, 0, 0), box_max=(1, 0, 1))
    with pytest.raises(ValueError, match="max_speed must be a finite number > 0"):
        SafetyLimits(max_speed=0)
    with pytest.raises(ValueError, match="above the box's top"):
        SafetyLimits(table_z=0.5)
