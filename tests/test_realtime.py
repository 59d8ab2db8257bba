"""Wall-clock behaviour: the plant keeps its 0.1 s period while the learner saturates a core."""

from __future__ import annotations

import numpy as np
import pytest

from irl.services.launcher import launch
from irl.services.recordings import iter_messages
from irl.tools.profiles import CLEAR
from tests.conftest import launch_config


def _busy_learner_run(tmp_path, run_id: str, seconds: float, **extra):
    """A realtime cart-pole IRAWC run of ``seconds`` whose learner is always busy (n1 and
    n_inf so large that the internal loop never catches up): its states and statistics."""
    cfg = launch_config(tmp_path, run_id, **{
        "clock": "realtime", "stop.duration_s": seconds, "stop.trials": CLEAR,
        "stop.average": CLEAR, "algorithm.n1": 1000.0, "algorithm.n_inf": 1_000_000, **extra,
    })
    res = launch(cfg, quiet=True)
    assert res.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    states, stats = [], []
    for topic, m in iter_messages(res.recording, {"plant/state", "learner/stats"}):
        (states if topic == "plant/state" else stats).append(m)
    return states, stats


@pytest.mark.realtime
def test_realtime_period_holds_with_the_learner_busy(tmp_path, figures):
    states, stats = _busy_learner_run(tmp_path, "rt1", 20.0)
    t = np.array([s.wall_time for s in states])
    period = np.diff(t)
    lat = np.array([s.action_latency for s in states if s.action_latency is not None])
    upd = np.array([s.updates for s in stats[1:]])
    figures(f"{len(states)} states, mean period {1e3 * period.mean():.3f} ms, "
            f"p99 |period - 100 ms| {1e3 * np.percentile(np.abs(period - 0.1), 99):.3f} ms, "
            f"latency p50 {1e3 * np.median(lat):.2f} ms p99 {1e3 * np.percentile(lat, 99):.2f} ms, "
            f"learner updates/step median {np.median(upd):.0f}")
    assert len(states) >= 190  # ~20 s at 10 Hz
    assert abs(period.mean() - 0.1) < 1e-3
    assert not any(s.action_missed for s in states)
    assert states[-1].deadline_misses == 0
    assert np.median(upd) >= 100  # the learner really was busy learning meanwhile


@pytest.mark.realtime
def test_realtime_one_step_algorithm_learns_every_step(tmp_path):
    # RAWC has no minibatch: the realtime learner's chunk must not need one (it once did, and
    # the learner died at its first update, restarted by the supervisor, and learned nothing).
    cfg = launch_config(tmp_path, "rt-rawc", profile="cartpole-rawc", **{
        "clock": "realtime", "stop.duration_s": 3.0, "stop.trials": CLEAR,
        "stop.average": CLEAR})
    res = launch(cfg, quiet=True)
    assert res.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    tr = [m for _t, m in iter_messages(res.recording, {"explorer/transition"})]
    stats = [m for _t, m in iter_messages(res.recording, {"learner/stats"})]
    assert len(tr) >= 20
    assert stats[-1].total_updates >= len(tr) - 1  # one update per step (the last may be due)


def test_realtime_chunks_are_whole_minibatches_of_about_a_millisecond():
    from irl.services.learner import chunk_size

    assert chunk_size(1, 0.0) == 1  # no rate measured yet: one minibatch
    assert chunk_size(32, 0.0) == 32
    assert chunk_size(1, 1_000_000.0) == 1000  # the compiled per-sample loop: ~1 ms of work
    assert chunk_size(32, 1_000_000.0) == 992
    assert chunk_size(32, 3_000.0) == 32  # torch, per sample: never less than a minibatch


@pytest.mark.realtime
def test_a_10_ms_period_holds_with_the_learner_busy(tmp_path, figures):
    """The cart-pole at ``plant.params.dt = 0.01`` (100 Hz) while the learner saturates a core:
    states on their absolute deadlines, actions in time. Tolerances for a busy 2-core machine;
    the quiet figures are in docs/benchmarks.md (``python -m benchmarks.period10``)."""
    states, stats = _busy_learner_run(tmp_path, "rt10", 8.0, **{"plant.params": {"dt": 0.01}})
    t = np.array([s.wall_time for s in states])
    dev = np.abs(np.diff(t) - 0.01)
    lat = np.array([s.action_latency for s in states if s.action_latency is not None])
    upd = np.array([s.updates for s in stats[1:]])
    misses = states[-1].deadline_misses
    figures(f"{len(states)} states, {misses} deadline misses, |period - 10 ms| p99 "
            f"{1e3 * np.percentile(dev, 99):.3f} ms, latency p50 {1e3 * np.median(lat):.2f} ms "
            f"p99 {1e3 * np.percentile(lat, 99):.2f} ms, learner updates/step median "
            f"{np.median(upd):.0f}")
    assert len(states) >= 700  # ~8 s at 100 Hz (less the start and the stop)
    assert abs((t[-1] - t[0]) / (len(t) - 1) - 0.01) < 2e-4  # no drift
    assert misses <= len(states) // 200  # at most 0.5 %; quiet: 1 in 6 000
    assert not any(s.fault for s in states)
    assert np.percentile(dev, 99) < 0.004  # quiet: 0.5 ms
    assert np.median(lat) < 0.005  # quiet: 1.5 ms
    assert np.median(upd) >= 10  # the learner really was busy learning meanwhile
