"""RAWC(lambda), Table 4.2: RAWC with eligibility traces m_theta, m_V (section 4.6).

Per control step, on that step alone (d_t as in Table 4.1 step 3):

  3. d_t = r_{t+1} + gamma V(x_{t+1}) - V(x_t)
     (d_t = r_{t+1} - V(x_t) if x_{t+1} is not acceptable; a time-out bootstraps: spec-deviations 2)
  4. m_theta := gamma lambda m_theta + dtheta(x_t)/dw_theta d ln phi(u_t; theta)/dtheta   (4.25)
     w_theta += beta^theta d_t m_theta
  5. m_V     := gamma lambda m_V + dV(x_t)/dw_V                                        (4.26)
     w_V     += beta^V d_t m_V

so that sum_t d_t m_t approximates the forward-view steps (4.22)-(4.23) along
q^lambda_t - V(x_t) = sum_i (gamma lambda)^i d_{t+i} (4.24). Table 4.2 sets m = 0 once (step 0);
here the traces restart at every trial's start, and at a step the learner never saw (a realtime
transition dropped), since q^lambda_t sums rewards of one unbroken trajectory only.
With lambda = 0 this is RAWC (Table 4.1), to the last bit of every weight.
"""

from __future__ import annotations

import numpy as np
import torch

from irl.core.algorithms.base import Transition
from irl.core.algorithms.rawc import RAWC
from irl.core.approximators import DTYPE
from irl.core.kernels import onestep


class RAWCLambda(RAWC):
    name = "rawc_lambda"
    _state = ("m_theta", "m_V", "_prev")  # checkpointed besides the base's (core/state.py)

    def __init__(self, cfg, plant, seed: int) -> None:
        super().__init__(cfg, plant, seed)
        # Step 0: m_theta = 0, m_V = 0.
        self.m_theta = torch.zeros(self.actor.n_params, dtype=DTYPE)
        self.m_V = torch.zeros(self.critic.n_params, dtype=DTYPE)
        self._prev: Transition | None = None  # the transition the traces last took in
        # backend "numba": steps 3-5 compiled, the traces updated in place.
        self.kernel = onestep.RAWCLambdaKernel(self) if self.a.backend == "numba" else None

    def _continues(self, tr: Transition) -> bool:
        """tr is the next step of the trajectory the traces hold: same trial, no step missing."""
        p = self._prev
        return p is not None and p.trial == tr.trial and np.array_equal(p.x_next, tr.x)

    def learn(self, tr: Transition) -> None:
        restart = not self._continues(tr)
        self._prev = tr
        if self.kernel is not None:  # core/kernels/onestep.rawc_lambda_learn
            self.step_stats.add(1, abs(self.kernel.learn(tr, restart)), 1.0, 0)
            return
        if restart:  # a trial's start: the traces begin again at 0
            self.m_theta.zero_()
            self.m_V.zero_()
        a, decay = self.a, self.a.gamma * self.a.lam
        f = self.plant.features(np.stack([tr.x, tr.x_next]).astype(np.float64))
        X = torch.as_tensor(f, dtype=DTYPE)
        V, vcache = self.critic.forward(X[:1])
        # Step 3: the temporal difference; terminal: no bootstrap (spec-deviations 2).
        v_next = 0.0 if tr.terminal else float(self.critic(X[1:])[0, 0])
        d = tr.r + a.gamma * v_next - float(V[0, 0])
        theta, acache = self.actor.forward(X[:1])
        u = torch.as_tensor(np.asarray(tr.u, dtype=np.float64)[None])
        glp = self.dist.grad_log_prob(u, theta)  # d ln phi/d theta = C^-1 (u - theta), 4.5
        # The step d_t m_t is summed as d_t gamma lambda m_{t-1} + backprop(d_t glp): the same
        # vector, with d_t back-propagated inside as RAWC does (4.18), so that with lambda = 0
        # the step is RAWC's bit for bit. Hence the step first, from the old trace.
        # Step 4 (4.25): m_theta := gamma lambda m_theta + dtheta/dw_theta glp;
        #                w_theta += beta^theta d_t m_theta.
        step = self.actor.vjp(acache, d * glp).clone()
        step.add_(self.m_theta, alpha=d * decay)
        self.m_theta.mul_(decay).add_(self.actor.vjp(acache, glp))
        self.actor.params += a.beta_actor * step
        # Step 5 (4.26): m_V := gamma lambda m_V + dV(x_t)/dw_V;  w_V += beta^V d_t m_V.
        step = self.critic.vjp(vcache, torch.full((1, 1), d, dtype=DTYPE)).clone()
        step.add_(self.m_V, alpha=d * decay)
        self.m_V.mul_(decay).add_(self.critic.vjp(vcache, torch.ones((1, 1), dtype=DTYPE)))
        self.critic.params += a.beta_critic * step
        self.step_stats.add(1, abs(d), 1.0, 0)
