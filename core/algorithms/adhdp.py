"""AD-HDP with randomized control: Table 7.5 (section 7.2.4), parameters Tables 7.7 and 7.8.

Networks: the actor A(x; w_A) (``self.actor``, M^A hidden neurons) and the critic
Q(x, u; w_Q) (``self.critic``, M^Q = ``hidden_critic`` hidden neurons, input [f(x), u / s],
see ``core/algorithms/acd.py``; built by ``make_critic``: there is no V). For the transition
<x_t, u_t, r_{t+1}, x_{t+1}> of step 1 (u_t ~ N(A(x_t), sigma^2), drawn by the explorer) and
step 2:

  3. Policy improvement, G of (7.1) with the box and c of 7.2.2:
       w_A += beta^A dA(x_t)/dw_A G(dQ(x_t, a)/da |_{a = A(x_t)}, A(x_t))
  4. Policy evaluation:
       q_t  = r_{t+1} + gamma Q(x_{t+1}, A(x_{t+1}))       (q_t = r_{t+1} if x_{t+1} is not
                                                            acceptable, spec-deviations 2)
       w_Q += beta^Q dQ(x_t, u_t)/dw_Q (q_t - Q(x_t, u_t))

Readings (docs/spec-deviations.md):
- Step 4's prose "towards r_{t+1} + gamma Q(x_t, u_{t+1})" is a misprint: the formula for q_t
  below it (and Table 2.4) evaluate Q at x_{t+1} and the actor's action A(x_{t+1}), not at a drawn
  u_{t+1}; the code follows the formula.
- The steps run in the table's order: A(x_{t+1}) in step 4 uses w_A after step 3, and step 3
  uses w_Q before step 4.
- A time-out (the trial's random end) is not terminal: it bootstraps.
"""

from __future__ import annotations

import numpy as np
import torch

from irl.core.algorithms.acd import OneStepACD
from irl.core.algorithms.base import Transition
from irl.core.algorithms.estimators import bound_G
from irl.core.approximators import DTYPE, ArctanMLP
from irl.core.config import RunConfig
from irl.core.kernels import onestep
from irl.core.plants import Plant


class ADHDP(OneStepACD):
    name = "adhdp"

    def __init__(self, cfg: RunConfig, plant: Plant, seed: int) -> None:
        super().__init__(cfg, plant, seed)
        if self.a.backend == "numba":  # steps 3-4 compiled, tested equal to ``step`` below
            self.kernel = onestep.ADHDPKernel(self)

    def step_compiled(self, tr: Transition) -> None:
        d, clipped = self.kernel.learn(tr)  # core/kernels/onestep.adhdp_learn
        self.step_stats.add(1, abs(d), 1.0, clipped)

    def make_critic(self) -> ArctanMLP:
        """The critic Q(x, u; w_Q) of Table 7.5, in place of the base class's V(x): AD-HDP has
        no V.

        AD-HDP used to build an (unused) V first and then Q, both from ``self.rng``, so Q's
        initial weights, and with them every AD-HDP run recorded so far (tests/golden), come
        from the numbers that follow V's draws. To keep them bit for bit, V's draws are taken
        and dropped here: ArctanMLP draws its hidden layer (weights and biases, the output
        layer is zero) in one ``rng.normal(0, sqrt(1 / n_in))`` of n_hidden (n_in + 1) numbers.
        """
        n_x, hidden = self.plant.feature_dim, self.a.hidden_critic
        self.rng.normal(0.0, np.sqrt(1.0 / n_x), size=hidden * (n_x + 1))  # V's draws, dropped
        return ArctanMLP(n_x + self.plant.action_dim, hidden, 1, self.rng,
                         self.a.init_variance)

    def step(self, X: torch.Tensor, u: torch.Tensor, r: float, Xn: torch.Tensor,
             terminal: bool) -> None:
        a, Q = self.a, self.critic
        one = torch.ones((1, 1), dtype=DTYPE)
        # Step 3: dQ/da at a = A(x_t), bounded by G (7.1), back-propagated through the actor.
        A, acache = self.actor.forward(X)
        _, qcache = Q.forward(self.with_action(X, A))
        dQ_dA = self.d_action(Q.input_vjp(qcache, one))
        g = bound_G(dQ_dA, A, a.theta_low, a.theta_high, a.g_c)
        self.actor.params.add_(self.actor.vjp(acache, g), alpha=a.beta_actor)
        # Step 4: q_t with the actor just updated; no bootstrap past an unacceptable state.
        q = r
        if not terminal:
            q += a.gamma * float(Q(self.with_action(Xn, self.actor(Xn)))[0, 0])
        Qt, qcache = Q.forward(self.with_action(X, u))
        d = q - float(Qt[0, 0])
        Q.params.add_(Q.vjp(qcache, torch.full((1, 1), d, dtype=DTYPE)), alpha=a.beta_critic)
        self.step_stats.add(1, abs(d), 1.0, self.outside_box(A))
