"""The plants' inner integration, compiled: one control period of each plant in one call.

Each kernel is the plant module's readable reference written again over plain floats and
arrays (no dataclasses, no Python objects), expression for expression in the same order, so
that numba without fastmath evaluates the same IEEE operations and the same libm sin/cos as
the interpreter: the results are bit-identical, not merely close (tests/test_kernels_plants.py
checks both, and tests/test_golden.py hashes lockstep runs that go through them). Keep the
two sides in step: a change to a formula in core/plants/*.py belongs here too.

* cart-pole (B.1, spec-deviations 1): ``cartpole_integrate`` is ``cartpole.integrate``,
  RK4 sub-steps with the friction sign and the split at a reversal of z_dot;
  ``cartpole_features`` the features of one state (7.2.1);
* weightlifting (B.2, 7.3.1): ``lift_integrate`` is ``Weightlifting.integrate``, the digital
  PD law (7.2) at every tick, clipped, held over the tick while RK4 integrates B.2;
* MIMO (B.3, 7.4): ``mimo_step`` is the arithmetic of ``NarendraMIMO.step``, the control
  scaling, the motion equations, the reward of 7.4.2 and the reference model; the draws of
  xi stay with the plant's numpy Generator (they are passed in), so seeds keep their streams.

Python's ``min(max(x, lo), hi)`` is written out as the comparisons it makes (``max`` keeps its
first argument unless the second is greater), so NaNs go through as they do there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

HALF_PI = 0.5 * math.pi  # weightlifting.HALF_PI: the same double

# --- Cart-Pole Swing-Up, B.1 ----------------------------------------------------------------
# Physical parameters as one array, in this order (CartPoleSwingUp packs it once).
CARTPOLE_PARAMS = ("g", "m_c", "m_p", "l", "mu_c", "mu_p")


@njit(cache=True)
def _cartpole_derivatives(zd: float, w: float, wd: float, F: float, g: float, m_c: float,
                          m_p: float, l: float, mu_c: float, mu_p: float,  # noqa: E741
                          sgn_zd: int) -> tuple[float, float, float, float]:
    """cartpole.derivatives: B.1 with the pole-friction sign corrected (spec-deviations 1)."""
    sin_w, cos_w = math.sin(w), math.cos(w)
    mass = m_c + m_p
    inner = (-F - m_p * l * wd * wd * sin_w + mu_c * sgn_zd) / mass
    wdd = (inner * cos_w + g * sin_w - mu_p * wd / (m_p * l)) / (
        l * (4.0 / 3.0 - m_p * cos_w * cos_w / mass)
    )
    zdd = (F + m_p * l * (wd * wd * sin_w - wdd * cos_w) - mu_c * sgn_zd) / mass
    return zd, zdd, wd, wdd


@njit(cache=True)
def _cartpole_rk4(z: float, zd: float, w: float, wd: float, F: float, g: float, m_c: float,
                  m_p: float, l: float, mu_c: float, mu_p: float,  # noqa: E741
                  sg: int, h: float) -> tuple[float, float, float, float]:
    """cartpole._rk4: one classical RK4 step of length h with the friction sign sg fixed."""
    a1, b1, c1, d1 = _cartpole_derivatives(zd, w, wd, F, g, m_c, m_p, l, mu_c, mu_p, sg)
    a2, b2, c2, d2 = _cartpole_derivatives(zd + 0.5 * h * b1, w + 0.5 * h * c1,
                                           wd + 0.5 * h * d1, F, g, m_c, m_p, l, mu_c, mu_p, sg)
    a3, b3, c3, d3 = _cartpole_derivatives(zd + 0.5 * h * b2, w + 0.5 * h * c2,
                                           wd + 0.5 * h * d2, F, g, m_c, m_p, l, mu_c, mu_p, sg)
    a4, b4, c4, d4 = _cartpole_derivatives(zd + h * b3, w + h * c3, wd + h * d3,
                                           F, g, m_c, m_p, l, mu_c, mu_p, sg)
    return (
        z + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4),
        zd + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4),
        w + h / 6.0 * (c1 + 2.0 * c2 + 2.0 * c3 + c4),
        wd + h / 6.0 * (d1 + 2.0 * d2 + 2.0 * d3 + d4),
    )


@njit(cache=True)
def cartpole_integrate(state: np.ndarray, F: float, prm: np.ndarray, dt: float, n: int,
                       out: np.ndarray) -> None:
    """cartpole.integrate: RK4 over one period of constant force, ``n`` sub-steps, each one
    in which z_dot changes sign split at the reversal (bisection to 1e-14 s).

    ``prm`` holds CARTPOLE_PARAMS; the new state goes into ``out`` (4,), which may be
    ``state`` itself."""
    g, m_c, m_p, l, mu_c, mu_p = prm[0], prm[1], prm[2], prm[3], prm[4], prm[5]  # noqa: E741
    h = dt / n
    z, zd, w, wd = state[0], state[1], state[2], state[3]
    for _ in range(n):
        left, reversals = h, 0
        while left > 0.0:
            # friction_sign: sgn(z_dot); at rest the sign of the frictionless z_ddot. More
            # than two reversals in one sub-step: the cart sticks, the rest without friction.
            sg = 0
            if reversals <= 2:
                if zd != 0.0:
                    sg = 1 if zd > 0.0 else -1
                else:
                    zdd = _cartpole_derivatives(zd, w, wd, F, g, m_c, m_p, l, mu_c, mu_p, 0)[1]
                    sg = 1 if zdd > 0.0 else (-1 if zdd < 0.0 else 0)
            nz, nzd, nw, nwd = _cartpole_rk4(z, zd, w, wd, F, g, m_c, m_p, l, mu_c, mu_p,
                                             sg, left)
            if sg == 0 or nzd * sg > 0.0:
                z, zd, w, wd = nz, nzd, nw, nwd
                left = 0.0
                continue
            lo, hi = 0.0, left  # z_dot has the sign sg at lo and not at hi
            while hi - lo > 1e-14:
                mid = 0.5 * (lo + hi)
                if _cartpole_rk4(z, zd, w, wd, F, g, m_c, m_p, l, mu_c, mu_p,
                                 sg, mid)[1] * sg > 0.0:
                    lo = mid
                else:
                    hi = mid
            z, zd, w, wd = _cartpole_rk4(z, zd, w, wd, F, g, m_c, m_p, l, mu_c, mu_p, sg, hi)
            zd = 0.0  # the reversal instant: z_dot = 0 up to ~1e-14
            left -= hi
            reversals += 1
    out[0], out[1], out[2], out[3] = z, zd, w, wd


@njit(cache=True)
def cartpole_features(state: np.ndarray, scale: np.ndarray, out: np.ndarray) -> None:
    """cartpole.features of one state into ``out`` (5,): [z, z_dot, sin omega, cos omega,
    omega_dot] / FEATURE_SCALE (7.2.1), the same libm sin and cos and the same divisions (a
    one-row numpy call costs ~6 us in overhead, and the runner makes one a step)."""
    out[0] = state[0] / scale[0]
    out[1] = state[1] / scale[1]
    out[2] = math.sin(state[2]) / scale[2]
    out[3] = math.cos(state[2]) / scale[3]
    out[4] = state[3] / scale[4]


# --- Robot Weightlifting, B.2 and 7.3.1 -----------------------------------------------------
LIFT_OUT = 30  # lift_integrate's output: state 6, label 6, label states 12, torques 2 x 3


@njit(cache=True)
def _lift_accel(q1: float, q2: float, q3: float, w1: float, w2: float, w3: float, f1: float,
                f2: float, f3: float, m: float, g: float) -> tuple[float, float, float]:
    """weightlifting.accel: q_ddot of B(q) q_dd + c(q, q_d) + h(q) = f, by Cramer's rule."""
    c2, c3 = math.cos(q2), math.cos(q3)
    s2, s3 = math.sin(q2), math.sin(q3)
    c23, s23 = math.cos(q2 + q3), math.sin(q2 + q3)
    k1 = math.cos(q1)
    k12 = math.cos(q1 + q2)
    k123 = math.cos(q1 + q2 + q3)
    # B(q)
    b11 = 3.0 + 2.0 * c2 + m * (3.0 + 2.0 * c2 + 2.0 * c23 + 2.0 * c3)
    b12 = 1.0 + c2 + m * (2.0 + c2 + c23 + 2.0 * c3)
    b13 = m * (1.0 + c23 + c3)
    b22 = 1.0 + 2.0 * m * (1.0 + c3)
    b23 = m * (1.0 + c3)
    b33 = m
    # f - c(q, q_dot) - h(q)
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


@njit(cache=True)
def _lift_rk4(q1: float, q2: float, q3: float, w1: float, w2: float, w3: float, t1: float,
              t2: float, t3: float, m: float, g: float, mu: float,
              h: float) -> tuple[float, float, float, float, float, float]:
    """weightlifting.rk4_step with ``t = -tau`` (the motors act in the alpha sense): one RK4
    step of (q, q_dot) under the generalised force ``t - mu q_dot``."""
    a1 = _lift_accel(q1, q2, q3, w1, w2, w3, t1 - mu * w1, t2 - mu * w2, t3 - mu * w3, m, g)
    hh = 0.5 * h
    p1, p2, p3 = q1 + hh * w1, q2 + hh * w2, q3 + hh * w3
    v1, v2, v3 = w1 + hh * a1[0], w2 + hh * a1[1], w3 + hh * a1[2]
    a2 = _lift_accel(p1, p2, p3, v1, v2, v3, t1 - mu * v1, t2 - mu * v2, t3 - mu * v3, m, g)
    p1, p2, p3 = q1 + hh * v1, q2 + hh * v2, q3 + hh * v3
    u1, u2, u3 = w1 + hh * a2[0], w2 + hh * a2[1], w3 + hh * a2[2]
    a3 = _lift_accel(p1, p2, p3, u1, u2, u3, t1 - mu * u1, t2 - mu * u2, t3 - mu * u3, m, g)
    p1, p2, p3 = q1 + h * u1, q2 + h * u2, q3 + h * u3
    z1, z2, z3 = w1 + h * a3[0], w2 + h * a3[1], w3 + h * a3[2]
    a4 = _lift_accel(p1, p2, p3, z1, z2, z3, t1 - mu * z1, t2 - mu * z2, t3 - mu * z3, m, g)
    h6 = h / 6.0
    return (
        q1 + h6 * (w1 + 2.0 * v1 + 2.0 * u1 + z1),
        q2 + h6 * (w2 + 2.0 * v2 + 2.0 * u2 + z2),
        q3 + h6 * (w3 + 2.0 * v3 + 2.0 * u3 + z3),
        w1 + h6 * (a1[0] + 2.0 * a2[0] + 2.0 * a3[0] + a4[0]),
        w2 + h6 * (a1[1] + 2.0 * a2[1] + 2.0 * a3[1] + a4[1]),
        w3 + h6 * (a1[2] + 2.0 * a2[2] + 2.0 * a3[2] + a4[2]),
    )


@njit(cache=True)
def _clip(t: float, tmax: float) -> float:
    """min(max(t, -tmax), tmax) as Python evaluates it (weightlifting.clip_torque)."""
    if -tmax > t:
        t = -tmax
    if tmax < t:
        t = tmax
    return t


@njit(cache=True)
def lift_integrate(s: np.ndarray, u: np.ndarray, m: float, g: float, mu: float, tmax: float,
                   qmax: float, dt: float, n: int, k: int, out: np.ndarray) -> bool:
    """Weightlifting.integrate: ``n`` ticks of the digital PD controller per period, ``k``
    RK4 steps per tick, on the state s = (q, q_dot) of B.2; u = [k_c, K_p, K_v] (7.3.1).

    Writes into ``out`` (LIFT_OUT,): the new state [0:6], the label (6.19) [6:12], its
    states H (6.20) [12:24] and the clipped torques at delta_1 = 0 and delta_2 = Delta/2
    [24:30]; returns whether a joint left its range at any tick. One output buffer, not
    four returned arrays: numba's boxing of each returned array costs more than the RK4."""
    h = dt / (n * k)
    q1, q2, q3, w1, w2, w3 = s[0], s[1], s[2], s[3], s[4], s[5]
    label = out[6:12]
    label_states = out[12:24]
    torques = out[24:30]
    hit = False
    for tick in range(n):
        # the observation: absolute link angles alpha and their rates (spec-deviations 4)
        a1, a2, a3 = HALF_PI - q1, HALF_PI - q1 - q2, HALF_PI - q1 - q2 - q3
        d1, d2, d3 = -w1, -w1 - w2, -w1 - w2 - w3
        # tau* = k_c - K_p alpha - K_v alpha_dot, eq. (7.2) (weightlifting.pd_torque)
        s1 = u[0] - (u[3] * a1 + u[4] * a2 + u[5] * a3) - (u[12] * d1 + u[13] * d2 + u[14] * d3)
        s2 = u[1] - (u[6] * a1 + u[7] * a2 + u[8] * a3) - (u[15] * d1 + u[16] * d2 + u[17] * d3)
        s3 = u[2] - (u[9] * a1 + u[10] * a2 + u[11] * a3) - (u[18] * d1 + u[19] * d2
                                                             + u[20] * d3)
        # clipped to [-tau_max, tau_max]^3 (7.3.1) and held over the tick
        t1, t2, t3 = _clip(s1, tmax), _clip(s2, tmax), _clip(s3, tmax)
        if tick == 0 or 2 * tick == n:  # the label instants delta_1 = 0, delta_2 = Delta/2
            j = 0 if tick == 0 else 1
            label[3 * j], label[3 * j + 1], label[3 * j + 2] = s1, s2, s3
            o = 6 * j
            label_states[o], label_states[o + 1], label_states[o + 2] = a1, a2, a3
            label_states[o + 3], label_states[o + 4], label_states[o + 5] = d1, d2, d3
            torques[3 * j], torques[3 * j + 1], torques[3 * j + 2] = t1, t2, t3
        for _ in range(k):
            q1, q2, q3, w1, w2, w3 = _lift_rk4(q1, q2, q3, w1, w2, w3, -t1, -t2, -t3, m, g,
                                               mu, h)
        if not hit and (abs(q1) > qmax or abs(q2) > qmax or abs(q3) > qmax):
            hit = True
    out[0], out[1], out[2], out[3], out[4], out[5] = q1, q2, q3, w1, w2, w3
    return hit


# --- Narendra's MIMO, B.3 and 7.4 -----------------------------------------------------------
MIMO_OUT = 16  # mimo_step's output: obs 5, z 3, applied 2, a 2, reference 2, k 2


@njit(cache=True)
def _mimo_reference(k1: float, k2: float) -> tuple[float, float]:
    """mimo.reference: z^d_1, z^d_2 from the phases k_1, k_2 (B.3)."""
    return (0.75 * math.sin(math.pi * k1 / 25.0) + 0.75 * math.sin(math.pi * k1 / 5.0),
            0.75 * math.sin(math.pi * k2 / 15.0) + 0.75 * math.sin(math.pi * k2 / 10.0))


@njit(cache=True)
def mimo_step(z: np.ndarray, u: np.ndarray, k: np.ndarray, xi: np.ndarray, al: np.ndarray,
              a_scale: np.ndarray, clip: bool, penalty: float, out: np.ndarray) -> float:
    """The arithmetic of NarendraMIMO.step: z_t, u_t, k_{t+1} and the drawn xi -> r_{t+1}.

    Writes into ``out`` (MIMO_OUT,): x_{t+1} [0:5], z_{t+1} [5:8], u as applied [8:10],
    a [10:12], z^d_{t+1} [12:14], k_{t+2} [14:16] (one buffer: numba's boxing of each
    returned array costs more than the step). ``al`` is alpha_1..alpha_13 (al[0] is alpha_1).
    """
    # control(): u clipped to [-1, 1]^2 (our reading, spec-deviations 10), a_j = a_scale_j u_j
    u1, u2 = u[0], u[1]
    if clip:  # np.clip's comparisons: NaN stays NaN
        u1 = -1.0 if u1 < -1.0 else (1.0 if u1 > 1.0 else u1)
        u2 = -1.0 if u2 < -1.0 else (1.0 if u2 > 1.0 else u2)
    a1, a2 = u1 * a_scale[0], u2 * a_scale[1]
    # z^d_{t+1}, shown to the controller in x_t
    d1, d2 = _mimo_reference(k[0], k[1])
    # mimo._motion: the B.3 equations, z_t and a_t -> z_{t+1}
    z1, z2, z3 = z[0], z[1], z[2]
    n1 = (
        al[0] * z1 * math.sin(al[1] * z2)
        + (al[2] + al[3] * z1 * a1 / (1.0 + z1 * z1 * a1 * a1)) * a1
        + (al[4] * z1 + al[5] * z1 / (1.0 + z1 * z1)) * a2
    )
    n2 = z3 * (al[6] + al[7] * math.sin(al[8] * z3)) + al[9] * z3 / (1.0 + z3 * z3)
    n3 = (al[10] + al[11] * math.sin(al[12] * z1)) * a2
    # reward(): r_{t+1} of 7.4.2, the tracking errors and the excess of the unclipped |u_j|
    e1, e2 = n1 - d1, n2 - d2
    x1, x2 = abs(u[0]) - 1.0, abs(u[1]) - 1.0
    x1 = x1 if (x1 > 0.0 or x1 != x1) else 0.0  # np.maximum(x, 0): NaN stays NaN
    x2 = x2 if (x2 > 0.0 or x2 != x2) else 0.0
    r = -(e1 * e1 + e2 * e2) - penalty * (x1 + x2)
    # k_{t+2} = k_{t+1} + xi for x_{t+1}, which shows z_{t+1} and z^d_{t+2}
    k1, k2 = k[0] + xi[0], k[1] + xi[1]
    r1, r2 = _mimo_reference(k1, k2)
    out[0], out[1], out[2], out[3], out[4] = n1, n2, n3, r1, r2
    out[5], out[6], out[7] = n1, n2, n3
    out[8], out[9], out[10], out[11] = u1, u2, a1, a2
    out[12], out[13], out[14], out[15] = d1, d2, k1, k2
    return r
