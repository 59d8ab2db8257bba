"""The CPU time a virtual machine's host steals, to tell the host's stalls from ours.

On a VM the hypervisor may withhold both vCPUs for tens of milliseconds at a time; at a 10 ms
control period such a burst misses deadlines whatever the controller does (``benchmarks.wakeup``
shows a bare sleeping loop delayed by up to 21 ms in them). ``/proc/stat``'s ``steal`` column
counts that time, in clock ticks, for all CPUs. :class:`StealSampler` samples it beside a run so
that each missed deadline can be set against the steal around it (``benchmarks.period10`` and
the 10 ms realtime test do).
"""

from __future__ import annotations

import os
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
