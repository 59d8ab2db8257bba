"""Exploration-loop process (Table 5.1, steps 1-3): answers each state with
u ~ phi(. ; theta(x; w)) under the newest weights it holds, and hands the learner each five.

In ``lockstep`` it first waits until the learner has processed every transition sent so far
(weights version >= transitions sent), so the learner's whole intensity for step t lands before
the action for step t+1 is drawn.
"""

from __future__ import annotations

import numpy as np

from core.config import RunConfig
from core.policy import Decision, make_policy
from core.runner import build_plant
from core.seeding import derive_seeds
from messages import PlantState, PolicyWeights
from services.bus import Bus
from services.runtime import StopFlag, raise_priority, setup_logging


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
    bus.declare_alive()
    try:
        if bus.wait_alive(["recorder", "learner"], timeout=60, stop=stop):
            _loop(cfg, bus, states, weights, stop, log)
    finally:
        bus.close()


def _loop(cfg: RunConfig, bus: Bus, states, weights, stop: StopFlag, log) -> None:
    plant = build_plant(cfg)
    policy = make_policy(cfg, plant)
    rng = np.random.default_rng(derive_seeds(cfg.seed)["explorer"])
    lockstep = cfg.clock == "lockstep"
    version = -1

    def take_weights(block_until: int | None) -> None:
        """Adopt the newest valid weights; in lockstep wait for version >= block_until."""
        nonlocal version
        while not stop():
            timeout = 0.2 if block_until is not None and version < block_until else 0
            msg = weights.get(PolicyWeights, cfg.run_id, timeout=timeout)
            if msg is None:
                if block_until is None or version >= block_until:
                    return
                continue
            if msg.version <= version:
                continue
            try:
                policy.actor.set_flat(msg.weights)
            except ValueError as e:
                weights.reject(f"weights: {e}")
                continue
            version = msg.version

    take_weights(0)  # the learner's initial weights
    sent = 0
    prev: tuple[PlantState, Decision, int] | None = None
    while not stop() or not states.q.empty():  # on stop, hand over the states still queued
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
                tr = dict(step=ps.step, trial=ps.trial, x=ps.x, u=dec.u.tolist(), r=s.reward,
                          x_next=s.x, logphi=dec.logphi, terminal=s.terminal,
                          truncated=s.truncated, weights_version=ver)
        prev = None
        # Lockstep: the five goes first (the learner works on it while we wait for it).
        # Realtime: the action goes first, the five after it, unless no action is due.
        if tr is not None and (lockstep or s.terminal or s.truncated):
            bus.publish("explorer/transition", s.plant_time, **tr)
            sent += 1
            tr = None
        if s.terminal or s.truncated:
            continue
        take_weights(sent if lockstep else None)
        dec = policy.act(np.asarray(s.x), rng)
        bus.publish("explorer/action", s.plant_time, step=s.step, u=dec.u.tolist(),
                    theta=dec.theta.tolist(), logphi=dec.logphi, weights_version=version)
        prev = (s, dec, version)
        if tr is not None:
            bus.publish("explorer/transition", s.plant_time, **tr)
            sent += 1
    log.info("stopped; rejected inputs: %s", dict(states.rejected + weights.rejected) or "none")
