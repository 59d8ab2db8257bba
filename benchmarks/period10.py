"""A realtime run at a 10 ms control period: the cart-pole with ``plant.params.dt = 0.01`` (its 50
RK4 sub-steps then span 0.2 ms each), the learner kept busy (n1, n_inf so large its internal loop
never catches up), for ``--seconds`` of wall time; deadline misses, the period's jitter and the
state -> action latency, read from the recording.

Beside the run a thread samples the CPU time the hypervisor steals (``/proc/stat``, every 20 ms),
and every missed deadline is printed with the steal in the 60 ms around it: a miss inside a
steal burst is the VM's, not the pipeline's (``benchmarks.wakeup`` shows the same bursts delay
a bare sleeping loop by up to 21 ms).

    python -m benchmarks.period10 [--seconds 60]
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from irl.services.launcher import launch
from irl.services.recordings import iter_messages
from irl.tools.hoststeal import StealSampler
from irl.tools.profiles import CLEAR, build_config
from tests.conftest import free_port_block


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--sched", choices=["nice", "fifo"], default="nice",
                    help="the control processes' priority (config control_sched)")
    ap.add_argument("--spin", type=float, default=0.0, metavar="MS",
                    help="the plant spins the last MS before a deadline (deadline_spin_ms)")
    a = ap.parse_args()
    cfg = build_config("cartpole-irawc", {
        "run_id": "bench-10ms", "recordings_dir": tempfile.mkdtemp(), "clock": "realtime",
        "plant.params": {"dt": 0.01}, "stop.duration_s": a.seconds, "stop.trials": CLEAR,
        "stop.average": CLEAR, "algorithm.n1": 1000.0, "algorithm.n_inf": 1_000_000,
        "zenoh.base_port": free_port_block(), "control_sched": a.sched,
        "deadline_spin_ms": a.spin})
    steal = StealSampler()
    steal.start()
    try:
        res = launch(cfg, quiet=True)
    finally:
        steal.stop()
    st = [m for _t, m in iter_messages(res.recording, {"plant/state"})]
    t = np.array([s.wall_time for s in st])
    dev = np.abs(np.diff(t) * 1e3 - 10.0)
    lat = np.array([s.action_latency for s in st if s.action_latency is not None]) * 1e3
    print(f"{len(st)} states over {t[-1] - t[0]:.1f} s; deadline misses {st[-1].deadline_misses}")
    print(f"|period - 10 ms|: p50 {np.median(dev):.3f} p99 {np.percentile(dev, 99):.3f} "
          f"max {dev.max():.3f} ms")
    print(f"state -> action latency: p50 {np.median(lat):.2f} p99 {np.percentile(lat, 99):.2f} "
          f"max {lat.max():.2f} ms")
    print(f"CPU time stolen by the hypervisor: {steal.stolen_ms(t[0], t[-1]) / 1e3:.2f} s "
          f"over the run (both vCPUs)")
    # Each miss against the steal around it, and how often any 60 ms of the run has that much
    # steal (a miss in a burst is telling only if bursts are rare)
    around = steal.stolen_around(t, 0.03)
    missed = np.array([s.action_missed for s in st])
    for s, ms in zip(np.array(st, dtype=object)[missed], around[missed], strict=True):
        print(f"  missed at {s.wall_time - t[0]:7.2f} s: {ms:.0f} ms stolen in the 60 ms around it")
    print(f"misses with >= 10 ms stolen around them: {int((around[missed] >= 10).sum())} of "
          f"{int(missed.sum())}; states with >= 10 ms stolen around them: "
          f"{(around >= 10).mean():.2%} of all")

if __name__ == "__main__":
    main()
