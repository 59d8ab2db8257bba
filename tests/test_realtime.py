"""Wall-clock behaviour: the plant keeps its 0.1 s period while the learner saturates a core."""

from __future__ import annotations

import numpy as np
import pytest

from irl.services.launcher import launch
from irl.services.recordings import iter_messages
from irl.tools.profiles import CLEAR
from tests.conftest import launch_config
from tests.hoststalls import HostWatch, host_or_ours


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
    """Tolerances for a busy 2-core machine; a miss in the host's stalls is the host's
    (``tests/hoststalls.py``), the rest must be none."""
    with HostWatch() as watched:
        states, stats = _busy_learner_run(tmp_path, "rt1", 20.0)
    t = np.array([s.wall_time for s in states])
    # Periods, not states: after a control fault the plant comes back on the grid at the first
    # deadline still ahead, its step ids skipping the parked periods.
    periods = np.array([s.step for s in states])
    lat = np.array([s.action_latency for s in states if s.action_latency is not None])
    upd = np.array([s.updates for s in stats[1:]])
    figures(f"{len(states)} states, mean period "
            f"{1e3 * (t[-1] - t[0]) / (periods[-1] - periods[0]):.3f} ms, p99 |period - 100 ms| "
            f"{1e3 * np.percentile(np.abs(np.diff(t) - 0.1 * np.diff(periods)), 99):.3f} ms, "
            f"latency p50 {1e3 * np.median(lat):.2f} ms p99 {1e3 * np.percentile(lat, 99):.2f} ms, "
            f"learner updates/step median {np.median(upd):.0f}")
    assert len(states) >= 190  # ~20 s at 10 Hz
    assert abs((t[-1] - t[0]) / (periods[-1] - periods[0]) - 0.1) < 1e-3  # no drift
    ours = host_or_ours(states, watched, figures)
    assert not ours.any()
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


def test_the_chunks_speed_is_per_cpu_second_of_the_updates_not_per_wall_second():
    """Under a CPU quota (or beside busy processes) the updates' wall time stretches, their CPU
    time does not: the speed that sizes a chunk is measured in this thread's CPU time."""
    from irl.services.learner import CHUNK_S, UpdateSpeed, chunk_size

    speed = UpdateSpeed()
    speed.add(500, 0.05)
    assert speed.rate == 0.0  # less than a window of CPU time: not measured yet
    speed.add(500, 0.05)
    assert speed.rate == 10_000.0 and chunk_size(1, speed.rate) == 10_000 * CHUNK_S


class _Waits:
    """An algorithm whose update waits (as under a CPU quota) and computes nothing."""

    def update(self, n: int) -> int:
        import time

        time.sleep(0.03)
        return n


class _Computes:
    """An algorithm whose update spins ``n`` microseconds of this thread's CPU."""

    def update(self, n: int) -> int:
        import time

        t_end = time.thread_time() + n * 1e-6
        while time.thread_time() < t_end:
            pass
        return n


def test_a_timed_update_counts_the_cpu_it_used_not_the_wall_time_it_took():
    from irl.services.learner import UpdateSpeed, timed_update

    waits = UpdateSpeed()
    for _ in range(8):  # 0.24 s of wall time, over two windows of wall time: none of CPU
        assert timed_update(_Waits(), 100, waits) == 100
    assert waits.rate == 0.0
    computes = UpdateSpeed()
    for _ in range(6):  # 20 ms of CPU a call
        timed_update(_Computes(), 20_000, computes)
    assert 0.7e6 < computes.rate <= 1.0e6  # one update a microsecond, less the loop's overhead


def test_realtime_chunks_are_whole_minibatches_of_about_a_millisecond():
    from irl.services.learner import chunk_size

    assert chunk_size(1, 0.0) == 1  # no rate measured yet: one minibatch
    assert chunk_size(32, 0.0) == 32
    assert chunk_size(1, 1_000_000.0) == 1000  # the compiled per-sample loop: ~1 ms of work
    assert chunk_size(32, 1_000_000.0) == 992
    assert chunk_size(32, 3_000.0) == 32  # torch, per sample: never less than a minibatch


def _run_at_10_ms(tmp_path, run_id: str) -> dict[str, np.ndarray]:
    """An 8 s busy-learner run at 100 Hz, the plant and the explorer under SCHED_FIFO (what a
    100 Hz plant needs: under nice, beside a busy machine's other work, tens of deadlines a run
    are ours; docs/benchmarks.md), with the host's stalls watched beside it: per state
    whether its action missed, whether it was a control fault (``fault_misses`` misses in a
    row: a 30 ms stall) and whether it was *calm*; the period's deviation between calm
    neighbours; the latency of calm states; the learner's updates per step.

    A state is calm when no canary (tools/hoststeal.py ``StallSampler``) saw a CPU withheld
    from 20 ms before it to its next period, the backlog of a stall included; without the
    right to SCHED_FIFO, when no clock tick of steal was counted within 30 ms of it (coarser:
    a burst of a few milliseconds may not show). ``steal_calm`` is the second criterion
    always, to print beside the first."""
    with HostWatch() as w:
        states, stats = _busy_learner_run(tmp_path, run_id, 8.0, **{
            "plant.params": {"dt": 0.01}, "control_sched": "fifo"})
    canaries, steal, watched = w.canaries, w.steal, w.by_canaries
    t = np.array([s.wall_time for s in states])
    # Periods, not states: after a control fault the plant parks and comes back on the grid at
    # the first deadline still ahead, its step ids skipping the parked periods.
    periods = np.array([s.step for s in states])
    assert len(states) >= 700  # ~8 s at 100 Hz (less the start and the stop)
    assert abs((t[-1] - t[0]) / (periods[-1] - periods[0]) - 0.01) < 2e-4  # no drift
    steal_calm = steal.stolen_around(t, 0.03) == 0
    calm = ~canaries.stalled_around(t, 0.02, 0.01) if watched else steal_calm
    answered = np.array([s.action_latency is not None for s in states])
    return {"missed": np.array([s.action_missed for s in states]), "calm": calm,
            "steal_calm": steal_calm, "fault": np.array([s.fault for s in states]),
            "since_start": t - t[0], "canaries": np.full(len(t), watched),
            "dev": np.abs(np.diff(t) - 0.01 * np.diff(periods))[calm[1:] & calm[:-1]],
            "lat": np.array([s.action_latency for s in states if s.action_latency is not None])[
                calm[answered]],
            "upd": np.array([s.updates for s in stats[1:]])}


@pytest.mark.realtime
def test_a_10_ms_period_holds_with_the_learner_busy(tmp_path, figures):
    """The cart-pole at ``plant.params.dt = 0.01`` (100 Hz) while the learner saturates a core:
    states on their absolute deadlines, actions in time. Tolerances for a busy 2-core machine;
    the quiet figures are in docs/benchmarks.md (``python -m benchmarks.period10``).

    On a VM the hypervisor withholds the vCPUs in bursts of up to tens of milliseconds, and at
    10 ms each burst misses a deadline or two whatever the controller does
    (``benchmarks.period10`` finds the misses inside them). So each state is set against the
    host's stalls around it (``_run_at_10_ms``): the 0.5 % of misses allowed is of the *calm*
    states and counts only the misses among them; none of them may be a control fault, and
    jitter and latency are taken there too. The host leaves some runs few calm states: then up
    to two more runs add theirs (none when, at the calmest run's rate, they could not make up
    the rest), and if 300 are still not reached the test skips, saying how many were not
    calm."""
    runs: list[dict[str, np.ndarray]] = []
    while len(runs) < 3 and (calm_n := sum(r["calm"].sum() for r in runs)) < 300:
        # No more runs when the rest, each as calm as the calmest so far, could not reach 300:
        # in a heavy hour the first run tells (CI's time is short).
        if runs and calm_n + (3 - len(runs)) * max(r["calm"].sum() for r in runs) < 300:
            break
        runs.append(_run_at_10_ms(tmp_path, f"rt10-{len(runs)}"))
    r = {k: np.concatenate([run[k] for run in runs]) for k in runs[0]}
    missed, calm, fault, steal_calm = r["missed"], r["calm"], r["fault"], r["steal_calm"]
    by = "the canaries" if r["canaries"].all() else "the steal ticks"
    counts = (f"calm by {by}: {len(runs)} run(s), {len(calm)} states, {missed.sum()} deadline "
              f"misses and {fault.sum()} faults, {(missed & calm).sum()} and "
              f"{(fault & calm).sum()} of them among the {calm.sum()} calm states (the steal "
              f"ticks call {steal_calm.sum()} calm, {(missed & steal_calm).sum()} misses there; "
              f"the calm misses at {np.round(r['since_start'][missed & calm], 2).tolist()} s "
              f"into their runs)")
    if calm.sum() < 300:
        pytest.skip(f"the host stalled the CPUs around {(~calm).mean():.0%} of the states, ours "
                    f"cannot be told from its: {counts}")
    figures(f"{counts}; calm |period - 10 ms| p99 {1e3 * np.percentile(r['dev'], 99):.3f} ms, "
            f"latency p50 {1e3 * np.median(r['lat']):.2f} ms p99 "
            f"{1e3 * np.percentile(r['lat'], 99):.2f} ms, learner updates/step median "
            f"{np.median(r['upd']):.0f}")
    assert (missed & calm).sum() <= calm.sum() // 200  # at most 0.5 % where the host let us run
    assert not (fault & calm).any()
    assert np.percentile(r["dev"], 99) < 0.004  # quiet: 0.5 ms
    assert np.median(r["lat"]) < 0.005  # quiet: 1.5 ms
    assert np.median(r["upd"]) >= 10  # the learner really was busy learning meanwhile


@pytest.mark.realtime
def test_realtime_learning_gets_its_whole_intensity(tmp_path, figures):
    """Issue 18 in short: the default profile learning on the wall clock for 25 s of plant
    time (a few trials), with every state answered by its deadline and the learner doing,
    within each 0.1 s period, the sample updates the intensity owes for it (Table 7.2 step 4),
    adopted by the explorer at once. ``n1 = 10`` brings the owed to ``n_inf = 1 000`` (the
    profile's intensity from a 4 000-transition database on) after 100 steps instead of
    4 000, so the short run carries a long run's load. The 5-seed tables are in
    docs/results.md (``benchmarks.cpu_share``)."""
    cfg = launch_config(tmp_path, "rt-learn", **{
        "clock": "realtime", "stop.duration_s": 25.0, "stop.trials": CLEAR,
        "stop.average": CLEAR, "algorithm.n1": 10.0})
    with HostWatch() as watched:
        res = launch(cfg, quiet=True)
    assert res.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    msgs: dict[str, list] = {}
    for topic, m in iter_messages(res.recording, {"plant/state", "learner/stats",
                                                  "explorer/action"}):
        msgs.setdefault(topic, []).append(m)
    states, stats, actions = msgs["plant/state"], msgs["learner/stats"], msgs["explorer/action"]
    full = [m for m in stats if m.owed >= cfg.algorithm.n_inf]
    ratio = np.array([m.updates / m.owed for m in stats if m.owed])
    versions = len({a.weights_version for a in actions})
    figures(f"{len(states)} states, {states[-1].deadline_misses} deadline misses; intensity "
            f"done/owed median {np.median(ratio):.3f}, 5th percentile "
            f"{np.percentile(ratio, 5):.3f}, over {len(full)} steps owing {cfg.algorithm.n_inf}"
            f" {np.mean([m.updates for m in full]):.0f} done on average; {versions} weights "
            f"versions acted on in {len(actions)} actions")
    ours = host_or_ours(states, watched, figures)
    assert not ours.any() and not any(s.fault for s in states)
    assert len(full) >= 100  # from step 100 on (of 250) the full intensity is owed
    # Achieved intensity: the owed updates done before the next transition came. Quiet, every
    # step gets them all (1 000 updates take a few ms); a busy machine may cut a few steps.
    assert np.median(ratio) == 1.0
    assert sum(m.updates for m in stats) >= 0.9 * sum(m.owed for m in stats)
    # ... and the explorer acted on the new weights as they came: one version per step or so.
    assert versions >= 0.5 * len(actions)


def test_a_warm_wait_hands_over_at_once_without_holding_the_gil():
    """``Inbox.wait_warm`` polls without sleeping but lets another thread run between looks:
    with the switch interval at half a second, a poll that held the GIL would keep the
    producer (Zenoh's callback thread) from queueing for that long."""
    import sys
    import threading
    import time

    from irl.services.bus import Inbox

    inbox = Inbox()
    assert inbox.wait_warm(0.02) is False  # nothing comes: back after the time given
    before = sys.getswitchinterval()
    sys.setswitchinterval(0.5)
    try:
        t0 = time.monotonic()
        producer = threading.Timer(0.005, lambda: inbox.q.put(("k", b"", "")))
        producer.start()
        assert inbox.wait_warm(2.0) is True
        waited = time.monotonic() - t0
        producer.join()
    finally:
        sys.setswitchinterval(before)
    assert waited < 0.25, f"the producer waited {waited:.3f} s for the GIL"


def test_the_plants_clock_warms_up_before_the_deadline_and_still_meets_it():
    """``prewarm_ms``: the warm-up runs at least ``prewarm`` before the deadline (never
    earlier), and the clock still returns at the deadline, not before."""
    import time

    from irl.services.plant import RealtimeClock

    calls: list[float] = []
    clock = RealtimeClock(0.05, 0.002, prewarm=0.01, warm_up=lambda: calls.append(time.monotonic()))
    clock.wait_for(1)
    back = time.monotonic()
    deadline = clock.deadline(1)
    assert len(calls) == 1
    assert deadline - 0.01 <= calls[0] <= back and back >= deadline
    RealtimeClock(0.05, 0.002, prewarm=0.0, warm_up=lambda: calls.append(0.0)).wait_for(1)
    assert len(calls) == 1  # no prewarm: no warm-up


def _explorer(tmp_path, **overrides):
    import logging

    from irl.services.bus import Inbox, Liveness
    from irl.services.explorer import Explorer

    class NoBus:  # an explorer that must not publish
        def publish(self, *a, **k):
            raise AssertionError(f"published {a}")

    cfg = launch_config(tmp_path, "warm", **{"clock": "realtime", **overrides})
    return Explorer(cfg, NoBus(), Inbox(), Inbox(), Liveness(), logging.getLogger("t"))


def test_the_explorers_warm_up_sends_nothing_and_leaves_the_runs_random_stream_alone(tmp_path):
    from irl.messages import PlantState

    ex = _explorer(tmp_path, prewarm_ms=2.0)
    ex.warm_up()  # no state yet: nothing to warm up on
    ex.last = PlantState(run_id="warm", seq=3, plant_time=0.3, wall_time=0.0, step=3, trial=0,
                         trial_step=3, x=[0.1, 0.2, 0.3, 0.4], reward=0.5, deadline_misses=0)
    before = ex.rng.bit_generator.state
    warm_before = ex.warm_rng.bit_generator.state
    ex.warm_up()
    assert ex.rng.bit_generator.state == before  # the run's actions are those drawn without
    assert ex.warm_rng.bit_generator.state != warm_before  # it did draw, from its own stream
    assert not ex.states.rejected


def test_the_explorer_warms_up_once_per_state_due(tmp_path, monkeypatch):
    import time

    ex = _explorer(tmp_path, prewarm_ms=2.0)
    runs: list[float] = []
    monkeypatch.setattr(ex, "warm_up", lambda: runs.append(time.monotonic()))
    stop = lambda: False  # noqa: E731 (a StopFlag would take this process's signals)
    ex.due = time.monotonic() + 0.01
    assert ex.next_state(stop) is None  # no state comes: asleep to 2 ms before, warm, wait
    assert len(runs) == 1 and runs[0] >= ex.due - 0.002
    assert ex.next_state(stop) is None  # the same state still due: no second warm-up
    assert len(runs) == 1


def test_the_prewarm_adopts_the_weights_that_came_before_the_state(tmp_path):
    """Their validation off the state -> action path: adopted at the prewarm, so the answer
    acts with them as it would have had it taken them itself."""
    import time

    from irl.messages import TOPICS, PolicyWeights

    ex = _explorer(tmp_path, prewarm_ms=2.0)
    w = ex.policy.actor.get_flat()
    msg = PolicyWeights(run_id="warm", seq=0, plant_time=0.0, wall_time=0.0, version=4,
                        algorithm="irawc", n_params=len(w), weights=(w + 0.5).tolist())
    ex.weights.q.put(("irl/warm/learner/weights", msg.model_dump_json().encode(),
                      TOPICS["learner/weights"].encoding))
    ex.due = time.monotonic() + 0.005
    assert ex.next_state(lambda: False) is None
    assert ex.version == 4 and np.allclose(ex.policy.actor.get_flat(), w + 0.5)


@pytest.mark.realtime
def test_a_prewarmed_realtime_run_keeps_its_period(tmp_path):
    """``prewarm_ms`` through the four processes: every action in time, nothing rejected."""
    cfg = launch_config(tmp_path, "rt-warm", **{
        "clock": "realtime", "prewarm_ms": 2.0, "stop.duration_s": 4.0, "stop.trials": CLEAR,
        "stop.average": CLEAR})
    res = launch(cfg, quiet=True)
    assert res.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    states = [m for _t, m in iter_messages(res.recording, {"plant/state"})]
    assert len(states) >= 35
    assert sum(s.action_missed for s in states) <= 1
    lat = [s.action_latency for s in states if s.action_latency is not None]
    assert len(lat) >= len(states) - 2 - sum(s.trial_step == 0 for s in states)
