"""The bus's own floor: a state and its answer between two processes, nothing else.

    python -m benchmarks.bus [--n 5000]

A "plant" process (this one) publishes a ``plant/state`` and waits for the ``explorer/action``
that answers it; an "explorer" process (a subprocess) answers every state at once with a fixed
action. Both go through the services' own code path (``Bus.publish``: the pydantic model and its
JSON; ``Inbox``: the Zenoh callback's queue, the topic and schema checks, ``model_validate_json``)
over the embedded default Zenoh config (peer mesh on loopback TCP, the control topics at
REAL_TIME priority, express). The same exchange is also timed with raw bytes on a Zenoh key
(no pydantic, no Inbox checks, the same callback and queue hand-off), which splits the floor
into Zenoh's and ours, once with Zenoh's default publisher settings and once with the
services' (congestion control BLOCK, the encoding with its schema), and with raw bytes
through Zenoh's own FIFO channel handler pulled by ``recv()`` (no Python callback, no queue:
one thread hand-off fewer at each end; the issue's "channel handlers instead of Python
callbacks"). The four paths alternate in blocks of 50, so
that the host's minute (its CPU steal comes in bursts) weighs on all alike. Printed: the round
trip (one state out, its action back) p50 / p99 / max in ms and round trips per second, one
at a time as in lockstep. The lockstep pipeline does two such exchanges a step (state ->
action, transition -> weights) and the realtime latency one.

    python -m benchmarks.bus --pause 0.1 --hogs 2 --sched fifo

The same beside two CPU burners with both processes SCHED_FIFO: the floor of the realtime
latency target "p99 at most 2 ms beside two burners".

    python -m benchmarks.bus --step [--n 3000]

The lockstep step's own floor: the same messages between the same processes through the same
code path, and nothing else. This process is the plant (a ``plant/state`` of the cart-pole's
width, then wait for the action); an explorer echo answers it with a ``TransitionMsg``, waits
for the ``learner/weights`` (141 floats) a learner echo sends back with its ``learner/stats``,
then sends the ``explorer/action``; and the run's real recorder (``irl.services.recorder``,
writing its MCAP) takes every message. No policy, no plant dynamics, no learning: what is left
of the pipeline's step is the bus's.

    python -m benchmarks.bus --link unix [--pause 0.1] [--step]

The same mesh over Unix domain sockets (Zenoh's ``unixsock-stream`` links, per-process configs
in ``zenoh.config_dir``) instead of loopback TCP: the same peers and links, another transport.
``--link shm`` keeps the TCP mesh and sends every payload through Zenoh's shared memory (its
``transport_optimization`` with a threshold of 1 byte instead of 3 072, so that every message
of ours, not only the large ones, is written into a shared segment and only a notice crosses
the link: the issue's "shared memory transport on one host").

    python -m benchmarks.bus --step --link tcp shm --reps 3

The step's floor over each link in turn, ``--reps`` rounds: an A/B in one invocation.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import zenoh

from irl.messages import PROCESSES, Action, PlantState, topic_of
from irl.services.bus import Bus, mesh_settings
from irl.tools.profiles import build_config
from tests.conftest import free_port_block

ECHO = """
import json, os, queue, sys
import zenoh
if sys.argv[2] == "fifo":  # before the session, so that its threads inherit it
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
if sys.argv[3] == "freeze":
    import gc
from irl.core.config import RunConfig
from irl.messages import Action, PlantState, topic_of
from irl.services.bus import Bus
cfg = RunConfig.model_validate(json.loads(sys.argv[1]))
bus = Bus(cfg, "explorer")
states = bus.subscribe("plant/state")
# The raw path's samples join the same queue (its callback hands over the bytes alone), so the
# two paths can be timed in alternate blocks, under the same minute of the host.
bus.session.declare_subscriber("bench/raw/state",
                               lambda s: states.q.put(("raw", s.payload.to_bytes(), "")))
pub = bus.session.declare_publisher("bench/raw/action", priority=zenoh.Priority.REAL_TIME,
                                    express=True)
# The raw path again with the services' publisher settings (congestion control BLOCK, the
# encoding with its schema), so that what the settings cost is told from what our Python does.
bus.session.declare_subscriber("bench/rawb/state",
                               lambda s: states.q.put(("rawb", s.payload.to_bytes(), "")))
pub_b = bus.session.declare_publisher(
    "bench/rawb/action", priority=zenoh.Priority.REAL_TIME, express=True,
    congestion_control=zenoh.CongestionControl.BLOCK,
    encoding=zenoh.Encoding.APPLICATION_JSON.with_schema("irl.Action/1"))
# The channel path: Zenoh's own FIFO channel instead of a Python callback, pulled by a thread
# blocked in recv() (the GIL released, as the main thread's wait on the queue releases it).
chan = bus.session.declare_subscriber("bench/chan/state", zenoh.handlers.FifoChannel(64))
chan_pub = bus.session.declare_publisher("bench/chan/action", priority=zenoh.Priority.REAL_TIME,
                                         express=True)
def chan_echo():
    while (payload := chan.recv().payload.to_bytes()) != b"stop":
        chan_pub.put(payload)
import threading
threading.Thread(target=chan_echo, daemon=True).start()
bus.declare_alive()
if sys.argv[3] == "freeze":
    gc.freeze()
PAUSE, PREWARM = float(sys.argv[4]), float(sys.argv[5]) / 1000.0
last_state, warmed = None, False
def prewarm():  # the services' Python of one answer, on the last state, nothing sent
    s = states.decode(last_state, PlantState, cfg.run_id)
    topic_of(f"irl/{cfg.run_id}/plant/state")
    Action(run_id=cfg.run_id, seq=0, plant_time=s.plant_time, wall_time=0.0, step=s.step,
           u=[0.0], theta=[0.0], logphi=-1.6, weights_version=s.step).model_dump_json()
while True:
    if warmed:  # the prewarmed path: asleep until PREWARM before the next state, warm, wait
        warmed = False
        try:
            item = states.q.get(timeout=PAUSE - PREWARM)
        except queue.Empty:
            prewarm()
            item = states.q.get()
    else:
        item = states.q.get()
    k, payload, encoding = item
    if k == "raw":
        if payload == b"stop":
            break
        pub.put(payload)
        continue
    if k == "rawb":
        pub_b.put(payload)
        continue
    t = topic_of(k)  # the checks of Inbox.get_raw, then Inbox.get's decode
    if t is None or encoding != t.encoding:
        continue
    s = states.decode(payload, PlantState, cfg.run_id)
    bus.publish("explorer/action", s.plant_time, step=s.step, u=[0.0], theta=[0.0],
                logphi=-1.6, weights_version=s.step)
    if s.reward == 0.25:  # the plant asks for the prewarmed path's next wait
        last_state, warmed = payload, True
bus.close()
"""

STEP_ECHO = """
import json, sys
from irl.core.config import RunConfig
from irl.messages import PlantState, PolicyWeights, TransitionMsg
from irl.services.bus import Bus
cfg, role = RunConfig.model_validate(json.loads(sys.argv[1])), sys.argv[2]
bus = Bus(cfg, role)
W = [0.01 * k for k in range(141)]
if role == "explorer":
    states, weights = bus.subscribe("plant/state"), bus.subscribe("learner/weights")
    bus.wait_alive(["learner"], timeout=60)  # as the explorer does: the plant sees no learner
    bus.declare_alive()
    while (s := states.get(PlantState, cfg.run_id, timeout=None)).trial_step != 999_999_999:
        bus.publish("explorer/transition", s.plant_time, step=s.step, trial=0, x=s.x,
                    u=[0.25], r=0.5, x_next=s.x, logphi=-1.6, terminal=False, truncated=False,
                    weights_version=s.step)
        w = weights.get(PolicyWeights, cfg.run_id, timeout=None)
        bus.publish("explorer/action", s.plant_time, step=s.step, u=[0.0], theta=[0.0],
                    logphi=-1.6, weights_version=w.version)
    bus.publish("explorer/transition", 0.0, step=0, trial=0, x=[], u=[], r=0.0, x_next=[],
                logphi=0.0, terminal=True, truncated=False, weights_version=0)  # the sentinel
else:  # learner
    trs = bus.subscribe("explorer/transition")
    bus.declare_alive()
    while (m := trs.get(TransitionMsg, cfg.run_id, timeout=None)).x:
        bus.publish("learner/weights", m.plant_time, version=m.step + 1, algorithm="rawc",
                    n_params=len(W), weights=W)
        bus.publish("learner/stats", m.plant_time, version=m.step + 1, db_size=m.step + 1,
                    updates=1, owed=1, total_updates=m.step + 1, mean_abs_td=0.1, mean_rho=1.0,
                    updates_per_s=0.0)
bus.close()
"""

BLOCK = 50  # round trips of one path before the other's


# Zenoh's shared memory for every payload: the default threshold (3 072 B) leaves all of our
# messages but a MIMO weights vector on the link itself.
SHM_SETTINGS = {"transport/shared_memory/enabled": True,
                "transport/shared_memory/transport_optimization/enabled": True,
                "transport/shared_memory/transport_optimization/message_size_threshold": 1}


def mesh_files(folder: Path, link: str) -> dict:
    """Per-process Zenoh configs in ``folder`` for the embedded mesh over ``link``: Unix domain
    sockets (``unixsock-stream``) instead of loopback TCP, or loopback TCP with every payload
    in shared memory; the overrides that make a run use them."""
    def endpoint(p: str) -> str:
        if link == "unix":
            return f"unixsock-stream/{folder}/{p}.sock"
        return f"tcp/127.0.0.1:{base + PROCESSES.index(p)}"

    base = free_port_block()
    for p in PROCESSES:
        conf: dict = {}
        settings = mesh_settings(p, endpoint) | (SHM_SETTINGS if link == "shm" else {})
        for path, value in settings.items():  # "a/b/c" -> nested keys
            *parents, leaf = path.split("/")
            node = conf
            for k in parents:
                node = node.setdefault(k, {})
            node[leaf] = value
        (folder / f"{p}.json5").write_text(json.dumps(conf))
    return {"zenoh.config_dir": str(folder)}


def link_overrides(link: str) -> dict:
    """The config overrides of ``--link``: none for the embedded TCP mesh."""
    return {} if link == "tcp" else mesh_files(Path(tempfile.mkdtemp(prefix="irl-mesh-")), link)
X = [0.1234567890123, -0.9876543210987, 3.14159265358979, 0.5]  # a cart-pole state's width


def percentiles(rtt: list[float]) -> str:
    a = np.array(rtt) * 1e3
    return (f"p50 {np.median(a):6.3f}  p99 {np.percentile(a, 99):6.3f}  max {a.max():7.3f} ms"
            f"  {1e3 / a.mean():8,.0f} round trips/s")


def services_path(bus: Bus, actions, run_id: str, n: int, pause: float = 0.0,
                  first: int = 0, prewarm: float = 0.0) -> list[float]:
    """The services' round trip; with ``prewarm`` (s), both sides first run their Python of
    one exchange on a dummy message that long before the state goes out (nothing sent)."""
    out = []
    answer = Action(run_id=run_id, seq=0, plant_time=0.0, wall_time=0.0, step=0, u=[0.0],
                    theta=[0.0], logphi=-1.6, weights_version=0).model_dump_json().encode()
    for k in range(first, first + n):
        if prewarm:
            due = time.monotonic() + pause
            time.sleep(max(0.0, due - prewarm - time.monotonic()))
            PlantState(run_id=run_id, seq=0, plant_time=0.0, wall_time=time.time(), step=k,
                       trial=0, trial_step=k, x=X, reward=0.25,
                       deadline_misses=0).model_dump_json()
            topic_of(f"irl/{run_id}/explorer/action")
            actions.decode(answer, Action, run_id)
            time.sleep(max(0.0, due - time.monotonic()))
        elif pause:
            time.sleep(pause)
        t0 = time.perf_counter()
        bus.publish("plant/state", 0.1 * k, step=k, trial=0, trial_step=k, x=X,
                    reward=0.25 if prewarm else 0.5, deadline_misses=0)
        while actions.get(Action, run_id, timeout=1.0).step != k:
            pass
        out.append(time.perf_counter() - t0)
    return out


def raw_path(pub, wait: Callable[[], object], n: int, pause: float = 0.0) -> list[float]:
    """Raw bytes out on ``pub``, then ``wait()`` for the answer: ``queued(actions)`` (the
    callback and queue) or a FIFO channel's ``recv`` (pulled by this thread, with no Python
    callback and no queue between)."""
    payload = json.dumps({"x": X, "step": 0}).encode()
    out = []
    for _ in range(n):
        if pause:
            time.sleep(pause)
        t0 = time.perf_counter()
        pub.put(payload)
        wait()
        out.append(time.perf_counter() - t0)
    return out


def queued(actions, mark: str = "raw") -> Callable[[], None]:
    """Wait for the next raw answer in ``actions``' queue (the callback marks it ``mark``)."""
    def wait() -> None:
        while actions.q.get(timeout=1.0)[0] != mark:
            pass
    return wait


def step_floor(n: int, link: str = "tcp") -> None:
    """The lockstep step's messages echoed between plant, explorer, learner and recorder."""
    from irl.services.launcher import _spawn, _stop

    tmp = Path(tempfile.mkdtemp())
    cfg = build_config("cartpole-rawc", {"run_id": "bench-step", "recordings_dir": str(tmp),
                                         "zenoh.base_port": free_port_block(),
                                         **link_overrides(link)})
    cfg_path = tmp / "config.json"
    cfg_path.write_text(cfg.model_dump_json())
    recorder = _spawn("recorder", cfg_path, tmp / "recorder.log")
    echoes = [subprocess.Popen([sys.executable, "-c", STEP_ECHO, cfg.model_dump_json(), r])
              for r in ("explorer", "learner")]
    bus = Bus(cfg, "plant")
    try:
        actions = bus.subscribe("explorer/action")
        # As the plant: the embedded mesh has no plant-learner link (services.bus.UNLINKED),
        # so the explorer's token stands for the learner's.
        if not bus.wait_alive(["explorer", "recorder"], timeout=60):
            raise SystemExit("the echo processes did not come up")
        time.sleep(0.5)
        step = 0

        def steps(k: int) -> list[float]:
            nonlocal step
            out = []
            for _ in range(k):
                t0 = time.perf_counter()
                bus.publish("plant/state", 0.1 * step, step=step, trial=0, trial_step=step,
                            x=X, reward=0.5, deadline_misses=0)
                while actions.get(Action, cfg.run_id, timeout=5.0).step != step:
                    pass
                out.append(time.perf_counter() - t0)
                step += 1
            return out

        steps(200)  # warm-up
        t = steps(n)
        bus.publish("plant/state", 0.0, step=0, trial=0, trial_step=999_999_999, x=X,
                    deadline_misses=0)
    finally:  # whatever happened, nothing left running (an open session keeps us from exiting)
        for e in echoes:
            try:
                e.wait(timeout=10)
            except subprocess.TimeoutExpired:
                e.kill()
        bus.close()
        _stop(recorder, 10)
    a = np.array(t) * 1e3
    size = (tmp / "bench-step.mcap").stat().st_size
    print(f"{n} lockstep steps' messages (state, transition, weights + stats, action; the "
          f"recorder writing them), one step at a time, {link} links:")
    print(f"  step p50 {np.median(a):.3f}  p99 {np.percentile(a, 99):.3f} ms; "
          f"{1e3 / a.mean():,.0f} steps/s; MCAP {size / (n + 200):.0f} B a step")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=5000, help="round trips per path")
    ap.add_argument("--pause", type=float, default=0.0,
                    help="seconds between round trips (0.1: the control period, both sides idle "
                    "in between as in realtime)")
    ap.add_argument("--step", action="store_true",
                    help="the lockstep step's floor: its messages between four processes")
    ap.add_argument("--sched", choices=["nice", "fifo"], default="nice",
                    help="fifo: both processes SCHED_FIFO 10, as control_sched = 'fifo'")
    ap.add_argument("--hogs", type=int, default=0, help="CPU-burning processes beside it")
    ap.add_argument("--gc", choices=["default", "freeze"], default="default",
                    help="freeze: gc.freeze() in both processes once they are up")
    ap.add_argument("--prewarm", type=float, default=0.0,
                    help="ms: a fifth path, the services' with both sides' Python run on a "
                    "dummy message this long before each state (needs --pause)")
    ap.add_argument("--link", choices=["tcp", "unix", "shm"], nargs="+", default=["tcp"],
                    help="the mesh's transport: loopback TCP (the embedded default), Unix "
                    "domain sockets, or TCP with every payload in shared memory; with --step, "
                    "several are run in turn")
    ap.add_argument("--reps", type=int, default=1, help="--step: rounds over the links")
    a = ap.parse_args()
    if a.step:
        for _ in range(a.reps):
            for link in a.link:
                step_floor(a.n, link)
        return
    if len(a.link) > 1:
        ap.error("one --link at a time without --step (the paths alternate within a run)")
    a.link = a.link[0]
    cfg = build_config("cartpole-rawc", {"run_id": "bench-bus",
                                         "zenoh.base_port": free_port_block(),
                                         **link_overrides(a.link)})
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
               for _ in range(a.hogs)]
    if a.sched == "fifo":
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    echo = subprocess.Popen([sys.executable, "-c", ECHO, cfg.model_dump_json(), a.sched,
                             a.gc, str(a.pause), str(a.prewarm)])
    bus = Bus(cfg, "plant")
    try:
        actions = bus.subscribe("explorer/action")
        bus.session.declare_subscriber(
            "bench/raw/action", lambda s: actions.q.put(("raw", s.payload.to_bytes(), "")))
        pub = bus.session.declare_publisher("bench/raw/state",
                                            priority=zenoh.Priority.REAL_TIME, express=True)
        bus.session.declare_subscriber(
            "bench/rawb/action", lambda s: actions.q.put(("rawb", s.payload.to_bytes(), "")))
        pub_b = bus.session.declare_publisher(
            "bench/rawb/state", priority=zenoh.Priority.REAL_TIME, express=True,
            congestion_control=zenoh.CongestionControl.BLOCK,
            encoding=zenoh.Encoding.APPLICATION_JSON.with_schema("irl.PlantState/1"))
        chan_answers = bus.session.declare_subscriber("bench/chan/action",
                                                      zenoh.handlers.FifoChannel(64))
        chan_pub = bus.session.declare_publisher("bench/chan/state",
                                                 priority=zenoh.Priority.REAL_TIME, express=True)
        if not bus.wait_alive(["explorer"], timeout=30):
            raise SystemExit("the echo process did not come up")
        time.sleep(0.5)
        services_path(bus, actions, cfg.run_id, 200)  # warm-up: connections, first messages
        raw_path(pub, queued(actions), 200)
        raw_path(pub_b, queued(actions, "rawb"), 200)
        raw_path(chan_pub, chan_answers.recv, 200)
        if a.gc == "freeze":
            gc.freeze()
        svc, warm, raw, raw_b, chan, step = [], [], [], [], [], 200
        while len(svc) < a.n:  # alternate blocks: both paths see the same minutes of the host
            k = min(BLOCK, a.n - len(svc))
            svc += services_path(bus, actions, cfg.run_id, k, a.pause, first=step)
            if a.prewarm:
                warm += services_path(bus, actions, cfg.run_id, k, a.pause, first=step + k,
                                      prewarm=a.prewarm / 1000.0)
                step += k
            raw += raw_path(pub, queued(actions), k, a.pause)
            raw_b += raw_path(pub_b, queued(actions, "rawb"), k, a.pause)
            chan += raw_path(chan_pub, chan_answers.recv, k, a.pause)
            step += k
        chan_pub.put(b"stop")
        pub.put(b"stop")
    finally:
        echo.wait(timeout=10)
        bus.close()
        for b in burners:
            b.kill()
            b.wait()
    print(f"{a.n} round trips each, one at a time, {a.pause:g} s apart, two processes on "
          f"loopback ({a.link} links, {a.sched}, {a.hogs} CPU hogs):")
    print(f"  raw Zenoh bytes (callback -> queue):             {percentiles(raw)}")
    print(f"  the same, the services' publisher settings:      {percentiles(raw_b)}")
    print(f"  raw Zenoh bytes (FIFO channel, recv):            {percentiles(chan)}")
    print(f"  the services' path (Bus.publish, Inbox, pydantic): {percentiles(svc)}")
    if warm:
        print(f"  the same, both sides prewarmed {a.prewarm:g} ms before: {percentiles(warm)}")


if __name__ == "__main__":
    main()
