"""The arctan perceptrons of 7.1 (core/approximators.ArctanMLP) for one sample at a time,
compiled: forward pass, and the update ``w += alpha (dy/dw)^T g`` back-propagated in place.

The flat parameter layout is ArctanMLP's: W1 (H, n_in) row-major, b1 (H,), W2 (n_out, H),
b2 (n_out,). ``mlp_forward`` writes the hidden pre-activations ``a``, activations ``h`` and the
outputs ``y`` into caller-owned buffers (no allocation per sample). ``mlp_grad_add`` adds one
sample's parameter gradient of y along g into an accumulator ``grad`` (a minibatch sums its
samples there, as ArctanMLP.vjp does); ``mlp_step`` does the same straight into the weights,
for a minibatch of one: d/dW1 uses W2 before W2 is changed, exactly as the reference computes
the whole gradient first and adds it after. tests/test_kernels.py checks them against
ArctanMLP.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def mlp_forward(p: np.ndarray, n_in: int, H: int, n_out: int, x: np.ndarray,
                a: np.ndarray, h: np.ndarray, y: np.ndarray) -> None:
    b1, w2, b2 = H * n_in, H * n_in + H, H * n_in + H + n_out * H
    for j in range(H):
        s = 0.0
        for k in range(n_in):
            s += p[j * n_in + k] * x[k]
        s += p[b1 + j]
        a[j] = s
        h[j] = math.atan(s)
    for o in range(n_out):
        s = 0.0
        for j in range(H):
            s += p[w2 + o * H + j] * h[j]
        y[o] = s + p[b2 + o]


@njit(cache=True)
def mlp_grad_add(p: np.ndarray, n_in: int, H: int, n_out: int, x: np.ndarray, a: np.ndarray,
                 h: np.ndarray, g: np.ndarray, grad: np.ndarray) -> None:
    """grad += (dy/dw)^T g for one sample whose forward pass left a, h."""
    b1, w2, b2 = H * n_in, H * n_in + H, H * n_in + H + n_out * H
    for o in range(n_out):
        grad[b2 + o] += g[o]
        for j in range(H):
            grad[w2 + o * H + j] += g[o] * h[j]
    for j in range(H):
        s = 0.0
        for o in range(n_out):
            s += g[o] * p[w2 + o * H + j]
        ga = s / (1.0 + a[j] * a[j])  # d atan(a)/da = 1 / (1 + a^2)
        grad[b1 + j] += ga
        for k in range(n_in):
            grad[j * n_in + k] += ga * x[k]


@njit(cache=True)
def mlp_step(p: np.ndarray, n_in: int, H: int, n_out: int, x: np.ndarray, a: np.ndarray,
             h: np.ndarray, g: np.ndarray, alpha: float) -> None:
    """w += alpha (dy/dw)^T g for one sample, in place (the gradient taken at the old w)."""
    b1, w2, b2 = H * n_in, H * n_in + H, H * n_in + H + n_out * H
    for j in range(H):  # the input layer first: it reads W2 before W2 moves
        s = 0.0
        for o in range(n_out):
            s += g[o] * p[w2 + o * H + j]
        ga = s / (1.0 + a[j] * a[j])
        p[b1 + j] += alpha * ga
        for k in range(n_in):
            p[j * n_in + k] += alpha * (ga * x[k])
    for o in range(n_out):
        p[b2 + o] += alpha * g[o]
        for j in range(H):
            p[w2 + o * H + j] += alpha * (g[o] * h[j])
