"""A subscriber that missed messages asks for them again: ``Bus.serve_recent`` keeps the last
N a process published and answers a range of their sequence numbers (``get_range``); the
learner asks the explorer so after a cut link (``tests/test_netns.py``)."""

from __future__ import annotations

import json
import time

import zenoh

from irl.services.bus import Bus
from tests.conftest import launch_config


def _five(bus: Bus, step: int) -> None:
    bus.publish("explorer/transition", 0.1 * step, step=step, trial=0, x=[0.0] * 4, u=[0.0],
                r=0.0, x_next=[0.0] * 4, logphi=0.0, terminal=False, truncated=False,
                weights_version=0)


def test_a_range_is_answered_whole_from_what_is_still_kept(tmp_path):
    cfg = launch_config(tmp_path, "resend1")
    explorer, learner = Bus(cfg, "explorer"), Bus(cfg, "learner")
    try:
        explorer.serve_recent("explorer/transition", 5)
        for step in range(10):
            _five(explorer, step)
        time.sleep(0.5)  # the peers' links
        seqs = sorted(json.loads(p)["seq"] for p in learner.get_range("explorer/transition", 3, 9))
        assert seqs == [5, 6, 7, 8]  # every one kept in the range (not one: no consolidation)
        assert learner.get_range("explorer/transition", 0, 5) == []  # no longer kept
        # A query that is not a range gets no answer (and does not break the queryable).
        replies = list(learner.session.get("irl/resend1/explorer/transition?from=x",
                                           timeout=0.5))
        assert [r for r in replies if r.ok is not None] == []
        assert len(learner.get_range("explorer/transition", 9, 10)) == 1
    finally:
        explorer.close()
        learner.close()


def test_a_foreign_reply_of_another_schema_is_not_taken(tmp_path):
    """Replies are checked as subscribed samples are: the topic's schema id and version in the
    encoding (the payload is then validated by the caller, as the learner does)."""
    cfg = launch_config(tmp_path, "resend2")
    learner, forger = Bus(cfg, "learner"), Bus(cfg, "explorer")
    try:
        q = forger.session.declare_queryable(
            "irl/resend2/explorer/transition",
            lambda query: query.reply("irl/resend2/explorer/transition", b"{}",
                                      encoding=zenoh.Encoding.APPLICATION_JSON))
        time.sleep(0.5)
        assert learner.get_range("explorer/transition", 0, 10) == []
        q.undeclare()
    finally:
        forger.close()
        learner.close()
