"""The one-step algorithms compiled: RAWC (Table 4.1), RAWC(lambda) (Table 4.2), AD-HDP
(Table 7.5) and OLM-HDP (Table 7.6), one compiled call per control step's ``learn(tr)``.

Each kernel does the steps of its torch reference (core/algorithms/rawc.py, rawc_lambda.py,
adhdp.py, olmhdp.py) in the same order, with the same step comments, on the same numbers: the
features f(x_t), f(x_{t+1}) come from ``plant.features`` in numpy as there (one state at a
time, remembered by ``LastFeatures``: a step's x_t is the last step's x_{t+1}), and the
networks' flat float64 parameters (ArctanMLP's layout, core/kernels/nets.py) are the torch
tensors' storage, updated in place through their numpy views (``tensor.numpy()`` shares
memory, so the checkpoints, the published weights and the torch forward passes see every
step). Per element the arithmetic is the reference's; only the order of the sums inside a
matrix product (BLAS) and the last bit of an arctan may differ, so the backends agree to
~1e-15 relative per step and ~1e-13 after hundreds (tests/test_kernels_onestep.py).

The networks' arithmetic is core/kernels/packed_nets.py's (vectorised arctan, a work layout
per network), the same numbers as nets.py to an ulp, ~1.5x faster per step here. The
``*Kernel`` classes hold what a kernel call needs besides the transition: the parameter views,
the dimensions and hyperparameters packed in two small arrays (numba's dispatch costs per
argument), and one preallocated workspace, so that a call allocates nothing in numba. The
normal density's ln phi and its gradient are here too, for the compiled policy (core/policy.py,
its one forward pass by nets.py) and RAWC's actor step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Protocol

import numpy as np
from numba import njit

from irl.core.config import ConfigError
from irl.core.kernels import packed_nets as fn
from irl.core.kernels.nets import mlp_forward
from irl.core.kernels.packed_nets import GA, OUT, G


class Transition(Protocol):
    """What a kernel reads of core/algorithms/base.Transition (not imported: the policy
    imports this module, and base imports the policy)."""

    x: np.ndarray
    u: np.ndarray
    r: float
    x_next: np.ndarray
    terminal: bool


# ---- phi = N(theta, C), eq. (3.31) ----------------------------------------------------------

@njit(cache=True)
def normal_log_prob(u: np.ndarray, theta: np.ndarray, C_inv: np.ndarray,
                    log_norm: float) -> float:
    """ln phi(u; theta) = log_norm - (u - theta)^T C^-1 (u - theta) / 2 (NormalDistribution)."""
    m = theta.shape[0]
    s = 0.0
    for j in range(m):
        t = 0.0
        for k in range(m):
            t += (u[k] - theta[k]) * C_inv[k, j]
        s += t * (u[j] - theta[j])
    return log_norm - 0.5 * s


@njit(cache=True)
def normal_grad_log_prob(u: np.ndarray, theta: np.ndarray, C_inv: np.ndarray,
                         out: np.ndarray) -> None:
    """d ln phi/d theta = C^-1 (u - theta) (section 4.5; C^-1 symmetric), into ``out``."""
    m = theta.shape[0]
    for j in range(m):
        s = 0.0
        for k in range(m):
            s += (u[k] - theta[k]) * C_inv[k, j]
        out[j] = s


@njit(cache=True)
def policy_forward(p: np.ndarray, n_in: int, H: int, n_out: int, x: np.ndarray,
                   ws: np.ndarray) -> np.ndarray:
    """theta(x; w) of the arctan actor, as a new array (the policy hands it on)."""
    theta = np.empty(n_out)
    mlp_forward(p, n_in, H, n_out, x, ws[:H], ws[H : 2 * H], theta)
    return theta


# ---- pieces the tables share ------------------------------------------------------------------
#
# The networks run in packed_nets' work layout (one 2-d array per network: rows W1^T, b1, W2,
# b2), copied in from ArctanMLP's flat vector at the start of a call and out at its end; a
# network's per-sample state S (rows A = a, HID = h, OUT = y, GA, G = the direction g) is one
# more 2-d array. All of them are slabs ``wk[k]`` of one 3-d workspace: one argument, no
# allocation (the slab numbering is each kernel's own, listed where it starts).

_NB = dict(cache=True, error_model="numpy")  # as packed_nets: IEEE, in the written order


# packed_nets' forward and backprop are inlined (numba IR) wherever they are called. Called
# through these two, they are compiled once for all the kernels here: OLM-HDP's ~20 passes
# inlined took ~30 s to compile, through these ~7 s, at the same speed (a call is a few ns).
# The small helpers below are inlined: called, their slices and calls cost OLM-HDP ~2 us.
@njit(**_NB)
def _forward(W: np.ndarray, n_in: int, H: int, n_out: int, X: np.ndarray, i: int,
             S: np.ndarray) -> None:
    fn.forward(W, n_in, H, n_out, X, i, S)


@njit(**_NB)
def _backprop(W: np.ndarray, n_in: int, H: int, n_out: int, X: np.ndarray, i: int,
              S: np.ndarray, out: np.ndarray, alpha: float) -> None:
    fn.backprop(W, n_in, H, n_out, X, i, S, out, alpha)


@njit(**_NB, inline="always")
def _input_grad(W: np.ndarray, n_in: int, H: int, n_out: int, S: np.ndarray, col0: int,
                out: np.ndarray) -> None:
    """out[c] = [((g W2) / (1 + a^2)) W1]_{col0 + c}, g = S[G]: ArctanMLP.input_vjp at the
    sample whose forward pass left S, only the inputs col0 .. col0 + len(out) (the action's,
    for dQ/du: every input's column is a sum of its own)."""
    fn.hidden_grad(W, n_in, H, n_out, S)
    for c in range(out.shape[0]):
        s = 0.0
        for j in range(H):
            s += S[GA, j] * W[col0 + c, j]  # row col0 + c of the work layout: W1[:, col0 + c]
        out[c] = s


@njit(**_NB, inline="always")
def _with_action(f: np.ndarray, i: int, a: np.ndarray, scale: float, Z: np.ndarray,
                 zi: int) -> None:
    """Z[zi] = [f(x_i), a / action_scale], the input of a network of (x, u) (acd.py)."""
    n = f.shape[1]
    for k in range(n):
        Z[zi, k] = f[i, k]
    for j in range(a.shape[0]):
        Z[zi, n + j] = a[j] / scale


@njit(**_NB, inline="always")
def _bound_G(g: np.ndarray, theta: np.ndarray, low: float, high: float, c: float) -> int:
    """G of (7.1) in place (estimators.bound_G): g_j where theta_j is in the box, max{g_j, c}
    below it, min{g_j, -c} above it. Returns the coordinates outside the box (the stats'
    'clipped', OneStepACD.outside_box)."""
    out = 0
    for j in range(g.shape[0]):
        if theta[j] < low:
            g[j] = max(g[j], c)
            out += 1
        elif theta[j] > high:
            g[j] = min(g[j], -c)
            out += 1
    return out


@njit(**_NB, inline="always")
def _td(WC: np.ndarray, n_x: int, Hc: int, f: np.ndarray, r: float, terminal: bool,
        gamma: float, SC: np.ndarray) -> float:
    """Step 3 of Tables 4.1, 4.2: d_t = r_{t+1} + gamma V(x_{t+1}) - V(x_t), no bootstrap
    when x_{t+1} is not acceptable (spec-deviations 2). Leaves V(x_t)'s state in SC."""
    v_next = 0.0
    if not terminal:
        _forward(WC, n_x, Hc, 1, f, 1, SC)
        v_next = SC[OUT, 0]
    _forward(WC, n_x, Hc, 1, f, 0, SC)  # V(x_t) last: its state is step 5's
    return r + gamma * v_next - SC[OUT, 0]


# ---- RAWC, Table 4.1 ----------------------------------------------------------------------------

@njit(**_NB)
def rawc_learn(pa: np.ndarray, pc: np.ndarray, dims: np.ndarray, hp: np.ndarray,
               C_inv: np.ndarray, f: np.ndarray, u: np.ndarray, r: float, terminal: bool,
               wk: np.ndarray) -> float:
    """Steps 3-5 of Table 4.1 for one transition; returns d_t.

    dims = (n_x, M^theta, m, M^V), hp = (gamma, beta^theta, beta^V), f = [f(x_t), f(x_{t+1})];
    slabs: 0, 1 the actor's work and state, 2, 3 the critic's.
    """
    n_x, Ha, m, Hc = dims[0], dims[1], dims[2], dims[3]
    gamma, beta_a, beta_c = hp[0], hp[1], hp[2]
    WA, SA, WC, SC = wk[0], wk[1], wk[2], wk[3]
    fn.to_work(pa, n_x, Ha, m, WA)
    fn.to_work(pc, n_x, Hc, 1, WC)
    # Step 3: d_t = r + gamma V(x_{t+1}) - V(x_t); terminal: no bootstrap (spec-deviations 2).
    d = _td(WC, n_x, Hc, f, r, terminal, gamma, SC)
    _forward(WA, n_x, Ha, m, f, 0, SA)
    # Step 4 (4.15): back-propagate d C^-1 (u - theta) through the actor (4.18).
    normal_grad_log_prob(u, SA[OUT, :m], C_inv, SA[G, :m])
    for j in range(m):
        SA[G, j] = d * SA[G, j]
    _backprop(WA, n_x, Ha, m, f, 0, SA, WA, beta_a)
    # Step 5 (4.16): w_V += beta^V d dV/dw_V.
    SC[G, 0] = d
    _backprop(WC, n_x, Hc, 1, f, 0, SC, WC, beta_c)
    fn.from_work(WA, n_x, Ha, m, pa)
    fn.from_work(WC, n_x, Hc, 1, pc)
    return d


# ---- RAWC(lambda), Table 4.2 ----------------------------------------------------------------

@njit(**_NB, inline="always")
def _trace_step(W: np.ndarray, M: np.ndarray, E_d: np.ndarray, E: np.ndarray, rows: int,
                cols: int, d: float, decay: float, beta: float) -> None:
    """step = backprop(d_t g) + d_t gamma lambda m_{t-1};  m := gamma lambda m + backprop(g);
    w += beta step (rawc_lambda.py: the same vector as beta d_t m_t, summed as RAWC's step).
    Elementwise, so the work layout gives the flat vector's numbers."""
    dd = d * decay
    for i in range(rows):
        for k in range(cols):
            step = E_d[i, k] + dd * M[i, k]
            M[i, k] = M[i, k] * decay + E[i, k]
            W[i, k] += beta * step


@njit(**_NB)
def rawc_lambda_learn(pa: np.ndarray, pc: np.ndarray, m_theta: np.ndarray, m_V: np.ndarray,
                      dims: np.ndarray, hp: np.ndarray, C_inv: np.ndarray, f: np.ndarray,
                      u: np.ndarray, r: float, terminal: bool, restart: bool,
                      wk: np.ndarray) -> float:
    """Steps 3-5 of Table 4.2 for one transition, the traces in place; returns d_t.

    dims = (n_x, M^theta, m, M^V), hp = (gamma, beta^theta, beta^V, lambda); ``restart``: a
    trial's start (or a step missing), the traces begin again at 0. Slabs: 0, 1 the actor's
    work and state, 2, 3 the critic's, 4, 5 m_theta, m_V in the work layout, 6, 7 the two
    gradients, 8 d ln phi/d theta.
    """
    n_x, Ha, m, Hc = dims[0], dims[1], dims[2], dims[3]
    gamma, beta_a, beta_c, decay = hp[0], hp[1], hp[2], hp[0] * hp[3]
    WA, SA, WC, SC, MA, MC, E_d, E, X = wk[0], wk[1], wk[2], wk[3], wk[4], wk[5], wk[6], \
        wk[7], wk[8]
    ra, ca = fn.work_shape(n_x, Ha, m)
    rc, cc = fn.work_shape(n_x, Hc, 1)
    fn.to_work(pa, n_x, Ha, m, WA)
    fn.to_work(pc, n_x, Hc, 1, WC)
    if restart:
        MA[:, :] = 0.0
        MC[:, :] = 0.0
    else:
        fn.to_work(m_theta, n_x, Ha, m, MA)
        fn.to_work(m_V, n_x, Hc, 1, MC)
    # Step 3: the temporal difference; terminal: no bootstrap (spec-deviations 2).
    d = _td(WC, n_x, Hc, f, r, terminal, gamma, SC)
    _forward(WA, n_x, Ha, m, f, 0, SA)
    glp = X[0, :m]
    normal_grad_log_prob(u, SA[OUT, :m], C_inv, glp)  # d ln phi/d theta = C^-1 (u - theta), 4.5
    # Step 4 (4.25): m_theta := gamma lambda m_theta + dtheta/dw_theta glp;
    #                w_theta += beta^theta d_t m_theta.
    E_d[:, :] = 0.0
    E[:, :] = 0.0
    for j in range(m):
        SA[G, j] = d * glp[j]
    _backprop(WA, n_x, Ha, m, f, 0, SA, E_d, 1.0)
    for j in range(m):
        SA[G, j] = glp[j]
    _backprop(WA, n_x, Ha, m, f, 0, SA, E, 1.0)
    _trace_step(WA, MA, E_d, E, ra, ca, d, decay, beta_a)
    # Step 5 (4.26): m_V := gamma lambda m_V + dV(x_t)/dw_V;  w_V += beta^V d_t m_V.
    E_d[:, :] = 0.0
    E[:, :] = 0.0
    SC[G, 0] = d
    _backprop(WC, n_x, Hc, 1, f, 0, SC, E_d, 1.0)
    SC[G, 0] = 1.0
    _backprop(WC, n_x, Hc, 1, f, 0, SC, E, 1.0)
    _trace_step(WC, MC, E_d, E, rc, cc, d, decay, beta_c)
    fn.from_work(WA, n_x, Ha, m, pa)
    fn.from_work(WC, n_x, Hc, 1, pc)
    fn.from_work(MA, n_x, Ha, m, m_theta)
    fn.from_work(MC, n_x, Hc, 1, m_V)
    return d


# ---- AD-HDP, Table 7.5 --------------------------------------------------------------------

@njit(**_NB)
def adhdp_learn(pa: np.ndarray, pq: np.ndarray, dims: np.ndarray, hp: np.ndarray,
                f: np.ndarray, u: np.ndarray, r: float, terminal: bool,
                wk: np.ndarray) -> tuple[float, int]:
    """Steps 3-4 of Table 7.5 for one transition; returns (q_t - Q(x_t, u_t), coordinates of
    A(x_t) outside the G box).

    dims = (n_x, M^A, m, M^Q), hp = (gamma, beta^A, beta^Q, theta_low, theta_high, c,
    action_scale); Q's input is [f(x), u / action_scale]. Slabs: 0, 1 the actor's work and
    state, 2, 3 Q's, 4 Q's inputs (rows).
    """
    n_x, Ha, m, Hq = dims[0], dims[1], dims[2], dims[3]
    gamma, beta_a, beta_q, low, high, c, s = hp[0], hp[1], hp[2], hp[3], hp[4], hp[5], hp[6]
    nz = n_x + m
    WA, SA, WQ, SQ, Z = wk[0], wk[1], wk[2], wk[3], wk[4]
    fn.to_work(pa, n_x, Ha, m, WA)
    fn.to_work(pq, nz, Hq, 1, WQ)
    # Step 3: dQ/da at a = A(x_t), bounded by G (7.1), back-propagated through the actor.
    _forward(WA, n_x, Ha, m, f, 0, SA)
    _with_action(f, 0, SA[OUT, :m], s, Z, 0)
    _forward(WQ, nz, Hq, 1, Z, 0, SQ)
    SQ[G, 0] = 1.0
    _input_grad(WQ, nz, Hq, 1, SQ, n_x, SA[G, :m])
    for j in range(m):
        SA[G, j] = SA[G, j] / s  # d/du of the input u / action_scale
    clipped = _bound_G(SA[G, :m], SA[OUT, :m], low, high, c)
    _backprop(WA, n_x, Ha, m, f, 0, SA, WA, beta_a)
    # Step 4: q_t with the actor just updated; no bootstrap past an unacceptable state.
    q = r
    if not terminal:
        _forward(WA, n_x, Ha, m, f, 1, SA)
        _with_action(f, 1, SA[OUT, :m], s, Z, 1)
        _forward(WQ, nz, Hq, 1, Z, 1, SQ)
        q += gamma * SQ[OUT, 0]
    _with_action(f, 0, u, s, Z, 2)
    _forward(WQ, nz, Hq, 1, Z, 2, SQ)
    d = q - SQ[OUT, 0]
    SQ[G, 0] = d
    _backprop(WQ, nz, Hq, 1, Z, 2, SQ, WQ, beta_q)
    fn.from_work(WA, n_x, Ha, m, pa)
    fn.from_work(WQ, nz, Hq, 1, pq)
    return d, clipped


# ---- OLM-HDP, Table 7.6 -------------------------------------------------------------------

@njit(**_NB, inline="always")
def _olm_q(WR: np.ndarray, SR: np.ndarray, WS: np.ndarray, SS: np.ndarray, WV: np.ndarray,
           SV: np.ndarray, n_x: int, m: int, Hr: int, Hs: int, Hv: int, Z: np.ndarray, zi: int,
           bootstrap: bool, gamma: float, scale: float, want_grad: bool, dq: np.ndarray,
           ds: np.ndarray) -> float:
    """Q(x, a) = R~(x, a) + gamma V(S~(x, a)) of Table 7.6 step 4 (R~ alone if x_{t+1} was
    not acceptable) at Z[zi] = [f(x), a / s], and, with ``want_grad``, dQ/da into dq
    (olmhdp.OLMHDP.q_and_grad); ds is scratch."""
    nz = n_x + m
    _forward(WR, nz, Hr, 1, Z, zi, SR)
    Q = SR[OUT, 0]
    if want_grad:
        SR[G, 0] = 1.0
        _input_grad(WR, nz, Hr, 1, SR, n_x, dq)  # dR~/da
    if bootstrap:
        _forward(WS, nz, Hs, n_x, Z, zi, SS)
        _forward(WV, n_x, Hv, 1, SS, OUT, SV)  # V at s = S~(x, a), S~'s output row
        Q = Q + gamma * SV[OUT, 0]
        if want_grad:
            SV[G, 0] = 1.0
            _input_grad(WV, n_x, Hv, 1, SV, 0, SS[G, :n_x])  # dV/ds, S~'s direction g
            _input_grad(WS, nz, Hs, n_x, SS, n_x, ds)  # (dS~/da)^T dV/ds
            for j in range(m):
                dq[j] = dq[j] + gamma * ds[j]
    if want_grad:
        for j in range(m):
            dq[j] = dq[j] / scale  # d/du of the input u / action_scale
    return Q


@njit(**_NB)
def olmhdp_learn(pa: np.ndarray, pv: np.ndarray, pr: np.ndarray, ps: np.ndarray,
                 dims: np.ndarray, hp: np.ndarray, f: np.ndarray, u: np.ndarray, r: float,
                 terminal: bool, wk: np.ndarray) -> tuple[float, int, float, float]:
    """Steps 3-5 of Table 7.6 for one transition; returns (Q(x_t, A(x_t)) - V(x_t), coordinates
    of A(x_t) outside the G box, |r_{t+1} - R~|, the rms of f(x_{t+1}) - S~), the last two
    before the model's step.

    dims = (n_x, M^A, m, M^V, M^R, M^S), hp = (gamma, beta^A, beta^V, beta^R, beta^S,
    theta_low, theta_high, c, action_scale). Slabs: the work and state of the actor (0, 1),
    V (2, 3), R~ (4, 5), S~ (6, 7); 8 the inputs [f(x), u / s] (rows 0, 1) and scratch (2).
    """
    n_x, Ha, m, Hv, Hr, Hs = dims[0], dims[1], dims[2], dims[3], dims[4], dims[5]
    gamma, beta_a, beta_v, beta_r, beta_s = hp[0], hp[1], hp[2], hp[3], hp[4]
    low, high, c, s = hp[5], hp[6], hp[7], hp[8]
    nz, bootstrap = n_x + m, not terminal
    WA, SA, WV, SV, WR, SR, WS, SS, Z = wk[0], wk[1], wk[2], wk[3], wk[4], wk[5], wk[6], \
        wk[7], wk[8]
    fn.to_work(pa, n_x, Ha, m, WA)
    fn.to_work(pv, n_x, Hv, 1, WV)
    fn.to_work(pr, nz, Hr, 1, WR)
    fn.to_work(ps, nz, Hs, n_x, WS)
    # Step 3: adjust R~ towards r_{t+1} and S~ towards f(x_{t+1}), at the applied u_t.
    _with_action(f, 0, u, s, Z, 0)
    _forward(WR, nz, Hr, 1, Z, 0, SR)
    err_r = r - SR[OUT, 0]
    SR[G, 0] = err_r
    _backprop(WR, nz, Hr, 1, Z, 0, SR, WR, beta_r)
    _forward(WS, nz, Hs, n_x, Z, 0, SS)
    sq = 0.0
    for k in range(n_x):
        SS[G, k] = f[1, k] - SS[OUT, k]
        sq += SS[G, k] * SS[G, k]
    _backprop(WS, nz, Hs, n_x, Z, 0, SS, WS, beta_s)
    # Step 4: dQ/da at a = A(x_t), bounded by G (7.1), back-propagated through the actor.
    _forward(WA, n_x, Ha, m, f, 0, SA)
    _with_action(f, 0, SA[OUT, :m], s, Z, 1)
    _olm_q(WR, SR, WS, SS, WV, SV, n_x, m, Hr, Hs, Hv, Z, 1, bootstrap, gamma, s, True,
           SA[G, :m], Z[2, :m])
    clipped = _bound_G(SA[G, :m], SA[OUT, :m], low, high, c)
    _backprop(WA, n_x, Ha, m, f, 0, SA, WA, beta_a)
    # Step 5: V(x_t) towards Q(x_t, A(x_t)) with the actor and model just updated.
    _forward(WA, n_x, Ha, m, f, 0, SA)
    _with_action(f, 0, SA[OUT, :m], s, Z, 1)
    q = _olm_q(WR, SR, WS, SS, WV, SV, n_x, m, Hr, Hs, Hv, Z, 1, bootstrap, gamma, s, False,
               SA[G, :m], Z[2, :m])
    _forward(WV, n_x, Hv, 1, f, 0, SV)
    d = q - SV[OUT, 0]
    SV[G, 0] = d
    _backprop(WV, n_x, Hv, 1, f, 0, SV, WV, beta_v)
    fn.from_work(WA, n_x, Ha, m, pa)
    fn.from_work(WV, n_x, Hv, 1, pv)
    fn.from_work(WR, nz, Hr, 1, pr)
    fn.from_work(WS, nz, Hs, n_x, ps)
    return d, clipped, abs(err_r), math.sqrt(sq / n_x)


# ---- what a call needs besides the transition -------------------------------------------------

Arrays = tuple[np.ndarray, ...]  # the weights (and traces) a kernel changes, in its order

def _view(t) -> np.ndarray:
    """The numpy view of a float64 torch tensor: the kernel writes through it."""
    v = t.numpy()
    assert v.dtype == np.float64 and v.flags.c_contiguous
    return v


class LastFeatures:
    """``plant.features`` of one state at a time, remembering the last two states' (by
    value: the bytes of the float64 state). A one-step learner asks for f(x_t), which it
    computed a step before as f(x_{t+1}); the in-process runner's compiled policy shares the
    learner's, since its x_t is the learner's last x_{t+1}: each state's features are
    computed once, not three times."""

    def __init__(self, features: Callable[[np.ndarray], np.ndarray]) -> None:
        self.features = features
        self._keys: list[bytes] = [b"", b""]
        self._values: list[np.ndarray | None] = [None, None]
        self._slot = 0  # the older of the two, replaced next

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        key = x.tobytes()
        if key == self._keys[0]:
            return self._values[0]
        if key == self._keys[1]:
            return self._values[1]
        f = self.features(x)
        s = self._slot
        self._keys[s], self._values[s], self._slot = key, f, 1 - s
        return f


class OneStepKernel:
    """What a kernel call takes besides the transition: the arrays a step changes (the
    tensors' views, ``arrays``), the workspace ``wk`` (``n_slabs`` slabs, each large enough
    for any network's work layout and state, and for ``width`` numbers), and the features of
    x_t and x_{t+1} (the plant's, per state, remembered: ``LastFeatures``). A subclass binds
    its kernel in ``call``."""

    arrays: Arrays

    def __init__(self, algo, nets: tuple, n_slabs: int, width: int = 0) -> None:
        self.features = LastFeatures(algo.plant.features)
        shapes = [fn.work_shape(n.n_in, n.n_hidden, n.n_out) for n in nets]
        shapes += [fn.state_shape(n.n_hidden, n.n_out) for n in nets]
        self.wk = np.zeros((n_slabs, max(r for r, _ in shapes),
                            max(width, *(c for _, c in shapes))))
        self.n_x, self.m = algo.actor.n_in, algo.actor.n_out

    def call(self, arrays: Arrays, f: np.ndarray, u: np.ndarray, r: float, terminal: bool,
             restart: bool) -> object:
        raise NotImplementedError

    def learn(self, tr: Transition, restart: bool = False):
        """The table's steps on ``tr``; ``restart``: RAWC(lambda)'s traces begin again at 0."""
        f = np.array((self.features(tr.x), self.features(tr.x_next)))
        return self.call(self.arrays, f, np.asarray(tr.u, dtype=np.float64), float(tr.r),
                         bool(tr.terminal), restart)

    def warm_up(self) -> None:
        """Compile the kernel (or load it from numba's cache) now, on copies of the arrays,
        so that a realtime learner does not do it inside a control period."""
        self.call(tuple(np.array(a) for a in self.arrays), np.zeros((2, self.n_x)),
                  np.zeros(self.m), 0.0, False, True)


def _normal_inverse(algo) -> np.ndarray:
    """C^-1 of phi = N(theta, C); any other phi is an error, never a silent torch run."""
    from irl.core.distributions import NormalDistribution

    if not isinstance(algo.dist, NormalDistribution):
        raise ConfigError(
            f"config field algorithm.backend: {algo.name!r} has no numba kernel for "
            f"{type(algo.dist).__name__} (the kernel takes phi = N(theta, C)); use "
            "backend = 'torch'")
    return _view(algo.dist.C_inv)


def _check_mlps(algo, *names: str) -> None:
    """The kernels run arctan perceptrons (7.1) only (not the lift's BlendPDPolicy)."""
    from irl.core.approximators import ArctanMLP

    for n in names:
        if type(getattr(algo, n)) is not ArctanMLP:
            raise ConfigError(
                f"config field algorithm.backend: {algo.name!r} has no numba kernel for a "
                f"{type(getattr(algo, n)).__name__} {n} (the kernel takes an ArctanMLP); use "
                "backend = 'torch'")


class RAWCKernel(OneStepKernel):
    """rawc_learn bound to a RAWC's networks (core/algorithms/rawc.py)."""

    n_slabs = 4

    def __init__(self, algo) -> None:
        _check_mlps(algo, "actor", "critic")
        actor, critic = algo.actor, algo.critic
        super().__init__(algo, (actor, critic), self.n_slabs)
        self.C_inv = _normal_inverse(algo)
        self.arrays = (_view(actor.params), _view(critic.params))
        self.dims = np.array([actor.n_in, actor.n_hidden, actor.n_out, critic.n_hidden],
                             dtype=np.int64)
        self.hp = np.array([algo.a.gamma, algo.a.beta_actor, algo.a.beta_critic])
        if type(self) is RAWCKernel:
            self.warm_up()

    def call(self, arrays: Arrays, f: np.ndarray, u: np.ndarray, r: float, terminal: bool,
             restart: bool) -> float:
        pa, pc = arrays
        return rawc_learn(pa, pc, self.dims, self.hp, self.C_inv, f, u, r, terminal, self.wk)


class RAWCLambdaKernel(RAWCKernel):
    """rawc_lambda_learn bound to a RAWC(lambda)'s networks and traces (rawc_lambda.py)."""

    n_slabs = 9

    def __init__(self, algo) -> None:
        super().__init__(algo)
        self.arrays += (_view(algo.m_theta), _view(algo.m_V))
        self.hp = np.array([algo.a.gamma, algo.a.beta_actor, algo.a.beta_critic, algo.a.lam])
        self.warm_up()

    def call(self, arrays: Arrays, f: np.ndarray, u: np.ndarray, r: float, terminal: bool,
             restart: bool) -> float:
        pa, pc, m_theta, m_V = arrays
        return rawc_lambda_learn(pa, pc, m_theta, m_V, self.dims, self.hp, self.C_inv, f, u, r,
                                 terminal, restart, self.wk)


def _acd_hp(a) -> list[float]:
    return [a.theta_low, a.theta_high, a.g_c, a.action_scale]


class ADHDPKernel(OneStepKernel):
    """adhdp_learn bound to an AD-HDP's actor and Q (core/algorithms/adhdp.py)."""

    def __init__(self, algo) -> None:
        _check_mlps(algo, "actor", "critic")
        actor, q = algo.actor, algo.critic
        super().__init__(algo, (actor, q), 5, width=q.n_in)
        self.arrays = (_view(actor.params), _view(q.params))
        self.dims = np.array([actor.n_in, actor.n_hidden, actor.n_out, q.n_hidden],
                             dtype=np.int64)
        a = algo.a
        self.hp = np.array([a.gamma, a.beta_actor, a.beta_critic, *_acd_hp(a)])
        self.warm_up()

    def call(self, arrays: Arrays, f: np.ndarray, u: np.ndarray, r: float, terminal: bool,
             restart: bool) -> tuple[float, int]:
        pa, pq = arrays
        return adhdp_learn(pa, pq, self.dims, self.hp, f, u, r, terminal, self.wk)


class OLMHDPKernel(OneStepKernel):
    """olmhdp_learn bound to an OLM-HDP's actor, V, R~ and S~ (core/algorithms/olmhdp.py)."""

    def __init__(self, algo) -> None:
        _check_mlps(algo, "actor", "critic", "model_r", "model_s")
        nets = (algo.actor, algo.critic, algo.model_r, algo.model_s)
        super().__init__(algo, nets, 9, width=algo.model_r.n_in)
        self.arrays = tuple(_view(n.params) for n in nets)
        actor, v, r, s = nets
        self.dims = np.array([actor.n_in, actor.n_hidden, actor.n_out, v.n_hidden, r.n_hidden,
                              s.n_hidden], dtype=np.int64)
        a = algo.a
        self.hp = np.array([a.gamma, a.beta_actor, a.beta_critic, a.beta_r, a.beta_s,
                            *_acd_hp(a)])
        self.warm_up()

    def call(self, arrays: Arrays, f: np.ndarray, u: np.ndarray, r: float, terminal: bool,
             restart: bool) -> tuple[float, int, float, float]:
        pa, pv, pr, ps = arrays
        return olmhdp_learn(pa, pv, pr, ps, self.dims, self.hp, f, u, r, terminal, self.wk)
