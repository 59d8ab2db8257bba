"""``irl launch``: the four processes on one host, progress, clean stop; returns the recording.

Start order: recorder (so nothing goes unrecorded), learner, explorer, plant; each announces
itself with a Zenoh liveliness token once its subscribers are up, and the plant starts stepping
only when all are there. Children run in their own sessions, so a Ctrl-C reaches the launcher
alone, which then stops them in order: plant, explorer, learner, recorder (which drains the bus
and closes the MCAP file). No process outlives the launcher.

Supervisor (``supervise``; on by default for realtime runs): an explorer or learner that dies
(non-zero exit, or killed) is started again with the same config, at most
``supervise.max_restarts`` times per process within any ``supervise.window_s``; one more death
gives the run up (the others are stopped as on Ctrl-C, exit 1). Each death, restart (published
when the new process's liveliness token appears, with the downtime from the death) and giving
up is a ``ProcessEvent`` on ``launcher/process`` (so it is in the MCAP file), a line on stdout
and in the run's log; so is each service's first start (token up; time from the launch; log
only). A dead plant or recorder ends the run, as without supervision.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from irl.core.config import RunConfig
from irl.core.metrics import step_weighted_curve
from irl.messages import SERVICES, LearnerStats, ProcessEvent, TrialEvent
from irl.services.bus import Bus, Liveness, check_zenoh_configs
from irl.services.recorder import recording_path

ORDER = SERVICES  # start order: recorder first, so that nothing goes unrecorded


@dataclass
class LaunchResult:
    recording: Path
    trials: int
    exit_codes: dict[str, int | None]
    interrupted: bool
    process_events: list[ProcessEvent]


def _spawn(name: str, config_path: Path, log) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "irl.services", name, "--config", str(config_path)],
        stdout=log, stderr=log, stdin=subprocess.DEVNULL, start_new_session=True,
    )


def _stop(proc: subprocess.Popen, timeout: float) -> int | None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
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

    def event(self, process: str, kind: str, **fields) -> None:
        ev = self.bus.publish("launcher/process", self.progress.plant_time, process=process,
                              kind=kind, restart_count=len(self.restarts.get(process, [])),
                              **fields)
        self.events.append(ev)
        line = (f"supervisor: {process} {kind}"
                + (f", exit code {ev.exit_code}" if ev.exit_code is not None else "")
                + (f", down {ev.downtime_s:.2f} s" if ev.downtime_s is not None else "")
                + f" (restarts {ev.restart_count})")
        self.log.write(f"{time.strftime('%Y-%m-%d %H:%M:%S')} launcher {line}\n".encode())
        self.log.flush()
        if not self.quiet and kind != "started":
            print(line, flush=True)

    def check(self, procs: dict[str, subprocess.Popen]) -> None:
        """Called every loop: restart the dead, report the restarted once alive again."""
        self.live.poll()
        for name in procs.keys() - self.started:
            if name in self.live.alive:
                self.started.add(name)
                self.event(name, "started", downtime_s=self.live.up_at[name] - self.t0)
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
            procs[name] = self.spawn(name)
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


def launch(cfg: RunConfig, *, quiet: bool = False) -> LaunchResult:
    check_zenoh_configs(cfg)  # a missing or bad Zenoh config file stops us before any process
    rec_dir = Path(cfg.recordings_dir)
    rec_dir.mkdir(parents=True, exist_ok=True)
    from irl.services.store import reset

    reset(cfg)  # a fresh run: a learner store on disk from now on means a restarted learner
    config_path = rec_dir / f"{cfg.run_id}.config.json"
    config_path.write_text(cfg.model_dump_json(indent=2))
    log_path = rec_dir / f"{cfg.run_id}.log"
    procs: dict[str, subprocess.Popen] = {}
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
    sup = None
    try:
        with open(log_path, "ab") as log:
            sup = Supervisor(cfg, bus, progress, lambda n: _spawn(n, config_path, log), log,
                             quiet)
            procs["recorder"] = _spawn("recorder", config_path, log)
            if not bus.wait_alive(["recorder"], timeout=30):
                raise RuntimeError(f"recorder did not start; see {log_path}")
            for name in ORDER[1:]:
                procs[name] = _spawn(name, config_path, log)
            t_end = None  # --duration counts from the plant's first state, not from start-up
            while procs["plant"].poll() is None:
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
        for name in reversed(ORDER):  # plant first, recorder last
            if name in procs:
                codes[name] = _stop(procs[name], timeout=15 if name == "recorder" else 10)
                if name == "plant":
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
