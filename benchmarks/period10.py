"""A realtime run at a 10 ms control period: the cart-pole with ``plant.params.dt = 0.01`` (its 50
RK4 sub-steps then span 0.2 ms each), the learner kept busy (n1, n_inf so large its internal loop
never catches up), for ``--seconds`` of wall time; deadline misses, the period's jitter and the
state -> action latency, read from the recording.

    python -m benchmarks.period10 [--seconds 60]
"""

from __future__ import annotations

import argparse
import tempfile

import numpy as np

from irl.services.launcher import launch
from irl.services.recordings import iter_messages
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
    res = launch(cfg, quiet=True)
    st = [m for _t, m in iter_messages(res.recording, {"plant/state"})]
    t = np.array([s.wall_time for s in st])
    dev = np.abs(np.diff(t) * 1e3 - 10.0)
    lat = np.array([s.action_latency for s in st if s.action_latency is not None]) * 1e3
    print(f"{len(st)} states over {t[-1] - t[0]:.1f} s; deadline misses {st[-1].deadline_misses}")
    print(f"|period - 10 ms|: p50 {np.median(dev):.3f} p99 {np.percentile(dev, 99):.3f} "
          f"max {dev.max():.3f} ms")
    print(f"state -> action latency: p50 {np.median(lat):.2f} p99 {np.percentile(lat, 99):.2f} "
          f"max {lat.max():.2f} ms")


if __name__ == "__main__":
    main()
