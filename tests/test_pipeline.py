"""Four processes over Zenoh in lockstep: a complete, self-describing, deterministic record."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from mcap.reader import make_reader

from irl.core.runner import run_lockstep
from irl.messages import TOPICS, topic_of
from irl.services.launcher import launch
from irl.services.recordings import iter_messages
from irl.services.view import VIEW_CHANNELS
from irl.tools.profiles import CLEAR
from tests.conftest import launch_config


def transitions(path):
    return [m for t, m in iter_messages(path, {"explorer/transition"})]


def as_tuples(trs):
    return [
        (tuple(t.x), tuple(t.u), t.r, tuple(t.x_next), t.logphi, t.terminal, t.trial)
        for t in trs
    ]


def test_launch_exits_cleanly(lockstep_recording):
    _cfg, res = lockstep_recording
    assert res.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    assert res.trials == 6


def test_mcap_has_every_channel_with_its_schema(lockstep_recording):
    cfg, res = lockstep_recording
    with open(res.recording, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {ch.topic: ch for ch in summary.channels.values() if topic_of(ch.topic)}
        views = {ch.topic: ch for ch in summary.channels.values() if not topic_of(ch.topic)}
        assert set(topics) == {f"irl/{cfg.run_id}/{s}" for s in TOPICS}
        # and the views' channels (record.view), under the schemas the live view advertises
        assert {t: (ch.message_encoding, summary.schemas[ch.schema_id].name)
                for t, ch in views.items()} == {
            vc.topic: (vc.message_encoding, vc.schema_name) for vc in VIEW_CHANNELS}
        for ch in topics.values():
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "json" and schema.encoding == "jsonschema"
            assert json.loads(schema.data) == topic_of(ch.topic).model.model_json_schema()
        counts = summary.statistics.channel_message_counts
        assert all(counts.get(ch.id, 0) > 0 for ch in topics.values())
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert json.loads(meta["run"]["config"])["seed"] == 7
        assert set(json.loads(meta["run"]["seeds"])) == {"plant", "explorer", "learner"}


def test_sequence_numbers_have_no_gaps(lockstep_recording):
    _cfg, res = lockstep_recording
    seqs = defaultdict(list)
    for topic, msg in iter_messages(res.recording):
        seqs[topic].append(msg.seq)
    for topic, s in seqs.items():
        if topic != "learner/weights":  # recorded every record.weights_every-th version
            assert sorted(s) == list(range(len(s))), topic
    assert set(seqs["learner/weights"]) <= set(seqs["learner/stats"])  # published in pairs


def test_a_replay_reproduces_every_action_from_the_recorded_weights(lockstep_recording):
    """The MCAP keeps the weights of every ``record.weights_every``-th version and the last
    (`docs/benchmarks.md`: they were 5/6 of its bytes); relearning the recorded transitions
    gives every version between, bit for bit: each recorded weights vector, and each action's
    theta(x) from the version it names."""
    from irl.core.algorithms import make_algorithm
    from irl.core.plants import build_plant
    from irl.core.policy import make_policy
    from irl.core.transitions import TransitionBuilder
    from irl.services.restore import recording_config

    cfg, res = lockstep_recording
    assert cfg.record.weights_every == 100
    rcfg, seeds = recording_config(res.recording)
    msgs = list(iter_messages(res.recording))
    states = {m.step: m for t, m in msgs if t == "plant/state"}
    actions = sorted((m for t, m in msgs if t == "explorer/action"), key=lambda a: a.step)
    trs = sorted((m for t, m in msgs if t == "explorer/transition"), key=lambda m: m.step)
    kept = {m.version: m.weights for t, m in msgs if t == "learner/weights"}
    assert 0 in kept and len(trs) in kept and len(kept) <= len(trs) // 100 + 2
    plant = build_plant(rcfg)
    algo = make_algorithm(rcfg, plant, int(seeds["learner"]))
    build = TransitionBuilder(rcfg, plant)
    policy = make_policy(rcfg, plant, actor=algo.actor)
    checked_w, checked_a = 1, 0  # version 0: the initial weights, checked next
    assert algo.actor.get_flat().tolist() == kept[0]
    todo = iter(trs)
    for a in actions:
        while algo.n_observed < a.weights_version:  # learn up to the version a acted with
            algo.update(algo.observe(build.transition(next(todo))))
            if algo.n_observed in kept and algo.n_observed < len(trs):
                assert algo.actor.get_flat().tolist() == kept[algo.n_observed]
                checked_w += 1
        theta = policy.theta(np.asarray(states[a.step].x))  # the explorer's arithmetic
        assert np.asarray(theta).tolist() == a.theta, a.step
        checked_a += 1
    for m in todo:  # the transitions after the last action: to the last version
        algo.update(algo.observe(build.transition(m)))
        if algo.n_observed in kept and algo.n_observed < len(trs):
            assert algo.actor.get_flat().tolist() == kept[algo.n_observed]
            checked_w += 1
    assert algo.actor.get_flat().tolist() == kept[len(trs)]
    print(f"{checked_a} actions and {checked_w + 1} of {len(trs) + 1} weights versions checked")
    assert checked_a == len(actions) > 0 and checked_w + 1 == len(kept)


def test_one_action_per_state_and_increasing_weight_versions(lockstep_recording):
    _cfg, res = lockstep_recording
    states, actions, versions = [], defaultdict(int), []
    for topic, m in iter_messages(res.recording):
        if topic == "plant/state":
            states.append(m)
        elif topic == "explorer/action":
            actions[m.step] += 1
        elif topic == "learner/weights":
            versions.append(m.version)
    # every state that does not end a trial gets exactly one answer (the last one may be cut)
    need = [s.step for s in states if not (s.terminal or s.truncated)]
    assert all(actions[k] == 1 for k in need)
    assert set(actions) <= set(need)
    assert versions == sorted(versions) and len(set(versions)) == len(versions)
    assert versions[0] == 0 and versions[-1] == len(transitions(res.recording))


def test_lockstep_is_deterministic_and_equals_the_in_process_run(lockstep_recording, tmp_path):
    cfg, res = lockstep_recording
    first = as_tuples(transitions(res.recording))
    again = launch(launch_config(tmp_path, "lock2", **{"stop.trials": 6, "seed": 7}), quiet=True)
    assert as_tuples(transitions(again.recording)) == first
    inproc = run_lockstep(cfg, keep_transitions=True)
    assert as_tuples([_Msg(t) for t in inproc.transitions]) == first
    other = launch(launch_config(tmp_path, "lock3", **{"stop.trials": 2, "seed": 8}), quiet=True)
    assert as_tuples(transitions(other.recording))[:5] != first[:5]


class _Msg:
    """An in-process Transition seen through the message's attribute types."""

    def __init__(self, t):
        self.x, self.u, self.r, self.x_next = (
            np.asarray(t.x).tolist(), np.asarray(t.u).tolist(), t.r, np.asarray(t.x_next).tolist()
        )
        self.logphi, self.terminal, self.trial = t.logphi, t.terminal, t.trial


def test_replay_summary_and_plot(lockstep_recording, tmp_path):
    from irl.services import recordings
    from irl.tools import plots, replay

    _cfg, res = lockstep_recording
    rec = recordings.load(res.recording)
    text = replay.summary_text(rec)
    assert "irl.PlantState" in text and "trials: 6" in text
    assert len(rec.trials) == 6 and sum(rec.steps) == len(transitions(res.recording))
    png = plots.plot_recording(rec, tmp_path / "curve.png")
    assert png.stat().st_size > 10_000


# An annealed exploration variance (core/exploration.py) that changes after the first trial
# (every average is above -5): the explorer's and the learner's schedules must agree.
ANNEAL_NOW = {"distribution.anneal": {"final": 0.5, "from_average": -6.0, "to_average": -5.0}}


@pytest.mark.parametrize(
    ("profile", "more"),
    [("cartpole-rawc", {}), ("cartpole-rawc-lambda", {}), ("cartpole-sirawc", {}),
     ("cartpole-sirawc-lambda", {}), ("cartpole-irawc-lambda", ANNEAL_NOW),
     ("cartpole-adhdp", {}), ("cartpole-olmhdp", {})],
    ids=lambda v: v if isinstance(v, str) else "annealed" if v else "fixed-variance",
)
def test_every_algorithm_runs_through_the_four_processes(profile, more, tmp_path):
    """The plant and explorer do not change with the algorithm; the pipeline equals the core."""
    cfg = launch_config(tmp_path, "alg", profile=profile,
                        **{"stop.trials": 3, "seed": 5, **more})
    res = launch(cfg, quiet=True)
    assert res.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    got = as_tuples(transitions(res.recording))
    assert len(got) > 0
    assert got == as_tuples([_Msg(t) for t in run_lockstep(cfg, keep_transitions=True).transitions])


def test_an_unfinished_recording_still_reads(lockstep_recording, tmp_path):
    """A recorder killed mid-run leaves no summary or footer: what reached the disk reads."""
    from irl.services import recordings

    _cfg, res = lockstep_recording
    data = res.recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    rec = recordings.load(cut)
    full = recordings.load(res.recording)
    assert 0 < sum(rec.counts.values()) < sum(full.counts.values())
    assert rec.config["seed"] == 7 and rec.trials == full.trials[: len(rec.trials)]


def _stored(m):
    """A recorded transition as the learner stores it: the labelled family keeps [L, H] and
    ln phi^L in place of u and ln phi (6.4)."""
    if m.label is None:
        return m
    return SimpleNamespace(x=m.x, u=m.label, r=m.r, x_next=m.x_next, logphi=m.label_logphi,
                           terminal=m.terminal, trial=m.trial)


NEW_PLANT_PROFILES = sorted(p.stem for p in Path("deploy/profiles").glob("*.toml")
                            if p.stem.startswith(("lift-", "mimo-")))


@pytest.mark.slow
@pytest.mark.parametrize("profile", NEW_PLANT_PROFILES)
def test_every_algorithm_runs_on_the_new_plants_through_the_four_processes(profile, tmp_path):
    """The lift (hierarchical PD control inside the plant, labels) and MIMO, every algorithm:
    the four processes give exactly the in-process run's transitions."""
    cfg = launch_config(tmp_path, "newp", profile=profile,
                        **{"stop.trials": 2, "stop.average": CLEAR, "seed": 5})
    res = launch(cfg, quiet=True)
    assert res.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    recorded = transitions(res.recording)
    assert len(recorded) > 0
    assert all((m.label is not None) == profile.startswith(("lift-il", "lift-sil"))
               for m in recorded)
    got = as_tuples([_stored(m) for m in recorded])
    assert got == as_tuples([_Msg(t) for t in run_lockstep(cfg, keep_transitions=True).transitions])
