"""A realtime run at a 10 ms control period: the cart-pole with ``plant.params.dt = 0.01`` (its 50
RK4 sub-steps then span 0.2 ms each), the learner kept busy (n1, n_inf so large its internal loop
never catches up), for ``--seconds`` of wall time; deadline misses, the period's jitter and the
state -> action latency, read from the recording.

Beside the run the host's stalls are watched two ways (tools/hoststeal.py): a canary per CPU
under SCHED_FIFO that sees each millisecond a CPU was withheld, and the CPU time the
hypervisor steals (``/proc/stat``, every 20 ms). Every missed deadline is printed against both:
a miss inside a stall is the VM's, not the pipeline's (``benchmarks.wakeup`` shows the same
bursts delay a bare sleeping loop by up to 21 ms); a miss in a calm state is ours.

    python -m benchmarks.period10 [--seconds 60] [--sched nice|fifo] [--reps N]

Without ``--sched`` each of the ``--reps`` rounds runs nice, then fifo: an A/B in one
invocation.
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from irl.services.launcher import launch
from irl.services.process import control_cpu
from irl.services.recordings import iter_messages
from irl.tools.hoststeal import StallSampler, StealSampler
from irl.tools.profiles import CLEAR, build_config
from tests.conftest import free_port_block


def run(seconds: float, sched: str, spin: float,
        pin: int | str | None = None) -> dict[str, float]:
    """One run at 10 ms; prints its figures and returns the calm misses and calm states."""
    cfg = build_config("cartpole-irawc", {
        "run_id": "bench-10ms", "recordings_dir": tempfile.mkdtemp(), "clock": "realtime",
        "plant.params": {"dt": 0.01}, "stop.duration_s": seconds, "stop.trials": CLEAR,
        "stop.average": CLEAR, "algorithm.n1": 1000.0, "algorithm.n_inf": 1_000_000,
        "zenoh.base_port": free_port_block(), "control_sched": sched,
        "deadline_spin_ms": spin, "control_cpu": pin})
    canaries, steal = StallSampler(), StealSampler()
    watched = canaries.start()
    steal.start()
    try:
        res = launch(cfg, quiet=True)
    finally:
        steal.stop()
        if watched:
            canaries.stop()
    st = [m for _t, m in iter_messages(res.recording, {"plant/state"})]
    t = np.array([s.wall_time for s in st])
    dev = np.abs(np.diff(t) * 1e3 - 10.0)
    lat = np.array([s.action_latency for s in st if s.action_latency is not None]) * 1e3
    pinned = f"pinned to CPU {control_cpu(pin)}" if pin is not None else "not pinned"
    print(f"[{sched}, {pinned}] "
          f"{len(st)} states over {t[-1] - t[0]:.1f} s; deadline misses "
          f"{st[-1].deadline_misses}")
    print(f"  |period - 10 ms|: p50 {np.median(dev):.3f} p99 {np.percentile(dev, 99):.3f} "
          f"max {dev.max():.3f} ms")
    print(f"  state -> action latency: p50 {np.median(lat):.2f} p99 "
          f"{np.percentile(lat, 99):.2f} max {lat.max():.2f} ms")
    print(f"  CPU time stolen by the hypervisor: {steal.stolen_ms(t[0], t[-1]) / 1e3:.2f} s "
          f"over the run (both vCPUs, /proc/stat)")
    around = steal.stolen_around(t, 0.03)
    missed = np.array([s.action_missed for s in st])
    stalled = canaries.stalled_around(t, 0.02, 0.01) if watched else np.zeros(len(t), bool)
    if watched:
        print(f"  the canaries: {len(canaries.stalls)} stalls over 1 ms, "
              f"{canaries.stalled_ms() / 1e3:.2f} s withheld in all; states with a stall from "
              f"20 ms before to 10 ms after: {stalled.mean():.1%}")
    else:
        print(f"  no canaries: {canaries.error}")
    for s, ms, st_ in zip(np.array(st, dtype=object)[missed], around[missed], stalled[missed],
                          strict=True):
        print(f"  missed at {s.wall_time - t[0]:7.2f} s: {ms:.0f} ms stolen in the 60 ms "
              f"around it; {'in' if st_ else 'outside'} a canary's stall")
    calm = ~stalled
    print(f"  misses in calm states (no canary's stall): {int((missed & calm).sum())} of "
          f"{int(calm.sum())} calm states ({(missed & calm).sum() / max(calm.sum(), 1):.2%})")
    return {"calm_misses": float((missed & calm).sum()), "calm": float(calm.sum()),
            "p99": float(np.percentile(lat, 99)), "jitter_p99": float(np.percentile(dev, 99))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--sched", choices=["nice", "fifo"], default=None,
                    help="the control processes' priority (config control_sched); default: "
                    "nice, or both in turn with --reps")
    ap.add_argument("--reps", type=int, default=1, help="runs (alternating nice, fifo)")
    ap.add_argument("--spin", type=float, default=0.0, metavar="MS",
                    help="the plant spins the last MS before a deadline (deadline_spin_ms)")
    ap.add_argument("--pin", nargs="+", default=["none"], metavar="CPU",
                    help="control_cpu: the CPU the plant and the explorer are pinned to; "
                    "'none' (the default, the config's): not pinned; 'auto': the lowest; "
                    "several: each in turn")
    a = ap.parse_args()
    pins = [None if c == "none" else c if c == "auto" else int(c) for c in a.pin]
    out: dict[str, list[dict[str, float]]] = {}
    for _rep in range(a.reps):
        for sched in [a.sched] if a.sched else ["nice", "fifo"]:  # in turn: an A/B
            for pin in pins:
                out.setdefault(f"{sched}, pin {pin}", []).append(run(a.seconds, sched, a.spin,
                                                                     pin))
    for sched, rows in out.items():
        m, c = sum(r["calm_misses"] for r in rows), sum(r["calm"] for r in rows)
        p99 = " ".join(f"{r['p99']:.2f}" for r in rows)
        jit = " ".join(f"{r['jitter_p99']:.3f}" for r in rows)
        print(f"{sched}: {len(rows)} run(s), {m:.0f} misses in {c:.0f} calm states "
              f"({m / max(c, 1):.2%}); latency p99 per run {p99} ms; |period - 10 ms| p99 "
              f"per run {jit} ms")


if __name__ == "__main__":
    main()
