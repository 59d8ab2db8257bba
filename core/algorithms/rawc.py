"""RAWC, Table 4.1: one actor and one critic step per control step, on that step alone."""

from __future__ import annotations

import numpy as np
import torch

from irl.core.algorithms.base import OneStepAlgorithm, Transition
from irl.core.approximators import DTYPE
from irl.core.config import RunConfig
from irl.core.kernels import onestep
from irl.core.plants import Plant


class RAWC(OneStepAlgorithm):
    name = "rawc"

    def __init__(self, cfg: RunConfig, plant: Plant, seed: int) -> None:
        super().__init__(cfg, plant, seed)
        # backend "numba": steps 3-5 compiled, tested equal to the torch steps below
        # (RAWC(lambda) binds its own kernel, with its traces).
        self.kernel = None
        if self.a.backend == "numba" and type(self) is RAWC:
            self.kernel = onestep.RAWCKernel(self)

    def learn(self, tr: Transition) -> None:
        if self.kernel is not None:  # core/kernels/onestep.rawc_learn
            self.step_stats.add(1, abs(self.kernel.learn(tr)), 1.0, 0)
            return
        f = self.plant.features(np.stack([tr.x, tr.x_next]).astype(np.float64))
        X = torch.as_tensor(f, dtype=DTYPE)
        V, cache = self.critic.forward(X[:1])
        # Step 3: d_t = r + gamma V(x_{t+1}) - V(x_t); terminal: no bootstrap (spec-deviations 2).
        v_next = 0.0 if tr.terminal else float(self.critic(X[1:])[0, 0])
        d = tr.r + self.a.gamma * v_next - float(V[0, 0])
        theta, acache = self.actor.forward(X[:1])
        u = torch.as_tensor(np.asarray(tr.u, dtype=np.float64)[None])
        # Step 4 (4.15): back-propagate d C^-1 (u - theta) through the actor (4.18).
        self.actor.params += self.a.beta_actor * self.actor.vjp(
            acache, d * self.dist.grad_log_prob(u, theta)
        )
        # Step 5 (4.16): w_V += beta^V d dV/dw_V.
        self.critic.params += self.a.beta_critic * self.critic.vjp(
            cache, torch.full((1, 1), d, dtype=DTYPE)
        )
        self.step_stats.add(1, abs(d), 1.0, 0)
