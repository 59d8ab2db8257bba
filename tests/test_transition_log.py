"""The learner's binary transition log (services/transition_log.py): every message back bit for
bit, a torn or damaged record detected and dropped, the store reopened and appended to."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from irl.core.config import RunConfig
from irl.core.runner import run_lockstep
from irl.messages import TransitionMsg
from irl.services.store import (
    LEGACY_TRANSITIONS,
    TRANSITIONS,
    LearnerStore,
    read_transitions,
    store_dir,
)
from irl.services.transition_log import (
    JSON,
    NEXT,
    LogError,
    TransitionLog,
    X,
    decode,
    read_log,
)
from irl.tools.profiles import build_config

DT = 0.1


def _bits(m: TransitionMsg) -> tuple:
    """Every field, floats as their bit patterns (so 0.0 and -0.0 differ)."""
    def b(v):
        if isinstance(v, float):
            return struct.pack("<d", v)
        if isinstance(v, list):
            return tuple(b(e) for e in v)
        return v
    return tuple((k, b(v)) for k, v in m.model_dump().items())


def _messages(n: int = 60, seed: int = 0, label: bool = False) -> list[TransitionMsg]:
    """A run's transitions as the explorer stamps them: trials chained x -> x_next, a trial
    boundary every 17 steps (the step jumps over the terminal state), wall times 1-3 ms apart,
    states moving a little in a step."""
    rng = np.random.default_rng(seed)
    out, step, trial, wall, x = [], 0, 0, 1.765e9, rng.normal(size=4).tolist()
    for seq in range(n):
        end = seq % 17 == 16
        x_next = (np.asarray(x) + 0.05 * rng.normal(size=4)).tolist()  # a period's move
        out.append(TransitionMsg(
            run_id="run1", seq=seq, plant_time=(step + 1) * DT, wall_time=wall, step=step,
            trial=trial, x=x, u=rng.normal(size=1).tolist(), r=float(rng.normal()),
            x_next=x_next, logphi=float(rng.normal()), terminal=end, truncated=False,
            weights_version=seq, label=rng.normal(size=9).tolist() if label else None,
            label_logphi=float(rng.normal()) if label else None))
        wall += rng.uniform(1e-3, 3e-3)
        step += 1
        x = x_next
        if end:  # the next trial starts two steps on, from a fresh state
            step, trial, x = step + 1, trial + 1, rng.normal(size=4).tolist()
    return out


def _write(path, msgs) -> bytes:
    with TransitionLog(path, DT) as log:
        for m in msgs:
            log.append(m)
    return path.read_bytes()


@pytest.mark.parametrize("label", [False, True])
def test_every_field_comes_back_bit_for_bit(tmp_path, label):
    msgs = _messages(label=label)
    d = decode(_write(tmp_path / "t.bin", msgs))
    assert not d.torn and d.header.state_dim == 4 and d.header.action_dim == 1
    assert [_bits(m) for m in d.messages] == [_bits(m) for m in msgs]


def test_the_irregular_cases_round_trip(tmp_path):
    """-0.0 where the chain has 0.0, a gap in the sequence, a plant time off the grid, another
    run id and another shape (the JSON record), a label without its ln phi."""
    m = _messages(8)
    m[0] = m[0].model_copy(update={"x_next": [0.0, *m[0].x_next[1:]]})
    m[1] = m[1].model_copy(update={"x": [-0.0, *m[0].x_next[1:]]})
    m[3] = m[3].model_copy(update={"seq": 9, "weights_version": 2, "truncated": True})
    m[4] = m[4].model_copy(update={"plant_time": 123.456})
    m[5] = m[5].model_copy(update={"run_id": "other"})
    m[6] = m[6].model_copy(update={"u": [0.5, 0.25]})
    m[7] = m[7].model_copy(update={"label": [1.0, 2.0]})
    data = _write(tmp_path / "t.bin", m)
    d = decode(data)
    assert [_bits(x) for x in d.messages] == [_bits(x) for x in m]


def test_a_chained_lockstep_step_costs_at_most_64_bytes(tmp_path):
    """The compact record of a cart-pole step within a trial: flags, wall-time XOR, x_next, u,
    r, ln phi, CRC; x only at a trial's first transition."""
    msgs = _messages(200)
    data = _write(tmp_path / "t.bin", msgs)
    d = decode(data)
    per = (len(data) - d.starts[0]) / len(msgs)
    assert per <= 64 + 32 / 17 + 1, per  # x once in each 17-step trial, the rare wider XOR
    flags = [data[i] for i in d.starts]
    chained = [f for m, f in zip(msgs, flags, strict=True) if m.seq % 17 not in (0, 16)]
    assert all(f & NEXT and not f & X for f in chained)
    assert not any(f & JSON for f in flags)
    sizes = np.diff([*d.starts, len(data)])
    assert max(s for s, f in zip(sizes, flags, strict=True) if f & NEXT and not f & X) <= 64


def test_a_torn_last_record_is_detected_and_dropped_at_every_cut(tmp_path):
    msgs = _messages(5)
    data = _write(tmp_path / "t.bin", msgs)
    whole4 = len(_write(tmp_path / "u.bin", msgs[:4]))
    for cut in range(whole4, len(data)):
        d = decode(data[:cut])
        assert [_bits(m) for m in d.messages] == [_bits(m) for m in msgs[:4]], cut
        assert d.good == whole4 and d.torn == (cut != whole4)


def test_a_damaged_record_ends_what_is_read(tmp_path):
    msgs = _messages(10)
    data = bytearray(_write(tmp_path / "t.bin", msgs))
    at = len(_write(tmp_path / "u.bin", msgs[:6])) + 20  # inside record 7's floats
    data[at] ^= 0x01
    d = decode(bytes(data))
    assert len(d.messages) == 6 and d.torn
    with pytest.raises(LogError, match="not an irl transition log"):
        decode(b'{"run_id": "x"}\n')


def test_the_store_cuts_a_torn_tail_and_appends_after_it(tmp_path):
    cfg = RunConfig.model_validate({"run_id": "s1", "recordings_dir": str(tmp_path),
                                    "plant": {"name": "cartpole"}})
    msgs = _messages(30)
    store = LearnerStore(cfg)
    for m in msgs[:20]:
        store.append(m)
    store.close()
    path = store_dir(cfg) / TRANSITIONS
    size = path.stat().st_size
    with open(path, "ab") as f:  # a crash halfway through writing record 21
        f.write(bytes(30))
    store = LearnerStore(cfg)
    assert store.restarted and store.lines == 20 and path.stat().st_size == size
    store.append(msgs[19])  # a duplicate, as after a redelivery...
    for m in msgs[20:]:
        store.append(m)
    store.close()
    assert len(read_log(path).messages) == 31
    store = LearnerStore(cfg)  # ... rewritten away on the next open
    store.close()
    assert len(read_log(path).messages) == 30
    assert [_bits(m) for m in read_transitions(path)] == [_bits(m) for m in msgs]


def test_an_older_store_of_json_lines_is_converted(tmp_path):
    cfg = RunConfig.model_validate({"run_id": "s2", "recordings_dir": str(tmp_path),
                                    "plant": {"name": "cartpole"}})
    msgs = _messages(12)
    d = store_dir(cfg)
    d.mkdir(parents=True)
    lines = b"".join(m.model_dump_json().encode() + b"\n" for m in msgs)
    (d / LEGACY_TRANSITIONS).write_bytes(lines + b'{"run_id": "s2", "se')  # torn last line
    store = LearnerStore(cfg)
    store.close()
    assert not (d / LEGACY_TRANSITIONS).exists()
    assert [_bits(m) for m in read_transitions(d / TRANSITIONS)] == [_bits(m) for m in msgs]


def test_a_real_lockstep_run_stores_at_most_64_bytes_a_transition(tmp_path):
    """The cart-pole RAWC's own transitions (the explorer's stamps: plant time on the grid,
    weights one version a step), with wall times 2 ms apart."""
    cfg = build_config("cartpole-rawc", {"stop.trials": 30, "seed": 3})
    res = run_lockstep(cfg, keep_transitions=True)
    msgs, wall, seq, step, trial = [], 1.765e9, 0, -1, 0
    for t in res.transitions:
        step += 1 if t.trial == trial else 2  # over a trial's last state
        trial = t.trial
        msgs.append(TransitionMsg(
            run_id="r", seq=seq, plant_time=(step + 1) * cfg.plant.dt, wall_time=wall,
            step=step, trial=t.trial, x=np.asarray(t.x).tolist(), u=np.asarray(t.u).tolist(),
            r=t.r, x_next=np.asarray(t.x_next).tolist(), logphi=t.logphi, terminal=t.terminal,
            truncated=False, weights_version=seq))
        seq, wall = seq + 1, wall + 0.002
    data = _write(tmp_path / "t.bin", msgs)
    d = decode(data)
    per = (len(data) - d.starts[0]) / len(msgs)
    assert [_bits(m) for m in d.messages] == [_bits(m) for m in msgs]
    print(f"{len(msgs)} transitions of {len(res.trials)} trials: {per:.1f} B each")
    assert per <= 64, per
