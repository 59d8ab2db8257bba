"""IRAWC(lambda) in its sequential form (sections 6.1, 6.2; implementation 7.1.3).

Everything is IRAWC's (irawc.py, Table 7.2 with spec-deviations 2 and 3) except step 4(a), which
becomes (7.1.3)

  d_i = q-hat*_{t_i} - V(x_{t_i}; w_V),

q-hat* a random variable drawn by the recursion (6.14) along the stored trajectory that follows
t_i, whose expectation is the q* of (6.3)/(6.9) evaluated with the same lambdas, those (6.15)
computes for the drawn t_i (not those of (6.9)'s backward rule from Upsilon_{i+1}; with
Upsilon_max = infinity the two agree: every lambda is lambda_max). Steps 4(b) and 4(c) use this
d_i as they use the one-step d_i: (6.4) and (6.5) differentiate rho_i and V(x_i) only, q-hat* is
a constant there; its rho's and V's are evaluated at the minibatch's weights.

Our reading of (6.14). Write j_0 = t_i, j_1, j_2, ... for the events that follow it (j_{k+1} is
the next control step after j_k, same trial, stored in D; ``successor``), and
rho_j = min(phi(u_j; theta(x_j; w_theta)) / phi_j, b) at the current weights (6.8). Then

  q-hat*_j = r_{j+1}                           if x_{j+1} is terminal,
           = r_{j+1} + gamma V(x_{j+1})        if j has no successor in D ("x_{j+2} unknown": a
                                               time-out ended the trial, j is the newest event, or
                                               the next step never reached the learner) or
                                               xi >= lambda_{i+k},
           = r_{j+1} + gamma U-hat*_{j+1}      otherwise, with
  U-hat*_{j+1} = V(x_{j+1}) + rho_{j+1} (q-hat*_{j+1} - V(x_{j+1}))          (6.10)

with a fresh xi ~ U(0, 1) at every level. Unrolled, with d_k the one-step temporal difference of
event j_k (r - V(x) for a terminal one) and L the level at which the recursion stopped,

  d_i = q-hat*_{j_0} - V(x_{j_0}) = sum_{k=0}^{L} (prod_{m=1}^{k} gamma rho_{j_m}) d_k,

which is what the code evaluates (V(x_{j_{k+1}}) = V(x'_{j_k}): the same stored state).

Our reading of (6.15). The lambdas are those of the drawn index t_i (the thesis's lambda_{i,k}):
with lambda_{i+k} = lambda_max for every k before it,
  c^K = rho_i prod_{j<K} gamma lambda_{i+j} rho_{i+j+1},  b^K = sum_{k<=K} c^k,
  a^K = c^K gamma rho_{i+K+1},   lambda_{i+K} = min{lambda_max, (Upsilon_max - b^K) / a^K},
clipped below at 0 (b^0 = rho_i can exceed Upsilon_max only if b > Upsilon_max) and 0 once b^K has
reached Upsilon_max (where the printed quotient is 0/0); then Upsilon_i^K = b^K + a^K lambda_{i+K}
= b^{K+1} <= Upsilon_max for every K. (The printed "Upsilon_i^K = sum_{k<=K} a^k lambda_{i+k}"
drops the k = 0 term rho_i; b^K + a^K lambda_{i+K}, printed next to it, is the consistent form.)
The sequence is <lambda_max, ..., lambda_max, lambda_{i+K}, 0, ...> (6.2), so it has a closed
form (``lambda_sequence``): all lambdas at lambda_max until the first K at which that would make
b^{K+1} exceed Upsilon_max, lambda_{i+K} there, 0 after.

The draws. xi_k < lambda_{i+k} <= lambda_max, so the recursion cannot pass the first level at
which xi_k >= lambda_max. We draw that level first, G ~ Geometric (P(G >= g) = lambda_max^g), and
for the levels before it U_k = xi_k / lambda_max, i.i.d. U(0, 1) (``Chains.xi``); the recursion
continues at level k iff U_k < lambda_{i+k} / lambda_max. This is the same law as fresh xi's, and
it tells which events (levels 0..G) a draw may visit before any weight is used: they are found
and gathered for a whole internal-loop call at once, drawn from the algorithm's own Generator
(lockstep runs stay deterministic). The expected number of levels is at most
1 + lambda_max / (1 - lambda_max) = 1 / (1 - lambda_max) (6.2; its earlier "1 + 1/lambda_max" is a
slip). Table 7.4 / 7.1: lambda_max = 0.5, Upsilon_max = 5. With lambda_max = 0 nothing is drawn
and this is IRAWC bit for bit.

The code. Per internal-loop call, ``_samples`` finds the chains (``Chains``, in a
``LambdaSamples``); per minibatch, ``_chain`` evaluates V and rho (6.8) on every level at the
minibatch's weights and ``chain_td`` (with ``lambda_sequence`` for (6.15)) computes the sum above
for all draws at once. Their literal, per-sample forms, (6.14) as a recursion with (6.10) and
(6.15) one K at a time, are ``q_hat_literal`` and ``lambdas_literal`` below: the reference that
tests/test_irawc_lambda.py checks the vectorised forms against.

``algorithm.backend = "numba"``: the whole internal-loop call is one compiled call
(core/kernels/irawc_lambda.py, the same steps, the recursion walked level by level), which reads
D by slot: ``_draws`` makes ``_samples``'s draws from the same Generator (the levels G, then the
xi's) but gathers nothing (``SlotChains``), and the features of every slot are computed once per
five (IRAWC's ``SlotRows``). tests/test_kernels_irawc_lambda.py checks it equal to this torch
path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from irl.core.algorithms.base import Transition
from irl.core.algorithms.estimators import one_step_td, rho_and_grad_coef
from irl.core.algorithms.irawc import IRAWC, Samples
from irl.core.approximators import DTYPE, ArctanMLP
from irl.core.kernels.irawc import lift_phi
from irl.core.kernels.irawc_lambda import (
    chain_depth,
    irawc_lambda_internal_loop,
    lift_lambda_internal_loop,
)


def lambda_sequence(rho: np.ndarray, gamma: float, lam_max: float, ups_max: float) -> np.ndarray:
    """lambda_{i+k}, k = 0..K-1, of (6.15) for rows rho = (rho_i, rho_{i+1}, ..., rho_{i+K}).

    The closed form of the pattern <lambda_max, ..., lambda_max, lambda_{i+K}, 0, ...> (6.2);
    ``lambdas_literal`` is (6.15) one K at a time.
    """
    step = gamma * rho[:, 1:]  # gamma rho_{i+k+1}
    factors = np.concatenate((np.ones_like(rho[:, :1]), lam_max * step[:, :-1]), 1)
    c = rho[:, :1] * np.cumprod(factors, 1)  # c^k, all earlier lambdas at lambda_max
    b = np.cumsum(c, 1)  # b^k
    a = c * step  # a^k
    full = b + a * lam_max <= ups_max  # Upsilon_i^k with lambda_{i+k} = lambda_max fits
    part = (ups_max - b) / np.where(a > 0, a, 1.0)  # a > 0 wherever it is used
    return np.where(full, lam_max, np.where(b <= ups_max, np.clip(part, 0.0, lam_max), 0.0))


def lambdas_literal(rho: np.ndarray, gamma: float, lam_max: float, ups_max: float) -> np.ndarray:
    """(6.15) one K at a time, for one row rho = (rho_i, ..., rho_{i+K}): the reference form of
    ``lambda_sequence``. a^K = c^K gamma rho_{i+K+1}, lambda_{i+K} = min{lambda_max,
    (Upsilon_max - b^K) / a^K} (at least 0), c^{K+1} = a^K lambda_{i+K}, b^{K+1} = b^K + c^{K+1}.
    a^K = 0 follows a lambda of 0 here (rho > 0): b^K is at Upsilon_max, lambda stays 0."""
    lam, c = [], rho[0]  # c^0 = rho_i
    b = c  # b^0
    for K in range(len(rho) - 1):
        a = c * gamma * rho[K + 1]
        lam.append(max(0.0, min(lam_max, (ups_max - b) / a)) if a > 0 else 0.0)
        c = a * lam[-1]
        b += c
    return np.array(lam)


def q_hat_literal(V0: float, Vn: np.ndarray, rho: np.ndarray, r: np.ndarray,
                  terminal: np.ndarray, xi: np.ndarray, gamma: float, lam_max: float,
                  ups_max: float) -> tuple[float, int]:
    """One draw of d_i = q-hat*_i - V(x_i) by the recursion (6.14) with (6.10) and the lambdas
    of (6.15), and the number of levels it took: the per-sample reference form of ``chain_td``.

    Level k is the event j_k of the module docstring (j_0 = i): r[k] = r_{j_k + 1},
    terminal[k] = x_{j_k + 1} is terminal, Vn[k] = V(x_{j_k + 1}), rho[k] = rho_{j_k} (6.8),
    V0 = V(x_i). xi[k] = xi_k / lambda_max (``Chains.xi``) for the levels k < len(xi) that have a
    successor the draw may visit; level len(xi) has none ("x_{i+2} unknown", or the level G at
    which xi_k >= lambda_max). A terminal event has no successor.
    """
    depth = len(xi)
    lam = lambdas_literal(rho[: depth + 1], gamma, lam_max, ups_max)  # lambda_{i+k}, k < depth
    levels = 0

    def q_hat(k: int) -> float:  # (6.14) at level k
        nonlocal levels
        levels = k + 1
        if terminal[k]:
            return r[k]
        if k == depth or lam_max * xi[k] >= lam[k]:  # x_{j_k + 2} unknown, or xi_k >= lambda_{i+k}
            return r[k] + gamma * Vn[k]
        V_next = Vn[k]  # V(x_{j_{k+1}}): x_{j_k + 1} is the next event's x
        U_hat = V_next + rho[k + 1] * (q_hat(k + 1) - V_next)  # U-hat*_{j_k + 1} of (6.10)
        return r[k] + gamma * U_hat

    return q_hat(0) - V0, levels


def chain_td(V: np.ndarray, Vn: np.ndarray, rho: np.ndarray, r: np.ndarray, boot: np.ndarray,
             xi: np.ndarray, live: np.ndarray, gamma: float, lam_max: float,
             ups_max: float) -> tuple[np.ndarray, np.ndarray]:
    """d_i = q-hat*_i - V(x_i) of (6.14) for B draws at once, as the unrolled sum of the module
    docstring, and the number of levels each took (``q_hat_literal`` is the per-sample form).

    Rows are draws, columns levels 0..D (the padded layout of ``Chains``): V (B,) = V(x_i);
    Vn, rho, r, boot (B, D + 1): V(x'), rho (6.8), r and gamma (0 for a terminal x') of each
    level; xi, live (B, D): xi_k / lambda_max and whether level k + 1 exists.
    """
    D = xi.shape[1]
    Vx = np.concatenate((V[:, None], Vn[:, :D]), 1)  # V(x_{j_k}) = V(x'_{j_{k-1}})
    dk = one_step_td(r, boot, Vn, Vx)  # the one-step d of each level
    lam = lambda_sequence(rho, gamma, lam_max, ups_max)  # (6.15)
    go = (xi < lam / lam_max) & live  # (6.14): xi_k < lambda_{i+k}
    reached = np.logical_and.accumulate(go, 1)  # level k + 1 is reached
    w = np.cumprod(gamma * rho[:, 1:], 1)  # prod_{m=1}^{k} gamma rho_{j_m}
    d = dk[:, 0] + np.where(reached, w * dk[:, 1:], 0.0).sum(1)
    return d, 1.0 + reached.sum(1)


def upsilon(rho: np.ndarray, lam: np.ndarray, gamma: float) -> np.ndarray:
    """Upsilon_i^K, K = 0..len(lam)-1, of 6.2 for one row: b^{K+1} = sum_{k<=K+1} c^k."""
    c = rho[0] * np.cumprod(np.concatenate(([1.0], gamma * lam * rho[1:])))
    return np.cumsum(c)[1:]


@dataclass(frozen=True)
class Chains:
    """The events that the recursions of n draws may visit: draw s may go from level 0 (t_s)
    down to level ``depth[s]``. Weight-free data, found once per internal-loop call.

    Critic rows (x' of every level) and actor rows (x, u, ln phi_t of levels >= 1; x of level
    k + 1 is x' of level k) are flat, grouped by draw, so a minibatch's rows are one slice;
    ``cpos`` and ``apos`` place them in the (n, D + 1) layout of the padded arrays r, boot, xi.
    """

    depth: np.ndarray  # (n,) the deepest level each draw may reach
    cstart: np.ndarray  # (n + 1,) critic rows of draw s: cstart[s]:cstart[s + 1]
    astart: np.ndarray  # (n + 1,) actor rows of draw s
    Xn: torch.Tensor  # (R, f) features of x' of each level
    Xd: torch.Tensor  # (R - n, f) features of x of levels >= 1
    ud: torch.Tensor  # (R - n, m) u of levels >= 1
    logpd: torch.Tensor  # (R - n,) ln phi_t of levels >= 1
    cpos: np.ndarray  # (R,) draw * (D + 1) + level, of the critic rows
    apos: np.ndarray  # (R - n,) the same, of the actor rows
    r: np.ndarray  # (n, D + 1) r of each level, 0 past the last
    boot: np.ndarray  # (n, D + 1) gamma, or 0 for a terminal event
    xi: np.ndarray  # (n, D) xi_k / lambda_max for k < depth, 1 past it
    live: np.ndarray  # (n, D) level k + 1 exists (k < depth)

    def __getitem__(self, sl: slice) -> Chains:
        """The chains of draws sl (a minibatch), trimmed to its deepest level."""
        s0, s1, _ = sl.indices(len(self.depth))
        depth = self.depth[s0:s1]
        D, W = int(depth.max(initial=0)), self.r.shape[1]
        c0, c1, a0, a1 = self.cstart[s0], self.cstart[s1], self.astart[s0], self.astart[s1]

        def local(pos: np.ndarray) -> np.ndarray:  # re-index into the (s1 - s0, D + 1) block
            draw, lev = np.divmod(pos, W)
            return (draw - s0) * (D + 1) + lev

        return Chains(depth, self.cstart[s0 : s1 + 1] - c0, self.astart[s0 : s1 + 1] - a0,
                      self.Xn[c0:c1], self.Xd[a0:a1], self.ud[a0:a1], self.logpd[a0:a1],
                      local(self.cpos[c0:c1]), local(self.apos[a0:a1]),
                      self.r[s0:s1, : D + 1], self.boot[s0:s1, : D + 1], self.xi[s0:s1, :D],
                      self.live[s0:s1, :D])


@dataclass(frozen=True, slots=True)
class LambdaSamples(Samples):
    """IRAWC(lambda)'s: Samples (level 0 of each draw) and the chains its recursions may visit,
    what its step 4(a) reads."""

    chains: Chains


@dataclass(frozen=True, slots=True)
class SlotChains:
    """The numba path's draws for one internal-loop call: the kernel reads D by slot, so this
    is what ``Chains`` holds less everything gathered from D."""

    idx: np.ndarray  # (n,) the drawn slots t_i
    depth: np.ndarray  # (n,) the deepest level each draw may reach
    xi: np.ndarray  # (sum depth,) xi_k / lambda_max, k < depth[s], draw after draw


class IRAWCLambda(IRAWC):
    name = "irawc_lambda"
    _state = ("successor", "_prev")  # checkpointed besides IRAWC's (core/state.py)

    def __init__(self, cfg, plant, seed: int) -> None:
        super().__init__(cfg, plant, seed)
        # successor[s]: the slot of the event that continues the one in slot s, -1 if none is
        # stored (a trial's last event, the newest one, or one whose next step the learner
        # never saw). A ring database cannot drop a successor before its predecessor.
        self.successor = np.full(self.db.capacity, -1, dtype=np.int64)
        self._prev: tuple[int, Transition] | None = None  # the last event stored, and its slot

    def _store(self, tr: Transition) -> int:
        """Step 3: the five goes into D (IRAWC's), and the link that makes it the successor of
        the previous event if it continues it (the "x_{i+2}" of (6.14))."""
        slot = super()._store(tr)
        if slot >= len(self.successor):
            grown = np.full(self.db.capacity, -1, dtype=np.int64)
            grown[: len(self.successor)] = self.successor
            self.successor = grown
        # A ring database overwrites its oldest event here: the old event's successor link goes
        # with it, and no link points at it (its predecessor, older still, is gone already).
        self.successor[slot] = -1
        if self._prev is not None:
            p, prev = self._prev
            if (p != slot and not prev.terminal and prev.trial == tr.trial
                    and np.array_equal(prev.x_next, tr.x)):
                self.successor[p] = slot
        self._prev = (slot, tr)
        return slot

    def _levels(self, n: int) -> np.ndarray:
        """The levels G of n draws (the module docstring), from the algorithm's Generator."""
        if self.a.lambda_max > 0:
            return self.rng.geometric(1.0 - self.a.lambda_max, size=n) - 1  # xi_G >= lambda_max
        return np.zeros(n, dtype=np.int64)

    def _samples(self, idx: np.ndarray) -> LambdaSamples:
        """The torch path's drawn events and the chains their recursions may visit, gathered
        from D, with the levels G and the xi's drawn here for the whole call (``_gathered``)."""
        return self._gathered(idx)

    def _draws(self, idx: np.ndarray) -> SlotChains:
        """The numba path's: the same draws from the same Generator as ``_samples`` (the levels
        G, then the xi's), as slots, for the kernel that reads D itself."""
        depth = chain_depth(idx, self._levels(len(idx)), self.successor)
        return SlotChains(idx, depth, self.rng.random(int(depth.sum())))

    def _gathered(self, idx: np.ndarray) -> LambdaSamples:
        """IRAWC's X, u, ln phi_t of the drawn events, and the Chains their recursions may
        visit: the levels G are drawn here (see the module docstring), for the whole call."""
        n = len(idx)
        levels = self._levels(n)
        cols, depth, cur = [idx], np.zeros(n, dtype=np.int64), idx
        live = levels > 0
        while live.any():
            nxt = np.where(live, self.successor[cur], -1)
            live = nxt >= 0
            if not live.any():
                break
            cols.append(nxt)
            depth += live
            cur = np.where(live, nxt, cur)
            live &= depth < levels
        J = np.stack(cols, 1)  # (n, D + 1) slots, -1 past a draw's depth
        D = J.shape[1] - 1
        valid = J >= 0
        pos = np.flatnonzero(valid)  # row-major: grouped by draw, level 0 first
        lev = pos % (D + 1)
        deeper = lev > 0
        b = self.db.gather(J.ravel()[pos])
        Fn = torch.as_tensor(self.plant.features(b.x_next.astype(np.float64)), dtype=DTYPE)
        X = torch.as_tensor(self.plant.features(b.x[~deeper].astype(np.float64)), dtype=DTYPE)
        u = torch.as_tensor(b.u.astype(np.float64))
        logp = torch.as_tensor(b.logphi.astype(np.float64))
        last = ~np.append(deeper[1:], False)  # the deepest row of each draw
        r = np.zeros(n * (D + 1))
        r[pos] = b.r
        boot = np.zeros(n * (D + 1))
        boot[pos] = (~b.terminal) * self.a.gamma
        live_k = np.arange(D) < depth[:, None]
        xi = np.ones((n, D))
        xi[live_k] = self.rng.random(int(depth.sum()))  # xi_k / lambda_max, k < depth
        zero = np.zeros(1, dtype=np.int64)
        chains = Chains(
            depth, np.concatenate((zero, np.cumsum(depth + 1))),
            np.concatenate((zero, np.cumsum(depth))), Fn, Fn[~last], u[deeper], logp[deeper],
            pos, pos[deeper], r.reshape(n, D + 1), boot.reshape(n, D + 1), xi, live_k,
        )
        return LambdaSamples(X, u[~deeper], logp[~deeper], chains)

    def _chain(
        self, V: torch.Tensor, rho: torch.Tensor, ch: Chains
    ) -> tuple[torch.Tensor, np.ndarray]:
        """q-hat*_{t_i} - V(x_{t_i}) by (6.14) with the lambdas of (6.15), and the number of
        levels of each recursion, for a minibatch: V and rho (6.8) of every level at the current
        weights, then ``chain_td``."""
        a, B = self.a, len(V)
        D = ch.xi.shape[1]
        Vn_rows = self.critic(ch.Xn)[:, 0]
        if D == 0:  # no draw goes past level 0: IRAWC's d_i, to the last bit
            boot, r = torch.as_tensor(ch.boot[:, 0]), torch.as_tensor(ch.r[:, 0])
            return one_step_td(r, boot, Vn_rows, V), np.ones(B)
        logp = self.dist.log_prob(ch.ud, self.actor(ch.Xd))
        rho_rows = rho_and_grad_coef(logp, ch.logpd, a.rho_b)[0]  # (6.8) at levels >= 1
        Vn = np.zeros(B * (D + 1))
        Vn[ch.cpos] = Vn_rows.numpy()
        Vn = Vn.reshape(B, D + 1)
        rh = np.zeros(B * (D + 1))
        rh[ch.apos] = rho_rows.numpy()
        rh = rh.reshape(B, D + 1)
        rh[:, 0] = rho.numpy()
        d, levels = chain_td(V.numpy(), Vn, rh, ch.r, ch.boot, ch.xi, ch.live,
                             a.gamma, a.lambda_max, a.upsilon_max)
        return torch.from_numpy(d), levels

    def _td(self, V: torch.Tensor, rho: torch.Tensor, mb: LambdaSamples) -> torch.Tensor:
        """Step 4(a) of 7.1.3: d_i = q-hat*_{t_i} - V(x_{t_i})."""
        return self._chain(V, rho, mb.chains)[0]

    def _update_numba(self, mb: SlotChains) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Steps 4(a)-(c) of every minibatch in one compiled call (core/kernels/irawc_lambda.py)
        on the draws of ``_draws``, reading D by slot; the weights are updated in place
        (``.numpy()`` shares the tensors' memory). The last minibatch's d_i, rho_i, c_i. The
        actor and phi are those IRAWC's kernels take (``_check_numba``): an ArctanMLP with
        N(theta, C), or the lift's PD blend with N(theta, C) or phi^L."""
        a, actor, critic, dist = self.a, self.actor, self.critic, self.dist
        Fx, After = self._rows.refresh(self.db, self.plant)
        steps = [a.beta_critic, self.beta_actor, a.rho_b, a.theta_low, a.theta_high, a.g_c]
        chain = [a.gamma, a.lambda_max, a.upsilon_max]
        draws = (self.successor, mb.idx, mb.depth, mb.xi)
        if isinstance(actor, ArctanMLP):
            return irawc_lambda_internal_loop(
                actor.params.numpy(), critic.params.numpy(),
                np.array([actor.n_in, actor.n_hidden, actor.n_out, critic.n_hidden,
                          a.minibatch]),
                np.array([*steps, dist.log_norm, *chain]), dist.C_inv.numpy(), Fx, After,
                *draws)
        labelled, C_inv, normal = lift_phi(dist)
        return lift_lambda_internal_loop(
            actor.params.numpy(), critic.params.numpy(),
            np.array([critic.n_in, critic.n_hidden, a.minibatch, labelled]),
            np.array([*steps, normal[0], actor.divisor, actor.angle_scale, *normal[1:],
                      *chain]),
            C_inv, Fx, After, *draws)

    def estimate(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One draw of q-hat*_{t_i} (6.14) for each slot in idx at the current weights, and the
        number of levels each recursion took. Nothing is updated."""
        s = self._gathered(np.asarray(idx, dtype=np.int64))
        V = self.critic(s.X)[:, 0]
        rho = rho_and_grad_coef(self.dist.log_prob(s.u, self.actor(s.X)), s.logp_old,
                                self.a.rho_b)[0]
        d, levels = self._chain(V, rho, s.chains)
        return (V + d).numpy(), levels
