"""IRAWC(lambda) and SIRAWC(lambda) on the numba backend (core/kernels/irawc_lambda.py) against
the torch reference (core/algorithms/irawc_lambda.py): the same weights after the same internal
loop on the same draws, minibatch 1 and 32, cart-pole and MIMO (2-d actions), a wrapped ring;
a short lockstep run; a checkpoint continuing bit for bit; and the lift's PD-blend actor with
phi = N(theta, C) and with the labelled family's phi^L (6.4) the same way."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from irl.core.algorithms import Algorithm, Transition, make_algorithm
from irl.core.algorithms.estimators import rho_and_grad_coef
from irl.core.algorithms.irawc_lambda import IRAWCLambda
from irl.core.blend_policy import BlendPDPolicy
from irl.core.config import ConfigError, algorithm_config
from irl.core.plants import build_plant
from irl.core.runner import run_lockstep
from irl.tools.profiles import build_config

RTOL = 1e-10


def _fill(algos: list[Algorithm], n: int, seed: int = 1) -> None:
    """The same n fives into every algorithm: trials of 80 steps (a time-out ends each), 2 %
    terminal, 2 % a step the learner never saw (the next x is not x'); u drawn from phi at the
    initial theta = 0 (the actor's output layer starts at zero) and ln phi_t off by noise, so
    that rho spreads over (0, b], some clipped at b, and some lambdas of (6.15) fall below
    lambda_max."""
    rng = np.random.default_rng(seed)
    algo = algos[0]
    dist, dim, m = algo.dist, algo.plant.state_dim, algo.plant.action_dim
    trial, x = 0, rng.normal(size=dim)
    for t in range(n):
        u = dist.sample(np.zeros(m), rng)
        logp = float(dist.log_prob(torch.as_tensor(u[None]), torch.zeros(1, m))[0])
        x_next = x + 0.2 * rng.normal(size=dim)
        terminal = bool(rng.random() < 0.02)
        tr = Transition(x, u, float(rng.normal()), x_next, logp + rng.normal(0.0, 0.7),
                        terminal, trial)
        for a in algos:
            a.observe(tr)
        x = rng.normal(size=dim) if rng.random() < 0.02 else x_next
        if terminal or (t + 1) % 80 == 0:
            trial, x = trial + 1, rng.normal(size=dim)


def _pair(profile: str, **overrides) -> tuple[IRAWCLambda, IRAWCLambda]:
    """The torch and the numba algorithm of one profile, same seed, same database."""
    out = []
    for backend in ("torch", "numba"):
        cfg = build_config(profile, {"algorithm.backend": backend, **overrides})
        out.append(make_algorithm(cfg, build_plant(cfg), 5))
    _fill(out, 1500)
    return out[0], out[1]


def _assert_same_learning(t: IRAWCLambda, nb: IRAWCLambda, w0: dict[str, np.ndarray]) -> None:
    for net in ("actor", "critic"):
        wt, wn = getattr(t, net).get_flat(), getattr(nb, net).get_flat()
        # Norm-wise: a weight near zero is a cancelled sum of terms of the vector's scale, and
        # the kernel's summation order differs from torch's (the MIMO profiles' N(0, 1) initial
        # weights gave 4.08432793923e-05 against ...40688e-05, 1e-14 apart, 3.6e-10 relative).
        np.testing.assert_allclose(wn, wt, rtol=RTOL, atol=RTOL * np.abs(wt).max(), err_msg=net)
        # the steps themselves (MIMO's actor moves by 1e-6 of its weights: check the move)
        step = wt - w0[net]
        assert np.abs(step).max() > 0, net
        np.testing.assert_allclose(wn - w0[net], step, rtol=1e-8,
                                   atol=1e-10 * np.abs(step).max(), err_msg=net)
    st, sn = t.step_stats, nb.step_stats
    assert (sn.updates, sn.clipped) == (st.updates, st.clipped)
    np.testing.assert_allclose([sn.sum_abs_td, sn.sum_rho], [st.sum_abs_td, st.sum_rho],
                               rtol=RTOL, atol=1e-300)


@pytest.mark.parametrize("minibatch", [1, 32])
@pytest.mark.parametrize(("profile", "overrides"), [
    ("cartpole-irawc-lambda", {}),
    ("cartpole-sirawc-lambda", {"algorithm.n2": 500}),  # the ring wraps three times
    ("mimo-irawc-lambda", {}),
    ("mimo-sirawc-lambda", {"algorithm.n2": 500}),
])
def test_the_kernel_learns_as_the_torch_internal_loop(profile, overrides, minibatch):
    t, nb = _pair(profile, **{"algorithm.minibatch": minibatch, **overrides})
    w0 = {net: getattr(t, net).get_flat() for net in ("actor", "critic")}
    for n in (200, 7, 193):  # a last minibatch shorter than the others
        assert t.update(n) == nb.update(n) == n
    _assert_same_learning(t, nb, w0)
    # the draws stayed in step: the Generators are in the same state
    assert t.rng.bit_generator.state == nb.rng.bit_generator.state


def test_the_draws_reach_deep_chains_clipped_rhos_and_short_lambdas():
    """The data of the test above exercises what the kernel branches on: deep chains and
    none, terminal events, ratios clipped at b, recursions stopped by a lambda of (6.15) below
    lambda_max (with lambda_max every xi < 1 passes, so only those stop before the depth)."""
    t, _ = _pair("cartpole-irawc-lambda")
    s = t._gathered(t.shuffle.take(1000, len(t.db)))
    assert s.chains.depth.max() >= 4 and (s.chains.depth == 0).sum() > 300
    assert t.db.view().terminal.sum() > 10
    V = t.critic(s.X)[:, 0]
    rho, coef = rho_and_grad_coef(t.dist.log_prob(s.u, t.actor(s.X)), s.logp_old, t.a.rho_b)
    assert (coef == 0).sum() > 10
    _d, levels = t._chain(V, rho, s.chains)
    assert (levels < s.chains.depth + 1).sum() > 10


@pytest.mark.parametrize(("profile", "steps"), [
    ("cartpole-irawc-lambda", 300),
    ("cartpole-sirawc-lambda", 200),  # its minibatch of one is slow on torch
    ("mimo-irawc-lambda", 300),
])
def test_a_lockstep_run_is_the_same_on_both_backends(profile, steps):
    t, nb = (run_lockstep(build_config(profile, {"seed": 2, "algorithm.backend": b}),
                          keep_transitions=True, max_steps=steps) for b in ("torch", "numba"))
    assert [r.steps for r in nb.trials] == [r.steps for r in t.trials]
    assert len(nb.transitions) == len(t.transitions) == steps
    for a, b in zip(t.transitions, nb.transitions, strict=True):
        assert (b.terminal, b.trial) == (a.terminal, a.trial)
        for f in ("x", "u", "x_next"):
            np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=1e-8, atol=1e-12)
        np.testing.assert_allclose([b.r, b.logphi], [a.r, a.logphi], rtol=1e-8, atol=1e-12)
    assert nb.algorithm.total_updates == t.algorithm.total_updates > 1000


def test_a_numba_checkpoint_continues_bit_for_bit():
    """The slot features are not in the state: a loaded algorithm computes them again."""
    cfg = build_config("mimo-sirawc-lambda", {"algorithm.n2": 300, "algorithm.minibatch": 5})
    cfg_c = build_config("cartpole-irawc-lambda", {"algorithm.minibatch": 1})
    for c in (cfg, cfg_c):
        plant = build_plant(c)
        a = make_algorithm(c, plant, 4)
        _fill([a], 700)
        a.update(100)
        b = make_algorithm(c, plant, 9)
        b.load_state_dict(a.state_dict())
        for _ in range(3):
            assert a.update(50) == b.update(50)
        for net in ("actor", "critic"):
            np.testing.assert_array_equal(getattr(b, net).get_flat(), getattr(a, net).get_flat())


def test_defaults_and_what_the_kernel_does_not_take():
    for name in ("irawc_lambda", "sirawc_lambda", "ilrawc_lambda", "silrawc_lambda"):
        assert algorithm_config(name).backend == "numba", name
    for member in ("irawc", "sirawc", "ilrawc", "silrawc"):  # the lift's profiles take it
        assert build_config(f"lift-{member}-lambda").algorithm.backend == "numba", member
    # phi of another kind than N(theta, C) (or phi^L): an error, not a fall back to torch
    cfg = build_config("cartpole-irawc-lambda", {
        "distribution": {"kind": "lognormal", "sigma": 0.5}})
    with pytest.raises(ConfigError, match="backend"):
        make_algorithm(cfg, build_plant(cfg), 0)


def _lift_pair(profile: str, n_events: int, **over) -> tuple[IRAWCLambda, IRAWCLambda]:
    """The lift profile's algorithm on each backend (same seed), the PD blend's 39 gains moved
    off their initial values, and the same n_events fives in D: trajectories (x of each step
    the x' of the one before; trials of 40 steps, 3 % terminal, 3 % a step the learner never
    saw), u ~ N(theta(x), C) at those gains (the labelled family: [L, H] with L the PD law's
    torques at u and H the state and the state a few ms on, as core/labels.PDLabelDensity
    samples), ln phi_t off by N(0, 0.7): rho spreads around 1 and is clipped at b for some."""
    algos = []
    for backend in ("torch", "numba"):
        cfg = build_config(profile, {"algorithm.backend": backend,
                                     **{f"algorithm.{k}": v for k, v in over.items()}})
        algos.append(make_algorithm(cfg, build_plant(cfg), 3))
    ref = algos[0]
    assert isinstance(ref.actor, BlendPDPolicy)
    rng = np.random.default_rng(11)
    moved = ref.actor.get_flat() + rng.normal(0.0, 5.0, ref.actor.n_params)
    for a in algos:
        a.actor.set_flat(moved)
    plant, dist, sd = ref.plant, ref.dist, ref.plant.state_dim
    trial, x = 0, rng.normal(0.0, 1.0, sd)
    for t in range(n_events):
        x_next = x + rng.normal(0.0, 0.3, sd)
        theta = ref.actor(torch.as_tensor(plant.features(x[None])))
        if ref.labelled:
            h = np.concatenate([x, x + rng.normal(0.0, 0.05, sd)])
            u, logp = dist.stored(np.concatenate([dist.density.sample(h, theta.numpy()[0], rng),
                                                  h]), theta.numpy()[0])
        else:
            u = theta.numpy()[0] + dist.L @ rng.standard_normal(theta.shape[1])
            logp = float(dist.log_prob(torch.as_tensor(u[None]), theta)[0])
        terminal = bool(rng.random() < 0.03)
        tr = Transition(x, np.asarray(u), float(rng.normal()), x_next,
                        logp + rng.normal(0.0, 0.7), terminal, trial)
        for a in algos:
            a.observe(tr)
        x = rng.normal(0.0, 1.0, sd) if rng.random() < 0.03 else x_next
        if terminal or (t + 1) % 40 == 0:
            trial, x = trial + 1, rng.normal(0.0, 1.0, sd)
    return algos[0], algos[1]


@pytest.mark.parametrize("minibatch", [1, 8])
@pytest.mark.parametrize(("profile", "overrides"), [
    ("lift-irawc-lambda", {}),
    ("lift-sirawc-lambda", {"n2": 150}),  # the ring wraps
    ("lift-ilrawc-lambda", {}),  # phi^L of 6.4
    ("lift-silrawc-lambda", {"n2": 150}),
])
def test_the_lift_kernel_learns_as_the_torch_internal_loop(profile, overrides, minibatch):
    t, nb = _lift_pair(profile, 400, minibatch=minibatch, **overrides)
    if "n2" in overrides:
        assert nb.db._oldest > 0 and len(nb.db) == overrides["n2"]  # wrapped
    # the draws follow chains: some go deeper than level 0 (both algorithms draw these, so
    # that their Generators and reshufflers stay in step)
    for a in (t, nb):
        s = a._gathered(a.shuffle.take(300, len(a.db)))
    assert s.chains.depth.max() >= 3 and (s.chains.depth == 0).sum() > 30
    w0 = {net: getattr(t, net).get_flat() for net in ("actor", "critic")}
    for n in (100, 33, 64, 1):  # 33 = 4 x 8 + 1: a last minibatch of one, as 1 is
        assert t.update(n) == nb.update(n) == n
    _assert_same_learning(t, nb, w0)
    assert t.rng.bit_generator.state == nb.rng.bit_generator.state


def test_a_lift_lockstep_run_is_the_same_on_both_backends():
    """ILRAWC(lambda) on the lift through the runner: the same trials and transitions."""
    t, nb = (run_lockstep(build_config("lift-ilrawc-lambda", {"seed": 2,
                                                             "algorithm.backend": b}),
                          keep_transitions=True, max_steps=120) for b in ("torch", "numba"))
    assert [r.steps for r in nb.trials] == [r.steps for r in t.trials]
    for a, b in zip(t.transitions, nb.transitions, strict=True):
        assert (b.terminal, b.trial) == (a.terminal, a.trial)
        for f in ("x", "u", "x_next"):
            np.testing.assert_allclose(getattr(b, f), getattr(a, f), rtol=1e-8, atol=1e-10)
    assert nb.algorithm.total_updates == t.algorithm.total_updates > 1000
