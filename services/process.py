"""Process-level helpers: stop on SIGINT/SIGTERM, logging, loading a config file."""

from __future__ import annotations

import faulthandler
import gc
import logging
import os
import signal
import sys
import time
from pathlib import Path

from pydantic import ValidationError

from irl.core.config import ConfigError, RunConfig, error_line

# The supervisor tells a process it restarts which restart it is (1, 2, ...): the explorer
# derives a fresh random stream from it (irl.core.seeding.explorer_seed).
RESTARTS_ENV = "IRL_RESTART_COUNT"
# A process that does not stop when told is sent this before it is killed: it writes every
# thread's Python stack to its stderr (the run's log), so a hang leaves its place behind.
STACKS_SIGNAL = signal.SIGUSR1
# The plant's log line when its clock starts (its peers are up): what the tools and tests that
# act on a running run (kill a service, hold it in a cgroup, sample its CPU) wait for.
STEPPING = "all peers alive: stepping"


# The signals that ask a service to stop (the launcher's SIGTERM, a terminal's Ctrl-C).
STOP_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM})


class StopFlag:
    """Set by SIGINT/SIGTERM, or when the process that started us is gone (so a service never
    outlives a launcher that was killed outright).

    The two signals are blocked in the thread that makes the flag (the service's main thread)
    and in every thread started after it (Zenoh's, torch's inherit the mask), so they stay
    pending and ``__call__`` reads them with ``sigpending``: a stop signal never interrupts a
    wait. Interrupted, CPython 3.11's ``queue.SimpleQueue.get(timeout=...)`` (our inboxes)
    waits forever when the handler returns after the wait's deadline: it takes the negative
    time left for "no timeout" (reproduced in tests/test_process.py). That was the rare
    service that did not stop within 10 s of SIGTERM in CI (its main thread still in
    ``Inbox.get_raw``, the flag set, never read again). A thread started before the flag
    still takes the signals; for it the handler stays, and it runs in the main thread after
    its wait returns, never inside it."""

    def __init__(self) -> None:
        self.set = False
        self.at: float | None = None  # when it was set (monotonic)
        self._told = False
        self._parent = os.getppid()
        for sig in STOP_SIGNALS:
            signal.signal(sig, self._on_signal)
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)

    def _on_signal(self, _sig, _frame) -> None:
        self.set = True
        self.at = self.at or time.monotonic()

    def __call__(self) -> bool:
        if not self.set and (not STOP_SIGNALS.isdisjoint(signal.sigpending())
                             or os.getppid() != self._parent):
            self.set, self.at = True, time.monotonic()
        return self.set

    def overdue(self, seconds: float) -> bool:
        """True once, when a loop still runs ``seconds`` after the stop: for a line in the log
        that says what keeps it (a stop that never comes shows as no line at all)."""
        if self._told or self.at is None or time.monotonic() - self.at < seconds:
            return False
        self._told = True
        return True


def control_cpu(setting: int | str | None) -> int | None:
    """The CPU ``control_cpu`` names: 'auto' is the lowest this process may use."""
    if setting == "auto":
        return min(os.sched_getaffinity(0))
    return None if setting is None else int(setting)


def raise_priority(log: logging.Logger, increment: int = -10, *, fifo: bool = False,
                   cpu: int | str | None = None) -> None:
    """Realtime control processes ask for a higher CPU priority: ``nice`` ``increment``, or
    with ``fifo`` the real-time policy SCHED_FIFO at priority ``-increment``, and with ``cpu``
    (a ``control_cpu`` setting) to run on that CPU alone, all before the Zenoh session, so that
    its threads inherit them (the kernel's RT throttling keeps 5 % of a core for everyone
    else). Without the right to (not root, no CAP_SYS_NICE) they say so and run at the normal
    priority."""
    if (cpu := control_cpu(cpu)) is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except OSError as e:  # the launcher checks the CPU; an external plant's host may not
            log.warning("could not pin to CPU %d (%s): not pinned", cpu, e.strerror or e)
    try:
        if fifo:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(-increment))
        else:
            os.nice(increment)
    except PermissionError:
        log.warning("could not raise CPU priority (%s): running at the default",
                    "SCHED_FIFO" if fifo else f"nice {increment}")


class GcPauses:
    """Keeps the garbage collector off the control path: ``freeze`` collects once and moves
    every object alive (the imported modules and their machinery: about 210 000 objects once
    the services' modules are imported) into the permanent generation, so a later full
    collection scans only what the loop itself keeps. Without it a full collection of that heap
    takes 20-65 ms here, two to six 10 ms control periods. Measured, the loops allocate so
    little that no collection runs in them at all (the log line at the end says how many did,
    and the longest), so this is insurance for a loop that keeps more, not a figure of
    ``docs/benchmarks.md``."""

    def __init__(self) -> None:
        self.count, self.longest, self._t0 = 0, 0.0, 0.0

    def freeze(self) -> GcPauses:
        gc.collect()
        gc.freeze()
        gc.callbacks.append(self._on_gc)
        return self

    def _on_gc(self, phase: str, _info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter()
        else:
            self.count += 1
            self.longest = max(self.longest, time.perf_counter() - self._t0)

    def __str__(self) -> str:
        return (f"{self.count} garbage collections after the heap was frozen, the longest "
                f"{self.longest * 1e3:.2f} ms")


class Fsync:
    """The fsync policy of one file (``persist.fsync_period_s``, ``record.fsync_period_s``):
    what was written to it reaches the disk within ``period_s`` (0: at every write; None:
    never, the OS's own write-back). A write only marks the file dirty; ``due`` (called at
    each write and from the owner's loop, at most ``poll_s`` apart) fsyncs once the oldest
    unsynced write is ``period_s`` old. So a power cut loses at most the writes of the last
    ``period_s`` plus one loop and one fsync, on top of what the owner had not yet written
    (the recorder's chunk in progress); ``str`` says what was measured, for the stop's log."""

    def __init__(self, f, period_s: float | None) -> None:
        self.f, self.period_s = f, period_s
        self.dirty_since: float | None = None  # monotonic time of the oldest unsynced write
        self.count, self.longest_wait, self.longest_sync = 0, 0.0, 0.0
        self.total_sync = 0.0

    def written(self) -> None:
        if self.period_s is not None and self.dirty_since is None:
            self.dirty_since = time.monotonic()
        self.due()

    def due(self, *, force: bool = False) -> None:
        if self.dirty_since is None:
            return
        now = time.monotonic()
        if force or now - self.dirty_since >= self.period_s:
            self.f.flush()
            os.fsync(self.f.fileno())
            done = time.monotonic()
            self.count += 1
            self.longest_wait = max(self.longest_wait, done - self.dirty_since)
            self.longest_sync = max(self.longest_sync, done - now)
            self.total_sync += done - now
            self.dirty_since = None

    def __str__(self) -> str:
        if self.period_s is None:
            return "no fsync (fsync_period_s unset): a power cut loses what the OS had not written"
        mean = self.total_sync / self.count if self.count else 0.0
        return (f"{self.count} fsyncs every {self.period_s:g} s at most; a write waited at "
                f"most {self.longest_wait:.3f} s for its fsync; an fsync took "
                f"{mean * 1e3:.2f} ms on average, at most {self.longest_sync * 1e3:.2f} ms")


def service_pids(tag: str) -> dict[str, list[int]]:
    """The running service processes (``python -m irl.services NAME --config FILE``) whose
    command line mentions ``tag`` (a run's recordings folder, say), by service name: for the
    tools and tests that watch or kill a run's processes from outside."""
    from irl.messages import SERVICES

    out: dict[str, list[int]] = {}
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            line = (p / "cmdline").read_bytes().decode(errors="replace")
        except OSError:
            continue
        # A fresh interpreter's arguments are NUL-separated; a forked service's title
        # (services/starter.py) is the same command line as one string.
        args = line.replace("\0", " ").split()
        name = next((a for a in args if a in SERVICES), None)
        if name is not None and "irl.services" in args and tag in line:
            out.setdefault(name, []).append(int(p.name))
    return out


def is_stepping(log: Path) -> bool:
    """Whether a run's log (``<recordings>/<run_id>.log``) shows the plant stepping."""
    try:
        return STEPPING in log.read_text(errors="replace")
    except FileNotFoundError:
        return False


def wait_stepping(log: Path, timeout_s: float = 120.0, poll_s: float = 0.05) -> None:
    """Block until the run's plant steps (``is_stepping``); TimeoutError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while not is_stepping(log):
        if time.monotonic() > deadline:
            raise TimeoutError(f"{log}: the plant did not start stepping in {timeout_s:g} s")
        time.sleep(poll_s)


def setup_logging(process: str) -> logging.Logger:
    logging.basicConfig(
        level=logging.INFO, stream=sys.stderr,
        format=f"%(asctime)s {process:>8} %(levelname)s %(message)s",
    )
    return logging.getLogger(process)


def load_run_config(path: str | Path) -> RunConfig:
    """The run's config JSON as the launcher writes it; ConfigError (one line) if it is
    missing or invalid."""
    try:
        return RunConfig.model_validate_json(Path(path).read_text())
    except OSError as e:
        raise ConfigError(f"--config: cannot read {path}: {e.strerror}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"--config {path}: not a config JSON (not UTF-8 text)") from None
    except ValidationError as e:
        raise ConfigError(f"--config {path}: {error_line(e)}") from None


def watch_for_stacks() -> None:
    """Write every thread's stack to stderr at ``STACKS_SIGNAL``, from C: it works while the
    main thread is stuck, even holding the GIL. Ignored before and after (faulthandler puts
    back the handler it found when the interpreter finalises): the signal asks for stacks and
    never kills, so a process slow in its last teardown is not ended by it (its default
    action) with its work done."""
    signal.signal(STACKS_SIGNAL, signal.SIG_IGN)
    faulthandler.register(STACKS_SIGNAL, all_threads=True)


def run_service(name: str, cfg: RunConfig) -> None:
    """Run process ``name`` (one of ``irl.messages.SERVICES``) of the run ``cfg`` until it
    stops."""
    watch_for_stacks()  # first: a stacks signal during start-up must not kill either
    import importlib

    from irl.services.bus import check_zenoh_configs

    check_zenoh_configs(cfg, [name])
    importlib.import_module(f"irl.services.{name}").run(cfg)
