"""The arctan perceptrons of 7.1 (core/approximators.ArctanMLP) for one sample at a time, as
core/kernels/nets.py computes them, in a layout that the vector units and numba's inliner take:
the form the internal-loop kernels (core/kernels/irawc.py, core/kernels/irawc_lambda.py) and
the one-step ones (core/kernels/onestep.py) use.

Why another form. On the cart-pole's networks (critic 5-40-1 at x and x', actor 5-20-1) a
sample update with nets.py costs ~4 us; this form ~0.5 us, the same numbers to an ulp or so:

- ``atan``: libm's arctan is a scalar call, ~12 ns, and a sample update takes 100 of them.
  Here it is Cephes' double arctan (range reduction at tan(3 pi / 8) and 0.66, rational
  approximation of degree 4/5), straight-line code that the loop vectoriser takes: ~2 ns.
  Within about one ulp of the correctly rounded value, as libm's and torch's (SLEEF, 1.0 ulp)
  are; tests/test_kernels_irawc.py checks it against numpy.
- ``error_model="numpy"``: a float division by zero gives inf/nan as in numpy instead of
  raising, so numba drops the zero-divisor branch that stops the vectoriser. The only divisors,
  1 + a^2 and Cephes' own, are never zero. This is not fastmath: every operation is IEEE, in
  the written order, without contraction or reassociation.
- the work layout: one 2-d array per network, its rows W1^T (one row per input: the loops
  over the hidden neurons run along contiguous rows), b1, W2, b2; ``to_work`` and
  ``from_work`` copy ArctanMLP's flat vector in and out, once per kernel call. A network is
  then one array, and a sample's intermediate values one more (``S``, rows ``A``, ``HID``,
  ``OUT``, ``GA``, ``G``): numba passes every array argument as a reference-counted struct, and
  with ~10 arrays per call the counting alone doubled a sample update's time. The hot
  functions are inlined by numba (``inline="always"``) for the same reason.

The sums keep nets.py's order: a_j = ((W1[j,0] x_0 + W1[j,1] x_1) + ...) + b1_j and
y_o = (sum_j W2[o,j] h_j, j in order) + b2_o; the torch reference's BLAS uses its own order, so
kernel and reference agree to rounding, not bitwise.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# Rows of a sample's state S (shape (5, max(H, n_out))): what forward leaves for backprop.
A, HID, OUT, GA, G = 0, 1, 2, 3, 4  # a = W1 x + b1; h = atan(a); y; ga = dy/da^T g; g


@njit(cache=True, inline="always")
def work_shape(n_in: int, H: int, n_out: int) -> tuple[int, int]:
    """The work layout's shape: rows W1^T (n_in), b1, W2 (n_out), b2 (n_out values)."""
    return n_in + n_out + 2, max(H, n_out)


@njit(cache=True, inline="always")
def state_shape(H: int, n_out: int) -> tuple[int, int]:
    """The shape of a sample's state S (rows A, HID, OUT, GA, G)."""
    return 5, max(H, n_out)


# Cephes atan.c (double): atan(x) = atan(x0) + atan((x - x0)/(1 + x x0)), reduced to |x| <= 0.66
_P0, _P1 = -8.750608600031904122785e-01, -1.615753718733365076637e01
_P2, _P3 = -7.500855792314704667340e01, -1.228866684490136173410e02
_P4 = -6.485021904942025371773e01
_Q0, _Q1 = 2.485846490142306297962e01, 1.650270098316988542046e02
_Q2, _Q3 = 4.328810604912902668951e02, 4.853903996359136964868e02
_Q4 = 1.945506571482613964425e02
_T3P8 = 2.41421356237309504880  # tan(3 pi / 8)
_MOREBITS = 6.123233995736765886130e-17  # pi/2 - fl(pi/2)
_PIO2, _PIO4 = 1.57079632679489661923, 7.85398163397448309616e-01


@njit(cache=True, error_model="numpy", inline="always")
def atan(x: float) -> float:
    """arctan(x), Cephes' double algorithm with selects for its branches (so loops vectorise)."""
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
def to_work(p: np.ndarray, n_in: int, H: int, n_out: int, W: np.ndarray) -> None:
    """W = ArctanMLP's flat p (W1 (H, n_in) row-major, b1, W2 (n_out, H), b2) in the work
    layout (``work_shape``)."""
    b1, w2, b2 = n_in * H, n_in * H + H, n_in * H + H + n_out * H
    for j in range(H):
        for k in range(n_in):
            W[k, j] = p[j * n_in + k]
        W[n_in, j] = p[b1 + j]
    for o in range(n_out):
        for j in range(H):
            W[n_in + 1 + o, j] = p[w2 + o * H + j]
        W[n_in + 1 + n_out, o] = p[b2 + o]


@njit(cache=True, error_model="numpy")
def from_work(W: np.ndarray, n_in: int, H: int, n_out: int, p: np.ndarray) -> None:
    """p = W back in ArctanMLP's flat layout (the inverse of ``to_work``)."""
    b1, w2, b2 = n_in * H, n_in * H + H, n_in * H + H + n_out * H
    for j in range(H):
        for k in range(n_in):
            p[j * n_in + k] = W[k, j]
        p[b1 + j] = W[n_in, j]
    for o in range(n_out):
        for j in range(H):
            p[w2 + o * H + j] = W[n_in + 1 + o, j]
        p[b2 + o] = W[n_in + 1 + n_out, o]


@njit(cache=True, error_model="numpy", inline="always")
def forward(W: np.ndarray, n_in: int, H: int, n_out: int, X: np.ndarray, i: int,
            S: np.ndarray) -> None:
    """y = W2 atan(W1 x + b1) + b2 for the sample x = X[i]: S[A] = a, S[HID] = h, S[OUT] = y.
    (X and i rather than the row X[i]: a row is one more counted array.)"""
    x0 = X[i, 0]
    for j in range(H):
        S[A, j] = W[0, j] * x0
    for k in range(1, n_in):
        xk = X[i, k]
        for j in range(H):
            S[A, j] += W[k, j] * xk
    for j in range(H):
        S[A, j] += W[n_in, j]
        S[HID, j] = atan(S[A, j])
    for o in range(n_out):
        s = 0.0
        for j in range(H):
            s += W[n_in + 1 + o, j] * S[HID, j]
        S[OUT, o] = s + W[n_in + 1 + n_out, o]


@njit(cache=True, error_model="numpy", inline="always")
def hidden_grad(W: np.ndarray, n_in: int, H: int, n_out: int, S: np.ndarray) -> None:
    """S[GA] = (W2^T g) / (1 + a^2), g = S[G, :n_out]: the output direction g carried back to
    the hidden layer's pre-activations a of the sample whose ``forward`` left S."""
    for j in range(H):
        S[GA, j] = 0.0
    for o in range(n_out):
        go = S[G, o]
        for j in range(H):
            S[GA, j] += go * W[n_in + 1 + o, j]
    for j in range(H):
        S[GA, j] = S[GA, j] / (1.0 + S[A, j] * S[A, j])  # d atan(a)/da = 1 / (1 + a^2)


@njit(cache=True, error_model="numpy", inline="always")
def backprop(W: np.ndarray, n_in: int, H: int, n_out: int, X: np.ndarray, i: int,
             S: np.ndarray, out: np.ndarray, alpha: float) -> None:
    """out += alpha (dy/dw)^T g, g = S[G, :n_out], for the sample X[i] whose ``forward`` left S.

    ``out`` is either a minibatch's gradient accumulator (alpha = 1; ``add_scaled`` applies the
    sum) or W itself, an in-place step w += alpha (dy/dw)^T g: ga = (W2^T g) / (1 + a^2) is
    taken from W2 before anything moves, so the whole gradient is the old weights', as in the
    reference (nets.py ``mlp_step``).
    """
    hidden_grad(W, n_in, H, n_out, S)
    for j in range(H):
        out[n_in, j] += alpha * S[GA, j]
    for k in range(n_in):
        xk = X[i, k]
        for j in range(H):
            out[k, j] += alpha * (S[GA, j] * xk)
    for o in range(n_out):
        go = S[G, o]
        out[n_in + 1 + n_out, o] += alpha * go
        for j in range(H):
            out[n_in + 1 + o, j] += alpha * (go * S[HID, j])


@njit(cache=True, error_model="numpy", inline="always")
def add_scaled(W: np.ndarray, grad: np.ndarray, beta: float) -> None:
    """W += beta grad: a minibatch's summed step (the reference's ``params.add_(g, alpha)``)."""
    for r in range(W.shape[0]):
        for c in range(W.shape[1]):
            W[r, c] += beta * grad[r, c]
