"""Narendra's MIMO: Appendix B.3 plant, section 7.4 control scaling, features, reward and trials.

A discrete-time plant with outputs ``z = [z1, z2, z3]`` and control stimuli ``a = [a1, a2]``
that must make ``z1``, ``z2`` follow a stochastic reference ``z^d`` known one step ahead.

Time indexing (7.4.1, B.3). The observation at step ``t`` is the thesis's state

    x_t = [z_{t,1}, z_{t,2}, z_{t,3}, z^d_{t+1,1}, z^d_{t+1,2}]      (state_dim 5)

(``features`` returns ``x_t / 2``, 7.4.1). The action ``u_t`` moves the plant to ``z_{t+1}``
and the reward compares ``z_{t+1}`` with the ``z^d_{t+1}`` the controller saw in ``x_t``; then
the next reference value ``z^d_{t+2}`` is drawn for ``x_{t+1}``.

Choices where the thesis is silent (spec-deviations 10, documented in the code below):
- the initial reference phases ``k_{0,j}`` are 0 by default (``k0``): 7.4.2 starts every trial
  "with all the state variables equal to zero", and ``k_0 = 0`` gives ``z^d_0 = 0 = z_0``;
  ``random_phase=True`` draws ``k_{0,j} ~ U(0, P_j)`` instead (``P = (50, 60)``, the periods);
- the normalised action is clipped to ``[-1, 1]^2`` before the scaling ``a1 = 0.8 u1``,
  ``a2 = 0.3 u2`` (``clip_action``), as the cart-pole clips its force (7.2.2): the reward's
  ``-0.1 max(|u_j| - 1, 0)`` then prices exactly the part of ``u`` that has no effect;
- the control period ``dt`` (0.1 s, the cart-pole's) is ours: the plant is discrete-time;
- no state is unacceptable (B.3 defines none): ``terminated`` is always False and every trial
  is truncated after 200 steps (7.4.2).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ConfigDict

from irl.core.kernels.plants import MIMO_OUT, mimo_step
from irl.core.plants.base import Plant, StepResult

# Section 7.4.2: discount and the box of theta kept by G_j(g, theta) (g_j inside [-1, 1],
# max{g_j, 0.1} below it, min{g_j, -0.1} above it): profiles map these onto AlgorithmConfig's
# gamma, theta_low, theta_high and g_c (the "c" of G in (7.1)).
GAMMA = 0.8
THETA_LOW = -1.0
THETA_HIGH = 1.0
G_C = 0.1
TRIAL_STEPS = 200  # 7.4.2

# Table 7.10 as printed (blank cells omitted). The exploration variance of N(theta, .) is not
# given for the MIMO: a profile has to choose it.
TABLE_7_10: dict[str, dict[str, float]] = {
    "rawc": {"M_theta": 40, "M_V": 80, "beta_theta": 3e-6, "beta_V": 3e-2},
    "rawc_lambda": {"M_theta": 40, "M_V": 80, "beta_theta": 3e-6, "beta_V": 3e-2, "lambda": 0.5},
    "sirawc": {"M_theta": 40, "M_V": 80, "beta_theta": 1e-6, "beta_V": 1e-2,
               "n_inf": 10, "n1": 0.25, "n2": 2000},
    "sirawc_lambda": {"M_theta": 40, "M_V": 80, "beta_theta": 1e-6, "beta_V": 1e-2,
                      "lambda": 0.5, "n_inf": 10, "n1": 0.25, "n2": 2000},
    "irawc": {"M_theta": 40, "M_V": 80, "beta_theta": 1e-6, "beta_V": 1e-2,
              "n_inf": 500, "n1": 0.25},
    "irawc_lambda": {"M_theta": 40, "M_V": 80, "beta_theta": 1e-6, "beta_V": 1e-2,
                     "lambda": 0.5, "n_inf": 500, "n1": 0.25},
}

ALPHA_NAMES = tuple(f"alpha{i}" for i in range(1, 14))
REFERENCE_PERIODS = (50.0, 60.0)  # of z^d_1 (sin pi k/25 + sin pi k/5), z^d_2 (pi k/15, pi k/10)


@dataclass(frozen=True)
class MIMOParams:
    # Validated as a config field (core/config.py): an unknown parameter is an error.
    __pydantic_config__ = ConfigDict(extra="forbid")

    # B.3 table of parameters.
    alpha1: float = 0.9
    alpha2: float = 1.0
    alpha3: float = 2.0
    alpha4: float = 1.5
    alpha5: float = 1.0
    alpha6: float = 2.0
    alpha7: float = 1.0
    alpha8: float = 1.0
    alpha9: float = 4.0
    alpha10: float = 1.0
    alpha11: float = 3.0
    alpha12: float = 1.0
    alpha13: float = 2.0
    a_scale: tuple[float, float] = (0.8, 0.3)  # a_j = a_scale_j u_j (7.4.1)
    clip_action: bool = True  # clip u to [-1, 1]^2 before scaling (our reading, see module doc)
    penalty: float = 0.1  # weight of max{|u_j| - 1, 0} in the reward (7.4.2)
    # xi_{t,j} ~ U(0, 2) (B.3); True: xi = 1, the verification reference of B.3 / 7.4.3.
    deterministic_reference: bool = False
    k0: tuple[float, float] = (0.0, 0.0)  # initial phases k_{0,j} (spec-deviations 10: our choice)
    random_phase: bool = False  # draw k_{0,j} ~ U(0, REFERENCE_PERIODS_j) at every reset instead
    dt: float = 0.1  # control period, s of plant time (spec-deviations 10: ours)
    trial_steps: int = TRIAL_STEPS
    feature_scale: float = 2.0  # the approximators' inputs x / feature_scale (7.4.1: x / 2)

    def __post_init__(self) -> None:
        if not self.dt > 0 or self.trial_steps < 1:
            raise ValueError(f"need dt > 0 and trial_steps >= 1, got {self.dt}, {self.trial_steps}")
        if not self.feature_scale > 0:
            raise ValueError(f"need feature_scale > 0, got {self.feature_scale}")

    @property
    def alphas(self) -> np.ndarray:
        """alpha_1..alpha_13 as an array (index 0 is alpha_1)."""
        return np.array([getattr(self, n) for n in ALPHA_NAMES])

    def with_alphas(self, alphas: np.ndarray | list[float]) -> MIMOParams:
        if len(alphas) != len(ALPHA_NAMES):
            raise ValueError(f"need {len(ALPHA_NAMES)} alphas, got {len(alphas)}")
        return dataclasses.replace(self, **dict(zip(ALPHA_NAMES, map(float, alphas), strict=True)))

    def perturbed(self, rng: np.random.Generator, rel: float = 0.2) -> MIMOParams:
        """Each alpha times an independent U(1 - rel, 1 + rel): the +-20 % mismatch of the
        robustness study in 7.4.3 (after [32])."""
        return self.with_alphas(self.alphas * rng.uniform(1.0 - rel, 1.0 + rel, len(ALPHA_NAMES)))


def _motion(z1, z2, z3, a1, a2, p: MIMOParams, sin):
    """The B.3 equations on floats (sin = math.sin) or broadcast arrays (sin = np.sin)."""
    n1 = (
        p.alpha1 * z1 * sin(p.alpha2 * z2)
        + (p.alpha3 + p.alpha4 * z1 * a1 / (1.0 + z1 * z1 * a1 * a1)) * a1
        + (p.alpha5 * z1 + p.alpha6 * z1 / (1.0 + z1 * z1)) * a2
    )
    n2 = z3 * (p.alpha7 + p.alpha8 * sin(p.alpha9 * z3)) + p.alpha10 * z3 / (1.0 + z3 * z3)
    n3 = (p.alpha11 + p.alpha12 * sin(p.alpha13 * z1)) * a2
    return n1, n2, n3


def dynamics(z: np.ndarray, a: np.ndarray, p: MIMOParams) -> np.ndarray:
    """One step of the B.3 motion equations: z_{t-1} and a_t -> z_t.

    ``z`` ``(..., 3)`` and ``a`` ``(..., 2)`` may be batches that broadcast (the model-based
    reference controller of tools/evaluate.py searches candidate controls so); one state and
    one control, the plant's step, take a path on Python floats, 5 times faster.
    """
    z, a = np.asarray(z, dtype=float), np.asarray(a, dtype=float)
    if z.ndim == 1 and a.ndim == 1:
        return np.array(_motion(*map(float, z), *map(float, a), p, math.sin))
    n = _motion(z[..., 0], z[..., 1], z[..., 2], a[..., 0], a[..., 1], p, np.sin)
    return np.stack(np.broadcast_arrays(*n), axis=-1)


def reference(k: np.ndarray) -> np.ndarray:
    """z^d_{t,1}, z^d_{t,2} from the phases k_{t,1}, k_{t,2} (B.3, 7.4.2)."""
    k1, k2 = float(k[0]), float(k[1])
    return np.array([
        0.75 * math.sin(math.pi * k1 / 25.0) + 0.75 * math.sin(math.pi * k1 / 5.0),
        0.75 * math.sin(math.pi * k2 / 15.0) + 0.75 * math.sin(math.pi * k2 / 10.0),
    ])


class NarendraMIMO(Plant):
    """Gymnasium-style Narendra's MIMO with the thesis's 200-step trials (7.4.2)."""

    name = "mimo"
    state_dim = 5
    action_dim = 2
    feature_dim = 5
    # u ~ N(theta, .) with theta kept near [-1, 1] by G; far beyond that is a malformed action.
    action_limit = 100.0
    action_bounds = (-1.0, 1.0)  # the normalised cube of 7.4.1 (the gym wrapper's Box)

    # step() runs core/kernels/plants.mimo_step, its reference branch compiled (bit for bit the
    # same arithmetic); False runs the reference branch, which the tests compare the kernel
    # with (tests/test_kernels_plants.py). Not a config field: no run differs.
    compiled: bool = True

    def __init__(self, params: MIMOParams | None = None) -> None:
        super().__init__()
        self.p = params or MIMOParams()
        self.dt = self.p.dt
        self.z = np.zeros(3)
        self.k = np.zeros(2)  # k_{t+1}: the phases of the reference in the current obs
        self.t = 0
        # the kernel's constant arguments, as one compiled specialisation
        self._kargs = (self.p.alphas, np.asarray(self.p.a_scale, dtype=np.float64),
                       bool(self.p.clip_action), float(self.p.penalty))
        if self.compiled:  # compile (or load from numba's cache) now, not in a timed period
            mimo_step(self.z, np.zeros(2), self.k, np.ones(2), *self._kargs, np.empty(MIMO_OUT))

    def _xi(self) -> np.ndarray:
        if self.p.deterministic_reference:
            return np.ones(2)
        return self.np_random.uniform(0.0, 2.0, 2)

    def _obs(self) -> np.ndarray:
        return np.concatenate([self.z, reference(self.k)])

    def reset(self, *, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        if self.p.random_phase:
            k0 = self.np_random.uniform(0.0, REFERENCE_PERIODS)
        else:
            k0 = np.array(self.p.k0, dtype=float)
        self.z = np.zeros(3)  # 7.4.2: trials begin with all the state variables equal to zero
        self.k = k0 + self._xi()  # k_1: x_0 carries z^d_1
        self.t = 0
        return self._obs(), {"trial_steps": self.p.trial_steps, "k": self.k.copy(), "k0": k0}

    def control(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Normalised action u -> (u as applied, control stimuli a) (7.4.1)."""
        applied = np.clip(u, -1.0, 1.0) if self.p.clip_action else u
        return applied, applied * np.asarray(self.p.a_scale)

    def step(self, action: np.ndarray) -> StepResult:
        u = np.ascontiguousarray(action, dtype=np.float64).reshape(-1)
        if u.shape != (self.action_dim,):
            raise ValueError(f"action must have {self.action_dim} values, got shape {u.shape}")
        if self.compiled:
            # The branch below in one compiled call. xi is the step's only draw, so drawing it
            # before the arithmetic leaves the plant's random stream as it is.
            xi = self._xi()
            out = np.empty(MIMO_OUT)  # fresh each step: obs, state and info are views of it
            r = mimo_step(np.asarray(self.z, dtype=np.float64), u,
                          np.asarray(self.k, dtype=np.float64), xi, *self._kargs, out)
            obs, self.z, applied, a = out[0:5], out[5:8], out[8:10], out[10:12]
            target, self.k = out[12:14], out[14:16]
        else:
            applied, a = self.control(u)
            target = reference(self.k)  # z^d_{t+1}, shown to the controller in x_t
            self.z = dynamics(self.z, a, self.p)
            r = self.reward(u, self.z, target)
            self.k = self.k + self._xi()  # k_{t+2} for x_{t+1}
            obs = self._obs()
        self.t += 1
        truncated = self.t >= self.p.trial_steps
        info = {"u_applied": applied, "applied": applied, "a": a, "reference": target,
                "k": self.k.copy()}
        return StepResult(obs, r, False, truncated, info)

    def reward(self, u: np.ndarray, z_next: np.ndarray, target: np.ndarray) -> float:
        """r_{t+1} of 7.4.2: squared tracking errors of z1, z2 and the excess of |u_j| over 1."""
        err = z_next[:2] - target
        excess = np.maximum(np.abs(u) - 1.0, 0.0)
        return float(-np.sum(err * err) - self.p.penalty * np.sum(excess))

    def safe_action(self) -> np.ndarray:
        """Zero control, a = 0: then z3 = 0 at once, z2 = 0 a step later and z1 = alpha1 z1
        sin(alpha2 * 0) = 0 the step after, so the plant comes to rest at the origin, the
        centre of the reference's range, in three steps, for any alphas."""
        return np.zeros(self.action_dim)

    def features(self, states: np.ndarray) -> np.ndarray:
        """x_t / 2 (7.4.1), or another ``feature_scale`` (a reading scanned in docs/results.md)."""
        return np.asarray(states, dtype=float) / self.p.feature_scale
