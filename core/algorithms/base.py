"""What every learner shares: actor theta(x; w_theta), critic V(x; w_V), phi, counters.

The learner service drives any algorithm the same way::

    owed = algo.observe(transition)   # exploration-loop step 3: one new five
    while owed: owed -= algo.update(min(owed, chunk))   # internal loop, interruptible
    publish(algo.actor.get_flat())
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from irl.core.approximators import ArctanMLP
from irl.core.config import RunConfig
from irl.core.plants import Plant
from irl.core.policy import make_actor, make_policy_distribution


@dataclass(frozen=True)
class Transition:
    """<x_t, u_t, r_{t+1}, x_{t+1}, ln phi_t>, terminal = x_{t+1} not acceptable."""

    x: np.ndarray
    u: np.ndarray
    r: float
    x_next: np.ndarray
    logphi: float
    terminal: bool
    trial: int


@dataclass
class StepStats:
    updates: int = 0
    sum_abs_td: float = 0.0
    sum_rho: float = 0.0
    clipped: int = 0
    extra: dict[str, float] = field(default_factory=dict)

    def add(self, n: int, abs_td: float, rho: float, clipped: int) -> None:
        self.updates += n
        self.sum_abs_td += abs_td
        self.sum_rho += rho
        self.clipped += clipped


class Algorithm(ABC):
    name: str
    labelled = False  # the ILRAWC family stores labels [L, H] in place of u (labelled.py)

    def __init__(self, cfg: RunConfig, plant: Plant, seed: int) -> None:
        self.cfg, self.a, self.plant = cfg, cfg.algorithm, plant
        self.rng = np.random.default_rng(seed)
        self.actor: ArctanMLP = make_actor(cfg, plant, self.rng)
        self.critic = ArctanMLP(plant.feature_dim, self.a.hidden_critic, 1, self.rng)
        self.dist = make_policy_distribution(cfg, plant)
        self.n_observed = 0  # transitions seen: the version of the published weights
        self.total_updates = 0
        self.step_stats = StepStats()

    @abstractmethod
    def observe(self, tr: Transition) -> int:
        """Take one transition; return the sample updates owed for this control step."""

    @abstractmethod
    def update(self, n: int) -> int:
        """Run up to ``n`` sample updates of the internal loop; return how many ran."""

    def begin_step(self) -> None:
        self.step_stats = StepStats()


class OneStepAlgorithm(Algorithm):
    """Short-term memory (RAWC and the Adaptive Critic Designs): one update per control step,
    on that step's transition alone."""

    def __init__(self, cfg: RunConfig, plant: Plant, seed: int) -> None:
        super().__init__(cfg, plant, seed)
        self._last: Transition | None = None

    def observe(self, tr: Transition) -> int:
        self.n_observed += 1
        self.begin_step()
        self._last = tr
        return 1

    def update(self, n: int) -> int:
        if n <= 0 or self._last is None:
            return 0
        tr, self._last = self._last, None
        self.learn(tr)
        self.total_updates += 1
        return 1

    @abstractmethod
    def learn(self, tr: Transition) -> None:
        """The algorithm's update from one transition."""
