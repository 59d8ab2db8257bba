"""Learning on the wall clock with a fixed share of one core for the learner (issue 18).

    python -m benchmarks.cpu_share [--shares 100 30 10 3] [--seeds 1 2 3 4 5]
                                   [--profiles cartpole-irawc ...] [--after 100] [--jobs 1]
                                   [--out DIR] [--resume RECORDING]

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
A run cut short (stopped before its stop rule: no file) is continued with ``--resume
RECORDING`` and its profile, share and seed: a new launch whose learner starts from the cut
run's checkpoint (``persist.resume``, as ``irl launch --resume``) runs the trials still owed,
and the file is over both recordings' trials, less the one the cut ended (it says so under
``resumed``; its measured share is the continuation's).
``--report`` prints, from those files, one markdown table: each run beside the lockstep run of
the same profile and seed (``--lockstep DIR``: the cart-pole sweep's folder), then per profile
and share the medians over seeds.

``--jobs N`` runs N of them at once, each its own ``python -m benchmarks.cpu_share`` process
(a launch owns its process's signals). Realtime runs share the machine, so N is only as large
as keeps each learner's intensity: every file says what the learner achieved (updates done /
owed), which is the check that running beside the others did not cost it.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from irl.core.metrics import step_weighted_average, trials_to_threshold
from irl.services.launcher import launch
from irl.services.process import is_stepping, service_pids
from irl.services.recordings import iter_messages, load
from irl.tools.profiles import build_config
from irl.tools.results import censored_median, load_run
from irl.tools.thesis import threshold
from tests.conftest import free_port_block

CGROUP_CPU = Path("/sys/fs/cgroup/cpu")
TICKS = os.sysconf("SC_CLK_TCK")
STAGGER_S = 5.0  # --jobs: between the first runs' starts


def _cpu_s(pid: int) -> float | None:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICKS  # utime + stime


class Share(threading.Thread):
    """Holds every learner of the run in a cgroup of ``share`` % of one core (None: no cgroup)
    from the moment the plant starts stepping, and measures the CPU it gets from then on:
    ``cpu_s`` over ``wall_s`` of each learner process. Its start-up (imports, the compiled
    kernels' load, the Zenoh session) is not held: at 3 % it would take minutes, past the
    plant's 60 s wait for its peers. A learner restarted later is held from its start."""

    def __init__(self, tag: str, log: Path, share: float | None) -> None:
        super().__init__(daemon=True)
        self.tag, self.log, self.share = tag, log, share
        self.done = threading.Event()
        self.cpu: dict[int, float] = {}  # pid -> CPU seconds since it was held
        self.cpu0: dict[int, float] = {}  # ... and its CPU seconds when it was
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
        while not self.done.wait(0.25) and not is_stepping(self.log):
            pass
        plant_seen = False
        while not self.done.wait(0.25):
            pids = service_pids(self.tag)
            plant_seen |= "plant" in pids
            if plant_seen and "plant" not in pids:  # the run is over: let the learner stop
                self.release()  # in time (its last checkpoint, at a 3 % share, takes long);
                return  # what it uses from here is not the run's
            for pid in pids.get("learner", []):
                if pid not in self.first_seen and (c0 := _cpu_s(pid)) is not None:
                    self.first_seen[pid], self.cpu0[pid] = time.monotonic(), c0
                    if self.group is not None:
                        (self.group / "cgroup.procs").write_text(str(pid))
                if pid in self.cpu0 and (c := _cpu_s(pid)) is not None:
                    self.cpu[pid] = c - self.cpu0[pid]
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
            max_trials: int = 4000, resume: Path | None = None) -> dict:
    """One realtime run to the threshold and ``after`` trials more (or ``max_trials``), its
    row written to ``out``. ``resume``: the recording of this run cut short (``--resume``),
    continued by a new launch (``persist.resume``: the learner starts from its checkpoint)
    for the trials it still owed; the row is over both recordings' trials."""
    path = out / f"{profile}-share{share:g}-seed{seed}.json"
    if path.exists():
        return json.loads(path.read_text())
    tmp = tempfile.mkdtemp(prefix="irl-share-")
    base = build_config(profile)
    thr = threshold(base.plant.name)
    before = _whole_trials(resume) if resume is not None else []
    run_id = f"share{share:g}-s{seed}".replace(".", "p")
    overrides = {
        "run_id": run_id + (f"-r{len(before)}" if resume is not None else ""), "seed": seed,
        "recordings_dir": tmp, "clock": "realtime", "stop.average": thr,
        "stop.after_average": after, "stop.trials": max_trials - len(before),
        "zenoh.base_port": free_port_block()}
    if resume is not None:
        overrides["persist.resume"] = str(resume.resolve())
    cfg = build_config(profile, overrides)
    if resume is not None:
        _check_continues(resume, cfg, run_id)
    holder = Share(tmp, Path(tmp) / f"{cfg.run_id}.log", None if share >= 100 else share)
    holder.start()
    error = None
    try:
        res = launch(cfg, quiet=True)
    except RuntimeError as e:  # a process failed; if only at its end, the recording is whole
        res, error = None, str(e)
    finally:
        measured = holder.measured()  # before the cgroup goes
        holder.close()
    if res is not None and res.interrupted:  # cut short: no result, run again next time
        raise SystemExit(f"{profile} share {share:g} % seed {seed}: interrupted, not written")
    recording = Path(tmp) / f"{cfg.run_id}.mcap" if res is None else res.recording
    try:
        row = row_of([*([resume] if resume is not None else []), recording], profile, share,
                     seed, after, thr, cfg.plant.dt)
    except Exception:
        if error is None:
            raise
        raise RuntimeError(error) from None  # nothing to read: the launch's own failure
    if error is not None and not _completed(row, max_trials):
        raise RuntimeError(error)  # failed before its stop rule: not a result
    row.update(measured)
    if resume is not None:  # the learner's CPU above is the continuation's only
        row["resumed"] = {"from": resume.name, "trials_before": len(before),
                          "share_measured_over": "the continuation"}
    if error is not None:  # kept, and said: e.g. a learner killed in its teardown, its work done
        row["launch_error"] = error
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(row, indent=1))
    return row


def _whole_trials(recording: Path) -> list:
    """The trials of a recording that ended by the plant's rules: not the one cut by the stop."""
    return [t for t in load(recording).trials if t.reason != "stopped"]


def _check_continues(recording: Path, cfg, run_id: str) -> None:
    """One line, before anything starts, if ``recording`` is not this run cut short."""
    from irl.services.restore import check_resumable, recording_config

    src, _ = recording_config(recording)
    if (src.run_id, src.seed, src.algorithm.name) != (run_id, cfg.seed, cfg.algorithm.name):
        raise SystemExit(f"--resume {recording}: run {src.run_id} (seed {src.seed}, "
                         f"{src.algorithm.name}), not {run_id} (seed {cfg.seed}, "
                         f"{cfg.algorithm.name})")
    check_resumable(recording, cfg)


def _completed(row: dict, max_trials: int) -> bool:
    """Whether the recorded run reached its stop rule: the threshold and its trials after, or
    the trial cap."""
    hit = row["to_threshold"]
    return row["trials"] >= max_trials or (hit is not None and row["trials"] >= hit + row["after"])


def row_of(recordings: list[Path], profile: str, share: float, seed: int, after: int,
           thr: float, dt: float) -> dict:
    """A realtime run's figures from its recording (after any it continued, ``--resume``: their
    trials first, less the one each was cut in): trials and plant minutes to ``thr``, the
    trials after it, the learner's achieved intensity, the deadline misses."""
    ends = [t for p in recordings[:-1] for t in _whole_trials(p)] + load(recordings[-1]).trials
    r = np.array([t.total_reward for t in ends])
    s = np.array([t.steps for t in ends])
    hit = trials_to_threshold(r, s, thr)
    stats = [m for p in recordings for _t, m in iter_messages(p, {"learner/stats"})]
    ratio = np.array([m.updates / m.owed for m in stats if m.owed])
    owed = sum(m.owed for m in stats)
    misses = [m[-1].deadline_misses if (m := [x for _t, x in iter_messages(p, {"plant/state"})])
              else None for p in recordings]
    after_hit = bool(hit) and hit < len(r)  # a cap can end the run at the threshold itself
    return {
        "profile": profile, "share_pct": share, "seed": seed, "trials": len(r), "after": after,
        "to_threshold": hit, "threshold": thr,
        "plant_min_to_threshold": float(s[:hit].sum() * dt / 60) if hit else None,
        "after_average": step_weighted_average(r[hit:], s[hit:]) if after_hit else None,
        "after_bound_hits": (float(np.mean([t.reason == "unacceptable" for t in ends[hit:]]))
                             if after_hit else None),
        "intensity": {"median": float(np.median(ratio)) if len(ratio) else None,
                      "q25": float(np.percentile(ratio, 25)) if len(ratio) else None,
                      "q75": float(np.percentile(ratio, 75)) if len(ratio) else None,
                      # all the run's updates done over all owed: the median hides a learner
                      # that does its work in a few steps and none in most (a tiny quota)
                      "overall": sum(m.updates for m in stats) / owed if owed else None},
        "deadline_misses": None if None in misses else sum(misses),
        "share_measured_from": "stepping",  # older files: over the learner's life, start-up too
        "trial_steps": s.tolist(), "trial_rewards": r.tolist(),  # the learning curve
    }


def _lockstep_path(folders: list[Path], profile: str, seed: int) -> Path | None:
    """The lockstep run of ``profile`` and ``seed`` in the first of ``folders`` that has it."""
    return next((p for f in folders if (p := f / f"{profile}-seed{seed}.json").exists()), None)


def _lockstep(folders: list[Path], profile: str, seed: int, after: int) -> dict | None:
    """The same profile and seed in lockstep (an ``irl sweep`` JSON, in the first of
    ``folders`` that has it): trials and plant minutes to its threshold, and its first
    ``after`` trials after it; None without that file."""
    path = _lockstep_path(folders, profile, seed)
    if path is None:
        return None
    run = load_run(path)
    r, s, term = (np.array(run[k]) for k in ("total_reward", "steps", "terminal"))
    hit = trials_to_threshold(r, s, threshold(run["config"]["plant"]["name"]))
    if hit is None:
        return {"to_threshold": None, "trials": len(r)}
    dt = run["config"]["plant"].get("params", {}).get("dt") or 0.1
    return {"to_threshold": hit, "trials": len(r),
            "plant_min_to_threshold": float(s[:hit].sum() * dt / 60),
            "after_average": step_weighted_average(r[hit:hit + after], s[hit:hit + after]),
            "after_bound_hits": float(term[hit:hit + after].mean())}


def _pair(rt, lk, fmt: str) -> str:
    """``realtime (lockstep)``, each ``-`` where there is none."""
    return f"{_fmt(rt, fmt)} ({_fmt(lk, fmt)})"


def _pct(v: float | None) -> float | None:
    return None if v is None else 100 * v


def _fmt(v: float | None, fmt: str) -> str:
    return "-" if v is None else format(v, fmt)


def _median(values: list) -> float | None:
    values = [v for v in values if v is not None]
    return float(np.median(values)) if values else None


def report(out: Path, lockstep: list[Path]) -> list[str]:
    """Every run in ``out``: realtime beside lockstep (in brackets), then the medians of each
    profile and share over its seeds."""
    rows = sorted((json.loads(p.read_text()) for p in out.glob("*-share*-seed*.json")),
                  key=lambda r: (r["profile"], -r["share_pct"], r["seed"]))
    keys = ("to_threshold", "plant_min_to_threshold", "after_average", "after_bound_hits")
    fmts = ("d", ".1f", ".3f", ".0%")
    lines = ["| profile | learner's share | seed | trials to the threshold | plant min to it | "
             "avg. of the N trials after | unacceptable in them | N | intensity done/owed: median "
             "[q25-q75] | all done / all owed | learner CPU, % of a core | deadline misses |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    groups: dict[tuple[str, float], list[tuple[dict, dict]]] = {}
    for r in rows:
        lk = _lockstep(lockstep, r["profile"], r["seed"], r["after"]) or {}
        groups.setdefault((r["profile"], r["share_pct"]), []).append((r, lk))
        it = r["intensity"]
        cells = [_pair(r[k], lk.get(k), f) for k, f in zip(keys, fmts, strict=True)]
        lines.append(f"| {r['profile']} | {r['share_pct']:g} % | {r['seed']} | "
                     + " | ".join(cells) + f" | {r['after']} | {it['median']:.3f} "
                     f"[{it['q25']:.3f}-{it['q75']:.3f}] | {_fmt(it.get('overall'), '.3f')} | "
                     f"{_fmt(_pct(r['share_measured']), '.1f')}"
                     f"{'' if r.get('share_measured_from') == 'stepping' else ' (life)'} | "
                     f"{r['deadline_misses']} |")
    for (profile, share), pairs in groups.items():
        # Trials to it: a seed that did not reach it counts as more than it ran (censored).
        lks = [lk for _, lk in pairs if lk]
        cells = [f"{censored_median([r for r, _ in pairs])} "
                 f"({censored_median(lks) if lks else '-'})"]
        cells += [_pair(_median([r[k] for r, _ in pairs]), _median([lk.get(k) for lk in lks]), f)
                  for k, f in zip(keys[1:], fmts[1:], strict=True)]
        lines.append(f"| **{profile}** | **{share:g} %** | median of {len(pairs)} | "
                     + " | ".join(cells) + " | | "
                     f"{_median([r['intensity']['median'] for r, _ in pairs]):.3f} | "
                     f"{_fmt(_median([r['intensity'].get('overall') for r, _ in pairs]), '.3f')} | "
                     f"{_fmt(_pct(_median([r['share_measured'] for r, _ in pairs])), '.1f')} | "
                     f"{sum(r['deadline_misses'] or 0 for r, _ in pairs)} in all |")
    return lines


def plot(out: Path, lockstep: list[Path], profile: str, png: Path) -> Path:
    """Trials to the threshold against the learner's share for ``profile``'s runs in ``out``,
    each seed a dot (a triangle at its last trial: not reached within it), the median a line,
    the lockstep runs of the same seeds a band; below, the intensity it achieved."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for p in out.glob(f"{profile}-share*-seed*.json")
            if (r := json.loads(p.read_text()))["profile"] == profile]
    if not rows:
        raise SystemExit(f"--plot: no runs of {profile} in {out}/")
    shares = sorted({r["share_pct"] for r in rows})
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(8, 6.4), dpi=110, sharex=True,
                                 gridspec_kw={"height_ratios": [2, 1]})
    lk = [x["to_threshold"] for r in rows if r["share_pct"] == shares[-1]
          and (x := _lockstep(lockstep, profile, r["seed"], r["after"]))
          and x["to_threshold"] is not None]
    if lk:
        ax.axhspan(min(lk), max(lk), color="0.85", label=f"lockstep, same seeds: {min(lk)}-"
                   f"{max(lk)} (median {np.median(lk):g})")
    med = []
    for sh in shares:
        rs = [r for r in rows if r["share_pct"] == sh]
        hit = [r["to_threshold"] for r in rs if r["to_threshold"] is not None]
        cut = [r["trials"] for r in rs if r["to_threshold"] is None]
        ax.scatter([sh] * len(hit), hit, color="C0", s=18, zorder=3)
        ax.scatter([sh] * len(cut), cut, color="C3", marker="^", s=30, zorder=3)
        med.append(np.median([r["to_threshold"] or np.inf for r in rs]))
        it = [r["intensity"]["median"] if r["intensity"].get("overall") is None
              else r["intensity"]["overall"] for r in rs]
        bx.scatter([sh] * len(it), it, color="C2", s=18)
    ax.plot(shares, med, color="C0", lw=1.5, label="realtime, median of the seeds")
    ax.scatter([], [], color="C3", marker="^", label="not reached by the trial cap")
    thr = rows[0]["threshold"]
    ax.set(xscale="log", ylabel=f"trials to {thr:g}",
           title=f"{profile}, realtime: what the learner's share of a core buys")
    ax.legend(loc="upper right", fontsize=8)
    bx.set(xscale="log", xlabel="the learner's CPU share, % of one core (cgroup quota)",
           ylabel="updates done / owed", ylim=(-0.05, 1.05))
    bx.set_xticks(shares, [f"{s:g}" for s in shares])
    for a in (ax, bx):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(png)
    plt.close(fig)
    return png


def curves(out: Path, lockstep: list[Path], profile: str, png: Path) -> Path:
    """``profile``'s learning curves per share (the runs whose files keep their trials) beside
    the lockstep runs of the same seeds, as ``irl results --plot`` draws the sweeps'."""
    from irl.tools.results import plot_runs

    groups: dict[str, list[dict]] = {}
    seeds: set[int] = set()
    for p in sorted(out.glob(f"{profile}-share*-seed*.json")):
        r = json.loads(p.read_text())
        if r["profile"] != profile or "trial_steps" not in r:
            continue
        seeds.add(r["seed"])
        groups.setdefault(f"realtime, learner at {r['share_pct']:g} % of a core", []).append(
            {"steps": r["trial_steps"], "total_reward": r["trial_rewards"],
             "config": {"seed": r["seed"]}})
    for seed in sorted(seeds):
        path = _lockstep_path(lockstep, profile, seed)
        if path is not None:
            groups.setdefault("lockstep", []).append(load_run(path))
    plant = build_config(profile).plant.name
    return plot_runs(groups, png, threshold(plant), plant, clock="realtime and lockstep")


def _line(row: dict) -> str:
    it = row["intensity"]
    return (f"{row['profile']} share {row['share_pct']:g} % seed {row['seed']}: "
            f"{row['to_threshold'] or 'not'} trials to {row['threshold']}"
            + (f" ({row['plant_min_to_threshold']:.1f} plant min)"
               if row["to_threshold"] else f" in {row['trials']}")
            + f"; intensity median {it['median']:.3f}; learner CPU "
            f"{100 * (row['share_measured'] or 0):.1f} % of a core; misses "
            f"{row['deadline_misses']}")


def _child(profile: str, share: float, seed: int, a: argparse.Namespace) -> str:
    """One run in its own process (``--jobs``); its line, or its error's last line."""
    cmd = [sys.executable, "-m", "benchmarks.cpu_share", "--profiles", profile,
           "--shares", f"{share:g}", "--seeds", str(seed), "--after", str(a.after),
           "--max-trials", str(a.max_trials), "--out", str(a.out)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        tail = (p.stderr.strip().splitlines() or ["(no output)"])[-1]
        return f"{profile} share {share:g} % seed {seed}: FAILED ({tail})"
    return p.stdout.strip()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shares", type=float, nargs="+", default=[100, 30, 10, 3])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--profiles", nargs="+", default=["cartpole-irawc"])
    ap.add_argument("--after", type=int, default=100, help="trials after the threshold")
    ap.add_argument("--max-trials", type=int, default=4000, help="a cap for a run that never "
                    "learns (and for a quick check of the harness)")
    ap.add_argument("--jobs", type=int, default=1, help="runs at once, each its own process")
    ap.add_argument("--out", type=Path, default=Path("docs/results/cpu-share"))
    ap.add_argument("--resume", type=Path, metavar="RECORDING", help="continue the run of this "
                    "recording, cut short (one profile, share and seed): a new launch from its "
                    "learner's checkpoint for the trials it still owed")
    ap.add_argument("--report", action="store_true", help="print the table of the runs in "
                    "--out and stop")
    ap.add_argument("--plot", nargs=2, metavar=("PROFILE", "PNG"),
                    help="--report: also draw trials to the threshold against the share")
    ap.add_argument("--curves", nargs=2, metavar=("PROFILE", "PNG"), action="append",
                    default=[], help="--report: also draw the learning curves per share beside "
                    "lockstep (repeatable)")
    ap.add_argument("--lockstep", type=Path, nargs="+",
                    default=[Path("docs/results/cartpole"), Path("docs/results/lift")],
                    help="the folders of the lockstep runs to compare with (--report)")
    a = ap.parse_args()
    if a.report:
        print("\n".join(report(a.out, a.lockstep)))
        if a.plot:
            print(f"plot {plot(a.out, a.lockstep, a.plot[0], Path(a.plot[1]))}")
        for profile, png in a.curves:
            print(f"curves {curves(a.out, a.lockstep, profile, Path(png))}")
        return
    if any(sh < 100 for sh in a.shares) and not (CGROUP_CPU / "cpu.cfs_quota_us").exists():
        raise SystemExit(f"no cgroup v1 cpu controller at {CGROUP_CPU}: shares below 100 % "
                         "cannot be held")
    todo = [(p, sh, k) for p in a.profiles for sh in a.shares for k in a.seeds]
    if a.resume is not None:
        if len(todo) != 1:
            raise SystemExit("--resume continues one run: give one profile, share and seed")
        print(_line(run_one(*todo[0], a.after, a.out, a.max_trials, a.resume)), flush=True)
        return
    if a.jobs > 1:
        with ThreadPoolExecutor(a.jobs) as pool:
            futures = []
            for i, run in enumerate(todo):
                if i < a.jobs:  # the first ones a few seconds apart: not 4 x N start-ups at once
                    time.sleep(STAGGER_S if i else 0.0)
                futures.append(pool.submit(_child, *run, a))
            for f in futures:
                print(f.result(), flush=True)
        return
    for profile, share, seed in todo:
        print(_line(run_one(profile, share, seed, a.after, a.out, a.max_trials)), flush=True)


if __name__ == "__main__":
    main()
