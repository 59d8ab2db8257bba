"""The label density phi^L(L; H, theta) of ILRAWC (section 6.4) for the PD-controlled lift.

Label (6.19) with n instants ``delta_1 < ... < delta_n`` (7.3.2: n = 2, delta = 0, Delta/2): the
low-level torques *before clipping*, ``L = [tau*(delta_1), ..., tau*(delta_n)]`` (3n numbers).
H (6.20): the observations ``[alpha (3), alpha_dot (3)]`` at the same instants (6n numbers).

The PD law (7.2) is linear in the action ``u = [k_c, K_p, K_v]`` (core/plants/weightlifting.py):
``tau*(delta_a) = J_a u``, with ``J_a u = k_c - K_p alpha_a - K_v alpha_dot_a``. For
``u ~ N(theta, sigma^2 I)`` the label is therefore normal (spec-deviations 9):

    phi^L(L; H, theta) = N(L; J theta, sigma^2 J J^T),   J J^T = M (x) I_3,
    M_ab = z_a . z_b,   z_a = [1, alpha_a, alpha_dot_a]  (a Gram matrix of 7-vectors).

M is singular only when two instants see exactly the same state (the arm at rest in an
equilibrium); then the labels coincide too and the deviation lies in M's range. A jitter
``eps (1 + tr M)`` on M's diagonal keeps the density finite there without changing it elsewhere.
The normalising constant depends on H only, so d ln phi^L / d theta is just the quadratic form's
gradient: ``J^T (sigma^2 J J^T)^-1 (L - J theta)``.

Like core/distributions.NormalDistribution, ``log_prob`` and ``grad_log_prob`` take batches of
torch tensors and the gradient is written by hand (tests compare it with autograd).
"""

from __future__ import annotations

import math

import numpy as np
import torch

THETA_DIM = 21  # [k_c (3), K_p (9, row-major), K_v (9, row-major)], section 7.3.1
STATE_DIM = 6  # [alpha (3), alpha_dot (3)]
TORQUE_DIM = 3


class PDLabelDensity:
    """phi^L for labels of ``n_instants`` PD torques, actions ``u ~ N(theta, variance I)``.

    ``dim`` (21) is theta's dimension, ``label_dim`` = 3n, ``h_dim`` = 6n (H's dimension).
    """

    def __init__(self, variance: float, n_instants: int = 2, jitter: float = 1e-12) -> None:
        if not (math.isfinite(variance) and variance > 0):
            raise ValueError(f"variance must be positive and finite, got {variance!r}")
        if n_instants < 1:
            raise ValueError(f"n_instants must be >= 1, got {n_instants!r}")
        self.variance = float(variance)
        self.n = int(n_instants)
        self.jitter = float(jitter)
        self.dim = THETA_DIM
        self.label_dim = TORQUE_DIM * self.n
        self.h_dim = STATE_DIM * self.n

    def _z(self, H: torch.Tensor) -> torch.Tensor:
        """z_a = [1, alpha_a, alpha_dot_a] per instant: shape (B, n, 7)."""
        S = H.reshape(H.shape[0], self.n, STATE_DIM)
        return torch.cat([torch.ones_like(S[..., :1]), S], -1)

    @staticmethod
    def _gains(theta: torch.Tensor) -> torch.Tensor:
        """Theta as the (B, 3, 7) matrix [k_c, -K_p, -K_v], so that tau*_a = Gains z_a."""
        B = theta.shape[0]
        return torch.cat(
            [
                theta[:, :3, None],
                -theta[:, 3:12].reshape(B, 3, 3),
                -theta[:, 12:21].reshape(B, 3, 3),
            ],
            -1,
        )

    def mean(self, H: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        """J theta: the labels the PD law would produce at theta itself, shape (B, 3n)."""
        return (self._z(H) @ self._gains(theta).transpose(1, 2)).reshape(H.shape[0], -1)

    def _terms(self, L, H, theta):
        Z = self._z(H)
        M = Z @ Z.transpose(1, 2)
        eye = torch.eye(self.n, dtype=M.dtype)
        M = M + self.jitter * (1.0 + M.diagonal(dim1=1, dim2=2).sum(-1))[:, None, None] * eye
        E = L.reshape(L.shape[0], self.n, TORQUE_DIM) - Z @ self._gains(theta).transpose(1, 2)
        R = torch.linalg.solve(M, E) / self.variance  # (sigma^2 M)^-1 E, shape (B, n, 3)
        return Z, M, E, R

    def log_prob(self, L: torch.Tensor, H: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        """ln phi^L(L; H, theta) for batches L (B, 3n), H (B, 6n), theta (B, 21)."""
        _Z, M, E, R = self._terms(L, H, theta)
        quad = (E * R).sum((1, 2))
        logdet = TORQUE_DIM * torch.logdet(M) + self.label_dim * math.log(self.variance)
        return -0.5 * (self.label_dim * math.log(2.0 * math.pi) + logdet + quad)

    def grad_log_prob(self, L: torch.Tensor, H: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        """d ln phi^L / d theta = J^T (sigma^2 J J^T)^-1 (L - J theta), shape (B, 21)."""
        Z, _M, _E, R = self._terms(L, H, theta)
        G = R.transpose(1, 2) @ Z  # d/d[k_c, -K_p, -K_v]: (B, 3, 7)
        B = G.shape[0]
        return torch.cat([G[:, :, 0], -G[:, :, 1:4].reshape(B, 9), -G[:, :, 4:7].reshape(B, 9)], -1)

    def sample(self, H: np.ndarray, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One label for one H (6n,) and theta (21,): L = J u with u ~ N(theta, variance I)."""
        u = np.asarray(theta, dtype=float) + math.sqrt(self.variance) * rng.standard_normal(21)
        Ht = torch.as_tensor(np.asarray(H, dtype=float)[None])
        return self.mean(Ht, torch.as_tensor(u[None]))[0].numpy()
