"""How the launcher starts a run's service processes: forked from a warm starter process that
has imported them once, instead of a fresh interpreter each.

A fresh ``python -m irl.services NAME`` spends 0.8-3.0 s of CPU importing (torch, numba,
pydantic's models, Zenoh; docs/benchmarks.md, "Starting a run"), some 7 s a run for its four
processes, again at every restart, and more than the run itself on a short lockstep run. The
standard library's ``forkserver`` start method keeps one such process per launcher: started
once (a fresh interpreter, so nothing of the launcher's own Zenoh session is in it), it imports
``PRELOAD`` and forks a child per service. Nothing in it opens a Zenoh session or starts
threads beyond numpy's BLAS pool, which is fork-safe; every child opens its own session after
the fork, as the notes on Zenoh and ``fork`` require.

A child is what ``python -m irl.services NAME --config FILE`` would be (``services/__main__``
runs the same ``main``): its own session (``setsid``, so a Ctrl-C reaches the launcher alone;
the starter has one of its own too, ``services/starter_session.py``), the run's log as its
stdout and stderr, the launcher's working folder and environment at the time of the start
(not the starter's, which are those of its own start), that command line as its ``sys.argv``
and as its title (``setproctitle``: ``ps`` and ``process.service_pids`` see it as before). What
a library reads from the environment once, when it is loaded (OpenBLAS's and numba's settings,
the hash seed), is the starter's: set those before the launcher starts, not between runs.

A service stops when its parent goes (``process.StopFlag``), here the starter, which leaves
when its launcher does: a launcher killed outright still leaves no service behind.

The starter keeps the code as it was when it started: a long-lived process that launches run
after run (a notebook, say) and whose checkout changes meanwhile starts the old code until it
restarts.

``ServiceProcess`` is the part of ``subprocess.Popen`` the launcher and the supervisor use.
``IRL_FRESH_INTERPRETERS=1`` in the environment starts each service as a fresh interpreter
again (``subprocess``), the reference this fast path is tested against (tests/test_starter.py).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import select
import signal
import subprocess
import sys
import threading
import time
from multiprocessing import forkserver, popen_forkserver, spawn
from pathlib import Path

import setproctitle

# What a service imports, so that the children find it imported. Each service imports its own
# module only once started (process.run_service); these are their modules. First, the
# starter's own session.
PRELOAD = ["irl.services.starter_session", "irl.services.starter", "irl.services.recorder",
           "irl.services.learner", "irl.services.explorer", "irl.services.plant"]
FRESH_ENV = "IRL_FRESH_INTERPRETERS"

_preloaded = False
_launching = threading.Lock()


class _Popen(popen_forkserver.Popen):
    """The forkserver's child, without the launcher's main module: multiprocessing would import
    that again in the child (so that a target defined there is found), which runs a script that
    called ``launch`` without the ``__main__`` guard a second time, and fails for ``python -``.
    The target is in this module, so the child needs none of it."""

    def _launch(self, process_obj) -> None:
        with _launching:
            prepared = spawn.get_preparation_data

            def without_main(name: str) -> dict:
                data = prepared(name)
                data.pop("init_main_from_name", None)
                data.pop("init_main_from_path", None)
                return data

            spawn.get_preparation_data = without_main
            try:
                super()._launch(process_obj)
            finally:
                spawn.get_preparation_data = prepared


class _Forked(mp.context.ForkServerProcess):
    @staticmethod
    def _Popen(process_obj) -> _Popen:
        global _preloaded
        if not _preloaded:
            forkserver.set_forkserver_preload(PRELOAD)
            _preloaded = True
        return _Popen(process_obj)


def command_line(name: str, config_path: Path | str) -> list[str]:
    """A service's command line, as run in a fresh interpreter and as its title when forked."""
    return [sys.executable, "-m", "irl.services", name, "--config", str(config_path)]


class ServiceProcess:
    """A service process forked by the starter, with ``subprocess.Popen``'s ``pid``,
    ``returncode``, ``poll``, ``wait``, ``send_signal``, ``terminate`` and ``kill``.

    The service is the starter's child, not ours: its exit status comes from the starter. Its
    liveness comes from a pidfd of our own, so that a starter killed on its own (which reports
    every child as ended, status 255) does not make a running service look dead, which the
    supervisor would start a second time; signals go through the pidfd too, never to a reused
    pid. A service whose starter died reports 255 once it has ended: its status is lost."""

    def __init__(self, process: mp.Process) -> None:
        self._process = process
        self.pid: int = process.pid  # type: ignore[assignment]  # set: started
        try:
            self._pidfd: int | None = os.pidfd_open(self.pid)
        except ProcessLookupError:  # ended and reaped already
            self._pidfd = None
        self._code: int | None = None

    def _ended(self, timeout: float | None = 0.0) -> bool:
        """Whether the process has ended, waiting up to ``timeout`` s (None: for ever)."""
        if self._pidfd is None:
            return True
        waiting = select.poll()  # not select(): a pidfd may be numbered past FD_SETSIZE
        waiting.register(self._pidfd, select.POLLIN)
        if not waiting.poll(None if timeout is None else 1e3 * timeout):
            return False
        os.close(self._pidfd)
        self._pidfd = None
        return True

    @property
    def returncode(self) -> int | None:
        """The exit status once it has ended (``-N``: killed by signal N), else None."""
        return self.poll()

    def poll(self) -> int | None:
        if self._code is None and self._process.exitcode is not None and self._ended():
            self._code = self._process.exitcode
        return self._code

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        self._process.join(timeout)
        left = None if deadline is None else max(0.0, deadline - time.monotonic())
        if self._process.exitcode is None or not self._ended(left):
            raise subprocess.TimeoutExpired(command_line("?", "?"), timeout or 0.0)
        return self.poll()  # type: ignore[return-value]  # ended

    def send_signal(self, sig: int) -> None:
        if self._pidfd is not None:
            with contextlib.suppress(ProcessLookupError):
                signal.pidfd_send_signal(self._pidfd, sig)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def __del__(self) -> None:
        if getattr(self, "_pidfd", None) is not None:
            os.close(self._pidfd)


def start(name: str, config_path: Path, log_path: Path,
          env: dict[str, str]) -> ServiceProcess | subprocess.Popen:
    """Start service ``name`` of the run whose config is at ``config_path``, writing to the run's
    log at ``log_path``, with ``env`` as its environment."""
    if os.environ.get(FRESH_ENV, "") not in ("", "0"):
        with open(log_path, "ab") as log:
            return subprocess.Popen(command_line(name, config_path), stdout=log, stderr=log,
                                    stdin=subprocess.DEVNULL, start_new_session=True, env=env)
    p = _Forked(target=_child, name=name,
                args=(name, str(config_path), str(log_path), env, os.getcwd()))
    p.start()
    # Not one of the children multiprocessing joins at this interpreter's exit: a service stops
    # when the starter goes, which is after that exit, so a service left running (a launcher
    # whose stop was cut short) would hold the exit for ever. Popen's children were not waited
    # for either.
    mp.process._children.discard(p)
    return ServiceProcess(p)


def _child(name: str, config_path: str, log_path: str, env: dict[str, str], cwd: str) -> None:
    """In the forked child: become what ``python -m irl.services NAME --config FILE`` is, and run
    it (``services/__main__.main``)."""
    os.setsid()
    # multiprocessing hands every child the launcher's end of the pipe by which the starter
    # sees its launcher go: held here, a launcher killed outright would leave the starter, and
    # so the services (which stop when their parent goes), running for ever.
    fs = forkserver._forkserver
    if fs._forkserver_alive_fd is not None:
        os.close(fs._forkserver_alive_fd)
    fs._forkserver_alive_fd = fs._forkserver_address = fs._forkserver_pid = None
    fd = os.open(log_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    null = os.open(os.devnull, os.O_RDONLY)
    os.dup2(null, 0)
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    os.close(null)
    # Python's streams over the new descriptors: multiprocessing has set sys.stdin to devnull,
    # and stdout and stderr still carry what the starter may have buffered for its own.
    sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115 - the process's own
    sys.stderr = open(2, "w", buffering=1, closefd=False,  # noqa: SIM115
                      errors="backslashreplace")
    sys.argv = [str(Path(__file__).with_name("__main__.py")), name, "--config", config_path]
    # The title first: setproctitle finds the room for it beside the environment's strings,
    # which must not have been changed yet.
    setproctitle.setproctitle(" ".join(command_line(name, config_path)))
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(env)
    from irl.services.__main__ import main

    main(name, config_path)
