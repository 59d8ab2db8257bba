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
from collections.abc import Callable

import numpy as np

from irl.core.config import RunConfig
from irl.core.plants import build_plant
from irl.core.plants.base import label_of
from irl.core.seeding import derive_seeds
from irl.messages import Action, PlantState, key, topic_of
from irl.services.bus import Bus, Inbox, Liveness
from irl.services.process import (
    STEPPING,
    GcPauses,
    StopFlag,
    raise_priority,
    setup_logging,
)


def run(cfg: RunConfig) -> None:
    log = setup_logging("plant")
    stop = StopFlag()
    if cfg.clock == "realtime":
        raise_priority(log, fifo=cfg.control_sched == "fifo", cpu=cfg.control_cpu)
    bus = Bus(cfg, "plant")
    actions = bus.subscribe("explorer/action")
    live = bus.watch_alive()
    bus.declare_alive()
    try:
        # The explorer declares its token only once it holds the learner's weights, so its
        # token means the learner is up too; the plant has no link to the learner to see its
        # own (bus.UNLINKED).
        if not bus.wait_alive(["recorder", "explorer"], timeout=60, stop=stop):
            if not stop():
                log.error("peers did not come up within 60 s")
                raise SystemExit(1)
            return
        loop = PlantLoop(cfg, bus, actions, live, log)
        pauses = GcPauses().freeze()
        loop.run(stop)
        log.info("%s", pauses)
    finally:
        bus.close()


POLL_S = 0.01  # the longest the plant waits for an action before looking at the explorer's token


class LockstepClock:
    """Each step waits for its action, however long; nothing is ever late."""

    realtime = False

    def action_limit(self, step: int) -> float:
        return float("inf")

    def wait_for(self, step: int) -> None:
        pass

    def regrid(self, step: int) -> int:
        return step


class RealtimeClock:
    """States at absolute deadlines t0 + k dt (no drift); the action answering state k is due
    ``guard`` seconds before deadline k+1."""

    realtime = True

    def __init__(self, dt: float, guard: float, spin: float = 0.0, prewarm: float = 0.0,
                 warm_up: Callable[[], None] | None = None) -> None:
        self.dt, self.guard, self.spin = dt, guard, min(spin, guard)
        self.prewarm, self.warm_up = prewarm, warm_up
        self.t0 = time.monotonic() + 0.05

    def deadline(self, step: int) -> float:
        return self.t0 + step * self.dt

    def action_limit(self, step: int) -> float:
        return self.deadline(step + 1) - self.guard

    def wait_for(self, step: int) -> None:
        """Sleep to ``spin`` before the deadline, then spin to it: a sleeping process wakes up
        late (a halted vCPU: up to ~1.5 ms here). The spin holds the GIL, so it stays within
        the guard: by then the action of the period is in, or missed. With ``prewarm``, that
        long before the deadline it first runs ``warm_up`` (``prewarm_ms``)."""
        deadline = self.deadline(step)
        if self.prewarm and self.warm_up is not None:
            self._sleep_to(deadline - self.prewarm)
            self.warm_up()
        self._sleep_to(deadline - self.spin)
        while time.monotonic() < deadline:
            pass

    @staticmethod
    def _sleep_to(t: float) -> None:
        while (left := t - time.monotonic()) > 0:
            time.sleep(min(left, 0.05))

    def regrid(self, step: int) -> int:
        """After parking: back on the grid, at the first deadline still ahead."""
        return max(step, int((time.monotonic() - self.t0) / self.dt))


class PlantLoop:
    """The plant between two periods: its state, the step and trial counters, the action held
    over a missed deadline, the trials' totals for the stop rule."""

    def __init__(self, cfg: RunConfig, bus: Bus, actions: Inbox, live: Liveness, log) -> None:
        self.cfg, self.bus, self.actions, self.live, self.log = cfg, bus, actions, live, log
        self.plant = build_plant(cfg)
        self.labelled = cfg.algorithm.labelled  # states carry [L, H] only for that family
        self.step, self.trial, self.misses = 0, 0, 0
        self.trial_step, self.total = 0, 0.0  # trial_step -1: no trial open
        self.rewards: list[float] = []  # per finished trial, for the stop rule
        self.lengths: list[int] = []
        self.held = self.plant.safe_action()  # what a missed action repeats: the last applied
        self.in_a_row = 0  # consecutive missed actions
        self.sent_at = 0.0  # monotonic time the current state went out
        self.x, _ = self.plant.reset(seed=derive_seeds(cfg.seed)["plant"])
        self._warm_action = Action(  # what warm_up validates: an answer of the plant's shape
            run_id=cfg.run_id, seq=0, plant_time=0.0, wall_time=0.0, step=0,
            u=self.plant.safe_action().tolist(), theta=[0.0], logphi=0.0,
            weights_version=0).model_dump_json().encode()

    def run(self, stop: StopFlag) -> None:
        t_wait = time.monotonic() + 5.0  # the token the start-up query saw, on the subscriber too
        while not self.live.is_alive("explorer") and time.monotonic() < t_wait and not stop():
            time.sleep(POLL_S)
        self.clock = (RealtimeClock(self.plant.dt, self.cfg.action_guard_ms / 1000.0,
                                    self.cfg.deadline_spin_ms / 1000.0,
                                    self.cfg.prewarm_ms / 1000.0, self.warm_up)
                      if self.cfg.clock == "realtime" else LockstepClock())
        self.log.info("%s (%s clock)", STEPPING, self.cfg.clock)
        self.bus.publish("plant/trial", 0.0, kind="start", trial=self.trial)
        self.clock.wait_for(0)
        self.publish_state(trial_step=0)
        while not stop():
            act, latency, gone = self.await_action(stop)
            if stop() or not self.period(act, latency, gone, stop):
                break
        if self.trial_step >= 0:  # interrupted with a trial open (maybe at its first state)
            self.bus.publish("plant/trial", self.step * self.plant.dt, kind="end",
                             trial=self.trial, steps=self.trial_step, total_reward=self.total,
                             reason="stopped", deadline_misses=self.misses)
        self.log.info("stopped after %d trials, %d steps, %d deadline misses", self.trial,
                      self.step, self.misses)

    def await_action(self, stop: StopFlag) -> tuple[Action | None, float | None, bool]:
        """The action that answers state ``step`` (None: none in time), its latency, and
        whether the explorer's liveliness token has gone."""
        limit = self.clock.action_limit(self.step)
        if self.cfg.warm_wait_ms and self.clock.realtime:  # the answer comes in ~1-2 ms
            self.actions.wait_warm(min(self.cfg.warm_wait_ms / 1000.0, limit - time.monotonic()))
        while not stop():
            msg = self.actions.get(Action, self.cfg.run_id,
                                   timeout=max(0.0, min(POLL_S, limit - time.monotonic())))
            if msg is not None and msg.step == self.step:
                u = np.asarray(msg.u, dtype=float)
                p = self.plant
                if u.shape == (p.action_dim,) and np.all(np.abs(u) <= p.action_limit):
                    return msg, time.monotonic() - self.sent_at, False
                # Out of shape or of any plausible range (the reward's |u - F| term would
                # carry it into the learner): rejected and counted; a valid answer may still
                # come before the deadline.
                self.actions.reject("action of wrong shape or out of range")
            if not self.live.is_alive("explorer"):
                return None, None, True
            if time.monotonic() >= limit:
                break
        return None, None, False

    def period(self, act: Action | None, latency: float | None, gone: bool,
               stop: StopFlag) -> bool:
        """Apply the action over one period and publish the state it leads to; at a trial's
        end, the next trial. False when the run is over."""
        p, cfg = self.plant, self.cfg
        missed = act is None
        u = self.held if missed else np.asarray(act.u, dtype=float)  # a miss holds the last
        self.misses += missed
        self.in_a_row = self.in_a_row + 1 if missed else 0
        fault = gone or (self.clock.realtime and self.in_a_row >= cfg.fault_misses)
        if fault:
            u = p.safe_action()
            self.log.warning("control fault at step %d (%s): safe action %s, trial %d ends",
                             self.step, "explorer's token gone" if gone
                             else f"{self.in_a_row} missed in a row", u.tolist(), self.trial)
        res = p.step(u)
        if why := res.info.get("rejected"):  # a gym plant's non-finite step ends its trial
            self.log.warning("step %d of trial %d rejected by the plant (%s): the trial ends "
                             "as a time-out at the last finite state", self.step, self.trial, why)
        self.held = np.asarray(res.info.get("applied", u), dtype=float)
        self.x = res.obs
        self.step += 1
        self.trial_step += 1
        self.total += res.reward
        self.clock.wait_for(self.step)
        self.publish_state(trial_step=self.trial_step, reward=res.reward,
                           terminal=res.terminated, truncated=res.truncated or fault,
                           force=res.info.get("force"),
                           label=label_of(res.info).tolist() if self.labelled else None,
                           answered_step=self.step - 1, action_missed=missed,
                           action_latency=latency, fault=fault)
        if not (res.terminated or res.truncated or fault):
            return True
        return self.end_trial("fault" if fault else "unacceptable" if res.terminated
                              else "timeout", stop)

    def end_trial(self, reason: str, stop: StopFlag) -> bool:
        """Close the trial; after a fault, park under the safe action until the explorer is
        back; then start the next trial. False when the run is over."""
        self.bus.publish("plant/trial", self.step * self.plant.dt, kind="end", trial=self.trial,
                         steps=self.trial_step, total_reward=self.total,
                         deadline_misses=self.misses, reason=reason)
        self.trial += 1
        self.rewards.append(self.total)
        self.lengths.append(self.trial_step)
        self.trial_step = -1  # no trial open
        if self.cfg.stop.reached(self.rewards, self.lengths):
            return False
        if reason == "fault":  # parked: no states published, the simulation waits
            self.in_a_row = 0
            while not stop() and not self.live.is_alive("explorer"):
                time.sleep(POLL_S)
            if stop():
                return False
            self.log.info("explorer alive: trial %d starts", self.trial)
            self.step = self.clock.regrid(self.step)
        self.x, _ = self.plant.reset()
        self.step += 1  # the reset takes a control period of its own
        self.trial_step, self.total, self.in_a_row = 0, 0.0, 0  # misses in a row: per trial
        self.held = self.plant.safe_action()
        self.bus.publish("plant/trial", self.step * self.plant.dt, kind="start", trial=self.trial)
        self.clock.wait_for(self.step)
        self.publish_state(trial_step=0)
        return True

    def warm_up(self) -> None:
        """``prewarm_ms``: the Python of the coming exchange (the state's model and JSON, an
        action's topic check and validation) on dummies, nothing sent."""
        PlantState(run_id=self.cfg.run_id, seq=0, plant_time=0.0, wall_time=time.time(),
                   step=self.step, trial=self.trial, trial_step=max(self.trial_step, 0),
                   x=self.x.tolist(), deadline_misses=self.misses).model_dump_json()
        topic_of(key(self.cfg.run_id, "explorer/action"))
        self.actions.decode(self._warm_action, Action, self.cfg.run_id)

    def publish_state(self, **fields) -> None:
        self.sent_at = time.monotonic()
        self.bus.publish("plant/state", self.step * self.plant.dt, step=self.step,
                         trial=self.trial, x=self.x.tolist(), deadline_misses=self.misses,
                         **fields)
