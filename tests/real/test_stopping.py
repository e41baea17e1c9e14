"""How ``pushgrasp real calibrate`` and ``run`` end: the devices closed always; on Ctrl-C or a device's error
the arm stopped first, the reason said and the exit code set (``pushgrasp.real.cli._stopping``)."""

import pytest

from pushgrasp.io import INTERRUPTED
from pushgrasp.real.arm import ArmError
from pushgrasp.real.cli import _stopping


class _Arm:
    def __init__(self, calls: list[str]) -> None:
        self.calls = calls

    def stop(self) -> None:
        self.calls.append("stop")


class _Devices:
    def __init__(self) -> None:
        self.calls: list[str] = []
        self.arm = _Arm(self.calls)

    def close(self) -> None:
        self.calls.append("close")


def test_work_that_ends_closes_the_devices_and_stops_nothing():
    devices = _Devices()
    with _stopping(devices, "run", lambda: "unused"):
        devices.calls.append("work")
    assert devices.calls == ["work", "close"]


def test_ctrl_c_stops_the_arm_says_what_was_kept_and_exits_interrupted(capsys):
    devices, done = _Devices(), []
    with pytest.raises(SystemExit) as exit_, _stopping(devices, "run", lambda: f"{len(done)} trial(s) kept"):
        done.append(1)  # the message is built when the interrupt comes, from what finished by then
        raise KeyboardInterrupt
    assert exit_.value.code == INTERRUPTED
    assert devices.calls == ["stop", "close"]
    assert capsys.readouterr().err == "pushgrasp real run: 1 trial(s) kept\n"


def test_a_device_error_stops_the_arm_and_exits_1_with_its_message(capsys):
    devices = _Devices()
    with pytest.raises(SystemExit) as exit_, _stopping(devices, "calibrate", lambda: "unused"):
        raise ArmError("protective stop")
    assert exit_.value.code == 1 and devices.calls == ["stop", "close"]
    assert capsys.readouterr().err == "pushgrasp real calibrate: stopped: protective stop\n"


def test_any_other_error_is_not_taken_for_a_device_stop_but_the_devices_still_close():
    devices = _Devices()
    with pytest.raises(ZeroDivisionError), _stopping(devices, "run", lambda: "unused"):
        _ = 1 / 0
    assert devices.calls == ["close"]
