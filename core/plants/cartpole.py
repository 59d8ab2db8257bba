"""Cart-Pole Swing-Up: Appendix B.1 dynamics, section 7.2 control, reward and trials.

State ``[z, z_dot, omega, omega_dot]``; ``cos(omega) = 1`` is the pole upright (spec-deviations 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ConfigDict

from irl.core.kernels.plants import CARTPOLE_PARAMS, cartpole_features, cartpole_integrate
from irl.core.plants.base import Plant, StepResult


@dataclass(frozen=True)
class CartPoleParams:
    # Validated as a config field (core/config.py): an unknown parameter is an error.
    __pydantic_config__ = ConfigDict(extra="forbid")

    g: float = 9.81
    m_c: float = 1.0  # cart mass
    m_p: float = 0.1  # pole mass
    l: float = 0.5  # pole half-length  # noqa: E741
    mu_c: float = 0.0005  # cart-track friction
    mu_p: float = 0.000002  # pole-cart friction
    z_max: float = 2.4  # acceptable iff |z| <= z_max
    f_max: float = 10.0  # force clipped to [-f_max, f_max] (7.2.1)
    dt: float = 0.1  # control period (7.2.1)
    substeps: int = 50  # RK4 sub-steps per period; see tests/test_cartpole.py for the 1e-6 bound
    mean_trial_s: float = 20.0  # trial length ~ Exp(mean 20 s) (7.2.2)

    def __post_init__(self) -> None:
        if self.substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {self.substeps}")
        for f in ("m_c", "m_p", "l", "z_max", "f_max", "dt", "mean_trial_s"):
            if not getattr(self, f) > 0:
                raise ValueError(f"{f} must be positive, got {getattr(self, f)}")


def derivatives(s: tuple[float, float, float, float], F: float, p: CartPoleParams, sgn_zd: int):
    """Appendix B.1 equations of motion with the pole-friction sign corrected (spec-deviations 1).

    ``sgn_zd`` is sgn(z_dot), passed in so that each integration segment sees a smooth ODE.
    """
    _z, zd, w, wd = s
    sin_w, cos_w = math.sin(w), math.cos(w)
    mass = p.m_c + p.m_p
    inner = (-F - p.m_p * p.l * wd * wd * sin_w + p.mu_c * sgn_zd) / mass
    wdd = (inner * cos_w + p.g * sin_w - p.mu_p * wd / (p.m_p * p.l)) / (
        p.l * (4.0 / 3.0 - p.m_p * cos_w * cos_w / mass)
    )
    zdd = (F + p.m_p * p.l * (wd * wd * sin_w - wdd * cos_w) - p.mu_c * sgn_zd) / mass
    return zd, zdd, wd, wdd


def friction_sign(s: tuple[float, float, float, float], F: float, p: CartPoleParams) -> int:
    """sgn(z_dot); at rest, the direction the cart is about to move (so friction opposes it)."""
    if s[1] != 0.0:
        return 1 if s[1] > 0.0 else -1
    zdd = derivatives(s, F, p, 0)[1]
    return (zdd > 0.0) - (zdd < 0.0)


def _rk4(s, F: float, p: CartPoleParams, sg: int, h: float):
    z, zd, w, wd = s
    a1, b1, c1, d1 = derivatives(s, F, p, sg)
    a2, b2, c2, d2 = derivatives(
        (z + 0.5 * h * a1, zd + 0.5 * h * b1, w + 0.5 * h * c1, wd + 0.5 * h * d1), F, p, sg
    )
    a3, b3, c3, d3 = derivatives(
        (z + 0.5 * h * a2, zd + 0.5 * h * b2, w + 0.5 * h * c2, wd + 0.5 * h * d2), F, p, sg
    )
    a4, b4, c4, d4 = derivatives((z + h * a3, zd + h * b3, w + h * c3, wd + h * d3), F, p, sg)
    return (
        z + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
        zd + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
        w + h / 6.0 * (c1 + 2.0 * c2 + 2.0 * c3 + c4),
        wd + h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4),
    )


def integrate(state: np.ndarray, F: float, p: CartPoleParams, substeps: int | None = None):
    """RK4 over one control period with a constant force (zero-order hold).

    Cart friction ``mu_c sgn(z_dot)`` is discontinuous where the cart reverses; a fixed-step
    method stepping across it is only first-order accurate there. So each sub-step that sees
    z_dot change sign is split at the reversal, located by bisection, and the two smooth
    pieces are integrated separately: the scheme stays fourth-order.
    """
    n = p.substeps if substeps is None else substeps
    h = p.dt / n
    F = float(F)
    s = tuple(float(v) for v in state)
    for _ in range(n):
        left, reversals = h, 0
        while left > 0.0:
            # More than two reversals in one sub-step means the cart sticks (|net force| <
            # friction): integrate the rest without friction rather than chatter forever.
            sg = friction_sign(s, F, p) if reversals <= 2 else 0
            new = _rk4(s, F, p, sg, left)
            if sg == 0 or new[1] * sg > 0.0:
                s, left = new, 0.0
                continue
            lo, hi = 0.0, left  # z_dot has the sign sg at lo and not at hi
            while hi - lo > 1e-14:
                mid = 0.5 * (lo + hi)
                if _rk4(s, F, p, sg, mid)[1] * sg > 0.0:
                    lo = mid
                else:
                    hi = mid
            s = _rk4(s, F, p, sg, hi)
            s = (s[0], 0.0, s[2], s[3])  # the reversal instant: z_dot = 0 up to ~1e-14
            left -= hi
            reversals += 1
    return np.array(s)


class CartPoleSwingUp(Plant):
    """Gymnasium-style Cart-Pole Swing-Up with the thesis's trial protocol (7.2.2)."""

    name = "cartpole"
    state_dim = 4
    action_dim = 1
    feature_dim = 5
    # u ~ N(theta, 4) with theta kept near [-10, 10] by G never comes near this.
    action_limit = 1000.0

    # Assumed standard deviations of the approximators' inputs (7.2.1).
    FEATURE_SCALE = np.array([2.0, 3.0, 0.8, 0.8, 4.0])

    # step() integrates with core/kernels/plants.cartpole_integrate, integrate() above compiled
    # (bit for bit the same arithmetic); False runs integrate() itself, the reference the tests
    # compare the kernel with (tests/test_kernels_plants.py). Not a config field: no run differs.
    compiled: bool = True

    def __init__(self, params: CartPoleParams | None = None) -> None:
        super().__init__()
        self.p = params or CartPoleParams()
        self.dt = self.p.dt
        self.state = np.zeros(4)
        self.steps_left = 0
        self._prm = np.array([getattr(self.p, f) for f in CARTPOLE_PARAMS])
        if self.compiled:  # compile (or load from numba's cache) now, not in a timed period
            cartpole_integrate(self.state, 0.0, self._prm, float(self.dt), 1, np.empty(4))
            cartpole_features(self.state, self.FEATURE_SCALE, np.empty(5))

    def reset(self, *, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        rng = self.np_random
        z = rng.uniform(-self.p.z_max, self.p.z_max)
        w = rng.uniform(0.0, 2.0 * math.pi)
        self.state = np.array([z, 0.0, w, 0.0])
        duration = rng.exponential(self.p.mean_trial_s)
        self.steps_left = max(1, math.ceil(duration / self.dt))
        return self.state.copy(), {"trial_steps": self.steps_left}

    def step(self, action: np.ndarray) -> StepResult:
        u = float(np.asarray(action, dtype=float).reshape(-1)[0])
        F = min(max(u, -self.p.f_max), self.p.f_max)
        if self.compiled:
            # float(): one compiled specialisation, whatever number types the params hold;
            # a new array each period, as integrate() returns (observations are not aliased)
            new = np.empty(4)
            cartpole_integrate(np.asarray(self.state, dtype=np.float64), float(F), self._prm,
                               float(self.dt), self.p.substeps, new)
            self.state = new
        else:
            self.state = integrate(self.state, F, self.p)
        self.steps_left -= 1
        reward, terminated = self.reward(u, F, self.state)
        truncated = not terminated and self.steps_left <= 0
        # "applied": the action as it acted (the clipped force), what a missed action repeats.
        return StepResult(self.state.copy(), reward, terminated, truncated,
                          {"force": F, "applied": np.array([F])})

    def reward(self, u: float, F: float, s: np.ndarray) -> tuple[float, bool]:
        """Reinforcement of 7.2.2, measured at the new state; returns (r, not acceptable)."""
        r = -0.2 * abs(u - F)
        if abs(s[0]) > self.p.z_max:
            return r - 30.0, True
        return r + (math.cos(s[2]) if abs(s[3]) < 2.0 * math.pi else -1.0), False

    def features(self, states: np.ndarray) -> np.ndarray:
        """[z, z_dot, sin omega, cos omega, omega_dot] / FEATURE_SCALE (7.2.1).

        Filled into one array rather than np.stack-ed: the same values (the same np.sin and
        np.cos calls, the same dtype) at half the cost, called twice per control step. One
        float64 state goes through core/kernels/plants.cartpole_features (libm's sin and cos,
        as numpy's; tests/test_kernels_plants.py checks them equal)."""
        if (self.compiled and type(states) is np.ndarray and states.shape == (4,)
                and states.dtype == np.float64):
            f = np.empty(5)
            cartpole_features(states, self.FEATURE_SCALE, f)
            return f
        s = np.asarray(states)
        sin_w, cos_w = np.sin(s[..., 2]), np.cos(s[..., 2])
        f = np.empty((*s.shape[:-1], 5), dtype=np.result_type(s.dtype, sin_w.dtype))
        f[..., 0], f[..., 1], f[..., 2], f[..., 3], f[..., 4] = (
            s[..., 0], s[..., 1], sin_w, cos_w, s[..., 3])
        return f / self.FEATURE_SCALE
