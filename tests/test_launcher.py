"""Ctrl-C on ``irl launch``: a clean stop, a readable recording, no process left behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from irl.services import recordings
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
