"""The annealed exploration variance (``distribution.anneal``, core/exploration.py)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from irl.core.algorithms import make_algorithm
from irl.core.config import ConfigError, VarianceAnneal
from irl.core.distributions import NormalDistribution
from irl.core.exploration import VarianceSchedule, annealed_variance
from irl.core.plants import build_plant
from irl.core.runner import run_lockstep
from irl.tools.profiles import build_config

ANNEAL = VarianceAnneal(final=0.25, from_average=0.0, to_average=0.5, window=2)


def test_the_variance_is_the_initial_below_a_the_final_above_b_and_geometric_between():
    assert annealed_variance(4.0, ANNEAL, None) == 4.0
    assert annealed_variance(4.0, ANNEAL, -0.3) == 4.0
    assert annealed_variance(4.0, ANNEAL, 0.0) == 4.0
    assert annealed_variance(4.0, ANNEAL, 0.5) == pytest.approx(0.25)
    assert annealed_variance(4.0, ANNEAL, 0.9) == pytest.approx(0.25)
    assert annealed_variance(4.0, ANNEAL, 0.25) == pytest.approx(1.0)  # sqrt(4 * 0.25)
    got = [annealed_variance(4.0, ANNEAL, a) for a in np.linspace(0, 0.5, 11)]
    assert all(b < a for a, b in itertools.pairwise(got))


def test_the_schedule_averages_the_last_window_trials_step_weighted():
    s = VarianceSchedule(4.0, ANNEAL)
    for r in (0.5, 0.5, 0.5):  # trial 0: 3 steps of 0.5
        s.add(0, r)
    assert s.at_trial(0) == 4.0  # trial 0 is not over while trial 0 goes on
    assert s.at_trial(1) == pytest.approx(0.25)  # A = 0.5 = b
    s.add(1, -1.0)  # trial 1: one step of -1: A = (1.5 - 1) / 4 = 0.125
    s.add(2, 1.0)  # a transition of trial 2 closes trial 1 (the learner's way)
    assert s.average == pytest.approx(0.125)
    assert s.variance == pytest.approx(annealed_variance(4.0, ANNEAL, 0.125))
    s.add(3, 0.0)  # trial 2 (one step of 1): the window drops trial 0
    assert s.average == pytest.approx(0.0) and s.variance == 4.0
    assert list(s.lengths) == [1, 1]


def test_a_schedule_restored_from_its_state_goes_on_alike():
    a, b = VarianceSchedule(4.0, ANNEAL), VarianceSchedule(4.0, ANNEAL)
    for t, r in [(0, 0.3), (0, 0.4), (1, 0.6), (1, 0.2), (2, 0.1)]:
        a.add(t, r)
    b.load_state_dict(a.state_dict())
    assert b.variance == a.variance != 4.0
    for t, r in [(2, 0.9), (3, 0.9), (4, 0.9)]:
        a.add(t, r)
        b.add(t, r)
        assert b.variance == a.variance


def _cfg(**more):
    return build_config("cartpole-irawc", {
        "seed": 3, "stop.trials": 6, "stop.average": None, "algorithm.n_inf": 50,
        "distribution.anneal": {"final": 0.5, "from_average": -2.5, "to_average": -0.5}, **more})


def test_an_in_process_run_draws_each_trial_with_the_variance_of_the_trials_before_it():
    cfg = _cfg()
    res = run_lockstep(cfg, keep_transitions=True)
    by_trial: dict[int, list] = {}
    for tr in res.transitions:
        by_trial.setdefault(tr.trial, []).append(tr)
    totals = [t.total_reward for t in res.trials]
    steps = [t.steps for t in res.trials]
    plant = build_plant(cfg)
    algo = make_algorithm(cfg, plant, 0)  # for its actor's shape; weights come from the run
    changed = 0
    for k, trs in sorted(by_trial.items()):
        lo = max(0, k - 10)
        avg = sum(totals[lo:k]) / sum(steps[lo:k]) if k else None
        v = annealed_variance(4.0, cfg.distribution.anneal, avg)
        changed += v != 4.0
        # ln phi_t is the density of N(theta, v): u - theta is recovered from it and must
        # be a real draw's (ln phi at most the peak's); the peak says which v drew it
        peak = NormalDistribution(v, 1).log_norm
        assert all(tr.logphi <= peak + 1e-12 for tr in trs)
        if v < 4.0:
            assert max(tr.logphi for tr in trs) > NormalDistribution(4.0, 1).log_norm
    assert changed >= 3, "the anneal should have moved C within the run"
    # The learner's C after the run is the last trial's, as its explorer's was.
    last = annealed_variance(4.0, cfg.distribution.anneal,
                             sum(totals[-11:-1]) / sum(steps[-11:-1]))
    assert res.algorithm.dist.C[0, 0] == pytest.approx(last)
    assert isinstance(algo.dist, NormalDistribution)


def test_anneal_is_a_one_line_error_where_it_does_not_apply():
    with pytest.raises(ConfigError, match="anneal"):
        make_algorithm(b := build_config("cartpole-rawc", {
            "distribution.anneal": {"final": 0.5, "from_average": 0.0, "to_average": 0.5}}),
            build_plant(b), 0)
    with pytest.raises(ConfigError, match="from_average < to_average"):
        _cfg(**{"distribution.anneal": {"final": 0.5, "from_average": 0.5, "to_average": 0.5}})
    with pytest.raises(ConfigError, match="one variance"):
        _cfg(**{"distribution.variance": [4.0]})


def test_a_checkpointed_annealing_learner_continues_bit_for_bit():
    cfg = _cfg()
    ref = run_lockstep(cfg, keep_transitions=True)
    trs = ref.transitions
    plant = build_plant(cfg)
    whole, first = make_algorithm(cfg, plant, 11), make_algorithm(cfg, plant, 11)
    half = len(trs) // 2
    for tr in trs[:half]:
        whole.update(whole.observe(tr))
        first.update(first.observe(tr))
    again = make_algorithm(cfg, plant, 11)
    again.load_state_dict(first.state_dict())
    for tr in trs[half:]:
        whole.update(whole.observe(tr))
        again.update(again.observe(tr))
    assert np.array_equal(whole.weights(), again.weights())
    assert whole.dist.C[0, 0] == again.dist.C[0, 0] != 4.0
    assert "schedule.totals" in again.state_dict()
    assert not any(k.startswith("schedule") for k in make_algorithm(
        build_config("cartpole-irawc", {}), plant, 0).state_dict())
    assert math.isfinite(float(whole.weights().sum()))
