"""The publishers' quality of service (``Bus.put``): which topics go at REAL_TIME priority and
which are sent at once (``express``) instead of batched, per clock."""

from __future__ import annotations

import pytest
import zenoh

from irl.services.bus import Bus
from tests.conftest import launch_config

STEP = ("plant/state", "explorer/action", "explorer/transition", "learner/weights")


def _declared(tmp_path, clock: str, qos: bool = True) -> dict[str, dict]:
    """The keyword arguments each of the step's topics' publishers was declared with."""
    cfg = launch_config(tmp_path, f"qos-{clock}-{qos}", clock=clock,
                        **{"zenoh.control_qos": qos})
    bus = Bus(cfg, "explorer")
    seen: dict[str, dict] = {}
    declare = bus.session.declare_publisher

    class Spy:  # a zenoh.Session's attributes cannot be set: route through a stand-in
        def __getattr__(self, name):
            return getattr(bus.session, name)

        def declare_publisher(self, key_expr, **kw):
            seen[str(key_expr).split("/", 2)[2]] = kw
            return declare(key_expr, **kw)

    session, bus.session = bus.session, Spy()
    try:
        for suffix in STEP:
            bus.put(suffix, b"{}")
    finally:
        bus.session = session
        bus.close()
    return seen


@pytest.mark.parametrize("clock", ["lockstep", "realtime"])
def test_the_steps_messages_are_sent_at_once_where_the_step_waits_for_them(tmp_path, clock):
    kw = _declared(tmp_path, clock)
    for suffix in ("plant/state", "explorer/action"):  # control: at once, first, either clock
        assert kw[suffix]["express"] and kw[suffix]["priority"] == zenoh.Priority.REAL_TIME
    for suffix in ("explorer/transition", "learner/weights"):  # lockstep waits for these too
        assert kw[suffix]["express"] == (clock == "lockstep")
        assert kw[suffix]["priority"] == zenoh.Priority.DATA


def test_without_control_qos_every_topic_is_batched_at_data_priority(tmp_path):
    for kw in _declared(tmp_path, "lockstep", qos=False).values():
        assert not kw["express"] and kw["priority"] == zenoh.Priority.DATA
