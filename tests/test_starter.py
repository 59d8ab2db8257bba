"""services/starter.py: the run's services forked from a warm starter are what fresh
``python -m irl.services NAME`` interpreters are (the reference, ``IRL_FRESH_INTERPRETERS``),
bit for bit in a lockstep run, and look and stop as they did from outside."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest

from irl.services import starter
from irl.services.bus import Bus
from irl.services.launcher import launch
from irl.services.process import service_pids
from irl.services.recordings import iter_messages
from tests.conftest import launch_config
from tests.test_pipeline import as_tuples, transitions


def _run(tmp_path, run_id: str):
    cfg = launch_config(tmp_path, run_id, **{"stop.trials": 4, "seed": 11})
    res = launch(cfg, quiet=True)
    assert res.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    weights = [m for _t, m in iter_messages(res.recording, {"learner/weights"})]
    return as_tuples(transitions(res.recording)), weights[-1].weights


def test_a_forked_run_equals_a_run_of_fresh_interpreters(tmp_path, monkeypatch):
    monkeypatch.delenv(starter.FRESH_ENV, raising=False)
    forked = _run(tmp_path, "forked")
    monkeypatch.setenv(starter.FRESH_ENV, "1")
    fresh = _run(tmp_path, "fresh")
    assert len(forked[0]) > 0
    assert forked == fresh


def test_a_forked_service_shows_its_command_line_and_gets_the_launchers_environment(
        tmp_path, monkeypatch):
    """Seen from outside: its command line as the title (``service_pids`` finds it), its own
    session, the launcher's working folder; inside: the environment given at its start, not
    the starter's (``IRL_PROFILE`` there leaves its profile); SIGTERM stops it with exit 0."""
    cfg = launch_config(tmp_path, "title")
    conf = tmp_path / "title.config.json"
    conf.write_text(cfg.model_dump_json())
    monkeypatch.chdir(tmp_path)
    bus = Bus(cfg, "launcher")
    try:
        proc = starter.start("recorder", conf, tmp_path / "title.log",
                             os.environ | {"IRL_PROFILE": str(tmp_path / "prof")})
        assert isinstance(proc, starter.ServiceProcess)
        assert bus.wait_alive(["recorder"], timeout=30), (tmp_path / "title.log").read_text()
        assert service_pids(str(conf)) == {"recorder": [proc.pid]}
        cmdline = (f"/proc/{proc.pid}/cmdline")
        with open(cmdline, "rb") as f:
            assert f" -m irl.services recorder --config {conf}".encode() in f.read()
        assert os.getsid(proc.pid) == proc.pid
        assert os.readlink(f"/proc/{proc.pid}/cwd") == str(tmp_path)
        assert proc.poll() is None
        with pytest.raises(subprocess.TimeoutExpired):
            proc.wait(0.05)
        proc.terminate()
        assert proc.wait(30) == 0 and proc.returncode == 0
    finally:
        bus.close()
    assert (tmp_path / "prof" / "recorder.prof").stat().st_size > 0
    assert "recording to" in (tmp_path / "title.log").read_text()


def test_a_forked_service_killed_or_failing_has_popens_exit_status(tmp_path):
    killed = starter.start("plant", tmp_path / "absent.config.json", tmp_path / "a.log",
                           dict(os.environ))
    bad = killed.wait(60)  # no such config: the one-line error in the log, exit 1
    assert bad == 1 and "--config: cannot read" in (tmp_path / "a.log").read_text()
    cfg = launch_config(tmp_path, "kill")
    conf = tmp_path / "kill.config.json"
    conf.write_text(cfg.model_dump_json())
    proc = starter.start("recorder", conf, tmp_path / "kill.log", dict(os.environ))
    time.sleep(0.5)
    proc.kill()
    assert proc.wait(30) == -signal.SIGKILL
    proc.kill()  # a second kill of an ended process is nothing, as Popen's


def _ended(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"  # a zombie not yet reaped
    except FileNotFoundError:
        return True


def test_a_starter_killed_alone_stops_its_services_each_reported_once_ended(tmp_path):
    """A service stops when its parent goes (process.StopFlag), which for a forked one is the
    starter: killed alone, as a killed launcher takes it along, it reports every child ended
    at once (status 255). Each must be reported ended only once it has, so that the supervisor
    never starts a second recorder beside one still finishing its file; the file is finished;
    the next start gets a new starter."""
    from multiprocessing import forkserver

    cfg = launch_config(tmp_path, "orphan")
    conf = tmp_path / "orphan.config.json"
    conf.write_text(cfg.model_dump_json())
    bus = Bus(cfg, "launcher")
    try:
        proc = starter.start("recorder", conf, tmp_path / "orphan.log", dict(os.environ))
        assert bus.wait_alive(["recorder"], timeout=30)
        os.kill(forkserver._forkserver._forkserver_pid, signal.SIGKILL)
        deadline = time.monotonic() + 30
        while proc.poll() is None:
            assert time.monotonic() < deadline, "the recorder did not stop"
            time.sleep(0.001)
        assert _ended(proc.pid)  # not before
        assert proc.returncode == 255 and proc.wait(0) == 255  # its status went with the starter
    finally:
        bus.close()
    assert "wrote" in (tmp_path / "orphan.log").read_text()
    assert (tmp_path / "orphan.mcap").read_bytes().endswith(b"\x89MCAP0\r\n")
    again = starter.start("plant", tmp_path / "absent.json", tmp_path / "b.log", dict(os.environ))
    assert again.wait(60) == 1


LEFT_RUNNING = """
import os, sys
from multiprocessing import forkserver
from pathlib import Path
from irl.services import starter
conf = Path(sys.argv[1])
proc = starter.start("recorder", conf, conf.with_suffix(".log"), dict(os.environ))
fs = forkserver._forkserver._forkserver_pid
print(proc.pid, fs, os.getsid(fs), flush=True)
"""  # and exits, its recorder still running


def test_a_launcher_that_exits_with_a_service_running_is_not_held_and_leaves_nothing(tmp_path):
    """The launcher's interpreter does not wait for a service at its exit (it would wait for
    ever: the service stops only once the starter has gone, after that exit); then the
    service stops. The starter is in a session of its own, out of the launcher's group."""
    import sys

    cfg = launch_config(tmp_path, "left")
    conf = tmp_path / "left.config.json"
    conf.write_text(cfg.model_dump_json())
    out = subprocess.run([sys.executable, "-c", LEFT_RUNNING, str(conf)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    pid, fs, fs_session = map(int, out.stdout.split())
    assert fs_session == fs  # the starter leads its own session
    deadline = time.monotonic() + 30
    while not (_ended(pid) and _ended(fs)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _ended(pid) and _ended(fs)
