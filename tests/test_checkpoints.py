"""Checkpoints as data: every algorithm's state_dict continues it bit for bit through an npz
file, and no checkpoint file (a pickle, a cut or altered archive, another algorithm's, another
format's) is ever executed or restored: each is one CheckpointError line naming the file."""

from __future__ import annotations

import json
import pickle
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from irl.core.algorithms import ALGORITHMS, Algorithm, make_algorithm
from irl.core.plants import build_plant
from irl.core.runner import run_lockstep
from irl.core.seeding import derive_seeds
from irl.services.archive import HEADER
from irl.services.restore import resume_algorithm
from irl.services.store import (
    CHECKPOINT,
    CheckpointError,
    LearnerStore,
    load_checkpoint,
    store_dir_of,
    write_checkpoint,
)
from irl.tools.profiles import build_config, config_from
from tests.conftest import free_port_block

# One profile per algorithm. The bounded databases are made small enough to wrap within the
# run (the ring state is part of the checkpoint); the lift's intensity is cut and the per-sample
# loops batched to keep it short (a checkpoint is the same whatever the minibatch).
PROFILES = {
    "rawc": ("cartpole-rawc", {}),
    "rawc_lambda": ("cartpole-rawc-lambda", {}),
    "irawc": ("cartpole-irawc", {}),
    "sirawc": ("cartpole-sirawc", {"algorithm.n2": 60, "algorithm.minibatch": 5}),
    "irawc_lambda": ("cartpole-irawc-lambda", {}),
    "sirawc_lambda": ("mimo-sirawc-lambda", {"algorithm.n2": 60, "algorithm.minibatch": 5}),
    "adhdp": ("cartpole-adhdp", {}),
    "olmhdp": ("cartpole-olmhdp", {}),
    "ilrawc": ("lift-ilrawc", {"algorithm.n_inf": 40}),
    "ilrawc_lambda": ("lift-ilrawc-lambda", {"algorithm.n_inf": 40}),
    "silrawc": ("lift-silrawc", {"algorithm.n2": 60, "algorithm.minibatch": 5}),
    "silrawc_lambda": ("lift-silrawc-lambda", {"algorithm.n2": 60, "algorithm.minibatch": 5}),
}
STEPS, AT = 300, 200  # lockstep steps, and the one whose update the checkpoint falls before


def test_every_algorithm_is_covered():
    assert sorted(PROFILES) == sorted(ALGORITHMS)


def _assert_same_state(a: Algorithm, b: Algorithm) -> None:
    sa, sb = a.state_dict(), b.state_dict()
    assert sorted(sa) == sorted(sb)
    for k, v in sa.items():
        if isinstance(v, np.ndarray):
            assert v.dtype == sb[k].dtype and np.array_equal(v, sb[k]), k
        else:
            assert v == sb[k], k


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_a_checkpoint_continues_every_algorithm_bit_for_bit(name, tmp_path):
    """The lockstep learner's computation on a run's transitions, checkpointed to a file
    between a step's observe and its update (intensity carry, pending transition, traces, the
    reshuffler mid-permutation), loaded into a fresh algorithm, both continued alike."""
    profile, overrides = PROFILES[name]
    cfg = build_config(profile, {"seed": 3, **overrides})
    trs = run_lockstep(cfg, keep_transitions=True, max_steps=STEPS).transitions
    assert len(trs) == STEPS
    a = make_algorithm(cfg, build_plant(cfg), derive_seeds(cfg.seed)["learner"])
    assert a.name == name
    for t in trs[:AT]:
        a.update(a.observe(t))
    owed = a.observe(trs[AT])
    store = LearnerStore(cfg.model_copy(update={"recordings_dir": str(tmp_path)}))
    store.checkpoint(a, 5, {"learner/weights": 7})
    store.close()
    ck = load_checkpoint(store.dir, cfg)
    assert (ck.version_base, ck.lines, ck.seqs) == (5, 0, {"learner/weights": 7})
    b = ck.algo
    assert b is not a and b.n_observed == AT + 1 and b.db_size == a.db_size
    _assert_same_state(a, b)
    for algo in (a, b):
        algo.update(owed)
        for t in trs[AT + 1 :]:
            algo.update(algo.observe(t))
        algo.update(40)  # the internal loop beyond the owed updates (one-step ones: none)
    assert np.array_equal(a.weights(), b.weights())
    assert np.array_equal(a.critic.get_flat(), b.critic.get_flat())
    _assert_same_state(a, b)
    if a.db is not None and a.db.max_len is not None:
        assert a.db_size == a.db.max_len  # the ring wrapped before the checkpoint


# -- files that must not be restored ---------------------------------------------------------


@pytest.fixture(scope="module")
def irawc_checkpoint(tmp_path_factory):
    """(config, store directory) of an IRAWC checkpoint after 150 lockstep transitions."""
    cfg = build_config("cartpole-irawc", {"seed": 4})
    trs = run_lockstep(cfg, keep_transitions=True, max_steps=150).transitions
    a = make_algorithm(cfg, build_plant(cfg), 1)
    for t in trs:
        a.update(a.observe(t))
    d = tmp_path_factory.mktemp("ck")
    write_checkpoint(d / CHECKPOINT, a, lines=150, version_base=0, seqs={})
    return cfg, d


def _refused(d: Path, cfg, *words: str) -> str:
    with pytest.raises(CheckpointError) as e:
        load_checkpoint(d, cfg)
    msg = str(e.value)
    assert "\n" not in msg and str(d / CHECKPOINT) in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


class _Payload:
    """Unpickling this creates the marker file: what a hostile checkpoint would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copy(src / CHECKPOINT, dst / CHECKPOINT)
    return dst


def _rewrite(d: Path, change) -> None:
    """Rewrite the npz of d with ``change(header, arrays)`` applied (the hash left as it was)."""
    with np.load(d / CHECKPOINT, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(str(arrays.pop(HEADER)))
    change(header, arrays)
    with open(d / CHECKPOINT, "wb") as f:
        np.savez(f, **{HEADER: np.array(json.dumps(header)), **arrays})


def test_a_pickle_named_as_the_checkpoint_is_refused_unexecuted(irawc_checkpoint, tmp_path):
    cfg, _ = irawc_checkpoint
    marker = tmp_path / "executed"
    d = tmp_path / "store"
    d.mkdir()
    (d / CHECKPOINT).write_bytes(pickle.dumps(_Payload(marker)))
    _refused(d, cfg, "not an npz archive")
    assert not marker.exists()
    # The pickle inside a zip: an object array of an npz, and a torch.save file (a zip too).
    with open(d / CHECKPOINT, "wb") as f:
        np.savez(f, actor=np.array([_Payload(marker)], dtype=object))
    _refused(d, cfg, "unreadable")
    import torch

    torch.save({"algo": _Payload(marker)}, d / CHECKPOINT)
    _refused(d, cfg)
    assert not marker.exists()


def test_a_truncated_checkpoint_is_refused(irawc_checkpoint, tmp_path):
    cfg, src = irawc_checkpoint
    data = (src / CHECKPOINT).read_bytes()
    d = tmp_path / "store"
    d.mkdir()
    for keep in (len(data) - 10, len(data) // 2, 100, 0):
        (d / CHECKPOINT).write_bytes(data[:keep])
        _refused(d, cfg)


def test_a_tampered_checkpoint_fails_its_hash(irawc_checkpoint, tmp_path):
    cfg, src = irawc_checkpoint

    def weight(_h, arrays):
        arrays["actor"][0] += 1e-12

    def counter(h, _arrays):
        h["state"]["n_observed"] += 1

    for change in (weight, counter):
        d = _copy(src, tmp_path / change.__name__)
        _rewrite(d, change)
        _refused(d, cfg, "SHA-256 mismatch")
    d = _copy(src, tmp_path / "flipped")  # a byte changed in place: the zip's CRC notices first
    data = bytearray((d / CHECKPOINT).read_bytes())
    data[len(data) // 2] ^= 0xFF
    (d / CHECKPOINT).write_bytes(bytes(data))
    _refused(d, cfg)


def test_another_format_version_is_refused(irawc_checkpoint, tmp_path):
    cfg, src = irawc_checkpoint
    d = _copy(src, tmp_path / "v2")
    _rewrite(d, lambda h, _a: h.update(version=2))
    _refused(d, cfg, "format version 2")
    with zipfile.ZipFile(d / CHECKPOINT, "w") as z:  # an npz, but not ours
        z.writestr("x.npy", b"")
    _refused(d, cfg)


def test_another_algorithms_checkpoint_is_refused(irawc_checkpoint):
    _cfg, d = irawc_checkpoint
    _refused(d, build_config("cartpole-rawc"), "saved by irawc", "rawc")
    _refused(d, build_config("cartpole-sirawc"), "saved by irawc", "sirawc")


def test_a_config_with_other_network_sizes_is_refused(irawc_checkpoint):
    cfg, d = irawc_checkpoint
    other = config_from(cfg.model_dump(mode="json"), {"algorithm.hidden_critic": 7})
    _refused(d, other, "critic", "another size")


def test_no_checkpoint_is_none(tmp_path):
    assert load_checkpoint(tmp_path, build_config("cartpole-irawc")) is None


# -- resuming a recording ----------------------------------------------------------------------


def _recording_copy(res, tmp_path: Path) -> Path:
    copy = tmp_path / "copy.mcap"
    copy.write_bytes(res.recording.read_bytes())
    return copy


def test_resume_with_a_damaged_checkpoint_learns_the_recording_again(lockstep_recording,
                                                                      tmp_path):
    """A damaged checkpoint beside a recording falls back to relearning, as documented."""
    cfg, res = lockstep_recording
    copy = _recording_copy(res, tmp_path)
    marker = tmp_path / "executed"
    store = store_dir_of(copy)
    store.mkdir()
    (store / CHECKPOINT).write_bytes(pickle.dumps(_Payload(marker)))
    algo = resume_algorithm(copy, cfg)
    assert not marker.exists()
    intact = resume_algorithm(res.recording, cfg)  # the learner's own checkpoint
    assert np.array_equal(algo.weights(), intact.weights())
    assert algo.db_size == intact.db_size > 0


def test_resume_refuses_other_network_sizes(lockstep_recording, tmp_path):
    cfg, res = lockstep_recording
    other = config_from(cfg.model_dump(mode="json"), {"algorithm.hidden_actor": 3})
    assert (store_dir_of(res.recording) / CHECKPOINT).exists()
    with pytest.raises(CheckpointError, match="another size"):
        resume_algorithm(res.recording, other)  # from the checkpoint
    with pytest.raises(CheckpointError, match="another size"):
        resume_algorithm(_recording_copy(res, tmp_path), other)  # relearned


def test_irl_launch_resume_refuses_another_algorithms_checkpoint_in_one_line(
        lockstep_recording, tmp_path):
    """``irl launch --resume FILE`` reads the checkpoint in FILE's ``.learner/``: one that is
    intact but another algorithm's is one line on stderr, exit 2, before anything starts. (A
    damaged one is learned again instead: test above; its one line is the store API's.)"""
    _cfg, res = lockstep_recording
    copy = _recording_copy(res, tmp_path)
    rawc = build_config("cartpole-rawc")
    store = store_dir_of(copy)
    store.mkdir()
    write_checkpoint(store / CHECKPOINT, make_algorithm(rawc, build_plant(rawc), 0), lines=0,
                     version_base=0, seqs={})
    r = subprocess.run(
        [sys.executable, "-m", "irl.tools", "launch", "--resume", str(copy), "--trials", "1",
         "--recordings", str(tmp_path), "--base-port", str(free_port_block()), "--quiet"],
        capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("irl: error: checkpoint "), r.stderr
    assert str(store / CHECKPOINT) in lines[0] and "saved by rawc" in lines[0]
    assert not list(tmp_path.glob("*-r*.mcap"))  # no run started
