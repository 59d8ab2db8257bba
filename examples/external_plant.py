#!/usr/bin/env python3
"""An external plant: a damped pendulum of its own, in a program that imports nothing of the
controller service (only ``zenoh`` and the standard library), controlled by it over the bus
exactly as docs/plant-protocol.md describes. Read it beside that document: each function says
which part of the protocol it implements.

The pendulum is not gymnasium's, but it has the shape of ``gym:Pendulum-v1``, the plant the
run is configured with so that the explorer and the learner know the dimensions and the
normalisation: a state x = (cos th, sin th, w) with th = 0 upright and |w| <= 8 rad/s, and one
action u in [-1, 1], the torque as a fraction of its maximum (2 N m). Its own dynamics (a
viscously damped pendulum, integrated with RK4), its own reward (the bob's height, less a speed
and an effort penalty), its own trial length, and a terminal event (|w| > 8 rad/s, a speed
limit).

    irl launch --profile gym-pendulum-irawc --external-plant --trials 5 --run-id demo &
    python examples/external_plant.py --run-id demo --trials 5

In realtime (the period must be the run's ``plant.params.dt``; the guard and the fault count
the run's ``action_guard_ms`` and ``fault_misses``, by default the same as here):

    irl launch --profile gym-pendulum-irawc --external-plant --clock realtime --trials 5 \\
        --set plant.params.dt=0.1 --run-id demo-rt &
    python examples/external_plant.py --run-id demo-rt --clock realtime --dt 0.1 --trials 5

Exit codes: 0 when the run is over (its own ``--trials``, Ctrl-C, or the controller gone for
good), 1 when the service's processes did not come up within ``--peer-timeout``.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import queue
import random
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

# -- the protocol's constants (docs/plant-protocol.md) ------------------------------------------
SCHEMA_VERSION = 1
# The processes of a run in the embedded mesh's port order: process i listens on base_port + i.
PROCESSES = ("recorder", "learner", "explorer", "plant", "launcher")
ENC_STATE = f"application/json;irl.PlantState/{SCHEMA_VERSION}"
ENC_TRIAL = f"application/json;irl.TrialEvent/{SCHEMA_VERSION}"
ENC_ACTION = f"application/json;irl.Action/{SCHEMA_VERSION}"
MAX_PAYLOAD = 1 << 20  # bytes: larger samples are rejected unread, as the services do
POLL_S = 0.01  # the longest we wait for an action before looking at the explorer's token
SETTLE_S = 0.05  # after the peers' tokens: let their subscriptions reach us before publishing

# -- the plant -----------------------------------------------------------------------------------
STATE_DIM, ACTION_DIM = 3, 1
ACTION_LIMIT = 100.0  # |u| beyond this is a malformed action (rejected), not a control
MAX_TORQUE = 2.0  # N m at u = 1
OMEGA_MAX = 8.0  # rad/s: the speed limit; beyond it the state is unacceptable (terminal)

log = logging.getLogger("plant")
Stop = Callable[[], bool]  # True once SIGINT or SIGTERM has come


@dataclass
class StepResult:
    x: list[float]
    reward: float
    terminal: bool
    applied: float  # the action as it acted (clipped): what a missed action holds


class DampedPendulum:
    """th'' = (g / l) sin th - (b / (m l^2)) th' + tau / (m l^2), th = 0 upright."""

    def __init__(self, rng: random.Random, mass: float = 1.0, length: float = 1.0,
                 damping: float = 0.05, gravity: float = 9.81) -> None:
        self.rng, self.m, self.l, self.b, self.g = rng, mass, length, damping, gravity
        self.th, self.w = 0.0, 0.0

    def reset(self) -> list[float]:
        self.th, self.w = self.rng.uniform(-math.pi, math.pi), self.rng.uniform(-1.0, 1.0)
        return self.obs()

    def obs(self) -> list[float]:
        return [math.cos(self.th), math.sin(self.th), self.w]

    def _deriv(self, th: float, w: float, tau: float) -> tuple[float, float]:
        inertia = self.m * self.l**2
        return w, (self.g / self.l) * math.sin(th) - self.b * w / inertia + tau / inertia

    def step(self, u: float, dt: float) -> StepResult:
        """Apply normalised action ``u`` for ``dt`` seconds (RK4, steps of at most 10 ms)."""
        u = max(-1.0, min(1.0, u))  # a normalised action saturates at the actuator's range
        tau = MAX_TORQUE * u
        n = max(1, math.ceil(dt / 0.01))
        h = dt / n
        th, w = self.th, self.w
        for _ in range(n):
            k1 = self._deriv(th, w, tau)
            k2 = self._deriv(th + h / 2 * k1[0], w + h / 2 * k1[1], tau)
            k3 = self._deriv(th + h / 2 * k2[0], w + h / 2 * k2[1], tau)
            k4 = self._deriv(th + h * k3[0], w + h * k3[1], tau)
            th += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            w += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        self.th, self.w = math.remainder(th, 2 * math.pi), w  # th in [-pi, pi]
        # The bob's height in [-1, 1], less a speed and an effort penalty.
        reward = math.cos(self.th) - 0.01 * w * w - 0.001 * tau * tau
        return StepResult(self.obs(), reward, abs(w) > OMEGA_MAX, u)

    @staticmethod
    def safe_action() -> float:
        """The action applied when control fails (and at a trial's start, as the held one):
        no torque."""
        return 0.0


# -- the bus -------------------------------------------------------------------------------------
def zenoh_config(a: argparse.Namespace) -> zenoh.Config:
    """A Zenoh config file, or the service's embedded default for the plant: peer mode, a
    loopback listener on base_port + 3, connected to the others but the learner (a plant has
    nothing to do with it), no scouting, no gossip."""
    if a.zenoh_config:
        conf = zenoh.Config.from_file(a.zenoh_config)
    else:
        ends = {p: f"tcp/{a.host}:{a.base_port + i}" for i, p in enumerate(PROCESSES)}
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("listen/endpoints", json.dumps([ends["plant"]]))
        conf.insert_json5("connect/endpoints", json.dumps(
            [e for p, e in ends.items() if p not in ("plant", "learner")]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        # The peers come and go in any order: retry the unreachable ones quickly.
        conf.insert_json5("connect/retry", '{"period_init_ms": 100, "period_max_ms": 1000}')
    if a.listen:
        conf.insert_json5("listen/endpoints", json.dumps(a.listen))
    if a.connect:
        conf.insert_json5("connect/endpoints", json.dumps(a.connect))
    return conf


class Bus:
    """The plant's side of the protocol: a publisher per topic with its own sequence numbers,
    the explorer's actions and the run's liveliness tokens queued by callbacks that never
    block (checked in the loop's thread), and the plant's own token."""

    def __init__(self, run_id: str, conf: zenoh.Config) -> None:
        self.run_id = run_id
        self.prefix = f"irl/{run_id}"
        self.session = zenoh.open(conf)
        block = zenoh.CongestionControl.BLOCK
        self.pubs = {  # states at real-time priority without batching, as the services do
            "plant/state": self.session.declare_publisher(
                f"{self.prefix}/plant/state", encoding=zenoh.Encoding(ENC_STATE),
                congestion_control=block, priority=zenoh.Priority.REAL_TIME, express=True),
            "plant/trial": self.session.declare_publisher(
                f"{self.prefix}/plant/trial", encoding=zenoh.Encoding(ENC_TRIAL),
                congestion_control=block, priority=zenoh.Priority.DATA),
        }
        self.seq = dict.fromkeys(self.pubs, 0)
        self.actions: queue.SimpleQueue[tuple[bytes, str]] = queue.SimpleQueue()
        self.rejected: dict[str, int] = {}
        self.alive: set[str] = set()
        self._live: queue.SimpleQueue[tuple[str, bool]] = queue.SimpleQueue()
        # Subscribers first, then the token: a peer that sees our token may rely on them.
        self.subs = [
            self.session.declare_subscriber(f"{self.prefix}/explorer/action", self._on_action),
            self.session.liveliness().declare_subscriber(
                f"{self.prefix}/alive/*", self._on_alive, history=True),
        ]
        self.token = self.session.liveliness().declare_token(f"{self.prefix}/alive/plant")

    def _on_action(self, sample: zenoh.Sample) -> None:
        self.actions.put((sample.payload.to_bytes(), str(sample.encoding)))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        self._live.put((name, sample.kind == zenoh.SampleKind.PUT))

    def is_alive(self, process: str) -> bool:
        while True:
            try:
                name, up = self._live.get_nowait()
            except queue.Empty:
                return process in self.alive
            (self.alive.add if up else self.alive.discard)(name)

    def wait_peers(self, names: tuple[str, ...], timeout: float, stop: Stop) -> bool:
        """Until every one of ``names`` holds its token (asked with a liveliness query, as the
        services' ``Bus.wait_alive`` does), then a moment for their subscriptions to reach us."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not stop():
            replies = self.session.liveliness().get(f"{self.prefix}/alive/*", timeout=1.0)
            up = {str(r.ok.key_expr).rsplit("/", 1)[-1] for r in replies if r.ok is not None}
            if set(names) <= up:
                time.sleep(SETTLE_S)
                return True
            time.sleep(0.05)
        return False

    def publish(self, topic: str, plant_time: float, **fields) -> None:
        """The message's JSON: the header (run id, this topic's next seq, times), then fields."""
        msg = {"run_id": self.run_id, "seq": self.seq[topic], "plant_time": plant_time,
               "wall_time": time.time(), **fields}
        self.seq[topic] += 1
        # NaN and infinities are not JSON: a receiver rejects them, so never send them.
        self.pubs[topic].put(json.dumps(msg, allow_nan=False, separators=(",", ":")).encode())

    def reject(self, why: str) -> None:
        self.rejected[why] = self.rejected.get(why, 0) + 1
        if self.rejected[why] == 1:
            log.warning("rejected an action: %s", why)

    def action(self, timeout: float) -> dict | None:
        """The next action that is valid JSON of ``Action`` for this run with a usable ``u``,
        or None on time-out; anything else is counted and skipped."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                payload, encoding = self.actions.get(
                    timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                return None
            if encoding != ENC_ACTION:
                self.reject(f"schema or version {encoding!r}")
            elif len(payload) > MAX_PAYLOAD:
                self.reject("oversized")
            else:
                msg = self._parse_action(payload)
                if msg is not None:
                    return msg

    def _parse_action(self, payload: bytes) -> dict | None:
        try:  # NaN / Infinity literals are refused, as the services' parser refuses them
            msg = json.loads(payload, parse_constant=_no_constant)
        except ValueError:
            return self.reject("not JSON")
        if not isinstance(msg, dict) or not {"run_id", "seq", "step", "u"} <= msg.keys():
            return self.reject("not an Action")
        if msg["run_id"] != self.run_id:
            return self.reject("wrong run id")
        u, step = msg["u"], msg["step"]
        if not isinstance(step, int) or not isinstance(u, list) or len(u) != ACTION_DIM or \
                not all(isinstance(v, int | float) and abs(v) <= ACTION_LIMIT for v in u):
            return self.reject("action of wrong shape or out of range")
        return msg

    def close(self) -> None:
        for s in self.subs:
            s.undeclare()
        for p in self.pubs.values():
            p.undeclare()
        self.token.undeclare()
        self.session.close()


def _no_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number JSON allows")


# -- the two clocks ------------------------------------------------------------------------------
class LockstepClock:
    """Each state waits for its action, however long: nothing is ever late."""

    realtime = False

    def action_limit(self, step: int) -> float:
        return math.inf

    def wait_for(self, step: int) -> None:
        pass

    def regrid(self, step: int) -> int:
        return step


class RealtimeClock:
    """State k at the absolute deadline t0 + k dt (no drift); its action is due ``guard``
    seconds before deadline k + 1."""

    realtime = True

    def __init__(self, dt: float, guard: float) -> None:
        self.dt, self.guard = dt, guard
        self.t0 = time.monotonic() + 0.05

    def deadline(self, step: int) -> float:
        return self.t0 + step * self.dt

    def action_limit(self, step: int) -> float:
        return self.deadline(step + 1) - self.guard

    def wait_for(self, step: int) -> None:
        while (left := self.deadline(step) - time.monotonic()) > 0:
            time.sleep(min(left, 0.05))

    def regrid(self, step: int) -> int:
        """After parking: back on the grid, at the first deadline still ahead."""
        return max(step, int((time.monotonic() - self.t0) / self.dt))


# -- the loop ------------------------------------------------------------------------------------
class PlantLoop:
    """Trials of the pendulum on the bus: the step and trial counters, the action held over a
    missed deadline, the missed actions in a row that make a control fault."""

    def __init__(self, a: argparse.Namespace, bus: Bus) -> None:
        self.a, self.bus, self.dt = a, bus, a.dt
        self.plant = DampedPendulum(random.Random(a.seed))
        self.clock: LockstepClock | RealtimeClock = LockstepClock()
        self.step, self.trial, self.misses = 0, 0, 0
        self.trial_step, self.total = 0, 0.0  # trial_step -1: no trial open
        self.held = self.plant.safe_action()
        self.in_a_row = 0
        self.sent_at = 0.0  # monotonic time the current state went out
        self.x = self.plant.reset()

    def run(self, stop: Stop) -> None:
        t_wait = time.monotonic() + 5.0  # the explorer's token, on our subscriber too
        while not self.bus.is_alive("explorer") and time.monotonic() < t_wait and not stop():
            time.sleep(POLL_S)
        if self.a.clock == "realtime":
            self.clock = RealtimeClock(self.dt, self.a.action_guard_ms / 1000.0)
        log.info("all peers alive: stepping (%s clock, dt %g s)", self.a.clock, self.dt)
        self.bus.publish("plant/trial", 0.0, kind="start", trial=self.trial)
        self.clock.wait_for(0)
        self.publish_state(trial_step=0)
        while not stop():
            act, latency, gone = self.await_action(stop)
            if stop() or not self.period(act, latency, gone, stop):
                break
        if self.trial_step >= 0:  # interrupted with a trial open
            self.bus.publish("plant/trial", self.step * self.dt, kind="end", trial=self.trial,
                             steps=self.trial_step, total_reward=self.total, reason="stopped",
                             deadline_misses=self.misses)
        log.info("stopped after %d trials, %d steps, %d deadline misses; rejected actions: %s",
                 self.trial, self.step, self.misses, self.bus.rejected or "none")

    def await_action(self, stop: Stop) -> tuple[dict | None, float | None, bool]:
        """The action answering state ``step`` (None: none by its deadline), its latency, and
        whether the explorer's token has gone (then we stop waiting at once)."""
        limit = self.clock.action_limit(self.step)
        while not stop():
            msg = self.bus.action(timeout=max(0.0, min(POLL_S, limit - time.monotonic())))
            if msg is not None and msg["step"] == self.step:  # a late one for an old state: no
                return msg, time.monotonic() - self.sent_at, False
            if not self.bus.is_alive("explorer"):
                return None, None, True
            if time.monotonic() >= limit:
                break
        return None, None, False

    def period(self, act: dict | None, latency: float | None, gone: bool,
               stop: Stop) -> bool:
        """Apply the action over one period and publish the state it leads to; at a trial's
        end, the next trial. False when the run is over."""
        missed = act is None
        u = self.held if missed else float(act["u"][0])  # a miss holds the last applied
        self.misses += missed
        self.in_a_row = self.in_a_row + 1 if missed else 0
        fault = gone or (self.clock.realtime and self.in_a_row >= self.a.fault_misses)
        if fault:
            u = self.plant.safe_action()
            log.warning("control fault at step %d (%s): safe action, trial %d ends", self.step,
                        "explorer's token gone" if gone else f"{self.in_a_row} missed in a row",
                        self.trial)
        res = self.plant.step(u, self.dt)
        self.held, self.x = res.applied, res.x
        self.step += 1
        self.trial_step += 1
        self.total += res.reward
        truncated = self.trial_step >= self.a.trial_steps
        self.clock.wait_for(self.step)
        self.publish_state(trial_step=self.trial_step, reward=res.reward,
                           terminal=res.terminal, truncated=truncated or fault,
                           answered_step=self.step - 1, action_missed=missed,
                           action_latency=latency, fault=fault)
        if not (res.terminal or truncated or fault):
            return True
        return self.end_trial("fault" if fault else "unacceptable" if res.terminal
                              else "timeout", stop)

    def end_trial(self, reason: str, stop: Stop) -> bool:
        """Close the trial; after a fault, park until the explorer is back (or the run is
        over: the recorder gone too); then start the next trial. False when the run is over."""
        self.bus.publish("plant/trial", self.step * self.dt, kind="end", trial=self.trial,
                         steps=self.trial_step, total_reward=self.total,
                         deadline_misses=self.misses, reason=reason)
        log.info("trial %d: %d steps, total reward %.3f (%s), deadline misses %d", self.trial,
                 self.trial_step, self.total, reason, self.misses)
        self.trial += 1
        self.trial_step = -1  # no trial open
        if self.a.trials is not None and self.trial >= self.a.trials:
            return False
        if reason == "fault":  # parked: the pendulum waits, no states go out
            self.in_a_row = 0
            while not stop() and not self.bus.is_alive("explorer"):
                if not self.bus.is_alive("recorder"):  # the service has gone: run over
                    log.info("the controller and the recorder are gone: the run is over")
                    return False
                time.sleep(POLL_S)
            if stop():
                return False
            log.info("explorer alive: trial %d starts", self.trial)
            self.step = self.clock.regrid(self.step)
        self.x = self.plant.reset()
        self.step += 1  # the reset takes a control period of its own
        self.trial_step, self.total, self.in_a_row = 0, 0.0, 0
        self.held = self.plant.safe_action()
        self.bus.publish("plant/trial", self.step * self.dt, kind="start", trial=self.trial)
        self.clock.wait_for(self.step)
        self.publish_state(trial_step=0)
        return True

    def publish_state(self, **fields) -> None:
        self.sent_at = time.monotonic()
        self.bus.publish("plant/state", self.step * self.dt, step=self.step, trial=self.trial,
                         x=self.x, deadline_misses=self.misses, **fields)


# -- the program ---------------------------------------------------------------------------------
def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run-id", required=True, help="the run's id: keys irl/<run-id>/...")
    ap.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep")
    ap.add_argument("--dt", type=float, default=0.05,
                    help="control period [s]: the run's plant.params.dt (Pendulum-v1: 0.05)")
    ap.add_argument("--trials", type=int, help="leave after this many trials (default: run "
                    "until Ctrl-C or until the controller and the recorder are gone)")
    ap.add_argument("--trial-steps", type=int, default=200,
                    help="steps of a trial before it is truncated (200)")
    ap.add_argument("--seed", type=int, default=0, help="the initial states' generator")
    ap.add_argument("--action-guard-ms", type=float, default=2.0,
                    help="realtime: an action later than the next deadline minus this misses")
    ap.add_argument("--fault-misses", type=int, default=3,
                    help="realtime: this many missed actions in a row are a control fault")
    ap.add_argument("--peer-timeout", type=float, default=60.0,
                    help="seconds to wait for the recorder and the explorer")
    ap.add_argument("--base-port", type=int, default=7447,
                    help="the run's zenoh.base_port: we listen on base + 3 (7450)")
    ap.add_argument("--host", default="127.0.0.1", help="the run's zenoh.host")
    ap.add_argument("--zenoh-config", metavar="FILE",
                    help="a Zenoh JSON5 config instead (e.g. a client of a router)")
    ap.add_argument("--listen", nargs="+", metavar="ENDPOINT", help="listen endpoints instead")
    ap.add_argument("--connect", nargs="+", metavar="ENDPOINT", help="connect endpoints instead")
    return ap


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    if not (a.dt > 0 and a.trial_steps >= 1 and a.fault_misses >= 1):
        parser().error("--dt must be > 0, --trial-steps and --fault-misses at least 1")
    logging.basicConfig(level=logging.INFO,
                        format="%(asctime)s    plant %(levelname)s %(message)s")
    # SIGINT / SIGTERM: the loop ends the open trial and leaves. Blocked here (and so in
    # Zenoh's threads, started later) and read between waits: a handler that interrupts
    # queue.SimpleQueue.get(timeout=...) can leave it waiting forever (CPython 3.11).
    stop_signals = {signal.SIGINT, signal.SIGTERM}
    signal.pthread_sigmask(signal.SIG_BLOCK, stop_signals)

    def stop() -> bool:
        return not stop_signals.isdisjoint(signal.sigpending())

    if a.clock == "realtime":
        try:
            os.nice(-10)  # control deadlines come first, as for the service's own plant
        except PermissionError:
            log.warning("could not raise CPU priority (nice -10): running at the default")
    bus = Bus(a.run_id, zenoh_config(a))
    try:
        log.info("alive on irl/%s/alive/plant: waiting for the recorder and the explorer",
                 a.run_id)
        # The explorer's token means it holds the learner's weights: the learner is up too.
        if not bus.wait_peers(("recorder", "explorer"), a.peer_timeout, stop):
            if stop():
                return 0
            log.error("peers did not come up within %g s", a.peer_timeout)
            return 1
        PlantLoop(a, bus).run(stop)
    finally:
        bus.close()  # our token goes: the launcher of an --external-plant run ends the run
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
