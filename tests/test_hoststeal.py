"""tools/hoststeal.py: the canaries' stalls and the windows they overlap."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from irl.tools.hoststeal import StallSampler, overlaps


def test_a_window_overlaps_a_stall_when_they_share_a_moment():
    stalls = np.array([[1.0, 2.0], [1.5, 5.0], [7.0, 7.5]])  # two CPUs' stalls overlapping
    lo = np.array([0.0, 0.0, 2.5, 5.1, 6.0, 7.4, 7.6, 4.9])
    hi = np.array([0.9, 1.0, 3.0, 6.9, 7.0, 9.0, 9.0, 5.2])
    #  before all, touching the first, inside the long second (after the first ended), between,
    #  touching the third, inside it, after all, across the second's end
    want = [False, True, True, False, True, True, False, True]
    assert overlaps(stalls, lo, hi).tolist() == want
    assert overlaps(np.zeros((0, 2)), lo, hi).tolist() == [False] * len(lo)


def test_the_time_withheld_in_a_window_sums_the_stalls_clipped_to_it_over_the_cpus():
    sampler = StallSampler()
    sampler.stalls = np.array([[1.0, 2.0], [1.5, 5.0], [7.0, 7.5]])  # two CPUs' stalls
    lo = np.array([0.0, 1.5, 4.0, 5.1, 6.0])
    hi = np.array([0.9, 2.0, 8.0, 6.9, 7.2])
    # before all; both CPUs' halves (0.5 + 0.5); the second's tail and all the third
    # (1.0 + 0.5); between; the third's head
    want = [0.0, 1.0, 1.5, 0.0, 0.2]
    assert sampler.withheld_in(lo, hi) == pytest.approx(want)
    sampler.stalls = np.zeros((0, 2))
    assert sampler.withheld_in(lo, hi).tolist() == [0.0] * len(lo)


def test_a_canary_stopped_for_50_ms_reports_a_stall_covering_them():
    canaries = StallSampler()
    if not canaries.start():
        pytest.skip(f"no canaries here: {canaries.error}")
    try:
        time.sleep(0.2)
        victim = canaries.procs[0]
        t0 = time.time()
        os.kill(victim.pid, signal.SIGSTOP)
        time.sleep(0.05)
        os.kill(victim.pid, signal.SIGCONT)
        t1 = time.time()
        time.sleep(0.2)
    finally:
        canaries.stop()
    long = canaries.stalls[canaries.stalls[:, 1] - canaries.stalls[:, 0] > 0.04]
    assert len(long) >= 1, canaries.stalls
    start, end = long[0]
    # The stall runs from the wake-up that was due to the one that came after the SIGCONT: it
    # covers the stop, give or take the canary's period and the signals' delivery.
    assert start <= t0 + 0.003 and end >= t1 - 0.003, (start - t0, end - t1)
    assert end - start < 0.05 + 0.03
    assert canaries.stalled_around(np.array([(t0 + t1) / 2]), 0.0, 0.0).tolist() == [True]
    assert canaries.wakes > 300  # two canaries, about 0.45 s each at 1 ms
