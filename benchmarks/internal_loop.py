"""Internal-loop throughput: IRAWC and SIRAWC sample updates per second (Table 7.2 step 4,
Table 6.1) on one core, the torch reference and the numba kernel (core/kernels/irawc.py) side by
side in one process.

    python -m benchmarks.internal_loop [--seconds 2] [--lambda]

Fills each algorithm's database with 20 000 transitions (SIRAWC keeps the newest n2 = 2000, a
wrapped ring) and times ``update(n)`` calls: n = n_inf, one control step's updates once
n1 #D >= n_inf (1000 on the cart-pole, 500 on the lift), and for SIRAWC also n = 10, its
profile's whole control step.
minibatch 1 is the per-sample loop. The two backends run in alternating slices of the time
budget, so a load that comes and goes on the machine weighs on both alike; the ratio is the
figure to read. The kernel's first call (compilation, or loading numba's on-disk cache) is
reported apart and not counted.

Then, for the numba rows, where the time of one ``update(n)`` goes: drawing the indexes
(``Reshuffler.take``), the features of the five a control step adds (``SlotRows``: the
kernel reads D by slot), the compiled kernel (``IRAWC._update_numba``), and the rest (Python).
``--lambda`` adds IRAWC(lambda)'s rows (benchmarks/internal_loop_lambda.py).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from irl.core.algorithms import IRAWC, Transition, make_algorithm
from irl.core.approximators import ArctanMLP
from irl.core.kernels.irawc import irawc_internal_loop, lift_internal_loop
from irl.core.plants import build_plant
from irl.tools.profiles import build_config

# (profile, minibatch, updates per call): IRAWC's n_inf, SIRAWC's whole control step (n_inf =
# 10) besides; the lift (7.3) with its PD-blend actor, phi = N(theta, 25 I) or phi^L (6.4).
ROWS = [("cartpole-irawc", mb, 1000) for mb in (1, 32, 128)] + [
    ("cartpole-sirawc", mb, 1000) for mb in (1, 32, 128)] + [("cartpole-sirawc", 1, 10)] + [
    (f"lift-{name}", mb, 500) for name in ("irawc", "ilrawc") for mb in (1, 32)]


def filled(profile: str, backend: str, minibatch: int, n: int = 20_000) -> IRAWC:
    """The algorithm of ``profile`` with n fives stored (the same ones every call): random
    states, u ~ N(theta(x), C) at the initial weights (the labelled family: the PD law's labels
    of u at two nearby states, core/labels.PDLabelDensity), ln phi_t off by N(0, 0.3)."""
    cfg = build_config(profile, {"algorithm.backend": backend, "algorithm.minibatch": minibatch})
    algo = make_algorithm(cfg, build_plant(cfg), 0)
    rng = np.random.default_rng(0)
    plant, dist = algo.plant, algo.dist
    x = rng.normal(size=(n, plant.state_dim))
    if plant.name == "cartpole":
        x[:, 0], x[:, 2] = rng.uniform(-2.4, 2.4, n), rng.uniform(0, 6.3, n)
    x_next = x + 0.1 * rng.normal(size=x.shape)
    theta = algo.actor(torch.as_tensor(plant.features(x)))
    sigma = float(cfg.distribution.variance) ** 0.5  # the profiles' C = sigma^2 I
    u = theta + sigma * torch.as_tensor(rng.standard_normal(theta.shape))
    if algo.labelled:  # [L, H]: the PD law's torques at u (6.19), the states they saw (6.20)
        H = torch.as_tensor(np.concatenate([x, x + 0.05 * rng.normal(size=x.shape)], 1))
        u = torch.cat([dist.density.mean(H, u), H], 1)
    logphi = dist.log_prob(u, theta).numpy() + rng.normal(0.0, 0.3, n)
    for t in range(n):
        algo.observe(Transition(x[t], u[t].numpy(), float(np.cos(x[t, 0])), x_next[t],
                                float(logphi[t]), False, 0))
    return algo


def side_by_side(algos: dict[str, IRAWC], n: int, seconds: float,
                 slices: int = 6) -> dict[str, float]:
    """Sample updates per second of each algorithm's ``update(n)``, the budget cut in slices
    run in turn."""
    done = dict.fromkeys(algos, 0)
    spent = dict.fromkeys(algos, 0.0)
    for _ in range(slices):
        for name, algo in algos.items():
            t0 = t = time.perf_counter()
            while t - t0 < seconds / slices:
                done[name] += algo.update(n)
                t = time.perf_counter()
            spent[name] += t - t0
    return {name: done[name] / spent[name] for name in algos}


def split(algo: IRAWC, n: int, reps: int = 200) -> dict[str, float]:
    """ns per sample update of each part of ``update(n)``, the median of ``reps`` calls, each
    part on fresh draws as in ``update`` (the same rows again would sit in the caches): drawing
    the slots, the features of one newly stored five (``SlotRows``, once per control step
    in a run), the compiled kernel, and ``update(n)`` whole."""
    parts: dict[str, list[float]] = {"take": [], "features": [], "kernel": [], "update(n)": []}
    for _ in range(reps):
        t0 = time.perf_counter()
        idx = algo.shuffle.take(n, len(algo.db))
        t1 = time.perf_counter()
        algo._rows.stale.add(int(idx[0]))  # as one new five per control step would
        algo._rows.refresh(algo.db, algo.plant)
        t2 = time.perf_counter()
        algo._update_numba(algo._draws(idx))
        t3 = time.perf_counter()
        algo.update(n)
        t4 = time.perf_counter()
        for name, t in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
            parts[name].append(t)
    out = {name: float(np.median(ts)) / n * 1e9 for name, ts in parts.items()}
    out["python rest"] = max(out["update(n)"] - out["take"] - out["kernel"], 0.0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=2.0, help="per row and backend")
    ap.add_argument("--lambda", dest="with_lambda", action="store_true",
                    help="also IRAWC(lambda)'s rows (benchmarks/internal_loop_lambda.py)")
    a = ap.parse_args()
    torch.set_num_threads(1)
    print(f"{'profile':>16} {'minibatch':>9} {'per call':>8} {'torch/s':>10} {'numba/s':>12} "
          f"{'ratio':>6}")
    first_calls: dict[str, tuple[float, bool]] = {}  # kernel: seconds, loaded from the cache
    fast_algos = {}
    for profile, mb, n in ROWS:
        ref, fast = filled(profile, "torch", mb), filled(profile, "numba", mb)
        k = irawc_internal_loop if isinstance(fast.actor, ArctanMLP) else lift_internal_loop
        if k.__name__ not in first_calls:
            t0 = time.perf_counter()
            fast.update(1)
            first_calls[k.__name__] = (time.perf_counter() - t0,
                                       sum(k.stats.cache_hits.values()) > 0)
        r = side_by_side({"torch": ref, "numba": fast}, n, a.seconds)
        print(f"{profile:>16} {mb:>9} {n:>8} {r['torch']:>10,.0f} {r['numba']:>12,.0f} "
              f"{r['numba'] / r['torch']:>6.0f}")
        fast_algos[(profile, mb, n)] = fast
    for name, (seconds, cached) in first_calls.items():
        how = "loaded from numba's cache" if cached else "compiled"
        print(f"\n{name}'s first call ({how}): {seconds * 1e3:.0f} ms, not counted above", end="")
    print()
    print("\nwhere a numba update(n) goes, ns per sample update:")
    print(f"{'profile':>16} {'minibatch':>9} {'per call':>8} {'take':>6} {'features':>9} "
          f"{'kernel':>7} "
          f"{'python rest':>12} {'update(n)':>10}")
    for (profile, mb, n), algo in fast_algos.items():
        p = split(algo, n)
        print(f"{profile:>16} {mb:>9} {n:>8} {p['take']:>6.0f} {p['features']:>9.0f} "
              f"{p['kernel']:>7.0f} {p['python rest']:>12.0f} {p['update(n)']:>10.0f}")
    if a.with_lambda:
        from benchmarks.internal_loop_lambda import lambda_rows

        print()
        lambda_rows(a.seconds)


if __name__ == "__main__":
    main()
