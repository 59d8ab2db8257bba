"""Compiled kernels (numba) of the core's hot loops: the fast path beside the readable torch
reference in core/approximators.py and core/algorithms/. Each kernel is tested equal to its
reference (float64, relative 1e-10) in tests/test_kernels*.py; ``algorithm.backend`` chooses."""
