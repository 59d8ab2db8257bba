"""The randomized Adaptive Critic Designs of 7.2.4: AD-HDP (Table 7.5), OLM-HDP (Table 7.6).

Each update is checked against the table's step written out with autograd, one transition at a
time; ArctanMLP.input_vjp against autograd and finite differences.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from irl.core.algorithms import ADHDP, OLMHDP, Transition, make_algorithm
from irl.core.approximators import ArctanMLP
from irl.core.config import DistributionConfig, RunConfig, algorithm_config
from irl.core.plants import CartPoleSwingUp
from irl.core.runner import run_lockstep
from irl.tools.profiles import build_config

T = torch.float64


def _mlp(net: ArctanMLP, p: torch.Tensor, X: torch.Tensor) -> torch.Tensor:
    """The network of section 7.1 written out, for weights p that autograd can follow."""
    W1, b1, W2, b2 = net._views(p)
    return torch.atan(X @ W1.T + b1) @ W2.T + b2


def _G(g: torch.Tensor, th: torch.Tensor, low=-10.0, high=10.0, c=0.2) -> torch.Tensor:
    """(7.1) with 7.2.2's box and c, coordinate by coordinate."""
    out = torch.where(th < low, torch.clamp(g, min=c), g)
    return torch.where(th > high, torch.clamp(g, max=-c), out)


def _grad(y: torch.Tensor, p: torch.Tensor) -> torch.Tensor:
    return torch.autograd.grad(y.sum(), p)[0]


# ---- ArctanMLP.input_vjp --------------------------------------------------------------------


def test_input_vjp_matches_autograd_and_finite_differences():
    rng = np.random.default_rng(0)
    net = ArctanMLP(6, 9, 3, rng)
    net.params.copy_(torch.tensor(rng.normal(size=net.n_params), dtype=T))
    X = torch.tensor(rng.normal(size=(4, 6)), dtype=T)
    G = torch.tensor(rng.normal(size=(4, 3)), dtype=T)
    _, cache = net.forward(X)
    before = net.vjp(cache, G).clone()
    ours = net.input_vjp(cache, G)
    assert ours.shape == (4, 6)
    torch.testing.assert_close(net._grad, before, rtol=0, atol=0)  # vjp's buffer untouched

    Xg = X.clone().requires_grad_(True)
    (auto,) = torch.autograd.grad((net(Xg) * G).sum(), Xg)
    torch.testing.assert_close(ours, auto, rtol=1e-12, atol=1e-12)

    eps = 1e-6
    for i, j in [(0, 0), (1, 5), (3, 2), (2, 4)]:
        E = torch.zeros_like(X)
        E[i, j] = eps
        fd = float(((net(X + E) - net(X - E)) * G).sum()) / (2 * eps)
        assert float(ours[i, j]) == pytest.approx(fd, rel=1e-6, abs=1e-9)


# ---- the tables' steps against autograd -----------------------------------------------------


def _algo(cls, name: str, **kw):
    cfg = RunConfig(algorithm=algorithm_config(name=name, **kw))
    algo = cls(cfg, CartPoleSwingUp(), seed=0)
    rng = np.random.default_rng(4)
    for net in _nets(algo):  # output layers away from 0: every gradient non-zero
        net.params.copy_(torch.as_tensor(rng.normal(0.0, 0.5, net.n_params), dtype=T))
    return algo


def _nets(algo) -> list[ArctanMLP]:
    return [getattr(algo, k) for k in ("actor", "critic", "model_r", "model_s") if hasattr(algo, k)]


def _transitions(rng: np.random.Generator) -> list[Transition]:
    """Random five-tuples: bootstrapped, terminal, and a time-out-like one (not terminal)."""
    def x():
        return np.array([rng.uniform(-2, 2), rng.normal(), rng.uniform(0, 6.3), rng.normal(0, 2)])

    return [
        Transition(x(), rng.normal(0, 3, 1), float(rng.normal()), x(), -1.6, terminal, 0)
        for terminal in (False, True, False)
    ]


def _tensors(algo, tr: Transition):
    f = algo.plant.features(np.stack([tr.x, tr.x_next]))
    X = torch.as_tensor(f, dtype=T)
    return X[:1], X[1:], torch.as_tensor(tr.u[None], dtype=T)


def _adhdp_expected(algo: ADHDP, tr: Transition):
    """Table 7.5 steps 3-4 at the current weights: the new w_A, w_Q and |q_t - Q(x_t, u_t)|."""
    a, s = algo.a, algo.a.action_scale
    X, Xn, u = _tensors(algo, tr)
    wA = algo.actor.params.clone().requires_grad_(True)
    wQ = algo.critic.params.clone()
    # Step 3: w_A += beta^A dA/dw_A G(dQ(x_t, A)/dA, A)
    A = _mlp(algo.actor, wA, X)
    Ad = A.detach().requires_grad_(True)
    dQ_dA = _grad(_mlp(algo.critic, wQ, torch.cat([X, Ad / s], 1)), Ad)
    wA_new = wA.detach() + a.beta_actor * _grad(A * _G(dQ_dA, A.detach()), wA)
    # Step 4: q_t = r + gamma Q(x_{t+1}, A(x_{t+1})) with the new w_A; r alone if terminal
    An = _mlp(algo.actor, wA_new, Xn)
    q = tr.r + (0.0 if tr.terminal else
                a.gamma * float(_mlp(algo.critic, wQ, torch.cat([Xn, An / s], 1))))
    wQg = wQ.clone().requires_grad_(True)
    Qt = _mlp(algo.critic, wQg, torch.cat([X, u / s], 1))
    wQ_new = wQ + a.beta_critic * (q - float(Qt.detach())) * _grad(Qt, wQg)
    return wA_new, wQ_new, abs(q - float(Qt.detach())), dQ_dA


def _check_step(algo, tr: Transition, expected) -> None:
    *weights, abs_td, _ = expected
    assert algo.observe(tr) == 1 and algo.update(1) == 1
    assert algo.update(1) == 0  # one update per control step
    for net, w in zip(_nets(algo), weights, strict=True):
        torch.testing.assert_close(net.params, w, rtol=1e-10, atol=1e-13)
    assert algo.step_stats.sum_abs_td == pytest.approx(abs_td, rel=1e-10)


def test_adhdp_step_is_table_7_5():
    algo = _algo(ADHDP, "adhdp", beta_actor=0.05, beta_critic=0.05)
    for tr in _transitions(np.random.default_rng(1)):
        _check_step(algo, tr, _adhdp_expected(algo, tr))
    # A(x) above the box: G replaces the direction by min(g, -c) (7.1), so it differs from g.
    algo.actor.b2 += 15.0
    tr = _transitions(np.random.default_rng(2))[0]
    exp = _adhdp_expected(algo, tr)
    assert float(exp[-1][0, 0]) > -0.2  # the bound is active on this direction
    _check_step(algo, tr, exp)
    assert algo.step_stats.clipped == 1


def _olm_q(algo: OLMHDP, wR, wS, wV, X, act, terminal: bool) -> torch.Tensor:
    """Q(x, u) = R~(x, u) + gamma V(S~(x, u)) of Table 7.6 step 4; R~ alone if terminal."""
    Z = torch.cat([X, act / algo.a.action_scale], 1)
    R = _mlp(algo.model_r, wR, Z)
    if terminal:
        return R
    return R + algo.a.gamma * _mlp(algo.critic, wV, _mlp(algo.model_s, wS, Z))


def _olmhdp_expected(algo: OLMHDP, tr: Transition):
    """Table 7.6 steps 3-5 at the current weights: new w_A, w_V, w_R, w_S and |Q - V|."""
    a = algo.a
    X, Xn, u = _tensors(algo, tr)
    Z = torch.cat([X, u / a.action_scale], 1)
    wA, wV, wR, wS = (n.params.clone().requires_grad_(True) for n in _nets(algo))
    # Step 3: R~ towards r_{t+1}, S~ towards the next features, at (x_t, u_t)
    Rt, St = _mlp(algo.model_r, wR, Z), _mlp(algo.model_s, wS, Z)
    wR_new = (wR + a.beta_r * (tr.r - float(Rt.detach())) * _grad(Rt, wR)).detach()
    wS_new = (wS + a.beta_s * _grad(St * (Xn - St.detach()), wS)).detach()
    # Step 4: w_A += beta^A dA/dw_A G(dQ(x_t, A)/dA, A), Q through the new model
    A = _mlp(algo.actor, wA, X)
    Ad = A.detach().requires_grad_(True)
    dQ_dA = _grad(_olm_q(algo, wR_new, wS_new, wV.detach(), X, Ad, tr.terminal), Ad)
    wA_new = (wA + a.beta_actor * _grad(A * _G(dQ_dA, A.detach()), wA)).detach()
    # Step 5: V(x_t) towards Q(x_t, A(x_t)), new actor and model
    q = float(_olm_q(algo, wR_new, wS_new, wV.detach(), X, _mlp(algo.actor, wA_new, X),
                     tr.terminal))
    Vt = _mlp(algo.critic, wV, X)
    wV_new = (wV + a.beta_critic * (q - float(Vt.detach())) * _grad(Vt, wV)).detach()
    return wA_new, wV_new, wR_new, wS_new, abs(q - float(Vt.detach())), dQ_dA


def test_olmhdp_step_is_table_7_6():
    algo = _algo(OLMHDP, "olmhdp", beta_actor=0.05, beta_critic=0.05, beta_r=0.05, beta_s=0.05)
    for tr in _transitions(np.random.default_rng(1)):
        _check_step(algo, tr, _olmhdp_expected(algo, tr))
    algo.actor.b2 -= 15.0  # A(x) below the box: G gives max(g, c)
    tr = _transitions(np.random.default_rng(2))[0]
    exp = _olmhdp_expected(algo, tr)
    assert float(exp[-1][0, 0]) < 0.2
    _check_step(algo, tr, exp)
    assert algo.step_stats.clipped == 1


def test_terminal_transitions_do_not_bootstrap():
    """An unacceptable x_{t+1}: AD-HDP's q_t is r_{t+1}; OLM-HDP's Q has no V(S~) term."""
    tr = _transitions(np.random.default_rng(3))[1]
    assert tr.terminal
    ad = _algo(ADHDP, "adhdp")
    X, _, u = _tensors(ad, tr)
    Q0 = float(ad.critic(torch.cat([X, u / ad.a.action_scale], 1)))
    ad.observe(tr)
    ad.update(1)
    assert ad.step_stats.sum_abs_td == pytest.approx(abs(tr.r - Q0), rel=1e-12)
    a, b = _algo(OLMHDP, "olmhdp"), _algo(OLMHDP, "olmhdp")
    b.critic.params.mul_(3.0)  # another V: must not reach the actor's step
    for algo in (a, b):
        algo.observe(tr)
        algo.update(1)
    for n in ("actor", "model_r", "model_s"):
        torch.testing.assert_close(getattr(a, n).params, getattr(b, n).params, rtol=0, atol=0)


# ---- G keeps A(x) bounded -------------------------------------------------------------------


def _push_up(net: ArctanMLP, u_col: int) -> None:
    """Weights whose output rises steeply with the input u: dQ/du > 0 everywhere."""
    net.W1[:, u_col] = 3.0
    net.W2.fill_(1.0)


@pytest.mark.parametrize(
    "cls,name,net", [(ADHDP, "adhdp", "critic"), (OLMHDP, "olmhdp", "model_r")]
)
def test_G_keeps_the_actors_output_bounded(cls, name, net):
    """A critic (AD-HDP) or reward model (OLM-HDP) that always asks for more u, kept fixed by
    tiny steps: with G, A(x) settles just above the box's top 10; without G it runs away."""
    tiny = dict(beta_critic=1e-12, **(dict(beta_r=1e-12, beta_s=1e-12) if name == "olmhdp" else {}))
    rng = np.random.default_rng(5)
    trs = [tr for _ in range(100) for tr in _transitions(rng)]
    probe = torch.as_tensor(CartPoleSwingUp().features(np.stack([t.x for t in trs[:100]])))
    peaks, final = [], []
    for high in (10.0, 1e9):
        cfg = RunConfig(algorithm=algorithm_config(
            name=name, beta_actor=0.01, theta_low=-high, theta_high=high, **tiny))
        algo = cls(cfg, CartPoleSwingUp(), seed=0)
        _push_up(getattr(algo, net), algo.plant.feature_dim)
        peak = 0.0
        for k, tr in enumerate(trs):
            algo.observe(tr)
            algo.update(1)
            if k % 20 == 19:
                peak = max(peak, float(algo.actor(probe).max()))
        peaks.append(peak)
        final.append(float(algo.actor(probe).max()))
    assert peaks[0] < 13.0 and final[0] < 11.5  # at most a step or so past 10, then back
    assert final[1] > 20.0


# ---- short runs and profiles ----------------------------------------------------------------


@pytest.mark.parametrize("profile", ["cartpole-adhdp", "cartpole-olmhdp"])
def test_short_lockstep_run_completes_with_finite_weights(profile):
    cfg = build_config(profile)
    init = make_algorithm(cfg, CartPoleSwingUp(), 0)
    res = run_lockstep(cfg, max_steps=300)
    algo = res.algorithm
    assert res.steps == 300 and algo.total_updates == 300 and algo.n_observed == 300
    for net, net0 in zip(_nets(algo), _nets(init), strict=True):
        assert torch.isfinite(net.params).all()
        assert not torch.equal(net.params, net0.params)  # every network learned something
    assert np.isfinite(res.max_abs_theta)


def test_profiles_load_with_table_7_8_values():
    ad = build_config("cartpole-adhdp")
    a = ad.algorithm
    assert (a.name, a.hidden_actor, a.hidden_critic, a.beta_actor, a.beta_critic) == (
        "adhdp", 20, 60, 1e-3, 0.01)
    olm = build_config("cartpole-olmhdp")
    o = olm.algorithm
    assert (o.name, o.hidden_actor, o.hidden_critic, o.hidden_r, o.hidden_s) == (
        "olmhdp", 20, 40, 40, 40)
    assert (o.beta_actor, o.beta_critic, o.beta_r, o.beta_s) == (3e-3, 0.01, 0.01, 0.01)
    for cfg in (ad, olm):
        assert (cfg.distribution.kind, cfg.distribution.variance) == ("normal", 4.0)  # sigma^2
        assert (cfg.algorithm.gamma, cfg.algorithm.theta_low, cfg.algorithm.theta_high,
                cfg.algorithm.g_c) == (0.95, -10.0, 10.0, 0.2)
        assert (cfg.stop.trials, cfg.stop.average) == (3000, None)
    algo = make_algorithm(ad, CartPoleSwingUp(), 0)
    assert algo.critic.n_in == 6 and algo.critic.n_hidden == 60  # Q(x, u)


def test_acds_need_a_normal_phi():
    cfg = RunConfig(
        algorithm=algorithm_config(name="adhdp"),
        distribution=DistributionConfig(kind="lognormal", sigma=0.5),
    )
    with pytest.raises(ValueError, match="normal"):
        make_algorithm(cfg, CartPoleSwingUp(), 0)
