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

import time

import numpy as np

from irl.core.algorithms import ALGORITHMS
from irl.core.algorithms.labelled import make_label_phi
from irl.core.config import RunConfig
from irl.core.policy import Decision, make_policy
from irl.core.runner import build_plant
from irl.core.seeding import derive_seeds
from irl.messages import PlantState, PolicyWeights
from irl.services.bus import Bus
from irl.services.runtime import StopFlag, raise_priority, setup_logging


def run(cfg: RunConfig) -> None:
    log = setup_logging("explorer")
    stop = StopFlag()
    if cfg.clock == "realtime":
        raise_priority(log)
    import torch

    torch.set_num_threads(1)  # as the learner and core.runner: identical arithmetic
    bus = Bus(cfg, "explorer")
    states = bus.subscribe("plant/state")
    weights = bus.subscribe("learner/weights")
    live = bus.watch_alive()
    try:
        if bus.wait_alive(["recorder", "learner"], timeout=60, stop=stop):
            _loop(cfg, bus, states, weights, live, stop, log)
    finally:
        bus.close()


def _loop(cfg: RunConfig, bus: Bus, states, weights, live, stop: StopFlag, log) -> None:
    plant = build_plant(cfg)
    policy = make_policy(cfg, plant)
    label_phi = make_label_phi(cfg, plant) if ALGORITHMS[cfg.algorithm.name].labelled else None
    rng = np.random.default_rng(derive_seeds(cfg.seed)["explorer"])
    lockstep = cfg.clock == "lockstep"
    version = -1
    sent = 0
    new_learner = False  # the learner's token went: adopt the next weights, whatever version

    def adopt(msg: PolicyWeights) -> None:
        nonlocal version, sent, new_learner
        if msg.version <= version and not new_learner:
            return
        try:
            policy.actor.set_flat(msg.weights)
        except ValueError as e:
            weights.reject(f"weights: {e}")
            return
        if new_learner:
            log.info("weights of the new learner: version %d (was %d)", msg.version, version)
            if lockstep:
                sent = msg.version  # what the new learner has is what it is owed
            new_learner = False
        version = msg.version

    def take_weights(wait: bool) -> None:
        """Adopt the newest valid weights; with ``wait``, until version >= transitions sent."""
        asked = 0.0  # when we last asked the learner's queryable
        while not stop():
            behind = wait and version < sent
            msg = weights.get(PolicyWeights, cfg.run_id, timeout=0.2 if behind else 0)
            if msg is not None:
                adopt(msg)
                # A stream of rejected weights must not keep us from asking the learner.
                if not behind or time.monotonic() - asked < 0.5:
                    continue
            elif not behind:
                return
            watch_learner()
            if version < 0:  # (re)started after the learner published: ask it
                asked = time.monotonic()
                raw = bus.get_latest("learner/weights", 0.5)
                if raw and (latest := weights.decode(raw, PolicyWeights, cfg.run_id)):
                    adopt(latest)

    def watch_learner() -> None:
        nonlocal new_learner
        for name, up in live.poll():
            if name != "learner":
                continue
            if up:
                log.info("learner alive")
            elif not new_learner:
                take_weights(False)  # the last weights of the one that went, if still queued
                new_learner = True
                log.warning("learner gone: controlling with weights version %d", version)

    take_weights(True)  # the learner's initial (or, after a restart of ours, newest) weights
    bus.declare_alive()  # ready to answer: the plant starts a trial when it sees this token
    prev: tuple[PlantState, Decision, int] | None = None
    while not stop() or not states.q.empty():  # on stop, hand over the states still queued
        watch_learner()
        s = states.get(PlantState, cfg.run_id, timeout=0.2)
        if s is None:
            continue
        if len(s.x) != plant.state_dim or (s.trial_step > 0 and s.reward is None):
            states.reject("state of wrong shape or without its reward")
            continue
        tr = None
        if prev is not None:
            ps, dec, ver = prev
            if s.trial == ps.trial and s.trial_step == ps.trial_step + 1 and not s.action_missed:
                # The learner's reward adds any theta-dependent term (the lift's r4, 7.3.2)
                # at the weights that drew u_t, as core/runner.py does.
                r = policy.learning_reward(s.reward, np.asarray(s.x))
                tr = dict(step=ps.step, trial=ps.trial, x=ps.x, u=dec.u.tolist(), r=r,
                          x_next=s.x, logphi=dec.logphi, terminal=s.terminal,
                          truncated=s.truncated, weights_version=ver)
                if label_phi is not None:  # the labelled family (6.4): [L, H] and phi^L
                    try:
                        lh, lp = label_phi.stored(s.label, dec.theta)
                        tr.update(label=lh.tolist(), label_logphi=lp)
                    except (TypeError, ValueError):
                        states.reject("state without a valid label")
                        tr = None
        prev = None
        # Lockstep: the five goes first (the learner works on it while we wait for it).
        # Realtime: the action goes first, the five after it, unless no action is due.
        if tr is not None and (lockstep or s.terminal or s.truncated):
            bus.publish("explorer/transition", s.plant_time, **tr)
            sent += 1
            tr = None
        if s.terminal or s.truncated:
            continue
        take_weights(lockstep)
        dec = policy.act(np.asarray(s.x), rng)
        bus.publish("explorer/action", s.plant_time, step=s.step, u=dec.u.tolist(),
                    theta=dec.theta.tolist(), logphi=dec.logphi, weights_version=version)
        prev = (s, dec, version)
        if tr is not None:
            bus.publish("explorer/transition", s.plant_time, **tr)
            sent += 1
    log.info("stopped; rejected inputs: %s", dict(states.rejected + weights.rejected) or "none")
