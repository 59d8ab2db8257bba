"""The progress bars of ``irl train``, ``irl learn`` and ``irl sweep``: on stderr only when
forced (a test's stderr is no terminal, so by default there is none), and never a change to
what goes to stdout, the run's JSON files or the result."""

from __future__ import annotations

import io
import json
import re
import sys
from pathlib import Path
from types import SimpleNamespace

from irl.tools.profiles import build_config
from irl.tools.train import PROGRESS_ENV, progress_enabled, train, train_many


def _no_wall(path: Path) -> dict:
    """A run JSON without its wall-clock column (the one thing two runs' files differ in)."""
    d = json.loads(path.read_text())
    i = d["columns"].index("wall_s")
    for row in d["trials"]:
        row[i] = None
    return d


def _no_seconds(out: str) -> str:
    return re.sub(r"\s+[0-9.]+s$", "", out, flags=re.M)  # the lines' trailing wall time


def test_progress_follows_argument_then_environment(monkeypatch):
    monkeypatch.delenv(PROGRESS_ENV, raising=False)
    assert progress_enabled() is None  # tqdm's rule: a bar on a terminal only
    monkeypatch.setenv(PROGRESS_ENV, "1")
    assert progress_enabled() is True and progress_enabled(False) is False
    monkeypatch.setenv(PROGRESS_ENV, "0")
    assert progress_enabled() is False and progress_enabled(True) is True


def test_train_bar_on_stderr_only_outputs_unchanged(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv(PROGRESS_ENV, raising=False)
    cfg = build_config("cartpole-rawc", {"stop.trials": 10, "algorithm.backend": "numba"})
    plain = train(cfg, tmp_path / "plain")
    quiet = capsys.readouterr()
    assert quiet.err == ""  # not a terminal: no bar unless forced
    assert "trial    10  avg10" in quiet.out

    monkeypatch.setenv(PROGRESS_ENV, "1")
    barred = train(cfg, tmp_path / "bar")
    loud = capsys.readouterr()
    assert "cartpole-rawc seed 1" in loud.err and "10/10" in loud.err and "avg10" in loud.err
    assert _no_seconds(loud.out) == _no_seconds(quiet.out)
    assert _no_wall(barred) == _no_wall(plain)
    assert barred.with_suffix(".weights.json").read_text() == \
        plain.with_suffix(".weights.json").read_text()


def test_train_many_counts_runs(tmp_path, capsys):
    cfgs = [build_config("cartpole-rawc", {"stop.trials": 2, "seed": s,
                                           "algorithm.backend": "numba"}) for s in (1, 2)]
    paths = train_many(cfgs, tmp_path, progress=True)
    err = capsys.readouterr().err
    assert [p.name for p in paths] == ["cartpole-rawc-seed1.json", "cartpole-rawc-seed2.json"]
    assert "runs" in err and "2/2" in err


def test_learn_bar_over_replayed_transitions(capsys, monkeypatch):
    """The replay of a recording (here its transitions and config, stubbed) draws a bar to
    its number of transitions, and teaches the same weights as without it."""
    from irl.core.runner import run_lockstep
    from irl.services import restore
    from irl.tools.learn import learn

    cfg = build_config("cartpole-irawc", {"stop.trials": 2, "algorithm.backend": "numba"})
    trs = run_lockstep(cfg, keep_transitions=True).transitions
    msgs = [SimpleNamespace(x=t.x.tolist(), u=t.u.tolist(), r=t.r, x_next=t.x_next.tolist(),
                            logphi=t.logphi, terminal=t.terminal, trial=t.trial) for t in trs]
    monkeypatch.setattr(restore, "recording_config", lambda _p: (cfg, {"learner": 5}))
    monkeypatch.setattr(restore, "recorded", lambda _p, _run: (msgs, None))
    plain = learn("stub.mcap", extra_updates=40, progress=False)
    assert capsys.readouterr().err == ""
    barred = learn("stub.mcap", extra_updates=40, progress=True)
    err = capsys.readouterr().err
    assert "replay: 100%" in err and f"{len(msgs)}/{len(msgs)}" in err
    assert "extra updates" in err
    assert barred == plain and plain["transitions"] == len(msgs)


def test_sweep_bar_counts_runs_and_failures_lines_unchanged(monkeypatch, capsys):
    """_follow with a stand-in for Ray (instant runs, the second failing): the same lines with
    the bar as without, the bar on stderr with the failed count."""

    class FakeRay:
        @staticmethod
        def cluster_resources() -> dict:
            return {"CPU": 2}

        @staticmethod
        def wait(pending, num_returns, timeout):
            return pending[:1], pending[1:]

        @staticmethod
        def get(f):
            if f == "f2":
                raise RuntimeError("boom")
            return f

    monkeypatch.setitem(sys.modules, "ray", FakeRay)
    from irl.tools.sweep import _follow

    futures = {f"f{k}": SimpleNamespace(name=f"run seed {k}") for k in (1, 2, 3)}
    logs = []
    for progress in (False, True):
        log = io.StringIO()
        assert _follow(futures, 3, log, progress=progress) == 1
        logs.append(log.getvalue())
        err = capsys.readouterr().err
        assert ("1 failed" in err and "3/3" in err) if progress else err == ""
    assert logs[0] == logs[1]
    assert "run seed 2: FAILED: boom" in logs[1] and "2 done" in logs[1]
