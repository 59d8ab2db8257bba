"""The compiled one-step algorithms (core/kernels/onestep.py) and the compiled policy
(core/policy.CompiledPolicy) equal their torch references: RAWC (Table 4.1), RAWC(lambda)
(Table 4.2), AD-HDP (Table 7.5), OLM-HDP (Table 7.6).

The one-step algorithms have no minibatch (one update per control step, on that step's
transition alone), so "the same weights after N updates" is N control steps on fixed
transitions. Bitwise identity is not expected: a matrix product's sums may run in another
order in torch's BLAS (about 1e-16 per step).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from irl.core.algorithms import Transition, make_algorithm
from irl.core.config import ConfigError
from irl.core.distributions import NormalDistribution
from irl.core.plants import build_plant
from irl.core.policy import CompiledPolicy, Policy, make_policy
from irl.core.runner import run_lockstep
from irl.tools.profiles import build_config

RTOL = 1e-10
NETS = ("actor", "critic", "model_r", "model_s")
STATE = {"rawc_lambda": ("m_theta", "m_V")}  # what else a step changes (the traces)


def _pair(profile: str, **over) -> tuple:
    """The profile's algorithm on each backend, the same random weights (every output layer
    away from 0, so that every gradient is non-zero)."""
    algos = []
    for backend in ("torch", "numba"):
        cfg = build_config(profile, {"algorithm.backend": backend,
                                     **{f"algorithm.{k}": v for k, v in over.items()}})
        algos.append(make_algorithm(cfg, build_plant(cfg), 0))
    rng = np.random.default_rng(7)
    for n in NETS:
        if hasattr(algos[0], n):
            w = rng.normal(0.0, 0.5, getattr(algos[0], n).n_params)
            for a in algos:
                getattr(a, n).set_flat(w)
    return algos


def _transitions(plant, n: int, rng: np.random.Generator) -> list[Transition]:
    """A walk of n steps with terminal steps and trial changes (the traces restart), and one
    step that does not continue the last (a dropped transition)."""
    out, trial = [], 0
    x = plant.reset(seed=3)[0]
    for i in range(n):
        xn = x + rng.normal(0.0, 0.2, x.shape)
        end = i % 29 == 28
        out.append(Transition(x, rng.normal(0.0, 2.0, plant.action_dim), float(rng.normal()),
                              xn, -1.6, end and i % 2 == 0, trial))
        trial += end
        x = xn if i != 50 else xn + 1.0
    return out


def _assert_same_state(ref, fast) -> None:
    for n in NETS + STATE.get(ref.name, ()):
        if hasattr(ref, n):
            a, b = getattr(ref, n), getattr(fast, n)
            a, b = (v.get_flat() if hasattr(v, "get_flat") else v.numpy() for v in (a, b))
            np.testing.assert_allclose(b, a, rtol=RTOL, err_msg=n)


def _run(ref, fast, trs: list[Transition]) -> None:
    for tr in trs:
        for a in (ref, fast):
            assert a.update(a.observe(tr)) == 1
        s, t = ref.step_stats, fast.step_stats
        assert t.sum_abs_td == pytest.approx(s.sum_abs_td, rel=RTOL)
        assert (t.updates, t.sum_rho, t.clipped) == (s.updates, s.sum_rho, s.clipped)
        assert t.extra == pytest.approx(s.extra, rel=RTOL)


@pytest.mark.parametrize("profile", ["cartpole-rawc", "cartpole-rawc-lambda", "cartpole-adhdp",
                                     "cartpole-olmhdp", "mimo-rawc", "mimo-rawc-lambda"])
def test_kernel_equals_the_torch_steps(profile):
    ref, fast = _pair(profile)
    assert ref.kernel is None and fast.kernel is not None
    _run(ref, fast, _transitions(ref.plant, 200, np.random.default_rng(1)))
    _assert_same_state(ref, fast)


@pytest.mark.parametrize("profile", ["cartpole-adhdp", "cartpole-olmhdp"])
def test_kernel_applies_G_as_the_reference(profile):
    """A(x) pushed above, then below, the G box (7.1): G acts on every step."""
    for shift in (15.0, -30.0):
        ref, fast = _pair(profile)
        for a in (ref, fast):
            a.actor.b2 += shift
        trs = _transitions(ref.plant, 40, np.random.default_rng(2))
        _run(ref, fast, trs)
        assert fast.step_stats.clipped == 1
        _assert_same_state(ref, fast)


def test_rawc_lambda_kernel_at_lambda_0_is_the_rawc_kernel_bit_for_bit():
    (_, a), (_, b) = _pair("cartpole-rawc"), _pair("cartpole-rawc-lambda", lam=0.0)
    for tr in _transitions(a.plant, 60, np.random.default_rng(4)):
        a.update(a.observe(tr))
        b.update(b.observe(tr))
    for n in ("actor", "critic"):
        assert np.array_equal(getattr(a, n).get_flat(), getattr(b, n).get_flat())


@pytest.mark.parametrize("profile", ["cartpole-rawc", "cartpole-rawc-lambda", "cartpole-adhdp",
                                     "cartpole-olmhdp", "mimo-rawc"])
def test_lockstep_runs_agree_on_both_backends(profile):
    """300 in-process lockstep steps: the same trials, the transitions (drawn by the compiled
    policy on numba) and the final weights equal to ~1e-8."""
    runs = [run_lockstep(build_config(profile, {"algorithm.backend": b}), keep_transitions=True,
                         max_steps=300) for b in ("torch", "numba")]
    ref, fast = runs
    assert [(t.steps, t.terminal) for t in ref.trials] == [(t.steps, t.terminal)
                                                           for t in fast.trials]
    assert isinstance(make_policy(fast.algorithm.cfg, fast.algorithm.plant), CompiledPolicy)
    for p, q in zip(ref.transitions, fast.transitions, strict=True):
        assert (p.terminal, p.trial) == (q.terminal, q.trial)
        for f in ("x", "u", "r", "x_next", "logphi"):
            np.testing.assert_allclose(getattr(q, f), getattr(p, f), rtol=1e-8, atol=1e-12,
                                       err_msg=f)
    for n in NETS:
        if hasattr(ref.algorithm, n):
            np.testing.assert_allclose(getattr(fast.algorithm, n).get_flat(),
                                       getattr(ref.algorithm, n).get_flat(), rtol=1e-8,
                                       atol=1e-12)


@pytest.mark.parametrize("profile,variance", [("cartpole-rawc", 4.0), ("mimo-rawc", [3e-3, 1e-3]),
                                              ("mimo-rawc", [[3e-3, 1e-3], [1e-3, 2e-3]])])
def test_compiled_policy_equals_the_torch_policy(profile, variance):
    """The same u from the same draws (the Generators end in the same state), the same theta
    and ln phi, on one actor; for the 2-d action also a full covariance (not a config value,
    but NormalDistribution takes one)."""
    cfg = build_config(profile)
    plant = build_plant(cfg)
    fast = make_policy(cfg, plant)
    assert isinstance(fast, CompiledPolicy)
    dist = NormalDistribution(variance, plant.action_dim)
    fast, ref = CompiledPolicy(fast.actor, dist, plant), Policy(fast.actor, dist, plant)
    fast.actor.set_flat(np.random.default_rng(5).normal(0.0, 0.5, fast.actor.n_params))
    r1, r2 = np.random.default_rng(9), np.random.default_rng(9)
    for x in np.random.default_rng(6).normal(0.0, 1.0, (100, plant.state_dim)):
        a, b = ref.act(x, r1), fast.act(x, r2)
        np.testing.assert_allclose(b.theta, a.theta, rtol=1e-12)
        np.testing.assert_allclose(b.u, a.u, rtol=1e-12)
        assert b.logphi == pytest.approx(a.logphi, rel=1e-12)
        np.testing.assert_allclose(fast.theta(x), ref.theta(x), rtol=1e-12)
    assert r1.bit_generator.state == r2.bit_generator.state


def test_the_policy_stays_on_torch_where_there_is_no_fast_path():
    """The lift's PD-blend actor (7.3.1) and non-normal phi: the torch Policy."""
    lift = build_config("lift-irawc", {"algorithm.backend": "torch"})
    assert type(make_policy(lift, build_plant(lift))) is Policy
    logn = build_config("cartpole-rawc", {"distribution.kind": "lognormal",
                                          "distribution.variance": None, "distribution.sigma": 0.5})
    assert type(make_policy(logn, build_plant(logn))) is Policy
    assert type(make_policy(build_config("cartpole-rawc", {"algorithm.backend": "torch"}),
                            build_plant(logn))) is Policy


def test_no_kernel_for_other_actors_or_phi_is_an_error_not_a_silent_torch_run():
    logn = build_config("cartpole-rawc", {"distribution.kind": "lognormal",
                                          "distribution.variance": None, "distribution.sigma": 0.5})
    with pytest.raises(ConfigError, match="backend"):
        make_algorithm(logn, build_plant(logn), 0)
    lift = build_config("lift-rawc", {"algorithm.backend": "numba"})
    with pytest.raises(ConfigError, match="BlendPDPolicy"):
        make_algorithm(lift, build_plant(lift), 0)
    assert build_config("lift-rawc").algorithm.backend == "torch"  # the profile says so


def test_the_kernels_update_the_torch_tensors_in_place():
    """Checkpoints, published weights and the torch forward passes see every compiled step;
    a loaded state (copied into the tensors) is what the kernel continues from."""
    ref, fast = _pair("cartpole-rawc-lambda")
    trs = _transitions(ref.plant, 30, np.random.default_rng(3))
    before = fast.actor.params.clone()
    _run(ref, fast, trs[:10])
    assert not torch.equal(before, fast.actor.params)
    state = ref.state_dict()
    fast.load_state_dict(state)
    _run(ref, fast, trs[10:])
    _assert_same_state(ref, fast)
