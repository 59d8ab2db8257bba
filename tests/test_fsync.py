"""The fsync policy (``persist.fsync_period_s``, ``record.fsync_period_s``): what a power cut
can lose. A power cut cannot be made here; what is tested is the policy itself (when a write
is fsynced) and, in a four-process run, the bound as both writers measured it."""

from __future__ import annotations

import os
import re
import time

import pytest

from irl.services.process import Fsync


@pytest.fixture
def fsyncs(monkeypatch):
    """The fsync calls made, by file descriptor, and still the real fsync."""
    calls: list[int] = []
    real = os.fsync

    def spy(fd: int) -> None:
        calls.append(fd)
        real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    return calls


def test_a_write_is_fsynced_once_its_period_is_up_not_before(tmp_path, fsyncs):
    with open(tmp_path / "f", "wb") as f:
        sync = Fsync(f, 0.2)
        f.write(b"a")
        sync.written()
        f.write(b"b")
        sync.written()  # still the first write's period
        sync.due()
        assert fsyncs == []
        time.sleep(0.25)
        sync.due()
        assert fsyncs == [f.fileno()] and sync.count == 1
        assert 0.2 <= sync.longest_wait < 0.5
        sync.due()  # nothing new
        assert sync.count == 1
        f.write(b"c")
        sync.written()
        sync.due(force=True)  # at a close
        assert sync.count == 2
    assert (tmp_path / "f").read_bytes() == b"abc"


def test_period_zero_fsyncs_every_write_and_none_never(tmp_path, fsyncs):
    with open(tmp_path / "f", "wb") as f:
        every = Fsync(f, 0.0)
        for _ in range(3):
            f.write(b"x")
            every.written()
        assert every.count == 3 and len(fsyncs) == 3
        never = Fsync(f, None)
        never.written()
        never.due(force=True)
        assert never.count == 0 and len(fsyncs) == 3
        assert str(never).startswith("no fsync")


def test_the_learner_store_and_the_checkpoint_are_fsynced(tmp_path, fsyncs):
    from irl.core.algorithms import make_algorithm
    from irl.core.plants import build_plant
    from irl.messages import TransitionMsg
    from irl.services.store import CHECKPOINT, LearnerStore
    from irl.tools.profiles import CLEAR
    from tests.conftest import launch_config

    cfg = launch_config(tmp_path, "fs1", **{"persist.fsync_period_s": 0.0})
    store = LearnerStore(cfg)
    m = TransitionMsg(run_id="fs1", seq=0, plant_time=0.1, wall_time=time.time(), step=0,
                      trial=1, x=[0.0] * 4, u=[0.5], r=0.1, x_next=[0.1] * 4, logphi=-0.9,
                      terminal=False, truncated=False, weights_version=0)
    store.append(m)
    assert store.sync.count == 1 and len(fsyncs) == 1  # at once, with period 0
    algo = make_algorithm(cfg, build_plant(cfg), 1)
    store.checkpoint(algo, 0, {})
    assert len(fsyncs) == 3  # the new file before its rename, then the folder
    assert (store.dir / CHECKPOINT).exists()
    store.close()
    cfg = launch_config(tmp_path, "fs2", **{"persist.fsync_period_s": CLEAR})
    assert cfg.persist.fsync_period_s is None
    store = LearnerStore(cfg)
    store.append(m.model_copy(update={"run_id": "fs2"}))
    store.checkpoint(algo, 0, {})
    store.close()
    assert len(fsyncs) == 3  # none: the OS's write-back only


def test_a_run_measures_its_bound(lockstep_recording):
    """Both writers log how long a write waited for its fsync at most: within the period,
    one loop of the owner (0.2 s) and the fsync itself, with slack for a busy machine."""
    cfg, res = lockstep_recording
    log = (res.recording.parent / f"{cfg.run_id}.log").read_text()
    for who in ("learner INFO store", "recorder INFO file"):
        line = next(ln for ln in log.splitlines() if who in ln)
        n, period, waited = re.search(
            r"(\d+) fsyncs every ([\d.]+) s at most; a write waited at most ([\d.]+) s",
            line).groups()
        assert int(n) >= 1 and float(period) == cfg.persist.fsync_period_s == 1.0, line
        assert float(waited) <= float(period) + 1.0, line
