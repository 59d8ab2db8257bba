"""Internal-loop throughput: IRAWC sample updates per second (Table 7.2 step 4) on one core.

    python -m benchmarks.internal_loop [--seconds 5]

Fills a database with 20 000 cart-pole transitions and times ``IRAWC.update(1000)`` (one
control step's n_inf) for several minibatch sizes; minibatch 1 is the per-sample loop.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from irl.core.algorithms import Transition, make_algorithm
from irl.core.plants import build_plant
from irl.tools.profiles import build_config


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0)
    a = ap.parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    print(f"{'minibatch':>9} {'updates/s':>12} {'ms per control step (1000 updates)':>36}")
    for mb in (1, 8, 16, 32, 64, 128):
        cfg = build_config("cartpole-irawc", {"algorithm.minibatch": mb})
        plant = build_plant(cfg)
        algo = make_algorithm(cfg, plant, 0)
        for _ in range(20_000):
            x = np.array([rng.uniform(-2.4, 2.4), rng.normal(), rng.uniform(0, 6.3), rng.normal()])
            u = rng.normal(0, 2, 1)
            algo.observe(Transition(x, u, float(np.cos(x[2])), x, -1.6, False, 0))
        n, t0 = 0, time.perf_counter()
        budget = a.seconds / 3 if mb == 1 else a.seconds
        while time.perf_counter() - t0 < budget:
            n += algo.update(1000 if mb > 1 else 100)
        rate = n / (time.perf_counter() - t0)
        print(f"{mb:>9} {rate:>12,.0f} {1000 / rate * 1e3:>36.1f}")


if __name__ == "__main__":
    main()
