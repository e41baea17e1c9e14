"""A JAKA Zu arm (the paper's) behind the same :class:`~pushgrasp.real.arm.Arm` interface, through JAKA's
``jkrc`` Python SDK — which is not on PyPI: it ships with the controller's SDK download (``jkrc.so`` /
``jkrc.pyd`` and its ``libjakaAPI``), to put on ``PYTHONPATH``.

``jkrc`` answers every call with a tuple whose first element is an error code (0: success); the codes of
``jkerr.h`` are turned into what to do (:data:`JAKA_ERRORS`). It speaks millimetres and RPY angles (radians,
fixed axes x-y-z, as JAKA's manual gives the TCP pose); the poses given here are UR's (metres, axis-angle)
and are converted on the way in and out. An emergency stop, a collision protection stop or a limit stops
the run (:class:`~pushgrasp.real.arm.ArmStopped`); nothing retries by itself, and ``collision_recover`` is
only called when a person asks (``real check --unlock``). The SDK reports no serial number, so a calibration
is tied to the controller's address.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from pushgrasp.real.arm import Arm, ArmError, ArmStopped
from pushgrasp.real.safety import SafetyLimits

__all__ = ["JAKA_ERRORS", "JakaArm", "import_jkrc", "jaka_pose", "ur_pose"]

ABSOLUTE = 0
"""``jkrc``'s ``move_mode`` for a target in the base frame (1 is a relative move)."""

JAKA_ERRORS = {
    2: "the controller does not support this call: update the controller's software and use the SDK of the "
       "same version",
    -1: "no valid connection (not logged in): check the address, and that no other program holds the robot",
    -2: "an invalid parameter was sent (a pose or speed out of range)",
    -3: "cannot reach the controller: check the network (same subnet, ping it) and that the controller is on",
    -4: "no inverse-kinematics solution: the pose is out of reach or past a joint limit",
    -5: "the emergency stop is pressed: release it, then power on and enable the robot in the JAKA app",
    -6: "the robot is not powered on: power it on in the JAKA app (or let `real run` do it)",
    -7: "the robot is not enabled: enable it in the JAKA app",
    -8: "the robot is not in servo mode",
    -9: "the robot must be disabled before it is powered off",
    -10: "a program is running on the controller: stop it in the JAKA app first",
    -11: "the controller cannot open a file it needs",
    -12: "the motion stopped abnormally (a collision or a limit): clear the cell, recover in the JAKA app "
         "(or `pushgrasp real check --arm jaka --unlock`), then start again",
    -14: "the controller's FTP service failed",
}  # fmt: skip
"""``jkerr.h``'s codes, as what to do."""
_STOPS = (-5, -12)


def import_jkrc() -> ModuleType:
    """JAKA's SDK module; an :class:`ArmError` saying where it comes from if it is missing."""
    try:
        return importlib.import_module("jkrc")
    except ImportError as error:
        raise ArmError(
            "the JAKA arm needs JAKA's jkrc SDK, which is not on PyPI: download the SDK for your controller "
            "version from JAKA, and put the folder holding jkrc.so (jkrc.pyd on Windows) and libjakaAPI on "
            f"PYTHONPATH and LD_LIBRARY_PATH ({error})"
        ) from error


def jaka_pose(pose: Any) -> list[float]:
    """A UR pose (metres, axis-angle) as ``jkrc``'s (millimetres, RPY radians)."""
    p = np.asarray(pose, dtype=float).reshape(-1)
    rpy = Rotation.from_rotvec(p[3:]).as_euler("xyz")
    return [*(1000.0 * p[:3]).tolist(), *rpy.tolist()]


def ur_pose(pose: Any) -> np.ndarray:
    """``jkrc``'s pose (millimetres, RPY radians) as a UR pose (metres, axis-angle)."""
    p = np.asarray(pose, dtype=float).reshape(-1)
    return np.concatenate([p[:3] / 1000.0, Rotation.from_euler("xyz", p[3:]).as_rotvec()])


class JakaArm(Arm):
    """A JAKA Zu 3/5/7/12 over ``jkrc`` (``jkrc``: the module, or a fake of it)."""

    brand = "JAKA"
    driver_arg = "jkrc"

    def __init__(self, robot_ip: str, limits: SafetyLimits, jkrc: Any = None, **options: Any) -> None:
        """``options``: :class:`~pushgrasp.real.arm.Arm`'s (speed, acceleration, dry_run, confirm, report)."""
        super().__init__(robot_ip, limits, **options)
        self.rc = (jkrc or import_jkrc()).RC(robot_ip)
        self.logged_in = False
        self._call("login")
        self.logged_in = True
        if not self.dry_run:  # a dry run only reads
            self._call("power_on")
            self._call("enable_robot")

    def _call(self, name: str, *args: Any) -> tuple:
        """``rc.name(*args)``'s values after its error code; a non-zero code as an :class:`ArmError` (an
        :class:`ArmStopped` for a stop) saying what to do."""
        answer = getattr(self.rc, name)(*args)
        answer = answer if isinstance(answer, tuple) else (answer,)
        code = int(answer[0])
        if code != 0:
            kind = ArmStopped if code in _STOPS else ArmError
            raise kind(
                f"{self.name}: {name} failed with code {code}: {JAKA_ERRORS.get(code, 'unknown code')}"
            )
        return answer[1:]

    def _flag(self, name: str) -> bool:
        return bool(self._call(name)[0])

    @property
    def serial(self) -> str:
        return f"jaka@{self.robot_ip}"

    def check_state(self) -> None:
        if self._flag("is_in_estop"):
            raise ArmStopped(f"{self.name}: {JAKA_ERRORS[-5]}")
        if self._flag("is_in_collision"):
            raise ArmStopped(
                f"{self.name}: collision protection stop — clear the cell, recover in the JAKA app (or "
                "`pushgrasp real check --arm jaka --unlock`), then start again"
            )
        if self._flag("is_on_limit"):
            raise ArmStopped(f"{self.name}: a joint is on its limit — jog it back in the JAKA app")

    def status(self) -> list[tuple[str, bool]]:
        lines = []
        for name, good, bad in (
            ("is_in_estop", "emergency stop released", "EMERGENCY STOP pressed"),
            ("is_in_collision", "no collision stop", "COLLISION STOP: recover it (--unlock)"),
            ("is_on_limit", "joints inside their limits", "a joint is ON ITS LIMIT"),
        ):
            flagged = self._flag(name)
            lines.append((f"JAKA at {self.robot_ip}: {bad if flagged else good}", not flagged))
        return lines

    def unlock_protective_stop(self) -> None:
        self._call("collision_recover")

    def tool_pose(self) -> np.ndarray:
        return ur_pose(self._call("get_tcp_position")[0])

    def reachable(self, pose: np.ndarray) -> bool:
        """The controller's inverse kinematics from the arm's joints now (a dry run has it too: it only reads)."""
        joints = self._call("get_joint_position")[0]
        answer = self.rc.kine_inverse(joints, jaka_pose(pose))
        return int(answer[0]) == 0

    def _send_move(self, target: list[float], speed: float, acceleration: float) -> bool:
        pose, mm_s, mm_s2 = jaka_pose(target), 1000.0 * speed, 1000.0 * acceleration
        if hasattr(self.rc, "linear_move_extend"):  # with an acceleration (SDK 2.x)
            answer = self.rc.linear_move_extend(pose, ABSOLUTE, True, mm_s, mm_s2, 0.0)
        else:
            answer = self.rc.linear_move(pose, ABSOLUTE, True, mm_s)
        code = int(answer[0] if isinstance(answer, tuple) else answer)
        if code in _STOPS:
            self.check_state()
            raise ArmStopped(f"{self.name}: linear_move stopped with code {code}: {JAKA_ERRORS[code]}")
        return code == 0

    def stop(self) -> None:
        if not self.dry_run:
            self.rc.motion_abort()

    def close(self) -> None:
        if self.logged_in:
            self.rc.logout()  # the robot stays powered and enabled, as the operator left it
            self.logged_in = False
