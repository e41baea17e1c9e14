"""The Robotiq client against a fake URCap on a real TCP socket: activation, motion, object detection as the
grasp signal, calibration, and every wait's timeout and error."""

import pytest

from pushgrasp.real.fakes.robotiq import FakeRobotiq
from pushgrasp.real.robotiq import (
    STROKE,
    GripperStatus,
    ObjectStatus,
    RobotiqError,
    RobotiqGripper,
    RobotiqTimeout,
)

FAST = 20.0  # the fake's fingers 20× the real speed: a full stroke in ~30 ms


def _gripper(fake, **kw):
    return RobotiqGripper("127.0.0.1", fake.port, poll_seconds=0.005, **kw)


def test_activation_then_open_and_close_on_nothing():
    with FakeRobotiq(time_scale=FAST) as fake, _gripper(fake, closed_position=228) as gripper:
        assert gripper.status() == GripperStatus.RESET
        gripper.activate()
        assert gripper.status() == GripperStatus.ACTIVE
        assert fake.lines[1:3] == ["GET STA", "SET ACT 0"] and "SET ACT 1" in fake.lines
        assert gripper.open() == pytest.approx(STROKE)
        grasp = gripper.close()
        assert not grasp.holding and grasp.status == ObjectStatus.AT_REQUEST
        assert grasp.position == 228 and grasp.width == pytest.approx(0.0)
        assert "SET POS 228 SPE 255 FOR 150" in fake.lines  # one line, as the URCap takes it
        gripper.activate()  # already active: no second activation
        assert fake.lines.count("SET ACT 1") == 1


def test_an_object_between_the_pads_is_a_grasp():
    with (
        FakeRobotiq(object_width=0.03, time_scale=FAST) as fake,
        _gripper(fake, closed_position=228) as gripper,
    ):
        gripper.activate()
        grasp = gripper.close(speed=128, force=40)
        assert grasp.holding and grasp.status == ObjectStatus.STOPPED_CLOSING
        assert grasp.width == pytest.approx(0.03, abs=0.0005)
        assert gripper.open() == pytest.approx(STROKE)


def test_contact_with_the_pads_all_but_closed_is_not_a_grasp():
    # the finger-position check: an "object" of 1 mm is the pads meeting (or a sheet of paper)
    with (
        FakeRobotiq(object_width=0.001, time_scale=FAST) as fake,
        _gripper(fake, closed_position=228) as gripper,
    ):
        gripper.activate()
        grasp = gripper.close()
        assert grasp.status == ObjectStatus.STOPPED_CLOSING and not grasp.holding


def test_the_object_is_asked_at_each_close():
    widths = iter([None, 0.05])
    with FakeRobotiq(object_width=lambda: next(widths), time_scale=FAST) as fake, _gripper(fake) as gripper:
        gripper.activate()
        gripper.calibrate(timeout=2)  # first close: nothing
        assert (gripper.open_position, gripper.closed_position) == (0, 228)
        assert gripper.close().holding  # second close: a 50 mm object


def test_calibration_refuses_an_object_in_the_gripper():
    with FakeRobotiq(object_width=0.04, time_scale=FAST) as fake, _gripper(fake) as gripper:
        gripper.activate()
        with pytest.raises(RobotiqError, match="empty the gripper"):
            gripper.calibrate()


def test_waits_time_out_and_faults_are_reported():
    with FakeRobotiq(activation_seconds=60) as fake, _gripper(fake) as gripper:
        with pytest.raises(RobotiqTimeout, match=r"finish activating within 0\.05 s"):
            gripper.activate(timeout=0.05)
    with FakeRobotiq(time_scale=0.01) as fake, _gripper(fake) as gripper:  # fingers 100× too slow
        fake.activation_seconds = 0
        gripper.activate()
        with pytest.raises(RobotiqTimeout, match=r"stop moving towards 255 within 0\.05 s"):
            gripper.move(255, timeout=0.05)
    with FakeRobotiq(time_scale=FAST) as fake, _gripper(fake) as gripper:
        gripper.activate()
        fake.fault(7)
        with pytest.raises(RobotiqError, match="fault 7"):
            gripper.close()
    with FakeRobotiq() as fake, _gripper(fake, timeout=0.1) as gripper:
        fake.freeze()  # the cable pulled: no answer at all
        with pytest.raises(RobotiqTimeout, match="no answer to 'GET STA'"):
            gripper.status()


def test_a_spoilt_link_is_a_named_error_not_a_hang():
    with FakeRobotiq(time_scale=FAST, link_fault=("garbage", 1)) as fake, _gripper(fake) as gripper:
        with pytest.raises(
            RobotiqError, match=r"the gripper answered .*noise' to 'GET STA', expected 'STA <n>'"
        ):
            gripper.status()
    with FakeRobotiq(time_scale=FAST, link_fault=("drop", 1)) as fake, _gripper(fake) as gripper:
        with pytest.raises(RobotiqError, match="closed the connection after 'GET STA'"):
            gripper.status()
    with pytest.raises(ValueError, match="link_fault must be"):
        FakeRobotiq(link_fault=("melt", 1))


def test_bad_requests_are_refused_before_anything_is_sent():
    with FakeRobotiq(time_scale=FAST) as fake, _gripper(fake) as gripper:
        with pytest.raises(RobotiqError, match="not active"):
            gripper.move(100)
        gripper.activate()
        sent = len(fake.lines)
        for bad in (256, -1, 1.5, True):
            with pytest.raises(ValueError, match=r"position must be an integer in 0\.\.255"):
                gripper.move(bad)
        with pytest.raises(ValueError, match="force must be"):
            gripper.move(10, force=300)
        assert len(fake.lines) == sent
    with pytest.raises(ValueError, match="closed_position"):
        RobotiqGripper("127.0.0.1", 1, open_position=200, closed_position=100)


def test_no_urcap_says_what_to_check():
    with FakeRobotiq() as fake:
        port = fake.port
    with pytest.raises(RobotiqError, match=r"no Robotiq URCap answers at 127\.0\.0\.1.*URCap installed"):
        RobotiqGripper("127.0.0.1", port, timeout=0.5)


def test_a_dry_run_reads_the_gripper_and_moves_nothing():
    said = []
    with (
        FakeRobotiq(object_width=0.03, time_scale=FAST) as fake,
        _gripper(fake, dry_run=True, report=said.append) as gripper,
    ):
        gripper.activate()
        grasp = gripper.close()
        assert gripper.status() == GripperStatus.RESET  # never activated: nothing was sent
        assert not grasp.holding and not any(line.startswith("SET") for line in fake.lines)
        assert said == [
            "dry run: SET ACT 1, SET GTO 1 (the gripper activates)",
            "dry run: SET POS 255 SPE 255 FOR 150, SET GTO 1",
        ]
