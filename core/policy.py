"""The exploring policy u ~ phi(. ; theta(x; w_theta)) (Table 4.1 / 5.1, step 1)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from irl.core.approximators import DTYPE, ArctanMLP
from irl.core.config import RunConfig
from irl.core.distributions import ActionDistribution, make_distribution
from irl.core.plants import Plant


class Decision(NamedTuple):
    u: np.ndarray
    theta: np.ndarray
    logphi: float


class Policy:
    def __init__(self, actor: ArctanMLP, dist: ActionDistribution, plant: Plant) -> None:
        self.actor, self.dist, self.plant = actor, dist, plant

    def act(self, x: np.ndarray, rng: np.random.Generator) -> Decision:
        X = torch.as_tensor(self.plant.features(np.asarray(x, dtype=np.float64))[None], dtype=DTYPE)
        theta = self.actor(X)
        u = self.dist.sample(theta[0].numpy(), rng)
        logphi = float(self.dist.log_prob(torch.as_tensor(u[None]), theta)[0])
        return Decision(u, theta[0].numpy().copy(), logphi)

    def theta(self, x: np.ndarray) -> np.ndarray:
        """theta(x; w) alone (for reward terms that depend on it, Plant.theta_penalty)."""
        X = torch.as_tensor(self.plant.features(np.asarray(x, dtype=np.float64))[None], dtype=DTYPE)
        return self.actor(X)[0].numpy()

    def learning_reward(self, reward: float, x_next: np.ndarray) -> float:
        """The reward the learner gets: the plant's plus its theta-dependent term (r4 of
        7.3.2 for the lift; nothing for plants without one), at the weights that acted."""
        if type(self.plant).theta_penalty is Plant.theta_penalty:
            return reward
        return reward + self.plant.theta_penalty(self.theta(x_next))


def make_actor(cfg: RunConfig, plant: Plant, rng: np.random.Generator) -> ArctanMLP:
    """theta(x; w_theta): the plant's actor kind; an MLP has as many outputs as phi has
    parameters (n for a finite set)."""
    if plant.actor_kind == "pd_blend":  # Robot Weightlifting, 7.3.1: 39 parameters
        from irl.core.blend_policy import BlendPDPolicy

        return BlendPDPolicy(rng, blend_divisor=plant.p.blend_divisor)  # type: ignore[return-value]
    dim = make_policy_distribution(cfg, plant).dim
    return ArctanMLP(plant.feature_dim, cfg.algorithm.hidden_actor, dim, rng)


def make_policy_distribution(cfg: RunConfig, plant: Plant) -> ActionDistribution:
    d = cfg.distribution
    return make_distribution(d.kind, plant.action_dim, **d.params)


def make_policy(cfg: RunConfig, plant: Plant) -> Policy:
    """An explorer's policy; its weights come from the learner (set_flat), not from here."""
    actor = make_actor(cfg, plant, np.random.default_rng(0))
    return Policy(actor, make_policy_distribution(cfg, plant), plant)
