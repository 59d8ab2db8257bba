"""What every learner shares: actor theta(x; w_theta), critic V(x; w_V) (AD-HDP: Q(x, u; w_Q)),
phi, counters.

The learner service drives any algorithm the same way::

    owed = algo.observe(transition)   # exploration-loop step 3: one new five
    while owed: owed -= algo.update(min(owed, chunk))   # internal loop, interruptible
    publish(algo.weights())

A checkpoint is ``algo.state_dict()`` (core/state.py): each class lists the attributes its
learning changes in ``_state``, and ``load_state_dict`` pours them into an algorithm freshly
built from the run's config, which then continues bit for bit.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from irl.core.approximators import ArctanMLP
from irl.core.config import ConfigError, RunConfig
from irl.core.plants import Plant
from irl.core.policy import make_actor, make_policy_distribution
from irl.core.state import Stateful, record

if TYPE_CHECKING:
    from irl.core.database import TransitionDatabase


@record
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


@record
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


class Algorithm(Stateful, ABC):
    name: str
    labelled = False  # the ILRAWC family stores labels [L, H] in place of u (labelled.py)
    db: TransitionDatabase | None = None  # D, for the algorithms that keep one (irawc.py)
    anneals = False  # takes distribution.anneal (the IRAWC family's estimators, irawc.py)
    _state = ("rng", "actor", "critic", "n_observed", "total_updates", "step_stats")

    def __init__(self, cfg: RunConfig, plant: Plant, seed: int) -> None:
        self.cfg, self.a, self.plant = cfg, cfg.algorithm, plant
        self.rng = np.random.default_rng(seed)
        # Step 0 of every table: the initial weights, the actor's then the critic's, drawn in
        # this order from the algorithm's own Generator.
        self.actor: ArctanMLP = make_actor(cfg, plant, self.rng)
        self.critic: ArctanMLP = self.make_critic()
        self.dist = make_policy_distribution(cfg, plant)
        if cfg.distribution.anneal is not None and not self.anneals:
            raise ConfigError(
                f"config field distribution.anneal: {self.name!r} keeps phi's variance fixed "
                "(anneal takes irawc, irawc_lambda, sirawc and sirawc_lambda)")
        self.n_observed = 0  # transitions seen: the version of the published weights
        self.total_updates = 0
        self.step_stats = StepStats()

    def make_critic(self) -> ArctanMLP:
        """The critic V(x; w_V), M^V = ``hidden_critic`` hidden neurons, its initial weights
        drawn from ``self.rng`` right after the actor's. AD-HDP learns Q(x, u) instead and
        overrides this (adhdp.py); OLM-HDP uses this V (Table 7.6 steps 4, 5)."""
        return ArctanMLP(self.plant.feature_dim, self.a.hidden_critic, 1, self.rng,
                         self.a.init_variance)

    @abstractmethod
    def observe(self, tr: Transition) -> int:
        """Take one transition; return the sample updates owed for this control step."""

    @abstractmethod
    def update(self, n: int) -> int:
        """Run up to ``n`` sample updates of the internal loop; return how many ran."""

    def begin_step(self) -> None:
        self.step_stats = StepStats()

    @property
    def db_size(self) -> int:
        """#D, the transitions held (0 without a database)."""
        return 0 if self.db is None else len(self.db)

    def weights(self) -> np.ndarray:
        """The actor's flat weights w_theta, as the learner publishes them."""
        return self.actor.get_flat()

    @property
    def stats(self) -> StepStats:
        """The statistics of the current control step."""
        return self.step_stats


class OneStepAlgorithm(Algorithm):
    """Short-term memory (RAWC and the Adaptive Critic Designs): one update per control step,
    on that step's transition alone."""

    _state = ("_last",)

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
