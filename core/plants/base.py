"""The plant interface shared by the plant service, the tests and third-party RL code.

It follows gymnasium's conventions: ``reset(seed=...) -> (obs, info)`` and
``step(action) -> (obs, reward, terminated, truncated, info)``; ``info["applied"]``, when
present, is the action as it acted (e.g. clipped), which the plant service repeats when the
next action is late. ``terminated`` means the new
state is not acceptable (the thesis's terminal event, no bootstrapping); ``truncated`` means the
trial's random duration ran out (bootstrap from the next state's value).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, NamedTuple

import numpy as np


class StepResult(NamedTuple):
    obs: np.ndarray
    reward: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]


class Plant(ABC):
    """A simulated plant stepped once per control period ``dt`` (seconds of plant time)."""

    name: str
    state_dim: int
    action_dim: int
    feature_dim: int
    dt: float
    action_limit: float = float("inf")  # |u| beyond this is a malformed action, not a control
    # The actor theta(x; w): "mlp" (the arctan perceptron of 7.1) or a plant-specific one.
    actor_kind: str = "mlp"
    # Labels for the ILRAWC family (6.4): step() puts ``label`` and ``label_states`` in info.
    has_labels: bool = False

    def __init__(self) -> None:
        self.np_random = np.random.default_rng()

    @abstractmethod
    def reset(self, *, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new trial; ``seed`` re-seeds the plant's generator (gymnasium semantics)."""

    @abstractmethod
    def step(self, action: np.ndarray) -> StepResult:
        """Apply ``action`` for one control period."""

    def safe_action(self) -> np.ndarray:
        """The action a plant applies when control fails (explorer silent or its output
        invalid): documented per plant. The default is zero in every coordinate."""
        return np.zeros(self.action_dim)

    def theta_penalty(self, theta: np.ndarray) -> float:
        """A reward term that depends on the actor's theta(x_{t+1}), which the plant does not
        know (e.g. r_{t+1,4} of 7.3.2); whoever computes theta adds it. Default: none."""
        return 0.0

    @abstractmethod
    def features(self, states: np.ndarray) -> np.ndarray:
        """Normalised approximator inputs for a batch of raw states, shape (..., feature_dim)."""


def label_of(info: dict) -> np.ndarray:
    """[L_t, H_t] of one step from a labelling plant's info (6.19, 6.20)."""
    return np.concatenate([info["label"], info["label_states"]])
