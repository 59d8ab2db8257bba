"""Narendra's MIMO (App. B.3, 7.4) against the equations written out again in this file."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from irl.core.plants import PLANTS, make_plant
from irl.core.plants.mimo import (
    G_C,
    GAMMA,
    THETA_HIGH,
    THETA_LOW,
    MIMOParams,
    NarendraMIMO,
)

# B.3's table, in its own order (alpha_1 .. alpha_13), independent of MIMOParams' defaults.
B3_ALPHA = np.array([0.9, 1.0, 2.0, 1.5, 1.0, 2.0, 1.0, 1.0, 4.0, 1.0, 3.0, 1.0, 2.0])


def ref_step(z: np.ndarray, u: np.ndarray, al: np.ndarray = B3_ALPHA, clip: bool = True):
    """B.3 regrouped: z1 = al1 z1 sin(al2 z2) + al3 a1 + al4 z1 a1^2 / (1 + (z1 a1)^2)
    + z1 a2 (al5 + al6 / (1 + z1^2)), with a = (0.8, 0.3) * clip(u) (7.4.1)."""
    a1, a2 = (np.clip(u, -1, 1) if clip else u) * np.array([0.8, 0.3])
    x, y, w = z
    A = dict(enumerate(al, start=1))
    return np.array([
        A[1] * x * np.sin(A[2] * y) + A[3] * a1 + A[4] * x * a1**2 / (1 + (x * a1) ** 2)
        + x * a2 * (A[5] + A[6] / (1 + x**2)),
        A[7] * w + A[8] * w * np.sin(A[9] * w) + A[10] * w / (1 + w**2),
        A[11] * a2 + A[12] * a2 * np.sin(A[13] * x),
    ])


def ref_zd(k1: float, k2: float) -> np.ndarray:
    s = lambda k, n: 0.75 * np.sin(np.pi * k / n)  # noqa: E731
    return np.array([s(k1, 25) + s(k1, 5), s(k2, 15) + s(k2, 10)])


def ref_reward(u, z_next, zd) -> float:
    u = np.asarray(u)
    return float(-((z_next[0] - zd[0]) ** 2) - (z_next[1] - zd[1]) ** 2
                 - 0.1 * sum(max(abs(v) - 1, 0) for v in u))


def test_thesis_constants():
    assert GAMMA == 0.8  # 7.4.2
    assert (THETA_LOW, THETA_HIGH, G_C) == (-1.0, 1.0, 0.1)  # G_j of 7.4.2
    assert np.array_equal(MIMOParams().alphas, B3_ALPHA)
    p = NarendraMIMO()
    assert (p.state_dim, p.action_dim, p.feature_dim) == (5, 2, 5)
    assert PLANTS["mimo"][0] is NarendraMIMO


def test_hand_computed_first_steps():
    p = make_plant("mimo", seed=0, deterministic_reference=True)
    o = p.step(np.array([1.0, 1.0])).obs  # a = (0.8, 0.3) from z = 0
    assert o[:3] == pytest.approx([1.6, 0.0, 0.9], abs=1e-15)  # 2*0.8, 0, (3 + sin 0)*0.3
    o = p.step(np.array([0.0, 0.0])).obs
    # z1 = 0.9*1.6*sin(0) = 0; z2 = 0.9 (1 + sin 3.6) + 0.9/1.81; z3 = 0
    assert o[:3] == pytest.approx([0.0, 0.9989691700954064, 0.0], abs=1e-13)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_trial_matches_equations_step_by_step(seed):
    """A whole deterministic-reference trial (xi = 1, k_0 = 0, so k_t = t) with random actions,
    some beyond [-1, 1]: obs, reward and truncation against this file's equations."""
    rng = np.random.default_rng(seed)
    p = make_plant("mimo", seed=seed, deterministic_reference=True)
    obs, info = p.reset()
    z = np.zeros(3)
    assert np.array_equal(obs, np.r_[z, ref_zd(1, 1)])
    assert info["trial_steps"] == 200
    for t in range(200):
        u = rng.uniform(-1.5, 1.5, 2)
        res = p.step(u)
        z_new = ref_step(z, u)
        assert res.obs[:3] == pytest.approx(z_new, rel=1e-12, abs=1e-12)
        assert res.obs[3:] == pytest.approx(ref_zd(t + 2, t + 2), abs=1e-12)
        assert res.reward == pytest.approx(ref_reward(u, z_new, ref_zd(t + 1, t + 1)), abs=1e-12)
        assert res.terminated is False
        assert res.truncated is (t == 199)
        z = res.obs[:3]  # follow the plant so that rounding does not compound


def test_stochastic_reference_obs_follow_phases():
    p = make_plant("mimo", seed=5)
    obs, info = p.reset()
    assert obs[3:] == pytest.approx(ref_zd(*info["k"]), abs=1e-12)
    z = np.zeros(3)
    for _ in range(100):
        u = p.np_random.normal(0, 1, 2)  # any actions
        target = obs[3:]
        res = p.step(u)
        z_new = ref_step(z, u)
        assert res.obs[:3] == pytest.approx(z_new, rel=1e-12, abs=1e-12)
        assert res.obs[3:] == pytest.approx(ref_zd(*res.info["k"]), abs=1e-12)
        assert res.reward == pytest.approx(ref_reward(u, z_new, target), abs=1e-12)
        obs, z = res.obs, res.obs[:3]


def reference_run(params: MIMOParams, seed: int, trials: int):
    p = NarendraMIMO(params)
    p.reset(seed=seed)
    ks, zds, k0s = [], [], []
    for _ in range(trials):
        obs, info = p.reset()
        k0s.append(info["k0"])
        k = [info["k0"], info["k"]]
        zd = [obs[3:]]
        for _ in range(200):
            res = p.step(np.zeros(2))
            k.append(res.info["k"])
            zd.append(res.obs[3:])
        ks.append(k)
        zds.append(zd)
    return np.array(ks), np.array(zds), np.array(k0s)


def test_reference_statistics():
    """xi_{t,j} ~ U(0, 2) independently (B.3): mean 1, variance 1/3, range [0, 2]."""
    ks, _, k0s = reference_run(MIMOParams(), seed=11, trials=50)
    assert np.all(k0s == 0.0)  # our k_{0,j} (spec-deviations 10)
    xi = np.diff(ks, axis=1).reshape(-1, 2)  # 10 050 pairs
    n = len(xi)
    # Standard errors: sqrt(1/3 / n) ~ 0.0058 for the mean, ~0.003 for the variance.
    assert xi.mean(0) == pytest.approx([1.0, 1.0], abs=4 * math.sqrt(1 / 3 / n))
    assert xi.var(0) == pytest.approx([1 / 3, 1 / 3], abs=0.015)
    assert xi.min() >= 0.0 and xi.max() <= 2.0
    assert xi.min() < 0.01 and xi.max() > 1.99
    # Uniform, not e.g. triangular: each quarter of [0, 2] holds about a quarter of the draws.
    counts = np.histogram(xi.ravel(), bins=4, range=(0, 2))[0] / (2 * n)
    assert counts == pytest.approx([0.25] * 4, abs=0.02)
    # Independent between the two references and in time (Fisher: se ~ 1/sqrt(n) = 0.01).
    assert abs(np.corrcoef(xi[:, 0], xi[:, 1])[0, 1]) < 0.04
    assert abs(np.corrcoef(xi[:-1, 0], xi[1:, 0])[0, 1]) < 0.04


def test_reference_values_and_ranges():
    _, zds, k0s = reference_run(MIMOParams(random_phase=True), seed=3, trials=50)
    assert np.all((k0s >= 0) & (k0s < [50, 60]))
    zd = zds.reshape(-1, 2)
    # Range of each sum of two sines, from a dense grid over one period (50 and 60).
    g = np.linspace(0, 60, 600001)
    lim = np.abs(ref_zd(g, g)).max(axis=1)
    assert lim == pytest.approx([1.5, 1.4295], abs=1e-4)
    assert np.all(np.abs(zd) <= lim + 1e-12)
    assert np.all(np.abs(zd).max(0) > lim - 0.02)
    # Time average 0, mean square 0.75^2 (two sines, incommensurate phases over the period).
    assert zd.mean(0) == pytest.approx([0, 0], abs=0.05)
    assert (zd**2).mean(0) == pytest.approx([0.5625, 0.5625], abs=0.04)


def test_deterministic_reference_is_xi_one_for_every_seed():
    ks, zds, _ = reference_run(MIMOParams(deterministic_reference=True), seed=1, trials=2)
    assert np.array_equal(np.diff(ks, axis=1), np.ones((2, 201, 2)))
    _, zds2, _ = reference_run(MIMOParams(deterministic_reference=True), seed=2, trials=1)
    assert np.array_equal(zds[0], zds2[0])
    assert zds[0] == pytest.approx(np.array([ref_zd(t, t) for t in range(1, 202)]), abs=1e-12)


def test_reward_hand_cases():
    p = NarendraMIMO()
    assert p.reward(np.array([0.5, -2.0]), np.array([1.0, 2.0, 3.0]), np.array([0.5, 1.5])) == (
        pytest.approx(-0.25 - 0.25 - 0.1)
    )
    assert p.reward(np.array([1.0, -1.0]), np.array([0.3, -0.2, 9.0]), np.array([0.3, -0.2])) == 0
    assert p.reward(np.array([3.0, 1.5]), np.zeros(3), np.zeros(2)) == pytest.approx(-0.25)
    # Through step: u beyond the cube is clipped (a = (0.8, -0.3)) and its excess penalised.
    q = make_plant("mimo", seed=0, deterministic_reference=True)
    res = q.step(np.array([1.5, -3.0]))
    assert res.obs[:3] == pytest.approx([1.6, 0.0, -0.9])
    assert np.array_equal(res.info["u_applied"], [1.0, -1.0])
    zd1 = ref_zd(1, 1)
    assert res.reward == pytest.approx(-(1.6 - zd1[0]) ** 2 - zd1[1] ** 2 - 0.1 * (0.5 + 2.0))


def test_without_clipping_the_action_is_only_scaled():
    p = make_plant("mimo", seed=0, clip_action=False)
    target = p.reset()[0][3:]
    res = p.step(np.array([2.0, 0.0]))  # a1 = 1.6 from z = 0: z1 = alpha3 * 1.6
    assert res.obs[:3] == pytest.approx(ref_step(np.zeros(3), np.array([2.0, 0.0]), clip=False))
    assert res.obs[0] == pytest.approx(3.2)
    assert res.reward == pytest.approx(ref_reward([2.0, 0.0], res.obs[:3], target))


def test_trials_last_200_steps_and_reset_restarts():
    p = make_plant("mimo", seed=4)
    for _ in range(2):
        obs, _ = p.reset()
        assert np.array_equal(obs[:3], np.zeros(3))
        steps = 0
        while steps < 1000:  # bounded: a trial that never ends fails, not hangs
            res = p.step(p.np_random.uniform(-1, 1, 2))
            steps += 1
            assert not res.terminated
            if res.truncated:
                break
        assert steps == 200


def test_determinism_for_a_seed():
    def run(seed):
        p = NarendraMIMO()
        p.reset(seed=seed)
        acts = np.random.default_rng(0).uniform(-1.2, 1.2, (200, 2))
        return np.array([np.r_[r.obs, r.reward] for r in map(p.step, acts)])

    assert np.array_equal(run(9), run(9))
    assert not np.array_equal(run(9)[:, 3:5], run(10)[:, 3:5])


def test_alpha_perturbation():
    base = MIMOParams()
    pert = base.perturbed(np.random.default_rng(0), rel=0.2)
    ratio = pert.alphas / base.alphas
    assert np.all((ratio >= 0.8) & (ratio <= 1.2)) and np.all(ratio != 1.0)
    assert dataclasses.replace(pert, dt=base.dt) == pert  # frozen, other fields kept
    with pytest.raises(dataclasses.FrozenInstanceError):
        pert.alpha1 = 1.0  # type: ignore[misc]
    # From z = 0: z1 = alpha3 a1 and z3 = alpha11 a2 exactly.
    p = make_plant("mimo", seed=0, alpha3=2.2, alpha11=2.7)
    assert p.step(np.array([1.0, 1.0])).obs[[0, 2]] == pytest.approx([2.2 * 0.8, 2.7 * 0.3])
    # A perturbed plant: same reference (same seed), other outputs, and still B.3 with its alphas.
    acts = np.random.default_rng(1).uniform(-1, 1, (50, 2))
    a, b = NarendraMIMO(base), NarendraMIMO(pert)
    a.reset(seed=3)
    b.reset(seed=3)
    zb = np.zeros(3)
    for u in acts:
        ra, rb = a.step(u), b.step(u)
        assert np.array_equal(ra.obs[3:], rb.obs[3:])
        assert rb.obs[:3] == pytest.approx(ref_step(zb, u, pert.alphas), rel=1e-12, abs=1e-12)
        zb = rb.obs[:3]
    assert np.max(np.abs(ra.obs[:3] - rb.obs[:3])) > 1e-3
    with pytest.raises(ValueError):
        base.with_alphas([1.0] * 12)


@pytest.mark.parametrize("seed", [0, 1])
def test_safe_action_brings_the_plant_to_rest_in_three_steps(seed):
    params = MIMOParams().perturbed(np.random.default_rng(seed))
    p = NarendraMIMO(params)
    p.reset(seed=seed)
    for _ in range(20):
        p.step(p.np_random.uniform(-1, 1, 2))
    assert np.any(p.z != 0)
    assert np.array_equal(p.safe_action(), np.zeros(2))
    for _ in range(3):
        res = p.step(p.safe_action())
    assert np.array_equal(res.obs[:3], np.zeros(3))


def test_features_halve_the_state_and_bad_actions_raise():
    p = make_plant("mimo", seed=0)
    x = np.random.default_rng(0).normal(size=(7, 5))
    assert np.array_equal(p.features(x), x / 2)
    with pytest.raises(ValueError):
        p.step(np.zeros(3))
    # Another input normalisation, a reading scanned in docs/results.md
    assert np.array_equal(make_plant("mimo", feature_scale=4.0).features(x), x / 4)
    with pytest.raises(ValueError, match="feature_scale"):
        make_plant("mimo", feature_scale=0.0)


def test_batched_dynamics_equal_the_step_by_step_equations():
    from irl.core.plants.mimo import dynamics

    rng = np.random.default_rng(3)
    Z, U = rng.normal(0, 1, (50, 3)), rng.uniform(-1, 1, (50, 2))
    got = dynamics(Z, U * np.array([0.8, 0.3]), MIMOParams())
    want = np.array([ref_step(z, u) for z, u in zip(Z, U, strict=True)])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    # One state against many controls broadcasts; one against one stays the plant's path.
    np.testing.assert_allclose(dynamics(Z[0], U * [0.8, 0.3], MIMOParams()),
                               [ref_step(Z[0], u) for u in U], atol=1e-12)
    assert dynamics(Z[0], U[0], MIMOParams()).shape == (3,)


def test_model_based_controller_tracks_the_reference():
    from irl.tools.evaluate import model_based_trial

    det = MIMOParams(deterministic_reference=True)
    zero = NarendraMIMO(det)
    zero.reset(seed=0)
    idle = np.mean([zero.step(np.zeros(2)).reward for _ in range(200)])
    tracked = model_based_trial(det, grid=81)
    # The yardstick of docs/results.md: it must really track (here about -0.01 against the
    # zero action's -1.1), or it would say nothing about what the plant allows.
    assert idle < -0.5 and tracked > -0.03
