"""Robot Weightlifting: Appendix B.2 dynamics, section 7.3 hierarchical control, reward, trials.

Two angle conventions meet here (spec-deviations 4):

* ``q`` -- B.2's *relative* joint angles, ``q_1`` from the horizontal, counter-clockwise
  (lowest position ``q = [-pi/2, 0, 0]``, highest ``[pi/2, 0, 0]``). The equations of motion and
  the joint limits are written in ``q``.
* ``alpha`` -- chapter 7's *absolute* link angles from the upward vertical, clockwise
  (lowest ``[pi, pi, pi]``, highest ``[0, 0, 0]``): ``alpha_i = pi/2 - (q_1 + ... + q_i)``.
  The observation, the PD law (7.2), the blend (7.3)-(7.5), the critic's features and the
  rewards of 7.3.2 are in ``alpha``.

The observation is ``[alpha_1, alpha_2, alpha_3, alpha_dot_1, alpha_dot_2, alpha_dot_3]`` with the
*unwrapped* alpha (the formula above, no reduction mod 2 pi): it is a continuous function of the
physical state, so the PD law never jumps when a link passes the downward vertical.

Motor torques. The PD law produces ``tau`` in the alpha (clockwise) sense: motor i turns link i
clockwise relative to link i-1, i.e. it drives ``-q_i``. Its generalised force on ``q`` is hence
``-tau``. This is the reading under which "K_v positive definite" (7.3.1) damps: the power of
``tau = -K_v alpha_dot`` is ``-q_dot^T K_v L q_dot`` with L the lower-triangular matrix of ones,
negative for ``K_v = 50 I``; taken with the other sign the thesis's initial controller would pump
energy in (tests/test_weightlifting.py checks the damping).

Action (the high-level ``u`` of 7.3.1, 21 numbers): ``[k_c (3), K_p (9, row-major), K_v (9)]``.
Within a period the low-level controller is digital: at each of ``substeps`` ticks it evaluates
``tau* = k_c - K_p alpha - K_v alpha_dot`` (7.2), clips it to ``[-50, 50]^3`` and holds it over the
tick while RK4 integrates B.2 (zero-order hold; ``rk4_per_tick`` RK4 steps per tick).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import ConfigDict

from irl.core.kernels.plants import LIFT_OUT, lift_integrate
from irl.core.plants.base import Plant, StepResult

HALF_PI = 0.5 * math.pi


@dataclass(frozen=True)
class WeightliftingParams:
    # Validated as a config field (core/config.py): an unknown parameter is an error.
    __pydantic_config__ = ConfigDict(extra="forbid")

    g: float = 9.81
    # m: joint mass of the last link's end and the load, drawn uniformly per trial (B.2, 7.3.2).
    loads: tuple[float, ...] = (1.5, 3.5)
    # Viscous joint friction, generalised force -mu * q_dot. B.2 prints no friction term: 0.
    friction: float = 0.0
    tau_max: float = 50.0  # torques clipped to [-tau_max, tau_max]^3 (7.3.1)
    q_max_deg: float = 150.0  # acceptable iff every |q_i| <= 150 deg (spec-deviations 5)
    dt: float = 0.1  # control period Delta (7.3.1)
    # Low-level controller ticks per period; even, so delta_2 = Delta/2 is a tick (7.3.2).
    substeps: int = 100
    rk4_per_tick: int = 1  # RK4 steps per tick; tests/test_weightlifting.py bounds the error
    mean_trial_s: float = 10.0  # trial length ~ Exp(mean 10 s) (spec-deviations 11)
    blend_divisor: float = 6.0  # w = 0.5 (1 - sin(pi y3 / 6)), spec-deviations 7 (printed: 3)
    theta_bound: float = 100.0  # the box [-100, 100]^21 of r_{t+1,4} and G (7.3.2)
    # safe_action(): PD gains (alpha coordinates, times the identity) and the share of the torque
    # limit the gravity compensation may need for the arm to be held where it is.
    safe_kp: float = 30.0
    safe_kv: float = 60.0
    safe_hold_fraction: float = 0.8

    def __post_init__(self) -> None:
        object.__setattr__(self, "loads", tuple(float(m) for m in self.loads))  # TOML gives lists
        if self.substeps < 2 or self.substeps % 2:
            raise ValueError(f"substeps must be even and >= 2, got {self.substeps}")
        if self.rk4_per_tick < 1:
            raise ValueError(f"rk4_per_tick must be >= 1, got {self.rk4_per_tick}")
        if not self.loads or min(self.loads) <= 0:
            raise ValueError(f"loads must be positive masses, got {self.loads!r}")


# --- coordinates (spec-deviations 4) ----------------------------------------------------------


def q_to_alpha(q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Relative joint angles/velocities (B.2) -> absolute link angles/velocities (ch. 7)."""
    q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    return HALF_PI - np.cumsum(q, axis=-1), -np.cumsum(qd, axis=-1)


def alpha_to_q(alpha: np.ndarray, alphad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`q_to_alpha`: q_1 = pi/2 - alpha_1, q_i = alpha_{i-1} - alpha_i."""
    a, ad = np.asarray(alpha, dtype=float), np.asarray(alphad, dtype=float)
    prev = np.concatenate([np.full((*a.shape[:-1], 1), HALF_PI), a[..., :-1]], axis=-1)
    prevd = np.concatenate([np.zeros((*ad.shape[:-1], 1)), ad[..., :-1]], axis=-1)
    return prev - a, prevd - ad


# --- B.2 equations of motion: B(q) q_dd + c(q, q_d) + h(q) = torque ---------------------------


def mass_matrix(q: np.ndarray, m: float) -> np.ndarray:
    """B(q) of B.2 (point masses 1, 1, m at the links' ends; checked symbolically)."""
    c2, c3, c23 = math.cos(q[1]), math.cos(q[2]), math.cos(q[1] + q[2])
    b11 = 3.0 + 2.0 * c2 + m * (3.0 + 2.0 * c2 + 2.0 * c23 + 2.0 * c3)
    b12 = 1.0 + c2 + m * (2.0 + c2 + c23 + 2.0 * c3)
    b13 = m * (1.0 + c23 + c3)
    b22 = 1.0 + 2.0 * m * (1.0 + c3)
    b23 = m * (1.0 + c3)
    return np.array([[b11, b12, b13], [b12, b22, b23], [b13, b23, m]])


def coriolis(q: np.ndarray, qd: np.ndarray, m: float) -> np.ndarray:
    """c(q, q_dot) of B.2."""
    s2, s3, s23 = math.sin(q[1]), math.sin(q[2]), math.sin(q[1] + q[2])
    w1, w2, w3 = qd
    a = s2 + m * (s2 + s23)
    b = m * (s23 + s3)
    ms3 = m * s3
    c1 = -2.0 * w1 * w2 * a - 2.0 * w1 * w3 * b - w2 * w2 * a - 2.0 * w2 * w3 * b - w3 * w3 * b
    c2 = w1 * w1 * a - 2.0 * w1 * w3 * ms3 - 2.0 * w2 * w3 * ms3 - w3 * w3 * ms3
    c3 = w1 * w1 * b + 2.0 * w1 * w2 * ms3 + w2 * w2 * ms3
    return np.array([c1, c2, c3])


def gravity(q: np.ndarray, m: float, g: float = 9.81) -> np.ndarray:
    """h(q) of B.2."""
    k1, k12, k123 = math.cos(q[0]), math.cos(q[0] + q[1]), math.cos(q[0] + q[1] + q[2])
    return np.array(
        [
            g * ((2.0 + m) * k1 + (1.0 + m) * k12 + m * k123),
            g * ((1.0 + m) * k12 + m * k123),
            g * m * k123,
        ]
    )


def energy(q: np.ndarray, qd: np.ndarray, m: float, g: float = 9.81) -> float:
    """Kinetic + potential energy (zero potential at the first joint's height)."""
    qd = np.asarray(qd, dtype=float)
    s1, s12, s123 = math.sin(q[0]), math.sin(q[0] + q[1]), math.sin(q[0] + q[1] + q[2])
    pot = g * (s1 + (s1 + s12) + m * (s1 + s12 + s123))
    return 0.5 * float(qd @ mass_matrix(q, m) @ qd) + pot


def accel(
    q1: float,
    q2: float,
    q3: float,
    w1: float,
    w2: float,
    w3: float,
    f1: float,
    f2: float,
    f3: float,
    m: float,
    g: float,
) -> tuple[float, float, float]:
    """q_ddot from B.2 for generalised forces f on q; plain floats, the hot path of the plant.

    The same formulas as mass_matrix/coriolis/gravity (tests compare them), with B solved by
    Cramer's rule: for a 3x3 system that beats numpy's call overhead by far.
    """
    c2, c3 = math.cos(q2), math.cos(q3)
    s2, s3 = math.sin(q2), math.sin(q3)
    c23, s23 = math.cos(q2 + q3), math.sin(q2 + q3)
    k1 = math.cos(q1)
    k12 = math.cos(q1 + q2)
    k123 = math.cos(q1 + q2 + q3)
    b11 = 3.0 + 2.0 * c2 + m * (3.0 + 2.0 * c2 + 2.0 * c23 + 2.0 * c3)
    b12 = 1.0 + c2 + m * (2.0 + c2 + c23 + 2.0 * c3)
    b13 = m * (1.0 + c23 + c3)
    b22 = 1.0 + 2.0 * m * (1.0 + c3)
    b23 = m * (1.0 + c3)
    b33 = m
    a = s2 + m * (s2 + s23)
    b = m * (s23 + s3)
    ms3 = m * s3
    gm = g * m * k123
    g2 = g * (1.0 + m) * k12 + gm
    r1 = f1 + 2.0 * w1 * w2 * a + 2.0 * (w1 + w2) * w3 * b + w2 * w2 * a + w3 * w3 * b
    r1 -= g * (2.0 + m) * k1 + g2
    r2 = f2 - w1 * w1 * a + (2.0 * (w1 + w2) * w3 + w3 * w3) * ms3 - g2
    r3 = f3 - w1 * w1 * b - (2.0 * w1 * w2 + w2 * w2) * ms3 - gm
    # Cramer's rule with the symmetric B's cofactors.
    A11 = b22 * b33 - b23 * b23
    A12 = b13 * b23 - b12 * b33
    A13 = b12 * b23 - b13 * b22
    A22 = b11 * b33 - b13 * b13
    A23 = b12 * b13 - b11 * b23
    A33 = b11 * b22 - b12 * b12
    inv_det = 1.0 / (b11 * A11 + b12 * A12 + b13 * A13)
    return (
        (A11 * r1 + A12 * r2 + A13 * r3) * inv_det,
        (A12 * r1 + A22 * r2 + A23 * r3) * inv_det,
        (A13 * r1 + A23 * r2 + A33 * r3) * inv_det,
    )


def rk4_step(
    s: tuple[float, ...], tau: tuple[float, float, float], m: float, g: float, mu: float, h: float
) -> tuple[float, ...]:
    """One RK4 step of the state ``(q1, q2, q3, qd1, qd2, qd3)`` with constant motor torques.

    Generalised force on q: ``-tau - mu q_dot`` (module docstring: motors act in the alpha sense).
    """
    t1, t2, t3 = -tau[0], -tau[1], -tau[2]
    q1, q2, q3, w1, w2, w3 = s
    a1 = accel(q1, q2, q3, w1, w2, w3, t1 - mu * w1, t2 - mu * w2, t3 - mu * w3, m, g)
    hh = 0.5 * h
    p1, p2, p3 = q1 + hh * w1, q2 + hh * w2, q3 + hh * w3
    v1, v2, v3 = w1 + hh * a1[0], w2 + hh * a1[1], w3 + hh * a1[2]
    a2 = accel(p1, p2, p3, v1, v2, v3, t1 - mu * v1, t2 - mu * v2, t3 - mu * v3, m, g)
    p1, p2, p3 = q1 + hh * v1, q2 + hh * v2, q3 + hh * v3
    u1, u2, u3 = w1 + hh * a2[0], w2 + hh * a2[1], w3 + hh * a2[2]
    a3 = accel(p1, p2, p3, u1, u2, u3, t1 - mu * u1, t2 - mu * u2, t3 - mu * u3, m, g)
    p1, p2, p3 = q1 + h * u1, q2 + h * u2, q3 + h * u3
    z1, z2, z3 = w1 + h * a3[0], w2 + h * a3[1], w3 + h * a3[2]
    a4 = accel(p1, p2, p3, z1, z2, z3, t1 - mu * z1, t2 - mu * z2, t3 - mu * z3, m, g)
    h6 = h / 6.0
    return (
        q1 + h6 * (w1 + 2.0 * v1 + 2.0 * u1 + z1),
        q2 + h6 * (w2 + 2.0 * v2 + 2.0 * u2 + z2),
        q3 + h6 * (w3 + 2.0 * v3 + 2.0 * u3 + z3),
        w1 + h6 * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0]),
        w2 + h6 * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1]),
        w3 + h6 * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2]),
    )


# --- section 7.3.1: the PD law and its blend ----------------------------------------------------


def pd_torque(u, alpha, alphad) -> list[float]:
    """tau* = k_c - K_p alpha - K_v alpha_dot, eq. (7.2), before clipping; u as in the action."""
    a1, a2, a3 = alpha
    d1, d2, d3 = alphad
    return [
        u[i]
        - (u[3 + 3 * i] * a1 + u[4 + 3 * i] * a2 + u[5 + 3 * i] * a3)
        - (u[12 + 3 * i] * d1 + u[13 + 3 * i] * d2 + u[14 + 3 * i] * d3)
        for i in range(3)
    ]


def clip_torque(tau, tau_max: float = 50.0) -> tuple[float, float, float]:
    """Restrict tau* to the cube [-tau_max, tau_max]^3 (7.3.1)."""
    return tuple(min(max(float(t), -tau_max), tau_max) for t in tau)  # type: ignore[return-value]


def load_elevation(alpha) -> float:
    """y_3(omega) = cos alpha_1 + cos alpha_2 + cos alpha_3 (7.3.1)."""
    return math.cos(alpha[0]) + math.cos(alpha[1]) + math.cos(alpha[2])


def blend_weight(alpha, divisor: float = 6.0) -> float:
    """w(omega) = 0.5 (1 - sin(pi y_3 / divisor)); divisor 6 per spec-deviations 7 (printed 3)."""
    return 0.5 * (1.0 - math.sin(math.pi * load_elevation(alpha) / divisor))


def blend_theta(params: np.ndarray, alpha, divisor: float = 6.0) -> np.ndarray:
    """theta(x) of (7.3)-(7.5) from the 39 actor parameters
    ``[k_c^B (3), K_p^B (9), K_v^B (9), K_p^S (9), K_v^S (9)]`` (k_c^S = 0)."""
    p = np.asarray(params, dtype=float)
    w = blend_weight(alpha, divisor)
    straight = np.concatenate([np.zeros(3), p[21:39]])
    return w * p[:21] + (1.0 - w) * straight


def theta_penalty(theta: np.ndarray, bound: float = 100.0) -> float:
    """r_{t+1,4} = -0.03 || theta - (its projection on [-bound, bound]^21) ||_1 (7.3.2).

    It depends on the actor's theta(x_{t+1}), which the plant does not know: the learner (or the
    explorer, which computes theta(x_{t+1}) for its next action anyway) adds it.
    """
    t = np.asarray(theta, dtype=float)
    return -0.03 * float(np.abs(t - np.clip(t, -bound, bound)).sum())


class Weightlifting(Plant):
    """Gymnasium-style Robot Weightlifting with the hierarchical control of 7.3.1 inside.

    ``step(u)`` takes the 21 PD parameters ``u = [k_c, K_p, K_v]`` and runs the low-level
    law itself. ``info`` of every step carries the ILRAWC label of (6.19)/(6.20) with ``n = 2``,
    ``delta_1 = 0``, ``delta_2 = Delta/2`` (spec-deviations 9):

    * ``label`` (6,): unclipped tau*(tau_t) and tau*(tau_t + Delta/2), the law's output before
      clipping (linear in u, so its density is normal, core/labels.py);
    * ``label_states`` (12,): the observations at those instants (the first is the step's
      starting observation), ``H`` of (6.20);
    * ``torques`` (2, 3): the clipped torques applied at those instants;
    * ``load_mass``, ``reward_parts`` ({"r3", "r5"}) and ``hit`` (a joint left its range).
    """

    name = "weightlifting"
    state_dim = 6
    action_dim = 21
    feature_dim = 6
    # Gains near [-100, 100] plus exploration noise are far below this.
    action_limit = 1.0e4
    actor_kind = "pd_blend"  # core/blend_policy.BlendPDPolicy, 7.3.1
    has_labels = True

    # Feature normalisation of 7.3.1: omega / 3, omega_dot / 4, interleaved per link.
    FEATURE_SCALE = np.array([3.0, 4.0, 3.0, 4.0, 3.0, 4.0])
    FEATURE_ORDER = (0, 3, 1, 4, 2, 5)

    # step() runs core/kernels/plants.lift_integrate, integrate() below compiled (bit for bit
    # the same arithmetic); False runs integrate() itself, the reference the tests compare the
    # kernel with (tests/test_kernels_plants.py). Not a config field: no run differs.
    compiled: bool = True

    def __init__(self, params: WeightliftingParams | None = None) -> None:
        super().__init__()
        self.p = params or WeightliftingParams()
        self.dt = self.p.dt
        self.q: tuple[float, ...] = (-HALF_PI, 0.0, 0.0, 0.0, 0.0, 0.0)  # (q, q_dot), B.2
        self.load_mass = self.p.loads[0]
        self.steps_left = 0
        self._q_max = math.radians(self.p.q_max_deg)
        p = self.p  # the kernel's arguments after (s, u, m), as one compiled specialisation
        self._kargs = (float(p.g), float(p.friction), float(p.tau_max), self._q_max,
                       float(p.dt), int(p.substeps), int(p.rk4_per_tick))
        if self.compiled:  # compile (or load from numba's cache) now, not in a timed period
            lift_integrate(np.array(self.q), np.zeros(self.action_dim), 1.0, *self._kargs,
                           np.empty(LIFT_OUT))

    # -- state --------------------------------------------------------------------------------

    @property
    def state(self) -> np.ndarray:
        """The observation [alpha (3), alpha_dot (3)] of the current physical state."""
        return self._obs(self.q)

    @staticmethod
    def _obs(s: tuple[float, ...]) -> np.ndarray:
        q1, q2, q3, w1, w2, w3 = s
        return np.array(
            [HALF_PI - q1, HALF_PI - q1 - q2, HALF_PI - q1 - q2 - q3, -w1, -w1 - w2, -w1 - w2 - w3]
        )

    def set_state(self, obs: np.ndarray, load_mass: float | None = None) -> None:
        """Place the arm at an observation [alpha, alpha_dot] (tests, demonstrations)."""
        obs = np.asarray(obs, dtype=float)
        q, qd = alpha_to_q(obs[:3], obs[3:])
        self.q = tuple(float(v) for v in np.concatenate([q, qd]))
        if load_mass is not None:
            self.load_mass = float(load_mass)

    # -- gymnasium interface ------------------------------------------------------------------

    def reset(self, *, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Trial start of 7.3.2: omega = [pi, pi, pi], at rest, m uniform on {1.5, 3.5}."""
        if seed is not None:
            self.np_random = np.random.default_rng(seed)
        rng = self.np_random
        self.load_mass = float(self.p.loads[int(rng.integers(len(self.p.loads)))])
        self.q = (-HALF_PI, 0.0, 0.0, 0.0, 0.0, 0.0)
        duration = rng.exponential(self.p.mean_trial_s)
        self.steps_left = max(1, math.ceil(duration / self.dt))
        return self.state, {"trial_steps": self.steps_left, "load_mass": self.load_mass}

    def step(self, action: np.ndarray) -> StepResult:
        u = np.ascontiguousarray(action, dtype=np.float64).reshape(-1)
        if len(u) != self.action_dim:
            raise ValueError(f"expected {self.action_dim} PD parameters, got {len(u)}")
        s, label, label_states, torques, hit = self._period(u)
        self.q = s
        obs = self._obs(s)
        self.steps_left -= 1
        reward, terminated, parts = self.reward(obs, hit or not self.acceptable(s))
        truncated = not terminated and self.steps_left <= 0
        info = {
            "label": label,
            "label_states": label_states,
            "torques": torques,
            "load_mass": self.load_mass,
            "reward_parts": parts,
            "hit": hit,
        }
        return StepResult(obs, reward, terminated, truncated, info)

    def _period(self, u: np.ndarray) -> tuple[tuple[float, ...], np.ndarray, np.ndarray,
                                              np.ndarray, bool]:
        """:meth:`integrate` from the current state with its label parts as arrays (label
        (6,), label_states (12,), torques (2, 3)): compiled, or the reference itself."""
        if not self.compiled:
            s, label, label_states, torques, hit = self.integrate(self.q, u.tolist())
            return s, np.array(label), np.concatenate(label_states), np.array(torques), hit
        out = np.empty(LIFT_OUT)  # fresh each period: info's arrays are views of it
        hit = lift_integrate(np.array(self.q), u, float(self.load_mass), *self._kargs, out)
        return (tuple(out[:6].tolist()), out[6:12], out[12:24], out[24:30].reshape(2, 3),
                bool(hit))

    def integrate(self, s: tuple[float, ...], u: list[float]):
        """One control period of the digital PD controller (7.2) on the B.2 arm.

        Returns the final state, the label (6.19), the states H (6.20), the clipped torques at
        delta_1 = 0 and delta_2 = Delta/2, and whether a joint left its range at any tick (the
        arm hit the platform or itself: the joint stops are a terminal event, not modelled as
        contact, so integration runs to the period's end and the label is always complete).
        """
        p = self.p
        n, k = p.substeps, p.rk4_per_tick
        h = p.dt / (n * k)
        m, g, mu, tmax, qmax = self.load_mass, p.g, p.friction, p.tau_max, self._q_max
        label: list[float] = []
        label_states: list[np.ndarray] = []
        torques: list[tuple[float, float, float]] = []
        hit = False
        for tick in range(n):
            q1, q2, q3, w1, w2, w3 = s
            alpha = (HALF_PI - q1, HALF_PI - q1 - q2, HALF_PI - q1 - q2 - q3)
            alphad = (-w1, -w1 - w2, -w1 - w2 - w3)
            tau_star = pd_torque(u, alpha, alphad)
            tau = clip_torque(tau_star, tmax)
            if tick == 0 or 2 * tick == n:
                label.extend(tau_star)
                label_states.append(np.array(alpha + alphad))
                torques.append(tau)
            for _ in range(k):
                s = rk4_step(s, tau, m, g, mu, h)
            if not hit and (abs(s[0]) > qmax or abs(s[1]) > qmax or abs(s[2]) > qmax):
                hit = True
        return s, label, label_states, torques, hit

    def acceptable(self, s: tuple[float, ...]) -> bool:
        """Every relative joint angle within [-150, 150] degrees (B.2, spec-deviations 5)."""
        return all(abs(s[i]) <= self._q_max for i in range(3))

    def reward(self, obs: np.ndarray, unacceptable: bool) -> tuple[float, bool, dict[str, float]]:
        """r_{t+1,3} + r_{t+1,5} of 7.3.2 at the new state; returns (r, terminated, parts).

        r_{t+1,4} (actor bound penalty) is added by the learner: see :func:`theta_penalty`.
        """
        alpha = obs[:3]
        if unacceptable:
            r3 = -100.0
        else:
            # r_{t+1,1}: minus the Cartesian distances of the links' ends (joints 2, 3 and the
            # load) from their goal positions (0, i) above the first joint.
            x = y = 0.0
            r1 = 0.0
            for i in range(3):
                x += math.sin(alpha[i])
                y += math.cos(alpha[i])
                r1 -= math.hypot(x, y - (i + 1.0))
            # r_{t+1,2}: minus the angles between the links and the upward vertical (spec-deviations
            # 6: the sum over the three links), taken geometrically in [0, pi].
            r2 = -sum(math.acos(max(-1.0, min(1.0, math.cos(a)))) for a in alpha)
            # spec-deviations 6: plus signs; 0 at the lowest position, 10 at the goal.
            r3 = 10.0 + 5.0 / 12.0 * r1 + 5.0 / (3.0 * math.pi) * r2
        r5 = 0.0
        if load_elevation(alpha) < 0.0:
            r5 = -max(0.0, alpha[0] - alpha[1], alpha[1] - alpha[2])
        return r3 + r5, unacceptable, {"r3": r3, "r5": r5}

    def theta_penalty(self, theta: np.ndarray) -> float:
        """r_{t+1,4} of 7.3.2 for the actor's theta(x_{t+1})."""
        return theta_penalty(theta, self.p.theta_bound)

    def safe_action(self) -> np.ndarray:
        """A fault action: gravity-compensated PD (7.2) that holds the arm, or lets it down.

        ``K_p = safe_kp I``, ``K_v = safe_kv I`` and ``k_c = -h(q) + K_p alpha_target``, so that
        ``tau* = -h(q) - K_p (alpha - alpha_target) - K_v alpha_dot`` with the gravity term h of
        the trial's actual load at the current posture. The target is the current posture when
        its gravity compensation needs at most ``safe_hold_fraction`` of the 50 Nm limit in every
        joint; otherwise (an outstretched arm with the heavy load cannot be held) it is the
        hanging rest posture alpha = [pi, pi, pi] (q = [-pi/2, 0, 0]): it has no gravity torque
        and, the joint box being convex, is reached without crossing a joint limit. Recomputed
        at every call, so a run of safe actions sinks the arm until it can be held and then holds
        it. No guarantee from every state: measured over random acceptable states (|alpha_dot|
        ~ N(0, 1)) about 1 in 10 still hits a stop, those already falling or near a limit.
        """
        s = self.q
        hq = gravity(np.array(s[:3]), self.load_mass, self.p.g)
        alpha = self._obs(s)[:3]
        if np.abs(hq).max() > self.p.safe_hold_fraction * self.p.tau_max:
            alpha = np.full(3, math.pi)
        kp, kv = self.p.safe_kp, self.p.safe_kv
        k_c = -hq + kp * alpha
        return np.concatenate([k_c, (kp * np.eye(3)).ravel(), (kv * np.eye(3)).ravel()])

    def features(self, states: np.ndarray) -> np.ndarray:
        """Critic input of 7.3.1: [alpha_1/3, alpha_dot_1/4, alpha_2/3, ..., alpha_dot_3/4]."""
        s = np.asarray(states, dtype=float)
        return s[..., list(self.FEATURE_ORDER)] / self.FEATURE_SCALE
