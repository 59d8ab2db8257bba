"""Where a woken control process waits in the host's stalls: SCHED_FIFO against nice.

    python -m benchmarks.handoff [--seconds 60] [--period 100] [--rounds 2]

The control path's hops are wake-ups of one process by another. This measures one hop with
nothing of ours in it: a *sender* sleeps to absolute deadlines ``--period`` ms apart and writes a
byte into a pipe; a *receiver*, blocked on the pipe, wakes, notes the time and the CPU it woke
on, and answers. A *burner* at nice 19 keeps one CPU busy, as the busy learner does. The
canaries (``tools/hoststeal.py``) watch both CPUs meanwhile. The two classes run in turn,
``--rounds`` times: sender and receiver under SCHED_FIFO 10 (``control_sched = "fifo"``), or
under nice -10.

The question (docs/benchmarks.md, "FIFO's tail in the host's stalls"): does a woken SCHED_FIFO
task wait out a stall of the vCPU it is placed on while the other vCPU is running? The kernel
places a woken real-time task on the CPU it last ran on unless a real-time task of its priority
or above runs there (``select_task_rq_rt``), with no regard to whether the host has preempted
that vCPU; a woken normal task goes to an idle CPU, and ``available_idle_cpu`` skips a vCPU the
host has preempted (``vcpu_is_preempted``, KVM's steal-time flag). So per hop it prints
whether the receiver woke late (``--late`` ms) on a CPU the canaries saw stalled across the
hop while the other CPU was not: the signature of waiting on a withheld vCPU with a free one
beside it.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import struct
import subprocess
import sys
import time

import numpy as np

from irl.tools.hoststeal import StallSampler


def _set_sched(sched: str, pin: int) -> None:
    if pin >= 0:
        os.sched_setaffinity(0, {pin})
    if sched == "fifo":
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    else:
        os.nice(-10)


def _receive(rd: int, wr: int, sched: str, pin: int) -> None:
    """The receiver: for every byte read, the wall time it woke at and the CPU it woke on,
    12 bytes back."""
    _set_sched(sched, pin)
    getcpu = ctypes.CDLL(None).sched_getcpu
    while os.read(rd, 1):
        os.write(wr, struct.pack("<di", time.time(), getcpu()))


def _run(sched: str, seconds: float, period_ms: float, pin: int) -> dict[str, np.ndarray]:
    """One run of one class in a child process of its own (a class cannot be dropped once
    taken): per hop the send time, the receiver's wake time and CPU, and the stalls."""
    out = subprocess.run([sys.executable, "-m", "benchmarks.handoff", "--child", sched,
                          "--seconds", str(seconds), "--period", str(period_ms),
                          "--pin", str(pin)],
                         check=True, capture_output=True)
    n = len(out.stdout) // 20
    rows = np.frombuffer(out.stdout[:20 * n], dtype=np.dtype([("sent", "<f8"), ("woke", "<f8"),
                                                             ("cpu", "<i4")]))
    return {"sent": rows["sent"].copy(), "woke": rows["woke"].copy(),
            "cpu": rows["cpu"].astype(int)}


def _child(sched: str, seconds: float, period: float, pin: int) -> None:
    """The sender: it and its receiver under ``sched``; writes the hops as binary rows."""
    to_rx, from_tx = os.pipe()
    from_rx, to_tx = os.pipe()
    rx = subprocess.Popen([sys.executable, "-m", "benchmarks.handoff", "--receiver",
                           str(to_rx), str(to_tx), sched, str(pin)], pass_fds=(to_rx, to_tx))
    _set_sched(sched, pin)
    rows = bytearray()
    t0 = time.monotonic() + 0.5
    for k in range(int(seconds / period)):
        while (left := t0 + k * period - time.monotonic()) > 0:
            time.sleep(left)
        sent = time.time()
        os.write(from_tx, b"x")
        woke, cpu = struct.unpack("<di", os.read(from_rx, 12))
        rows += struct.pack("<ddi", sent, woke, cpu)
    os.close(from_tx)
    rx.wait()
    sys.stdout.buffer.write(bytes(rows))


def stalled_on(canaries: StallSampler, cpu: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Per hop, whether the canary pinned to ``cpu`` saw a stall overlapping ``[lo, hi]``."""
    mine = canaries.by_cpu.get(cpu, np.zeros((0, 2)))
    if len(mine) == 0:
        return np.zeros(len(lo), dtype=bool)
    return ((mine[None, :, 0] <= hi[:, None]) & (mine[None, :, 1] >= lo[:, None])).any(axis=1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="per run")
    ap.add_argument("--period", type=float, default=100.0, help="ms between hops")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--late", type=float, default=2.0, help="ms: a hop later than this is late")
    ap.add_argument("--burners", type=int, default=1, help="CPU burners at nice 19 beside")
    ap.add_argument("--no-canaries", action="store_true",
                    help="no canaries (their stalls columns then read 0)")
    ap.add_argument("--pin", type=int, default=-1,
                    help="pin the sender and the receiver to this CPU (default: not pinned)")
    ap.add_argument("--child", choices=["fifo", "nice"], help=argparse.SUPPRESS)
    ap.add_argument("--receiver", nargs=4, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.receiver:
        rd, wr, sched, pin = a.receiver
        _receive(int(rd), int(wr), sched, int(pin))
        return
    if a.child:
        _child(a.child, a.seconds, a.period / 1e3, a.pin)
        return
    ctypes.CDLL(None)  # fail here, not in a child, where there is no libc to ask the CPU of
    burners = [subprocess.Popen([sys.executable, "-c", "import os; os.nice(19)\nwhile True: pass"])
               for _ in range(a.burners)]
    pinned = f"pinned to CPU {a.pin}" if a.pin >= 0 else "not pinned"
    print(f"{a.rounds} rounds of {a.seconds:g} s per class, a hop every {a.period:g} ms, "
          f"{a.burners} burner(s) at nice 19 beside, canaries "
          f"{'off' if a.no_canaries else 'on'}, {pinned}; late = more than {a.late:g} ms")
    print("| round | class | hops | p50 ms | p99 ms | max ms | late | late, woken on a CPU "
          "stalled across the hop while the other was not | late, both CPUs stalled | late, "
          "no stall seen |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    try:
        for rnd in range(1, a.rounds + 1):
            for sched in ("fifo", "nice"):
                canaries = StallSampler()
                if not a.no_canaries and not canaries.start():
                    sys.exit(f"handoff: {canaries.error}")
                try:
                    r = _run(sched, a.seconds, a.period, a.pin)
                finally:
                    if not a.no_canaries:
                        canaries.stop()
                hop = (r["woke"] - r["sent"]) * 1e3
                late = hop > a.late
                cpus = sorted(canaries.by_cpu) or [0, 1]
                on = np.zeros(len(hop), dtype=bool)
                other = np.zeros(len(hop), dtype=bool)
                for c in cpus:
                    mine = r["cpu"] == c
                    s_mine = stalled_on(canaries, c, r["sent"], r["woke"])
                    s_other = np.zeros(len(hop), dtype=bool)
                    for d in cpus:
                        if d != c:
                            s_other |= stalled_on(canaries, d, r["sent"], r["woke"])
                    on |= mine & s_mine & ~s_other
                    other |= mine & s_mine & s_other
                none = late & ~on & ~other
                p = np.percentile(hop, [50, 99])
                print(f"| {rnd} | {sched} | {len(hop)} | {p[0]:.3f} | {p[1]:.3f} | "
                      f"{hop.max():.2f} | {late.sum()} | {(late & on).sum()} | "
                      f"{(late & other).sum()} | {none.sum()} |", flush=True)
    finally:
        for b in burners:
            b.kill()
            b.wait()


if __name__ == "__main__":
    main()
