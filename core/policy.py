"""The exploring policy u ~ phi(. ; theta(x; w_theta)) (Table 4.1 / 5.1, step 1).

``Policy`` is the torch reference; ``CompiledPolicy`` the same policy with theta(x) and ln phi
compiled (core/kernels), chosen by ``make_policy`` for ``algorithm.backend = "numba"`` when the
actor is an arctan perceptron and phi is normal. The lift's BlendPDPolicy actor (7.3.1) and the
other distributions of 3.3 stay on torch. Both draw u by ``dist.sample(theta, rng)``, so a seed
gives the same stream of draws on either (tests/test_kernels_onestep.py).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from irl.core.approximators import DTYPE, ArctanMLP, FlatParams
from irl.core.config import RunConfig
from irl.core.distributions import ActionDistribution, NormalDistribution, make_distribution
from irl.core.kernels.onestep import LastFeatures, normal_log_prob, policy_forward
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

    def set_variance(self, variance: float) -> None:
        """phi = N(theta, variance I) from the next draw on (``distribution.anneal``,
        core/exploration.py)."""
        self.dist = self.dist.with_variance(variance)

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


class CompiledPolicy(Policy):
    """``Policy`` for an ArctanMLP actor and phi = N(theta, C), its arithmetic compiled:
    theta(x) by core/kernels/nets.mlp_forward and ln phi by onestep.normal_log_prob, on the
    actor's own parameters (a numpy view of its tensor, so ``set_flat`` reaches it)."""

    def __init__(self, actor: ArctanMLP, dist: NormalDistribution, plant: Plant) -> None:
        super().__init__(actor, dist, plant)
        self.features = LastFeatures(plant.features)  # the runner shares the learner's
        self._p = actor.params.numpy()
        self._dims = (actor.n_in, actor.n_hidden, actor.n_out)
        self._ws = np.empty(2 * actor.n_hidden)  # the hidden layer's a, h
        self._C_inv, self._log_norm = dist.C_inv.numpy(), dist.log_norm
        # Compile (or load from numba's cache) now, not at a realtime run's first action.
        theta = policy_forward(self._p, *self._dims, np.zeros(actor.n_in), self._ws)
        normal_log_prob(theta, theta, self._C_inv, self._log_norm)

    def set_variance(self, variance: float) -> None:
        super().set_variance(variance)
        self._C_inv, self._log_norm = self.dist.C_inv.numpy(), self.dist.log_norm

    def act(self, x: np.ndarray, rng: np.random.Generator) -> Decision:
        theta = self.theta(x)
        u = self.dist.sample(theta, rng)
        return Decision(u, theta, normal_log_prob(u, theta, self._C_inv, self._log_norm))

    def theta(self, x: np.ndarray) -> np.ndarray:
        return policy_forward(self._p, *self._dims, self.features(x), self._ws)


def make_actor(cfg: RunConfig, plant: Plant, rng: np.random.Generator) -> ArctanMLP:
    """theta(x; w_theta): the plant's actor kind; an MLP has as many outputs as phi has
    parameters (n for a finite set)."""
    if plant.actor_kind == "pd_blend":  # Robot Weightlifting, 7.3.1: 39 parameters
        from irl.core.blend_policy import BlendPDPolicy

        return BlendPDPolicy(rng, blend_divisor=plant.p.blend_divisor)  # type: ignore[return-value]
    dim = make_policy_distribution(cfg, plant).dim
    return ArctanMLP(plant.feature_dim, cfg.algorithm.hidden_actor, dim, rng,
                     cfg.algorithm.init_variance)


def make_policy_distribution(cfg: RunConfig, plant: Plant) -> ActionDistribution:
    d = cfg.distribution
    return make_distribution(d.kind, plant.action_dim, **d.params)


def make_policy(cfg: RunConfig, plant: Plant, actor: FlatParams | None = None) -> Policy:
    """An explorer's policy; its weights come from the learner (set_flat), not from here.
    ``actor``: act with this network itself (the in-process runner passes the learner's, whose
    weights are the ones the explorer would hold). Compiled for backend numba where it can be."""
    if actor is None:
        actor = make_actor(cfg, plant, np.random.default_rng(0))
    dist = make_policy_distribution(cfg, plant)
    if (cfg.algorithm.backend == "numba" and type(actor) is ArctanMLP
            and isinstance(dist, NormalDistribution)):
        return CompiledPolicy(actor, dist, plant)
    return Policy(actor, dist, plant)  # type: ignore[arg-type]
