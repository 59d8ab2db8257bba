"""The plants' compiled integration (core/kernels/plants.py) against the readable reference in
core/plants/*.py: the kernels on many random states and actions, and each plant class
(``compiled = True``, the default) against itself with ``compiled = False`` over thousands of
steps.

Equality is asserted bit for bit (after an rtol 1e-12 check that says how far apart they are
if they ever differ): the kernels evaluate the same IEEE expressions in the same order and
the same libm sin/cos, and tests/test_golden.py's hashes of lockstep runs rely on that.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from irl.core.kernels import plants as kp
from irl.core.plants import cartpole, mimo, weightlifting
from irl.core.plants.cartpole import CartPoleParams, CartPoleSwingUp
from irl.core.plants.mimo import MIMOParams, NarendraMIMO
from irl.core.plants.weightlifting import Weightlifting, WeightliftingParams


class ReferenceCartPole(CartPoleSwingUp):
    compiled = False


class ReferenceWeightlifting(Weightlifting):
    compiled = False


class ReferenceMIMO(NarendraMIMO):
    compiled = False


def assert_same(got, want, what: str = "") -> None:
    """Identical bit for bit (NaNs in the same places); when not, the failure says first
    whether they are at least close to rtol 1e-12, and how far apart they are."""
    got, want = np.asarray(got, dtype=float), np.asarray(want, dtype=float)
    if got.shape == want.shape and np.array_equal(got, want, equal_nan=True):
        return  # the fast path: np.testing's checks cost more than the steps compared
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0.0, err_msg=what)
    raise AssertionError(f"{what}: close but not bit-identical: {got!r} != {want!r}")


# --- cart-pole --------------------------------------------------------------------------------


def cartpole_cases(rng: np.random.Generator) -> list[tuple[np.ndarray, float]]:
    """States and forces that exercise every branch of integrate(): smooth periods, a cart at
    rest (the sign of the frictionless acceleration), reversals of z_dot within a period (the
    bisection split), and a sticking cart (|F| below the cart friction: more than two
    reversals in a sub-step), besides forces at the clip and zero."""
    cases = []
    for i in range(180):
        s = np.array([rng.uniform(-2.4, 2.4), rng.normal(0.0, 2.0), rng.uniform(0.0, 2 * math.pi),
                      rng.normal(0.0, 4.0)])
        F = rng.uniform(-10.0, 10.0)
        kind = i % 6
        if kind == 1:  # at rest
            s[1] = 0.0
        elif kind == 2:  # slow, pushed against its motion: z_dot reverses within the period
            s[1] = rng.normal(0.0, 0.1)
            F = -math.copysign(rng.uniform(1.0, 10.0), s[1])
        elif kind == 3:  # sticking: the pole hanging still, a force below mu_c = 5e-4
            s[1:] = [0.0, math.pi, 0.0]
            F = rng.uniform(-4e-4, 4e-4)
        elif kind == 4:
            F = rng.choice([-10.0, 0.0, 10.0])
        cases.append((s, float(F)))
    return cases


def test_cartpole_kernel_equals_integrate_on_random_states():
    P = CartPoleParams()
    prm = np.array([getattr(P, f) for f in kp.CARTPOLE_PARAMS])
    out = np.empty(4)
    for i, (s, F) in enumerate(cartpole_cases(np.random.default_rng(0))):
        kp.cartpole_integrate(s, F, prm, P.dt, P.substeps, out)
        assert_same(out, cartpole.integrate(s, F, P), f"case {i}")


def test_cartpole_kernel_derivatives_and_other_params():
    rng = np.random.default_rng(1)
    P = CartPoleParams(m_c=2.0, m_p=0.3, l=0.7, mu_c=0.05, mu_p=0.01, dt=0.05, substeps=7)
    prm = np.array([getattr(P, f) for f in kp.CARTPOLE_PARAMS])
    for s, F in cartpole_cases(rng)[:120]:
        for sg in (-1, 0, 1):
            got = kp._cartpole_derivatives(s[1], s[2], s[3], F, *prm, sg)
            assert_same(got, cartpole.derivatives(tuple(s), F, P, sg))
        out = np.empty(4)
        kp.cartpole_integrate(s, F, prm, P.dt, P.substeps, out)
        assert_same(out, cartpole.integrate(s, F, P))


def run_pair(fast, ref, actions, seed: int):
    """Step both plants through ``actions`` from the same seed, resetting both at the end of a
    trial; assert identical observations, rewards, events and info; return the event counts."""
    xf, inf = fast.reset(seed=seed)
    xr, inr = ref.reset(seed=seed)
    assert_same(xf, xr)
    events = {"terminated": 0, "truncated": 0}
    for t, a in enumerate(actions):
        f, r = fast.step(a), ref.step(a)
        assert_same(f.obs, r.obs, f"step {t} obs")
        assert f.reward == r.reward or (math.isnan(f.reward) and math.isnan(r.reward)), t
        assert (f.terminated, f.truncated) == (r.terminated, r.truncated), t
        assert sorted(f.info) == sorted(r.info)
        for k, v in r.info.items():
            if isinstance(v, dict):
                assert f.info[k] == v, (t, k)
            else:
                assert_same(f.info[k], v, f"step {t} info[{k!r}]")
        if f.terminated or f.truncated:
            events["terminated"] += f.terminated
            events["truncated"] += f.truncated
            xf, inf = fast.reset()
            xr, inr = ref.reset()
            assert_same(xf, xr)
            assert inf.keys() == inr.keys()
    # the same draws in the same order: the generators end in the same state
    assert fast.np_random.bit_generator.state == ref.np_random.bit_generator.state
    return events


def test_cartpole_plant_equals_the_reference_plant():
    rng = np.random.default_rng(2)
    # N(0, 4) as the thesis's exploration, now and then far beyond the clip
    actions = [rng.normal(0.0, 2.0, 1) * (1 if t % 17 else 8) for t in range(2000)]
    events = run_pair(CartPoleSwingUp(), ReferenceCartPole(), actions, seed=3)
    assert events["terminated"] > 0 and events["truncated"] > 0, events


# --- weightlifting ----------------------------------------------------------------------------


def test_lift_accel_and_rk4_kernels_equal_the_reference():
    rng = np.random.default_rng(4)
    for _ in range(2000):
        q = rng.uniform(-2.7, 2.7, 3)
        w = rng.normal(0.0, 3.0, 3)
        f = rng.normal(0.0, 60.0, 3)
        m, g, mu, h = rng.choice([1.5, 3.5]), 9.81, rng.choice([0.0, 0.4]), 1e-3
        assert_same(kp._lift_accel(*q, *w, *f, m, g), weightlifting.accel(*q, *w, *f, m, g))
        s = (*q, *w)
        assert_same(kp._lift_rk4(*s, *(-f), m, g, mu, h),
                    weightlifting.rk4_step(s, tuple(f), m, g, mu, h))


@pytest.mark.parametrize("params", [WeightliftingParams(),
                                    WeightliftingParams(substeps=10, rk4_per_tick=3,
                                                        friction=0.3, tau_max=20.0)])
def test_lift_kernel_equals_integrate_on_random_states(params):
    rng = np.random.default_rng(5)
    plant = Weightlifting(params)
    args = plant._kargs
    hits = 0
    for i in range(60):
        s = (*rng.uniform(-2.5, 2.5, 3), *rng.normal(0.0, 2.0, 3))
        # gains from mild (torques inside the box) to wild (clipped, joints hitting stops)
        u = rng.normal(0.0, 5.0 if i % 2 else 60.0, 21)
        m = params.loads[i % 2]
        plant.load_mass = m
        want_s, label, label_states, torques, hit = plant.integrate(s, u.tolist())
        out = np.empty(kp.LIFT_OUT)
        got_hit = kp.lift_integrate(np.array(s), u, m, *args, out)
        assert_same(out[:6], want_s, "state")
        assert_same(out[6:12], label, "label")
        assert_same(out[12:24], np.concatenate(label_states), "label states")
        assert_same(out[24:30].reshape(2, 3), torques, "torques")
        assert got_hit == hit
        hits += hit
    assert 0 < hits < 60


def test_lift_plant_equals_the_reference_plant():
    rng = np.random.default_rng(6)
    # 7.3.1's initial PD policy plus exploration noise of variance 25 (the lift-* profiles),
    # and spells of a constant saturating torque that drive the joints into their stops
    u0 = np.concatenate([np.zeros(12), (50.0 * np.eye(3)).ravel()])
    push = np.concatenate([[60.0, -60.0, 60.0], np.zeros(18)])
    actions = [(push if (t // 15) % 4 == 3 else u0) + rng.normal(0.0, 5.0, 21)
               for t in range(300)]
    events = run_pair(Weightlifting(), ReferenceWeightlifting(), actions, seed=7)
    assert events["terminated"] > 0 and events["truncated"] > 0, events


# --- MIMO -------------------------------------------------------------------------------------


def mimo_reference_step(plant: NarendraMIMO, z, u, k, xi):
    """The reference branch of NarendraMIMO.step, written as a function of its inputs."""
    p = plant.p
    applied, a = plant.control(u)
    target = mimo.reference(k)
    z_next = mimo.dynamics(z, a, p)
    r = plant.reward(u, z_next, target)
    k_next = k + xi
    obs = np.concatenate([z_next, mimo.reference(k_next)])
    return obs, z_next, applied, a, target, k_next, r


@pytest.mark.parametrize("params", [MIMOParams(), MIMOParams(clip_action=False, penalty=0.7),
                                    MIMOParams().perturbed(np.random.default_rng(8))])
def test_mimo_kernel_equals_the_reference_step(params):
    rng = np.random.default_rng(9)
    kargs = (params.alphas, np.asarray(params.a_scale, dtype=float), params.clip_action,
             params.penalty)
    ref = ReferenceMIMO(params)
    for i in range(3000):
        z = rng.normal(0.0, 1.5, 3)
        u = rng.normal(0.0, 1.2, 2)
        if i % 500 == 7:
            u[i % 2] = np.nan  # goes through as NaN, as in numpy
        k, xi = rng.uniform(0.0, 300.0, 2), rng.uniform(0.0, 2.0, 2)
        out = np.empty(kp.MIMO_OUT)
        r = kp.mimo_step(z, u, k, xi, *kargs, out)
        obs, z_next, applied, a, target, k_next, r_ref = mimo_reference_step(ref, z, u, k, xi)
        for lo, hi, want in [(0, 5, obs), (5, 8, z_next), (8, 10, applied), (10, 12, a),
                             (12, 14, target), (14, 16, k_next)]:
            assert_same(out[lo:hi], want, f"case {i}: out[{lo}:{hi}]")
        assert_same(r, r_ref, f"case {i}: reward")


@pytest.mark.parametrize("params", [MIMOParams(), MIMOParams(random_phase=True),
                                    MIMOParams(deterministic_reference=True)])
def test_mimo_plant_equals_the_reference_plant(params):
    rng = np.random.default_rng(10)
    actions = [rng.normal(0.0, 0.8, 2) for _ in range(2000)]
    events = run_pair(NarendraMIMO(params), ReferenceMIMO(params), actions, seed=11)
    assert events == {"terminated": 0, "truncated": 2000 // params.trial_steps}


def test_step_results_do_not_alias_the_plant_state():
    """The compiled steps return views of one fresh buffer per step: changing what a step
    returned must not change the plant (as with the reference's fresh arrays)."""
    for plant, a in [(CartPoleSwingUp(), np.array([3.0])),
                     (Weightlifting(), np.concatenate([np.zeros(12), (50.0 * np.eye(3)).ravel()])),
                     (NarendraMIMO(), np.array([0.5, -0.5]))]:
        plant.reset(seed=0)
        res = plant.step(a)
        keep = np.array(plant.state if not isinstance(plant, NarendraMIMO) else plant._obs())
        res.obs[:] = 1e9
        for v in res.info.values():
            if isinstance(v, np.ndarray):
                v[...] = 1e9
        now = plant.state if not isinstance(plant, NarendraMIMO) else plant._obs()
        np.testing.assert_array_equal(now, keep)


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.int64])
def test_cartpole_features_equal_the_stacked_formula(dtype):
    """features() fills one array instead of np.stack-ing the columns: the same values and
    dtype for one state, a batch and a batch of batches."""
    rng = np.random.default_rng(12)
    plant = CartPoleSwingUp()
    for shape in [(4,), (9, 4), (2, 3, 4)]:
        s = (rng.normal(0.0, 3.0, shape) * (1 if dtype != np.int64 else 3)).astype(dtype)
        want = np.stack([s[..., 0], s[..., 1], np.sin(s[..., 2]), np.cos(s[..., 2]), s[..., 3]],
                        axis=-1) / plant.FEATURE_SCALE
        got = plant.features(s)
        assert got.dtype == want.dtype and got.shape == want.shape
        np.testing.assert_array_equal(got, want)


def test_cartpole_features_of_one_state_compiled_equal_numpy():
    """One float64 state's features go through the compiled kernel (libm's sin and cos): bit
    for bit numpy's batch formula, over states across many turns of the pole."""
    rng = np.random.default_rng(13)
    plant = CartPoleSwingUp()
    S = rng.normal(0.0, 3.0, (5000, 4))
    S[:, 2] = rng.uniform(-200.0, 200.0, 5000)
    want = np.stack([S[:, 0], S[:, 1], np.sin(S[:, 2]), np.cos(S[:, 2]), S[:, 3]],
                    axis=-1) / plant.FEATURE_SCALE
    got = np.array([plant.features(s) for s in S])
    np.testing.assert_array_equal(got, want)
