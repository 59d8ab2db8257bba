"""The two-layer arctan perceptrons of section 7.1, in torch.

Hidden layer: arctan of an affine map; output layer: affine; every neuron has a bias.
Hidden weights start from N(0, 1/d), d the input dimension (7.1 with spec-deviations 13), output
weights at zero. All parameters live in one flat float64 vector (views give the layers), so an
update is a single in-place add and the weights travel as one list.

Gradients are written by hand: ``vjp`` back-propagates per-sample output directions and sums the
parameter gradients over the batch, which is exactly "vector (4.18) backpropagated through the
network" of section 4.5. tests/test_core_math.py checks it against autograd and finite
differences. ``input_vjp`` back-propagates to the input instead (the Adaptive Critic Designs'
dQ/du, Tables 7.5 and 7.6; tests/test_hdp.py).
"""

from __future__ import annotations

import numpy as np
import torch

DTYPE = torch.float64


class FlatParams:
    """Parameters as one flat float64 tensor ``params`` of ``n_params`` (updated in place by
    the learners); its copy in and out, as the bus carries it."""

    params: torch.Tensor
    n_params: int

    def get_flat(self) -> np.ndarray:
        return self.params.numpy().copy()

    def set_flat(self, values) -> None:
        v = torch.as_tensor(np.asarray(values, dtype=np.float64))
        if v.shape != (self.n_params,):
            raise ValueError(f"expected {self.n_params} weights, got shape {tuple(v.shape)}")
        self.params.copy_(v)


class ArctanMLP(FlatParams):
    def __init__(self, n_in: int, n_hidden: int, n_out: int, rng: np.random.Generator,
                 init_variance: float | None = None) -> None:
        """Hidden weights and biases drawn from N(0, init_variance), 1/n_in by default (7.1,
        SPEC-NOTES 13); the output layer starts at zero."""
        self.n_in, self.n_hidden, self.n_out = n_in, n_hidden, n_out
        self.shapes = [(n_hidden, n_in), (n_hidden,), (n_out, n_hidden), (n_out,)]
        sizes = [int(np.prod(s)) for s in self.shapes]
        self.n_params = sum(sizes)
        self.params = torch.zeros(self.n_params, dtype=DTYPE)
        self.W1, self.b1, self.W2, self.b2 = self._views(self.params)
        var = 1.0 / n_in if init_variance is None else init_variance
        hidden = rng.normal(0.0, np.sqrt(var), size=sizes[0] + sizes[1])
        self.params[: sizes[0] + sizes[1]] = torch.from_numpy(hidden)
        # One gradient buffer reused by every vjp call: small-op overhead dominates here.
        self._grad = torch.empty(self.n_params, dtype=DTYPE)
        self._grad_views = self._views(self._grad)

    def _views(self, flat: torch.Tensor) -> list[torch.Tensor]:
        out, i = [], 0
        for shape in self.shapes:
            n = int(np.prod(shape))
            out.append(flat[i : i + n].view(shape))
            i += n
        return out

    def forward(self, X: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        """Outputs (B, n_out) and the cache that ``vjp`` needs."""
        A = torch.addmm(self.b1, X, self.W1.T)
        H = torch.atan(A)
        Y = torch.addmm(self.b2, H, self.W2.T)
        return Y, (X, A, H)

    def __call__(self, X: torch.Tensor) -> torch.Tensor:
        return self.forward(X)[0]

    def vjp(self, cache: tuple[torch.Tensor, ...], G: torch.Tensor) -> torch.Tensor:
        """sum_i (dY_i/dw)^T G_i as a flat vector, for output directions G of shape (B, n_out).

        The result is a shared buffer, valid until the next call: consume it at once.
        """
        X, A, H = cache
        grad = self._grad
        gW1, gb1, gW2, gb2 = self._grad_views
        torch.mm(G.T, H, out=gW2)
        torch.sum(G, 0, out=gb2)
        GA = (G @ self.W2) / (1.0 + A * A)  # d atan(a)/da = 1 / (1 + a^2)
        torch.mm(GA.T, X, out=gW1)
        torch.sum(GA, 0, out=gb1)
        return grad

    def input_vjp(self, cache: tuple[torch.Tensor, ...], G: torch.Tensor) -> torch.Tensor:
        """(dY_i/dX_i)^T G_i per sample, shape (B, n_in): the gradient with respect to the input.

        The Adaptive Critic Designs need it for dQ/du and dV(S(x, u))/du (Tables 7.5, 7.6).
        Unlike ``vjp`` it returns a new tensor.
        """
        _X, A, _H = cache
        return ((G @ self.W2) / (1.0 + A * A)) @ self.W1

