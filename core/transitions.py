"""One transition builder: the five of a control step, as the explorer hands it on and as the
algorithm stores it (Table 5.1, steps 1-3).

``TransitionBuilder.five`` makes the step's fields from the state x_t, the decision
(u_t, theta_t, ln phi_t), the plant's reward and x_{t+1}: r is the *learning* reward (the
plant's plus any theta-dependent term, the lift's r4 of 7.3.2, at the weights that drew u_t),
and for the labelled family (6.4) the label [L_t, H_t] with ln phi^L_t go along.
``TransitionBuilder.transition`` turns such fields (a ``Five``, a received ``TransitionMsg``,
anything with those attributes) into the ``Transition`` the algorithm's database takes — the
labelled family stores [L, H] and ln phi^L in place of u and ln phi — or None when a field has
the wrong shape. The in-process runner, the explorer, the learner and ``irl learn`` all build
through here, so the four agree by construction. ``TransitionBuilder.step`` is
``transition(five(...))`` in one go, without the message's lists (the runner's per-step path).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from irl.core.algorithms.base import Transition
from irl.core.config import RunConfig
from irl.core.plants import Plant
from irl.core.policy import Decision, Policy


@dataclass(frozen=True)
class Five:
    """A step's transition as the explorer publishes it (the fields of ``TransitionMsg``
    without header, step ids and truncation)."""

    x: list[float]
    u: list[float]
    r: float
    x_next: list[float]
    logphi: float
    terminal: bool
    trial: int
    label: list[float] | None = None
    label_logphi: float | None = None

    def fields(self) -> dict[str, Any]:
        """The message fields (labels only where there are). A shallow dict: ``asdict`` would
        deep-copy the lists, 0.2 ms of the explorer's control path, for a message model that
        copies them anyway."""
        names = _FIVE_FIELDS if self.label is not None else _FIVE_FIELDS[:-2]
        return {k: getattr(self, k) for k in names}


_FIVE_FIELDS = tuple(f.name for f in fields(Five))  # label, label_logphi last


class TransitionBuilder:
    def __init__(self, cfg: RunConfig, plant: Plant) -> None:
        self.plant = plant
        self.labelled = cfg.algorithm.labelled
        if self.labelled:
            from irl.core.algorithms.labelled import make_label_phi

            self.label_phi = make_label_phi(cfg, plant)

    def five(self, policy: Policy, x, dec: Decision, reward: float, x_next, terminal: bool,
             trial: int, label=None) -> Five:
        """The five of one step; ``label`` is the state's [L, H] (the labelled family only).
        A label of the wrong shape raises ValueError (TypeError if missing)."""
        x_next = np.asarray(x_next, dtype=np.float64)
        r = policy.learning_reward(reward, x_next)
        lh = lp = None
        if self.labelled:
            lh, lp = self.label_phi.stored(label, dec.theta)
            lh = lh.tolist()
        return Five(np.asarray(x, dtype=np.float64).tolist(), dec.u.tolist(), r,
                    x_next.tolist(), dec.logphi, bool(terminal), int(trial), lh, lp)

    def step(self, policy: Policy, x, dec: Decision, reward: float, x_next, terminal: bool,
             trial: int, label=None) -> Transition:
        """``transition(five(...))`` of a step whose fields have the plant's shapes (the
        in-process runner's): the same numbers (the lists of a five hold the arrays' float64
        values), in fresh arrays as there, without the round trip through lists."""
        x_next = np.array(x_next, dtype=np.float64)
        r = policy.learning_reward(reward, x_next)
        x = np.array(x, dtype=np.float64)
        if not self.labelled:
            return Transition(x, np.array(dec.u, dtype=np.float64), r, x_next, dec.logphi,
                              bool(terminal), int(trial))
        lh, lp = self.label_phi.stored(label, dec.theta)
        return Transition(x, np.array(lh, dtype=np.float64), r, x_next, lp, bool(terminal),
                          int(trial))

    def transition(self, f) -> Transition | None:
        """The five the algorithm stores, or None if a field has the wrong shape."""
        x, u, xn = np.asarray(f.x), np.asarray(f.u), np.asarray(f.x_next)
        p = self.plant
        if x.shape != (p.state_dim,) or xn.shape != (p.state_dim,) or u.shape != (p.action_dim,):
            return None
        if not self.labelled:
            return Transition(x, u, f.r, xn, f.logphi, f.terminal, f.trial)
        if f.label is None or f.label_logphi is None or len(f.label) != self.label_phi.u_dim:
            return None
        return Transition(x, np.asarray(f.label), f.r, xn, f.label_logphi, f.terminal, f.trial)
