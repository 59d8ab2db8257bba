"""Nothing lost: a learner or recorder killed with SIGKILL, recordings recovered, republished,
learned from offline and resumed."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from irl.core.runner import run_lockstep
from irl.messages import TOPICS, PlantState
from irl.services import recordings
from irl.services.bus import Bus
from irl.services.launcher import _spawn, _stop, launch
from irl.services.process import service_pids
from irl.services.recordings import iter_messages
from irl.services.restore import resume_algorithm
from irl.services.store import TRANSITIONS, read_transitions, reset, store_dir
from irl.services.transition_log import read_log
from irl.services.view import VIEW_CHANNELS
from irl.tools import replay
from irl.tools.learn import learn
from irl.tools.profiles import CLEAR, config_from
from tests.conftest import free_port_block, launch_config


def _msgs(path, suffix):
    return [m for _t, m in iter_messages(Path(path), {suffix})]


def _wait(pred, timeout, what):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def _lines(path: Path) -> int:
    """Records in the learner's transition log, duplicates included."""
    return len(read_log(path).messages)


def test_learner_killed_mid_run_loses_nothing_and_stays_exact(tmp_path):
    """Lockstep, SIGKILL to the learner after ~120 transitions, the same command again: its
    database then holds every recorded transition once, and the run is still bit-identical to
    the in-process runner (transitions and final weights)."""
    cfg = launch_config(tmp_path, "lkill", **{"stop.trials": 12, "seed": 3,
                                              "persist.checkpoint_every": 50})
    reset(cfg)
    conf = tmp_path / "lkill.config.json"
    conf.write_text(cfg.model_dump_json())
    bus = Bus(cfg, "launcher")
    procs = {}
    store = store_dir(cfg) / TRANSITIONS
    log_path = tmp_path / "lkill.log"
    try:
        procs["recorder"] = _spawn("recorder", conf, log_path)
        assert bus.wait_alive(["recorder"], timeout=30)
        for name in ("learner", "explorer", "plant"):
            procs[name] = _spawn(name, conf, log_path)
        _wait(lambda: _lines(store) >= 120, 60, "120 transitions")
        os.kill(procs["learner"].pid, signal.SIGKILL)
        procs["learner"].wait(5)
        killed_at = _lines(store)
        time.sleep(0.5)
        t_restart = time.time()
        procs["learner"] = _spawn("learner", conf, log_path)  # what a supervisor does
        assert procs["plant"].wait(120) == 0
        time.sleep(1.0)
    finally:
        codes = {n: _stop(procs[n], 15) for n in ("plant", "explorer", "learner", "recorder")
                 if n in procs}
        bus.close()
    assert codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    rec = tmp_path / "lkill.mcap"
    recorded = _msgs(rec, "explorer/transition")
    stored = read_transitions(store)
    steps = [m.step for m in recorded]
    assert len(set(steps)) == len(steps)  # the explorer sent each once
    assert _lines(store) == len(stored) == len(recorded)  # none twice in the store
    assert [m.step for m in stored] == steps  # none missing, in order
    weights = _msgs(rec, "learner/weights")
    new = [w for w in weights if w.wall_time >= t_restart]
    print(f"killed at {killed_at} stored transitions of {len(recorded)}; restarted learner's "
          f"first weights {new[0].wall_time - t_restart:.2f} s after its start, version "
          f"{new[0].version}; lost 0, duplicated {len(steps) - len(set(m.step for m in stored))}")
    assert new and new[0].version >= killed_at - 1
    stats = _msgs(rec, "learner/stats")  # published with each weights, every one recorded
    assert sorted(m.seq for m in stats) == list(range(len(stats)))  # seq continues
    assert [w.seq for w in weights] == [m.seq for m in stats if m.version in
                                        {w.version for w in weights}]
    assert weights[-1].version == len(recorded)
    ref = run_lockstep(cfg, keep_transitions=True)
    assert [(tuple(m.x), tuple(m.u), m.r, m.logphi) for m in recorded] == [
        (tuple(np.asarray(t.x).tolist()), tuple(np.asarray(t.u).tolist()), t.r, t.logphi)
        for t in ref.transitions]
    assert weights[-1].weights == ref.algorithm.actor.get_flat().tolist()


@pytest.fixture(scope="module")
def killed_recorder(tmp_path_factory):
    """A realtime run whose recorder gets SIGKILL 6 s into control, unsupervised (the
    supervisor would restart it: ``tests/test_faults.py``), so that its file is the run's."""
    tmp = tmp_path_factory.mktemp("rkill")
    cmd = [sys.executable, "-m", "irl.tools", "launch", "--profile", "cartpole-rawc",
           "--clock", "realtime", "--duration", "60", "--until", "off", "--trials", "100000",
           "--run-id", "rkill", "--recordings", str(tmp), "--base-port", str(free_port_block()),
           "--set", "supervise.enabled=false"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        _wait(lambda: (tmp / "rkill.mcap").exists(), 60, "the recording")
        pid = next(iter(service_pids(str(tmp)).get("recorder", [])), None)
        assert pid is not None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(list(_states(tmp / "rkill.mcap"))) < 60:
            time.sleep(0.5)
        os.kill(pid, signal.SIGKILL)
        t_kill = time.time()
        out, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1 and "recorder exited" in out, out
    return tmp / "rkill.mcap", t_kill


def _states(path):
    return (m for _t, m in iter_messages(path, {"plant/state"}))


def test_recorder_killed_file_reads_and_recovers(killed_recorder, tmp_path):
    path, t_kill = killed_recorder
    assert not path.read_bytes().endswith(b"\x89MCAP0\r\n")  # unfinished: no footer magic
    out = tmp_path / "clean.mcap"
    r = replay.recover(path, out)
    # the bus's topics and the views' channels (record.view), each with its schema
    n_channels = len(TOPICS) + len(VIEW_CHANNELS)
    assert not r.complete and r.schemas == r.channels == n_channels and r.metadata == 1
    with open(out, "rb") as f:  # a finished file: summary, statistics, metadata
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == r.messages
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert json.loads(meta["run"]["config"])["run_id"] == "rkill"
    states = list(_states(out))
    assert [s.seq for s in states] == list(range(len(states)))  # the plant's from 0, no gaps
    assert r.messages == sum(recordings.load(path).counts.values())  # all that reached the disk
    lost_s = t_kill - states[-1].wall_time  # states go out every 0.1 s: the window lost
    print(f"recovered {r.messages} messages, {len(states)} states; the last one {lost_s:.2f} s "
          f"before the kill (~{round(lost_s / 0.1)} states lost)")
    assert 0 <= lost_s < 1.0


@pytest.mark.realtime  # a wall-clock test: alone under xdist, as the other timed ones
def test_replay_publish_keeps_the_timing(killed_recorder, tmp_path):
    path, _ = killed_recorder
    src = tmp_path / "src.mcap"
    replay.recover(path, src)
    cfg = config_from(recordings.load(src).config, {"run_id": "republished",
                                                "zenoh.base_port": free_port_block()})
    bus = Bus(cfg, "recorder")
    inbox = bus.subscribe("plant/state")
    bus.declare_alive()
    got = []
    try:
        pub = subprocess.Popen(
            [sys.executable, "-m", "irl.tools", "replay", "publish", str(src), "--speed", "1",
             "--run-id", "republished", "--base-port", str(cfg.zenoh.base_port),
             "--wait-for", "recorder", "--topics", "plant/state"],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        while pub.poll() is None or not inbox.q.empty():
            m = inbox.get(PlantState, "republished", timeout=0.2)
            if m is not None:
                got.append((time.monotonic(), m))
        out = pub.stdout.read()
        assert pub.returncode == 0, out
    finally:
        bus.close()
    orig = list(_states(src))
    assert [m.seq for _t, m in got] == [m.seq for m in orig]
    assert all(m.run_id == "republished" for _t, m in got)
    want = np.diff([m.wall_time for m in orig])
    err = np.diff([t for t, _m in got]) - want
    print(f"{len(got)} states republished; interval error mean {1e3 * err.mean():+.2f} ms, "
          f"p99 |err| {1e3 * np.percentile(np.abs(err), 99):.2f} ms, max "
          f"{1e3 * np.abs(err).max():.2f} ms")
    assert np.percentile(np.abs(err), 99) < 0.02 and abs(err.mean()) < 0.002


def test_replay_publish_rejects_a_file_not_ours(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    r = subprocess.run([sys.executable, "-m", "irl.tools", "replay", "publish", str(bad)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "not a readable MCAP recording" in r.stderr


def test_offline_learning_gives_the_last_published_weights(lockstep_recording, tmp_path):
    from irl.tools.cli import main

    _cfg, res = lockstep_recording
    last = _msgs(res.recording, "learner/weights")[-1]
    out = tmp_path / "w.json"
    main(["learn", str(res.recording), "-o", str(out)])
    w = json.loads(out.read_text())
    assert w["actor"] == last.weights and w["transitions"] == last.version
    assert len(w["critic"]) > 0 and w["equals_last_published"]
    more = learn(res.recording, extra_updates=100)
    assert more["extra_updates"] == 100 and more["actor"] != last.weights


def test_resume_starts_from_the_recording(lockstep_recording, tmp_path):
    cfg, res = lockstep_recording
    last = _msgs(res.recording, "learner/weights")[-1]
    n = len(_msgs(res.recording, "explorer/transition"))
    new = config_from(cfg.model_dump(mode="json"), {
        "run_id": "resumed", "recordings_dir": str(tmp_path), "stop.trials": 2,
        "stop.average": CLEAR, "zenoh.base_port": free_port_block(),
        "persist.resume": str(res.recording)})
    out = launch(new, quiet=True)
    assert out.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    weights = _msgs(out.recording, "learner/weights")
    stats = _msgs(out.recording, "learner/stats")
    actions = _msgs(out.recording, "explorer/action")
    assert weights[0].version == 0 and weights[0].weights == last.weights
    assert stats[0].db_size == n and stats[-1].db_size == n + weights[-1].version
    assert actions[0].weights_version == 0
    # the resumed recording learns offline to its own last weights (through its parent's)
    assert learn(out.recording)["actor"] == weights[-1].weights


def test_resume_without_a_checkpoint_learns_the_recording_again(lockstep_recording, tmp_path):
    cfg, res = lockstep_recording
    copy = tmp_path / "copy.mcap"  # no learner store beside it
    copy.write_bytes(res.recording.read_bytes())
    algo = resume_algorithm(copy, cfg)
    assert algo.actor.get_flat().tolist() == _msgs(copy, "learner/weights")[-1].weights
    assert len(algo.db) == len(_msgs(copy, "explorer/transition"))


@pytest.mark.parametrize("name", ["rawc", "rawc_lambda", "sirawc", "irawc", "irawc_lambda",
                                  "sirawc_lambda", "adhdp", "olmhdp"])
def test_a_checkpoint_continues_every_algorithm_exactly(name, tmp_path):
    """What the learner checkpoints (the algorithm's state_dict, an npz) continues bit for bit
    (every algorithm, mid-step too: tests/test_checkpoints.py)."""
    from irl.services.store import CHECKPOINT, load_checkpoint, write_checkpoint

    bound = {"algorithm.n2": 30} if name.startswith("sirawc") else {}
    cfg = config_from({}, {"algorithm.name": name, **bound, "seed": 2})
    trs = run_lockstep(cfg, keep_transitions=True, max_steps=60).transitions
    from irl.core.algorithms import make_algorithm
    from irl.core.plants import build_plant
    from irl.core.seeding import derive_seeds

    a = make_algorithm(cfg, build_plant(cfg), derive_seeds(2)["learner"])
    for t in trs[:40]:
        a.update(a.observe(t))
    write_checkpoint(tmp_path / CHECKPOINT, a, lines=40, version_base=0, seqs={})
    b = load_checkpoint(tmp_path, cfg).algo
    for t in trs[40:]:
        a.update(a.observe(t))
        b.update(b.observe(t))
    assert a.actor.get_flat().tolist() == b.actor.get_flat().tolist()
    assert a.critic.get_flat().tolist() == b.critic.get_flat().tolist()
