"""An hour's soak (issue 17): realtime IRAWC on the cart-pole beside CPU burners, every
process's memory sampled, then the run checked as a whole.

    python -m benchmarks.soak [--minutes 60] [--hogs 2] [--sample-s 10] [--out DIR]

Prints and writes to ``DIR/soak.json``: states, deadline misses, faults, state -> action
latency p50 / p99 / max, period jitter p99, whether the MCAP is finished and reads, whether the
learner's database equals the recorded transitions (every seq, once), and each process's
resident memory (VmRSS) 30 s in (started up), at the end and at its largest; ``DIR/soak-memory.png``
plots the memory over time. The run stops at its plant time (``stop.duration_s``: a realtime
run's plant time is its wall time), which is the benchmark's own length, not a learning result.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from irl.services.launcher import launch
from irl.services.process import service_pids
from irl.services.recordings import check_recording, iter_messages
from irl.services.store import TRANSITIONS, read_transitions, store_dir_of
from irl.tools.profiles import CLEAR, build_config
from tests.conftest import free_port_block


def _rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


class MemorySampler(threading.Thread):
    """Every ``period_s``: (seconds since start, {service: RSS MB}) of the run's services."""

    def __init__(self, tag: str, period_s: float) -> None:
        super().__init__(daemon=True)
        self.tag, self.period_s = tag, period_s
        self.samples: list[tuple[float, dict[str, float]]] = []
        self.done = threading.Event()

    def run(self) -> None:
        t0 = time.monotonic()
        while not self.done.wait(self.period_s):
            rss = {n: m for n, pids in service_pids(self.tag).items()
                   if (m := _rss_mb(pids[-1])) is not None}
            if rss:
                self.samples.append((time.monotonic() - t0, rss))


def soak(minutes: float, hogs: int, sample_s: float, out: Path) -> dict:
    tmp = tempfile.mkdtemp(prefix="irl-soak-")
    cfg = build_config("cartpole-irawc", {
        "run_id": "soak", "recordings_dir": tmp, "clock": "realtime",
        "stop.duration_s": minutes * 60, "stop.trials": CLEAR, "stop.average": CLEAR,
        "zenoh.base_port": free_port_block()})
    burners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(hogs)]
    mem = MemorySampler(tmp, sample_s)
    mem.start()
    try:
        res = launch(cfg, quiet=True)
    finally:
        mem.done.set()
        for b in burners:
            b.kill()
            b.wait()
    rec = check_recording(res.recording)  # finished and readable, or a one-line error
    finished = res.recording.read_bytes().endswith(b"\x89MCAP0\r\n")
    states = [m for _t, m in iter_messages(res.recording, {"plant/state"})]
    trs = [m for _t, m in iter_messages(res.recording, {"explorer/transition"})]
    stored = read_transitions(store_dir_of(res.recording) / TRANSITIONS)
    t = np.array([s.wall_time for s in states])
    dev = np.abs(np.diff(t) - 0.1) * 1e3
    lat = np.array([s.action_latency for s in states if s.action_latency is not None]) * 1e3
    names = sorted({n for _t, rss in mem.samples for n in rss})
    # "start": once the services are up and stepping (30 s in), not while they import.
    settled = [(t, r) for t, r in mem.samples if t >= min(30.0, mem.samples[-1][0])]
    memory = {n: {"start_mb": next(r[n] for _t, r in settled if n in r),
                  "end_mb": next(r[n] for _t, r in reversed(mem.samples) if n in r),
                  "max_mb": max(r[n] for _t, r in mem.samples if n in r)} for n in names}
    figures = {
        "minutes": minutes, "hogs": hogs, "states": len(states),
        "deadline_misses": states[-1].deadline_misses, "faults": sum(s.fault for s in states),
        "latency_ms": {"p50": float(np.median(lat)), "p99": float(np.percentile(lat, 99)),
                       "max": float(lat.max())},
        "period_jitter_ms_p99": float(np.percentile(dev, 99)),
        "trials": len(rec.trials), "mcap_finished": finished,
        "mcap_bytes": res.recording.stat().st_size,
        "learner_db_equals_recording": sorted(m.seq for m in stored) == sorted(m.seq for m in trs),
        "transitions": {"recorded": len(trs), "stored": len(stored)},
        "exit_codes": res.exit_codes, "memory": memory,
        "load_average_end": os.getloadavg()[0],
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "soak.json").write_text(json.dumps(
        {**figures, "memory_samples": mem.samples}, indent=1))
    _plot(mem.samples, names, out / "soak-memory.png", minutes, hogs)
    return figures


def _plot(samples, names: list[str], path: Path, minutes: float, hogs: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    for n in names:
        pts = [(t / 60, r[n]) for t, r in samples if n in r]
        ax.plot(*zip(*pts, strict=True), label=n)
    ax.set_xlabel("minutes")
    ax.set_ylabel("resident memory [MB]")
    ax.set_title(f"realtime IRAWC, cart-pole, {minutes:g} min beside {hogs} CPU burners")
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--hogs", type=int, default=2, help="CPU-burning processes beside the run")
    ap.add_argument("--sample-s", type=float, default=10.0, help="memory sampling period [s]")
    ap.add_argument("--out", type=Path, default=Path("docs/results/soak"))
    a = ap.parse_args()
    f = soak(a.minutes, a.hogs, a.sample_s, a.out)
    lat = f["latency_ms"]
    print(f"{f['states']} states in {f['minutes']:g} min beside {f['hogs']} burners: "
          f"deadline misses {f['deadline_misses']}, faults {f['faults']}; latency p50 "
          f"{lat['p50']:.2f} p99 {lat['p99']:.2f} max {lat['max']:.2f} ms; jitter p99 "
          f"{f['period_jitter_ms_p99']:.3f} ms")
    print(f"MCAP finished {f['mcap_finished']}, {f['mcap_bytes'] / 1e6:.1f} MB, {f['trials']} "
          f"trials; learner's database = recorded transitions: "
          f"{f['learner_db_equals_recording']} ({f['transitions']})")
    for n, m in f["memory"].items():
        print(f"{n:>9}: RSS {m['start_mb']:.0f} MB 30 s in, {m['end_mb']:.0f} at the end, "
              f"at most {m['max_mb']:.0f}")
    print(f"written to {a.out}/soak.json and soak-memory.png")


if __name__ == "__main__":
    main()
