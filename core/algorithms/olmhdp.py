"""On-Line Modeling HDP with randomized control: Table 7.6 (section 7.2.4), Tables 7.7, 7.8.

Networks: the actor A(x; w_A) (``self.actor``, M^A), the critic V(x; w_V) (``self.critic``,
M^V, the base class's ``make_critic``: Table 7.6 learns V, not Q), and the learned model of
the plant: R~(x, u; w_R) of R (2.4) (``self.model_r``, M^R, one output) and S~(x, u; w_S) of
S (2.5) (``self.model_s``, M^S, one output per feature), drawn in that order after V. The
model networks take [f(x), u / s] (``core/algorithms/acd.py``). With

  Q(x, u) = R~(x, u) + gamma V(S~(x, u))            (2.4), (2.5), Table 7.6 step 4

for the transition <x_t, u_t, r_{t+1}, x_{t+1}> of steps 1-2 (u_t ~ N(A(x_t), sigma^2)):

  3. Model improvement:
       w_R += beta^R dR~(x_t, u_t)/dw_R (r_{t+1} - R~(x_t, u_t))
       w_S += beta^S dS~(x_t, u_t)/dw_S (f(x_{t+1}) - S~(x_t, u_t))
  4. Policy improvement, G of (7.1) with the box and c of 7.2.2:
       w_A += beta^A dA(x_t)/dw_A G(dQ(x_t, a)/da |_{a = A(x_t)}, A(x_t)),
       dQ/da = dR~/da + gamma (dS~/da)^T dV/ds |_{s = S~(x_t, a)}
  5. Policy evaluation:
       w_V += beta^V dV(x_t)/dw_V (Q(x_t, A(x_t)) - V(x_t))

Readings (docs/spec-deviations.md):
- S~ models the next *feature vector* f(x_{t+1}) = E(f(x_{t+1}) | x_t, u_t), not the raw state:
  V reads S~'s output directly and the pole angle enters as (sin, cos), without a wrap at 2 pi.
  Step 3's "s_{t+1}" is read as this target, and step 4's "V(S(x, u; w_S))" as V(S~(x, u)).
- Termination (spec-deviations 2): when x_{t+1} was not acceptable, steps 4 and 5 use
  Q(x_t, a) = R~(x_t, a) without the gamma V(S~) term. The flag is the one observed for u_t, the
  only outcome the learner sees; R~ carries the -30 of the track bound (it learns E r).
- The steps run in the table's order, each with the weights the previous steps left: step 4 uses
  the new model, step 5 the new model and the new actor.
"""

from __future__ import annotations

import torch

from irl.core.algorithms.acd import OneStepACD
from irl.core.algorithms.base import Transition
from irl.core.algorithms.estimators import bound_G
from irl.core.approximators import DTYPE, ArctanMLP
from irl.core.config import RunConfig
from irl.core.kernels import onestep
from irl.core.plants import Plant


class OLMHDP(OneStepACD):
    name = "olmhdp"
    _state = ("model_r", "model_s")  # checkpointed besides the base's (core/state.py)

    def __init__(self, cfg: RunConfig, plant: Plant, seed: int) -> None:
        super().__init__(cfg, plant, seed)
        d_in = plant.feature_dim + plant.action_dim
        v = self.a.init_variance
        self.model_r = ArctanMLP(d_in, self.a.hidden_r, 1, self.rng, v)
        self.model_s = ArctanMLP(d_in, self.a.hidden_s, plant.feature_dim, self.rng, v)
        if self.a.backend == "numba":  # steps 3-5 compiled, tested equal to ``step`` below
            self.kernel = onestep.OLMHDPKernel(self)

    def step_compiled(self, tr: Transition) -> None:
        d, clipped, err_r, rms_s = self.kernel.learn(tr)  # core/kernels/onestep.olmhdp_learn
        self.step_stats.add(1, abs(d), 1.0, clipped)
        self.step_stats.extra = {"model_abs_err_r": err_r, "model_rms_err_s": rms_s}

    def q_and_grad(self, X: torch.Tensor, a: torch.Tensor,
                   bootstrap: bool) -> tuple[torch.Tensor, torch.Tensor]:
        """Q(x, a) of Table 7.6 step 4 and dQ/da, through R~, and S~ then V."""
        Z = self.with_action(X, a)
        one = torch.ones((len(X), 1), dtype=DTYPE)
        Q, rcache = self.model_r.forward(Z)
        dZ = self.model_r.input_vjp(rcache, one)
        if bootstrap:
            S, scache = self.model_s.forward(Z)
            V, vcache = self.critic.forward(S)
            Q = Q + self.a.gamma * V
            dV_ds = self.critic.input_vjp(vcache, one)
            dZ = dZ + self.a.gamma * self.model_s.input_vjp(scache, dV_ds)
        return Q, self.d_action(dZ)

    def step(self, X: torch.Tensor, u: torch.Tensor, r: float, Xn: torch.Tensor,
             terminal: bool) -> None:
        a, R, S, V = self.a, self.model_r, self.model_s, self.critic
        # Step 3: adjust R~ towards r_{t+1} and S~ towards f(x_{t+1}), at the applied u_t.
        Z = self.with_action(X, u)
        Rt, rcache = R.forward(Z)
        err_r = r - Rt
        R.params.add_(R.vjp(rcache, err_r), alpha=a.beta_r)
        St, scache = S.forward(Z)
        err_s = Xn - St
        S.params.add_(S.vjp(scache, err_s), alpha=a.beta_s)
        # Step 4: dQ/da at a = A(x_t), bounded by G (7.1), back-propagated through the actor.
        A, acache = self.actor.forward(X)
        _, dQ_dA = self.q_and_grad(X, A, not terminal)
        g = bound_G(dQ_dA, A, a.theta_low, a.theta_high, a.g_c)
        self.actor.params.add_(self.actor.vjp(acache, g), alpha=a.beta_actor)
        # Step 5: V(x_t) towards Q(x_t, A(x_t)) with the actor and model just updated.
        q, _ = self.q_and_grad(X, self.actor(X), not terminal)
        Vt, vcache = V.forward(X)
        d = q - Vt
        V.params.add_(V.vjp(vcache, d), alpha=a.beta_critic)
        self.step_stats.add(1, abs(float(d[0, 0])), 1.0, self.outside_box(A))
        self.step_stats.extra = {
            "model_abs_err_r": abs(float(err_r[0, 0])),
            "model_rms_err_s": float(err_s.pow(2).mean().sqrt()),
        }
