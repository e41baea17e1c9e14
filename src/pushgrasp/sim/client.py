"""One PyBullet physics client per environment.

``pybullet_utils.bullet_client.BulletClient`` passes ``physicsClientId`` on every call, so several
simulators live side by side in one process and nothing touches a global default client.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator

import pybullet
from pybullet_utils.bullet_client import BulletClient

SIM_TIMESTEP = 1.0 / 240.0
"""Physics step in seconds (PyBullet's default)."""


def create_client(
    gui: bool = False, timestep: float = SIM_TIMESTEP, solver_iterations: int = 50
) -> BulletClient:
    """A fresh physics client with gravity, in DIRECT mode unless ``gui``."""
    with _quiet_stdout():
        client = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
    reset_world(client, timestep, solver_iterations)
    if gui:
        client.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)
    return client


def reset_world(client: BulletClient, timestep: float = SIM_TIMESTEP, solver_iterations: int = 50) -> None:
    """Remove every body and set the physics parameters again (``resetSimulation`` forgets them)."""
    client.resetSimulation()
    client.setGravity(0.0, 0.0, -9.81)
    client.setPhysicsEngineParameter(
        fixedTimeStep=timestep,
        numSolverIterations=solver_iterations,
        deterministicOverlappingPairs=1,
    )


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Hide what Bullet's C code prints to file descriptor 1 (``argv[0]=``), so ``--json`` stays pure JSON."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # pytest capture or no real stdout: nothing to protect
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
            yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
