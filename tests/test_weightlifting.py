"""Robot Weightlifting (App. B.2, 7.3): dynamics, hierarchical PD control, rewards, labels."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.stats import multivariate_normal

from irl.core.blend_policy import BlendPDPolicy
from irl.core.labels import PDLabelDensity
from irl.core.plants import make_plant
from irl.core.plants.weightlifting import (
    HALF_PI,
    Weightlifting,
    WeightliftingParams,
    accel,
    alpha_to_q,
    blend_theta,
    blend_weight,
    coriolis,
    energy,
    gravity,
    mass_matrix,
    pd_torque,
    q_to_alpha,
    theta_penalty,
)

P = WeightliftingParams()
INITIAL_U = np.concatenate([np.zeros(12), (50.0 * np.eye(3)).ravel()])  # 7.3.1's initial theta


def random_q(rng, n=3, lim=2.6):
    return rng.uniform(-lim, lim, n)


def plant_q_energy(plant: Weightlifting) -> float:
    s = plant.q
    return energy(np.array(s[:3]), np.array(s[3:]), plant.load_mass, plant.p.g)


# --- dynamics ---------------------------------------------------------------------------------


@pytest.mark.parametrize("m", [1.5, 3.5])
def test_energy_conserved_without_friction_or_torque_over_10s(m):
    """Zero gains -> zero torque; the (chaotic) free triple pendulum must keep its energy.

    Measured drift with 100 RK4 steps per 0.1 s: under 1e-5 J of ~40 J; 1e-4 J is the bound.
    A wrong sign in c(q, q_dot) or h(q) breaks this by whole joules.
    """
    rng = np.random.default_rng(int(m * 10))
    plant = Weightlifting(WeightliftingParams(friction=0.0))
    plant.set_state(np.concatenate([rng.uniform(0, 3, 3), rng.uniform(-2, 2, 3)]), m)
    e0 = plant_q_energy(plant)
    worst = 0.0
    for _ in range(100):
        plant.q = plant.integrate(plant.q, [0.0] * 21)[0]
        worst = max(worst, abs(plant_q_energy(plant) - e0))
    assert worst < 1e-4


def test_friction_dissipates():
    plant = Weightlifting(WeightliftingParams(friction=0.5))
    plant.set_state(np.array([2.0, 1.0, 0.5, 1.0, -2.0, 3.0]), 3.5)
    energies = [plant_q_energy(plant)]
    for _ in range(20):
        plant.q = plant.integrate(plant.q, [0.0] * 21)[0]
        energies.append(plant_q_energy(plant))
    assert np.all(np.diff(energies) < 0)


@pytest.mark.parametrize("m", [1.5, 3.5])
def test_mass_matrix_symmetric_positive_definite(m):
    rng = np.random.default_rng(1)
    for _ in range(500):
        B = mass_matrix(rng.uniform(-math.pi, math.pi, 3), m)
        np.testing.assert_array_equal(B, B.T)
        assert np.linalg.eigvalsh(B).min() > 0.05  # measured minimum ~0.10 (m = 1.5)


@pytest.mark.parametrize("m", [1.5, 3.5])
def test_gravity_vanishes_at_the_upright(m):
    np.testing.assert_allclose(gravity(np.array([HALF_PI, 0.0, 0.0]), m), 0.0, atol=1e-12)
    assert np.abs(gravity(np.array([0.0, 0.0, 0.0]), m)).min() > 1.0  # but not horizontally


def test_coriolis_and_gravity_follow_from_the_mass_matrix_and_potential():
    """c_i = sum_jk Gamma_ijk qd_j qd_k (Christoffel symbols of B), h = dV/dq: an independent
    derivation by finite differences of B.2's B and of the potential energy."""
    rng = np.random.default_rng(2)
    eps = 1e-6
    for m in (1.5, 3.5):
        q, qd = random_q(rng), rng.uniform(-3, 3, 3)
        dB = np.empty((3, 3, 3))  # dB[:, :, k] = dB/dq_k
        dV = np.empty(3)
        for k in range(3):
            e = np.zeros(3)
            e[k] = eps
            dB[:, :, k] = (mass_matrix(q + e, m) - mass_matrix(q - e, m)) / (2 * eps)
            dV[k] = (energy(q + e, np.zeros(3), m) - energy(q - e, np.zeros(3), m)) / (2 * eps)
        # gamma[i, j, k] = 0.5 (dB_ij/dq_k + dB_ik/dq_j - dB_jk/dq_i)
        gamma = 0.5 * (dB + np.einsum("ikj->ijk", dB) - np.einsum("jki->ijk", dB))
        c_ref = np.einsum("ijk,j,k->i", gamma, qd, qd)
        np.testing.assert_allclose(coriolis(q, qd, m), c_ref, atol=1e-6)
        np.testing.assert_allclose(gravity(q, m), dV, atol=1e-6)


def test_fast_accel_matches_the_matrix_form():
    rng = np.random.default_rng(3)
    for _ in range(50):
        m = float(rng.choice([1.5, 3.5]))
        q, qd, f = random_q(rng), rng.uniform(-3, 3, 3), rng.uniform(-50, 50, 3)
        ref = np.linalg.solve(mass_matrix(q, m), f - coriolis(q, qd, m) - gravity(q, m))
        np.testing.assert_allclose(accel(*q, *qd, *f, m, 9.81), ref, rtol=1e-10, atol=1e-10)


def test_integration_error_under_pd_control_is_below_1e_6():
    """The same digital controller with 4 RK4 steps per tick instead of 1: 5 s of a hard lift."""
    rng = np.random.default_rng(4)
    fine = Weightlifting(WeightliftingParams(rk4_per_tick=4))
    a = b = (-HALF_PI, 0.0, 0.0, 0.0, 0.0, 0.0)
    coarse = Weightlifting()
    coarse.load_mass = fine.load_mass = 3.5
    u = INITIAL_U.copy()
    u[:3] = [-40.0, 10.0, 20.0]
    for _ in range(50):
        uu = list(u + 5.0 * rng.standard_normal(21))
        a, b = coarse.integrate(a, uu)[0], fine.integrate(b, uu)[0]
    assert max(abs(x - y) for x, y in zip(a, b, strict=True)) < 1e-6
    assert abs(a[0] + HALF_PI) > 0.1  # the arm really moved


def test_damping_gain_dissipates_energy():
    """tau = -K_v alpha_dot with K_v = 50 I must damp (motors act in the alpha sense); with the
    opposite torque sign the thesis's initial controller would feed energy in."""
    plant = Weightlifting(WeightliftingParams(g=0.0))
    plant.set_state(np.array([1.0, 2.0, 2.5, 2.0, -1.0, 1.5]), 1.5)
    energies = [plant_q_energy(plant)]
    for _ in range(10):
        plant.q = plant.integrate(plant.q, list(INITIAL_U))[0]
        energies.append(plant_q_energy(plant))
    assert np.all(np.diff(energies) < 0) and energies[-1] < 0.1 * energies[0]


# --- coordinates -------------------------------------------------------------------------------


def test_coordinate_mapping_round_trips_and_fixes_the_landmarks():
    rng = np.random.default_rng(5)
    q, qd = rng.uniform(-2.6, 2.6, (100, 3)), rng.uniform(-5, 5, (100, 3))
    a, ad = q_to_alpha(q, qd)
    q2, qd2 = alpha_to_q(a, ad)
    np.testing.assert_allclose(q2, q, atol=1e-12)
    np.testing.assert_allclose(qd2, qd, atol=1e-12)
    np.testing.assert_allclose(q_to_alpha([-HALF_PI, 0, 0], [0, 0, 0])[0], [math.pi] * 3)
    np.testing.assert_allclose(q_to_alpha([HALF_PI, 0, 0], [0, 0, 0])[0], [0.0] * 3, atol=1e-15)
    # The plant's observation uses the same map.
    plant = Weightlifting()
    plant.set_state(np.concatenate([a[0], ad[0]]))
    np.testing.assert_allclose(plant.q, np.concatenate([q[0], qd[0]]), atol=1e-12)
    np.testing.assert_allclose(plant.state, np.concatenate([a[0], ad[0]]), atol=1e-12)
    # y3 (7.3.1) is the load's height above the first joint.
    qq = q[0]
    height = math.sin(qq[0]) + math.sin(qq[0] + qq[1]) + math.sin(qq.sum())
    assert sum(math.cos(v) for v in a[0]) == pytest.approx(height, abs=1e-12)


# --- PD law, blend, clipping -------------------------------------------------------------------


def test_pd_law_by_hand():
    u = np.zeros(21)
    u[:3] = [1.0, 2.0, 3.0]
    u[3:12] = np.array([[1, 0, 2], [0, 1, 0], [0, 0, 3]]).ravel()  # K_p
    u[12:21] = np.array([[4, 0, 0], [1, 5, 0], [0, 0, 6]]).ravel()  # K_v
    alpha, alphad = (0.5, -1.0, 2.0), (1.0, 0.0, -1.0)
    # k - Kp alpha - Kv alphad, by hand: [1 - 4.5 - 4, 2 + 1 - 1, 3 - 6 + 6]
    np.testing.assert_allclose(pd_torque(u, alpha, alphad), [-7.5, 2.0, 3.0])


def test_blend_by_hand():
    params = np.arange(39, dtype=float)
    bottom, top, side = [math.pi] * 3, [0.0] * 3, [HALF_PI] * 3
    assert blend_weight(bottom) == pytest.approx(1.0)
    assert blend_weight(top) == pytest.approx(0.0)
    assert blend_weight(side) == pytest.approx(0.5)
    np.testing.assert_allclose(blend_theta(params, bottom), params[:21])
    np.testing.assert_allclose(blend_theta(params, top), np.r_[0, 0, 0, params[21:]])
    half = 0.5 * params[:21] + 0.5 * np.r_[0, 0, 0, params[21:]]
    np.testing.assert_allclose(blend_theta(params, side), half)
    # spec-deviations 7: with the printed divisor 3 both ends would weigh 0.5.
    assert blend_weight(bottom, 3.0) == pytest.approx(0.5)
    assert blend_weight(top, 3.0) == pytest.approx(0.5)


def test_torques_clipped_and_label_unclipped():
    plant = Weightlifting()
    plant.reset(seed=0)
    u = np.zeros(21)
    u[:3] = [80.0, -80.0, 10.0]
    res = plant.step(u)
    np.testing.assert_allclose(res.info["torques"][0], [50.0, -50.0, 10.0])
    np.testing.assert_allclose(res.info["label"][:3], [80.0, -80.0, 10.0])
    assert np.all(np.abs(res.info["torques"]) <= 50.0)


def test_label_is_the_pd_law_at_the_label_states():
    plant = Weightlifting()
    plant.reset(seed=1)
    x0 = plant.state
    u = INITIAL_U + np.random.default_rng(0).normal(0, 5, 21)
    res = plant.step(u)
    H = res.info["label_states"]
    np.testing.assert_allclose(H[:6], x0)
    assert not np.allclose(H[6:], x0)  # the arm moved within Delta/2
    for a in range(2):
        s = H[6 * a : 6 * a + 6]
        np.testing.assert_allclose(res.info["label"][3 * a : 3 * a + 3], pd_torque(u, s[:3], s[3:]))


def test_label_instant_is_half_the_period():
    """H's second state must be where the arm is after Delta/2 (a half-length period's end)."""
    full = Weightlifting()
    full.reset(seed=2)
    half = Weightlifting(WeightliftingParams(dt=0.05, substeps=50))
    half.reset(seed=2)
    half.load_mass = full.load_mass
    u = INITIAL_U.copy()
    u[:3] = [-30.0, 20.0, 5.0]
    H = full.step(u).info["label_states"]
    np.testing.assert_allclose(H[6:], half.step(u).obs, atol=1e-12)


# --- reward, acceptability, trials -------------------------------------------------------------


def test_reward_on_hand_built_states():
    plant = Weightlifting()
    r, term, parts = plant.reward(np.array([math.pi] * 3 + [0.0] * 3), False)  # lowest
    assert r == pytest.approx(0.0, abs=1e-12) and not term
    r, term, _ = plant.reward(np.zeros(6), False)  # goal
    assert r == pytest.approx(10.0) and not term
    # Arm stretched horizontally: joints at (1,0), (2,0), (3,0); r1 = -6 sqrt 2, r2 = -3 pi / 2.
    r, _, parts = plant.reward(np.array([HALF_PI] * 3 + [0.0] * 3), False)
    assert r == pytest.approx(10.0 - 5 / 12 * 6 * math.sqrt(2) - 2.5) and parts["r5"] == 0.0
    # Below the first joint, bent the wrong way: r5 = -max(0, a1 - a2, a2 - a3) = -0.3.
    r, _, parts = plant.reward(np.array([math.pi, math.pi - 0.3, math.pi - 0.1, 0, 0, 0]), False)
    assert parts["r5"] == pytest.approx(-0.3) and r == pytest.approx(parts["r3"] - 0.3)
    # r2 is the geometric angle to the vertical: alpha and alpha - 2 pi give the same reward.
    x = np.array([math.pi + 0.2, math.pi + 0.4, math.pi + 0.5, 0, 0, 0])
    y = x.copy()
    y[:3] -= 2 * math.pi
    assert plant.reward(x, False)[2]["r3"] == pytest.approx(plant.reward(y, False)[2]["r3"])
    r, term, parts = plant.reward(np.zeros(6), True)
    assert r == -100.0 and term


def test_acceptability_limits_the_relative_joints():
    plant = Weightlifting()
    lim = math.radians(150.0)
    assert plant.acceptable((0.0, lim - 1e-9, -lim + 1e-9, 0, 0, 0))
    for i in range(3):
        s = [0.0] * 6
        s[i] = lim + 1e-6
        assert not plant.acceptable(tuple(s))
    # Absolute angles beyond pi are fine as long as the joints are in range.
    plant.set_state(np.array([math.pi, math.pi + 2.0, math.pi + 3.5, 0, 0, 0]))
    assert plant.acceptable(plant.q)


def test_hitting_a_joint_stop_terminates_with_the_platform_penalty():
    plant = Weightlifting()
    plant.reset(seed=3)
    q, qd = np.array([-2.5, 0.0, 0.0]), np.array([-8.0, 0.0, 0.0])  # joint 1 swinging into it
    plant.set_state(np.concatenate(q_to_alpha(q, qd)))
    res = plant.step(np.zeros(21))
    assert res.terminated and not res.truncated and res.info["hit"]
    assert res.info["reward_parts"]["r3"] == -100.0


def test_trial_times_out_as_truncation():
    plant = Weightlifting()
    plant.reset(seed=4)
    plant.steps_left = 2
    assert not plant.step(INITIAL_U).truncated
    res = plant.step(INITIAL_U)
    assert res.truncated and not res.terminated


def test_theta_penalty():
    theta = np.zeros(21)
    theta[0], theta[5], theta[20] = 120.0, -101.0, 99.0
    assert theta_penalty(theta) == pytest.approx(-0.03 * 21.0)
    assert theta_penalty(np.zeros(21)) == 0.0


def test_reset_seed_semantics_trial_lengths_and_both_loads():
    plant = Weightlifting()
    x, info = plant.reset(seed=7)
    np.testing.assert_allclose(x, [math.pi] * 3 + [0.0] * 3)
    again = Weightlifting()
    assert again.reset(seed=7)[1] == info
    loads, lens = [], []
    for _ in range(4000):
        _, inf = plant.reset()
        loads.append(inf["load_mass"])
        lens.append(inf["trial_steps"])
    assert set(loads) == {1.5, 3.5}
    assert abs(np.mean(np.array(loads) == 3.5) - 0.5) < 0.04  # SE 0.008
    # ceil(Exp(10 s) / 0.1 s): mean 100.5 steps, standard error ~1.6
    assert abs(np.mean(lens) - 100.5) < 8
    # reset(seed) re-seeds; later unseeded resets continue that generator.
    assert plant.reset(seed=7)[1] == info
    nxt = [plant.reset()[1] for _ in range(3)]
    again.reset(seed=7)
    assert [again.reset()[1] for _ in range(3)] == nxt


def test_step_deterministic_for_a_seed():
    def run(seed):
        plant = make_plant("weightlifting", seed=seed)
        rng = np.random.default_rng(seed)
        out = []
        for _ in range(5):
            res = plant.step(INITIAL_U + 5.0 * rng.standard_normal(21))
            out.append(np.concatenate([res.obs, res.info["label"], [res.reward]]))
        return np.array(out), plant.load_mass

    a, ma = run(11)
    b, mb = run(11)
    np.testing.assert_array_equal(a, b)
    assert ma == mb


def test_safe_action_holds_the_posture():
    plant = Weightlifting()
    plant.reset(seed=5)
    plant.set_state(np.array([0.3, 0.2, 0.1, 0.0, 0.0, 0.0]), 3.5)  # near the top, |h| < 50
    x0 = plant.state
    for _ in range(10):
        res = plant.step(plant.safe_action())
        assert not res.terminated
    np.testing.assert_allclose(res.obs, x0, atol=1e-9)
    # Pushed, it comes back to rest near the posture it re-anchors at.
    plant.set_state(np.array([0.3, 0.2, 0.1, 1.0, -1.0, 0.5]), 1.5)
    for _ in range(30):
        res = plant.step(plant.safe_action())
        assert not res.terminated
    assert np.abs(res.obs[3:]).max() < 0.05
    # Outstretched with the heavy load (gravity needs ~130 Nm) it cannot be held: it is let down
    # towards the hanging rest until it can be held, and comes to rest low.
    plant.set_state(np.array([HALF_PI, HALF_PI, HALF_PI, 0.0, 0.0, 0.0]), 3.5)
    for _ in range(40):
        res = plant.step(plant.safe_action())
        assert not res.terminated
    assert np.cos(res.obs[:3]).sum() < -2.5 and np.abs(res.obs[3:]).max() < 0.1


def test_features_and_registration():
    plant = make_plant("weightlifting", seed=0, substeps=50)
    assert isinstance(plant, Weightlifting) and plant.p.substeps == 50
    f = plant.features(np.array([3.0, 6.0, 9.0, 4.0, 8.0, 12.0]))
    np.testing.assert_allclose(f, [1.0, 1.0, 2.0, 2.0, 3.0, 3.0])
    assert plant.features(np.zeros((4, 6))).shape == (4, plant.feature_dim)


# --- label density phi^L -----------------------------------------------------------------------


def explicit_J(H: np.ndarray) -> np.ndarray:
    """The 6x21 map u -> label, column by column through the PD law itself."""
    cols = []
    for j in range(21):
        e = np.zeros(21)
        e[j] = 1.0
        cols.append(
            np.concatenate(
                [pd_torque(e, H[6 * a : 6 * a + 3], H[6 * a + 3 : 6 * a + 6]) for a in range(2)]
            )
        )
    return np.array(cols).T


def sample_H_theta(seed: int):
    plant = Weightlifting()
    plant.reset(seed=seed)
    rng = np.random.default_rng(seed)
    res = plant.step(INITIAL_U + 5.0 * rng.standard_normal(21))
    res = plant.step(INITIAL_U + 5.0 * rng.standard_normal(21))
    theta = INITIAL_U + rng.normal(0, 10, 21)
    return res.info["label_states"], theta


def test_label_density_matches_monte_carlo_labels():
    sigma2 = 25.0
    dens = PDLabelDensity(sigma2)
    H, theta = sample_H_theta(0)
    rng = np.random.default_rng(1)
    n = 20000
    U = theta + math.sqrt(sigma2) * rng.standard_normal((n, 21))
    labels = np.array(
        [np.concatenate([pd_torque(u, H[0:3], H[3:6]), pd_torque(u, H[6:9], H[9:12])]) for u in U]
    )
    Ht, th = torch.as_tensor(H[None]), torch.as_tensor(theta[None])
    mean = dens.mean(Ht, th)[0].numpy()
    J = explicit_J(H)
    cov = sigma2 * J @ J.T
    sd = np.sqrt(np.diag(cov))
    assert np.all(np.abs(labels.mean(0) - mean) < 4.5 * sd / math.sqrt(n))
    emp = np.cov(labels.T)
    # correlations within 0.03 (SE ~ 1/sqrt(n) = 0.007) and variances within 5 % (SE ~ 1 %)
    np.testing.assert_allclose(np.diag(emp) / np.diag(cov), 1.0, atol=0.05)
    np.testing.assert_allclose(emp / np.outer(sd, sd), cov / np.outer(sd, sd), atol=0.03)
    # The density itself is that Gaussian's (checked at some of the drawn labels).
    L = torch.as_tensor(labels[:20])
    ref = multivariate_normal(mean, cov).logpdf(labels[:20])
    got = dens.log_prob(L, Ht.expand(20, -1), th.expand(20, -1)).numpy()
    np.testing.assert_allclose(got, ref, rtol=1e-8)


def test_label_density_gradient_against_autograd():
    dens = PDLabelDensity(16.0)
    rows = [sample_H_theta(s) for s in range(3)]
    H = torch.as_tensor(np.array([r[0] for r in rows]))
    theta = torch.as_tensor(np.array([r[1] for r in rows]), dtype=torch.float64)
    L = torch.as_tensor(
        np.array([dens.sample(r[0], r[1] + 3.0, np.random.default_rng(9)) for r in rows])
    )
    th = theta.clone().requires_grad_(True)
    dens.log_prob(L, H, th).sum().backward()
    np.testing.assert_allclose(
        dens.grad_log_prob(L, H, theta).numpy(), th.grad.numpy(), rtol=1e-8, atol=1e-10
    )


def test_label_density_finite_when_the_two_states_coincide():
    dens = PDLabelDensity(25.0)
    s = np.array([math.pi] * 3 + [0.0] * 3)
    H = torch.as_tensor(np.concatenate([s, s])[None])
    theta = torch.as_tensor(INITIAL_U[None])
    L = torch.as_tensor(dens.sample(H[0].numpy(), INITIAL_U, np.random.default_rng(0))[None])
    assert torch.isfinite(dens.log_prob(L, H, theta)).all()
    assert torch.isfinite(dens.grad_log_prob(L, H, theta)).all()


# --- the actor of 7.3.1 ------------------------------------------------------------------------


def test_blend_policy_matches_blend_theta_and_init():
    pol = BlendPDPolicy()
    assert pol.n_params == 39 and pol.n_out == 21
    np.testing.assert_allclose(pol.get_flat()[12:21], (50 * np.eye(3)).ravel())
    np.testing.assert_allclose(pol.get_flat()[30:39], (50 * np.eye(3)).ravel())
    rng = np.random.default_rng(6)
    pol.set_flat(rng.normal(0, 30, 39))
    plant = Weightlifting()
    states = np.concatenate([rng.uniform(-1, 4, (5, 3)), rng.normal(0, 2, (5, 3))], 1)
    Y = pol(torch.as_tensor(plant.features(states))).numpy()
    for x, y in zip(states, Y, strict=True):
        np.testing.assert_allclose(y, blend_theta(pol.get_flat(), x[:3]), rtol=1e-12)
    with pytest.raises(ValueError):
        pol.set_flat(np.zeros(38))


def test_blend_policy_vjp_and_input_vjp_against_finite_differences():
    rng = np.random.default_rng(7)
    pol = BlendPDPolicy()
    w0 = rng.normal(0, 30, 39)
    pol.set_flat(w0)
    X = torch.as_tensor(rng.normal(0, 0.6, (4, 6)))
    G = torch.as_tensor(rng.normal(0, 1, (4, 21)))
    _, cache = pol.forward(X)
    g = pol.vjp(cache, G).numpy().copy()
    gx = pol.input_vjp(cache, G).numpy()

    def obj(w, x):
        pol.set_flat(w)
        return float((pol(x) * G).sum())

    eps = 1e-6
    fd = np.array([(obj(w0 + eps * e, X) - obj(w0 - eps * e, X)) / (2 * eps) for e in np.eye(39)])
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6)
    fdx = np.zeros((4, 6))
    for b in range(4):
        for j in range(6):
            d = torch.zeros_like(X)
            d[b, j] = eps
            fdx[b, j] = (obj(w0, X + d) - obj(w0, X - d)) / (2 * eps)
    np.testing.assert_allclose(gx, fdx, rtol=1e-6, atol=1e-6)
    # Parameters update in place through .params, as the learners do.
    pol.set_flat(w0)
    pol.params.add_(torch.ones(39))
    np.testing.assert_allclose(pol.get_flat(), w0 + 1)
