"""The machine's own floor for a periodic loop: how late a sleeping process wakes up.

    python -m benchmarks.wakeup [--period 10] [--seconds 300] [--sched fifo] [--spin 2] [--hogs 2]

A loop that does nothing but wait for absolute deadlines t0 + k period, the way the plant's
clock does (``services.plant``: sleep, then optionally spin the last ``--spin`` ms), and
records how late it got there. No Zenoh, no pydantic, no plant, no learner: what it measures is
the kernel's and the hypervisor's, and it bounds every realtime figure of the pipeline. A
lateness of more than the plant's ``action_guard_ms`` (default 2 ms) at the state's deadline is
time the explorer does not get; a lateness of a whole period here would be a missed deadline in
the pipeline whatever our code did. ``--hogs N`` runs N CPU burners beside it, as
``benchmarks.pipeline realtime --hogs`` does.

Printed: the lateness p50 / p99 / p99.9 / max, the count of wake-ups later than 1 ms, 2 ms and
half a period, the worst few with their times, and the CPU time the hypervisor stole meanwhile.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np

from irl.tools.hoststeal import steal_ticks


def set_sched(sched: str) -> str:
    """The loop's scheduling class as the control processes ask for theirs
    (``services.process.raise_priority``)."""
    try:
        if sched == "fifo":
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
        else:
            os.nice(-10)
    except PermissionError:
        return f"{sched} refused (not root): the default priority"
    return "SCHED_FIFO 10" if sched == "fifo" else "nice -10"


def wait_until(deadline: float, spin: float) -> None:
    """Sleep until ``spin`` before the deadline, then spin to it (``plant.Clock.wait``)."""
    while (left := deadline - spin - time.monotonic()) > 0:
        time.sleep(left)
    while time.monotonic() < deadline:
        pass


def lateness(period: float, seconds: float, spin: float) -> np.ndarray:
    """Seconds past each deadline at which the loop ran again."""
    n = int(seconds / period)
    late = np.empty(n)
    t0 = time.monotonic() + period
    for k in range(n):
        deadline = t0 + k * period
        wait_until(deadline, spin)
        late[k] = time.monotonic() - deadline
    return late


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--period", type=float, default=10.0, help="ms")
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--sched", choices=["nice", "fifo"], default="nice")
    ap.add_argument("--spin", type=float, default=0.0, help="ms spun before each deadline")
    ap.add_argument("--hogs", type=int, default=0, help="CPU-burning processes beside it")
    a = ap.parse_args()
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
               for _ in range(a.hogs)]
    try:
        sched = set_sched(a.sched)
        steal = steal_ticks()
        late = lateness(a.period / 1e3, a.seconds, a.spin / 1e3) * 1e3
        steal = (steal_ticks() - steal) / os.sysconf("SC_CLK_TCK")
    finally:
        for b in burners:
            b.kill()
            b.wait()
    p = np.percentile(late, [50, 99, 99.9])
    worst = np.argsort(late)[-5:][::-1]
    print(f"{len(late)} wake-ups at a {a.period:g} ms period over {a.seconds:g} s; {sched}; "
          f"spin {a.spin:g} ms; {a.hogs} CPU hogs; load average {os.getloadavg()[0]:.1f}")
    print(f"  lateness p50 {p[0]:.3f}  p99 {p[1]:.3f}  p99.9 {p[2]:.3f}  max {late.max():.3f} ms")
    print(f"  later than 1 ms: {int((late > 1).sum())}, 2 ms: {int((late > 2).sum())}, "
          f"half a period: {int((late > a.period / 2).sum())}")
    print(f"  CPU time stolen by the hypervisor meanwhile (/proc/stat, both vCPUs): {steal:.2f} s")
    print("  worst: " + ", ".join(f"{late[k]:.2f} ms at {k * a.period / 1e3:.1f} s"
                                  for k in worst))


if __name__ == "__main__":
    main()
