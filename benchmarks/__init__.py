"""The project's benchmarks; run one from the repo root: ``python -m benchmarks.<group>.<name>``.

Importing the package imports PyBullet without its build-time banner, as the ``pushgrasp`` command does
(:mod:`pushgrasp.quiet_import`), so a benchmark's output starts with its own lines."""

from pushgrasp.quiet_import import import_pybullet_quietly

import_pybullet_quietly()
