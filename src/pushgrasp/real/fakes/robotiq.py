"""A fake Robotiq URCap: a real TCP server on 127.0.0.1 that speaks the URCap's ASCII protocol and moves
simulated fingers, so :class:`~pushgrasp.real.robotiq.RobotiqGripper` is tested over a socket.

The fingers move at the 2F-85's speeds (20–150 mm/s by ``SPE``), stop on an object between the pads
(``object_width``: metres, or a callable asked as each close starts — the simulator's answer in an
end-to-end run) with ``OBJ`` = 2, and at the request otherwise (``OBJ`` = 3); activation takes ``activation_seconds``.
``freeze()`` stops it answering (a cable pulled) and ``fault(code)`` raises a fault, for the timeout and
error paths; ``link_fault=("garbage" | "drop", n)`` spoils the link at the ``n``-th line received (an answer
of noise, or the connection closed), for the soak of the real path (``benchmarks/transfer/soak_real.py``).
"""

from __future__ import annotations

import socket
import threading
import time
from collections.abc import Callable

from pushgrasp.real.robotiq import STROKE

__all__ = ["FakeRobotiq"]

_MIN_SPEED, _MAX_SPEED = 0.020, 0.150  # m/s of the finger gap, SPE 0 … 255
LINK_FAULTS = ("garbage", "drop")


class FakeRobotiq:
    """``with FakeRobotiq() as fake: RobotiqGripper("127.0.0.1", fake.port)``."""

    def __init__(
        self,
        object_width: float | Callable[[], float | None] | None = None,
        activation_seconds: float = 0.2,
        time_scale: float = 1.0,
        closed_position: int = 228,
        on_open: Callable[[], None] | None = None,
        link_fault: tuple[str, int] | None = None,
    ) -> None:
        if link_fault is not None and (link_fault[0] not in LINK_FAULTS or int(link_fault[1]) < 1):
            raise ValueError(f"link_fault must be (one of {LINK_FAULTS}, n >= 1), got {link_fault!r}")
        self.link_fault = link_fault
        self.object_width = object_width
        self.on_open = on_open  # asked as each opening starts (the simulated fingers open too)
        self.activation_seconds = activation_seconds
        self.time_scale = time_scale  # > 1: fingers move faster than the real ones (short tests)
        self.closed_position = closed_position  # where the pads meet: a real unit's counts, not 255
        self.regs = {"ACT": 0, "GTO": 0, "POS": closed_position, "PRE": 0, "SPE": 255, "FOR": 150, "STA": 0,
                     "OBJ": 0, "FLT": 0}  # fmt: skip
        self._position = float(closed_position)  # an unactivated gripper's fingers are wherever; say closed
        self._target = self._position
        self._moving_since = time.monotonic()
        self._activating_since: float | None = None
        self._object: float | None = None  # the width the current motion closes on
        self._frozen = threading.Event()
        self._lock = threading.Lock()
        self._server = socket.create_server(("127.0.0.1", 0))
        self.port = self._server.getsockname()[1]
        self.lines: list[str] = []
        """Every line received, in order (tests read what the client sent)."""
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    # -- control from a test
    def freeze(self) -> None:
        self._frozen.set()

    def fault(self, code: int) -> None:
        with self._lock:
            self.regs["FLT"] = code

    def close(self) -> None:
        try:  # wakes the accepting thread, which a bare close() leaves listening on Linux
            self._server.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._server.close()
        self._thread.join(timeout=5)

    def __enter__(self) -> FakeRobotiq:
        return self

    def __exit__(self, *_: object) -> None:
        self.close()

    # -- the simulated gripper
    def _counts_per_metre(self) -> float:
        return self.closed_position / STROKE

    def _stop_position(self) -> tuple[float, int]:
        """Where a motion to the request ends, and the OBJ it ends with."""
        request = min(float(self.regs["PRE"]), float(self.closed_position))
        width = self._object
        if request > self._position and width is not None and width > 0:  # closing on an object
            contact = self.closed_position - width * self._counts_per_metre()
            if contact < request:
                return max(contact, self._position), 2
        return request, 3

    def _update(self) -> None:
        now = time.monotonic()
        if self._activating_since is not None:
            if (now - self._activating_since) * self.time_scale >= self.activation_seconds:
                self.regs["STA"], self._activating_since = 3, None
                self._position = 0.0  # activation ends with the fingers open
                self.regs.update(OBJ=3, POS=0, PRE=0)
            return
        if self.regs["STA"] != 3 or not self.regs["GTO"]:
            return
        stop, obj = self._stop_position()
        speed = _MIN_SPEED + (_MAX_SPEED - _MIN_SPEED) * self.regs["SPE"] / 255
        step = speed * self._counts_per_metre() * (now - self._moving_since) * self.time_scale
        self._moving_since = now
        if abs(stop - self._position) <= step:
            self._position = stop
            self.regs["OBJ"] = obj
        else:
            self._position += step if stop > self._position else -step
            self.regs["OBJ"] = 0
        self.regs["POS"] = round(self._position)

    def _answer(self, line: str) -> str:
        words = line.split()
        with self._lock:
            self._update()
            if len(words) == 2 and words[0] == "GET" and words[1] in self.regs:
                return f"{words[1]} {self.regs[words[1]]}"
            if len(words) >= 3 and words[0] == "SET" and len(words) % 2 == 1:
                pairs = list(zip(words[1::2], words[2::2], strict=True))
                if not all(name in self.regs and value.isdigit() for name, value in pairs):
                    return "?"
                for name, value in pairs:
                    self._set(name, int(value))
                return "ack"
        return "?"

    def _set(self, name: str, value: int) -> None:
        if name == "ACT":
            if value and not self.regs["ACT"]:
                self.regs["STA"], self._activating_since = 1, time.monotonic()
            elif not value:
                self.regs.update(STA=0, GTO=0, FLT=0)
                self._activating_since = None
            self.regs["ACT"] = value
        elif name == "POS":
            self.regs["PRE"] = min(value, 255)
            self.regs["OBJ"] = 0
            self._moving_since = time.monotonic()
            self._object = None
            if value > self._position:  # what is between the pads is asked once per close, as it starts
                self._object = self.object_width() if callable(self.object_width) else self.object_width
            elif value < self._position and self.on_open is not None:
                self.on_open()
        elif name == "GTO":
            self.regs["GTO"] = value
            self._moving_since = time.monotonic()
        elif name in ("SPE", "FOR"):
            self.regs[name] = value

    def _serve(self) -> None:
        while True:
            try:
                connection, _ = self._server.accept()
            except OSError:  # closed
                return
            threading.Thread(target=self._talk, args=(connection,), daemon=True).start()

    def _talk(self, connection: socket.socket) -> None:
        buffer = b""
        with connection:
            while True:
                try:
                    chunk = connection.recv(1024)
                except OSError:
                    return
                if not chunk:
                    return
                buffer += chunk
                while b"\n" in buffer:
                    raw, _, buffer = buffer.partition(b"\n")
                    line = raw.decode("ascii", errors="replace").strip()
                    self.lines.append(line)
                    if self._frozen.is_set():
                        continue
                    if self.link_fault is not None and len(self.lines) >= self.link_fault[1]:
                        if self.link_fault[0] == "drop":
                            return  # the connection closes with the block
                        connection.sendall(b"\x15#?~ noise\n")
                        continue
                    connection.sendall(self._answer(line).encode("ascii") + b"\n")
