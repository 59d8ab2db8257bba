"""IRAWC as implemented in Table 7.2, with the readings of spec-deviations 2 and 3.

Exploration loop (step 3): every five goes into the database D. Internal loop (step 4):
``min(n1 #D, n_inf)`` sample updates per control step on indexes t_i drawn by reshuffling
(concatenated random permutations of D). For each drawn t_i:

  (a) d_i = r + gamma V(x') - V(x)        (d_i = r - V(x) if x' is not acceptable)
  (b) w_V     += beta^V d_i rho(phi(u; theta(x)), phi_t) dV(x)/dw_V
  (c) g_i      = G(d_i d rho / d theta, theta(x))    # G on the whole direction (spec-deviations 3)
      w_theta += beta^theta dtheta(x)/dw_theta g_i

with rho(d, d0) = min(d / d0, b) (7.1.2) and G of (7.1). ``minibatch`` samples are evaluated at
the same weights and their steps summed: the number of sample gradients per control step and
the step per sample are those of the table; ``minibatch = 1`` is the per-sample loop.
Steps 0-2 (initial weights, u_t ~ phi(. ; theta(x_t)), the plant's step) are the base class's
and the explorer's. d_i, rho and G are core/algorithms/estimators.py's.

The drawn events travel as a ``Samples`` (X, u, ln phi_t, and what step 4(a) reads), built once
per internal-loop call by ``_samples`` and sliced into minibatches. IRAWC(lambda)
(irawc_lambda.py) changes step 4(a) only, through ``_samples`` (its ``LambdaSamples``) and
``_td``.

``algorithm.backend = "numba"``: the same internal loop in one compiled call per ``update``
(core/kernels/irawc.py, steps (a)-(c) as above, tested equal in tests/test_kernels_irawc.py):
the draws and the statistics stay here. The kernel reads D by slot instead of taking gathered
``Samples``: from ``SlotRows``, f(x), f(x') and the rest of every five as two float64 rows,
computed once per five rather than once per draw (gathering and computing the features of each
draw cost 0.4 us, a third of a sample update). ``_draws`` (what the kernel reads beside D)
and ``_update_numba`` are the methods a subclass with another step 4(a) overrides. The kernels
take an ArctanMLP actor or the lift's PD blend (7.3.1), with phi = N(theta, C) or the labelled
family's phi^L (6.4): anything else with backend numba is an error at construction
(``_check_numba``), never a silent fall back to torch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from functools import cache
from typing import Self

import numpy as np
import torch

from irl.core.algorithms.base import Algorithm, Transition
from irl.core.algorithms.estimators import bound_G, one_step_td, rho_and_grad_coef
from irl.core.approximators import DTYPE
from irl.core.config import ConfigError
from irl.core.database import TransitionDatabase
from irl.core.exploration import VarianceSchedule
from irl.core.kernels import irawc as kernel
from irl.core.state import Stateful


@cache
def _field_names(cls: type) -> tuple[str, ...]:
    """A Samples class's fields in order, found once (``fields`` is slow for the hot path)."""
    return tuple(f.name for f in fields(cls))


@dataclass(frozen=True, slots=True)
class Samples:
    """The events t_i drawn for one internal-loop call, as tensors along the first axis: what
    steps 4(b) and 4(c) read. A subclass adds what its step 4(a) reads. ``samples[s:s + B]`` is
    a minibatch (every field sliced alike)."""

    X: torch.Tensor  # (n, f) features f(x_{t_i}), the input of theta and V
    u: torch.Tensor  # (n, m) u_{t_i} (the labelled family: [L_{t_i}, H_{t_i}])
    logp_old: torch.Tensor  # (n,) ln phi_{t_i}, the density u was drawn with

    def __len__(self) -> int:
        return len(self.X)

    def __getitem__(self, sl: slice) -> Self:
        cls = type(self)
        return cls(*[getattr(self, k)[sl] for k in _field_names(cls)])


@dataclass(frozen=True, slots=True)
class OneStepSamples(Samples):
    """IRAWC's: Samples and what the one-step d_i of Table 7.2 step 4(a) reads."""

    Xn: torch.Tensor  # (n, f) features f(x_{t_i + 1})
    r: torch.Tensor  # (n,) r_{t_i + 1}
    boot: torch.Tensor  # (n,) gamma, or 0 where x_{t_i + 1} was not acceptable


class Reshuffler(Stateful):
    """The index sequence {t_i}: a concatenation of random permutations of D (7.1.2)."""

    _state = ("_perm", "_pos")  # the Generator is the algorithm's, checkpointed there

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


class SlotRows:
    """What a draw of slot t reads from D, as float64 rows, for the numba kernels: ``x[t]`` is
    f(x_t) and ``after[t]`` is [f(x_t'), u_t, r_t, ln phi_t, boot_t] (boot = gamma, or 0 where
    x_t' is not acceptable: ``IRAWC._samples``'s numbers, row by row). Computed once per five,
    in one batch per internal-loop call for the slots stored since the last, instead of once
    per draw; and two rows rather than six columns of D, since the draws are random over D and
    each array read is a cache miss of its own. Derived from D, so not checkpointed: every slot
    is recomputed after a load."""

    def __init__(self, dim: int, action_dim: int, gamma: float) -> None:
        self.dim, self.gamma = dim, gamma
        self.x, self.after = np.empty((0, dim)), np.empty((0, dim + action_dim + 3))
        self.stale: set[int] = set()  # slots whose five changed since the last refresh

    def refresh(self, db: TransitionDatabase, plant) -> tuple[np.ndarray, np.ndarray]:
        if len(self.x) < db.capacity:  # D grew: so do the tables (stale rows are recomputed)
            n = db.capacity - len(self.x)
            self.x = np.vstack((self.x, np.empty((n, self.x.shape[1]))))
            self.after = np.vstack((self.after, np.empty((n, self.after.shape[1]))))
        if self.stale:
            idx = np.fromiter(self.stale, dtype=np.int64, count=len(self.stale))
            self.stale.clear()
            D, f = db.view(), self.dim
            m = D.u.shape[1]
            self.x[idx] = plant.features(D.x[idx].astype(np.float64))
            a = self.after  # float32 columns go in exactly, as astype(np.float64) has them
            a[idx, :f] = plant.features(D.x_next[idx].astype(np.float64))
            a[idx, f : f + m] = D.u[idx]
            a[idx, f + m] = D.r[idx]
            a[idx, f + m + 1] = D.logphi[idx]
            a[idx, f + m + 2] = np.where(D.terminal[idx], 0.0, self.gamma)
        return self.x, self.after


class IRAWC(Algorithm):
    name = "irawc"
    anneals = True
    _state = ("db", "shuffle", "_carry")  # checkpointed besides the base's (core/state.py)

    def __init__(self, cfg, plant, seed: int) -> None:
        super().__init__(cfg, plant, seed)
        d = cfg.distribution  # its C, if annealed, follows the trials' rewards (exploration.py)
        self.schedule = None if d.anneal is None else VarianceSchedule(d.variance, d.anneal)
        self.db = self._database()
        self.shuffle = Reshuffler(self.rng)
        self._carry = 0.0  # fractional part of n1 #D carried to the next step
        self._rows: SlotRows | None = None  # the numba path's rows of D by slot
        if self.a.backend == "numba":
            self._check_numba()  # after _database: the labelled family swaps phi there
            self._rows = SlotRows(plant.feature_dim, self.db.action_dim, self.a.gamma)

    def _check_numba(self) -> None:
        """The compiled internal loops (core/kernels/irawc.py) run an ArctanMLP actor or the
        lift's PD blend with phi = N(theta, C) or phi^L: anything else is an error here, not a
        silent torch run."""
        if not kernel.fits(self.actor, self.dist):
            raise ConfigError(
                f"config field algorithm.backend: {self.name!r} has no numba kernel for a "
                f"{type(self.actor).__name__} actor with {type(self.dist).__name__} (it takes "
                "an ArctanMLP or the PD blend with N(theta, C) or phi^L); use backend = 'torch'")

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
        """Sample updates per control step, Table 7.2 step 4: min(n1 #D, n_inf) (with the
        fractional part carried to the next step, ``observe``)."""
        return min(self.a.n1 * size, float(self.a.n_inf))

    def _store(self, tr: Transition) -> int:
        """Step 3: the five goes into D; returns its slot."""
        slot = self.db.append(tr.x, tr.u, tr.r, tr.x_next, tr.logphi, tr.terminal, tr.trial)
        if self._rows is not None:
            self._rows.stale.add(slot)
        return slot

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        if self._rows is not None:  # D is another: its features are recomputed whole
            self._rows.stale = set(range(len(self.db)))

    def state_names(self) -> list[str]:
        names = super().state_names()  # (a run without anneal keeps its checkpoints' keys)
        return names if self.schedule is None else [*names, "schedule"]

    def set_variance(self, variance: float) -> None:
        """phi = N(theta, variance I) for the estimators from now on (distribution.anneal);
        the kernels read C^-1 and the normaliser from ``self.dist`` at each call."""
        self.dist = self.dist.with_variance(variance)

    @property
    def beta_actor(self) -> float:
        """beta^theta; with an annealed C, times (C / C_0)^p, p = ``anneal.step_power``. Step
        4(c)'s sample direction d_i C^-1 (u - theta) has the size C^-1/2 |d_i| (u - theta is
        of size sqrt(C)), so with C shrinking it grows as 1 / sqrt(C) in whatever part of d_i
        does not shrink with u - theta (the critic's error, the plant's chance): p = 1/2
        holds that part's step at C_0's, p = 1 (the default) shrinks it as sqrt(C / C_0)."""
        d = self.cfg.distribution
        if d.anneal is None or d.anneal.step_power == 0.0:
            return self.a.beta_actor
        return self.a.beta_actor * (float(self.dist.C[0, 0]) / float(d.variance)) \
            ** d.anneal.step_power

    def observe(self, tr: Transition) -> int:
        if self.schedule is not None:  # the trial's C, as the explorer drew u_t with
            self.schedule.add(tr.trial, tr.r)
            self.set_variance(self.schedule.variance)
        self._store(tr)  # step 3
        self.n_observed += 1
        self.begin_step()
        owed = self._carry + self.intensity(len(self.db))
        n = math.floor(owed)
        self._carry = owed - n
        return n

    def update(self, n: int) -> int:
        if n <= 0:
            return 0
        # Step 4: n of the owed sample updates, on indexes t_i drawn by reshuffling (7.1.2).
        idx = self.shuffle.take(n, len(self.db))
        if self.a.backend == "numba":  # the same loop compiled: core/kernels/irawc.py
            d, rho, coef = self._update_numba(self._draws(idx))
        else:
            samples = self._samples(idx)
            B = self.a.minibatch
            for s in range(0, n, B):
                d, rho, coef = self._minibatch(samples[s : s + B])
        # Statistics from the last minibatch only: a per-minibatch reduction costs ~10 %.
        k = len(d)
        self.step_stats.add(n, float(abs(d).sum()) * n / k, float(rho.sum()) * n / k,
                            round(float((coef == 0).sum()) * n / k))
        self.total_updates += n
        return n

    def _samples(self, idx: np.ndarray) -> OneStepSamples:
        """The drawn events t_i as tensors, all at once (sliced into minibatches by
        ``update``)."""
        batch = self.db.gather(idx)
        X = torch.as_tensor(self.plant.features(batch.x.astype(np.float64)), dtype=DTYPE)
        Xn = torch.as_tensor(self.plant.features(batch.x_next.astype(np.float64)), dtype=DTYPE)
        u = torch.as_tensor(batch.u.astype(np.float64))
        r = torch.as_tensor(batch.r.astype(np.float64))
        logp_old = torch.as_tensor(batch.logphi.astype(np.float64))
        boot = torch.as_tensor((~batch.terminal).astype(np.float64)) * self.a.gamma
        return OneStepSamples(X, u, logp_old, Xn, r, boot)

    def _td(self, V: torch.Tensor, rho: torch.Tensor, mb: OneStepSamples) -> torch.Tensor:
        """Step 4(a) from V(x_{t_i}): d_i = r + gamma V(x') - V(x) (rho_i is not needed here)."""
        return one_step_td(mb.r, mb.boot, self.critic(mb.Xn)[:, 0], V)

    def _minibatch(self, mb: Samples) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Steps 4(a)-(c) for the minibatch mb, all at the same weights; returns d_i, rho_i and
        the gradient factor c_i (0 where rho is clipped at b)."""
        a, u = self.a, mb.u
        V, vcache = self.critic.forward(mb.X)
        theta, tcache = self.actor.forward(mb.X)
        # rho_i = min(phi(u_i; theta(x_i)) / phi_i, b) (3.12), d rho/d theta = c_i d ln phi/d theta
        rho, coef = rho_and_grad_coef(self.dist.log_prob(u, theta), mb.logp_old, a.rho_b)
        d = self._td(V[:, 0], rho, mb)  # step 4(a)
        # step 4(b): critic along d_i rho_i dV/dw_V
        self.critic.params.add_(self.critic.vjp(vcache, (d * rho)[:, None]), alpha=a.beta_critic)
        # step 4(c): G (7.1) applied to d_i d rho/d theta (spec-deviations 3), back-propagated
        g = bound_G(
            (d * coef)[:, None] * self.dist.grad_log_prob(u, theta),
            theta, a.theta_low, a.theta_high, a.g_c,
        )
        self.actor.params.add_(self.actor.vjp(tcache, g), alpha=self.beta_actor)
        return d, rho, coef

    def _draws(self, idx: np.ndarray) -> np.ndarray:
        """What the numba kernel reads besides D for the drawn slots t_i: for IRAWC, the slots
        themselves (a subclass may draw more here, in the torch path's order)."""
        return idx

    def _update_numba(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Steps 4(a)-(c) for every minibatch of the drawn slots ``idx`` in one compiled call
        that reads D by slot, the weights updated in place (``.numpy()`` shares the tensors'
        memory); returns the last minibatch's d_i, rho_i and c_i, as ``_minibatch`` does."""
        return kernel.run(self, *self._rows.refresh(self.db, self.plant), idx)
