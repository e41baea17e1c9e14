"""The ``pushgrasp`` command's entry point: PyBullet imported with stderr closed to it, then the command line.

PyBullet's C extension prints its build time on stderr when it is imported, so every command, ``--help``
included, would start with that line. The package itself does not import PyBullet (its numpy floors need not),
so the entry point does, quietly (:mod:`pushgrasp.quiet_import`), before :mod:`pushgrasp.cli` pulls the
simulator in; the worker processes a command spawns do the same (:func:`pushgrasp.distributed.pool.map_processes`)."""

from __future__ import annotations

from pushgrasp.quiet_import import import_pybullet_quietly


def main(argv: list[str] | None = None) -> int:
    """``pushgrasp ARGS``."""
    import_pybullet_quietly()
    from pushgrasp.cli import main as cli_main

    return cli_main(argv)
