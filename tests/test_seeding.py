"""The random streams of a run (core/seeding.py): one per process from the master seed, and a
restarted explorer's fresh one."""

from __future__ import annotations

import numpy as np

from irl.core.seeding import derive_seeds, explorer_seed


def draws(seed, n: int = 8) -> list[float]:
    return np.random.default_rng(seed).standard_normal(n).tolist()


def test_the_first_explorer_keeps_the_runs_stream():
    # restart 0 is the stream every lockstep run and golden hash was made with
    assert explorer_seed(7) == derive_seeds(7)["explorer"]


def test_each_restart_draws_a_stream_of_its_own_that_the_seed_rebuilds():
    streams = [draws(explorer_seed(7, k)) for k in range(4)]
    assert all(a != b for i, a in enumerate(streams) for b in streams[i + 1:])
    assert draws(explorer_seed(7, 2)) == streams[2]  # rebuilt from seed and count alone
    assert draws(explorer_seed(8, 1)) != streams[1]
