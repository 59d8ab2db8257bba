"""The four-process pipeline over Zenoh: lockstep throughput and realtime latency / jitter.

    python -m benchmarks.pipeline lockstep [--trials 20] [--link tcp shm --reps 2]
    python -m benchmarks.pipeline realtime [--seconds 60] [--hogs 2]
    python -m benchmarks.pipeline intensity [--trials 10]
    python -m benchmarks.pipeline live [--seconds 60] [--reps 2] [--hogs 0] [--sched fifo]

lockstep: plant steps per second of plant, explorer, learner and recorder together, for RAWC
(one update per step: the bus's cost) and IRAWC (Table 7.4 intensity); plus MCAP bytes per step
and the learner store's bytes per transition (``transitions.bin``).
realtime: the latency from publishing a state to its action's arrival at the plant (p50, p99)
and the control period's jitter while the learner is kept busy (n1, n_inf so large the internal
loop never catches up; ``--learner profile``: at the profile's own intensity), all read from
the recording, with the deadline misses and the exchanges outside the canaries' stalls
(tools/hoststeal.py). ``--hogs N`` runs N CPU-burning processes (busy loops at the default
priority) beside the run for its whole length. ``--link`` (both modes): the mesh's transport,
as ``benchmarks.bus --link``.
intensity: the learner's achieved intensity in realtime (cart-pole IRAWC at its profile's
0.1 s period, per sample, ``--trials`` trials) on the torch and the numba backend in turn:
sample updates done / owed per control step (Table 7.2 step 4's min(n1 #D, n_inf)), read from
``learner/stats``. Row "n_inf": the profile's n_inf = 1000 owed from the first step (n1 raised,
so that a short run does not stay at small #D); row "unbounded": n1, n_inf so large that the
internal loop works the whole period, so "done" is what one period's CPU buys.
live: the realtime figures without and with the live view (``irl launch --live --web-port``)
in alternating runs, off / on, ``--reps`` times (the host's minute weighs on both alike); while
on, a Foxglove client subscribed to every channel and a browser page's event stream read
everything the view sends, as a watching user's would.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np

from benchmarks.bus import link_overrides
from irl.core.config import LiveConfig
from irl.services.launcher import launch
from irl.services.process import control_cpu
from irl.services.recordings import iter_messages
from irl.services.store import TRANSITIONS, store_dir_of
from irl.services.transition_log import read_log
from irl.tools.hoststeal import StallSampler, StealSampler
from irl.tools.profiles import CLEAR, build_config
from tests.conftest import free_port_block


def _states(path):
    return [m for _t, m in iter_messages(path, {"plant/state"})]


def lockstep(trials: int, links: tuple[str, ...] = ("tcp",), reps: int = 1) -> None:
    """Each profile's run over each of ``links`` in turn (``benchmarks.bus --link``), ``reps``
    rounds."""
    for _ in range(reps):
        for profile in ("cartpole-rawc", "cartpole-irawc"):
            for link in links:
                tmp = tempfile.mkdtemp()
                cfg = build_config(profile, {"run_id": f"bench-{profile}", "recordings_dir": tmp,
                                             "stop.trials": trials, "stop.average": CLEAR,
                                             "zenoh.base_port": free_port_block(),
                                             **link_overrides(link)})
                res = launch(cfg, quiet=True)
                st = _states(res.recording)
                span = st[-1].wall_time - st[0].wall_time
                size = res.recording.stat().st_size
                log = read_log(store_dir_of(res.recording) / TRANSITIONS)
                store = (log.size - log.starts[0]) / len(log.messages)
                print(f"{profile:<15} {link:<4} {len(st):>6} steps in {span:6.1f} s: "
                      f"{len(st) / span:7.1f} steps/s; MCAP {size / len(st):6.0f} bytes per "
                      f"step; store {store:5.1f} bytes per transition", flush=True)


def _realtime_run(seconds: float, hogs: int = 0, qos: bool = True, sched: str = "nice",
                  spin_ms: float = 0.0, live: LiveConfig | None = None,
                  watched: bool = True, warm_ms: float = 0.0, prewarm_ms: float = 0.0,
                  resume: str | None = None, link: str = "tcp", learner: str = "busy",
                  pin: int | str | None = None) -> dict:
    tmp = tempfile.mkdtemp()
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(hogs)]
    cfg = build_config("cartpole-irawc", {
        "run_id": "bench-rt", "recordings_dir": tmp, "clock": "realtime",
        "stop.duration_s": seconds, "stop.trials": CLEAR, "stop.average": CLEAR,
        # busy: n1, n_inf so large that the internal loop never catches up; profile: the
        # profile's own (1 000 sample updates a step, about a millisecond of a 0.1 s period)
        **({"algorithm.n1": 1000.0, "algorithm.n_inf": 1_000_000} if learner == "busy" else {}),
        "zenoh.base_port": free_port_block(), "zenoh.control_qos": qos, "control_sched": sched,
        "deadline_spin_ms": spin_ms, "warm_wait_ms": warm_ms, "prewarm_ms": prewarm_ms,
        "persist.resume": resume, "control_cpu": pin, **link_overrides(link),
        **({} if live is None else {"live": live.model_dump()})})
    # The watching user is a process of its own, as a Foxglove app or a browser would be.
    watcher = _WatcherProcess(live) if live is not None and watched else None
    # The host's stalls, told from ours (tools/hoststeal.py): the canaries where SCHED_FIFO is
    # allowed, else the coarser steal ticks.
    canaries, steal = StallSampler(), StealSampler()
    watched = canaries.start()
    steal.start()
    try:
        res = launch(cfg, quiet=True)
    finally:
        steal.stop()
        if watched:
            canaries.stop()
        load = os.getloadavg()
        for b in burners:
            b.kill()
            b.wait()
        received = watcher.stop() if watcher is not None else None
    st = _states(res.recording)
    t = np.array([s.wall_time for s in st])
    dev = np.abs(np.diff(t) * 1e3 - 100.0)
    answered = [k for k in range(1, len(st)) if st[k].action_latency is not None]
    lat = np.array([st[k].action_latency for k in answered]) * 1e3
    # An exchange is calm when no canary saw a stall from 20 ms before the state it answered to
    # 10 ms after (the 10 ms test's window), or, without canaries, when no clock tick was
    # stolen within 30 ms of it.
    asked = t[np.array(answered, dtype=int) - 1]
    calm = (~canaries.stalled_around(asked, 0.02, 0.01) if watched
            else steal.stolen_around(asked, 0.03) == 0)
    # A miss is marked on the state after it: its action was due in the period before, so it
    # is the host's when a canary saw a stall from 20 ms before that period to 10 ms after.
    marked = np.array([s.action_missed for s in st])
    stalled = (canaries.stalled_around(t[marked], 0.12, 0.01) if watched
               else steal.stolen_around(t[marked] - 0.05, 0.07) > 0)
    return {"states": len(st), "span": t[-1] - t[0], "misses": st[-1].deadline_misses,
            "calm_misses": int((~stalled).sum()),
            "faults": sum(s.fault for s in st), "load": load, "dev": dev, "lat": lat,
            "calm": calm, "calm_by": "no canary's stall" if watched else
            "no CPU stolen within 30 ms", "received": received}


def _calm_line(lat: np.ndarray, calm: np.ndarray, over: float = 2.0,
               by: str = "no canary's stall") -> str:
    """The latency of the calm exchanges, and how many of those over ``over`` ms were calm."""
    slow = lat > over
    if not calm.any():
        return f"  calm exchanges ({by}): none of {len(lat)}"
    return (f"  calm exchanges ({by}): {calm.mean():.0%}; their latency "
            f"p50 {np.median(lat[calm]):.2f} ms, p99 {np.percentile(lat[calm], 99):.2f} ms; "
            f"of the {slow.sum()} over {over:g} ms, {(slow & calm).sum()} calm")


def realtime(seconds: float, hogs: int = 0, qos: bool = True, sched: str = "nice",
             spin_ms: float = 0.0, warms: tuple[float, ...] = (0.0,), reps: int = 1,
             prewarms: tuple[float, ...] = (0.0,), resumes: tuple[str | None, ...] = (None,),
             links: tuple[str, ...] = ("tcp",), learner: str = "busy",
             pins: tuple[int | str | None, ...] = (None,)) -> None:
    """One realtime run per setting (each warm wait with each prewarm, each fresh or resumed
    from a recording: its learner starts with that database, each over each mesh link, the
    control processes pinned to each CPU or not),
    ``reps`` times in turn (so that the host's minutes weigh on each alike); with several
    settings, their pooled figures at the end."""
    settings = [(w, p, z, k, c) for w in warms for p in prewarms for z in resumes
                for k in links for c in pins]
    pooled: dict[tuple, list[dict]] = {s: [] for s in settings}
    for _ in range(reps):
        for w, p, z, k, c in settings:
            r = _realtime_run(seconds, hogs, qos, sched, spin_ms, warm_ms=w, prewarm_ms=p,
                              resume=z, link=k, learner=learner, pin=c)
            pooled[w, p, z, k, c].append(r)
            dev, lat, load = r["dev"], r["lat"], r["load"]
            print(f"{r['states']} states over {r['span']:.1f} s; deadline misses {r['misses']} "
                  f"({r['calm_misses']} outside the host's stalls); "
                  f"faults {r['faults']}; {hogs} CPU hogs; control QoS {'on' if qos else 'off'}, "
                  f"{sched}, spin {spin_ms:g} ms, warm wait {w:g} ms, prewarm {p:g} ms, "
                  f"{'resumed from ' + z if z else 'fresh'}, {k} links, learner {learner}, "
                  f"{'pinned to CPU ' + str(control_cpu(c)) if c is not None else 'not pinned'}; "
                  f"load average at the end {load[0]:.1f} {load[1]:.1f}")
            print(f"  period: |period - 100 ms| p50 {np.median(dev):.3f} "
                  f"p99 {np.percentile(dev, 99):.3f} max {dev.max():.3f} ms")
            print(f"  state -> action latency: p50 {np.median(lat):.2f} ms, p99 "
                  f"{np.percentile(lat, 99):.2f} ms, max {lat.max():.2f} ms")
            print(_calm_line(lat, r["calm"], by=r["calm_by"]), flush=True)
    if len(settings) > 1 or reps > 1:
        print("| warm wait | prewarm | database | link | pinned | runs | states | misses | "
              "latency p50 | p99 | max | jitter p99 | calm | calm p50 | calm p99 |")
        print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
        for (w, p, z, k, c), rs in pooled.items():
            lat = np.concatenate([r["lat"] for r in rs])
            dev = np.concatenate([r["dev"] for r in rs])
            calm = np.concatenate([r["calm"] for r in rs])
            print(f"| {w:g} ms | {p:g} ms | {'resumed' if z else 'fresh'} | {k} | "
                  f"{'CPU ' + str(control_cpu(c)) if c is not None else 'no'} | {len(rs)} | "
                  f"{sum(r['states'] for r in rs)} | "
                  f"{sum(r['misses'] for r in rs)} | {np.median(lat):.2f} ms | "
                  f"{np.percentile(lat, 99):.2f} ms | {lat.max():.2f} ms | "
                  f"{np.percentile(dev, 99):.3f} ms | {calm.mean():.0%} | "
                  + (f"{np.median(lat[calm]):.2f} ms | {np.percentile(lat[calm], 99):.2f} ms |"
                     if calm.any() else "— | — |"))


def _pin(arg: str) -> int | str | None:
    """A ``--pin`` argument as a ``control_cpu`` setting."""
    return None if arg == "none" else arg if arg == "auto" else int(arg)


class _Watcher:
    """A user watching the live view: a Foxglove client subscribed to every channel and a
    reader of the page's event stream, each in a thread, counting what they receive."""

    def __init__(self, live: LiveConfig) -> None:
        import threading

        self.live, self.done = live, threading.Event()
        self.frames = 0
        self.events = 0
        self.threads = [threading.Thread(target=self._foxglove, daemon=True),
                        threading.Thread(target=self._page, daemon=True)]
        for th in self.threads:
            th.start()

    def _foxglove(self) -> None:
        import asyncio

        asyncio.run(self._watch())

    async def _watch(self) -> None:
        import asyncio
        import json

        import websockets

        while not self.done.is_set():
            try:
                ws = await websockets.connect(f"ws://{self.live.host}:{self.live.port}",
                                              subprotocols=["foxglove.sdk.v1"])
                break
            except OSError:
                await asyncio.sleep(0.2)
        else:
            return
        async with ws:
            subscribed = 0
            while not self.done.is_set():
                try:
                    m = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                if isinstance(m, bytes):
                    self.frames += 1
                elif (d := json.loads(m))["op"] == "advertise":
                    subs = [{"id": subscribed + i, "channelId": c["id"]}
                            for i, c in enumerate(d["channels"])]
                    subscribed += len(subs)
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def _page(self) -> None:
        import time
        import urllib.request

        url = f"http://{self.live.host}:{self.live.web_port}/events"
        while not self.done.is_set():
            try:
                with urllib.request.urlopen(url, timeout=2) as r:
                    for line in r:
                        self.events += line.startswith(b"event:")
                        if self.done.is_set():
                            return
            except OSError:
                time.sleep(0.2)

    def stop(self) -> tuple[int, int]:
        self.done.set()
        for th in self.threads:
            th.join(timeout=3)
        return self.frames, self.events


class _WatcherProcess:
    """``_Watcher`` in a child process (``benchmarks.pipeline watch``), stopped by SIGTERM;
    returns its counts."""

    def __init__(self, live: LiveConfig) -> None:
        self.p = subprocess.Popen([sys.executable, "-m", "benchmarks.pipeline", "watch",
                                   "--port", str(live.port), "--web-port", str(live.web_port)],
                                  stdout=subprocess.PIPE, text=True)

    def stop(self) -> tuple[int, int]:
        self.p.terminate()
        out, _ = self.p.communicate(timeout=10)
        frames, events = out.split()
        return int(frames), int(events)


def watch(port: int, web_port: int) -> None:
    """Watch the live view until SIGTERM, then print the frames and events received."""
    import signal
    import threading

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    w = _Watcher(LiveConfig(port=port, web_port=web_port))
    while not stop.wait(0.2):
        pass
    print(*w.stop())


def live(seconds: float, reps: int, hogs: int = 0, sched: str = "nice",
         watched: bool = True, prewarm_ms: float = 0.0,
         views: tuple[bool, ...] = (False, True)) -> None:
    """The realtime run with the live view off and on in turn (``views``), ``reps`` times."""
    print(f"{'live view':<9} {'states':>6} {'misses':>6} {'latency p50':>11} {'p99':>6} "
          f"{'max':>6} {'|period-100| p99':>16} {'max':>6} {'Foxglove frames':>15} "
          f"{'page events':>11}  load")
    runs: dict[bool, list[dict]] = {on: [] for on in views}
    for _ in range(reps):
        for on in views:
            opts = None
            if on:
                base = free_port_block(2)
                opts = LiveConfig(enabled=True, port=base, web_port=base + 1)
            r = _realtime_run(seconds, hogs, sched=sched, live=opts, watched=watched,
                              prewarm_ms=prewarm_ms)
            runs[on].append(r)
            lat, dev = r["lat"], r["dev"]
            got = r["received"] or ("-", "-")
            print(f"{'on' if on else 'off':<9} {r['states']:>6} {r['misses']:>6} "
                  f"{np.median(lat):>8.2f} ms {np.percentile(lat, 99):>6.2f} {lat.max():>6.2f} "
                  f"{np.percentile(dev, 99):>13.3f} ms {dev.max():>6.2f} {got[0]:>15} "
                  f"{got[1]:>11}  {r['load'][0]:.1f}", flush=True)
            print(_calm_line(lat, r["calm"], by=r["calm_by"]), flush=True)
    for on in views:
        lat = np.concatenate([r["lat"] for r in runs[on]])
        dev = np.concatenate([r["dev"] for r in runs[on]])
        print(f"all, live view {'on ' if on else 'off'}: latency p50 {np.median(lat):.2f} ms, "
              f"p99 {np.percentile(lat, 99):.2f} ms; |period - 100 ms| p99 "
              f"{np.percentile(dev, 99):.3f} ms; misses {sum(r['misses'] for r in runs[on])}")


def intensity(trials: int) -> None:
    tmp = tempfile.mkdtemp()
    print(f"{'backend':<7} {'intensity':<10} {'steps':>6} {'owed/step':>10} {'done/step p10':>14} "
          f"{'p50':>7} {'done/owed p10':>14} {'p50':>5} {'mean':>5} {'updates/s':>10}")
    for backend in ("torch", "numba"):
        for name, extra in (("n_inf", {"algorithm.n1": 1000.0}),
                            ("unbounded", {"algorithm.n1": 1e9, "algorithm.n_inf": 10**9})):
            cfg = build_config("cartpole-irawc", {
                "run_id": f"bench-int-{backend}-{name}", "recordings_dir": tmp,
                "clock": "realtime", "stop.trials": trials, "stop.average": CLEAR,
                "algorithm.backend": backend, "algorithm.minibatch": 1,
                "zenoh.base_port": free_port_block(), **extra})
            res = launch(cfg, quiet=True)
            last: dict[int, object] = {}  # a step's last statistics: its work when superseded
            for _t, m in iter_messages(res.recording, {"learner/stats"}):
                last[m.version] = m
            st = [m for m in last.values() if m.owed > 0]
            done = np.array([m.updates for m in st], dtype=float)
            owed = np.array([m.owed for m in st], dtype=float)
            frac = done / owed
            rate = np.median([m.updates_per_s for m in st if m.updates_per_s > 0])
            print(f"{backend:<7} {name:<10} {len(st):>6} {np.median(owed):>10,.0f} "
                  f"{np.percentile(done, 10):>14,.0f} {np.median(done):>7,.0f} "
                  f"{np.percentile(frac, 10):>14.3f} {np.median(frac):>5.3f} {frac.mean():>5.3f} "
                  f"{rate:>10,.0f}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["lockstep", "realtime", "intensity", "live", "watch"])
    ap.add_argument("--port", type=int, help="watch: the live view's Foxglove port")
    ap.add_argument("--web-port", type=int, help="watch: the live page's port")
    ap.add_argument("--reps", type=int, default=None,
                    help="live: off / on pairs (2); realtime: rounds of the --warm settings (1); "
                    "lockstep: rounds of the --link settings (1)")
    ap.add_argument("--views", nargs="+", choices=["off", "on"], default=["off", "on"],
                    help="live: the view off and on in turn (default), or only one")
    ap.add_argument("--unwatched", action="store_true",
                    help="live: the view on, but no client watching it")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--link", choices=["tcp", "unix", "shm"], nargs="+", default=["tcp"],
                    help="lockstep, realtime: the mesh's transport (benchmarks.bus --link); "
                    "several: a run of each in turn, --reps rounds")
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--pin", nargs="+", default=["none"], metavar="CPU",
                    help="realtime: control_cpu, the CPU the plant and the explorer are pinned "
                    "to; 'none' (the default, the config's): not pinned; 'auto': the lowest; "
                    "several: a run of each in turn")
    ap.add_argument("--hogs", type=int, default=0, help="CPU-burning processes beside the run")
    ap.add_argument("--learner", choices=["busy", "profile"], default="busy",
                    help="realtime: the learner kept busy (default) or at the profile's "
                    "intensity, idle most of the period")
    ap.add_argument("--no-qos", action="store_true",
                    help="states and actions without Zenoh REAL_TIME priority and express")
    ap.add_argument("--sched", choices=["nice", "fifo"], default="nice",
                    help="realtime: the control processes' priority (config control_sched)")
    ap.add_argument("--spin", type=float, default=0.0, metavar="MS",
                    help="realtime: the plant spins the last MS before a deadline "
                    "(config deadline_spin_ms)")
    ap.add_argument("--prewarm", type=float, nargs="+", default=[0.0], metavar="MS",
                    help="realtime: the plant and explorer warm their code up MS before each "
                    "state (config prewarm_ms); several values: a run of each in turn")
    ap.add_argument("--warm", type=float, nargs="+", default=[0.0], metavar="MS",
                    help="realtime: the plant and explorer poll for their answer for up to MS "
                    "(config warm_wait_ms); several values: a run of each in turn, --reps times")
    ap.add_argument("--resume", nargs="+", default=[None], metavar="MCAP",
                    help="realtime: the learner starts with this recording's database "
                    "(config persist.resume); 'none': fresh; several: a run of each in turn")
    a = ap.parse_args()
    if a.mode == "lockstep":
        lockstep(a.trials, tuple(a.link), a.reps or 1)
    elif a.mode == "intensity":
        intensity(a.trials)
    elif a.mode == "watch":
        watch(a.port, a.web_port)
    elif a.mode == "live":
        live(a.seconds, a.reps or 2, a.hogs, a.sched, not a.unwatched, a.prewarm[0],
             tuple(v == "on" for v in a.views))
    else:
        realtime(a.seconds, a.hogs, not a.no_qos, a.sched, a.spin, tuple(a.warm), a.reps or 1,
                 tuple(a.prewarm), tuple(None if z in (None, "none") else z for z in a.resume),
                 tuple(a.link), a.learner,
                 tuple(_pin(c) for c in a.pin))


if __name__ == "__main__":
    main()
