"""The checks every run's recording passes, whatever its plant (built in, gym or external)."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

from mcap.reader import make_reader

from irl.core.config import RunConfig
from irl.core.plants import build_plant
from irl.messages import TOPICS, topic_of
from irl.services.recordings import iter_messages, load
from irl.services.view import CURVE_TOPIC, SCENE_TOPIC, SERIES_TOPIC, VIEW_CHANNELS


def check_recording(cfg: RunConfig, path: Path, trials: int) -> dict[str, list]:
    """tests/test_pipeline.py's checks of a lockstep or realtime recording of ``trials`` trials
    (every channel with its schema, sequence numbers without gaps, one action per state, weights
    versions in order, the trial events), for any plant; returns its messages by topic."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    channels = {ch.topic: ch for ch in summary.channels.values() if topic_of(ch.topic)}
    views = {ch.topic: ch for ch in summary.channels.values() if not topic_of(ch.topic)}
    assert set(channels) == {f"irl/{cfg.run_id}/{s}" for s in TOPICS}
    assert set(views) == ({vc.topic for vc in VIEW_CHANNELS} if cfg.record.view else set())
    for ch in channels.values():
        schema = summary.schemas[ch.schema_id]
        assert ch.message_encoding == "json" and schema.encoding == "jsonschema"
        assert json.loads(schema.data) == topic_of(ch.topic).model.model_json_schema()
    counts = summary.statistics.channel_message_counts
    assert all(counts.get(ch.id, 0) > 0 for ch in channels.values())

    msgs: dict[str, list] = defaultdict(list)
    for topic, m in iter_messages(path):
        msgs[topic].append(m)
    for topic, ms in msgs.items():
        if topic != "learner/weights":  # lockstep records every record.weights_every-th
            assert sorted(m.seq for m in ms) == list(range(len(ms))), topic
    states = sorted(msgs["plant/state"], key=lambda m: m.seq)
    # The plant's step ids: one a period, the reset's period included; no parking here.
    assert [s.step for s in states] == list(range(len(states)))
    assert all((s.trial_step == 0) == (s.reward is None) for s in states)
    dim = build_plant(cfg).state_dim
    assert all(len(s.x) == dim for s in states)
    actions = defaultdict(int)
    for a in msgs["explorer/action"]:
        actions[a.step] += 1
    need = {s.step for s in states if not (s.terminal or s.truncated)}
    assert all(n == 1 for n in actions.values()) and set(actions) <= need
    versions = [w.version for w in msgs["learner/weights"]]
    assert versions == sorted(set(versions)) and versions[0] == 0
    assert versions[-1] == len(msgs["explorer/transition"])
    rec = load(path)
    assert len(rec.trials) == trials
    assert [e.kind for e in sorted(msgs["plant/trial"], key=lambda m: m.seq)] == \
        ["start", "end"] * trials
    if cfg.record.view:  # a scene and a series per state, a point of the curve per trial
        n = {t: counts.get(ch.id, 0) for t, ch in views.items()}
        assert n == {SCENE_TOPIC: len(states), SERIES_TOPIC: len(states), CURVE_TOPIC: trials}
    started = {e.process for e in msgs["launcher/process"] if e.kind == "started"}
    assert started == {"recorder", "learner", "explorer", "plant"}  # the plant's token seen
    return msgs
