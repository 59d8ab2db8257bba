"""The services' process-level helpers that the control loops rely on."""

from __future__ import annotations

import gc
import subprocess
import sys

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
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, [])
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
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # the flag blocked pytest's signals
        for s, h in saved.items():
            signal.signal(s, h)


# A service's wait, as in ``Inbox.get_raw``: a SimpleQueue with a time-out, in a loop that reads
# the stop flag between waits; SIGTERM comes from another thread in the middle of a wait, and
# the flag's handler, if it runs, returns after the wait's deadline (as one whose process lost
# the CPU meanwhile does).
WAIT_FOR_STOP = """
import os, queue, signal, threading, time
from irl.services import process

quick = process.StopFlag._on_signal


def late(self, sig, frame):
    t = time.monotonic()
    while time.monotonic() - t < 0.15:
        pass
    quick(self, sig, frame)


process.StopFlag._on_signal = late
stop = process.StopFlag()
q = queue.SimpleQueue()
threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGTERM)).start()
while not stop():
    try:
        q.get(timeout=0.1)
    except queue.Empty:
        pass
print("stopped", flush=True)
"""


def test_a_stop_signal_in_the_middle_of_a_wait_stops_the_loop() -> None:
    """The service that did not stop within 10 s of SIGTERM (CI, three times) had its main
    thread waiting forever in ``SimpleQueue.get(timeout=0.1)``: the flag's handler had
    interrupted the wait and returned after its deadline, and CPython 3.11 takes the negative
    time left for "no timeout". With the handler alone (the flag before this test) this loop
    never ends; the flag now blocks the signals and reads them between waits."""
    try:
        p = subprocess.run([sys.executable, "-c", WAIT_FOR_STOP], capture_output=True,
                           text=True, timeout=20)
    except subprocess.TimeoutExpired:
        raise AssertionError("the loop did not stop within 20 s of SIGTERM") from None
    assert p.returncode == 0 and "stopped" in p.stdout, p.stderr


def test_a_pinned_control_process_and_the_threads_it_starts_run_on_that_cpu_alone() -> None:
    """``control_cpu`` through ``raise_priority``, in a process of its own (it would pin the
    test's): 'auto' is the lowest CPU allowed, and a thread started after it, as Zenoh's are,
    inherits the pin."""
    code = ("import logging, os, threading\n"
            "from irl.services.process import raise_priority\n"
            "raise_priority(logging.getLogger(), 0, cpu='auto')\n"
            "seen = []\n"
            "t = threading.Thread(target=lambda: seen.append(\n"
            "    sorted(os.sched_getaffinity(threading.get_native_id()))))\n"
            "t.start(); t.join()\n"
            "print(sorted(os.sched_getaffinity(0)), seen[0])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split("]")
    lowest = min(__import__("os").sched_getaffinity(0))
    assert out[0] + "]" == f"[{lowest}]" and out[1].strip() + "]" == f"[{lowest}]"


def test_a_cpu_the_machine_lacks_is_one_line_before_any_process_starts(tmp_path) -> None:
    import os

    cpu = max(os.sched_getaffinity(0)) + 1
    r = subprocess.run([sys.executable, "-m", "irl.tools", "launch", "--clock", "realtime",
                        "--set", f"control_cpu={cpu}", "--recordings", str(tmp_path),
                        "--trials", "1"], capture_output=True, text=True, timeout=60)
    cpus = ", ".join(map(str, sorted(os.sched_getaffinity(0))))
    assert r.returncode == 2  # a config error, as argparse exits
    assert r.stderr.strip() == (f"irl: error: control_cpu {cpu}: not a CPU this run may use "
                                f"({cpus})")
    assert not list(tmp_path.glob("*.mcap"))  # nothing was started
