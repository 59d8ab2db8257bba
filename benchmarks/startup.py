"""Starting a run: a short lockstep cart-pole IRAWC run (2 trials) with its services forked
from the warm starter (``services/starter.py``) or each a fresh ``python -m irl.services``
interpreter (``IRL_FRESH_INTERPRETERS=1``, the reference), the two in turn, ``--reps`` times.

Two ways a run starts:

* ``irl launch`` as a command, a new launcher process each run (so the starter too): the wall
  time from the command to the plant's first step, and to its exit;
* ``--repeat`` launches in one process, as a sweep or the tests make them: only the first pays
  for the starter's imports; the wall time of each launch.

Each figure comes with the CPU time the whole machine spent meanwhile (``/proc/stat``, all
processes: run it on an otherwise idle machine), since on two cores that, not the wall time,
is what parallel runs share.

    python -m benchmarks.startup [--reps 3] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

import numpy as np

from irl.services import starter
from irl.services.launcher import launch
from irl.services.process import STEPPING
from irl.tools.profiles import build_config
from tests.conftest import free_port_block

MODES = {"forked": "0", "fresh": "1"}


def busy_cpu_s() -> float:
    """CPU seconds the machine has spent busy (all but idle and iowait), from /proc/stat."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (sum(fields) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")


def first_step_at(log: Path) -> float:
    """The wall time (epoch s) of the plant's 'stepping' line in the run's log."""
    line = next(ln for ln in log.read_text().splitlines() if STEPPING in ln)
    return datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f").timestamp()


def command(mode: str) -> dict[str, float]:
    """One ``irl launch`` command of its own; wall times and the machine's CPU."""
    rec = Path(tempfile.mkdtemp())
    argv = [sys.executable, "-m", "irl.tools", "launch", "--profile", "cartpole-irawc",
            "--trials", "2", "--until", "off", "--run-id", "start", "--recordings", str(rec),
            "--base-port", str(free_port_block()), "--quiet"]
    cpu, t0 = busy_cpu_s(), time.time()
    subprocess.run(argv, check=True, env=os.environ | {starter.FRESH_ENV: MODES[mode]},
                   stdout=subprocess.DEVNULL)
    t1 = time.time()
    return {"first step": first_step_at(rec / "start.log") - t0, "exit": t1 - t0,
            "cpu": busy_cpu_s() - cpu}


def in_process(mode: str, repeat: int) -> list[dict[str, float]]:
    """``repeat`` launches in this process; per launch its wall time and the machine's CPU."""
    os.environ[starter.FRESH_ENV] = MODES[mode]
    out = []
    for i in range(repeat):
        cfg = build_config("cartpole-irawc", {
            "run_id": f"start{i}", "recordings_dir": tempfile.mkdtemp(), "stop.trials": 2,
            "zenoh.base_port": free_port_block()})
        cpu, t0 = busy_cpu_s(), time.time()
        launch(cfg, quiet=True)
        out.append({"exit": time.time() - t0, "cpu": busy_cpu_s() - cpu})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reps", type=int, default=3, help="rounds of each mode, in turn")
    ap.add_argument("--repeat", type=int, default=3, help="launches in one process a round")
    a = ap.parse_args()
    cmd: dict[str, list] = {m: [] for m in MODES}
    rep: dict[str, list] = {m: [] for m in MODES}
    for r in range(a.reps):
        for m in MODES:
            cmd[m].append(c := command(m))
            print(f"round {r + 1} {m:>6}: irl launch: first step {c['first step']:.2f} s, exit "
                  f"{c['exit']:.2f} s, machine CPU {c['cpu']:.2f} s", flush=True)
        for m in MODES:  # the first launch of this process's starter pays its imports
            rep[m].append(runs := in_process(m, a.repeat))
            print(f"round {r + 1} {m:>6}: {a.repeat} launches in one process: " + ", ".join(
                f"{x['exit']:.2f} s ({x['cpu']:.2f} s CPU)" for x in runs), flush=True)

    def med(rows, key):
        return float(np.median([x[key] for x in rows]))

    print("\nmedians             forked   fresh   fresh/forked")
    for key in ("first step", "exit", "cpu"):
        f, s = med(cmd["forked"], key), med(cmd["fresh"], key)
        print(f"irl launch {key:>10}  {f:6.2f}  {s:6.2f}   {s / f:5.2f}")
    for key in ("exit", "cpu"):
        later = {m: [x for runs in rep[m] for x in runs[1:]] for m in MODES}
        if later["forked"]:
            f, s = med(later["forked"], key), med(later["fresh"], key)
            print(f"a later launch {key:>6}  {f:6.2f}  {s:6.2f}   {s / f:5.2f}")


if __name__ == "__main__":
    main()
