"""RAWC(lambda) (Table 4.2) and SIRAWC (Table 6.1 / 7.1.3) beside RAWC and IRAWC."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from irl.core.algorithms import IRAWC, SIRAWC, RAWCLambda, Transition
from irl.core.approximators import DTYPE
from irl.core.config import RunConfig, algorithm_config
from irl.core.database import TransitionDatabase
from irl.core.plants import CartPoleSwingUp
from irl.core.runner import run_lockstep
from irl.tools.profiles import build_config


def _cfg(name: str, seed: int = 3, **algo) -> RunConfig:
    return RunConfig(seed=seed, algorithm=algorithm_config(name=name, **algo))


def _weights(res) -> tuple[torch.Tensor, torch.Tensor]:
    return res.algorithm.actor.params, res.algorithm.critic.params


# ---- RAWC(lambda) -------------------------------------------------------------------------


def test_rawc_lambda_with_lambda_0_is_rawc_bit_for_bit():
    """Same seed, 200 lockstep steps: every action (drawn from the weights of its step) and the
    final weights are identical, across trial boundaries (where the traces restart)."""
    kw = dict(beta_actor=3e-3, beta_critic=3e-3)
    a = run_lockstep(_cfg("rawc", **kw), keep_transitions=True, max_steps=200)
    b = run_lockstep(_cfg("rawc_lambda", lam=0.0, **kw), keep_transitions=True, max_steps=200)
    assert a.steps == b.steps == 200 and len(a.trials) >= 2
    assert all(np.array_equal(p.u, q.u) and p.r == q.r for p, q in
               zip(a.transitions, b.transitions, strict=True))
    for wa, wb in zip(_weights(a), _weights(b), strict=True):
        assert torch.equal(wa, wb)
    # lambda = 0.5 is a different algorithm on the same data
    c = run_lockstep(_cfg("rawc_lambda", lam=0.5, **kw), max_steps=200)
    assert not torch.equal(_weights(a)[1], _weights(c)[1])


def _algo_with_random_weights(lam: float = 0.5) -> RAWCLambda:
    # The torch reference: its traces are checked bit for bit against its own gradients (the
    # compiled steps equal these to ~1e-15, tests/test_kernels_onestep.py).
    cfg = _cfg("rawc_lambda", lam=lam, beta_actor=3e-3, beta_critic=3e-3, backend="torch")
    algo = RAWCLambda(cfg, CartPoleSwingUp(), seed=0)
    rng = np.random.default_rng(5)
    for net in (algo.actor, algo.critic):  # output layers away from 0: every gradient non-zero
        net.params.copy_(torch.as_tensor(rng.normal(0.0, 0.5, net.n_params), dtype=DTYPE))
    return algo


def _expected(algo: RAWCLambda, tr: Transition):
    """d_t (Table 4.2 step 3) and the two gradients the traces take in, at the current weights."""
    X = torch.as_tensor(algo.plant.features(np.stack([tr.x, tr.x_next])), dtype=DTYPE)
    V, vcache = algo.critic.forward(X[:1])
    v_next = 0.0 if tr.terminal else float(algo.critic(X[1:])[0, 0])
    d = tr.r + algo.a.gamma * v_next - float(V[0, 0])
    e_V = algo.critic.vjp(vcache, torch.ones((1, 1), dtype=DTYPE)).clone()
    theta, acache = algo.actor.forward(X[:1])
    glp = algo.dist.grad_log_prob(torch.as_tensor(np.asarray(tr.u)[None]), theta)
    e_theta = algo.actor.vjp(acache, glp).clone()
    return d, e_theta, e_V


def _step(algo: RAWCLambda, tr: Transition):
    """One control step; checks w += beta d m (4.25)-(4.26); returns the old and new traces."""
    d, e_theta, e_V = _expected(algo, tr)
    old = (algo.m_theta.clone(), algo.m_V.clone())
    w = (algo.actor.params.clone(), algo.critic.params.clone())
    assert algo.observe(tr) == 1 and algo.update(1) == 1
    assert algo.step_stats.sum_abs_td == pytest.approx(abs(d), rel=1e-12)
    torch.testing.assert_close(algo.actor.params - w[0], algo.a.beta_actor * d * algo.m_theta,
                               rtol=1e-9, atol=1e-15)
    torch.testing.assert_close(algo.critic.params - w[1], algo.a.beta_critic * d * algo.m_V,
                               rtol=1e-9, atol=1e-15)
    return old, (e_theta, e_V)


def _trajectory(rng, n: int, trial: int, x0=None) -> list[Transition]:
    x = rng.uniform(-1, 1, 4) if x0 is None else x0
    out = []
    for _ in range(n):
        xn = x + rng.normal(0, 0.1, 4)
        out.append(Transition(x, rng.normal(0, 2, 1), float(rng.normal()), xn, -1.6, False, trial))
        x = xn
    return out


def test_traces_decay_by_gamma_lambda_and_restart_at_each_trial():
    algo = _algo_with_random_weights(lam=0.5)
    gl = algo.a.gamma * 0.5
    rng = np.random.default_rng(1)
    trial0 = _trajectory(rng, 4, 0)
    trial1 = _trajectory(rng, 2, 1, x0=trial0[-1].x_next)
    for k, tr in enumerate(trial0):
        (m_theta, m_V), (e_theta, e_V) = _step(algo, tr)
        if k == 0:  # Step 0: m = 0, so the first trace is the first gradient
            assert not m_theta.any() and not m_V.any()
        torch.testing.assert_close(algo.m_theta, gl * m_theta + e_theta, rtol=1e-12, atol=0)
        torch.testing.assert_close(algo.m_V, gl * m_V + e_V, rtol=1e-12, atol=0)
    # A new trial (here from where trial 0 stopped): nothing of trial 0 is left in the traces.
    _, (e_theta, e_V) = _step(algo, trial1[0])
    assert torch.equal(algo.m_theta, e_theta) and torch.equal(algo.m_V, e_V)
    _, (e_theta, e_V) = _step(algo, trial1[1])
    assert not torch.equal(algo.m_V, e_V)  # ... and within it they accumulate again
    # A step missing inside one trial (realtime: a dropped transition) restarts them too.
    gap = _trajectory(rng, 1, 1)[0]
    _, (e_theta, e_V) = _step(algo, gap)
    assert torch.equal(algo.m_theta, e_theta) and torch.equal(algo.m_V, e_V)


def test_rawc_lambda_terminal_does_not_bootstrap_and_a_time_out_does():
    algo = _algo_with_random_weights()
    rng = np.random.default_rng(2)
    *body, last = _trajectory(rng, 3, 0)
    for tr in body:
        _step(algo, tr)
    terminal = Transition(last.x, last.u, -30.0, last.x_next, last.logphi, True, 0)
    X = torch.as_tensor(algo.plant.features(np.stack([last.x, last.x_next])), dtype=DTYPE)
    v, v_next = (float(y) for y in algo.critic(X)[:, 0])
    assert algo.a.gamma * v_next != pytest.approx(0.0, abs=1e-3)
    _step(algo, terminal)
    assert algo.step_stats.sum_abs_td == pytest.approx(abs(-30.0 - v), rel=1e-12)
    # A time-out ends trial 1 at an acceptable state: d bootstraps from V(x_{t+1}).
    timeout = _trajectory(rng, 1, 1)[0]
    X = torch.as_tensor(algo.plant.features(np.stack([timeout.x, timeout.x_next])), dtype=DTYPE)
    v, v_next = (float(y) for y in algo.critic(X)[:, 0])
    assert algo.a.gamma * v_next != pytest.approx(0.0, abs=1e-3)
    _step(algo, timeout)
    expected = timeout.r + algo.a.gamma * v_next - v
    assert algo.step_stats.sum_abs_td == pytest.approx(abs(expected), rel=1e-12)
    # ... and trial 2 starts with fresh traces.
    _, (e_theta, e_V) = _step(algo, _trajectory(rng, 1, 2, x0=timeout.x_next)[0])
    assert torch.equal(algo.m_theta, e_theta) and torch.equal(algo.m_V, e_V)


# ---- SIRAWC and the bounded database ------------------------------------------------------


def test_bounded_database_is_a_ring_of_the_most_recent():
    db = TransitionDatabase(4, 1, capacity=2, max_len=5)
    slots = [db.append(np.full(4, i), [i], float(i), np.full(4, i + 1), -i, i % 3 == 0, i // 4)
             for i in range(12)]
    assert slots == [0, 1, 2, 3, 4, 0, 1, 2, 3, 4, 0, 1]  # grows 2 -> 4 -> 5, then wraps
    assert len(db) == 5 and db.capacity == 5
    v = db.view()
    assert sorted(v.r.tolist()) == [7.0, 8.0, 9.0, 10.0, 11.0]
    assert v.x[:, 0].tolist() == [10.0, 11.0, 7.0, 8.0, 9.0]  # slot order, rotated
    assert v.x_next[:, 0].tolist() == [11.0, 12.0, 8.0, 9.0, 10.0]
    assert v.terminal.tolist() == [False, False, False, False, True]
    assert v.trial.tolist() == [2, 2, 1, 2, 2] and v.logphi.tolist() == [-10, -11, -7, -8, -9]
    assert v.r.flags["C_CONTIGUOUS"] and v.x.flags["C_CONTIGUOUS"]
    with pytest.raises(ValueError):
        TransitionDatabase(4, 1, max_len=0)


def _tr(i: int, r: float | None = None) -> Transition:
    x = np.full(4, 0.01 * (i % 50))
    return Transition(x, np.array([0.5]), float(i) if r is None else r, x + 0.01, -1.6, False, 0)


def test_sirawc_never_holds_more_than_n2_events():
    algo = SIRAWC(_cfg("sirawc", n2=50, n_inf=10, minibatch=1), CartPoleSwingUp(), seed=0)
    for i in range(300):
        algo.update(algo.observe(_tr(i)))
        assert len(algo.db) == min(i + 1, 50) and algo.db.capacity <= 50
    assert sorted(algo.db.view().r.tolist()) == list(range(250, 300))


def test_sirawc_learns_from_the_window_only():
    """Events older than the n2 most recent are gone: a poisoned past does not reach the weights
    (IRAWC, which keeps everything, picks it up)."""
    out = {}
    for cls, name in ((SIRAWC, "sirawc"), (IRAWC, "irawc")):
        window = {"n2": 50} if name == "sirawc" else {}
        algo = cls(_cfg(name, n_inf=10, **window), CartPoleSwingUp(), seed=0)
        for i in range(150):
            algo.observe(_tr(i, r=math.nan if i < 100 else 0.5))  # no update: fill D first
        assert algo.update(400) == 400
        out[name] = algo.critic.params
    assert torch.isfinite(out["sirawc"]).all() and not torch.isfinite(out["irawc"]).all()


@pytest.mark.parametrize(("n2", "cap"), [(2000, 10), (20, 5)])
def test_sirawc_intensity_is_min_n1_D_n_inf_with_D_at_most_n2(n2, cap):
    """Table 7.4: n1 0.25, n_inf 10. With n2 = 2000 n_inf binds from #D = 40 on; with n2 = 20
    the window does, at n1 n2 = 5 per step."""
    algo = SIRAWC(_cfg("sirawc", n1=0.25, n_inf=10, n2=n2), CartPoleSwingUp(), seed=0)
    owed = [algo.observe(_tr(i)) for i in range(300)]
    assert owed[:4] == [0, 0, 1, 1]  # 0.25, 0.75, 1.5, 2.5 owed in total by #D = 1..4
    k = 4 * cap  # #D at which n1 #D reaches the cap
    assert sum(owed[:k]) == math.floor(0.25 * k * (k + 1) / 2)
    assert all(o == cap for o in owed[k:])


def test_sirawc_is_irawc_while_the_window_is_not_full():
    """Same seed and parameters: until D holds n2 events, SIRAWC is IRAWC step for step."""
    kw = dict(n_inf=10, minibatch=1)
    a = run_lockstep(_cfg("irawc", **kw), max_steps=150)
    b = run_lockstep(_cfg("sirawc", **kw, n2=10**6), max_steps=150)
    for wa, wb in zip(_weights(a), _weights(b), strict=True):
        assert torch.equal(wa, wb)


# ---- profiles, config, short runs -----------------------------------------------------------


def test_config_fields_and_profiles_carry_table_7_4():
    assert (algorithm_config("rawc_lambda").lam, algorithm_config("sirawc").n2) == (0.5, 2000)
    for name, bad in (("rawc_lambda", {"lam": 1.5}), ("rawc_lambda", {"lam": -0.1}),
                      ("sirawc", {"n2": 0})):
        with pytest.raises(ValidationError):
            algorithm_config(name, **bad)
    rl = build_config("cartpole-rawc-lambda")
    assert (rl.algorithm.name, rl.algorithm.beta_actor, rl.algorithm.beta_critic,
            rl.algorithm.lam, rl.stop.trials, rl.stop.average) == (
        "rawc_lambda", 3e-3, 3e-3, 0.5, 3000, None)
    s = build_config("cartpole-sirawc")
    sa = s.algorithm
    assert (sa.name, sa.beta_actor, sa.beta_critic, sa.n_inf, sa.n1, sa.n2) == (
        "sirawc", 1e-3, 1e-3, 10, 0.25, 2000)
    assert (s.stop.trials, s.stop.average) == (1000, None)


@pytest.mark.parametrize(
    ("profile", "overrides"),
    [("cartpole-rawc-lambda", {}), ("cartpole-sirawc", {"algorithm.n2": 100})],
)
def test_short_lockstep_runs_complete_with_finite_weights(profile, overrides):
    cfg = build_config(profile, {"seed": 4, **overrides})
    res = run_lockstep(cfg, max_steps=300)
    assert res.steps == 300 and res.trials
    actor, critic = _weights(res)
    assert torch.isfinite(actor).all() and torch.isfinite(critic).all()
    assert float(critic.abs().sum()) > 0  # it learned something
    if cfg.algorithm.name == "sirawc":
        assert len(res.algorithm.db) == 100
        assert res.algorithm.total_updates > 250 * 10 - 100
    else:
        assert res.algorithm.total_updates == 300
