"""phi and the MLPs against finite differences; rho, G, intensity, reshuffling, database."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from irl.core.algorithms.estimators import bound_G, rho_and_grad_coef
from irl.core.algorithms.irawc import IRAWC, Reshuffler
from irl.core.approximators import ArctanMLP
from irl.core.config import RunConfig, algorithm_config
from irl.core.database import TransitionDatabase
from irl.core.distributions import NormalDistribution
from irl.core.plants import CartPoleSwingUp

T = torch.float64


def test_normal_log_density_matches_formula_and_gradient_matches_fd():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(3, 3))
    C = A @ A.T + 0.5 * np.eye(3)
    dist = NormalDistribution(C.tolist(), 3)
    theta = torch.tensor(rng.normal(size=(1, 3)), dtype=T)
    u = torch.tensor(rng.normal(size=(1, 3)), dtype=T)
    d = (u - theta).numpy()[0]
    expected = -0.5 * d @ np.linalg.solve(C, d) - 0.5 * np.log((2 * np.pi) ** 3 * np.linalg.det(C))
    assert float(dist.log_prob(u, theta)[0]) == pytest.approx(expected, rel=1e-12)
    g = dist.grad_log_prob(u, theta)[0].numpy()
    eps = 1e-6
    for j in range(3):
        e = torch.zeros(1, 3, dtype=T)
        e[0, j] = eps
        fd = (dist.log_prob(u, theta + e) - dist.log_prob(u, theta - e))[0] / (2 * eps)
        assert g[j] == pytest.approx(float(fd), rel=1e-6, abs=1e-9)


def test_normal_sampling_moments():
    dist = NormalDistribution(4.0, 1)
    rng = np.random.default_rng(1)
    u = np.array([dist.sample(np.array([3.0]), rng)[0] for _ in range(20000)])
    assert abs(u.mean() - 3.0) < 0.05 and abs(u.var() - 4.0) < 0.15


def test_normal_rejects_bad_covariance():
    with pytest.raises(ValueError):
        NormalDistribution([[1.0, 2.0], [2.0, 1.0]], 2)
    with pytest.raises(ValueError):
        NormalDistribution([1.0, 1.0, 1.0], 2)


def test_mlp_init_as_section_7_1():
    net = ArctanMLP(5, 2000, 3, np.random.default_rng(0))
    w = torch.cat([net.W1.flatten(), net.b1])
    assert abs(float(w.var()) - 1 / 5) < 0.01  # N(0, 1/d), spec-deviations 13
    assert float(net.W2.abs().sum()) == 0 and float(net.b2.abs().sum()) == 0


def test_mlp_vjp_matches_autograd_and_finite_differences():
    rng = np.random.default_rng(2)
    net = ArctanMLP(5, 7, 2, rng)
    net.params.copy_(torch.tensor(rng.normal(size=net.n_params), dtype=T))
    X = torch.tensor(rng.normal(size=(4, 5)), dtype=T)
    G = torch.tensor(rng.normal(size=(4, 2)), dtype=T)
    _, cache = net.forward(X)
    ours = net.vjp(cache, G).clone()

    p = net.params.clone().requires_grad_(True)
    W1, b1, W2, b2 = net._views(p)
    Y = torch.atan(X @ W1.T + b1) @ W2.T + b2
    (auto,) = torch.autograd.grad((Y * G).sum(), p)
    torch.testing.assert_close(ours, auto, rtol=1e-12, atol=1e-12)

    eps = 1e-6
    base = net.params.clone()
    for k in rng.choice(net.n_params, size=12, replace=False):
        net.params.copy_(base)
        net.params[k] += eps
        up = float((net(X) * G).sum())
        net.params[k] -= 2 * eps
        down = float((net(X) * G).sum())
        assert float(ours[k]) == pytest.approx((up - down) / (2 * eps), rel=1e-5, abs=1e-8)
    net.params.copy_(base)


def test_rho_clips_at_b_and_its_gradient_vanishes_there():
    logp_old = torch.zeros(3, dtype=T)
    logp_now = torch.log(torch.tensor([0.5, 4.9, 7.0], dtype=T))
    rho, coef = rho_and_grad_coef(logp_now, logp_old, b=5.0)
    torch.testing.assert_close(rho, torch.tensor([0.5, 4.9, 5.0], dtype=T))
    torch.testing.assert_close(coef, torch.tensor([0.5, 4.9, 0.0], dtype=T))


def test_rho_gradient_matches_finite_differences():
    dist = NormalDistribution(4.0, 1)
    u = torch.tensor([[1.3]], dtype=T)
    logp_old = torch.tensor([-2.0], dtype=T)
    theta = torch.tensor([[0.4]], dtype=T)

    def rho(th):
        return float(rho_and_grad_coef(dist.log_prob(u, th), logp_old, 5.0)[0][0])

    _, coef = rho_and_grad_coef(dist.log_prob(u, theta), logp_old, 5.0)
    grad = float(coef[0] * dist.grad_log_prob(u, theta)[0, 0])
    eps = 1e-6
    assert grad == pytest.approx((rho(theta + eps) - rho(theta - eps)) / (2 * eps), rel=1e-6)


def test_G_is_7_1():
    g = torch.tensor([[1.0], [-1.0], [0.1], [-1.0], [1.0], [-0.1]], dtype=T)
    th = torch.tensor([[0.0], [0.0], [-11.0], [-11.0], [11.0], [11.0]], dtype=T)
    out = bound_G(g, th, -10.0, 10.0, 0.2)[:, 0].tolist()
    assert out == [1.0, -1.0, 0.2, 0.2, -0.2, -0.2]


def test_G_keeps_theta_in_its_box_under_adversarial_gradients():
    """Steps that always push outward: theta, once outside, is pushed back by >= c."""
    theta = torch.tensor([[0.0]], dtype=T)
    beta, worst = 0.5, 0.0
    for k in range(2000):
        push = torch.tensor([[50.0 if k % 400 < 300 else -50.0]], dtype=T)
        theta = theta + beta * bound_G(push, theta, -10.0, 10.0, 0.2)
        worst = max(worst, abs(float(theta)))
    assert worst <= 10.0 + beta * 50.0  # one step past the bound at most, then back


def test_intensity_schedule_is_min_n1_D_n_inf_with_carry():
    cfg = RunConfig(algorithm=algorithm_config(n1=0.25, n_inf=1000))
    algo = IRAWC(cfg, CartPoleSwingUp(), seed=0)
    from irl.core.algorithms import Transition

    owed = []
    for _i in range(6000):
        tr = Transition(np.zeros(4), np.zeros(1), 0.0, np.zeros(4), 0.0, False, 0)
        owed.append(algo.observe(tr))
    assert owed[:4] == [0, 0, 1, 1]  # 0.25, 0.75, 1.5, 2.5 owed in total by #D = 1..4
    assert all(o == 1000 for o in owed[4000:])
    assert sum(owed[:4000]) == pytest.approx(0.25 * 4000 * 4001 / 2, abs=1)


def test_reshuffler_concatenates_permutations():
    sh = Reshuffler(np.random.default_rng(0))
    a = sh.take(10, 10)
    assert sorted(a.tolist()) == list(range(10))
    b = sh.take(25, 25)  # a new permutation of the grown database, then part of another
    assert sorted(b[:25].tolist()) == list(range(25))


def test_database_grows_contiguously_and_stays_under_64_bytes():
    db = TransitionDatabase(4, 1, capacity=2)
    for i in range(1000):
        db.append(np.full(4, i), [i], float(i), np.full(4, i + 1), -float(i), i % 7 == 0, i // 10)
    assert len(db) == 1000 and db.capacity >= 1000
    b = db.gather(np.array([0, 7, 999]))
    assert b.x[:, 0].tolist() == [0, 7, 999] and b.x_next[:, 0].tolist() == [1, 8, 1000]
    assert b.terminal.tolist() == [True, True, False] and b.trial.tolist() == [0, 0, 99]
    assert b.logphi.tolist() == [0.0, -7.0, -999.0]
    assert db.bytes_per_transition == 49 <= 64
    assert db.view().r.flags["C_CONTIGUOUS"]
