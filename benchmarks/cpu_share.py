"""Learning on the wall clock with a fixed share of one core for the learner (issue 18).

    python -m benchmarks.cpu_share [--shares 100 30 10 3] [--seeds 1 2 3 4 5]
                                   [--profile cartpole-irawc] [--after 100] [--out DIR]

Each run is a realtime launch (the thesis's 0.1 s period) to the profile's threshold and
``--after`` trials more (a stop rule in plant terms: its length is plant time, which a realtime
run spends on the wall clock). While it runs, the learner is held in a CPU cgroup whose CFS
quota is the share of one core (cgroup v1 ``cpu`` controller: ``cpu.cfs_quota_us`` /
``cpu.cfs_period_us``; a restarted learner is moved in too). The evidence that the share held:
the learner's own CPU time over the run (``/proc/<pid>/stat``) divided by its wall time, and the
cgroup's throttling counts (``cpu.stat``). Share 100 means no cgroup (the learner may use a
whole core; the scheduler shares the second with the plant, explorer and recorder).

Per run, ``DIR/<profile>-share<k>-seed<n>.json``: trials and plant minutes to the threshold,
the average and bound hits of the ``--after`` trials after it, the learner's achieved intensity
(sample updates done / owed per step, from ``learner/stats``: median and quartiles), deadline
misses, the measured share. A run whose file exists is skipped (the command resumes).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from irl.core.metrics import step_weighted_average, trials_to_threshold
from irl.services.launcher import launch
from irl.services.process import service_pids
from irl.services.recordings import iter_messages, load
from irl.tools.profiles import build_config
from irl.tools.thesis import threshold
from tests.conftest import free_port_block

CGROUP_CPU = Path("/sys/fs/cgroup/cpu")
TICKS = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICKS  # utime + stime


class Share(threading.Thread):
    """Holds every learner of the run in a cgroup of ``share`` % of one core (None: no cgroup)
    and measures the CPU it gets: ``cpu_s`` over ``wall_s`` of each learner process."""

    def __init__(self, tag: str, share: float | None) -> None:
        super().__init__(daemon=True)
        self.tag, self.share = tag, share
        self.done = threading.Event()
        self.cpu: dict[int, float] = {}  # pid -> last CPU seconds seen
        self.first_seen: dict[int, float] = {}
        self.last_seen: dict[int, float] = {}
        self.group = None
        if share is not None:
            self.group = CGROUP_CPU / f"irl-learner-{os.getpid()}-{share:g}"
            self.group.mkdir(exist_ok=True)
            period = int((CGROUP_CPU / "cpu.cfs_period_us").read_text())
            (self.group / "cpu.cfs_period_us").write_text(str(period))
            (self.group / "cpu.cfs_quota_us").write_text(str(int(period * share / 100)))

    def run(self) -> None:
        plant_seen = False
        while not self.done.wait(0.25):
            pids = service_pids(self.tag)
            plant_seen |= "plant" in pids
            if plant_seen and "plant" not in pids:  # the run is over: let the learner stop
                self.release()  # in time (its last checkpoint, at a 3 % share, takes long);
                return  # what it uses from here is not the run's
            for pid in pids.get("learner", []):
                if pid not in self.first_seen:
                    self.first_seen[pid] = time.monotonic()
                    if self.group is not None:
                        (self.group / "cgroup.procs").write_text(str(pid))
                if (c := _cpu_s(pid)) is not None:
                    self.cpu[pid] = c
                    self.last_seen[pid] = time.monotonic()

    def measured(self) -> dict:
        cpu = sum(self.cpu.values())
        wall = sum(self.last_seen[p] - self.first_seen[p] for p in self.last_seen)
        out = {"learner_cpu_s": cpu, "learner_wall_s": wall,
               "share_measured": cpu / wall if wall else None}
        if self.group is not None:
            stat = dict(line.split() for line in (self.group / "cpu.stat").read_text().splitlines())
            out["cgroup"] = {k: int(v) for k, v in stat.items()}
        return out

    def release(self) -> None:
        """Every process of the group back to the root group (no quota)."""
        if self.group is not None:
            for pid in (self.group / "cgroup.procs").read_text().split():
                with contextlib.suppress(ProcessLookupError):
                    (CGROUP_CPU / "cgroup.procs").write_text(pid)

    def close(self) -> None:
        self.done.set()
        self.join(2)
        if self.group is not None:
            self.release()
            self.group.rmdir()


def run_one(profile: str, share: float, seed: int, after: int, out: Path,
            max_trials: int = 4000) -> dict:
    path = out / f"{profile}-share{share:g}-seed{seed}.json"
    if path.exists():
        return json.loads(path.read_text())
    tmp = tempfile.mkdtemp(prefix="irl-share-")
    base = build_config(profile)
    thr = threshold(base.plant.name)
    cfg = build_config(profile, {
        "run_id": f"share{share:g}-s{seed}", "seed": seed, "recordings_dir": tmp,
        "clock": "realtime", "stop.average": thr, "stop.after_average": after,
        "stop.trials": max_trials, "zenoh.base_port": free_port_block()})
    holder = Share(tmp, None if share >= 100 else share)
    holder.start()
    try:
        res = launch(cfg, quiet=True)
    finally:
        measured = holder.measured()  # before the cgroup goes
        holder.close()
    rec = load(res.recording)
    r, s = np.array(rec.rewards), np.array(rec.steps)
    hit = trials_to_threshold(r, s, thr)
    stats = [m for _t, m in iter_messages(res.recording, {"learner/stats"})]
    ratio = np.array([m.updates / m.owed for m in stats if m.owed])
    states = [m for _t, m in iter_messages(res.recording, {"plant/state"})]
    ends = rec.trials
    row = {
        "profile": profile, "share_pct": share, "seed": seed, "trials": len(r),
        "to_threshold": hit, "threshold": thr,
        "plant_min_to_threshold": float(s[:hit].sum() * cfg.plant.dt / 60) if hit else None,
        "after_average": step_weighted_average(r[hit:], s[hit:]) if hit else None,
        "after_bound_hits": (float(np.mean([t.reason == "unacceptable" for t in ends[hit:]]))
                             if hit else None),
        "intensity": {"median": float(np.median(ratio)) if len(ratio) else None,
                      "q25": float(np.percentile(ratio, 25)) if len(ratio) else None,
                      "q75": float(np.percentile(ratio, 75)) if len(ratio) else None},
        "deadline_misses": states[-1].deadline_misses if states else None,
        **measured,
    }
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(row, indent=1))
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shares", type=float, nargs="+", default=[100, 30, 10, 3])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--profile", default="cartpole-irawc")
    ap.add_argument("--after", type=int, default=100, help="trials after the threshold")
    ap.add_argument("--max-trials", type=int, default=4000, help="a cap for a run that never "
                    "learns (and for a quick check of the harness)")
    ap.add_argument("--out", type=Path, default=Path("docs/results/cpu-share"))
    a = ap.parse_args()
    if any(sh < 100 for sh in a.shares) and not (CGROUP_CPU / "cpu.cfs_quota_us").exists():
        raise SystemExit(f"no cgroup v1 cpu controller at {CGROUP_CPU}: shares below 100 % "
                         "cannot be held")
    for share in a.shares:
        for seed in a.seeds:
            row = run_one(a.profile, share, seed, a.after, a.out, a.max_trials)
            it = row["intensity"]
            print(f"{a.profile} share {share:g} % seed {seed}: "
                  f"{row['to_threshold'] or 'not'} trials to {row['threshold']}"
                  + (f" ({row['plant_min_to_threshold']:.1f} plant min)"
                     if row["to_threshold"] else f" in {row['trials']}")
                  + f"; intensity median {it['median']:.3f}; learner CPU "
                  f"{100 * (row['share_measured'] or 0):.1f} % of a core; misses "
                  f"{row['deadline_misses']}", flush=True)


if __name__ == "__main__":
    main()
