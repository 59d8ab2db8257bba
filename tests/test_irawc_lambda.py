"""IRAWC(lambda) and SIRAWC(lambda) (6.1, 6.2, 7.1.3): the lambdas of (6.15), the sequential
estimate q-hat* of (6.14) (its literal recursion against the vectorised form, its mean against
the batch q* of (6.9)), importance sampling (3.11)-(3.13) and Proposition 8, the ring
database's successors, profiles and short runs."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from irl.core.algorithms import IRAWC, IRAWCLambda, SIRAWCLambda, Transition
from irl.core.algorithms.estimators import rho_and_grad_coef
from irl.core.algorithms.irawc_lambda import (
    chain_td,
    lambda_sequence,
    lambdas_literal,
    q_hat_literal,
    upsilon,
)
from irl.core.approximators import DTYPE
from irl.core.config import RunConfig, algorithm_config
from irl.core.distributions import NormalDistribution
from irl.core.plants import CartPoleSwingUp
from irl.core.runner import run_lockstep
from irl.tools.profiles import build_config

GAMMA, LAM_MAX, UPS_MAX = 0.95, 0.5, 5.0


def _cfg(name: str, seed: int = 3, **algo) -> RunConfig:
    return RunConfig(seed=seed, algorithm=algorithm_config(name=name, **algo))


# ---- lambda_i of (6.15) ---------------------------------------------------------------------


def test_lambdas_of_6_15_bound_upsilon_and_follow_the_pattern_of_6_2():
    rng = np.random.default_rng(0)
    # rho in (0, b]: mostly moderate, some at the bound b = 5, some small
    rho = np.exp(rng.normal(0.3, 0.8, size=(3000, 12))).clip(0.02, 5.0)
    rho[::7] = 5.0
    lam = lambda_sequence(rho, GAMMA, LAM_MAX, UPS_MAX)
    assert lam.shape == (3000, 11)
    assert (lam >= 0).all() and (lam <= LAM_MAX).all()
    capped = 0
    for row, lrow in zip(rho, lam, strict=True):
        np.testing.assert_allclose(lrow, lambdas_literal(row, GAMMA, LAM_MAX, UPS_MAX),
                                   rtol=0, atol=1e-12)
        ups = upsilon(row, lrow, GAMMA)  # Upsilon_i^K, K = 0..10
        assert (ups <= UPS_MAX * (1 + 1e-12)).all()  # never above Upsilon_max
        assert (np.diff(ups) >= -1e-12).all()  # Upsilon_i^K <= Upsilon_i^{K+1}
        # <lambda_max, ..., lambda_max, lambda_{i+K}, 0, ...>, K the first with Upsilon^K = max
        below = np.flatnonzero(lrow < LAM_MAX)
        if below.size:
            K = below[0]
            assert ups[K] == pytest.approx(UPS_MAX, rel=1e-12)
            assert (ups[:K] < UPS_MAX).all()
            assert (lrow[K + 1 :] <= 1e-12).all()
            capped += 1
        else:
            assert (ups < UPS_MAX * (1 + 1e-12)).all()
    assert 500 < capped < 3000  # both cases occur
    # Upsilon_max = infinity: every lambda is lambda_max (the constant lambda of RAWC(lambda))
    assert (lambda_sequence(rho, GAMMA, LAM_MAX, math.inf) == LAM_MAX).all()
    # rho_i alone at Upsilon_max: nothing of the future may be added
    assert (lambda_sequence(np.array([[5.0, 1.0, 1.0]]), GAMMA, LAM_MAX, 5.0) == 0).all()


# ---- q-hat* of (6.14): the literal recursion against the vectorised form ---------------------


@pytest.mark.parametrize(("lam_max", "ups_max"), [(LAM_MAX, UPS_MAX), (0.8, UPS_MAX),
                                                  (LAM_MAX, math.inf)])
def test_literal_recursion_of_6_14_and_vectorised_chain_td_agree(lam_max, ups_max):
    """Random chains in the padded layout of Chains: d_i = q-hat*_i - V(x_i) and the number of
    levels of ``chain_td`` (all draws at once) and of ``q_hat_literal`` ((6.14), (6.10) as a
    recursion, (6.15) one K at a time) agree to 1e-10 relative, in float64."""
    rng = np.random.default_rng(11)
    B, D = 4000, 9
    depth = np.minimum(rng.geometric(1.0 - lam_max, B) - 1 + rng.integers(0, 3, B), D)
    depth[:50] = 0
    k = np.arange(D + 1)
    held = k <= depth[:, None]  # levels 0..depth of each draw; 0 past them (as _chain pads)
    rho = np.exp(rng.normal(0.2, 0.8, (B, D + 1))).clip(0.02, 5.0)
    rho[rng.random((B, D + 1)) < 0.1] = 5.0  # at the bound b
    r, Vn = rng.normal(0, 1, (B, D + 1)), rng.normal(0, 3, (B, D + 1))
    V0 = rng.normal(0, 3, B)
    terminal = (k == depth[:, None]) & (rng.random(B) < 0.3)[:, None]  # only the last level
    boot = np.where(terminal, 0.0, GAMMA)
    rho, r, Vn, boot = (np.where(held, a, 0.0) for a in (rho, r, Vn, boot))
    live = k[:-1] < depth[:, None]
    xi = np.where(live, rng.random((B, D)), 1.0)
    d, levels = chain_td(V0, Vn, rho, r, boot, xi, live, GAMMA, lam_max, ups_max)
    lit = [q_hat_literal(V0[s], Vn[s], rho[s], r[s], terminal[s], xi[s, : depth[s]], GAMMA,
                         lam_max, ups_max) for s in range(B)]
    np.testing.assert_allclose(d, [q for q, _ in lit], rtol=1e-10, atol=0)
    assert levels.tolist() == [n for _, n in lit]
    assert (levels > 2).sum() > 200 and (levels == 1).sum() > 500  # deep and shallow draws
    if ups_max < math.inf:  # some recursions stop at a lambda below lambda_max
        lam = lambda_sequence(rho, GAMMA, lam_max, ups_max)
        assert ((lam > 0) & (lam < lam_max) & live).sum() > 100


# ---- q-hat* of (6.14) against q* of (6.9) on a fixed database ---------------------------------


@dataclass
class _Event:
    slot: int
    r: float
    terminal: bool
    V: float  # V(x)
    Vn: float  # V(x')
    rho: float  # (6.8) at the current weights


def _fixed_database(ups_max: float) -> tuple[IRAWCLambda, list[int], list[list[int]]]:
    """Three trials in D: 6 events ending at an unacceptable state; 5 ending by a time-out with
    a step the learner never saw after the third; 4, the last of them the newest event.
    Random weights; ln phi_t set so that rho = phi/phi_t takes chosen values (some above b)."""
    algo = IRAWCLambda(_cfg("irawc_lambda", upsilon_max=ups_max), CartPoleSwingUp(), seed=0)
    rng = np.random.default_rng(5)
    for net in (algo.actor, algo.critic):  # away from 0: V and theta vary over the states
        net.params.copy_(torch.as_tensor(rng.normal(0.0, 0.7, net.n_params), dtype=DTYPE))
    slots, trajectories = [], []
    for trial, (n, gap) in enumerate(((6, None), (5, 3), (4, None))):
        x = rng.uniform(-1, 1, 4)
        traj = []
        for k in range(n):
            if k == gap:  # a step missing: this event does not continue the last one
                x = x + 0.3
                trajectories.append(traj)
                traj = []
            xn = x + rng.normal(0, 0.3, 4)
            u = rng.normal(0, 2, 1)
            stored = x[None].astype(np.float32).astype(np.float64)  # as D will hold it
            theta = algo.actor(torch.as_tensor(algo.plant.features(stored)))
            logp = float(algo.dist.log_prob(torch.as_tensor(u[None]), theta)[0])
            ratio = float(rng.choice([0.4, 0.8, 1.5, 2.5, 3.5, 8.0]))
            terminal = trial == 0 and k == n - 1
            r = -30.0 if terminal else float(rng.normal())
            algo.observe(Transition(x, u, r, xn, logp - math.log(ratio), terminal, trial))
            slots.append(algo._prev[0])
            traj.append(slots[-1])
            x = xn
        trajectories.append(traj)
    return algo, slots, trajectories


def _events(algo: IRAWCLambda, slots: list[int]) -> list[_Event]:
    """What (6.9) needs of each stored event, from D's stored (float32) values."""
    b = algo.db.gather(np.asarray(slots))
    f = algo.plant.features
    X = torch.as_tensor(f(b.x.astype(np.float64)))
    V = algo.critic(X)[:, 0].numpy()
    Vn = algo.critic(torch.as_tensor(f(b.x_next.astype(np.float64))))[:, 0].numpy()
    lp = algo.dist.log_prob(torch.as_tensor(b.u.astype(np.float64)), algo.actor(X))
    rho = rho_and_grad_coef(lp, torch.as_tensor(b.logphi.astype(np.float64)), algo.a.rho_b)[0]
    return [_Event(s, float(b.r[i]), bool(b.terminal[i]), float(V[i]), float(Vn[i]),
                   float(rho[i])) for i, s in enumerate(slots)]


def _batch_q_star(ev: list[_Event], lam: np.ndarray | None, ups_max: float) -> float:
    """q* of (6.9) for ev[0], backwards along the stored trajectory ev[0], ev[1], ... (its last
    event is terminal or has no known successor). lam: the lambdas to use (lambda_{i,k} of 6.2);
    None: (6.9)'s own rule from Upsilon_{i+1}."""
    q, ups = 0.0, 0.0
    for k in reversed(range(len(ev))):
        e = ev[k]
        if e.terminal:
            q, ups = e.r, 0.0
        elif k == len(ev) - 1:  # the successor of x_{i+1} is unknown
            q, ups = e.r + GAMMA * e.Vn, 0.0
        else:
            if lam is not None:
                lk = lam[k]
            elif ups == 0:
                lk = LAM_MAX
            else:
                lk = min(LAM_MAX, (ups_max / e.rho - 1) / (GAMMA * ups))
            ups = e.rho * (1 + lk * GAMMA * ups)
            nxt = ev[k + 1]
            U_next = nxt.V + nxt.rho * (q - nxt.V)  # (6.10)
            q = e.r + GAMMA * (lk * U_next + (1 - lk) * e.Vn)
    return q


@pytest.mark.parametrize("ups_max", [1e9, UPS_MAX])
def test_mean_of_sequential_q_hat_is_the_batch_q_star(ups_max):
    """For every event of D: the mean of 20 000 draws of q-hat* (6.14) is q* (6.9) within five
    standard errors; with Upsilon_max = 1e9 both (6.9) and (6.15) keep every lambda at lambda_max,
    with Upsilon_max = 5 q* uses the lambda_{i,k} (6.15) computes for the drawn i. The number of
    levels of the recursion averages at most 1 / (1 - lambda_max)."""
    algo, _slots, trajectories = _fixed_database(ups_max)
    # successor: the next event of the same trajectory, none at a trajectory's end
    for traj in trajectories:
        assert algo.successor[traj].tolist() == [*traj[1:], -1]
    N, informative = 20_000, 0
    for traj in trajectories:
        ev = _events(algo, traj)
        for k in range(len(traj)):
            tail = ev[k:]
            rho = np.array([e.rho for e in tail])
            lam = lambdas_literal(rho, GAMMA, LAM_MAX, ups_max) if len(tail) > 1 else None
            q_star = _batch_q_star(tail, lam, ups_max)
            if ups_max > 1e6 and lam is not None:
                assert (lam == LAM_MAX).all()
                assert q_star == pytest.approx(_batch_q_star(tail, None, ups_max), abs=1e-12)
            q, levels = algo.estimate(np.full(N, traj[k]))
            se = q.std() / math.sqrt(N)
            assert abs(q.mean() - q_star) <= 5 * se + 1e-9
            assert levels.mean() <= 1 / (1 - LAM_MAX) + 5 * levels.std() / math.sqrt(N)
            assert levels.max() <= len(tail)
            if len(tail) == 1:  # terminal, time-out or newest: one level, nothing random
                e = tail[0]
                expected = e.r if e.terminal else e.r + GAMMA * e.Vn
                assert levels.max() == 1 and np.allclose(q, expected, rtol=0, atol=1e-12)
            one_step = tail[0].r + (0.0 if tail[0].terminal else GAMMA * tail[0].Vn)
            informative += abs(q_star - one_step) > 20 * se  # the chain matters here
    assert informative >= 5


def test_lambda_max_0_is_irawc_bit_for_bit():
    kw = dict(n_inf=100, seed=3, backend="torch")  # both reference paths
    a = run_lockstep(_cfg("irawc", **kw), max_steps=150).algorithm
    b = run_lockstep(_cfg("irawc_lambda", lambda_max=0.0, **kw), max_steps=150).algorithm
    assert isinstance(a, IRAWC) and isinstance(b, IRAWCLambda)
    assert torch.equal(a.actor.params, b.actor.params)
    assert torch.equal(a.critic.params, b.critic.params)


# ---- importance sampling: (3.11) unbiased, (3.13) biased, Proposition 8 ----------------------

SIGMA2 = 4.0  # N(theta, 4), Table 7.4


def _f(y: np.ndarray) -> np.ndarray:
    return np.exp(-0.5 * y**2)  # bounded, as Proposition 8 requires


def _Hf(theta: float) -> float:
    """E_theta f(Y), Y ~ N(theta, sigma^2): the Gaussian integral in closed form."""
    return math.exp(-(theta**2) / (2 * (1 + SIGMA2))) / math.sqrt(1 + SIGMA2)


def _h(dist: NormalDistribution, y: np.ndarray, theta: float, theta0: float, c: float,
       b: float) -> np.ndarray:
    """h-hat (3.26): c + (f(Y) - c) rho(phi(Y; theta), phi(Y; theta0)), rho of (3.12)."""
    Y = torch.as_tensor(y[:, None])
    lp = dist.log_prob(Y, torch.full_like(Y, theta))
    lp0 = dist.log_prob(Y, torch.full_like(Y, theta0))
    rho = rho_and_grad_coef(lp, lp0, b)[0].numpy()
    return c + (_f(y) - c) * rho


def test_importance_sampling_unbiased_with_b_infinite_and_bias_vanishing_with_b_5():
    dist, theta0, c = NormalDistribution(SIGMA2, 1), 0.0, 0.3
    rng = np.random.default_rng(7)
    N = 400_000
    y = theta0 + (rng.standard_normal((N, 1)) @ dist.L.T)[:, 0]  # Y ~ phi(. ; theta0)
    # b = infinity: (3.11), unbiased for every theta (Monte Carlo, five standard errors)
    for theta in (0.5, 1.5, 3.0):
        h = _h(dist, y, theta, theta0, c, math.inf)
        assert abs(h.mean() - _Hf(theta)) <= 5 * h.std() / math.sqrt(N)
    # b = 5: (3.13) is biased; the bias, E_theta0 h - (Hf)(theta) by quadrature, shrinks as
    # theta meets theta0, and |bias| / |theta - theta0|^2 stays bounded (Proposition 8 b).
    grid = np.linspace(-40.0, 40.0, 400_001)
    w = np.exp(dist.log_prob(torch.as_tensor(grid[:, None]), torch.zeros(len(grid), 1)).numpy())
    dy = grid[1] - grid[0]
    deltas = [4.0, 3.0, 2.0, 1.5, 1.0]
    bias = [float((_h(dist, grid, theta0 + d, theta0, c, 5.0) * w).sum() * dy) - _Hf(d)
            for d in deltas]
    assert all(abs(x) > abs(y) for x, y in itertools.pairwise(bias))
    scaled = [abs(x) / d**2 for x, d in zip(bias, deltas, strict=True)]
    assert all(x >= y for x, y in itertools.pairwise(scaled))
    near = float((_h(dist, grid, 0.25, theta0, c, 5.0) * w).sum() * dy) - _Hf(0.25)
    assert abs(near) < 1e-9 and abs(bias[0]) > 0.05
    # ... and Monte Carlo sees the bias where it is large, and agrees with the quadrature
    h = _h(dist, y, theta0 + 3.0, theta0, c, 5.0)
    se = h.std() / math.sqrt(N)
    assert abs(h.mean() - _Hf(3.0)) > 10 * se
    assert abs(h.mean() - (_Hf(3.0) + bias[1])) <= 5 * se


# ---- SIRAWC(lambda): the ring database -------------------------------------------------------


def test_sirawc_lambda_successors_in_the_ring():
    """n2 = 5: after every five, the successor of each held event is the slot of the next step
    of its trial if that step is held, else none; never the oldest from the newest."""
    algo = SIRAWCLambda(_cfg("sirawc_lambda", n2=5, n_inf=10), CartPoleSwingUp(), seed=0)
    rng = np.random.default_rng(3)
    steps: list[tuple[int, bool, bool]] = []  # (trial, terminal, continues the previous step)
    x = rng.uniform(-1, 1, 4)
    for t in range(40):
        trial = t // 7
        start = t % 7 == 0
        gap = t % 11 == 5  # a step the learner never saw
        if start or gap:
            x = rng.uniform(-1, 1, 4)
        terminal = trial % 2 == 1 and t % 7 == 6
        xn = rng.uniform(-1, 1, 4) if terminal else x + rng.normal(0, 0.1, 4)
        algo.update(algo.observe(Transition(x, rng.normal(0, 2, 1), 0.1, xn, -1.6, terminal,
                                            trial)))
        prev_terminal = bool(steps) and steps[-1][1]
        steps.append((trial, terminal, t > 0 and not start and not gap and not prev_terminal))
        x = xn
        assert len(algo.db) == min(t + 1, 5) and algo.db.capacity <= 5
        for s in range(max(0, t - 4), t + 1):  # the held steps, in slots s % 5
            nxt = s + 1
            expect = nxt % 5 if nxt <= t and steps[nxt][2] else -1
            assert algo.successor[s % 5] == expect, (t, s)
    # the newest event's recursion has one level: the end of the stored data
    _q, levels = algo.estimate(np.full(1000, 39 % 5))
    assert (levels == 1).all()


# ---- config, profiles, short runs ------------------------------------------------------------


def test_config_fields_and_profiles_carry_table_7_4():
    a = algorithm_config("irawc_lambda")
    assert (a.lambda_max, a.upsilon_max) == (0.5, 5.0)
    for bad in ({"lambda_max": 1.0}, {"lambda_max": -0.1}, {"upsilon_max": 0.0}):
        with pytest.raises(ValidationError):
            algorithm_config("irawc_lambda", **bad)
    il = build_config("cartpole-irawc-lambda")
    ia = il.algorithm
    assert (ia.name, ia.beta_actor, ia.beta_critic, ia.n_inf, ia.n1, ia.lambda_max,
            ia.upsilon_max, ia.minibatch) == ("irawc_lambda", 1e-3, 1e-3, 1000, 0.25, 0.5, 5.0, 1)
    assert (il.stop.trials, il.stop.average) == (150, 0.75)
    sl = build_config("cartpole-sirawc-lambda")
    sa = sl.algorithm
    assert (sa.name, sa.beta_actor, sa.beta_critic, sa.n_inf, sa.n1, sa.n2, sa.lambda_max,
            sa.upsilon_max) == ("sirawc_lambda", 1e-3, 1e-3, 10, 0.25, 2000, 0.5, 5.0)
    assert (sl.stop.trials, sl.stop.average) == (1000, None)


@pytest.mark.parametrize(
    ("profile", "overrides"),
    [("cartpole-irawc-lambda", {"algorithm.n_inf": 200}),
     ("cartpole-sirawc-lambda", {"algorithm.n2": 100})],
)
def test_short_lockstep_runs_complete_with_finite_weights(profile, overrides):
    cfg = build_config(profile, {"seed": 4, **overrides})
    res = run_lockstep(cfg, max_steps=300)
    assert res.steps == 300 and len(res.trials) >= 1
    algo = res.algorithm
    for p in (algo.actor.params, algo.critic.params):
        assert torch.isfinite(p).all()
    assert float(algo.critic.params.abs().sum()) > 0  # it learned something
    if cfg.algorithm.name == "sirawc_lambda":
        assert len(algo.db) == 100 and algo.db.capacity == 100
        assert algo.total_updates > 250 * 10 - 100
    # lockstep determinism: the recursion draws from the algorithm's own Generator
    again = run_lockstep(cfg, max_steps=300).algorithm
    assert torch.equal(again.actor.params, algo.actor.params)
    assert torch.equal(again.critic.params, algo.critic.params)
