"""In-process lockstep throughput: control steps per second of ``run_lockstep``, plant, policy,
transition and learner included, on the torch and the numba backend side by side.

    python -m benchmarks.runner [--steps 20000] [--repeat 1] [--profiles cartpole-rawc ...]

Each profile runs a fixed number of steps (seed 1, one thread) on each backend, every profile
and backend in turn, ``--repeat`` rounds, the best of each kept; a short warm-up run first
loads the compiled kernels (numba's cache, or compiles them once), reported apart and not
counted. The ratio is numba's steps/s over torch's, measured in one process so a loaded
machine slows both alike; "numba vs rawc" is a profile's numba steps/s over cartpole-rawc's
(the one-step ACDs, AD-HDP and OLM-HDP, against RAWC: the same loop, their tables' arithmetic
is what differs).
"""

from __future__ import annotations

import argparse
import time

from irl.core.runner import run_lockstep
from irl.tools.profiles import build_config

PROFILES = ("cartpole-rawc", "cartpole-adhdp", "cartpole-olmhdp", "mimo-rawc")
BACKENDS = ("torch", "numba")


def steps_per_second(profile: str, backend: str, steps: int) -> float:
    cfg = build_config(profile, {"seed": 1, "algorithm.backend": backend})
    t0 = time.perf_counter()
    res = run_lockstep(cfg, max_steps=steps)
    dt = time.perf_counter() - t0
    assert res.steps == steps
    return steps / dt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20_000)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--profiles", nargs="+", default=list(PROFILES))
    a = ap.parse_args()
    warm = {}
    for profile in a.profiles:
        t0 = time.perf_counter()
        for backend in BACKENDS:
            steps_per_second(profile, backend, 50)  # imports, numba's cache, first trial
        warm[profile] = time.perf_counter() - t0
    # Every profile on both backends in turn, ``repeat`` rounds, the best of each kept: a
    # machine whose load changes slows the rows of one round alike.
    best = {(p, b): 0.0 for p in a.profiles for b in BACKENDS}
    for _ in range(a.repeat):
        for profile in a.profiles:
            for backend in BACKENDS:
                rate = steps_per_second(profile, backend, a.steps)
                best[profile, backend] = max(best[profile, backend], rate)
    rawc = best.get(("cartpole-rawc", "numba"))  # the ACDs' per-step speed beside RAWC's
    print(f"{'profile':<18} {'warm-up s':>9} {'torch steps/s':>14} {'numba steps/s':>14} "
          f"{'ratio':>7} {'numba vs rawc':>13}")
    for profile in a.profiles:
        t, n = best[profile, "torch"], best[profile, "numba"]
        vs = f"{n / rawc:>13.2f}" if rawc else f"{'':>13}"
        print(f"{profile:<18} {warm[profile]:>9.1f} {t:>14,.0f} {n:>14,.0f} {n / t:>7.1f} {vs}")


if __name__ == "__main__":
    main()
