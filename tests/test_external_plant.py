"""A plant of another program: examples/external_plant.py (zenoh and the standard library, nothing
of ours) under ``irl launch --external-plant``, run as configured for ``gym:Pendulum-v1`` (its
dimensions and normalisation). Its recording passes the checks a built-in plant's does
(tests/test_pipeline.py), in lockstep and in realtime; and no plant is a one-line error."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from irl.core.config import RunConfig
from irl.services.launcher import launch
from tests.conftest import free_port_block, launch_config
from tests.recording_checks import check_recording

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "external_plant.py"
TRIALS, TRIAL_STEPS = 3, 20


def _start_plant(cfg: RunConfig, log: Path) -> subprocess.Popen:
    """The example as its own program (a fresh interpreter: Zenoh sessions do not survive a
    fork), told the run's id, ports, clock and period on its command line; its log to ``log``
    (a pipe nobody reads while the launch runs could fill and stall it)."""
    with open(log, "w") as f:
        return subprocess.Popen(
            [sys.executable, str(EXAMPLE), "--run-id", cfg.run_id, "--clock", cfg.clock,
             "--dt", str(cfg.plant.dt), "--base-port", str(cfg.zenoh.base_port),
             "--trials", str(TRIALS), "--trial-steps", str(TRIAL_STEPS),
             "--peer-timeout", "90"],
            stdout=subprocess.DEVNULL, stderr=f)


def _finish(proc: subprocess.Popen, timeout: float) -> str:
    """Its stdout once it has exited; killed if it has not within ``timeout`` (its return
    code then says so, and the assertions on it show what it wrote)."""
    try:
        return proc.communicate(timeout=timeout)[0] or ""
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()[0] or ""


def test_an_external_plant_runs_lockstep_trials_through_irl_launch(tmp_path) -> None:
    run, port = "ext-lock", free_port_block()
    launcher = subprocess.Popen(
        [sys.executable, "-m", "irl.tools", "launch", "--profile", "gym-pendulum-irawc",
         "--external-plant", "--plant-timeout", "90", "--trials", str(TRIALS),
         "--run-id", run, "--recordings", str(tmp_path), "--base-port", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    plant = _start_plant(launch_config(tmp_path, run, profile="gym-pendulum-irawc",
                                       **{"zenoh.base_port": port}), tmp_path / "plant.log")
    try:
        out = _finish(launcher, 120)
    finally:
        _finish(plant, 30)
    err = (tmp_path / "plant.log").read_text()
    assert launcher.returncode == 0, out
    assert plant.returncode == 0, err
    cfg = RunConfig.model_validate_json((tmp_path / f"{run}.config.json").read_text())
    assert f"waiting for an external plant on irl/{run}/alive/plant, its Zenoh peer on " \
        f"tcp/127.0.0.1:{port + 3}" in out
    assert "external plant left" in out and "Traceback" not in out + err
    msgs = check_recording(cfg, tmp_path / f"{run}.mcap", TRIALS)
    # Lockstep: every state that does not end its trial answered, every step learned from.
    ends = [e for e in msgs["plant/trial"] if e.kind == "end"]
    assert [(e.steps, e.reason) for e in ends] == [(TRIAL_STEPS, "timeout")] * TRIALS
    assert len(msgs["explorer/action"]) == len(msgs["explorer/transition"]) == \
        TRIALS * TRIAL_STEPS
    assert not any(s.action_missed or s.fault for s in msgs["plant/state"])


@pytest.mark.realtime
def test_an_external_plant_runs_realtime_trials(tmp_path) -> None:
    """At a 0.1 s period on a busy machine: timing is not asserted, only that the plant kept
    the protocol's books (misses counted and marked, the run ended by it)."""
    cfg = launch_config(tmp_path, "ext-rt", profile="gym-pendulum-irawc",
                        **{"clock": "realtime", "plant.params.dt": 0.1, "stop.trials": TRIALS})
    plant = _start_plant(cfg, tmp_path / "plant.log")
    try:
        res = launch(cfg, quiet=True, external_plant=True, plant_timeout=90)
    finally:
        _finish(plant, 30)
    assert plant.returncode == 0, (tmp_path / "plant.log").read_text()
    assert res.exit_codes == {"explorer": 0, "learner": 0, "recorder": 0}
    assert res.trials == TRIALS and not res.interrupted
    msgs = check_recording(cfg, res.recording, TRIALS)
    states = sorted(msgs["plant/state"], key=lambda m: m.seq)
    need = [s for s in states if not (s.terminal or s.truncated)]
    assert len(msgs["explorer/action"]) >= 0.8 * len(need)  # most states answered
    missed = sum(s.action_missed for s in states)
    assert states[-1].deadline_misses == missed
    # A transition for every state reached under an action that came in time.
    assert len(msgs["explorer/transition"]) == \
        sum(s.trial_step > 0 and not s.action_missed for s in states)


def test_no_external_plant_is_one_line_and_exit_1_after_the_timeout(tmp_path) -> None:
    run = "ext-none"
    r = subprocess.run(
        [sys.executable, "-m", "irl.tools", "launch", "--profile", "gym-pendulum-irawc",
         "--external-plant", "--plant-timeout", "1", "--run-id", run, "--recordings",
         str(tmp_path), "--base-port", str(free_port_block())],
        capture_output=True, text=True, timeout=120)
    assert r.returncode == 1, r.stdout + r.stderr
    assert r.stderr.strip() == \
        f"irl: error: no external plant came up on irl/{run}/alive/plant within 1 s"
