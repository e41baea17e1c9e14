"""The project's benchmarks; run one from the repo root: ``python -m benchmarks.<group>.<name>``."""
