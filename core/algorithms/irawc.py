"""IRAWC as implemented in Table 7.2, with the readings of SPEC-NOTES items 2 and 3.

Exploration loop (step 3): every five goes into the database D. Internal loop (step 4):
``min(n1 #D, n_inf)`` sample updates per control step on indexes t_i drawn by reshuffling
(concatenated random permutations of D). For each drawn t_i:

  (a) d_i = r + gamma V(x') - V(x)        (d_i = r - V(x) if x' is not acceptable)
  (b) w_V     += beta^V d_i rho(phi(u; theta(x)), phi_t) dV(x)/dw_V
  (c) g_i      = G(d_i d rho / d theta, theta(x))    # G on the whole direction (SPEC-NOTES 3)
      w_theta += beta^theta dtheta(x)/dw_theta g_i

with rho(d, d0) = min(d / d0, b) (7.1.2) and G of (7.1). ``minibatch`` samples are evaluated at
the same weights and their steps summed: the number of sample gradients per control step and
the step per sample are those of the table; ``minibatch = 1`` is the per-sample loop.
IRAWC(lambda) (irawc_lambda.py) changes step 4(a) only, through ``_samples`` and ``_td``.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from irl.core.algorithms.base import Algorithm, Transition
from irl.core.approximators import DTYPE
from irl.core.database import TransitionDatabase


def rho_and_grad_coef(
    logp_now: torch.Tensor, logp_old: torch.Tensor, b: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """rho = min(phi/phi_t, b) and the factor c with d rho/d theta = c * d ln phi/d theta.

    Where the ratio is clipped at b, rho is flat in theta and c = 0 (SPEC-NOTES 3).
    """
    ratio = torch.exp(logp_now - logp_old)
    rho = torch.clamp(ratio, max=b)
    coef = torch.where(ratio < b, ratio, torch.zeros_like(ratio))
    return rho, coef


def bound_G(g: torch.Tensor, theta: torch.Tensor, low: float, high: float, c: float):
    """G of (7.1): inside the box g passes; outside, the step must point back by at least c."""
    g = torch.where(theta < low, torch.clamp(g, min=c), g)
    return torch.where(theta > high, torch.clamp(g, max=-c), g)


class Reshuffler:
    """The index sequence {t_i}: a concatenation of random permutations of D (7.1.2)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self._perm = np.empty(0, dtype=np.int64)
        self._pos = 0

    def take(self, n: int, size: int) -> np.ndarray:
        out = []
        while n > 0:
            if self._pos == len(self._perm):
                self._perm, self._pos = self.rng.permutation(size), 0
            k = min(n, len(self._perm) - self._pos)
            out.append(self._perm[self._pos : self._pos + k])
            self._pos += k
            n -= k
        return np.concatenate(out) if out else np.empty(0, dtype=np.int64)


class IRAWC(Algorithm):
    name = "irawc"

    def __init__(self, cfg, plant, seed: int) -> None:
        super().__init__(cfg, plant, seed)
        self.db = self._database()
        self.shuffle = Reshuffler(self.rng)
        self._carry = 0.0  # fractional part of n1 #D carried to the next step

    def _database(self) -> TransitionDatabase:
        """D of Table 7.2 step 3: every five, kept for good (SIRAWC: the newest n2)."""
        return TransitionDatabase(self.plant.state_dim, self.stored_action_dim(),
                                  max_len=self.max_events())

    def stored_action_dim(self) -> int:
        """Width of D's action column: u (the labelled family stores [L, H] instead)."""
        return self.plant.action_dim

    def max_events(self) -> int | None:
        """D's bound: none for IRAWC."""
        return None

    def intensity(self, size: int) -> float:
        """Sample updates per control step, Table 7.2 step 4: min(n1 #D, n_inf)."""
        return min(self.a.n1 * size, float(self.a.n_inf))

    def _store(self, tr: Transition) -> int:
        """Step 3: the five goes into D; returns its slot."""
        return self.db.append(tr.x, tr.u, tr.r, tr.x_next, tr.logphi, tr.terminal, tr.trial)

    def observe(self, tr: Transition) -> int:
        self._store(tr)
        self.n_observed += 1
        self.begin_step()
        owed = self._carry + self.intensity(len(self.db))
        n = math.floor(owed)
        self._carry = owed - n
        return n

    def update(self, n: int) -> int:
        if n <= 0:
            return 0
        X, u, logp_old, *rest = self._samples(self.shuffle.take(n, len(self.db)))
        B = self.a.minibatch
        for s in range(0, n, B):
            sl = slice(s, s + B)
            d, rho, coef = self._minibatch(X[sl], u[sl], logp_old[sl], *(t[sl] for t in rest))
        # Statistics from the last minibatch only: a per-minibatch reduction costs ~10 %.
        k = len(d)
        self.step_stats.add(n, float(d.abs().sum()) * n / k, float(rho.sum()) * n / k,
                            round(float((coef == 0).sum()) * n / k))
        self.total_updates += n
        return n

    def _samples(self, idx: np.ndarray) -> tuple[torch.Tensor, ...]:
        """The drawn events t_i as tensors, all at once: X, u, ln phi_t, then what ``_td`` takes
        (sliced along the first axis into minibatches)."""
        batch = self.db.gather(idx)
        X = torch.as_tensor(self.plant.features(batch.x.astype(np.float64)), dtype=DTYPE)
        Xn = torch.as_tensor(self.plant.features(batch.x_next.astype(np.float64)), dtype=DTYPE)
        u = torch.as_tensor(batch.u.astype(np.float64))
        r = torch.as_tensor(batch.r.astype(np.float64))
        logp_old = torch.as_tensor(batch.logphi.astype(np.float64))
        boot = torch.as_tensor((~batch.terminal).astype(np.float64)) * self.a.gamma
        return X, u, logp_old, Xn, r, boot

    def _td(self, V: torch.Tensor, rho: torch.Tensor, Xn, r, boot) -> torch.Tensor:
        """Step 4(a) from V(x_{t_i}): d_i = r + gamma V(x') - V(x) (rho_i is not needed here)."""
        return r + boot * self.critic(Xn)[:, 0] - V

    def _minibatch(self, X, u, logp_old, *rest) -> tuple[torch.Tensor, ...]:
        a = self.a
        V, vcache = self.critic.forward(X)
        theta, tcache = self.actor.forward(X)
        rho, coef = rho_and_grad_coef(self.dist.log_prob(u, theta), logp_old, a.rho_b)
        d = self._td(V[:, 0], rho, *rest)  # step 4(a)
        # step 4(b): critic along d_i rho_i dV/dw_V
        self.critic.params.add_(self.critic.vjp(vcache, (d * rho)[:, None]), alpha=a.beta_critic)
        # step 4(c): G applied to d_i d rho/d theta (SPEC-NOTES 3), back-propagated
        g = bound_G(
            (d * coef)[:, None] * self.dist.grad_log_prob(u, theta),
            theta, a.theta_low, a.theta_high, a.g_c,
        )
        self.actor.params.add_(self.actor.vjp(tcache, g), alpha=a.beta_actor)
        return d, rho, coef
