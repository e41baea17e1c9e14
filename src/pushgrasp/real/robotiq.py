"""The Robotiq 2F-85 through the socket its URCap opens on the robot (port 63352, ASCII, one line each way).

The URCap's protocol: ``SET NAME VALUE [NAME VALUE …]`` answers ``ack``; ``GET NAME`` answers ``NAME value``.
The names used here: ``ACT`` (activation request), ``GTO`` (go to the requested position), ``POS`` (position
request on SET, actual position on GET; 0 = open … 255 = closed), ``SPE`` / ``FOR`` (speed and force, 0–255),
``PRE`` (the position request as the gripper echoes it: the request has arrived), ``STA`` (activation
status, :class:`GripperStatus`), ``OBJ`` (:class:`ObjectStatus`: moving, or why the fingers stopped) and ``FLT``
(fault code, 0 = none). This client never sends URScript, so it runs beside ur-rtde's control script.

Every wait has a timeout that raises :class:`RobotiqTimeout` naming what did not happen. A grasp holds an
object when the gripper reports that the fingers stopped on one while closing (``OBJ`` = 2), the signal VPG's
real robot uses, and the gap the fingers stopped at is wider than ``min_width`` (the second check: a
"contact" with the fingers all but closed is the pads meeting, not an object).
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "STROKE",
    "URCAP_PORT",
    "GraspResult",
    "GripperStatus",
    "ObjectStatus",
    "RobotiqError",
    "RobotiqGripper",
    "RobotiqTimeout",
]

URCAP_PORT = 63352
STROKE = 0.085
"""The 2F-85's largest gap between the pads, metres."""


class GripperStatus(IntEnum):
    """``GET STA``."""

    RESET = 0
    ACTIVATING = 1
    ACTIVE = 3


class ObjectStatus(IntEnum):
    """``GET OBJ``: whether the fingers move, and if not, why they stopped."""

    MOVING = 0
    STOPPED_OPENING = 1
    """Contact while opening (something outside the fingers)."""
    STOPPED_CLOSING = 2
    """Contact while closing: an object between the pads."""
    AT_REQUEST = 3
    """At the requested position, no contact."""


class RobotiqError(RuntimeError):
    """The gripper or its URCap answered something else than the protocol's answer, or not at all."""


class RobotiqTimeout(RobotiqError):
    """A wait on the gripper ran past its timeout."""


@dataclass(frozen=True)
class GraspResult:
    """What a close reported."""

    holding: bool
    """An object between the pads (``OBJ`` = 2 and the gap above ``min_width``)."""
    width: float
    """The gap the fingers stopped at, metres."""
    position: int
    """The gripper's own position, 0–255."""
    status: ObjectStatus


def _byte(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 255:
        raise ValueError(f"{name} must be an integer in 0..255, got {value!r}")
    return value


class RobotiqGripper:
    """A 2F-85 on a UR controller's URCap socket at ``host:port``.

    ``timeout`` bounds each reply; the waits take their own. The gap is linear in the position between
    ``open_position`` (``STROKE``) and ``closed_position`` (0 m); :meth:`calibrate` measures both on the
    gripper at hand, as units differ by a few counts."""

    def __init__(
        self,
        host: str,
        port: int = URCAP_PORT,
        timeout: float = 2.0,
        min_width: float = 0.002,
        open_position: int = 0,
        closed_position: int = 255,
        poll_seconds: float = 0.02,
        clock: Callable[[], float] = time.monotonic,
        dry_run: bool = False,
        report: Callable[[str], None] = print,
    ) -> None:
        if not timeout > 0 or not poll_seconds > 0:
            raise ValueError(f"timeout and poll_seconds must be > 0, got {timeout!r}, {poll_seconds!r}")
        if not 0.0 <= min_width < STROKE:
            raise ValueError(f"min_width must be in [0, {STROKE}) m, got {min_width!r}")
        self._check_range(_byte("open_position", open_position), _byte("closed_position", closed_position))
        self.host, self.port, self.timeout, self.min_width = host, port, timeout, min_width
        self.open_position, self.closed_position = open_position, closed_position
        self.poll_seconds, self.clock = poll_seconds, clock
        self.dry_run, self.report = dry_run, report  # a dry run reads the gripper, moves nothing
        try:
            self._socket = socket.create_connection((host, port), timeout=timeout)
        except OSError as error:
            raise RobotiqError(
                f"no Robotiq URCap answers at {host}:{port} ({error}): is the Robotiq Grippers URCap installed "
                "and the gripper plugged into the wrist connector? (Installation › URCaps › Gripper on the "
                "teach pendant shows it)"
            ) from error
        self._buffer = b""

    @staticmethod
    def _check_range(open_position: int, closed_position: int) -> None:
        if closed_position <= open_position:
            raise ValueError(
                f"closed_position ({closed_position}) must be above open_position ({open_position}): 0 is open"
            )

    # -- the protocol
    def close_connection(self) -> None:
        self._socket.close()

    def __enter__(self) -> RobotiqGripper:
        return self

    def __exit__(self, *_: object) -> None:
        self.close_connection()

    def _exchange(self, line: str) -> str:
        try:
            self._socket.sendall(line.encode("ascii") + b"\n")
            while b"\n" not in self._buffer:
                chunk = self._socket.recv(1024)
                if not chunk:
                    raise RobotiqError(
                        f"the URCap at {self.host}:{self.port} closed the connection after {line!r}"
                    )
                self._buffer += chunk
        except TimeoutError as error:
            raise RobotiqTimeout(
                f"no answer to {line!r} from {self.host}:{self.port} within {self.timeout} s"
            ) from error
        reply, _, self._buffer = self._buffer.partition(b"\n")
        return reply.decode("ascii", errors="replace").strip()

    def set(self, **values: int) -> None:
        """``SET NAME VALUE …`` in one line (``set(POS=100, SPE=255, FOR=150)``); the URCap must answer ``ack``."""
        line = "SET " + " ".join(f"{name} {int(value)}" for name, value in values.items())
        reply = self._exchange(line)
        if reply != "ack":
            raise RobotiqError(f"the gripper answered {reply!r} to {line!r}, expected 'ack'")

    def get(self, name: str) -> int:
        """``GET NAME``: the value the URCap answers (``NAME value``)."""
        reply = self._exchange(f"GET {name.upper()}")
        key, _, value = reply.partition(" ")
        if key != name.upper() or not value.strip().lstrip("-").isdigit():
            raise RobotiqError(
                f"the gripper answered {reply!r} to 'GET {name.upper()}', expected '{name.upper()} <n>'"
            )
        return int(value)

    def _wait(self, done: Callable[[], bool], what: str, timeout: float) -> None:
        deadline = self.clock() + timeout
        while not done():
            fault = self.get("FLT")
            if fault:
                raise RobotiqError(f"the gripper reports fault {fault} while waiting for {what}")
            if self.clock() > deadline:
                raise RobotiqTimeout(f"the gripper did not {what} within {timeout} s")
            time.sleep(self.poll_seconds)

    # -- what a primitive needs
    def status(self) -> GripperStatus:
        return GripperStatus(self.get("STA"))

    def activate(self, timeout: float = 10.0) -> None:
        """Activate (the fingers travel their full stroke once) unless active; then allow motion."""
        if self.dry_run:
            self.report("dry run: SET ACT 1, SET GTO 1 (the gripper activates)")
            return
        if self.get("STA") != GripperStatus.ACTIVE:
            self.set(ACT=0)  # clears a fault; activation starts from a reset gripper
            self.set(ACT=1)
            self._wait(lambda: self.get("STA") == GripperStatus.ACTIVE, "finish activating", timeout)
        self.set(GTO=1)

    def move(self, position: int, speed: int = 255, force: int = 150, timeout: float = 5.0) -> ObjectStatus:
        """Go to ``position`` (0 open … 255 closed) and wait until the fingers stop; why they stopped."""
        for name, value in (("position", position), ("speed", speed), ("force", force)):
            _byte(name, value)
        if self.dry_run:
            self.report(f"dry run: SET POS {position} SPE {speed} FOR {force}, SET GTO 1")
            return ObjectStatus.AT_REQUEST
        if self.get("STA") != GripperStatus.ACTIVE:
            raise RobotiqError("the gripper is not active: call activate() first (pushgrasp real check does)")
        self.set(POS=position, SPE=speed, FOR=force)
        self.set(GTO=1)
        self._wait(lambda: self.get("PRE") == position, f"take the request POS {position}", timeout)
        self._wait(lambda: self.get("OBJ") != ObjectStatus.MOVING, f"stop moving towards {position}", timeout)
        return ObjectStatus(self.get("OBJ"))

    def position(self) -> int:
        return self.get("POS")

    def width(self, position: int | None = None) -> float:
        """The gap between the pads in metres at ``position`` (default: where the fingers are)."""
        p = self.position() if position is None else position
        frac = (self.closed_position - p) / (self.closed_position - self.open_position)
        return float(min(max(frac, 0.0), 1.0) * STROKE)

    def open(self, speed: int = 255, force: int = 150, timeout: float = 5.0) -> float:
        """Open fully; the gap reached (less than the stroke if something outside the fingers stopped them)."""
        self.move(self.open_position, speed, force, timeout)
        return self.width()

    def close(self, speed: int = 255, force: int = 150, timeout: float = 5.0) -> GraspResult:
        """Close until the pads meet or squeeze an object; whether one is held (module docstring)."""
        status = self.move(self.closed_position, speed, force, timeout)
        position = self.closed_position if self.dry_run else self.position()
        width = self.width(position)
        holding = status == ObjectStatus.STOPPED_CLOSING and width > self.min_width
        return GraspResult(holding, width, position, status)

    def calibrate(self, timeout: float = 5.0) -> tuple[int, int]:
        """Measure the positions of the fully open and fully closed fingers (nothing between them) and use
        them for :meth:`width`; returns ``(open_position, closed_position)``."""
        self.move(0, timeout=timeout)
        opened = self.position()
        if self.move(255, timeout=timeout) == ObjectStatus.STOPPED_CLOSING:
            raise RobotiqError("calibration closed on an object: empty the gripper and calibrate again")
        closed = self.position()
        self._check_range(opened, closed)
        self.open_position, self.closed_position = opened, closed
        self.move(opened, timeout=timeout)
        return opened, closed
