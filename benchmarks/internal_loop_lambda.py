"""Internal-loop throughput of IRAWC(lambda) and SIRAWC(lambda) (6.1-6.3, 7.1.3) on one core:
sample updates per second, torch reference and numba kernel side by side in one process.

    python -m benchmarks.internal_loop_lambda [--seconds 3]

Fills each algorithm's database with 20 000 cart-pole fives along trajectories (so the recursion
(6.14) has successors to follow: trials of 200 steps, 1 % ending terminal; SIRAWC(lambda) keeps
the newest n2 = 2000) and times ``update(1000)`` (one control step's n_inf; torch's per-sample
loop in calls of 100). The numba kernel's first call (compilation, or loading numba's cache) is
reported apart and not counted. Kept beside benchmarks/internal_loop.py (IRAWC, SIRAWC) until
that file takes these rows.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from irl.core.algorithms import Algorithm, Transition, make_algorithm
from irl.core.plants import build_plant
from irl.tools.profiles import build_config

PROFILES = ("cartpole-irawc-lambda", "cartpole-sirawc-lambda")
MINIBATCHES = (1, 32, 128)


def filled(profile: str, backend: str, minibatch: int, n: int = 20_000) -> Algorithm:
    """The algorithm of ``profile`` with n fives along random-walk trajectories stored."""
    cfg = build_config(profile, {"algorithm.backend": backend, "algorithm.minibatch": minibatch})
    algo = make_algorithm(cfg, build_plant(cfg), 0)
    rng = np.random.default_rng(0)
    trial, x = 0, np.array([0.0, 0.0, np.pi, 0.0])
    for t in range(n):
        u = rng.normal(0.0, 2.0, 1)
        logphi = -0.5 * (np.log(8 * np.pi) + u[0] ** 2 / 4) + rng.normal(0.0, 0.3)
        x_next = x + 0.1 * rng.normal(size=4)
        terminal = bool(rng.random() < 0.01)
        algo.observe(Transition(x, u, float(np.cos(x[2])), x_next, logphi, terminal, trial))
        x = x_next
        if terminal or (t + 1) % 200 == 0:
            trial, x = trial + 1, rng.normal(size=4)
    return algo


def rate(algo: Algorithm, calls_of: int, seconds: float) -> float:
    """Sample updates per second over ``seconds`` of ``update(calls_of)`` calls."""
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        n += algo.update(calls_of)
    return n / (time.perf_counter() - t0)


def lambda_rows(seconds: float) -> None:
    """Print one row per profile and minibatch: torch's and numba's updates/s and their ratio."""
    torch.set_num_threads(1)
    print(f"{'profile':>24} {'minibatch':>9} {'torch/s':>10} {'numba/s':>12} {'ratio':>7} "
          f"{'numba 1st call':>15}")
    for profile in PROFILES:
        for mb in MINIBATCHES:
            ref = rate(filled(profile, "torch", mb), 100 if mb == 1 else 1000, seconds / 2)
            fast = filled(profile, "numba", mb)
            t0 = time.perf_counter()
            fast.update(1)
            first = time.perf_counter() - t0
            got = rate(fast, 1000, seconds)
            print(f"{profile:>24} {mb:>9} {ref:>10,.0f} {got:>12,.0f} {got / ref:>7.0f} "
                  f"{first * 1e3:>12.0f} ms")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3.0)
    lambda_rows(ap.parse_args().seconds)


if __name__ == "__main__":
    main()
