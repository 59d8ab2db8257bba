"""Ctrl-C on ``irl launch``: a clean stop, a readable recording, no process left behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from irl.services import recordings
from irl.services.process import wait_stepping
from tests.conftest import free_port_block


def _processes_mentioning(text: str) -> list[int]:
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit() and int(p.name) != os.getpid():
            try:
                if text in (p / "cmdline").read_bytes().decode(errors="replace"):
                    pids.append(int(p.name))
            except OSError:
                pass
    return pids


def test_ctrl_c_stops_cleanly_and_leaves_nothing_behind(tmp_path):
    cmd = [sys.executable, "-m", "irl.tools", "launch", "--profile", "cartpole-rawc",
           "--trials", "100000", "--run-id", "sigint1", "--recordings", str(tmp_path),
           "--base-port", str(free_port_block())]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    seen = 0
    deadline = time.monotonic() + 60
    while seen < 5 and time.monotonic() < deadline:  # wait for a few trials to finish
        line = proc.stdout.readline()
        seen += line.startswith("trial")
    assert seen == 5
    assert len(_processes_mentioning(str(tmp_path))) == 5  # the launcher and its four services
    proc.send_signal(signal.SIGINT)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, out
    assert "interrupted" in out
    assert _processes_mentioning(str(tmp_path)) == []
    rec = recordings.load(tmp_path / "sigint1.mcap")
    assert len(rec.trials) >= 5 and rec.trials[-1].reason == "stopped"
    assert (tmp_path / "sigint1.png").exists()  # the CLI plots the launcher's recording
    assert (tmp_path / "sigint1.png").exists()


HUNG_SERVICE = """
import signal, sys, threading, time
from irl.services.process import watch_for_stacks
watch_for_stacks()                                      # as run_service does
signal.signal(signal.SIGTERM, signal.SIG_IGN)           # a service that will not stop
def stuck_in_finish():
    threading.Event().wait()
threading.Thread(target=lambda: time.sleep(60), name="zenoh-like", daemon=True).start()
print("ready", flush=True)
stuck_in_finish()
"""


def test_a_process_that_will_not_stop_leaves_its_stacks_in_the_log_before_its_kill(tmp_path):
    from irl.services.launcher import _stop

    log_path = tmp_path / "run.log"
    with open(log_path, "ab") as log:
        proc = subprocess.Popen([sys.executable, "-c", HUNG_SERVICE], stdout=subprocess.PIPE,
                                stderr=log)
        assert proc.stdout.readline() == b"ready\n"
        t0 = time.monotonic()
        code = _stop(proc, 0.5, log, "recorder")
        took = time.monotonic() - t0
    text = log_path.read_text()
    assert code == -signal.SIGKILL
    assert took < 5
    # Every thread's stack, the stuck main thread's with the function it is stuck in.
    assert text.lower().count("thread 0x") == 2, text  # "Current thread 0x..." and the other
    assert 'in stuck_in_finish' in text, text
    assert text.rstrip().endswith("launcher recorder did not stop within 0.5 s of SIGTERM: "
                                  "killed; its threads' stacks are above"), text


def test_a_process_that_stops_is_not_asked_for_its_stacks(tmp_path):
    from irl.services.launcher import _stop

    log_path = tmp_path / "run.log"
    with open(log_path, "ab") as log:
        proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                                stderr=log)
        assert _stop(proc, 5, log, "plant") == -signal.SIGTERM
    assert log_path.read_text() == ""


def test_a_launcher_killed_outright_leaves_nothing_behind(tmp_path):
    """``kill -9`` of ``irl launch``: its starter sees it go and leaves, and the services, whose
    parent that is, stop as on Ctrl-C (process.StopFlag); the recording is finished."""
    cmd = [sys.executable, "-m", "irl.tools", "launch", "--profile", "cartpole-rawc",
           "--trials", "100000", "--run-id", "kill9", "--recordings", str(tmp_path),
           "--base-port", str(free_port_block()), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)
    try:
        wait_stepping(tmp_path / "kill9.log", timeout_s=60)
        assert len(_processes_mentioning(str(tmp_path))) == 5
        proc.kill()
        proc.wait(10)
        deadline = time.monotonic() + 30
        while _processes_mentioning(str(tmp_path)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _processes_mentioning(str(tmp_path)) == []
    finally:
        proc.kill()
        for pid in _processes_mentioning(str(tmp_path)):
            os.kill(pid, signal.SIGKILL)
    assert (tmp_path / "kill9.mcap").read_bytes().endswith(b"\x89MCAP0\r\n")
    assert "wrote" in (tmp_path / "kill9.log").read_text()
