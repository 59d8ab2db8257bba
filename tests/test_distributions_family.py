"""The phi family of section 3.3: gradients, normalisation, sampling, parameters, config."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from irl.core.config import DistributionConfig, RunConfig
from irl.core.distributions import (
    FiniteDistribution,
    LogNormalDistribution,
    NormalDistribution,
    OrderedDistribution,
    make_distribution,
)
from irl.core.plants import CartPoleSwingUp
from irl.core.policy import make_actor, make_policy

T = torch.float64
Z = 5.0  # Monte Carlo tolerance in standard errors; the rng is seeded, so no flakes either way
N_MC = 40_000

DISTS = {
    "normal": lambda: NormalDistribution([0.5, 2.0], 2),
    "lognormal-1": lambda: LogNormalDistribution(0.05, 1),
    "lognormal-2": lambda: LogNormalDistribution([0.3, 0.7], 2),
    "finite-scalar": lambda: FiniteDistribution([-10.0, 0.0, 10.0], 2.0, 1),
    "finite-vector": lambda: FiniteDistribution([[0, 0], [1, 0], [0, 1], [1, 1]], 1.5, 2),
    "ordered-1": lambda: OrderedDistribution(1.0, -3, 4, 1),
    "ordered-2": lambda: OrderedDistribution(0.7, 0, 5, 2),
}


def random_theta(dist, rng: np.random.Generator, B: int) -> np.ndarray:
    """theta well inside Theta (more than the finite-difference step from its bounds)."""
    if isinstance(dist, FiniteDistribution | OrderedDistribution):
        lo, hi = dist.low, dist.high
        return rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo), size=(B, dist.dim))
    return rng.normal(size=(B, dist.dim))


def fd_grad(dist, u: torch.Tensor, theta: torch.Tensor, eps: float = 1e-6) -> torch.Tensor:
    cols = []
    for j in range(theta.shape[1]):
        e = torch.zeros_like(theta)
        e[:, j] = eps
        cols.append((dist.log_prob(u, theta + e) - dist.log_prob(u, theta - e)) / (2 * eps))
    return torch.stack(cols, 1)


def draw(dist, theta: np.ndarray, rng: np.random.Generator) -> torch.Tensor:
    return torch.tensor(np.stack([dist.sample(t, rng) for t in theta]), dtype=T)


@pytest.mark.parametrize("name", DISTS)
def test_shapes_and_grad_matches_central_differences(name):
    dist = DISTS[name]()
    rng = np.random.default_rng(10)
    theta = random_theta(dist, rng, 16)
    u = draw(dist, theta, rng)
    th = torch.tensor(theta, dtype=T)
    assert u.shape[0] == 16 and u.ndim == 2
    lp, g = dist.log_prob(u, th), dist.grad_log_prob(u, th)
    assert lp.shape == (16,) and lp.dtype == T and torch.isfinite(lp).all()
    assert g.shape == (16, dist.dim) and g.dtype == T
    torch.testing.assert_close(g, fd_grad(dist, u, th), rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("name", ["finite-scalar", "finite-vector", "ordered-1", "ordered-2"])
def test_theta_outside_theta_is_clipped_and_its_gradient_vanishes(name):
    dist = DISTS[name]()
    rng = np.random.default_rng(11)
    theta = random_theta(dist, rng, 8)
    theta[:, 0] = np.where(rng.random(8) < 0.5, dist.low - 3.0, dist.high + 3.0)
    th = torch.tensor(theta, dtype=T)
    u = draw(dist, theta, rng)
    g = dist.grad_log_prob(u, th)
    assert torch.all(g[:, 0] == 0)
    torch.testing.assert_close(g, fd_grad(dist, u, th), rtol=1e-6, atol=1e-8)
    clipped = torch.tensor(np.clip(theta, dist.low, dist.high), dtype=T)
    torch.testing.assert_close(dist.log_prob(u, th), dist.log_prob(u, clipped))


def test_finite_minimal_exploration_bound():
    """theta_i in (-M, M): every control keeps probability >= 1 / (1 + (n - 1) exp(2M))."""
    dist = FiniteDistribution([-1.0, 0.0, 1.0, 2.0], 1.0, 1)
    floor = 1 / (1 + 3 * np.exp(2.0))
    worst = torch.tensor([[1e6, 1e6, 1e6, -1e6]], dtype=T)
    p = dist.log_prob(torch.tensor([[2.0]], dtype=T), worst).exp()
    assert float(p[0]) == pytest.approx(floor, rel=1e-12)
    assert dist.probs(np.array([1e6, 1e6, 1e6, -1e6]))[3] == pytest.approx(floor, rel=1e-12)


def test_log_density_values_match_the_thesis_formulas():
    sigma, theta, u = 0.05, 0.3, 1.4
    ln = LogNormalDistribution(sigma, 1)
    expected = -np.log(sigma * u * np.sqrt(2 * np.pi)) - (np.log(u) - theta) ** 2 / (2 * sigma**2)
    got = ln.log_prob(torch.tensor([[u]], dtype=T), torch.tensor([[theta]], dtype=T))
    assert float(got[0]) == pytest.approx(expected, rel=1e-12)
    od = OrderedDistribution(1.5, 2, 6, 1)
    js = np.arange(2, 7)
    w = np.exp(-((js - 3.3) ** 2) / 1.5**2)
    got = od.log_prob(torch.tensor([[5.0]], dtype=T), torch.tensor([[3.3]], dtype=T))
    assert float(got[0]) == pytest.approx(np.log(w[3] / w.sum()), rel=1e-12)
    fd = FiniteDistribution([0.0, 1.0, 2.0], 5.0, 1)
    th = np.array([0.2, -1.0, 0.7])
    got = fd.log_prob(torch.tensor([[1.0]], dtype=T), torch.tensor(th[None], dtype=T))
    assert float(got[0]) == pytest.approx(th[1] - np.log(np.exp(th).sum()), rel=1e-12)


def test_lognormal_density_integrates_to_one():
    rng = np.random.default_rng(12)
    for sigma in (0.05, 0.5, 1.2):
        dist = LogNormalDistribution(sigma, 1)
        theta = rng.normal()
        u = np.geomspace(np.exp(theta - 12 * sigma), np.exp(theta + 12 * sigma), 100_001)
        p = dist.log_prob(torch.tensor(u[:, None]), torch.full((len(u), 1), theta, dtype=T)).exp()
        assert np.trapezoid(p.numpy(), u) == pytest.approx(1.0, abs=1e-6)
    dist = LogNormalDistribution([0.3, 0.7], 2)
    theta = np.array([0.2, -0.4])
    axes = [
        np.geomspace(np.exp(t - 10 * s), np.exp(t + 10 * s), 1201)
        for t, s in zip(theta, dist.sigma, strict=True)
    ]
    U = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 2)
    p = dist.log_prob(torch.tensor(U), torch.tensor(theta).expand(len(U), 2)).exp()
    total = np.trapezoid(np.trapezoid(p.numpy().reshape(1201, 1201), axes[1], axis=1), axes[0])
    assert total == pytest.approx(1.0, abs=1e-4)


def test_normal_density_integrates_to_one():
    dist = NormalDistribution(2.0, 1)
    u = np.linspace(-30, 30, 200_001)
    p = dist.log_prob(torch.tensor(u[:, None]), torch.full((len(u), 1), 0.7, dtype=T)).exp()
    assert np.trapezoid(p.numpy(), u) == pytest.approx(1.0, abs=1e-9)


def support(dist) -> torch.Tensor:
    """Every action of a discrete phi, one per row."""
    if isinstance(dist, FiniteDistribution):
        return torch.tensor(dist.controls, dtype=T)
    return torch.tensor(list(itertools.product(dist.values, repeat=dist.dim)), dtype=T)


@pytest.mark.parametrize("name", ["finite-scalar", "finite-vector", "ordered-1", "ordered-2"])
def test_discrete_probabilities_sum_to_one(name):
    dist = DISTS[name]()
    rng = np.random.default_rng(13)
    U = support(dist)
    for theta in [*random_theta(dist, rng, 4), np.full(dist.dim, dist.high + 5.0)]:
        th = torch.tensor(theta, dtype=T).expand(len(U), dist.dim)
        assert float(dist.log_prob(U, th).exp().sum()) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("name", ["finite-scalar", "finite-vector", "ordered-1", "ordered-2"])
def test_discrete_frequencies_match_probabilities(name):
    dist = DISTS[name]()
    rng = np.random.default_rng(14)
    theta = random_theta(dist, rng, 1)[0]
    U = support(dist)
    p = dist.log_prob(U, torch.tensor(theta, dtype=T).expand(len(U), dist.dim)).exp().numpy()
    draws = np.stack([dist.sample(theta, rng) for _ in range(N_MC)])
    assert all(np.any(np.all(d == U.numpy(), axis=1)) for d in draws[:100])
    freq = np.array([np.all(draws == row, axis=1).mean() for row in U.numpy()])
    se = np.sqrt(p * (1 - p) / N_MC)
    assert np.all(np.abs(freq - p) <= Z * se + 1e-12), (freq, p)


@pytest.mark.parametrize("name", ["normal", "lognormal-1", "lognormal-2"])
def test_continuous_sample_moments_match_density(name):
    dist = DISTS[name]()
    rng = np.random.default_rng(15)
    theta = random_theta(dist, rng, 1)[0]
    u = np.stack([dist.sample(theta, rng) for _ in range(N_MC)])
    if isinstance(dist, LogNormalDistribution):
        assert np.all(u > 0)
        y, sd = np.log(u), dist.sigma
        mean_u = np.exp(theta + sd**2 / 2)  # E u of the density, checked against the sample
        sd_u = np.sqrt((np.exp(sd**2) - 1) * np.exp(2 * theta + sd**2))
        assert np.all(np.abs(u.mean(0) - mean_u) <= Z * sd_u / np.sqrt(N_MC))
    else:
        y, sd = u, np.sqrt(np.diag(dist.C))
    assert np.all(np.abs(y.mean(0) - theta) <= Z * sd / np.sqrt(N_MC))
    # the variance of ln u (of u): its sample estimate has standard error sd^2 sqrt(2 / (N - 1))
    assert np.all(np.abs(y.var(0, ddof=1) - sd**2) <= Z * sd**2 * np.sqrt(2 / (N_MC - 1)))


@pytest.mark.parametrize(
    "build",
    [
        lambda: LogNormalDistribution(0.0, 1),
        lambda: LogNormalDistribution(-0.1, 1),
        lambda: LogNormalDistribution([0.1, 0.2, 0.3], 2),
        lambda: LogNormalDistribution(float("nan"), 1),
        lambda: FiniteDistribution([1.0], 1.0, 1),
        lambda: FiniteDistribution([1.0, 1.0, 2.0], 1.0, 1),
        lambda: FiniteDistribution([1.0, 2.0], 0.0, 1),
        lambda: FiniteDistribution([1.0, 2.0], float("inf"), 1),
        lambda: FiniteDistribution([[1.0, 2.0], [3.0, 4.0]], 1.0, 1),
        lambda: FiniteDistribution([1.0, 2.0], 1.0, 2),
        lambda: OrderedDistribution(0.0, 0, 3, 1),
        lambda: OrderedDistribution(1.0, 3, 3, 1),
        lambda: OrderedDistribution(1.0, 4, 1, 1),
        lambda: OrderedDistribution(1.0, 0.5, 3, 1),
        lambda: make_distribution("poisson", 1),
    ],
)
def test_bad_parameters_raise(build):
    with pytest.raises(ValueError):
        build()


@pytest.mark.parametrize(
    "fields",
    [
        {"kind": "lognormal"},
        {"kind": "lognormal", "sigma": -1.0},
        {"kind": "lognormal", "sigma": [0.1, 0.0]},
        {"kind": "finite", "controls": [-1.0, 1.0]},
        {"kind": "finite", "theta_bound": 2.0},
        {"kind": "finite", "controls": [1.0], "theta_bound": 2.0},
        {"kind": "finite", "controls": [1.0, 1.0], "theta_bound": 2.0},
        {"kind": "finite", "controls": [[1.0], [1.0, 2.0]], "theta_bound": 2.0},
        {"kind": "finite", "controls": [-1.0, 1.0], "theta_bound": 0.0},
        {"kind": "ordered", "sigma": 1.0, "low": 0},
        {"kind": "ordered", "sigma": 1.0, "low": 2, "high": 2},
        {"kind": "ordered", "sigma": [1.0], "low": 0, "high": 2},
        {"kind": "normal", "sigma": 1.0},
        {"kind": "lognormal", "sigma": 0.1, "variance": 2.0},
        {"kind": "binomial"},
    ],
)
def test_config_rejects_missing_or_invalid_parameters(fields):
    with pytest.raises(ValueError) as e:  # pydantic's ValidationError is a ValueError
        DistributionConfig(**fields)
    assert isinstance(e.value, ValidationError)


def test_config_missing_parameter_message_names_it():
    with pytest.raises(ValidationError, match=r"kind 'ordered' requires \['low', 'high'\]"):
        DistributionConfig(kind="ordered", sigma=1.0)


CONFIGS = [
    {"kind": "normal", "variance": 4.0},
    {"kind": "lognormal", "sigma": 0.05},
    {"kind": "finite", "controls": [-10.0, 0.0, 10.0], "theta_bound": 3.0},
    {"kind": "ordered", "sigma": 1.0, "low": -10, "high": 10},
]


@pytest.mark.parametrize("fields", CONFIGS)
def test_config_round_trips_and_drives_a_policy(fields):
    dc = DistributionConfig(**fields)
    cfg = RunConfig(distribution=dc)
    assert RunConfig.model_validate_json(cfg.model_dump_json()) == cfg
    plant = CartPoleSwingUp()
    x, _ = plant.reset(seed=0)
    dist = make_distribution(dc.kind, plant.action_dim, **dc.params)
    assert make_actor(cfg, plant, np.random.default_rng(0)).forward(
        torch.zeros(1, plant.feature_dim, dtype=T)
    )[0].shape == (1, dist.dim)
    dec = make_policy(cfg, plant).act(x, np.random.default_rng(1))
    assert dec.u.shape == (plant.action_dim,) and dec.theta.shape == (dist.dim,)
    assert np.isfinite(dec.logphi)
    plant.step(dec.u)
