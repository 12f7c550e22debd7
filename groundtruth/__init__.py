"""Ground truth for tests and benchmarks: rigged characters of ../shared/data and posed cases with known joints.

Not part of the rigwarp wheel; importable from the repository root (``python -m pytest``, ``python -m benchmarks.*``).
"""
