"""What the two randomized Adaptive Critic Designs of section 7.2.4 share (Tables 7.5, 7.6).

Both are short-memory: one update per control step, on that step's transition alone, as RAWC
(Table 4.1). Step 1 of both tables, ``u_t ~ N(A(x_t; w_A), sigma^2)``, is the explorer's
``u ~ phi(. ; theta(x))`` with phi normal of variance sigma^2 and theta = A = ``self.actor``, so
the plant and explorer processes are those of every other algorithm.

Networks that take an action see ``[f(x), u / action_scale]``: f is the plant's normalised
feature vector (7.2.1) and ``action_scale`` the assumed standard deviation of u (7.1 normalises
every input by one; the thesis gives none for u). They see u as drawn, not the clipped force F:
the reward depends on u itself through ``-0.2 |u - F|`` (7.2.2), and the networks learn the clip.
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np
import torch

from irl.core.algorithms.base import OneStepAlgorithm, Transition
from irl.core.approximators import DTYPE
from irl.core.config import RunConfig
from irl.core.plants import Plant


class OneStepACD(OneStepAlgorithm):
    """observe -> one owed update; update -> the table's steps on the last transition."""

    def __init__(self, cfg: RunConfig, plant: Plant, seed: int) -> None:
        if cfg.distribution.kind != "normal":
            raise ValueError(
                f"{self.name}: Tables 7.5/7.6 draw u ~ N(A(x), sigma^2); "
                f"distribution.kind must be 'normal', not {cfg.distribution.kind!r}"
            )
        super().__init__(cfg, plant, seed)

    # backend "numba": the subclass's steps compiled (core/kernels/onestep.py), set by it once
    # its networks are built; ``step_compiled`` calls it.
    kernel = None

    def learn(self, tr: Transition) -> None:
        if self.kernel is not None:
            self.step_compiled(tr)
            return
        f = self.plant.features(np.stack([tr.x, tr.x_next]).astype(np.float64))
        X = torch.as_tensor(f, dtype=DTYPE)
        u = torch.as_tensor(np.asarray(tr.u, dtype=np.float64).reshape(1, -1))
        self.step(X[:1], u, tr.r, X[1:], tr.terminal)

    @abstractmethod
    def step(self, X: torch.Tensor, u: torch.Tensor, r: float, Xn: torch.Tensor,
             terminal: bool) -> None:
        """The table's steps for one transition: features X, Xn (1, d), action u (1, m)."""

    @abstractmethod
    def step_compiled(self, tr: Transition) -> None:
        """``step`` for one transition by ``self.kernel``, with the same statistics."""

    def with_action(self, X: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """The input [f(x), u / action_scale] of a network of (x, u)."""
        return torch.cat([X, u / self.a.action_scale], dim=1)

    def d_action(self, d_input: torch.Tensor) -> torch.Tensor:
        """The u-part of a gradient with respect to [f(x), u / action_scale], as d/du."""
        return d_input[:, self.plant.feature_dim :] / self.a.action_scale

    def outside_box(self, act: torch.Tensor) -> int:
        """Coordinates of A(x) outside the G box: where G of (7.1) acts (the stats' 'clipped')."""
        return int(((act < self.a.theta_low) | (act > self.a.theta_high)).sum())
