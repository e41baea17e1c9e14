"""The simulated work cell (PyBullet): table, robots, objects, scenes, primitives and the Gymnasium env."""
