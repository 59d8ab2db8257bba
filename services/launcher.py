"""``irl launch``: the four processes on one host, progress, clean stop; returns the recording.

Start order: recorder (so nothing goes unrecorded), learner, explorer, plant; each announces
itself with a Zenoh liveliness token once its subscribers are up, and the plant starts stepping
only when all are there. Children run in their own sessions, so a Ctrl-C reaches the launcher
alone, which then stops them in order: plant, explorer, learner, recorder (which drains the bus
and closes the MCAP file). No process outlives the launcher.

Supervisor (``supervise``; on by default for realtime runs): an explorer, learner or recorder
that dies (non-zero exit, or killed) is started again with the same config, at most
``supervise.max_restarts`` times per process within any ``supervise.window_s``; one more death
gives the run up (the others are stopped as on Ctrl-C, exit 1). Each death, restart (published
when the new process's liveliness token appears, with the downtime from the death) and giving
up is a ``ProcessEvent`` on ``launcher/process`` (so it is in the MCAP file), a line on stdout
and in the run's log; so is each service's first start (token up; time from the launch; log
only). A restarted recorder goes on in the run's next file (``<run>.1.mcap``, ...; read as one
by ``services/recordings.py``); the events of its death and restart are held until it is back,
so they are recorded too; what else was published meanwhile is not. A dead plant ends the run,
as without supervision.

External plant (``irl launch --external-plant``): every process but the plant is started; the
plant is a program of its own on the bus (docs/plant-protocol.md), seen only through its
liveliness token ``irl/<run>/alive/plant``. Its token's first appearance is its ``started``
event, and its disappearance ends the run as our own plant's exit does. Nothing restarts it (it
is not ours). Once the run's stop condition holds on its trial events, it has
``EXTERNAL_STOP_GRACE_S`` to leave before the others are stopped anyway.

Live view (``irl launch --live``: ``live.enabled``): the recorder serves it (``services/live.py``)
from what it records; the launcher only checks its ports are free before anything starts.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from irl.core.config import ConfigError, RunConfig
from irl.core.metrics import step_weighted_curve
from irl.messages import (
    PROCESSES,
    SERVICES,
    Header,
    LearnerStats,
    ProcessEvent,
    TrialEvent,
    alive_key,
)
from irl.services import starter
from irl.services.bus import Bus, Liveness, check_zenoh_configs, zenoh_config_source
from irl.services.process import RESTARTS_ENV, STACKS_SIGNAL, control_cpu
from irl.services.recorder import recording_path
from irl.services.starter import ServiceProcess

ORDER = SERVICES  # start order: recorder first, so that nothing goes unrecorded
# An external plant told the run's stop condition leaves right after its last trial's end
# event; one that goes on is not waited for longer than this before the others are stopped.
EXTERNAL_STOP_GRACE_S = 10.0
STACKS_WAIT_S = 1.0  # for a process that did not stop to write its stacks before its kill


@dataclass
class LaunchResult:
    recording: Path
    trials: int
    exit_codes: dict[str, int | None]
    interrupted: bool
    process_events: list[ProcessEvent]


def _spawn(name: str, config_path: Path, log_path: Path,
           restarts: int = 0) -> ServiceProcess | subprocess.Popen:
    """A service of the run, forked by the starter (``services/starter.py``), writing to the
    run's log; ``restarts``: the how-manieth restart of it this is (0: its first start), told to
    it through ``RESTARTS_ENV``."""
    return starter.start(name, config_path, log_path, os.environ | {RESTARTS_ENV: str(restarts)})


def _stop(proc: ServiceProcess | subprocess.Popen, timeout: float, log=None,
          name: str = "") -> int | None:
    """SIGTERM, then after ``timeout`` s SIGKILL; before the kill the process is asked for its
    threads' stacks (``STACKS_SIGNAL``: they go to the run's log) and the kill is noted there."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(STACKS_SIGNAL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(STACKS_WAIT_S)  # time to write them; it may also stop meanwhile
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
                if log is not None:
                    log.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} launcher {name} did not "
                              f"stop within {timeout:g} s of SIGTERM: killed; its threads' "
                              "stacks are above\n".encode())
                    log.flush()
    return proc.returncode


class Progress:
    """One line per finished trial: trial, step-weighted average of 10, updates/step, misses."""

    def __init__(self, cfg: RunConfig, out=sys.stdout, quiet: bool = False) -> None:
        self.cfg, self.out, self.quiet = cfg, out, quiet
        self.rewards: list[float] = []
        self.steps: list[int] = []
        self.stats: LearnerStats | None = None
        self.misses = 0
        self.t0 = time.monotonic()
        self.started: float | None = None  # monotonic time of the first trial's start
        self.plant_time = 0.0  # of the newest trial event

    def trial_end(self, ev: TrialEvent) -> None:
        self.rewards.append(ev.total_reward)
        self.steps.append(ev.steps)
        self.misses = ev.deadline_misses
        if self.quiet:
            return
        w = min(10, len(self.rewards))
        avg = step_weighted_curve(self.rewards[-w:], self.steps[-w:], w)[-1]
        st = self.stats
        upd = f"{st.updates:>5}/{st.owed:<5}" if st else "    -/-    "
        db = st.db_size if st else 0
        total = self.cfg.stop.trials
        of = f"/{total}" if total else ""
        print(f"trial {ev.trial + 1:>4}{of}  avg{w:<2} {avg:+.3f}  steps {ev.steps:>4} "
              f"({ev.reason:<12})  updates/step {upd}  db {db:>6}  "
              f"deadline misses {self.misses}  {time.monotonic() - self.t0:6.1f}s",
              file=self.out, flush=True)


class Supervisor:
    """Restarts dead services within the limit; records every death and restart."""

    def __init__(self, cfg: RunConfig, bus: Bus, progress: Progress, spawn, log,
                 quiet: bool) -> None:
        self.cfg, self.bus, self.progress, self.spawn, self.log = cfg, bus, progress, spawn, log
        self.on = cfg.supervise.on(cfg.clock)
        self.quiet = quiet
        self.live: Liveness = bus.watch_alive()
        self.restarts: dict[str, list[float]] = {}  # monotonic times of each process's restarts
        self.pending: dict[str, tuple[float, float]] = {}  # name -> (died at, respawned at)
        self.spawned: dict[str, float] = {}  # monotonic time of each restart's spawn
        self.events: list[ProcessEvent] = []
        self.t0 = time.monotonic()
        self.started: set[str] = set()
        self.external: set[str] = set()  # processes not ours: their first token is reported
        self.recorder_down = False  # between the recorder's death and its restart
        self.held: list[int] = []  # which of self.events came meanwhile: published once it is back

    def event(self, process: str, kind: str, **fields) -> None:
        fields = dict(process=process, kind=kind,
                      restart_count=len(self.restarts.get(process, [])), **fields)
        if process == "recorder" and kind == "died":
            self.recorder_down = True
        if self.recorder_down and not (process == "recorder" and kind == "restarted"):
            # Nobody records while the recorder is down: held until it is back (its restart
            # publishes them first, in order, as they happened), so the recording has them all.
            ev = ProcessEvent(run_id=self.cfg.run_id, seq=0, wall_time=time.time(),
                              plant_time=self.progress.plant_time, **fields)
            self.held.append(len(self.events))
        else:
            self.recorder_down = False
            for i in self.held:  # published now, as they were: the list keeps what went out
                h = self.events[i]
                self.events[i] = self.bus.publish(
                    "launcher/process", h.plant_time, wall_time=h.wall_time,
                    **h.model_dump(exclude=set(Header.model_fields)))
            self.held.clear()
            ev = self.bus.publish("launcher/process", self.progress.plant_time, **fields)
        self.events.append(ev)
        line = (f"supervisor: {process} {kind}"
                + (f", exit code {ev.exit_code}" if ev.exit_code is not None else "")
                + (f", down {ev.downtime_s:.2f} s" if ev.downtime_s is not None else "")
                + f" (restarts {ev.restart_count})")
        self.log.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} launcher {line}\n".encode())
        self.log.flush()
        if not self.quiet and kind != "started":
            print(line, flush=True)

    def check(self, procs: dict[str, ServiceProcess | subprocess.Popen]) -> None:
        """Called every loop: restart the dead, report the restarted once alive again."""
        self.live.poll()
        for name in (procs.keys() | self.external) - self.started:
            if name in self.live.alive:
                self.started.add(name)
                # An external plant may hold its token before we watch: its history sample
                # can come before t0 is set. Up before the launch is up at once.
                self.event(name, "started",
                           downtime_s=max(0.0, self.live.up_at[name] - self.t0))
        for name, p in procs.items():
            if name == "plant" or p.poll() is None:
                continue
            code = p.returncode
            sup = self.cfg.supervise
            if not (self.on and name in sup.processes and code != 0):
                raise RuntimeError(f"{name} exited with {code}")
            now = time.monotonic()
            died = now
            lost = self.live.lost_at.get(name)
            if lost is not None and lost > self.spawned.get(name, 0.0):
                died = min(died, lost)  # the token went first: a closer time of death
            self.event(name, "died", exit_code=code)
            times = self.restarts.setdefault(name, [])
            if len([t for t in times if now - t < sup.window_s]) >= sup.max_restarts:
                self.event(name, "gave_up", exit_code=code)
                raise RuntimeError(f"{name} exited with {code}; gave up after "
                                   f"{sup.max_restarts} restarts within {sup.window_s:g} s")
            times.append(now)
            procs[name] = self.spawn(name, len(times))
            self.spawned[name] = time.monotonic()
            self.pending[name] = (died, self.spawned[name])
        for name, (died, spawned) in list(self.pending.items()):
            up = self.live.up_at.get(name)
            if up is not None and up > spawned and name in self.live.alive:
                del self.pending[name]
                self.event(name, "restarted", downtime_s=up - died)


def _interrupt(_sig, _frame) -> None:
    raise KeyboardInterrupt


def _wait_quiet(progress: Progress, trials, stats, run_id: str, quiet_s=0.5, max_s=10.0):
    """After the plant's exit: let the last transitions be learned and published."""
    t_end = time.monotonic() + max_s
    last = time.monotonic()
    while time.monotonic() < min(t_end, last + quiet_s):
        if stats.q.qsize() or trials.q.qsize():
            last = time.monotonic()
        _pump(progress, trials, stats, run_id, timeout=0.05)


class ExternalPlant:
    """The plant of ``--external-plant``, seen through its liveliness token alone (from the
    supervisor's watcher): up once the token has appeared, done once it has gone, or once the
    run's stop condition has held on its trial events for ``EXTERNAL_STOP_GRACE_S``."""

    def __init__(self, cfg: RunConfig, live: Liveness, timeout: float | None,
                 note: Callable[[str], None]) -> None:
        self.cfg, self.live, self.timeout, self.note = cfg, live, timeout, note
        self.key = alive_key(cfg.run_id, "plant")
        self.since = time.monotonic()
        self.up = False
        self.left = False  # its token came and went: the plant ended the run
        self.ends = 0  # trial ends the stop condition has been applied to
        self.stop_at: float | None = None  # the stop condition held: the plant leaves by then

    def waiting_line(self) -> str:
        z, where = self.cfg.zenoh, ""
        if zenoh_config_source(self.cfg, "plant") is None:  # the embedded mesh: its port
            where = f", its Zenoh peer on tcp/{z.host}:{z.base_port + PROCESSES.index('plant')}"
        limit = f", giving up after {self.timeout:g} s" if self.timeout is not None else ""
        return f"waiting for an external plant on {self.key}{where} (Ctrl-C to stop{limit})"

    def running(self, progress: Progress) -> bool:
        self.live.poll()
        now = time.monotonic()
        if "plant" in self.live.up_at and not self.up:  # up_at: also a token already gone
            self.up = True
            self.note(f"external plant up after {now - self.since:.1f} s")
        if self.up and "plant" not in self.live.alive:
            self.left = True
            self.note("external plant left (its liveliness token is gone): the run is over")
            return False
        if not self.up and self.timeout is not None and now - self.since > self.timeout:
            raise RuntimeError(f"no external plant came up on {self.key} within "
                               f"{self.timeout:g} s")
        # The rule our own plant applies, to every trial's end once and in order (StopConfig
        # remembers the trial at which the average was first reached).
        while self.stop_at is None and self.ends < len(progress.rewards):
            self.ends += 1
            if self.cfg.stop.reached(progress.rewards[:self.ends], progress.steps[:self.ends]):
                self.stop_at = now + EXTERNAL_STOP_GRACE_S
        if self.stop_at is not None and now >= self.stop_at:
            self.note(f"the run's stop condition holds and the external plant is still up "
                      f"after {EXTERNAL_STOP_GRACE_S:g} s: stopping the run")
            return False
        return True


def launch(cfg: RunConfig, *, quiet: bool = False, external_plant: bool = False,
           plant_timeout: float | None = None) -> LaunchResult:
    """Run ``cfg`` to its end; with ``external_plant`` every process but the plant, waiting
    ``plant_timeout`` seconds at most (None: until interrupted) for a plant of its own."""
    # A missing or bad Zenoh config file stops us before any process; an external plant's
    # Zenoh config is its own business.
    check_zenoh_configs(cfg, [p for p in PROCESSES if not (external_plant and p == "plant")])
    if cfg.clock == "realtime":  # the CPU the control processes are pinned to, recorded
        cfg = cfg.model_copy(update={"control_cpu": control_cpu(cfg.control_cpu)})
        if cfg.control_cpu is not None and cfg.control_cpu not in (
                cpus := os.sched_getaffinity(0)):
            raise ConfigError(f"control_cpu {cfg.control_cpu}: not a CPU this run may use "
                              f"({', '.join(map(str, sorted(cpus)))})")
    if cfg.live.enabled:
        from irl.services.live import check_ports

        check_ports(cfg.live.host, cfg.live.port, cfg.live.web_port)
    rec_dir = Path(cfg.recordings_dir)
    rec_dir.mkdir(parents=True, exist_ok=True)
    from irl.services.store import reset

    reset(cfg)  # a fresh run: a learner store on disk from now on means a restarted learner
    config_path = rec_dir / f"{cfg.run_id}.config.json"
    config_path.write_text(cfg.model_dump_json(indent=2))
    log_path = rec_dir / f"{cfg.run_id}.log"
    procs: dict[str, ServiceProcess | subprocess.Popen] = {}
    progress = Progress(cfg, quiet=quiet)
    interrupted = False
    for sig in (signal.SIGTERM, signal.SIGHUP):  # stop the run as Ctrl-C does
        signal.signal(sig, _interrupt)
    bus = Bus(cfg, "launcher")
    trials = bus.subscribe("plant/trial")
    stats = bus.subscribe("learner/stats")
    if not quiet:
        print(f"run {cfg.run_id}: {cfg.plant.name} / {cfg.algorithm.name} / {cfg.clock}, "
              f"seed {cfg.seed}; logs in {log_path}", flush=True)
    if cfg.live.enabled and not quiet:
        lc = cfg.live
        print(f"live view: Foxglove on ws://{lc.host}:{lc.port} (layout "
              "deploy/foxglove/irl.json)"
              + (f", the page on http://{lc.host}:{lc.web_port}/" if lc.web_port else ""),
              flush=True)
    sup = None
    plant: ExternalPlant | None = None
    try:
        with open(log_path, "ab") as log:

            def note(line: str) -> None:
                log.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} launcher {line}\n".encode())
                log.flush()
                if not quiet:
                    print(line, flush=True)

            sup = Supervisor(cfg, bus, progress,
                             lambda n, restarts=0: _spawn(n, config_path, log_path, restarts),
                             log,
                             quiet)
            procs["recorder"] = _spawn("recorder", config_path, log_path)
            if not bus.wait_alive(["recorder"], timeout=30):
                raise RuntimeError(f"recorder did not start; see {log_path}")
            for name in ORDER[1:]:
                if not (external_plant and name == "plant"):
                    procs[name] = _spawn(name, config_path, log_path)
            if external_plant:
                sup.external.add("plant")  # its first token is a started event, as ours
                plant = ExternalPlant(cfg, sup.live, plant_timeout, note)
                note(plant.waiting_line())
            t_end = None  # --duration counts from the plant's first state, not from start-up
            while plant.running(progress) if plant else procs["plant"].poll() is None:
                try:
                    sup.check(procs)
                except RuntimeError as e:
                    raise RuntimeError(f"{e}; see {log_path}") from None
                if t_end is None and progress.started and cfg.stop.duration_s:
                    t_end = progress.started + cfg.stop.duration_s
                if t_end is not None and time.monotonic() >= t_end:
                    break
                _pump(progress, trials, stats, cfg.run_id, timeout=0.05)
    except KeyboardInterrupt:
        interrupted = True
        if not quiet:
            print("\ninterrupted: stopping the run", flush=True)
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut this short
        codes = {}
        with open(log_path, "ab") as log:
            for name in reversed(ORDER):  # plant first, recorder last
                if name in procs:
                    codes[name] = _stop(procs[name], 15 if name == "recorder" else 10, log, name)
                # After the plant's end, the last transitions learned; not after an interrupt
                # of an external plant still stepping (its stream would keep the bus busy).
                if name == "plant" and (name in procs or (plant is not None and plant.left)):
                    _wait_quiet(progress, trials, stats, cfg.run_id)
        _pump(progress, trials, stats, cfg.run_id, timeout=0)
        bus.close()
        signal.signal(signal.SIGINT, signal.default_int_handler)
    failed = {n: c for n, c in codes.items() if c not in (0, None)}
    path = recording_path(cfg)
    if failed and not interrupted:
        raise RuntimeError(f"processes failed: {failed}; see {log_path}")
    if not quiet:
        print(f"recording {path}", flush=True)
    return LaunchResult(path, len(progress.rewards), codes, interrupted,
                        sup.events if sup else [])


def _pump(progress: Progress, trials, stats, run_id: str, timeout: float) -> None:
    while (item := stats.get_raw(0)) is not None:  # only the newest statistics matter
        progress.stats = stats.decode(item[1], LearnerStats, run_id) or progress.stats
    ev = trials.get(TrialEvent, run_id, timeout=timeout)
    while ev is not None:
        progress.plant_time = max(progress.plant_time, ev.plant_time)
        if ev.kind == "end":
            progress.trial_end(ev)
        elif progress.started is None:
            progress.started = time.monotonic()
        ev = trials.get(TrialEvent, run_id, timeout=0)
