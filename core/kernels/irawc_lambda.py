"""IRAWC(lambda)'s and SIRAWC(lambda)'s internal loop (6.1, 6.2; 7.1.3), compiled: one call runs
every minibatch of one ``IRAWC.update(n)``, as core/algorithms/irawc_lambda.py does on torch.

Hold it beside irawc_lambda.py (the module docstring's readings of (6.14) and (6.15), ``_chain``,
``chain_td``, ``lambda_sequence``) and irawc.py (``_minibatch``). For each drawn t_i, at the
minibatch's weights:

  rho_i = min(phi(u_i; theta(x_i)) / phi_i, b), c_i (0 where clipped)         (3.12), 7.1.2
  (a) d_i = q-hat*_{t_i} - V(x_{t_i}) = sum_{k=0}^{L} (prod_{m=1}^{k} gamma rho_{j_m}) d_k
      (6.14) unrolled along the chain j_0 = t_i, j_{k+1} = successor[j_k], d_k the one-step
      temporal difference of event j_k, rho_{j_m} of (6.8), stopping at the first level L whose
      xi_L >= lambda_{i+L} (6.15) or which has no successor the draw may visit
  (b) w_V     += beta^V d_i rho_i dV(x_i)/dw_V
  (c) w_theta += beta^theta dtheta(x_i)/dw_theta G(d_i d rho_i/d theta, theta(x_i))     (7.1)

What differs from the torch path, and why it gives the same numbers:
- D is read by slot, not gathered: f(x), f(x'), u, r, ln phi_t and boot of every slot come from
  two float64 rows computed once per five (IRAWC's ``SlotRows``; D's float32 values promoted
  exactly, as ``astype`` does), and the chain from the successor links. The draws (t_i, the
  levels G, the xi's) are made in Python from the algorithm's Generator, in the order and sizes
  of ``_samples``; ``chain_depth`` below is its walk that finds how deep each draw may go (the
  number of xi's it draws).
- The recursion is walked level by level, and V and rho of a level it does not reach are not
  evaluated (the torch path evaluates them and multiplies them by zero). The lambdas are
  ``lambda_sequence``'s closed form, one level at a time: c^k, b^k with every earlier lambda at
  lambda_max (a level after a lambda below lambda_max gets lambda 0, so the walk stops there).
- A minibatch's gradients are summed as each d_i is known (their weights do not move until the
  minibatch ends), a minibatch of one steps the weights at once: core/kernels/irawc.py's scheme.
- The networks are core/kernels/packed_nets.py's (Cephes arctan, vectorised loops, one work
  array per network and one state array per evaluation), the sums in another order than
  torch's BLAS: equal to ~1e-14 relative, not bitwise
  (tests/test_kernels_irawc_lambda.py).

``irawc_lambda_internal_loop`` runs an ArctanMLP actor (the cart-pole, MIMO) with
phi = N(theta, C); ``lift_lambda_internal_loop`` the same steps with Robot Weightlifting's
PD-blend actor (7.3.1) and either phi = N(theta, C) or, for the labelled family (ILRAWC(lambda),
SILRAWC(lambda): 6.4), phi^L of the stored labels, as core/kernels/irawc.py's
``lift_internal_loop`` does for IRAWC: its actor (``blend_forward``, ``blend_backprop``) and
its phi^L (``label_log_prob``), at level 0 and at every deeper level the recursion reaches.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from irl.core.kernels.irawc import (
    blend_backprop,
    blend_forward,
    bound_G,
    label_log_prob,
    minibatch_targets,
    normal_log_prob,
    rho_and_grad_coef,
)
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


@njit(cache=True, error_model="numpy")
def chain_depth(idx: np.ndarray, levels: np.ndarray, successor: np.ndarray) -> np.ndarray:
    """How deep the recursion of each draw may go: successor links followed from t_i, at most
    levels[i] (its G) of them (``IRAWCLambda._samples``' walk, draw by draw)."""
    depth = np.zeros(len(idx), dtype=np.int64)
    for i in range(len(idx)):
        j, k = idx[i], 0
        while k < levels[i] and successor[j] >= 0:
            j = successor[j]
            k += 1
        depth[i] = k
    return depth


@njit(cache=True, error_model="numpy")
def lambda_k(c: float, b: float, step: float, lam_max: float, ups_max: float) -> float:
    """lambda_{i+k} of (6.15) from c^k, b^k and gamma rho_{i+k+1}, as ``lambda_sequence``:
    lambda_max while Upsilon_i^k = b^k + a^k lambda_max fits under Upsilon_max, the quotient
    (Upsilon_max - b^k) / a^k clipped into [0, lambda_max] where it does not, 0 once b^k is past
    Upsilon_max."""
    a = c * step  # a^k = c^k gamma rho_{i+k+1}
    if b + a * lam_max <= ups_max:
        return lam_max
    if b > ups_max:
        return 0.0
    part = (ups_max - b) / (a if a > 0 else 1.0)  # a > 0 wherever the quotient is used
    return min(max(part, 0.0), lam_max)


@njit(cache=True, error_model="numpy", inline="always")
def follow(lp_l: float, jn: int, xi_k: float, rho_i: float, w: float, V_next: float,
           tail: float, p: float, b: float, Wc: np.ndarray, n_in: int, Hc: int,
           After: np.ndarray, Sn: np.ndarray, c_r: int, rho_b: float, gamma: float,
           lam_max: float, ups_max: float) -> tuple[bool, float, float, float, float, float]:
    """Level lev + 1 of the walk, the event jn = j_{lev+1} with ln phi(u_jn; theta(x_jn)) =
    ``lp_l`` at the minibatch's weights: whether the recursion (6.14) reaches it (xi_lev <
    lambda_{i+lev} of (6.15)) and the walk's w = prod gamma rho_{j_m}, V(x'_{jn}), the tail sum,
    p = c^k / rho_i and b^k after it (unchanged where it is not reached)."""
    step = gamma * rho_and_grad_coef(lp_l, After[jn, c_r + 1], rho_b)[0]  # gamma rho_jn (6.8)
    lam = lambda_k(rho_i * p, b, step, lam_max, ups_max)  # lambda_{i+lev} (6.15); c^k = rho_i p
    if not xi_k < lam / lam_max:  # (6.14): xi >= lambda, bootstrap here
        return False, w, V_next, tail, p, b
    w *= step
    V_x = V_next  # V(x_{j_{lev+1}}) = V(x'_{j_lev}): the same stored state
    forward(Wc, n_in, Hc, 1, After, jn, Sn)
    V_next = Sn[OUT, 0]
    tail += w * (After[jn, c_r] + After[jn, c_r + 2] * V_next - V_x)
    # c^{lev+1}, b^{lev+1} as lambda_sequence has them, every earlier lambda at lambda_max:
    # past a lambda below it the next is 0, and the walk stops there
    p *= lam_max * step
    b += rho_i * p
    return True, w, V_next, tail, p, b


@njit(cache=True, error_model="numpy")
def irawc_lambda_internal_loop(
    pa: np.ndarray, pc: np.ndarray, sizes: np.ndarray, hyper: np.ndarray, C_inv: np.ndarray,
    Fx: np.ndarray, After: np.ndarray, successor: np.ndarray,
    idx: np.ndarray, depth: np.ndarray, xi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 4(a)-(c) for the draws t_i = idx, the actor's flat weights ``pa`` and the critic's
    ``pc`` (ArctanMLP's layout) updated in place. Returns the last minibatch's d_i, rho_i, c_i.

    D by slot: Fx[t] = f(x_t), After[t] = [f(x_t'), u_t, r_t, ln phi_t, boot_t] (IRAWC's
    ``SlotRows``, boot = gamma or 0 where x_t' is not acceptable); successor the links of
    (6.14). The draws: depth[i] the deepest level draw i may reach (``chain_depth``),
    xi its xi_k / lambda_max, k < depth[i], one after another (``Chains.xi``).
    sizes = [n_in, M^theta, m, M^V, B]; hyper = [beta^V, beta^theta, b, theta_low, theta_high,
    c of G, ln of N's normaliser, gamma, lambda_max, Upsilon_max].
    """
    n_in, Ha, m, Hc, B = sizes[0], sizes[1], sizes[2], sizes[3], sizes[4]
    beta_c, beta_a, rho_b = hyper[0], hyper[1], hyper[2]
    low, high, g_c, log_norm = hyper[3], hyper[4], hyper[5], hyper[6]
    gamma, lam_max, ups_max = hyper[7], hyper[8], hyper[9]
    n = idx.shape[0]
    c_r = n_in + m  # After's columns: f(x') [0, n_in), u [n_in, c_r), r, ln phi_t, boot
    Wa, Wc = np.zeros(work_shape(n_in, Ha, m)), np.zeros(work_shape(n_in, Hc, 1))
    to_work(pa, n_in, Ha, m, Wa)  # the weights in packed_nets' work layout
    to_work(pc, n_in, Hc, 1, Wc)
    Ga, Gc = np.zeros_like(Wa), np.zeros_like(Wc)  # a minibatch's summed gradients
    Sa = np.zeros(state_shape(Ha, m))  # the actor at x_{t_i}: theta = Sa[OUT, :m], kept for (c)
    Sc = np.zeros(state_shape(Hc, 1))  # the critic at x_{t_i}: kept for (b)
    Sn = np.zeros(state_shape(Hc, 1))  # the critic at a level's x'
    Sl = np.zeros(state_shape(Ha, m))  # the actor at a deeper level's x
    q, q_l = np.empty(m), np.empty(m)
    k_max = min(B, n)
    d, rho, coef = np.empty(k_max), np.empty(k_max), np.empty(k_max)
    x0 = 0  # draw i's xi's start at xi[x0]
    k = 0
    for s in range(0, n, B):
        k = min(B, n - s)
        Tc, Ta, alpha_c, alpha_a = minibatch_targets(k, Wc, Wa, Gc, Ga, beta_c, beta_a)
        for j in range(k):
            t = idx[s + j]
            forward(Wc, n_in, Hc, 1, Fx, t, Sc)  # V(x_{t_i})
            forward(Wa, n_in, Ha, m, Fx, t, Sa)  # theta(x_{t_i})
            # rho_i = min(phi(u_i; theta(x_i)) / phi_i, b) (3.12), d rho/d theta = c_i q
            lp = normal_log_prob(After, t, n_in, Sa, C_inv, log_norm, q)
            rho_i, coef[j] = rho_and_grad_coef(lp, After[t, c_r + 1], rho_b)
            rho[j] = rho_i
            # step 4(a): d_i = q-hat*_{t_i} - V(x_{t_i}) by (6.14) with the lambdas of (6.15)
            forward(Wc, n_in, Hc, 1, After, t, Sn)  # f(x') is After's first n_in columns
            V_next = Sn[OUT, 0]  # V(x'_{j_0})
            d_0 = After[t, c_r] + After[t, c_r + 2] * V_next - Sc[OUT, 0]  # level 0's d
            tail = 0.0  # sum_{k>=1} (prod_{m=1}^{k} gamma rho_{j_m}) d_k, levels reached
            w, b, p = 1.0, rho_i, 1.0  # prod gamma rho_{j_m}; b^k of (6.15); p = c^k / rho_i
            jk = t  # the event j_k
            for lev in range(depth[s + j]):  # level lev + 1 exists: is it reached?
                jn = successor[jk]  # j_{lev+1}; its x is x'_{j_lev}
                forward(Wa, n_in, Ha, m, Fx, jn, Sl)
                lp_l = normal_log_prob(After, jn, n_in, Sl, C_inv, log_norm, q_l)
                reached, w, V_next, tail, p, b = follow(
                    lp_l, jn, xi[x0 + lev], rho_i, w, V_next, tail, p, b, Wc, n_in, Hc, After,
                    Sn, c_r, rho_b, gamma, lam_max, ups_max)
                if not reached:
                    break
                jk = jn
            x0 += depth[s + j]
            d[j] = d_0 + tail
            # step 4(b): critic along d_i rho_i dV/dw_V
            Sc[G, 0] = d[j] * rho_i
            backprop(Wc, n_in, Hc, 1, Fx, t, Sc, Tc, alpha_c)
            # step 4(c): G (7.1) applied to d_i d rho/d theta (spec-deviations 3)
            dc = d[j] * coef[j]
            for o in range(m):
                Sa[G, o] = bound_G(dc * q[o], Sa[OUT, o], low, high, g_c)
            backprop(Wa, n_in, Ha, m, Fx, t, Sa, Ta, alpha_a)
        if k > 1:  # the minibatch's summed steps, applied after all its samples
            add_scaled(Wc, Gc, beta_c)
            add_scaled(Wa, Ga, beta_a)
    from_work(Wa, n_in, Ha, m, pa)
    from_work(Wc, n_in, Hc, 1, pc)
    return d[:k], rho[:k], coef[:k]


@njit(cache=True, error_model="numpy")
def lift_lambda_internal_loop(
    pa: np.ndarray, pc: np.ndarray, sizes: np.ndarray, hyper: np.ndarray, C_inv: np.ndarray,
    Fx: np.ndarray, After: np.ndarray, successor: np.ndarray,
    idx: np.ndarray, depth: np.ndarray, xi: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``irawc_lambda_internal_loop`` for Robot Weightlifting (7.3): the same steps 4(a)-(c)
    and chain with the PD-blend actor of 7.3.1 (39 parameters ``pa``, updated in place as they
    are) and, for the labelled family (6.4, ``sizes[3]`` = 1), phi^L of the stored [L, H]
    instead of phi = N(theta, C) of u, at level 0 and at the deeper levels alike.

    sizes = [n_in, M^V, B, labelled]; hyper = [beta^V, beta^theta, b, theta_low, theta_high,
    c of G, ln of N's normaliser, the blend's divisor, its angle scale, sigma^2, phi^L's
    jitter, gamma, lambda_max, Upsilon_max]. Returns the last minibatch's d_i, rho_i and c_i.
    """
    n_in, Hc, B, labelled = sizes[0], sizes[1], sizes[2], sizes[3] == 1
    beta_c, beta_a, rho_b = hyper[0], hyper[1], hyper[2]
    low, high, g_c, log_norm = hyper[3], hyper[4], hyper[5], hyper[6]
    divisor, angle_scale, variance, jitter = hyper[7], hyper[8], hyper[9], hyper[10]
    gamma, lam_max, ups_max = hyper[11], hyper[12], hyper[13]
    m, n = 21, idx.shape[0]
    c_r = After.shape[1] - 3  # After's columns: f(x') [0, n_in), u [n_in, c_r), r, ln phi_t, boot
    Wc = np.zeros(work_shape(n_in, Hc, 1))
    to_work(pc, n_in, Hc, 1, Wc)
    Gc, Ga = np.zeros_like(Wc), np.zeros_like(pa)  # a minibatch's summed gradients
    Sa = np.zeros((5, m))  # the actor at x_{t_i}: theta = Sa[OUT], its direction Sa[G]
    Sl = np.zeros((5, m))  # the actor at a deeper level's x
    Sc, Sn = np.zeros(state_shape(Hc, 1)), np.zeros(state_shape(Hc, 1))  # the critic at x, x'
    q, q_l, T = np.empty(m), np.empty(m), np.empty((6, 7))
    k_max = min(B, n)
    d, rho, coef = np.empty(k_max), np.empty(k_max), np.empty(k_max)
    x0 = 0  # draw i's xi's start at xi[x0]
    k = 0
    for s in range(0, n, B):
        k = min(B, n - s)
        Tc, Ta, alpha_c, alpha_a = minibatch_targets(k, Wc, pa, Gc, Ga, beta_c, beta_a)
        for j in range(k):
            t = idx[s + j]
            forward(Wc, n_in, Hc, 1, Fx, t, Sc)  # V(x_{t_i})
            w = blend_forward(pa, divisor, angle_scale, Fx, t, Sa)  # theta(x_{t_i}), 7.3.1
            # rho_i = min(phi(u_i; theta(x_i)) / phi_i, b) (3.12), d rho/d theta = c_i q;
            # the labelled family: phi^L(L_i; H_i, theta(x_i)) / phi^L_i (6.4)
            if labelled:
                lp = label_log_prob(After, t, n_in, Sa, variance, jitter, T, q)
            else:
                lp = normal_log_prob(After, t, n_in, Sa, C_inv, log_norm, q)
            rho_i, coef[j] = rho_and_grad_coef(lp, After[t, c_r + 1], rho_b)
            rho[j] = rho_i
            # step 4(a): d_i = q-hat*_{t_i} - V(x_{t_i}) by (6.14) with the lambdas of (6.15)
            forward(Wc, n_in, Hc, 1, After, t, Sn)  # f(x') is After's first n_in columns
            V_next = Sn[OUT, 0]  # V(x'_{j_0})
            d_0 = After[t, c_r] + After[t, c_r + 2] * V_next - Sc[OUT, 0]  # level 0's d
            tail = 0.0  # sum_{k>=1} (prod_{m=1}^{k} gamma rho_{j_m}) d_k, levels reached
            w_k, b, p = 1.0, rho_i, 1.0  # prod gamma rho_{j_m}; b^k of (6.15); p = c^k / rho_i
            jk = t  # the event j_k
            for lev in range(depth[s + j]):  # level lev + 1 exists: is it reached?
                jn = successor[jk]  # j_{lev+1}; its x is x'_{j_lev}
                blend_forward(pa, divisor, angle_scale, Fx, jn, Sl)
                if labelled:
                    lp_l = label_log_prob(After, jn, n_in, Sl, variance, jitter, T, q_l)
                else:
                    lp_l = normal_log_prob(After, jn, n_in, Sl, C_inv, log_norm, q_l)
                reached, w_k, V_next, tail, p, b = follow(
                    lp_l, jn, xi[x0 + lev], rho_i, w_k, V_next, tail, p, b, Wc, n_in, Hc,
                    After, Sn, c_r, rho_b, gamma, lam_max, ups_max)
                if not reached:
                    break
                jk = jn
            x0 += depth[s + j]
            d[j] = d_0 + tail
            # step 4(b): critic along d_i rho_i dV/dw_V
            Sc[G, 0] = d[j] * rho_i
            backprop(Wc, n_in, Hc, 1, Fx, t, Sc, Tc, alpha_c)
            # step 4(c): G (7.1) applied to d_i d rho/d theta (spec-deviations 3)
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
