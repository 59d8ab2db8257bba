"""Compile time of the numba kernels: the first run's cost, from an empty cache and from a full one.

    python -m benchmarks.compile [--profiles cartpole-irawc ...]

numba compiles a kernel at its first call and, with ``cache=True`` (every kernel here), writes
the machine code beside the module (``__pycache__``) or under ``NUMBA_CACHE_DIR``; a later
process loads it instead. For each profile this runs, in a fresh process, what a run's first
step costs on the numba backend: building the plant, the algorithm and the policy (which
warm their kernels up) and one lockstep trial. Twice: with an empty ``NUMBA_CACHE_DIR`` (a
fresh clone, CI) and again with the cache the first left (every later run). The profiles run in
order and share one cache, so a kernel that an earlier profile compiled is loaded by the later
ones: the "empty cache" column is the cost a profile adds, and its sum is a fresh machine's.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

PROFILES = ("cartpole-rawc", "cartpole-adhdp", "cartpole-olmhdp", "cartpole-irawc",
            "cartpole-irawc-lambda", "lift-ilrawc", "mimo-rawc")

# A run's first step in a fresh process: imports, the plant, the algorithm, the policy, a trial.
CHILD = """
import sys, time
t0 = time.perf_counter()
from irl.core.runner import run_lockstep
from irl.tools.profiles import CLEAR, build_config
t1 = time.perf_counter()
run_lockstep(build_config(sys.argv[1], {"seed": 1, "stop.trials": 1, "stop.average": CLEAR}))
print(t1 - t0, time.perf_counter() - t1)
"""


def first_run(profile: str, cache: str) -> tuple[float, float]:
    """(import seconds, first-trial seconds) of ``profile`` in a fresh process using ``cache``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    out = subprocess.run([sys.executable, "-c", CHILD, profile], env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    return float(out[0]), float(out[1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--profiles", nargs="+", default=list(PROFILES))
    a = ap.parse_args()
    cache = tempfile.mkdtemp(prefix="numba-cache-")
    print(f"{'profile':<22} {'empty cache s':>13} {'full cache s':>12} {'imports s':>9}")
    total = 0.0
    rows = [(p, first_run(p, cache)) for p in a.profiles]  # the cache fills as they go
    for profile, (imp, cold) in rows:
        _imp2, warm = first_run(profile, cache)
        total += cold
        print(f"{profile:<22} {cold:>13.1f} {warm:>12.2f} {imp:>9.2f}")
    print(f"{'all, in order':<22} {total:>13.1f}")


if __name__ == "__main__":
    main()
