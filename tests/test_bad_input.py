"""Every subscriber's decoding path against random and mutated bytes: nothing crashes, every
rejection is counted, and NaN or infinite values never get through."""

from __future__ import annotations

import json

from hypothesis import given, settings
from hypothesis import strategies as st

from messages import TOPICS
from services.bus import MAX_PAYLOAD, Inbox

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
    import services.bus as bus

    clock = [1000.0]
    monkeypatch.setattr(bus.time, "monotonic", lambda: clock[0])
    inbox = Inbox()
    with caplog.at_level("WARNING", logger="services.bus"):
        for _ in range(500):  # a flood within one period: one line
            inbox.reject("oversized")
        clock[0] += bus.REJECT_LOG_PERIOD_S
        inbox.reject("oversized")  # the next period: one summary line with the count
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2, lines
    assert "500 more" in lines[1] and "501 in all" in lines[1]
    assert inbox.rejected["oversized"] == 501
