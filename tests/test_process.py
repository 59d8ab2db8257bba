"""The services' process-level helpers that the control loops rely on."""

from __future__ import annotations

import gc

from irl.services.process import GcPauses


def test_the_frozen_heap_is_left_out_of_later_collections_and_each_is_timed() -> None:
    pauses = GcPauses().freeze()
    try:
        assert gc.get_freeze_count() > 1000  # the modules imported so far
        for _ in range(3):  # garbage that only the collector frees: a cycle
            a: list = []
            a.append(a)
            del a
            gc.collect()
        assert pauses.count >= 3 and pauses.longest > 0.0
        assert str(pauses).startswith(f"{pauses.count} garbage collections")
    finally:
        gc.callbacks.remove(pauses._on_gc)
        gc.unfreeze()


def test_the_stacks_signal_never_kills_a_service_even_in_its_teardown():
    """faulthandler puts back the handler it found when the interpreter finalises: with the
    signal ignored before, a late stacks signal cannot end a process that is finishing."""
    import subprocess
    import sys

    code = ("import faulthandler, os, signal, time\n"
            "from irl.services.process import STACKS_SIGNAL, watch_for_stacks\n"
            "watch_for_stacks()\n"
            "os.kill(os.getpid(), STACKS_SIGNAL); time.sleep(0.2)\n"  # stacks written
            "faulthandler.unregister(STACKS_SIGNAL)\n"  # as at finalisation
            "os.kill(os.getpid(), STACKS_SIGNAL); time.sleep(0.2)\n"
            "print('still here')\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "still here" in p.stdout
    assert "most recent call first" in p.stderr  # the first signal did write the stacks


def test_a_stop_flag_says_once_when_a_loop_outlives_the_stop(monkeypatch) -> None:
    """``StopFlag.overdue``: the explorer's drain logs one line if it runs on after a stop."""
    import signal

    from irl.services import process

    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        stop = process.StopFlag()
        now = [100.0]
        monkeypatch.setattr(process.time, "monotonic", lambda: now[0])
        assert not stop() and not stop.overdue(2.0)  # not stopped: never overdue
        stop._on_signal(signal.SIGTERM, None)
        now[0] = 101.0
        assert stop() and not stop.overdue(2.0)
        now[0] = 102.5
        assert stop.overdue(2.0) and not stop.overdue(2.0)  # once
    finally:
        for s, h in saved.items():
            signal.signal(s, h)
