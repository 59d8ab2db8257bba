"""The Cart-Pole Swing-Up plant (App. B.1, 7.2) against an independent integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from irl.core.plants.cartpole import CartPoleParams, CartPoleSwingUp, integrate

P = CartPoleParams()


def reference_rhs(sg: int, F: float):
    """B.1 written out again, independently of core/, with the friction erratum applied."""
    g, mc, mp, l, muc, mup = P.g, P.m_c, P.m_p, P.l, P.mu_c, P.mu_p  # noqa: E741

    def f(_t, s):
        _z, zd, w, wd = s
        wdd = (
            ((-F - mp * l * wd**2 * np.sin(w) + muc * sg) / (mc + mp)) * np.cos(w)
            + g * np.sin(w)
            - mup * wd / (mp * l)
        ) / (l * (4 / 3 - mp * np.cos(w) ** 2 / (mc + mp)))
        zdd = (F + mp * l * (wd**2 * np.sin(w) - wdd * np.cos(w)) - muc * sg) / (mc + mp)
        return [zd, zdd, wd, wdd]

    return f


def reference_period(s0: np.ndarray, F: float) -> np.ndarray:
    """DOP853 at rtol 1e-12 over one period, restarted at every reversal of z_dot."""
    t, s = 0.0, np.array(s0, dtype=float)
    while t < P.dt - 1e-15:
        sg = int(np.sign(s[1])) if s[1] != 0 else int(np.sign(reference_rhs(0, F)(0, s)[1]))
        ev = lambda _t, y: y[1]  # noqa: E731
        ev.terminal, ev.direction = True, -sg  # only a reversal, not the start at 0
        sol = solve_ivp(reference_rhs(sg, F), (t, P.dt), s, method="DOP853",
                        rtol=1e-12, atol=1e-13, events=ev if sg else None)
        s = sol.y[:, -1].copy()
        if sol.status == 1 and sol.t_events[0].size and sol.t_events[0][-1] > t:
            s[1] = 0.0
        t = sol.t[-1]
    return s


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_plant_matches_independent_integration(seed):
    rng = np.random.default_rng(seed)
    s = np.array([rng.uniform(-1, 1), 0.0, rng.uniform(0, 2 * math.pi), 0.0])
    ref = s.copy()
    for _ in range(100):  # 10 s with a random force every period (some beyond the clip)
        F = float(np.clip(rng.uniform(-12, 12), -10, 10))
        s, ref = integrate(s, F, P), reference_period(ref, F)
    assert np.max(np.abs(s - ref)) < 1e-6


def test_halving_substeps_changes_a_10s_trajectory_by_less_than_1e_6():
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(3):
        a = b = np.array([rng.uniform(-1, 1), 0.0, rng.uniform(0, 2 * math.pi), 0.0])
        for _ in range(100):
            F = rng.uniform(-10, 10)
            a, b = integrate(a, F, P, P.substeps), integrate(b, F, P, 2 * P.substeps)
        worst = max(worst, float(np.max(np.abs(a - b))))
    assert worst < 1e-6


def test_pole_friction_opposes_rotation():
    # Upright-to-hanging symmetry aside, a spinning pole with no force must lose energy.
    s = np.array([0.0, 0.0, math.pi, 5.0])  # hanging down, spinning
    p = CartPoleParams(mu_p=0.01, mu_c=0.0)
    e0 = None
    for _ in range(50):
        s = integrate(s, 0.0, p)
        e = 0.5 * s[3] ** 2 + P.g / P.l * math.cos(s[2])  # proportional to pole energy
        e0 = e if e0 is None else e0
    assert e < e0


def test_reward_and_acceptability():
    plant = CartPoleSwingUp()
    r, term = plant.reward(12.0, 10.0, np.array([0.0, 0.0, 0.0, 0.0]))
    assert r == pytest.approx(-0.2 * 2 + 1.0) and not term
    r, term = plant.reward(0.0, 0.0, np.array([0.0, 0.0, math.pi, 7.0]))  # |w_dot| >= 2 pi
    assert r == pytest.approx(-1.0) and not term
    r, term = plant.reward(0.0, 0.0, np.array([2.41, 0.0, 0.0, 0.0]))
    assert r == pytest.approx(-30.0) and term


def test_force_clipped_and_step_semantics():
    plant = CartPoleSwingUp()
    plant.reset(seed=0)
    res = plant.step(np.array([25.0]))
    assert res.info["force"] == 10.0
    assert res.reward <= -0.2 * 15 + 1.0 + 1e-12


def test_reset_distribution_and_trial_lengths():
    plant = CartPoleSwingUp()
    plant.reset(seed=11)
    zs, ws, lens = [], [], []
    for _ in range(4000):
        x, info = plant.reset()
        zs.append(x[0])
        ws.append(x[2])
        lens.append(info["trial_steps"])
        assert x[1] == 0.0 and x[3] == 0.0
    zs, ws, lens = map(np.asarray, (zs, ws, lens))
    assert zs.min() >= -2.4 and zs.max() <= 2.4 and abs(zs.mean()) < 0.1
    assert ws.min() >= 0 and ws.max() <= 2 * math.pi and abs(ws.mean() - math.pi) < 0.1
    # ceil(Exp(20 s) / 0.1 s): mean 200.5 steps; standard error ~3.2
    assert abs(lens.mean() - 200.5) < 12


def test_features_normalisation():
    plant = CartPoleSwingUp()
    f = plant.features(np.array([2.0, 3.0, 0.0, 4.0]))
    np.testing.assert_allclose(f, [1.0, 1.0, 0.0, 1 / 0.8, 1.0])
