"""The exploration variance as the policy's recent quality grows: ``distribution.anneal``.

Not in the thesis (issue 14). The thesis's phi = N(theta, C) keeps C for good, so a policy that
has learned still explores as widely as on its first trial, and its cart still reaches the
track's bound now and then. Here C follows the step-weighted average reward A of the last
``window`` trials (the threshold's own measure, SPEC-NOTES 14):

    C(A) = C_0                              for A <= a
    C(A) = C_0 (C_1 / C_0)^((A - a) / (b - a))   for a < A < b     (geometric: equal steps
    C(A) = C_1                              for A >= b               in ln C)

with C_0 = ``variance``, C_1 = ``final``, a = ``from_average``, b = ``to_average``. C is set at
the start of each trial and holds through it.

The explorer draws u with C and records ln phi_t with it; the learner's estimators weigh the
sample by phi(u_t; theta(x_t), C) / phi_t with the C of the current trial. Importance sampling
needs only that phi_t is the density u_t was drawn from, which it is whatever C was then; the
learner's C is the variance of the policy whose quality it estimates. Both sides keep a
``VarianceSchedule`` fed with the same transitions (their trial and reward), so in lockstep
they agree at every step; in realtime the learner changes C when it stores a trial's first
transition. A restarted explorer starts again from C_0 until ``window`` trials have passed
(its densities are still the true ones).
"""

from __future__ import annotations

import math

import numpy as np

from irl.core.config import VarianceAnneal
from irl.core.state import Stateful


def annealed_variance(initial: float, anneal: VarianceAnneal, average: float | None) -> float:
    """C(A) above; ``average`` None (no trial finished yet) gives C_0."""
    if average is None or average <= anneal.from_average:
        return initial
    s = min(1.0, (average - anneal.from_average) / (anneal.to_average - anneal.from_average))
    return initial * math.exp(s * math.log(anneal.final / initial))


class VarianceSchedule(Stateful):
    """C for each trial from the transitions of the trials before it.

    ``add(trial, r)`` takes one transition's trial and reward; ``at_trial(trial)`` closes the
    trials before ``trial`` and returns its C. ``add`` of a later trial closes the earlier
    too, so a learner that sees only transitions calls ``add`` alone."""

    _state = ("trial", "total", "steps", "totals", "lengths")

    def __init__(self, initial: float, anneal: VarianceAnneal) -> None:
        self.initial, self.anneal = float(initial), anneal
        self.variance = self.initial
        self.trial = 0  # the trial being summed
        self.total, self.steps = 0.0, 0
        self.totals = np.zeros(0)  # the last ``window`` finished trials' rewards and steps
        self.lengths = np.zeros(0, dtype=np.int64)

    def at_trial(self, trial: int) -> float:
        if trial > self.trial:
            if self.steps:
                self.totals = np.append(self.totals, self.total)[-self.anneal.window:]
                self.lengths = np.append(self.lengths, self.steps)[-self.anneal.window:]
                self.variance = annealed_variance(self.initial, self.anneal, self.average)
            self.trial, self.total, self.steps = trial, 0.0, 0
        return self.variance

    def add(self, trial: int, r: float) -> None:
        self.at_trial(trial)
        if trial == self.trial:  # (a late transition of a closed trial would be ignored)
            self.total += r
            self.steps += 1

    @property
    def average(self) -> float | None:
        """A: the step-weighted average reward of the last ``window`` finished trials."""
        n = int(self.lengths.sum())
        return float(self.totals.sum()) / n if n else None

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.variance = annealed_variance(self.initial, self.anneal, self.average)
