"""The compiled internal loops of IRAWC and SIRAWC (core/kernels/irawc.py, Table 7.2 step 4;
Table 6.1 / 7.1.3) and of the lift's ILRAWC and SILRAWC (6.4, 7.3) equal their torch reference
(core/algorithms/irawc.py ``_minibatch``).

"Equal" is float64 to a relative 1e-10 after a few hundred sample updates on the same drawn
indexes (the Reshuffler's draws stay in Python, so both backends see the same t_i): bitwise
identity is not expected, since a matrix product's sums run in another order in torch's BLAS and
the kernel's arctan (core/kernels/packed_nets.py) is Cephes', not libm's (each within about an
ulp). Minibatch 1 (the per-sample loop, steps applied at once) and a minibatch > 1 (summed at
the same weights, the last one shorter), the cart-pole and MIMO's 2-d actions, the lift's
PD-blend actor with phi = N(theta, 25 I) and with phi^L, G of (7.1) active on both sides of its
box, rho clipped at b, SIRAWC's wrapped ring; then short lockstep runs.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from numba import njit

from irl.core.algorithms import IRAWC, Transition, make_algorithm
from irl.core.blend_policy import BlendPDPolicy
from irl.core.config import ConfigError
from irl.core.distributions import NormalDistribution
from irl.core.kernels.packed_nets import atan
from irl.core.plants import build_plant
from irl.core.runner import run_lockstep
from irl.tools.profiles import build_config

RTOL = 1e-10


def _pair(profile: str, n_events: int, **over) -> list[IRAWC]:
    """The profile's algorithm on each backend (same seed: same initial weights and draws), the
    actor moved off its initial weights (every gradient non-zero from the start) and the same
    n_events fives in D: u ~ N(theta(x), C) at those weights (the labelled family: [L, H] with
    L the PD law's torques at u, H two nearby states, as core/labels.PDLabelDensity.sample), ln
    phi_t off by N(0, 0.7) so that rho spreads around 1 and is clipped at b = 5 for a few
    percent."""
    algos = []
    for backend in ("torch", "numba"):
        cfg = build_config(profile, {"algorithm.backend": backend,
                                     **{f"algorithm.{k}": v for k, v in over.items()}})
        algos.append(make_algorithm(cfg, build_plant(cfg), 3))
    rng = np.random.default_rng(11)
    ref = algos[0]
    if isinstance(ref.actor, BlendPDPolicy):  # 39 gains: all away from 0 and 50 I
        moved = ref.actor.get_flat() + rng.normal(0.0, 5.0, ref.actor.n_params)
        for a in algos:
            a.actor.set_flat(moved)
    else:  # the output layer, 0 at first
        w2 = rng.normal(0.0, 1.0 / ref.actor.W2.shape[1] ** 0.5, ref.actor.W2.shape)
        for a in algos:
            a.actor.W2.copy_(torch.from_numpy(w2))
    sd, plant, dist = ref.plant.state_dim, ref.plant, ref.dist
    X = rng.normal(0.0, 1.0, (n_events, sd))
    Xn = X + rng.normal(0.0, 0.3, (n_events, sd))
    theta = ref.actor(torch.as_tensor(plant.features(X)))
    if ref.labelled:  # H: the state and the state a few ms on; L at u ~ N(theta, sigma^2 I)
        H = np.concatenate([X, X + rng.normal(0.0, 0.05, X.shape)], 1)
        stored = [dist.stored(np.concatenate([dist.density.sample(h, th, rng), h]), th)
                  for h, th in zip(H, theta.numpy(), strict=True)]
        u = np.array([lh for lh, _ in stored])
        logp = np.array([lp for _, lp in stored])
    else:
        u = theta.numpy() + rng.standard_normal(theta.shape) @ dist.L.T
        logp = dist.log_prob(torch.as_tensor(u), theta).numpy()
    logp = logp + rng.normal(0.0, 0.7, n_events)
    r = rng.normal(0.0, 1.0, n_events)
    terminal = rng.random(n_events) < 0.1
    for t in range(n_events):
        tr = Transition(X[t], u[t], float(r[t]), Xn[t], float(logp[t]), bool(terminal[t]), 0)
        for a in algos:
            a.observe(tr)
    return algos


def _weights(algo: IRAWC) -> tuple[np.ndarray, np.ndarray]:
    return algo.actor.get_flat(), algo.critic.get_flat()


def _assert_same(algos: list[IRAWC], start: tuple[np.ndarray, np.ndarray]) -> None:
    """Both backends' weights, statistics and draws agree: each weight to a relative 1e-10, or
    1e-10 of the network's largest where a weight is far smaller than that (a weight that
    cancels to ~1e-7 carries the ulp of the terms it cancelled, ~1e-16 of the others). The
    weights' changes since ``start`` too, to the same 1e-10 of their largest: a step small beside
    its weights (MIMO's actor's, at beta^theta = 1e-5) is compared as such."""
    ref, fast = algos
    for net, w0 in zip(("actor", "critic"), start, strict=True):
        a, b = getattr(ref, net).get_flat(), getattr(fast, net).get_flat()
        np.testing.assert_allclose(b, a, rtol=RTOL, atol=RTOL * np.abs(a).max(), err_msg=net)
        assert np.max(np.abs((b - w0) - (a - w0))) <= RTOL * np.max(np.abs(a - w0)), net
    s, f = ref.step_stats, fast.step_stats
    assert (f.updates, f.clipped) == (s.updates, s.clipped)
    np.testing.assert_allclose([f.sum_abs_td, f.sum_rho], [s.sum_abs_td, s.sum_rho], rtol=RTOL)
    assert ref.total_updates == fast.total_updates
    assert np.array_equal(ref.shuffle._perm, fast.shuffle._perm)
    assert ref.shuffle._pos == fast.shuffle._pos


# (profile, overrides, events in D): the per-sample profile and the minibatched one of each
# plant; SIRAWC with n2 below the events stored, so that D has wrapped (its ring's slots).
CASES = {
    "cartpole-irawc": ("cartpole-irawc", {}, 400),
    "cartpole-sirawc-ring": ("cartpole-sirawc", {"n2": 150}, 400),
    "mimo-irawc": ("mimo-irawc", {"beta_actor": 1e-5}, 400),
    "mimo-sirawc-ring": ("mimo-sirawc", {"n2": 150, "beta_actor": 1e-5}, 400),
    # the lift (7.3): the PD-blend actor with phi = N(theta, 25 I), and with phi^L (6.4)
    "lift-irawc": ("lift-irawc", {}, 400),
    "lift-sirawc-ring": ("lift-sirawc", {"n2": 150}, 400),
    "lift-ilrawc": ("lift-ilrawc", {}, 400),
    "lift-silrawc-ring": ("lift-silrawc", {"n2": 150}, 400),
}
# MIMO's beta^theta = 1e-6 (Table 7.10) moves theta by 0.03 % here; 1e-5 by 0.3 %. (At 1e-3 theta
# leaves the stored actions' support, sqrt(C) = 0.05, within a hundred steps: rho ~ e^-100.)


@pytest.mark.parametrize("minibatch", [1, 8])
@pytest.mark.parametrize("case", sorted(CASES))
def test_weights_equal_after_updates(case, minibatch):
    profile, over, n_events = CASES[case]
    algos = _pair(profile, n_events, minibatch=minibatch, **over)
    start = _weights(algos[0])
    if "ring" in case:
        assert algos[1].db._oldest > 0 and len(algos[1].db) == over["n2"]  # wrapped
    for n in (100, 33, 64, 1):  # 33 = 4 x 8 + 1: a last minibatch of one, as 1 is
        for a in algos:
            a.update(n)
        _assert_same(algos, start)


@pytest.mark.parametrize("minibatch", [1, 8])
def test_G_active_on_both_sides_of_the_box(minibatch):
    """A box of theta far narrower than the actor's outputs, so that G of (7.1) replaces the
    step of many samples with at least c below the box and at most -c above it."""
    algos = _pair("cartpole-irawc", 300, minibatch=minibatch, theta_low=-0.05,
                  theta_high=0.05, beta_actor=0.01)
    ref, start = algos[0], _weights(algos[0])
    theta = ref.actor(torch.as_tensor(ref.plant.features(ref.db.view().x.astype(np.float64))))
    assert (theta < -0.05).any() and (theta > 0.05).any()
    for n in (150, 73):
        for a in algos:
            a.update(n)
        _assert_same(algos, start)


@pytest.mark.parametrize("minibatch", [1, 8])
def test_full_covariance_C(minibatch):
    """phi = N(theta, C) with a non-diagonal C on MIMO's 2-d actions: the kernel takes C^-1
    and ln of the normaliser from NormalDistribution."""
    algos = _pair("mimo-irawc", 300, minibatch=minibatch, beta_actor=1e-5)
    start = _weights(algos[0])
    C = [[0.004, 0.0015], [0.0015, 0.003]]
    for a in algos:
        a.dist = NormalDistribution(C, 2)
    for n in (120, 41):
        for a in algos:
            a.update(n)
        _assert_same(algos, start)


@njit(cache=True)
def _atan_all(x: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = atan(x[i])
    return out


def test_kernel_arctan_within_an_ulp_or_two():
    rng = np.random.default_rng(0)
    cuts = [0.66, np.tan(3 * np.pi / 8)]  # the range reductions' edges
    x = np.concatenate([rng.normal(0.0, s, 20_000) for s in (1e-8, 0.1, 1.0, 3.0, 1e3, 1e12)]
                       + [np.nextafter(cuts, s * np.inf) for s in (-1, 1)]
                       + [cuts, np.negative(cuts), [0.0, -0.0, np.inf, -np.inf]])
    got, want = _atan_all(x), np.arctan(x)
    assert np.all(np.abs(got - want) <= 2 * np.spacing(np.abs(want)))
    assert np.array_equal(np.signbit(got), np.signbit(want))
    assert np.isnan(_atan_all(np.array([np.nan]))[0])


LOCKSTEP = {  # a minibatched IRAWC, the per-sample SIRAWC over a ring that wraps, MIMO's 2-d u,
    "cartpole-irawc": {},  # and the lift's labelled ILRAWC (PD-blend actor, phi^L)
    "cartpole-sirawc": {"algorithm.n2": 100},
    "mimo-irawc": {},
    "lift-ilrawc": {},
}


@pytest.mark.parametrize("profile", sorted(LOCKSTEP))
def test_lockstep_runs_agree(profile):
    runs = []
    for backend in ("torch", "numba"):
        cfg = build_config(profile, {"algorithm.backend": backend, **LOCKSTEP[profile]})
        runs.append(run_lockstep(cfg, keep_transitions=True, max_steps=300))
    ref, fast = runs
    assert [t.steps for t in fast.trials] == [t.steps for t in ref.trials]
    assert fast.algorithm.total_updates == ref.algorithm.total_updates > 1000
    for field in ("x", "u", "r", "x_next", "logphi"):
        a = np.array([np.atleast_1d(getattr(t, field)) for t in ref.transitions], dtype=float)
        b = np.array([np.atleast_1d(getattr(t, field)) for t in fast.transitions], dtype=float)
        np.testing.assert_allclose(b, a, rtol=1e-8, atol=1e-12, err_msg=field)
    assert [t.terminal for t in fast.transitions] == [t.terminal for t in ref.transitions]
    for net in ("actor", "critic"):
        np.testing.assert_allclose(getattr(fast.algorithm, net).get_flat(),
                                   getattr(ref.algorithm, net).get_flat(), rtol=1e-8, atol=1e-12)


def test_every_profile_of_these_algorithms_runs_numba():
    for plant in ("cartpole", "mimo"):
        for name in ("irawc", "sirawc"):
            assert build_config(f"{plant}-{name}").algorithm.backend == "numba"
    for name in ("irawc", "sirawc", "ilrawc", "silrawc"):
        assert build_config(f"lift-{name}").algorithm.backend == "numba"


@pytest.mark.parametrize("profile, over", [
    ("cartpole-irawc", {"distribution.kind": "lognormal", "distribution.sigma": 0.5}),
    ("cartpole-sirawc", {"distribution.kind": "finite", "distribution.theta_bound": 3.0,
                         "distribution.controls": [-10.0, 0.0, 10.0]}),
])
def test_numba_without_a_kernel_is_an_error_at_construction(profile, over):
    cfg = build_config(profile, {"algorithm.backend": "numba", **over})
    with pytest.raises(ConfigError, match=r"algorithm\.backend"):
        make_algorithm(cfg, build_plant(cfg), 0)
