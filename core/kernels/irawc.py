"""IRAWC's internal loop (Table 7.2 step 4; SIRAWC's of Table 6.1 / 7.1.3 is the same loop over
a bounded D), compiled: one call runs every minibatch of one ``IRAWC.update(n)``, as
core/algorithms/irawc.py ``update`` and ``_minibatch`` do on torch. For each drawn t_i:

  (a) d_i = r + gamma V(x') - V(x)        (d_i = r - V(x) if x' is not acceptable: boot_i = 0)
  (b) w_V     += beta^V d_i rho_i dV(x)/dw_V
  (c) g_i      = G(d_i d rho / d theta, theta(x))    # G on the whole direction (spec-deviations 3)
      w_theta += beta^theta dtheta(x)/dw_theta g_i

with rho_i = min(phi(u_i; theta(x_i)) / phi_i, b) (3.12), d rho/d theta = c_i d ln phi/d theta
(c_i = phi/phi_i below b, 0 where rho is clipped: 7.1.2, core/algorithms/estimators.py
``rho_and_grad_coef``), phi = N(theta, C) of (3.31) with ln phi = ln_norm - (u - theta)^T C^-1
(u - theta) / 2 and d ln phi / d theta = C^-1 (u - theta) (core/distributions.NormalDistribution),
and G of (7.1) (estimators ``bound_G``).

A minibatch of B samples is evaluated at the same weights and its steps summed before they are
applied, as the reference does: (a)-(c) add each sample's gradient into accumulators, then both
networks take the sum; a minibatch of one steps the weights straight away, which is the same
arithmetic (the gradient is the old weights' either way). The networks are core/kernels/
packed_nets.py's (nets.py's arithmetic in a layout that vectorises; its docstring says why); the
weights are copied into that layout at the start of a call and back at the end.

D is read by slot, not gathered: for a drawn slot t, ``Fx[t]`` is f(x_t) and ``After[t]`` is
[f(x_t'), u_t, r_t, ln phi_t, boot_t] (core/algorithms/irawc.py ``SlotRows``: D's float32
values promoted to float64 exactly, as the reference's ``astype`` does, and boot = gamma, or 0
where x_t' is not acceptable, as in ``IRAWC._samples``).
The random draws (the reshuffled t_i) and the statistics stay in Python. Buffers are allocated
once per call, none in the per-sample loop. tests/test_kernels_irawc.py checks it against the
reference.

``irawc_internal_loop`` runs an ArctanMLP actor (the cart-pole, MIMO) with phi = N(theta, C);
``lift_internal_loop`` the same steps with Robot Weightlifting's PD-blend actor (7.3.1) and
either phi = N(theta, C) or, for the labelled family (ILRAWC, SILRAWC: 6.4), phi^L of the stored
labels. ``fits`` says whether one of them takes an algorithm's actor and phi, ``run`` packs the
algorithm's weights, dimensions and hyperparameters and calls it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from irl.core.approximators import ArctanMLP
from irl.core.blend_policy import BlendPDPolicy
from irl.core.distributions import NormalDistribution
from irl.core.kernels.packed_nets import (
    OUT,
    G,
    add_scaled,
    backprop,
    forward,
    from_work,
    state_shape,
    to_work,
    work_shape,
)
from irl.core.labels import PDLabelDensity


@njit(cache=True, error_model="numpy", inline="always")
def normal_log_prob(U: np.ndarray, i: int, c0: int, S: np.ndarray, C_inv: np.ndarray,
                    log_norm: float, q: np.ndarray) -> float:
    """ln phi(u; theta) of N(theta, C) (3.31) at u = U[i, c0:c0 + m], theta = S[OUT] (the
    actor's output),
    and q = C^-1 (u - theta) = d ln phi/d theta (section 4.5) written into q:
    NormalDistribution.log_prob and grad_log_prob together."""
    m = C_inv.shape[0]
    s = 0.0
    for j in range(m):
        t = 0.0
        for k in range(m):  # (u - theta) @ C^-1, as the reference multiplies (C^-1 symmetric)
            t += (U[i, c0 + k] - S[OUT, k]) * C_inv[k, j]
        q[j] = t
        s += t * (U[i, c0 + j] - S[OUT, j])
    return log_norm - 0.5 * s


@njit(cache=True, error_model="numpy", inline="always")
def rho_and_grad_coef(logp_now: float, logp_old: float, b: float) -> tuple[float, float]:
    """rho = min(phi/phi_t, b) of (3.12) (b = 5, 7.1.2), and c with d rho/d theta =
    c d ln phi/d theta: phi/phi_t below b, 0 where the ratio is clipped (spec-deviations 3)."""
    ratio = math.exp(logp_now - logp_old)
    rho = b if ratio > b else ratio  # torch.clamp(max=b): a NaN stays NaN
    coef = ratio if ratio < b else 0.0
    return rho, coef


@njit(cache=True, error_model="numpy", inline="always")
def bound_G(g: float, theta: float, low: float, high: float, c: float) -> float:
    """G_j of (7.1) for one coordinate: g inside the box [low, high], at least c below it, at
    most -c above it (outside the box the step points back)."""
    if theta < low:
        g = max(g, c)
    if theta > high:
        g = min(g, -c)
    return g


@njit(cache=True, error_model="numpy", inline="always")
def minibatch_targets(k: int, Wc: np.ndarray, Wa: np.ndarray, Gc: np.ndarray, Ga: np.ndarray,
                      beta_c: float, beta_a: float):
    """Where a minibatch of ``k`` samples puts steps 4(b), (c) of Table 7.2, as (critic's,
    actor's, their step sizes): a minibatch of one into the weights at once (the gradient is
    the old weights' either way), a larger one into the sums (zeroed here), which the caller
    applies after its samples."""
    if k == 1:
        return Wc, Wa, beta_c, beta_a
    Gc[:] = 0.0
    Ga[:] = 0.0
    return Gc, Ga, 1.0, 1.0


@njit(cache=True, error_model="numpy")
def irawc_internal_loop(
    pa: np.ndarray, pc: np.ndarray, sizes: np.ndarray, hyper: np.ndarray, C_inv: np.ndarray,
    Fx: np.ndarray, After: np.ndarray, idx: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Table 7.2 step 4 for the n drawn slots ``idx`` of D (rows of Fx, After: the module
    docstring), the actor's flat weights ``pa`` and the critic's ``pc`` (ArctanMLP's layout)
    updated in place.

    sizes = [n_in, M^theta, m, M^V, B]; hyper = [beta^V, beta^theta, b, theta_low, theta_high,
    c of G, ln of N's normaliser]. Returns the last minibatch's d_i, rho_i and c_i.
    """
    n_in, Ha, m, Hc, B = sizes[0], sizes[1], sizes[2], sizes[3], sizes[4]
    beta_c, beta_a, rho_b = hyper[0], hyper[1], hyper[2]
    low, high, g_c, log_norm = hyper[3], hyper[4], hyper[5], hyper[6]
    n = idx.shape[0]
    c_r = n_in + m  # After's columns: f(x') [0, n_in), u [n_in, c_r), r, ln phi_t, boot
    Wa, Wc = np.zeros(work_shape(n_in, Ha, m)), np.zeros(work_shape(n_in, Hc, 1))
    to_work(pa, n_in, Ha, m, Wa)
    to_work(pc, n_in, Hc, 1, Wc)
    Ga, Gc = np.zeros_like(Wa), np.zeros_like(Wc)  # a minibatch's summed gradients
    Sa = np.zeros(state_shape(Ha, m))  # the actor at x: theta = Sa[OUT, :m]
    Sc, Sn = np.zeros(state_shape(Hc, 1)), np.zeros(state_shape(Hc, 1))  # the critic at x, x'
    q = np.empty(m)
    k_max = min(B, n)
    d, rho, coef = np.empty(k_max), np.empty(k_max), np.empty(k_max)
    k = 0
    for s in range(0, n, B):
        k = min(B, n - s)
        Tc, Ta, alpha_c, alpha_a = minibatch_targets(k, Wc, Wa, Gc, Ga, beta_c, beta_a)
        for j in range(k):
            i = idx[s + j]  # the slot t_i
            forward(Wc, n_in, Hc, 1, Fx, i, Sc)  # V(x_i)
            forward(Wa, n_in, Ha, m, Fx, i, Sa)  # theta(x_i)
            # rho_i = min(phi(u_i; theta(x_i)) / phi_i, b) (3.12), d rho/d theta = c_i q
            lp = normal_log_prob(After, i, n_in, Sa, C_inv, log_norm, q)
            rho[j], coef[j] = rho_and_grad_coef(lp, After[i, c_r + 1], rho_b)
            # step 4(a): d_i = r + gamma V(x') - V(x), at the minibatch's weights
            forward(Wc, n_in, Hc, 1, After, i, Sn)  # V(x'_i): After's first n_in columns
            d[j] = After[i, c_r] + After[i, c_r + 2] * Sn[OUT, 0] - Sc[OUT, 0]
            # step 4(b): critic along d_i rho_i dV/dw_V
            Sc[G, 0] = d[j] * rho[j]
            backprop(Wc, n_in, Hc, 1, Fx, i, Sc, Tc, alpha_c)
            # step 4(c): G (7.1) applied to d_i d rho/d theta (spec-deviations 3), back-propagated
            dc = d[j] * coef[j]
            for o in range(m):
                Sa[G, o] = bound_G(dc * q[o], Sa[OUT, o], low, high, g_c)
            backprop(Wa, n_in, Ha, m, Fx, i, Sa, Ta, alpha_a)
        if k > 1:  # the minibatch's summed steps, applied after all its samples
            add_scaled(Wc, Gc, beta_c)
            add_scaled(Wa, Ga, beta_a)
    from_work(Wa, n_in, Ha, m, pa)
    from_work(Wc, n_in, Hc, 1, pc)
    return d[:k], rho[:k], coef[:k]


# ---- Robot Weightlifting (7.3): the PD-blend actor of 7.3.1 and the label density of 6.4 ----

@njit(cache=True, error_model="numpy", inline="always")
def blend_forward(p: np.ndarray, divisor: float, angle_scale: float, X: np.ndarray, i: int,
                  S: np.ndarray) -> float:
    """theta(x) of 7.3.1 (core/blend_policy.BlendPDPolicy.forward) for x = X[i] into S[OUT]:
    theta = straight + w (bend - straight), w = 0.5 (1 - sin(pi y3 / divisor)),
    y3 = cos alpha_1 + cos alpha_2 + cos alpha_3, bend = p[:21], straight = [0, 0, 0, p[21:]].
    Returns w, all that ``blend_backprop`` needs."""
    y3 = 0.0
    for k in range(3):  # the angles are features 0, 2, 4 (alpha / angle_scale)
        y3 += math.cos(X[i, 2 * k] * angle_scale)
    w = 0.5 * (1.0 - math.sin(math.pi * y3 / divisor))
    for j in range(21):
        straight = p[18 + j] if j >= 3 else 0.0  # k_c^S = 0
        S[OUT, j] = straight + w * (p[j] - straight)
    return w


@njit(cache=True, error_model="numpy", inline="always")
def blend_backprop(w: float, S: np.ndarray, out: np.ndarray, alpha: float) -> None:
    """out += alpha (dtheta/dw_theta)^T g, g = S[G, :21] (BlendPDPolicy.vjp): w g on the bend
    gains, (1 - w) g on the straight ones (k_c^S is not a parameter)."""
    for j in range(21):
        out[j] += alpha * (w * S[G, j])
    for j in range(3, 21):
        out[18 + j] += alpha * ((1.0 - w) * S[G, j])


@njit(cache=True, error_model="numpy", inline="always")
def label_log_prob(U: np.ndarray, i: int, c0: int, S: np.ndarray, variance: float,
                   jitter: float, T: np.ndarray, q: np.ndarray) -> float:
    """ln phi^L(L; H, theta) of 6.4 for the stored [L, H] = U[i, c0:c0 + 18] (two instants: L
    (6), H (12)),
    theta = S[OUT], and q = d ln phi^L / d theta (core/labels.PDLabelDensity with n = 2):

      z_a = [1, alpha_a, alpha_dot_a],  M = Z Z^T + jitter (1 + tr M) I,  E = L - Z Gains^T,
      R = (sigma^2 M)^-1 E,  ln phi^L = -(6 ln 2 pi + 3 ln det M + 6 ln sigma^2 + E . R) / 2,
      q = [G_:,0, -G_:,1:4, -G_:,4:7] with G = R^T Z,

    Gains = [k_c, -K_p, -K_v] (3 x 7), so that tau*_a = Gains z_a. M^-1 E and ln det M by the
    2 x 2 LU with partial pivoting that the reference's solve and logdet perform. T (6, 7) is
    scratch: rows 0-1 Z, 2-3 E, 4-5 R."""
    for a in range(2):
        T[a, 0] = 1.0
        for c in range(6):
            T[a, 1 + c] = U[i, c0 + 6 + 6 * a + c]
    m00, m01, m11 = 0.0, 0.0, 0.0
    for c in range(7):
        m00 += T[0, c] * T[0, c]
        m01 += T[0, c] * T[1, c]
        m11 += T[1, c] * T[1, c]
    eps = jitter * (1.0 + (m00 + m11))
    m00 += eps
    m11 += eps
    for a in range(2):  # E = L - Z Gains^T
        for r in range(3):
            s = S[OUT, r] * T[a, 0]
            for c in range(3):
                s -= S[OUT, 3 + 3 * r + c] * T[a, 1 + c]  # -K_p alpha_a
            for c in range(3):
                s -= S[OUT, 12 + 3 * r + c] * T[a, 4 + c]  # -K_v alpha_dot_a
            T[2 + a, r] = U[i, c0 + 3 * a + r] - s
    # M = P^T L U: pivot on the larger of M's first column (row 1 only if strictly larger)
    swap = abs(m01) > abs(m00)
    u00, u01, other0, other1 = (m01, m11, m00, m01) if swap else (m00, m01, m01, m11)
    ell = other0 / u00
    u11 = other1 - ell * u01
    logdet = math.log(abs(u00)) + math.log(abs(u11))
    quad = 0.0
    for r in range(3):
        b0, b1 = (T[3, r], T[2, r]) if swap else (T[2, r], T[3, r])
        x1 = (b1 - ell * b0) / u11
        x0 = (b0 - u01 * x1) / u00
        T[4, r], T[5, r] = x0 / variance, x1 / variance
        quad += T[2, r] * T[4, r] + T[3, r] * T[5, r]
    lp = -0.5 * ((6.0 * math.log(2.0 * math.pi) + (3.0 * logdet + 6.0 * math.log(variance)))
                 + quad)
    for r in range(3):
        q[r] = T[4, r] * T[0, 0] + T[5, r] * T[1, 0]
        for c in range(3):
            q[3 + 3 * r + c] = -(T[4, r] * T[0, 1 + c] + T[5, r] * T[1, 1 + c])
            q[12 + 3 * r + c] = -(T[4, r] * T[0, 4 + c] + T[5, r] * T[1, 4 + c])
    return lp


@njit(cache=True, error_model="numpy")
def lift_internal_loop(
    pa: np.ndarray, pc: np.ndarray, sizes: np.ndarray, hyper: np.ndarray, C_inv: np.ndarray,
    Fx: np.ndarray, After: np.ndarray, idx: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``irawc_internal_loop`` for Robot Weightlifting (7.3): the same steps 4(a)-(c) with the
    PD-blend actor of 7.3.1 (39 parameters ``pa``, updated in place as they are) and, for the
    labelled family (6.4, ``sizes[3]`` = 1), phi^L of the stored [L, H] instead of
    phi = N(theta, C) of u.

    sizes = [n_in, M^V, B, labelled]; hyper = [beta^V, beta^theta, b, theta_low, theta_high,
    c of G, ln of N's normaliser, the blend's divisor, its angle scale, sigma^2, phi^L's
    jitter]. Returns the last minibatch's d_i, rho_i and c_i.
    """
    n_in, Hc, B, labelled = sizes[0], sizes[1], sizes[2], sizes[3] == 1
    beta_c, beta_a, rho_b = hyper[0], hyper[1], hyper[2]
    low, high, g_c, log_norm = hyper[3], hyper[4], hyper[5], hyper[6]
    divisor, angle_scale, variance, jitter = hyper[7], hyper[8], hyper[9], hyper[10]
    m, n = 21, idx.shape[0]
    c_r = After.shape[1] - 3  # After's columns: f(x') [0, n_in), u [n_in, c_r), r, ln phi_t, boot
    Wc = np.zeros(work_shape(n_in, Hc, 1))
    to_work(pc, n_in, Hc, 1, Wc)
    Gc, Ga = np.zeros_like(Wc), np.zeros_like(pa)  # a minibatch's summed gradients
    Sa = np.zeros((5, m))  # the actor at x: theta = Sa[OUT], its direction Sa[G]
    Sc, Sn = np.zeros(state_shape(Hc, 1)), np.zeros(state_shape(Hc, 1))  # the critic at x, x'
    q, T = np.empty(m), np.empty((6, 7))
    k_max = min(B, n)
    d, rho, coef = np.empty(k_max), np.empty(k_max), np.empty(k_max)
    k = 0
    for s in range(0, n, B):
        k = min(B, n - s)
        Tc, Ta, alpha_c, alpha_a = minibatch_targets(k, Wc, pa, Gc, Ga, beta_c, beta_a)
        for j in range(k):
            i = idx[s + j]  # the slot t_i
            forward(Wc, n_in, Hc, 1, Fx, i, Sc)  # V(x_i)
            w = blend_forward(pa, divisor, angle_scale, Fx, i, Sa)  # theta(x_i), 7.3.1
            # rho_i = min(phi(u_i; theta(x_i)) / phi_i, b) (3.12), d rho/d theta = c_i q;
            # the labelled family: phi^L(L_i; H_i, theta(x_i)) / phi^L_i (6.4)
            if labelled:
                lp = label_log_prob(After, i, n_in, Sa, variance, jitter, T, q)
            else:
                lp = normal_log_prob(After, i, n_in, Sa, C_inv, log_norm, q)
            rho[j], coef[j] = rho_and_grad_coef(lp, After[i, c_r + 1], rho_b)
            # step 4(a): d_i = r + gamma V(x') - V(x), at the minibatch's weights
            forward(Wc, n_in, Hc, 1, After, i, Sn)  # V(x'_i): After's first n_in columns
            d[j] = After[i, c_r] + After[i, c_r + 2] * Sn[OUT, 0] - Sc[OUT, 0]
            # step 4(b): critic along d_i rho_i dV/dw_V
            Sc[G, 0] = d[j] * rho[j]
            backprop(Wc, n_in, Hc, 1, Fx, i, Sc, Tc, alpha_c)
            # step 4(c): G (7.1) applied to d_i d rho/d theta (spec-deviations 3), back-propagated
            dc = d[j] * coef[j]
            for o in range(m):
                Sa[G, o] = bound_G(dc * q[o], Sa[OUT, o], low, high, g_c)
            blend_backprop(w, Sa, Ta, alpha_a)
        if k > 1:  # the minibatch's summed steps, applied after all its samples
            add_scaled(Wc, Gc, beta_c)
            for w_ in range(pa.shape[0]):
                pa[w_] += beta_a * Ga[w_]
    from_work(Wc, n_in, Hc, 1, pc)
    return d[:k], rho[:k], coef[:k]


# ---- the calls ---------------------------------------------------------------------------------

def fits(actor: object, dist: object) -> bool:
    """Whether a kernel here runs this actor and phi: an ArctanMLP with N(theta, C)
    (``irawc_internal_loop``), or the lift's PD blend (7.3.1) with N(theta, C) or with phi^L of
    two instants (6.4, ``lift_internal_loop``)."""
    labels = getattr(dist, "density", None)  # core/algorithms/labelled.LabelPhi
    if isinstance(actor, ArctanMLP):
        return isinstance(dist, NormalDistribution)
    return isinstance(actor, BlendPDPolicy) and (
        isinstance(dist, NormalDistribution)
        or (isinstance(labels, PDLabelDensity) and labels.n == 2))


def run(algo, Fx: np.ndarray, After: np.ndarray,
        idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Table 7.2 step 4 over the drawn slots ``idx`` of D (``SlotRows``' Fx, After) for the
    IRAWC ``algo`` (its actor and phi ``fits``), the weights updated in place
    (``tensor.numpy()`` shares the tensors' memory); the last minibatch's d_i, rho_i, c_i."""
    a, actor, critic, dist = algo.a, algo.actor, algo.critic, algo.dist
    steps = [a.beta_critic, algo.beta_actor, a.rho_b, a.theta_low, a.theta_high, a.g_c]
    if isinstance(actor, ArctanMLP):
        return irawc_internal_loop(
            actor.params.numpy(), critic.params.numpy(),
            np.array([actor.n_in, actor.n_hidden, actor.n_out, critic.n_hidden, a.minibatch]),
            np.array([*steps, dist.log_norm]), dist.C_inv.numpy(), Fx, After, idx)
    labelled, C_inv, normal = lift_phi(dist)
    return lift_internal_loop(
        actor.params.numpy(), critic.params.numpy(),
        np.array([critic.n_in, critic.n_hidden, a.minibatch, labelled]),
        np.array([*steps, normal[0], actor.divisor, actor.angle_scale, *normal[1:]]),
        C_inv, Fx, After, idx)


def lift_phi(dist: object) -> tuple[int, np.ndarray, list[float]]:
    """The lift kernels' phi: whether it is phi^L (1) or N(theta, C) (0), C^-1 and [ln of N's
    normaliser, sigma^2, phi^L's jitter], the unused ones 0."""
    labels = getattr(dist, "density", None)  # core/algorithms/labelled.LabelPhi
    if labels is not None:
        return 1, np.zeros((1, 1)), [0.0, labels.variance, labels.jitter]
    return 0, dist.C_inv.numpy(), [dist.log_norm, 0.0, 0.0]
