"""A lockstep run stopped between two trials and resumed from its state goes on bit for bit as
the run that never stopped (core/runner.py ``Lockstep``), for every kind of plant, algorithm
and core; and ``irl train`` resumes a run killed mid-way from the checkpoint beside its JSON."""

from __future__ import annotations

import copy
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from irl.core.runner import Lockstep
from irl.services.archive import read_archive
from irl.tools.profiles import CLEAR, build_config
from irl.tools.train import CHECKPOINT_FORMAT, CHECKPOINT_VERSION, checkpoint_path, train

ANNEAL = {"distribution.anneal": {"final": 0.5, "from_average": -0.5, "to_average": 0.5,
                                  "window": 2}}

CASES = {  # profile, overrides, trials in all, the trial after which the run stops
    "cartpole IRAWC, compiled": ("cartpole-irawc", {}, 8, 5),
    "cartpole IRAWC, torch": ("cartpole-irawc", {"algorithm.backend": "torch"}, 6, 3),
    "cartpole IRAWC, annealed variance": ("cartpole-irawc", ANNEAL, 8, 5),
    "cartpole RAWC(lambda)": ("cartpole-rawc-lambda", {}, 8, 4),
    "cartpole OLM-HDP": ("cartpole-olmhdp", {}, 6, 3),
    "lift ILRAWC(lambda)": ("lift-ilrawc-lambda", {}, 5, 2),
    "lift SIRAWC": ("lift-sirawc", {}, 5, 2),
    "MIMO IRAWC(lambda)": ("mimo-irawc-lambda", {"plant.params.trial_steps": 40}, 5, 2),
    "gymnasium Pendulum IRAWC": ("gym-pendulum-irawc", {}, 3, 1),
}


def _cfg(profile: str, over: dict, trials: int):
    return build_config(profile, {"stop.trials": trials, "stop.average": CLEAR, **over})


def _same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], np.ndarray):
            assert np.array_equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k


@pytest.mark.parametrize("case", list(CASES))
def test_a_resumed_run_goes_on_as_the_run_that_never_stopped(case):
    profile, over, trials, split = CASES[case]
    whole = Lockstep(_cfg(profile, over, trials))
    for _ in range(trials):
        whole.trial()

    first = Lockstep(_cfg(profile, over, trials))
    for _ in range(split):
        first.trial()
    state = copy.deepcopy(first.state_dict())
    del first  # nothing of it survives but its state
    resumed = Lockstep(_cfg(profile, over, trials))
    resumed.load_state_dict(state)
    for _ in range(trials - split):
        resumed.trial()

    assert resumed.trials == whole.trials  # every trial's steps, rewards, end and x0
    assert resumed.steps == whole.steps and resumed.max_abs_theta == whole.max_abs_theta
    _same_state(resumed.state_dict(), whole.state_dict())  # networks, database, streams


def test_the_stop_rule_counts_from_the_trial_the_average_was_first_reached():
    """stop.after_average counts from the first trial whose 10-trial average reached the
    threshold, which a resumed run learns from the trials in its state."""
    over = {"stop.average": -1e9, "stop.after_average": 4, "stop.trials": CLEAR}
    cfg = build_config("cartpole-rawc", over)
    run = Lockstep(cfg)
    while not run.stopped():
        run.trial()
    assert len(run.trials) == 14  # reached at 10 (any average), then 4 more
    again = Lockstep(build_config("cartpole-rawc", over))
    part = Lockstep(build_config("cartpole-rawc", over))
    for _ in range(12):
        part.trial()
    again.load_state_dict(part.state_dict())
    n = 12
    while not again.stopped():
        again.trial()
        n += 1
    assert n == 14


def test_a_state_of_another_run_is_refused_by_name():
    a = Lockstep(_cfg("cartpole-irawc", {}, 2))
    a.trial()
    b = Lockstep(_cfg("cartpole-irawc", {"algorithm.hidden_actor": 7}, 2))
    with pytest.raises(ValueError, match="actor"):
        b.load_state_dict(a.state_dict())


def _rows(path: Path) -> list:
    """A run JSON's trials without their wall times."""
    return [[r[0], r[1], r[2], r[4]] for r in json.loads(path.read_text())["trials"]]


def test_train_resumes_a_killed_run_from_its_checkpoint(tmp_path, capsys):
    """``irl train`` killed (SIGKILL) after its first checkpoint, then run again: the run goes
    on from the checkpoint, and its trials are those of a run never stopped."""
    over = {"stop.trials": 40, "stop.average": CLEAR}
    ref = train(build_config("cartpole-irawc", over), tmp_path / "ref", quiet=True,
                progress=False)
    out = tmp_path / "killed"
    args = [sys.executable, "-m", "irl.tools", "train", "--profile", "cartpole-irawc",
            "--trials", "40", "--until", "off", "--out", str(out), "--checkpoint-s", "0"]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    ck = checkpoint_path(build_config("cartpole-irawc", over), out)
    deadline = time.monotonic() + 120
    while not ck.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert ck.exists(), proc.stderr.read().decode()[-2000:]
    header, _ = read_archive(ck, CHECKPOINT_FORMAT, CHECKPOINT_VERSION, {"wall_s": list})
    done = len(header["wall_s"])
    assert 1 <= done < 40  # killed mid-way

    capsys.readouterr()
    got = train(build_config("cartpole-irawc", over), out, progress=False)
    assert f"resumed at trial {done}" in capsys.readouterr().out
    d = json.loads(got.read_text())
    assert d["finished"] is True
    assert [r[3] for r in d["trials"][:done]] == header["wall_s"]  # its first trials, kept
    assert _rows(got) == _rows(ref)
    assert not ck.exists()  # a finished run leaves no checkpoint
    assert json.loads(got.with_suffix(".weights.json").read_text())["actor"] == \
        json.loads(ref.with_suffix(".weights.json").read_text())["actor"]


def test_a_damaged_checkpoint_is_one_line_and_a_fresh_start(tmp_path, capsys):
    cfg = build_config("cartpole-irawc", {"stop.trials": 3, "stop.average": CLEAR})
    ck = checkpoint_path(cfg, tmp_path)
    ck.write_bytes(b"PK\x03\x04 not really")
    got = train(cfg, tmp_path, quiet=True, progress=False)
    err = capsys.readouterr().err
    assert f"{ck.name}: not resumed, starting afresh" in err and len(err.strip().splitlines()) == 1
    assert len(json.loads(got.read_text())["trials"]) == 3
