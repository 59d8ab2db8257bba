"""The CPU time a virtual machine's host withholds, to tell the host's stalls from ours.

On a VM the hypervisor may withhold both vCPUs for tens of milliseconds at a time; at a 10 ms
control period such a burst misses deadlines whatever the controller does (``benchmarks.wakeup``
shows a bare sleeping loop delayed by up to 21 ms in them). Two ways to see them:

- :class:`StealSampler` samples ``/proc/stat``'s ``steal`` column, the time stolen from all CPUs.
  It counts in 10 ms clock ticks of a running total, so a burst of a few milliseconds shows only
  once later steal carries the total over a tick, perhaps far from the burst: coarse.
- :class:`StallSampler` runs one *canary* process per CPU, pinned to it under SCHED_FIFO at the
  top priority, waking every millisecond. No process of the guest can delay it, so a wake-up
  more than ``late_s`` late means the CPU was withheld from the guest (the host's stall) or
  held by the guest's kernel (this VM's kernel does not preempt itself); each such stall is
  kept as an interval of wall time, to the millisecond. It needs the right to SCHED_FIFO
  (root or CAP_SYS_NICE); without it ``start()`` says so and the steal ticks remain.

``benchmarks.period10`` and the 10 ms realtime test set every missed deadline against both.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import numpy as np


def steal_ticks() -> int:
    """The CPU time stolen from all CPUs since boot, in clock ticks (``/proc/stat``)."""
    with open("/proc/stat") as f:
        return int(f.readline().split()[8])


class StealSampler(threading.Thread):
    """(wall time, steal ticks) every ``every`` seconds from ``start()`` until ``stop()``."""

    def __init__(self, every: float = 0.02) -> None:
        super().__init__(daemon=True)
        self.every = every
        self.samples: list[tuple[float, int]] = []
        self.done = threading.Event()

    def run(self) -> None:
        while True:
            self.samples.append((time.time(), steal_ticks()))
            if self.done.wait(self.every):
                break

    def stop(self) -> None:
        self.done.set()
        self.join()

    def stolen_ms(self, t0: float, t1: float) -> float:
        """Milliseconds stolen (all CPUs) between the samples enclosing [t0, t1]."""
        return float(self.stolen_around(np.array([(t0 + t1) / 2]), (t1 - t0) / 2)[0])

    def stolen_around(self, times: np.ndarray, half_window: float) -> np.ndarray:
        """Milliseconds stolen (all CPUs) in [t - half_window, t + half_window] for each of
        ``times`` (wall clock), widened to the samples enclosing it."""
        a = np.array(self.samples, dtype=float)
        lo = np.clip(np.searchsorted(a[:, 0], times - half_window) - 1, 0, len(a) - 1)
        hi = np.clip(np.searchsorted(a[:, 0], times + half_window), 0, len(a) - 1)
        return (a[hi, 1] - a[lo, 1]) * 1e3 / os.sysconf("SC_CLK_TCK")


# The canary's whole program, run as ``python -c`` (its own interpreter: no GIL shared with the
# process it watches). Arguments: the CPU, the period and the lateness that counts, in seconds.
# It stops on SIGTERM (or when its parent dies) and prints its stalls as one JSON line.
_CANARY = r"""
import ctypes, json, os, signal, sys, time
cpu, period, late = int(sys.argv[1]), float(sys.argv[2]), float(sys.argv[3])
ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG: never outlive the parent
stop = []
signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
os.sched_setaffinity(0, {cpu})
try:
    top = os.sched_get_priority_max(os.SCHED_FIFO)
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(top))
except PermissionError as e:
    print(json.dumps({"error": f"SCHED_FIFO refused: {e}"}), flush=True)
    sys.exit(3)
print(json.dumps({"ready": True}), flush=True)
stalls, wakes, due = [], 0, time.time() + period
while not stop:
    time.sleep(max(0.0, due - time.time()))
    now = time.time()
    wakes += 1
    if now - due > late:
        stalls.append((due, now))
    due = max(due + period, now + period / 2)  # after a stall, the next wake-up from now
print(json.dumps({"cpu": cpu, "wakes": wakes, "stalls": stalls}), flush=True)
"""


class StallSampler:
    """One canary per CPU from ``start()`` to ``stop()``: the intervals of wall time in which
    a CPU was withheld for more than ``late_s`` (see the module's docstring)."""

    def __init__(self, period_s: float = 0.001, late_s: float = 0.001) -> None:
        self.period_s, self.late_s = period_s, late_s
        self.cpus = sorted(os.sched_getaffinity(0))
        self.procs: list[subprocess.Popen] = []
        self.stalls = np.zeros((0, 2))  # (start, end) wall time, every CPU's, by start
        self.by_cpu: dict[int, np.ndarray] = {}  # the same, each CPU's own
        self.wakes = 0
        self.error: str | None = None

    def start(self) -> bool:
        """Start the canaries; False (``error`` says why) where SCHED_FIFO is refused."""
        for cpu in self.cpus:
            self.procs.append(subprocess.Popen(
                [sys.executable, "-c", _CANARY, str(cpu), str(self.period_s), str(self.late_s)],
                stdout=subprocess.PIPE, text=True))
        for p in self.procs:
            first = json.loads(p.stdout.readline() or '{"error": "the canary died"}')
            if "error" in first:
                self.error = first["error"]
        if self.error:
            self.stop()
        return self.error is None

    def stop(self) -> None:
        """Stop the canaries and gather their stalls."""
        stalls = []
        for p in self.procs:
            p.terminate()
            out, _ = p.communicate(timeout=10)
            for line in out.splitlines():
                rec = json.loads(line)
                stalls += rec.get("stalls", [])
                if "cpu" in rec:
                    self.by_cpu[rec["cpu"]] = np.array(rec["stalls"], dtype=float).reshape(-1, 2)
                self.wakes += rec.get("wakes", 0)
        self.procs = []
        if stalls:
            self.stalls = np.array(sorted(stalls), dtype=float)

    def withheld_in(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """For each window ``[lo[i], hi[i]]`` (wall clock), the seconds the canaries saw
        withheld in it, summed over the CPUs (two CPUs withheld for 10 ms count 20 ms)."""
        lo = np.asarray(lo, dtype=float)[:, None]
        hi = np.asarray(hi, dtype=float)[:, None]
        if len(self.stalls) == 0:
            return np.zeros(len(lo))
        inside = np.minimum(self.stalls[:, 1], hi) - np.maximum(self.stalls[:, 0], lo)
        return np.clip(inside, 0.0, None).sum(axis=1)

    def stalled_ms(self) -> float:
        """Milliseconds withheld in all, summed over the CPUs."""
        return float((self.stalls[:, 1] - self.stalls[:, 0]).sum() * 1e3)

    def stalled_around(self, times: np.ndarray, before: float, after: float) -> np.ndarray:
        """For each of ``times`` (wall clock), whether a stall on any CPU overlaps
        ``[t - before, t + after]``."""
        return overlaps(self.stalls, np.asarray(times, dtype=float) - before,
                        np.asarray(times, dtype=float) + after)


def overlaps(intervals: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """For each window ``[lo[i], hi[i]]``, whether any of ``intervals`` ((start, end) rows,
    sorted by start) overlaps it: some interval starts before the window ends and ends after
    it starts. The intervals may overlap one another (two CPUs'), so the test is on the
    latest end among those starting before ``hi``."""
    if len(intervals) == 0:
        return np.zeros(len(lo), dtype=bool)
    latest_end = np.maximum.accumulate(intervals[:, 1])
    k = np.searchsorted(intervals[:, 0], hi, side="right")  # intervals starting by hi
    return (k > 0) & (latest_end[np.maximum(k - 1, 0)] >= lo)


def main() -> None:
    """``python -m irl.tools.hoststeal [--seconds S]``: the host's stalls on this machine."""
    import argparse

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    canaries, steal = StallSampler(), StealSampler()
    if not canaries.start():
        sys.exit(f"hoststeal: {canaries.error}")
    steal.start()
    t0 = time.time()
    time.sleep(a.seconds)
    t1 = time.time()
    steal.stop()
    canaries.stop()
    d = (canaries.stalls[:, 1] - canaries.stalls[:, 0]) * 1e3 if len(canaries.stalls) else []
    print(f"{a.seconds:g} s, {len(canaries.cpus)} canaries ({canaries.wakes} wake-ups): "
          f"{len(d)} stalls over {canaries.late_s * 1e3:g} ms, "
          f"{np.max(d, initial=0):.1f} ms the longest, {np.sum(d) / 1e3:.2f} s in all; "
          f"/proc/stat steal {steal.stolen_ms(t0, t1) / 1e3:.2f} s")


if __name__ == "__main__":
    main()
