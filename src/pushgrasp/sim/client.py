"""One PyBullet physics client per environment.

``pybullet_utils.bullet_client.BulletClient`` passes ``physicsClientId`` on every call, so several
simulators live side by side in one process and nothing touches a global default client.
"""

from __future__ import annotations

import pybullet
from pybullet_utils.bullet_client import BulletClient

SIM_TIMESTEP = 1.0 / 240.0
"""Physics step in seconds (PyBullet's default)."""


def create_client(gui: bool = False, timestep: float = SIM_TIMESTEP, solver_iterations: int = 50) -> BulletClient:
    """A fresh physics client with gravity, in DIRECT mode unless ``gui``."""
    client = BulletClient(connection_mode=pybullet.GUI if gui else pybullet.DIRECT)
    client.resetSimulation()
    client.setGravity(0.0, 0.0, -9.81)
    client.setPhysicsEngineParameter(
        fixedTimeStep=timestep,
        numSolverIterations=solver_iterations,
        deterministicOverlappingPairs=1,
    )
    if gui:
        client.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)
    return client
