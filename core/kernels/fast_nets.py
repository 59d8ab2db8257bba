"""The arctan perceptrons of 7.1 (core/approximators.ArctanMLP) for one sample at a time, as
core/kernels/nets.py computes them, with the hidden neurons' loops on the vector units: the form
core/kernels/irawc_lambda.py uses. Its successor core/kernels/packed_nets.py (what
core/kernels/irawc.py uses) is the same arithmetic, bit for bit, ~1.4x faster per sample update:
a network is one 2-d array there and a sample's intermediate values another, where here the
layers are a tuple of four views and every intermediate its own array, and numba passes and
reference-counts every array argument of a call (~10 per call here). Kept until its user moves.

Why not nets.py: on the cart-pole's networks (5-40-1 critic evaluated at x and x', 5-20-1
actor) a sample update of nets.py costs ~4 us, much of it the 100 arctan calls to libm (~12 ns
each, scalar) and loops that numba cannot vectorize: its default error model checks every float
division for a zero divisor (a branch per element), and W1's rows (H, n_in) make the loop over
a hidden neuron's inputs the inner one, a 5-term sum that only fastmath could reorder. Here:

- ``error_model="numpy"``: a float division by zero gives inf/nan as numpy does instead of
  raising; the only divisor, 1 + a^2 >= 1, is never zero, and the branch is gone. Not fastmath:
  every operation is IEEE, in the written order.
- ``atan``: Cephes' arctan (range reduction at tan(3 pi / 8) and 0.66, rational approximation
  of degree 4/5), straight-line code that the vectoriser takes; within about one ulp of the
  correctly rounded value, as libm's and torch's (SLEEF, 1.0 ulp) are
  (tests/test_kernels_irawc.py checks packed_nets' copy against numpy).
- the work layout: W1 stored transposed, (n_in, H), so that the hidden pre-activations are
  n_in passes a_j += W1[j, k] x_k over contiguous columns, in the same order of terms as
  nets.py ((W1[j,0] x_0 + ... + W1[j,n_in-1] x_{n_in-1}) + b1_j). b1, W2, b2 keep ArctanMLP's
  places. ``to_work`` / ``from_work`` copy a flat parameter vector into and out of it, once
  per kernel call; ``layers`` gives its views.

Per element the arithmetic is nets.py's (the output sums in its order too); results agree with
it and with torch to a few ulp per step.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Cephes atan.c (double): atan(x) = atan(x0) + atan((x - x0)/(1 + x x0)) reduced to |x| <= 0.66
_P0, _P1 = -8.750608600031904122785e-01, -1.615753718733365076637e01
_P2, _P3 = -7.500855792314704667340e01, -1.228866684490136173410e02
_P4 = -6.485021904942025371773e01
_Q0, _Q1 = 2.485846490142306297962e01, 1.650270098316988542046e02
_Q2, _Q3 = 4.328810604912902668951e02, 4.853903996359136964868e02
_Q4 = 1.945506571482613964425e02
_T3P8 = 2.41421356237309504880  # tan(3 pi / 8)
_MOREBITS = 6.123233995736765886130e-17  # pi/2 - fl(pi/2)
_PIO2, _PIO4 = 1.57079632679489661923, 7.85398163397448309616e-01


@njit(cache=True, error_model="numpy")
def atan(x: float) -> float:
    """arctan(x), Cephes' double algorithm without branches (selects), so loops vectorise."""
    ax = abs(x)
    big = ax > _T3P8  # atan(x) = pi/2 + atan(-1/x)
    mid = ax > 0.66  # atan(x) = pi/4 + atan((x - 1)/(x + 1))
    num = -1.0 if big else (ax - 1.0 if mid else ax)
    den = ax if big else (ax + 1.0 if mid else 1.0)
    t = num / den
    base = _PIO2 if big else (_PIO4 if mid else 0.0)
    low = _MOREBITS if big else (0.5 * _MOREBITS if mid else 0.0)
    z = t * t
    p = (((_P0 * z + _P1) * z + _P2) * z + _P3) * z + _P4
    q = ((((z + _Q0) * z + _Q1) * z + _Q2) * z + _Q3) * z + _Q4
    y = base + ((t * (z * p / q) + t) + low)
    return math.copysign(y, x)


@njit(cache=True, error_model="numpy")
def to_work(p: np.ndarray, n_in: int, H: int, w: np.ndarray) -> None:
    """w = p in the work layout: W1 (H, n_in) row-major becomes (n_in, H); the rest as is."""
    for j in range(H):
        for k in range(n_in):
            w[k * H + j] = p[j * n_in + k]
    for i in range(n_in * H, p.shape[0]):
        w[i] = p[i]


@njit(cache=True, error_model="numpy")
def from_work(w: np.ndarray, n_in: int, H: int, p: np.ndarray) -> None:
    """p = w back in ArctanMLP's flat layout (the inverse of ``to_work``)."""
    for j in range(H):
        for k in range(n_in):
            p[j * n_in + k] = w[k * H + j]
    for i in range(n_in * H, p.shape[0]):
        p[i] = w[i]


@njit(cache=True, error_model="numpy")
def layers(w: np.ndarray, n_in: int, H: int,
           n_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Views (W1^T (n_in, H), b1, W2 (n_out, H), b2) of a work-layout vector w. The loops index
    these with loop counters only: a computed flat index w[k H + j] makes numba wrap negative
    indices (a select per element), which stops the vectoriser."""
    b1, w2, b2 = n_in * H, n_in * H + H, n_in * H + H + n_out * H
    return (w[:b1].reshape(n_in, H), w[b1:w2], w[w2:b2].reshape(n_out, H), w[b2:])


@njit(cache=True, error_model="numpy")
def _hidden(W1T: np.ndarray, b1: np.ndarray, X: np.ndarray, i: int, a: np.ndarray,
            h: np.ndarray) -> None:
    """a = W1 x + b1, h = atan(a) for x = X[i], the terms in nets.py's order
    ((W1[j,0] x_0 + W1[j,1] x_1) + ...) + b1_j, one contiguous column of W1^T at a time."""
    n_in, H = W1T.shape
    x0 = X[i, 0]
    for j in range(H):
        a[j] = W1T[0, j] * x0
    for k in range(1, n_in):
        xk = X[i, k]
        for j in range(H):
            a[j] += W1T[k, j] * xk
    for j in range(H):
        a[j] += b1[j]
        h[j] = atan(a[j])


@njit(cache=True, error_model="numpy")
def _output(W2: np.ndarray, b2: np.ndarray, h: np.ndarray, y: np.ndarray) -> None:
    """y = W2 h + b2, each sum in nets.py's order."""
    n_out, H = W2.shape
    for o in range(n_out):
        s = 0.0
        for j in range(H):
            s += W2[o, j] * h[j]
        y[o] = s + b2[o]


@njit(cache=True, error_model="numpy")
def forward(net: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], X: np.ndarray, i: int,
            a: np.ndarray, h: np.ndarray, y: np.ndarray) -> None:
    """y = W2 atan(W1 x + b1) + b2 for the sample x = X[i] (``layers`` views), leaving the
    hidden pre-activations a and activations h for ``backprop``. (X and i, not the row X[i]:
    a row view passed to a call costs reference-count updates.)"""
    W1T, b1, W2, b2 = net
    _hidden(W1T, b1, X, i, a, h)
    _output(W2, b2, h, y)


@njit(cache=True, error_model="numpy")
def forward_pair(net: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], X: np.ndarray,
                 Xn: np.ndarray, i: int, a: np.ndarray, h: np.ndarray, y: np.ndarray,
                 an: np.ndarray, hn: np.ndarray, yn: np.ndarray) -> None:
    """``forward`` at X[i] (into a, h, y) and at Xn[i] (into an, hn, yn) at the same weights,
    in one pass over W1 and W2: the critic's V(x) and V(x') of a TD (the same numbers as two
    ``forward`` calls, ~20 % faster)."""
    W1T, b1, W2, b2 = net
    n_in, H = W1T.shape
    x0, xn0 = X[i, 0], Xn[i, 0]
    for j in range(H):
        a[j] = W1T[0, j] * x0
        an[j] = W1T[0, j] * xn0
    for k in range(1, n_in):
        xk, xnk = X[i, k], Xn[i, k]
        for j in range(H):
            a[j] += W1T[k, j] * xk
            an[j] += W1T[k, j] * xnk
    for j in range(H):
        a[j] += b1[j]
        h[j] = atan(a[j])
        an[j] += b1[j]
        hn[j] = atan(an[j])
    for o in range(W2.shape[0]):
        s, sn = 0.0, 0.0
        for j in range(H):
            s += W2[o, j] * h[j]
            sn += W2[o, j] * hn[j]
        y[o] = s + b2[o]
        yn[o] = sn + b2[o]


@njit(cache=True, error_model="numpy")
def backprop(net: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], X: np.ndarray, i: int,
             a: np.ndarray, h: np.ndarray, g: np.ndarray, ga: np.ndarray,
             out: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], alpha: float) -> None:
    """out += alpha (dy/dw)^T g for the sample X[i] whose ``forward`` left a, h.

    ``out`` is either a minibatch's gradient accumulator (``layers`` of it, alpha = 1) or net
    itself, an in-place step w += alpha (dy/dw)^T g: the back-propagated ga = (W2^T g) /
    (1 + a^2) is taken from W2 before anything moves, so the whole gradient is the old
    weights', as in the reference.
    """
    W1T, W2 = net[0], net[2]
    G1T, gb1, G2, gb2 = out
    n_in, H = W1T.shape
    for j in range(H):
        ga[j] = 0.0
    for o in range(W2.shape[0]):
        go = g[o]
        for j in range(H):
            ga[j] += go * W2[o, j]
    for j in range(H):
        ga[j] = ga[j] / (1.0 + a[j] * a[j])  # d atan(a)/da = 1 / (1 + a^2)
        gb1[j] += alpha * ga[j]
    for k in range(n_in):
        xk = X[i, k]
        for j in range(H):
            G1T[k, j] += alpha * (ga[j] * xk)
    for o in range(W2.shape[0]):
        go = g[o]
        gb2[o] += alpha * go
        for j in range(H):
            G2[o, j] += alpha * (go * h[j])


@njit(cache=True, error_model="numpy")
def add_scaled(w: np.ndarray, grad: np.ndarray, beta: float) -> None:
    """w += beta grad: a minibatch's summed step (the reference's ``params.add_(g, alpha)``)."""
    for i in range(w.shape[0]):
        w[i] += beta * grad[i]
