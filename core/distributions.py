"""Action distributions phi(u; theta) of section 3.3 (this issue: the normal family)."""

from __future__ import annotations

import math

import numpy as np
import torch

DTYPE = torch.float64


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
        self.C_inv = torch.tensor(np.linalg.inv(C), dtype=DTYPE)
        _sign, logdet = np.linalg.slogdet(C)
        self.log_norm = -0.5 * (dim * math.log(2.0 * math.pi) + logdet)

    def sample(self, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """u ~ N(theta, C) for one theta of shape (m,)."""
        return np.asarray(theta) + self.L @ rng.standard_normal(self.dim)

    def log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        diff = u - theta
        return self.log_norm - 0.5 * ((diff @ self.C_inv) * diff).sum(-1)

    def grad_log_prob(self, u: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        return (u - theta) @ self.C_inv  # C^-1 is symmetric


def make_distribution(kind: str, dim: int, **params) -> NormalDistribution:
    if kind == "normal":
        return NormalDistribution(params["variance"], dim)
    raise ValueError(f"unknown action distribution {kind!r}; known: ['normal']")
