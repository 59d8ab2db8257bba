"""Exploration-loop process (Table 5.1, steps 1-3): answers each state with
u ~ phi(. ; theta(x; w)) under the newest weights it holds, and hands the learner each five.

In ``lockstep`` it first waits until the learner has processed every transition sent so far
(weights version >= transitions sent), so the learner's whole intensity for step t lands before
the action for step t+1 is drawn.

Faults: the explorer declares its liveliness token only once it holds weights (it asks the
learner for the newest ones, so a restarted explorer is ready at once): the plant takes the
token as "ready to answer". If the learner dies, the explorer goes on controlling with the last
good weights (in realtime it never waits for the learner) and keeps publishing its transitions,
which the recorder records. When the learner's token has gone, the next weights to arrive come
from a new learner and are adopted whatever their version (a fresh learner starts again at 0; a
rebuilt one at what it rebuilt); in lockstep the count of transitions it is owed restarts there.
"""

from __future__ import annotations

import os
import time

import numpy as np

from irl.core.config import RunConfig
from irl.core.exploration import VarianceSchedule
from irl.core.plants import build_plant
from irl.core.policy import Decision, make_policy
from irl.core.seeding import explorer_seed
from irl.core.transitions import TransitionBuilder
from irl.messages import Action, PlantState, PolicyWeights, key, topic_of
from irl.services.bus import Bus, Inbox, Liveness
from irl.services.process import (
    RESTARTS_ENV,
    GcPauses,
    StopFlag,
    raise_priority,
    setup_logging,
)

# The transitions kept for a learner to ask again (``Bus.serve_recent``): 2 000 s of the
# thesis's 0.1 s period, 20 s at 1 kHz; about 12 MB of JSON at the cart-pole's size.
RESEND_KEEP = 20_000


def run(cfg: RunConfig) -> None:
    log = setup_logging("explorer")
    stop = StopFlag()
    if cfg.clock == "realtime":
        raise_priority(log, fifo=cfg.control_sched == "fifo", cpu=cfg.control_cpu)
    import torch

    torch.set_num_threads(1)  # as the learner and core.runner: identical arithmetic
    bus = Bus(cfg, "explorer")
    states = bus.subscribe("plant/state")
    weights = bus.subscribe("learner/weights")
    # A learner that missed transitions (a cut link, an expired lease) asks for them again.
    bus.serve_recent("explorer/transition", RESEND_KEEP)
    live = bus.watch_alive()
    try:
        if bus.wait_alive(["recorder", "learner"], timeout=60, stop=stop):
            explorer = Explorer(cfg, bus, states, weights, live, log)
            pauses = GcPauses().freeze()
            explorer.run(stop)
            log.info("%s", pauses)
    finally:
        bus.close()


class Explorer:
    """The exploration loop between two states: the policy and the weights version it holds,
    the transitions sent, the decision that answered the last state. ``run`` answers each
    state with the lockstep or the realtime handler."""

    def __init__(self, cfg: RunConfig, bus: Bus, states: Inbox, weights: Inbox,
                 live: Liveness, log) -> None:
        self.cfg, self.bus, self.states, self.weights, self.live, self.log = \
            cfg, bus, states, weights, live, log
        self.plant = build_plant(cfg)
        self.policy = make_policy(cfg, self.plant)
        self.build = TransitionBuilder(cfg, self.plant)
        d = cfg.distribution  # an annealed C follows the trials' rewards (core/exploration.py)
        self.schedule = None if d.anneal is None else VarianceSchedule(d.variance, d.anneal)
        # A restarted explorer (the supervisor says which restart) draws a fresh stream.
        self.restarts = int(os.environ.get(RESTARTS_ENV, "0"))
        self.rng = np.random.default_rng(explorer_seed(cfg.seed, self.restarts))
        if self.restarts:
            log.info("restart %d: a fresh random stream (seed %d, restart %d)", self.restarts,
                     cfg.seed, self.restarts)
        self.version = -1  # of the weights acted with
        self.sent = 0  # transitions published
        self.new_learner = False  # the learner's token went: adopt the next weights, any version
        self.prev: tuple[PlantState, Decision, int] | None = None  # the last state answered
        self.due: float | None = None  # realtime: when the next state should come (monotonic)
        self.warm = cfg.warm_wait_ms / 1000.0 if cfg.clock == "realtime" else 0.0
        self.prewarm = cfg.prewarm_ms / 1000.0 if cfg.clock == "realtime" else 0.0
        self.warmed_for: float | None = None  # the due time warm_up last ran for
        self.last: PlantState | None = None  # the last state that came (warm_up's dummy)
        self.warm_rng = np.random.default_rng(0)  # warm_up's draws: not the run's stream

    def run(self, stop: StopFlag) -> None:
        self.take_weights(stop, wait=True)  # the learner's initial (after our restart: newest)
        self.bus.declare_alive()  # ready to answer: the plant starts a trial when it sees this
        answer = self.lockstep if self.cfg.clock == "lockstep" else self.realtime
        while not stop() or not self.states.q.empty():  # on stop, the states still queued
            if stop.overdue(2.0):  # a drain that outlives the stop says why (the hang once
                # seen in CI was a wait that never returned: StopFlag's docstring)
                self.log.warning("still answering 2 s after the stop: %d states queued",
                                 self.states.q.qsize())
            self.watch_learner(stop)
            s = self.next_state(stop)
            if s is None:
                continue
            if len(s.x) != self.plant.state_dim or (s.trial_step > 0 and s.reward is None):
                self.states.reject("state of wrong shape or without its reward")
                continue
            answer(s, stop)
        self.log.info("stopped; rejected inputs: %s",
                      dict(self.states.rejected + self.weights.rejected) or "none")

    def next_state(self, stop: StopFlag) -> PlantState | None:
        """The next state, or None after 0.2 s without one. Realtime with ``warm_wait_ms``
        or ``prewarm_ms``: asleep until that long before the state is due (a period after the
        last one came), then, once per state, ``warm_up`` and polling for it
        (``Inbox.wait_warm``), so that its arrival finds us awake and our code warm. The
        prewarm also adopts the weights that came meanwhile (about a version a step with the
        learner busy): their validation is then off the state -> action path, and the answer
        holds the same newest weights it would have taken itself."""
        lead = max(self.warm, self.prewarm)
        if lead and self.due is not None and self.warmed_for != self.due:
            early = self.due - lead - time.monotonic()
            if early > 0:
                s = self.states.get(PlantState, self.cfg.run_id, timeout=min(early, 0.2))
                if s is not None or early > 0.2:
                    return self._arrived(s)
            self.warmed_for = self.due
            if self.prewarm:
                self.take_weights(stop, wait=False)
                self.warm_up()
            if self.warm:
                self.states.wait_warm(2 * self.warm)
        return self._arrived(self.states.get(PlantState, self.cfg.run_id, timeout=0.2))

    def _arrived(self, s: PlantState | None) -> PlantState | None:
        """``s``; with the warm wait or the prewarm, when the one after it is due: a period
        after it came (the plant's period as configured here: an external plant keeps to it)."""
        if s is not None and (self.warm or self.prewarm):
            self.due = time.monotonic() + self.plant.dt
            self.last = s
        return s

    def warm_up(self) -> None:
        """``prewarm_ms``: the Python of one answer (the state's validation, the policy's
        draw, the action's model and JSON) on the last state, nothing sent, the draw from a
        stream of its own, so that the run's actions are those it would draw without."""
        s = self.last
        if s is None:
            return
        self.states.decode(s.model_dump_json().encode(), PlantState, self.cfg.run_id)
        topic_of(key(self.cfg.run_id, "plant/state"))
        dec = self.policy.act(np.asarray(s.x), self.warm_rng)
        Action(run_id=self.cfg.run_id, seq=0, plant_time=s.plant_time, wall_time=time.time(),
               step=s.step, u=dec.u.tolist(), theta=dec.theta.tolist(), logphi=dec.logphi,
               weights_version=max(self.version, 0)).model_dump_json()

    # -- the two clocks ---------------------------------------------------------------------
    def lockstep(self, s: PlantState, stop: StopFlag) -> None:
        """The five goes first (the learner works on it while we wait for its weights)."""
        prev, self.prev = self.prev, None
        five = self.transition_into(s, prev)
        if five is not None:
            self.send(five, s.plant_time)
        if not (s.terminal or s.truncated):
            self.take_weights(stop, wait=True)
            self.act(s)

    def realtime(self, s: PlantState, stop: StopFlag) -> None:
        """The action goes first; the five is built and sent after it (it is not on the
        state -> action path)."""
        prev, self.prev = self.prev, None
        if not (s.terminal or s.truncated):
            self.take_weights(stop, wait=False)
            self.act(s)
        five = self.transition_into(s, prev)
        if five is not None:
            self.send(five, s.plant_time)

    # -- the steps both clocks share --------------------------------------------------------
    def transition_into(self, s: PlantState,
                        prev: tuple[PlantState, Decision, int] | None) -> dict | None:
        """The fields of the transition that ends in state ``s``, if ``prev``, the last state
        answered, was its predecessor in the trial and its action was applied in time."""
        if prev is None:
            return None
        ps, dec, ver = prev
        if s.trial != ps.trial or s.trial_step != ps.trial_step + 1 or s.action_missed:
            return None
        try:  # the learner's reward adds any theta-dependent term (the lift's r4, 7.3.2)
            five = self.build.five(self.policy, ps.x, dec, s.reward, s.x, s.terminal,
                                   ps.trial, s.label)
        except (TypeError, ValueError):  # the labelled family (6.4) needs [L, H]
            self.states.reject("state without a valid label")
            return None
        return dict(step=ps.step, truncated=s.truncated, weights_version=ver, **five.fields())

    def send(self, five: dict, plant_time: float) -> None:
        self.bus.publish("explorer/transition", plant_time, **five)
        self.sent += 1
        if self.schedule is not None:  # the learner's schedule takes the same transitions
            self.schedule.add(five["trial"], five["r"])

    def act(self, s: PlantState) -> None:
        """Table 5.1 step 1: u ~ phi(. ; theta(x; w)) with the newest weights held."""
        if self.schedule is not None:
            self.policy.set_variance(self.schedule.at_trial(s.trial))
        dec = self.policy.act(np.asarray(s.x), self.rng)
        self.bus.publish("explorer/action", s.plant_time, step=s.step, u=dec.u.tolist(),
                         theta=dec.theta.tolist(), logphi=dec.logphi,
                         weights_version=self.version)
        self.prev = (s, dec, self.version)

    # -- weights ----------------------------------------------------------------------------
    def adopt(self, msg: PolicyWeights) -> None:
        if msg.version <= self.version and not self.new_learner:
            return
        try:
            self.policy.actor.set_flat(msg.weights)
        except ValueError as e:
            self.weights.reject(f"weights: {e}")
            return
        if self.new_learner:
            self.log.info("weights of the new learner: version %d (was %d)", msg.version,
                          self.version)
            if self.cfg.clock == "lockstep":
                self.sent = msg.version  # what the new learner has is what it is owed
            self.new_learner = False
        self.version = msg.version

    def take_weights(self, stop: StopFlag, wait: bool) -> None:
        """Adopt the newest valid weights; with ``wait``, until version >= transitions sent."""
        asked = 0.0  # when we last asked the learner's queryable
        while not stop():
            behind = wait and self.version < self.sent
            msg = self.weights.get(PolicyWeights, self.cfg.run_id, timeout=0.2 if behind else 0)
            if msg is not None:
                self.adopt(msg)
                # A stream of rejected weights must not keep us from asking the learner.
                if not behind or time.monotonic() - asked < 0.5:
                    continue
            elif not behind:
                return
            self.watch_learner(stop)
            if self.version < 0:  # (re)started after the learner published: ask it
                asked = time.monotonic()
                raw = self.bus.get_latest("learner/weights", 0.5)
                if raw and (latest := self.weights.decode(raw, PolicyWeights, self.cfg.run_id)):
                    self.adopt(latest)

    def watch_learner(self, stop: StopFlag) -> None:
        for name, up in self.live.poll():
            if name != "learner":
                continue
            if up:
                self.log.info("learner alive")
            elif not self.new_learner:
                self.take_weights(stop, False)  # the last weights of the one that went, if queued
                self.new_learner = True
                self.log.warning("learner gone: controlling with weights version %d",
                                 self.version)
