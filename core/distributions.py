"""Action distributions phi(u; theta) of section 3.3: normal, log-normal, finite, ordered.

Only the normal density is numbered, (3.31); the others are cited by their subsections.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np
import torch

from irl.core.approximators import DTYPE

KINDS = ("normal", "lognormal", "finite", "ordered")


class NormalDistribution:
    """phi(u; theta) = N(theta, C) with a constant covariance C, eq. (3.31).

    ``log_prob`` and ``grad_log_prob`` take batches ``(B, m)`` of torch tensors;
    d ln phi / d theta = C^-1 (u - theta) (section 4.5).
    """

    def __init__(self, covariance: float | list[float] | list[list[float]], dim: int) -> None:
        C = np.asarray(covariance, dtype=float)
        if C.ndim == 0:
            C = np.eye(dim) * float(C)
        elif C.ndim == 1:
            C = np.diag(C)
        if C.shape != (dim, dim):
            raise ValueError(f"covariance must be {dim}x{dim}, got shape {C.shape}")
        if not np.allclose(C, C.T):
            raise ValueError("covariance must be symmetric")
        try:
            L = np.linalg.cholesky(C)
        except np.linalg.LinAlgError:
            raise ValueError("covariance must be positive definite") from None
        self.dim = dim
        self.C = C
        self.L = L
        self._l00 = float(L[0, 0])
        self.C_inv = torch.tensor(np.linalg.inv(C), dtype=DTYPE)
        _sign, logdet = np.linalg.slogdet(C)
        self.log_norm = -0.5 * (dim * math.log(2.0 * math.pi) + logdet)

    def with_variance(self, variance: float) -> NormalDistribution:
        """N(theta, variance I): this distribution if that is its C already (an annealed C,
        core/exploration.py, changes at trial starts only)."""
        if np.array_equal(self.C, np.eye(self.dim) * variance):
            return self
        return NormalDistribution(variance, self.dim)

    def sample(self, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """u ~ N(theta, C) for one theta of shape (m,)."""
        z = rng.standard_normal(self.dim)
        if self.dim == 1:  # L @ z is then the one product L_00 z_0, without matmul's ~1.5 us
            return np.asarray(theta) + self._l00 * z
        return np.asarray(theta) + self.L @ z

    def log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        diff = u - theta
        return self.log_norm - 0.5 * ((diff @ self.C_inv) * diff).sum(-1)

    def grad_log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        return (u - theta) @ self.C_inv  # C^-1 is symmetric


class ActionDistribution(Protocol):
    """What a learner needs of phi(. ; theta); ``dim`` is the dimension of theta."""

    dim: int

    def sample(self, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray: ...

    def log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor: ...

    def grad_log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor: ...


def _positive(x: float | list[float], dim: int, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    a = np.full(dim, float(a)) if a.ndim == 0 else a
    if a.shape != (dim,) or not np.all(np.isfinite(a)) or np.any(a <= 0):
        raise ValueError(f"{name} must be positive, a scalar or {dim} values; got {x!r}")
    return a


class LogNormalDistribution:
    """Log-normal phi of section 3.3.2, one independent factor per coordinate (u > 0).

    phi(u; theta) = prod_k exp(-(ln u_k - theta_k)^2 / (2 sigma_k^2)) / (sigma_k u_k sqrt(2 pi)),
    Theta = R^m; u = exp(Y), Y ~ N(theta, diag(sigma^2)) (3.31).
    d ln phi / d theta = (ln u - theta) / sigma^2.
    """

    def __init__(self, sigma: float | list[float], dim: int) -> None:
        self.dim = dim
        self.sigma = _positive(sigma, dim, "sigma")
        self._var = torch.tensor(self.sigma**2, dtype=DTYPE)
        self._log_norm = -float(np.log(self.sigma).sum()) - 0.5 * dim * math.log(2.0 * math.pi)

    def sample(self, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.exp(np.asarray(theta) + self.sigma * rng.standard_normal(self.dim))

    def log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        lu = torch.log(u)
        return self._log_norm - (lu + 0.5 * (lu - theta) ** 2 / self._var).sum(-1)

    def grad_log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        return (torch.log(u) - theta) / self._var


class _Bounded:
    """theta is clipped coordinate-wise into the closure of Theta = (low, high)^dim before use, so
    phi outside Theta is phi at the nearest point of Theta and d ln phi / d theta is 0 in a
    clipped coordinate (the IRAWC bound G of (7.1), with its box set to Theta, pulls it back)."""

    low: float
    high: float

    def _clip(self, theta: torch.Tensor) -> torch.Tensor:
        return theta.clamp(self.low, self.high)

    def _inside(self, theta: torch.Tensor) -> torch.Tensor:
        return ((theta > self.low) & (theta < self.high)).to(DTYPE)


class FiniteDistribution(_Bounded):
    """Finite set of controls U = {u^1, ..., u^n}, section 3.3.3 (softmax, first proposal).

    phi(u^i; theta) = exp(theta_i) / sum_j exp(theta_j), theta in Theta = (-M, M)^n, so every
    control has probability at least 1 / (1 + (n - 1) exp(2M)). ``dim`` = n.
    An action u is the control *value* u^i (a vector of the plant's action dimension), not its
    index; ``log_prob`` takes the nearest control as u's. d ln phi(u^i) / d theta = e_i - phi(.).
    """

    def __init__(
        self, controls: list[float] | list[list[float]], theta_bound: float, dim: int
    ) -> None:
        c = np.asarray(controls, dtype=float)
        c = c[:, None] if c.ndim == 1 else c
        if c.ndim != 2 or c.shape[0] < 2 or c.shape[1] != dim or not np.all(np.isfinite(c)):
            raise ValueError(f"controls must be at least 2 finite values of dimension {dim}")
        if len(np.unique(c, axis=0)) != len(c):
            raise ValueError("controls must be distinct")
        if not (math.isfinite(theta_bound) and theta_bound > 0):
            raise ValueError(f"theta_bound M must be positive and finite, got {theta_bound!r}")
        self.controls = c
        self.dim = len(c)
        self.low, self.high = -float(theta_bound), float(theta_bound)
        self._controls = torch.tensor(c, dtype=DTYPE)

    def probs(self, theta: np.ndarray) -> np.ndarray:
        t = np.clip(np.asarray(theta, dtype=float), self.low, self.high)
        e = np.exp(t - t.max())
        return e / e.sum()

    def sample(self, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return self.controls[rng.choice(self.dim, p=self.probs(theta))].copy()

    def index(self, u: torch.Tensor) -> torch.Tensor:
        """The index i of the control u^i nearest to each row of u."""
        return ((u[:, None, :] - self._controls[None]) ** 2).sum(-1).argmin(1)

    def log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        logp = torch.log_softmax(self._clip(theta), -1)
        return logp.gather(1, self.index(u)[:, None])[:, 0]

    def grad_log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        onehot = torch.nn.functional.one_hot(self.index(u), self.dim).to(DTYPE)
        return (onehot - torch.softmax(self._clip(theta), -1)) * self._inside(theta)


class OrderedDistribution(_Bounded):
    """Ordered set of controls U = {n, ..., N}, section 3.3.4, one factor per coordinate.

    phi(u; theta) = exp(-(u - theta)^2 / sigma^2) / sum_{j=n}^N exp(-(j - theta)^2 / sigma^2),
    theta in Theta = [n, N] (as printed: sigma^2, no factor 2). u is the integer value itself.
    d ln phi / d theta = (2 / sigma^2) (u - sum_j j phi(j; theta)).
    """

    def __init__(self, sigma: float, low: int, high: int, dim: int) -> None:
        if not (math.isfinite(sigma) and sigma > 0):
            raise ValueError(f"sigma must be positive and finite, got {sigma!r}")
        if int(low) != low or int(high) != high or not low < high:
            raise ValueError(f"need integers low < high (n < N), got {low!r}, {high!r}")
        self.dim, self.sigma = dim, float(sigma)
        self.low, self.high = float(low), float(high)
        self.values = np.arange(int(low), int(high) + 1, dtype=float)
        self._values = torch.tensor(self.values, dtype=DTYPE)

    def probs(self, theta: np.ndarray) -> np.ndarray:
        """phi(j; theta) for every j in U, one row per coordinate of theta (shape (m,))."""
        t = np.clip(np.asarray(theta, dtype=float), self.low, self.high)[:, None]
        a = -((self.values - t) ** 2) / self.sigma**2
        e = np.exp(a - a.max(-1, keepdims=True))
        return e / e.sum(-1, keepdims=True)

    def sample(self, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        return np.array([rng.choice(self.values, p=p) for p in self.probs(theta)])

    def _logits(self, theta: torch.Tensor) -> torch.Tensor:
        """-(j - theta)^2 / sigma^2 for every j in U: shape (..., m, N - n + 1)."""
        return -((self._values - self._clip(theta)[..., None]) ** 2) / self.sigma**2

    def log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        lse = torch.logsumexp(self._logits(theta), -1)
        return (-((u - self._clip(theta)) ** 2) / self.sigma**2 - lse).sum(-1)

    def grad_log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        mean = (torch.softmax(self._logits(theta), -1) * self._values).sum(-1)
        return 2.0 / self.sigma**2 * (u - mean) * self._inside(theta)


def make_distribution(kind: str, dim: int, **params: Any) -> ActionDistribution:
    """phi of ``kind`` for actions of dimension ``dim``; ``params`` as in DistributionConfig."""
    if kind == "normal":
        return NormalDistribution(params["variance"], dim)
    if kind == "lognormal":
        return LogNormalDistribution(params["sigma"], dim)
    if kind == "finite":
        return FiniteDistribution(params["controls"], params["theta_bound"], dim)
    if kind == "ordered":
        return OrderedDistribution(params["sigma"], params["low"], params["high"], dim)
    raise ValueError(f"unknown action distribution {kind!r}; known: {list(KINDS)}")
