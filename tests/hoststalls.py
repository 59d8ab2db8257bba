"""The host's stalls set against a realtime run's deadline misses at 0.1 s, for the tests
that allow none of ours (tools/hoststeal.py has the canaries)."""

from __future__ import annotations

import numpy as np
import pytest

from irl.tools.hoststeal import StallSampler, StealSampler

# At 0.1 s an action has 98 ms (``action_guard_ms`` 2) and comes in 1-5 ms when the CPUs are
# ours: a miss needs some 95 ms of delay, which nothing of ours takes (the plant and the
# explorer run under SCHED_FIFO above the busy learner). The host can: it withholds a vCPU for
# tens of milliseconds at a time, and a woken SCHED_FIFO task waits for the vCPU it last ran on
# (the kernel pulls a real-time task to another CPU only when that one has two), as control
# processes pinned to one CPU (``control_cpu``) wait whenever the host withholds that one. So a
# miss is the host's only when the canaries saw it withhold, summed over the CPUs, most of that
# slack, HOST_STALL_S, from 20 ms before the state
# the action answered to 10 ms after its deadline. A window commonly holds some: a heavy hour
# withholds 30-45 ms of every 130 (p50) and up to 165 ms, with no miss.
HOST_STALL_S = 0.08


class HostWatch:
    """The host's stalls beside a realtime run (tools/hoststeal.py): the canaries where
    SCHED_FIFO is allowed, else the steal ticks."""

    def start(self) -> HostWatch:
        self.canaries, self.steal = StallSampler(), StealSampler()
        self.by_canaries = self.canaries.start()
        self.steal.start()
        return self

    def stop(self) -> None:
        self.steal.stop()
        if self.by_canaries:
            self.canaries.stop()

    def __enter__(self) -> HostWatch:
        return self.start()

    def __exit__(self, *_exc) -> None:
        self.stop()

    def withheld_before(self, t: np.ndarray) -> np.ndarray:
        """For states at ``t``: the CPU time withheld while the action due by each was owed
        (from 20 ms before the state before it to 10 ms after it), in seconds."""
        if self.by_canaries:
            return self.canaries.withheld_in(t - 0.12, t + 0.01)
        return self.steal.stolen_around(t - 0.055, 0.065) / 1e3


def host_or_ours(states, watched: HostWatch, figures, skip: bool = True) -> np.ndarray:
    """The deadline misses that were ours (a mask over ``states``), the rest set against the
    host's stalls (``HOST_STALL_S``); the figures line says which were which. With ``skip``,
    skips when the host withheld that much around more than half the states: then ours cannot
    be told."""
    t = np.array([s.wall_time for s in states])
    missed = np.array([s.action_missed for s in states])
    withheld = watched.withheld_before(t)
    host = withheld >= HOST_STALL_S
    by = "the canaries" if watched.by_canaries else "the steal ticks"
    line = (f"{missed.sum()} deadline misses, {(missed & ~host).sum()} of them outside the "
            f"host's stalls (by {by}: {host.sum()} of {len(t)} states had {1e3 * HOST_STALL_S:.0f}"
            f" ms or more withheld before them; withheld p50 {1e3 * np.median(withheld):.1f} ms,"
            f" max {1e3 * withheld.max():.1f} ms; at the misses "
            f"{np.round(1e3 * withheld[missed], 1).tolist()} ms; at "
            f"{np.round(t[missed] - t[0], 1).tolist()} s from the first state)")
    figures(line)
    if skip and host.mean() > 0.5:
        pytest.skip(f"the host withheld the CPUs around {host.mean():.0%} of the states, ours "
                    f"cannot be told from its: {line}")
    return missed & ~host
