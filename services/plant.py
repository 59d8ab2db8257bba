"""Plant-simulator process: publishes the state every control period and applies the action
that answers it over the next period.

Clock modes:
- ``lockstep``: each step waits for its action; as fast as possible, deterministic.
- ``realtime``: states go out at absolute deadlines t0 + k dt (no drift). The action answering
  state k must arrive ``action_guard_ms`` before deadline k+1. A late or missing action is a
  deadline miss: the plant holds the previous period's applied action (at a trial's start its
  safe action; cart-pole: the force, zero at the start), marks
  the next state ``action_missed`` (its transition is not learned from) and counts it.

Control faults. A single deadline miss is not a fault: the previous action is held, as above.
The explorer is *faulty* when its liveliness token is gone (it died: seen within a few ms, and
the plant stops waiting for the action at once) or, in realtime, when ``fault_misses`` (3)
actions in a row missed their deadlines (alive but not answering). Then the plant applies its
documented safe action ``Plant.safe_action()`` (cart-pole: zero force) over the period in which
the fault is found, so it falls back within one control period of the explorer's death;
publishes that period's state with ``fault`` (and ``truncated``, so nothing answers or learns
from it) set, ends the trial with reason ``"fault"``, and parks (the
simulation is parked, no states published) until the explorer's token is there again; the
explorer declares it only once it holds weights. Then a new trial starts at the next deadline
of the same grid (step ids skip the parked periods).
"""

from __future__ import annotations

import time

import numpy as np

from irl.core.config import RunConfig
from irl.core.plants.base import label_of
from irl.core.runner import build_plant
from irl.core.seeding import derive_seeds
from irl.messages import Action
from irl.services.bus import Bus, Liveness
from irl.services.runtime import StopFlag, raise_priority, setup_logging


def run(cfg: RunConfig) -> None:
    log = setup_logging("plant")
    stop = StopFlag()
    if cfg.clock == "realtime":
        raise_priority(log)
    bus = Bus(cfg, "plant")
    actions = bus.subscribe("explorer/action")
    live = bus.watch_alive()
    bus.declare_alive()
    try:
        if not bus.wait_alive(["recorder", "explorer", "learner"], timeout=60, stop=stop):
            if not stop():
                log.error("peers did not come up within 60 s")
                raise SystemExit(1)
            return
        _loop(cfg, bus, actions, live, stop, log)
    finally:
        bus.close()


POLL_S = 0.01  # the longest the plant waits for an action before looking at the explorer's token


def _loop(cfg: RunConfig, bus: Bus, actions, live: Liveness, stop: StopFlag, log) -> None:
    plant = build_plant(cfg)
    labelled = cfg.algorithm.labelled  # states carry [L, H] only for the labelled family
    realtime = cfg.clock == "realtime"
    dt = plant.dt
    guard = cfg.action_guard_ms / 1000.0
    step, trial, misses = 0, 0, 0
    rewards: list[float] = []
    lengths: list[int] = []
    x, _ = plant.reset(seed=derive_seeds(cfg.seed)["plant"])
    t_wait = time.monotonic() + 5.0  # the token the start-up query saw, on the subscriber too
    while not live.is_alive("explorer") and time.monotonic() < t_wait and not stop():
        time.sleep(POLL_S)
    t0 = time.monotonic() + 0.05

    def deadline(k: int) -> float:
        return t0 + k * dt

    def sleep_until(t: float) -> None:
        while (left := t - time.monotonic()) > 0:
            time.sleep(min(left, 0.05))

    sent_at = 0.0  # monotonic time the current state went out

    def publish_state(**kw) -> None:
        nonlocal sent_at
        sent_at = time.monotonic()
        bus.publish("plant/state", step * dt, step=step, trial=trial, x=x.tolist(),
                    deadline_misses=misses, **kw)

    log.info("all peers alive: stepping (%s clock)", cfg.clock)
    bus.publish("plant/trial", 0.0, kind="start", trial=trial)
    if realtime:
        sleep_until(deadline(0))
    publish_state(trial_step=0)
    trial_step, total = 0, 0.0
    held = plant.safe_action()  # what a missed action repeats: the last applied one
    in_a_row = 0  # consecutive missed actions
    while not stop():
        # -- the action that answers state `step` -------------------------------------------
        act: Action | None = None
        gone = False  # the explorer's liveliness token has gone
        limit = deadline(step + 1) - guard if realtime else float("inf")
        while act is None and not stop():
            msg = actions.get(Action, cfg.run_id,
                              timeout=max(0.0, min(POLL_S, limit - time.monotonic())))
            if msg is not None and msg.step == step:
                u = np.asarray(msg.u, dtype=float)
                if u.shape == (plant.action_dim,) and np.all(np.abs(u) <= plant.action_limit):
                    act = msg
                    latency = time.monotonic() - sent_at
                    break
                # Out of shape or of any plausible range (the reward's |u - F| term would
                # carry it into the learner): rejected and counted; a valid answer may still
                # come before the deadline.
                actions.reject("action of wrong shape or out of range")
            if not live.is_alive("explorer"):
                gone = True
                break
            if time.monotonic() >= limit:
                break
        if stop():
            break
        missed = act is None
        if missed:
            latency = None
            u = held  # hold the previous period's action (as applied)
        else:
            u = np.asarray(act.u, dtype=float)
        misses += missed
        in_a_row = in_a_row + 1 if missed else 0
        fault = gone or (realtime and in_a_row >= cfg.fault_misses)
        if fault:
            u = plant.safe_action()
            log.warning("control fault at step %d (%s): safe action %s, trial %d ends",
                        step, "explorer's token gone" if gone else f"{in_a_row} missed in a row",
                        u.tolist(), trial)
        res = plant.step(u)
        held = np.asarray(res.info.get("applied", u), dtype=float)
        label = label_of(res.info).tolist() if labelled else None
        x = res.obs
        step += 1
        trial_step += 1
        total += res.reward
        if realtime:
            sleep_until(deadline(step))
        publish_state(trial_step=trial_step, reward=res.reward, terminal=res.terminated,
                      truncated=res.truncated or fault, force=res.info.get("force"),
                      label=label, answered_step=step - 1,
                      action_missed=missed, action_latency=latency, fault=fault)
        if not (res.terminated or res.truncated or fault):
            continue
        reason = "fault" if fault else "unacceptable" if res.terminated else "timeout"
        bus.publish("plant/trial", step * dt, kind="end", trial=trial, steps=trial_step,
                    total_reward=total, deadline_misses=misses, reason=reason)
        trial += 1
        rewards.append(total)
        lengths.append(trial_step)
        if cfg.stop.reached(rewards, lengths):
            trial_step = -1  # no trial open
            break
        if fault:  # parked under the safe action until the explorer is back
            in_a_row = 0
            while not stop() and not live.is_alive("explorer"):
                time.sleep(POLL_S)
            if stop():
                trial_step = -1
                break
            log.info("explorer alive: trial %d starts", trial)
            if realtime:  # back on the grid: the first deadline still ahead
                step = max(step, int((time.monotonic() - t0) / dt))
        x, _ = plant.reset()
        step += 1  # the reset takes a control period of its own
        trial_step, total, in_a_row = 0, 0.0, 0  # misses in a row count within a trial
        held = plant.safe_action()
        bus.publish("plant/trial", step * dt, kind="start", trial=trial)
        if realtime:
            sleep_until(deadline(step))
        publish_state(trial_step=0)
    if trial_step >= 0:  # interrupted with a trial open (maybe at its first state): close it
        bus.publish("plant/trial", step * dt, kind="end", trial=trial, steps=trial_step,
                    total_reward=total, reason="stopped", deadline_misses=misses)
    log.info("stopped after %d trials, %d steps, %d deadline misses", trial, step, misses)
