"""The lockstep run in one process: the same plant, policy and learner steps the four services
perform, in the same order and with the same random streams, without a bus.

``tests/test_pipeline.py`` checks that the four-process lockstep pipeline produces exactly the
transitions of this runner for a seed; long learning experiments (docs/results.md) use it.

``Lockstep`` is the run as an object, one ``trial()`` at a time. Between two trials its
``state_dict()`` holds everything the run has changed: the algorithm's whole state (networks,
database, its random generator, ...: ``Algorithm.state_dict``), the explorer's and the plant's
random streams, the variance schedule, the trials so far and the run's counters. Poured into a
``Lockstep`` freshly built for the same config (``load_state_dict``), the run goes on exactly as
it would have without the stop, bit for bit (``tests/test_lockstep_resume.py``): what lets a
sweep's long run survive its process (``irl.tools.train``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from irl.core.algorithms import Algorithm, Transition, make_algorithm
from irl.core.config import RunConfig
from irl.core.exploration import VarianceSchedule
from irl.core.kernels.onestep import OneStepKernel
from irl.core.plants import build_plant
from irl.core.plants.base import label_of
from irl.core.policy import CompiledPolicy, make_policy
from irl.core.seeding import derive_seeds
from irl.core.state import Stateful
from irl.core.transitions import TransitionBuilder


@dataclass(frozen=True)
class TrialRecord:
    trial: int
    steps: int
    total_reward: float
    terminal: bool  # ended at an unacceptable state (the track bound)
    x0: tuple[float, ...] = ()  # the trial's initial state


@dataclass
class RunResult:
    trials: list[TrialRecord] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)
    algorithm: Algorithm | None = None
    max_abs_theta: float = 0.0  # largest |theta(x; w)| the explorer acted on
    steps_theta_outside: int = 0  # actions drawn with theta outside the G box (if any)
    steps: int = 0


class Lockstep(Stateful):
    """One in-process run of ``cfg``: ``trial()`` runs the next trial; ``stopped()`` says whether
    the config's stop rule (trials, average) is reached; ``result()`` is the run so far."""

    _state = ("algo", "rng", "plant_rng", "env_rng", "schedule", "table", "steps",
              "max_abs_theta", "steps_theta_outside")

    def __init__(self, cfg: RunConfig, *, keep_transitions: bool = False) -> None:
        import torch

        # One thread: reductions then sum in one order, in this process and in the services.
        torch.set_num_threads(1)
        self.cfg = cfg
        self.seeds = derive_seeds(cfg.seed)
        self.plant = plant = build_plant(cfg)
        self.algo = algo = make_algorithm(cfg, plant, self.seeds["learner"])
        # The policy acts with the learner's actor itself: at every action it holds the weights
        # the explorer would have been sent (the learner's after the previous step's updates).
        self.policy = make_policy(cfg, plant, actor=algo.actor)
        kernel = getattr(algo, "kernel", None)
        if isinstance(self.policy, CompiledPolicy) and isinstance(kernel, OneStepKernel):
            # The learner remembers the features of the last states it saw, and the policy's
            # x_t is its last x_{t+1}: sharing the memory computes each state's features once.
            self.policy.features = kernel.features
        self.build = TransitionBuilder(cfg, plant)
        self.box = cfg.algorithm.theta_box  # G's box of theta, where the algorithm has one
        self.rng = np.random.default_rng(self.seeds["explorer"])
        d = cfg.distribution  # the explorer's side of an annealed C (core/exploration.py)
        self.schedule = None if d.anneal is None else VarianceSchedule(d.variance, d.anneal)
        self.keep_transitions = keep_transitions
        self.trials: list[TrialRecord] = []
        self.transitions: list[Transition] = []  # kept ones (this object's trials only)
        self.steps = 0
        self.max_abs_theta = 0.0
        self.steps_theta_outside = 0

    # -- the run --------------------------------------------------------------------------------

    def trial(self, max_steps: int | None = None) -> TrialRecord:
        """The next trial, to its end or until the run has taken ``max_steps`` steps in all."""
        k = len(self.trials)
        plant, policy, algo, rng = self.plant, self.policy, self.algo, self.rng
        x, _ = plant.reset(seed=self.seeds["plant"]) if k == 0 else plant.reset()
        total, n, x0 = 0.0, 0, tuple(float(v) for v in x)
        if self.schedule is not None:
            policy.set_variance(self.schedule.at_trial(k))
        while True:
            dec = policy.act(x, rng)
            theta = dec.theta.tolist()  # a few numbers: Python's max and compares beat numpy's
            self.max_abs_theta = max(self.max_abs_theta, max(map(abs, theta)))
            if self.box is not None:
                lo, hi = self.box
                self.steps_theta_outside += any(v < lo or v > hi for v in theta)
            res = plant.step(dec.u)
            label = label_of(res.info) if self.build.labelled else None  # 6.4: [L_t, H_t]
            # transition(five(...)), as the explorer and learner build it, in one go
            tr = self.build.step(policy, x, dec, res.reward, res.obs, res.terminated, k, label)
            algo.update(algo.observe(tr))  # the step's whole intensity, in one call
            if self.schedule is not None:
                self.schedule.add(tr.trial, tr.r)
            if self.keep_transitions:
                self.transitions.append(tr)
            total += res.reward
            n += 1
            self.steps += 1
            x = res.obs
            if res.terminated or res.truncated or (max_steps and self.steps >= max_steps):
                break
        rec = TrialRecord(k, n, total, res.terminated, x0)
        self.trials.append(rec)
        return rec

    def stopped(self) -> bool:
        """Whether the config's stop rule (stop.trials, stop.average, stop.steps) is reached."""
        return self.cfg.stop.reached([t.total_reward for t in self.trials],
                                     [t.steps for t in self.trials])

    def result(self) -> RunResult:
        return RunResult(list(self.trials), list(self.transitions), self.algo,
                         self.max_abs_theta, self.steps_theta_outside, self.steps)

    # -- what state_dict holds besides the algorithm and the generators ------------------------

    @property
    def plant_rng(self) -> np.random.Generator:
        """The plant's random stream (trial lengths, initial states, loads, the reference)."""
        return self.plant.np_random

    @plant_rng.setter
    def plant_rng(self, g: np.random.Generator) -> None:
        self.plant.np_random = g

    @property
    def env_rng(self) -> np.random.Generator | None:
        """A gymnasium plant's environment's own stream (its resets draw from it), else None."""
        env = getattr(self.plant, "env", None)
        return None if env is None else env.unwrapped.np_random

    @env_rng.setter
    def env_rng(self, g: np.random.Generator | None) -> None:
        if g is not None:
            self.plant.env.unwrapped.np_random = g

    @property
    def table(self) -> np.ndarray:
        """The trials so far as rows [steps, total reward, terminal, x0...] (float64: exact)."""
        width = 3 + self.plant.state_dim
        if not self.trials:
            return np.zeros((0, width))
        return np.array([[t.steps, t.total_reward, float(t.terminal), *t.x0]
                         for t in self.trials], dtype=np.float64)

    @table.setter
    def table(self, rows: np.ndarray) -> None:
        self.trials = [TrialRecord(k, int(r[0]), float(r[1]), bool(r[2]),
                                   tuple(float(v) for v in r[3:]))
                       for k, r in enumerate(rows)]

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        # stop.reached remembers the trial at which the average was first reached: show it the
        # trials so far, in order, as the run did after each of them.
        rewards, steps = [t.total_reward for t in self.trials], [t.steps for t in self.trials]
        for n in range(1, len(rewards) + 1):
            self.cfg.stop.reached(rewards[:n], steps[:n])
        if self.schedule is not None and self.trials:  # its C for the trial that comes next
            self.policy.set_variance(self.schedule.at_trial(len(self.trials)))


def run_lockstep(
    cfg: RunConfig,
    *,
    keep_transitions: bool = False,
    on_trial: Callable[[TrialRecord, Algorithm], bool | None] | None = None,
    max_steps: int | None = None,
) -> RunResult:
    """A whole run: trials until the config's stop rule, ``max_steps`` steps, or ``on_trial``
    (called after each trial) returns True."""
    if (cfg.stop.trials is None and cfg.stop.average is None and cfg.stop.steps is None
            and max_steps is None):
        raise ValueError("an in-process run needs stop.trials, stop.steps, stop.average or "
                         "max_steps")
    run = Lockstep(cfg, keep_transitions=keep_transitions)
    while True:
        rec = run.trial(max_steps)
        if on_trial and on_trial(rec, run.algo):  # the caller's own stop
            break
        if (max_steps and run.steps >= max_steps) or run.stopped():
            break
    return run.result()
