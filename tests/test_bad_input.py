"""Every subscriber's decoding path against random and mutated bytes: nothing crashes, every
rejection is counted, and NaN or infinite values never get through."""

from __future__ import annotations

import contextlib
import json

from hypothesis import given, settings
from hypothesis import strategies as st

from irl.messages import TOPICS
from irl.services.bus import MAX_PAYLOAD, Inbox

RUN = "fuzz"


def valid(suffix: str) -> bytes:
    """A valid message of each topic, to mutate."""
    base = {"run_id": RUN, "seq": 3, "plant_time": 1.5, "wall_time": 1.7e9}
    extra = {
        "plant/state": {"step": 4, "trial": 0, "trial_step": 4, "x": [0.1, 0.0, 3.0, 0.2],
                        "reward": -0.5},
        "plant/trial": {"kind": "end", "trial": 0, "steps": 5, "total_reward": -3.0},
        "explorer/action": {"step": 4, "u": [1.0], "theta": [0.5], "logphi": -1.7,
                            "weights_version": 3},
        "explorer/transition": {"step": 3, "trial": 0, "x": [0.0] * 4, "u": [1.0], "r": 0.1,
                                "x_next": [0.0] * 4, "logphi": -1.7, "terminal": False,
                                "truncated": False, "weights_version": 3},
        "learner/weights": {"version": 3, "algorithm": "irawc", "n_params": 2,
                            "weights": [0.1, -0.2]},
        "learner/stats": {"version": 3, "db_size": 3, "updates": 1, "owed": 1,
                          "total_updates": 2, "mean_abs_td": 0.3, "mean_rho": 1.0,
                          "updates_per_s": 10.0},
        "recorder/meta": {"config": {}, "seeds": {"plant": 1}, "versions": {}},
        "launcher/process": {"process": "learner", "kind": "restarted", "exit_code": -9,
                             "restart_count": 1, "downtime_s": 4.5},
    }[suffix]
    return json.dumps({**base, **extra}).encode()


def test_valid_messages_pass():
    for suffix, topic in TOPICS.items():
        inbox = Inbox()
        assert inbox.decode(valid(suffix), topic.model, RUN) is not None, suffix
        assert not inbox.rejected


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(TOPICS)), st.binary(max_size=400))
def test_random_bytes_are_rejected_and_counted(suffix, payload):
    inbox = Inbox()
    msg = inbox.decode(payload, TOPICS[suffix].model, RUN)
    assert msg is None or isinstance(msg, TOPICS[suffix].model)
    assert (msg is None) == (sum(inbox.rejected.values()) == 1)


@settings(max_examples=400, deadline=None)
@given(st.sampled_from(sorted(TOPICS)), st.data())
def test_mutated_messages_never_crash(suffix, data):
    raw = bytearray(valid(suffix))
    for _ in range(data.draw(st.integers(1, 6))):
        op = data.draw(st.sampled_from(["flip", "cut", "insert"]))
        i = data.draw(st.integers(0, max(len(raw) - 1, 0)))
        if op == "flip" and raw:
            raw[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "cut":
            del raw[i:]
        else:
            raw[i:i] = data.draw(st.binary(min_size=1, max_size=8))
    inbox = Inbox()
    msg = inbox.decode(bytes(raw), TOPICS[suffix].model, RUN)
    assert (msg is None) == (sum(inbox.rejected.values()) == 1)


@given(st.sampled_from(["NaN", "Infinity", "-Infinity", "1e999"]))
def test_nan_and_infinite_weights_never_pass(bad):
    raw = valid("learner/weights").replace(b"-0.2", bad.encode())
    inbox = Inbox()
    assert inbox.decode(raw, TOPICS["learner/weights"].model, RUN) is None
    assert sum(inbox.rejected.values()) == 1


def test_wrong_run_and_oversized_are_rejected_by_kind():
    inbox = Inbox()
    model = TOPICS["plant/state"].model
    assert inbox.decode(valid("plant/state"), model, "another-run") is None
    assert inbox.decode(b" " * (MAX_PAYLOAD + 1), model, RUN) is None
    assert inbox.rejected == {"wrong run id": 1, "oversized": 1}


def enqueue(inbox: Inbox, suffix: str, encoding: str, run: str = RUN) -> None:
    inbox.q.put((f"irl/{run}/{suffix}", valid(suffix), encoding))


def test_unknown_schema_version_and_topic_are_rejected_before_decoding():
    inbox = Inbox()
    state = TOPICS["plant/state"]
    enqueue(inbox, "plant/state", state.encoding.replace("/1", "/2"))  # a newer schema version
    enqueue(inbox, "plant/state", "application/json;irl.Action/1")  # another model's schema
    enqueue(inbox, "plant/state", "zenoh/bytes")  # no schema at all
    inbox.q.put(("irl/fuzz/plant/unknown", b"{}", "application/json"))
    enqueue(inbox, "plant/state", state.encoding)  # the one valid sample
    assert inbox.get(state.model, RUN, timeout=0) is not None
    assert inbox.get(state.model, RUN, timeout=0) is None
    assert sum(inbox.rejected.values()) == 4
    assert any("irl.PlantState/2" in k for k in inbox.rejected)


def test_rejections_are_logged_once_then_rate_limited(caplog, monkeypatch):
    import irl.services.bus as bus

    clock = [1000.0]
    monkeypatch.setattr(bus.time, "monotonic", lambda: clock[0])
    inbox = Inbox()
    with caplog.at_level("WARNING", logger="irl.services.bus"):
        for _ in range(500):  # a flood within one period: one line
            inbox.reject("oversized")
        clock[0] += bus.REJECT_LOG_PERIOD_S
        inbox.reject("oversized")  # the next period: one summary line with the count
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2, lines
    assert "500 more" in lines[1] and "501 in all" in lines[1]
    assert inbox.rejected["oversized"] == 501


def test_a_run_under_a_flood_of_bad_messages_is_unchanged(tmp_path):
    """A foreign session on the run's mesh floods every subscriber with invalid messages of the
    right schema: NaN and wrong-shape weights (with a version that would win), out-of-range and
    wrong-shape actions for the current steps, wrong-shape states and transitions, another
    schema version. The lockstep run still gives exactly the in-process run's
    transitions (so the plant applied only the explorer's actions), and the learner stored
    nothing else: nothing reached the plant, the policy or the database; every process goes on
    and logs what it rejected."""
    import threading

    import zenoh

    from irl.core.runner import run_lockstep
    from irl.services.bus import PROCESSES
    from irl.services.launcher import launch
    from irl.services.store import TRANSITIONS, read_transitions, store_dir_of
    from tests.conftest import launch_config
    from tests.test_pipeline import _Msg, as_tuples

    cfg = launch_config(tmp_path, "flood", profile="cartpole-rawc",
                        **{"stop.trials": 3, "seed": 2})
    z = cfg.zenoh
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps(
        [f"tcp/{z.host}:{z.base_port + i}" for i in range(len(PROCESSES))]))
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/retry", '{"period_init_ms": 100, "period_max_ms": 500}')
    stop = threading.Event()
    sent = [0]

    def flood() -> None:
        s = zenoh.open(conf)
        enc = {k: zenoh.Encoding.APPLICATION_JSON.with_schema(t.schema) for k, t in TOPICS.items()}
        head = {"run_id": cfg.run_id, "seq": 0, "plant_time": 0.0, "wall_time": 1.7e9}
        bad = [
            ("learner/weights", {**head, "version": 10**9, "algorithm": "rawc", "n_params": 2,
                                 "weights": [0.0, 1.0]}),  # wrong shape for the actor
            ("learner/weights", valid("learner/weights").replace(b"-0.2", b"NaN")),
            ("explorer/transition", {**head, "step": 10**6, "trial": 0, "x": [0.0], "u": [1.0],
                                     "r": 0.0, "x_next": [0.0], "logphi": 0.0,
                                     "terminal": False, "truncated": False,
                                     "weights_version": 0}),
            ("plant/state", {**head, "step": 0, "trial": 0, "trial_step": 0, "x": [0.0]}),
            ("plant/state", b"\xff\xfe not json"),
        ]
        latest = [0]  # the plant's newest step, so that forged actions race the real ones

        def on_state(sample) -> None:
            with contextlib.suppress(ValueError, KeyError, TypeError):
                latest[0] = json.loads(sample.payload.to_bytes())["step"]

        sub = s.declare_subscriber(f"irl/{cfg.run_id}/plant/state", on_state)
        try:
            while not stop.is_set():
                k = latest[0]
                for step in range(k, k + 3):  # actions for the steps about to be answered
                    for u in ([1e9], [0.0, 0.0], [float("inf")]):
                        body = {**head, "step": step, "u": u, "theta": [0.0], "logphi": 0.0,
                                "weights_version": 0}
                        payload = json.dumps(body).encode()
                        s.put(f"irl/{cfg.run_id}/explorer/action", payload,
                              encoding=enc["explorer/action"])
                        sent[0] += 1
                for suffix, body in bad:
                    payload = body if isinstance(body, bytes) else json.dumps(body).encode()
                    s.put(f"irl/{cfg.run_id}/{suffix}", payload, encoding=enc[suffix])
                    s.put(f"irl/{cfg.run_id}/{suffix}", payload,
                          encoding=zenoh.Encoding.APPLICATION_JSON.with_schema("irl.X/99"))
                    sent[0] += 2
                time.sleep(0.002)
        finally:
            sub.undeclare()
            s.close()

    import time

    t = threading.Thread(target=flood, daemon=True)
    t.start()
    try:
        res = launch(cfg, quiet=True)
    finally:
        stop.set()
        t.join(5)
    assert res.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    assert sent[0] > 1000
    # What the learner stored (not the recording: the recorder keeps every message that is
    # valid by its schema, the forged ones too; the access-control config keeps them off)
    stored = read_transitions(store_dir_of(res.recording) / TRANSITIONS)
    assert as_tuples(stored) == as_tuples(
        [_Msg(t) for t in run_lockstep(cfg, keep_transitions=True).transitions])
    log = (tmp_path / "flood.log").read_text()
    for kind in ("action of wrong shape or out of range", "unknown schema or version",
                 "weights: ", "invalid PolicyWeights", "state of wrong shape",
                 "transition of wrong shape"):
        assert kind in log, kind
