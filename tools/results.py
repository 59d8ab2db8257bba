"""``irl results RUN.json ...``: the figures of docs/results.md from ``irl train`` outputs.

Per run: trials until the step-weighted 10-trial average first reaches the plant's threshold
(cart-pole 0.75, lift 7.5, MIMO -0.115; ``--threshold`` for another), the step-weighted average
over trials 201-300 (when present), the fraction of those trials that end at an unacceptable
state, the average of trials 191-200 (MIMO's "after 200 trials") and the plant time used. Runs
of one algorithm are drawn together: the mean learning curve of the seeds with a min-max band.
"""

from __future__ import annotations

import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from irl.core.config import MINIBATCH_DEFAULT, ConfigError
from irl.core.metrics import step_weighted_average, step_weighted_curve, trials_to_threshold
from irl.tools.files import not_of_kind, read_json
from irl.tools.plots import save_figure
from irl.tools.thesis import FIGURES, ylim
from irl.tools.thesis import threshold as thesis_threshold

RUN_JSON = "an `irl train` run JSON"
# The exploration variance the profiles used before the lift's scan: a tie there keeps it.
PROFILES_VARIANCE = {"lift": 25.0}


def load_run(path: Path) -> dict:
    """A run's config and its trials by column; ConfigError (one line) for a file that is not
    a run JSON of ``irl train``."""
    d = read_json(path, RUN_JSON)
    try:
        cols, rows, cfg = d["columns"], d["trials"], d["config"]
        col = {c: [r[i] for r in rows] for i, c in enumerate(cols)}
        for k in ("steps", "total_reward", "terminal"):
            if k not in col:
                raise KeyError(f"column {k!r}")
        plant = cfg["plant"]["name"]
        _ = cfg["algorithm"]["name"], cfg["seed"]
    except (KeyError, TypeError, IndexError) as e:
        raise not_of_kind(path, RUN_JSON, e) from None
    if plant not in FIGURES and not plant.startswith("gym:"):
        raise ConfigError(f"{path}: unknown plant {plant!r}")
    if not rows:
        raise ConfigError(f"{path}: a run without trials")
    return {"path": path, "config": cfg, **col}


def run_files(paths: list[str]) -> list[Path]:
    """The run JSONs named, a folder standing for every run JSON in it (``irl sweep``'s)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(q for q in p.glob("*.json")
                          if q.is_file() and not q.name.endswith(".weights.json"))
        else:
            out.append(p)
    if not out:
        raise ConfigError(f"no run JSON in {' '.join(paths)}")
    return out


def run_row(run: dict, threshold: float, late=(200, 300)) -> dict:
    r, s, term = np.array(run["total_reward"]), np.array(run["steps"]), np.array(run["terminal"])
    hit = trials_to_threshold(r, s, threshold)
    dt = run["config"]["plant"].get("params", {}).get("dt") or 0.1  # the thesis's plants: 0.1
    lo, hi = late
    out = {
        "algorithm": run["config"]["algorithm"]["name"],
        "seed": run["config"]["seed"],
        "trials": len(r),
        "to_threshold": hit,
        "plant_hours_to_threshold": float(s[:hit].sum() * dt / 3600) if hit else None,
        "wall_s": run["wall_s"][-1] if run.get("wall_s") else None,
    }
    if len(r) >= hi:
        out["late_average"] = step_weighted_average(r[lo:hi], s[lo:hi])
        out["late_min_window"] = float(step_weighted_curve(r[lo:hi], s[lo:hi]).min())
        out["late_bound_fraction"] = float(term[lo:hi].mean())
    if len(r) >= 200:
        out["at200_average"] = step_weighted_average(r[190:200], s[190:200])
    out["last100_average"] = step_weighted_average(r[-100:], s[-100:])
    out["last100_bound_fraction"] = float(term[-100:].mean())
    # A sweep's ``stop.after_average``: the N trials after the run's own threshold.
    after = (run["config"].get("stop") or {}).get("after_average") or 0
    if hit and after and len(r) >= hit + after:
        out["after"] = after
        out["after_average"] = step_weighted_average(r[hit:hit + after], s[hit:hit + after])
        out["after_bound_fraction"] = float(term[hit:hit + after].mean())
    return out


def plant_of(runs: list[dict]) -> str:
    names = {r["config"]["plant"]["name"] for r in runs}
    if len(names) != 1:
        raise ConfigError(f"one plant per report, got {sorted(names)}")
    return names.pop()


def censored_median(rs: list[dict]) -> str:
    """Median [range] of trials to the threshold over seeds, where a seed that did not reach it
    counts as "more than the trials it ran" (a censored value) instead of being dropped; the
    range is over the seeds that reached it, and the others are listed by their trials."""
    hits = sorted(r["to_threshold"] for r in rs if r["to_threshold"] is not None)
    if not hits:
        return "not reached"
    key = sorted((math.inf if r["to_threshold"] is None else r["to_threshold"], r["trials"])
                 for r in rs)
    n = len(key)
    lo, hi = key[(n - 1) // 2], key[n // 2]  # the middle one, or the middle two
    if lo[0] == math.inf:
        mid = f">{lo[1]}"
    elif hi[0] == math.inf:
        # hi ran hi[1] trials without reaching it: the mean of the middle two exceeds this.
        mid = f">{int(np.median([lo[0], hi[1]]))}"
    else:
        mid = str(int(np.median([lo[0], hi[0]])))
    span = f"{hits[0]}-{hits[-1]}" if len(hits) > 1 else str(hits[0])
    missed = [str(r["trials"]) for r in rs if r["to_threshold"] is None]
    return f"{mid} [{span}" + (f"; not within {', '.join(missed)}]" if missed else "]")


def summary_table(rows: list[dict], plant: str = "cartpole",
                  threshold: float | None = None) -> list[str]:
    """Per algorithm: median and range over seeds of trials-to-threshold, beside the thesis."""
    spec = FIGURES.get(plant, {"thesis": {}, "threshold": None})
    threshold = spec["threshold"] if threshold is None else threshold
    by: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        by[r["name"]].append(r)
    out = [f"| algorithm | seeds | trials to {threshold:g}: median [range] | reached | thesis | "
           "avg. 201-300 (mean) | unacceptable 201-300 (pooled) | avg. 191-200 (mean) |",
           "|---|---|---|---|---|---|---|---|"]
    for name, rs in sorted(by.items()):
        hits = [r["to_threshold"] for r in rs if r["to_threshold"] is not None]
        med = censored_median(rs)
        late = [r["late_average"] for r in rs if "late_average" in r]
        bound = [r["late_bound_fraction"] for r in rs if "late_bound_fraction" in r]
        at200 = [r["at200_average"] for r in rs if "at200_average" in r]
        by_level = (spec["thesis"] if threshold == spec["threshold"]
                    else spec.get("thesis_at", {}).get(threshold, {}))
        thesis = by_level.get(rs[0]["algorithm"], "-")
        late_s = f"{np.mean(late):.3f} | {np.mean(bound):.1%}" if late else "- | -"
        at200_s = f"{np.mean(at200):.3f}" if at200 else "-"
        out.append(f"| {name} | {len(rs)} | {med} | {len(hits)}/{len(rs)} | {thesis} | "
                   f"{late_s} | {at200_s} |")
    return out


def _median_range(values: list[float], fmt: str) -> str:
    return (f"{format(float(np.median(values)), fmt)} "
            f"[{format(min(values), fmt)}-{format(max(values), fmt)}]")


def after_table(rows: list[dict], threshold: float) -> list[str]:
    """Per algorithm, for runs that went on N trials past their threshold (a sweep's
    ``stop.after_average``): trials and plant time to it, and the N trials after it, each a
    median [range] over seeds. [] when no run did."""
    by: dict[str, list[dict]] = defaultdict(list)
    for r in rows:
        if "after_average" in r:
            by[r["name"]].append(r)
    if not by:
        return []
    n = sorted({r["after"] for rs in by.values() for r in rs})
    n_s = "/".join(map(str, n))
    out = [f"| algorithm | seeds | trials to {threshold:g}: median [range] | plant time to it "
           f"[h] | avg. of the {n_s} trials after: median [range] | unacceptable in them: "
           "median [range] |", "|---|---|---|---|---|---|"]
    for name, rs in sorted(by.items()):
        hits = [r["to_threshold"] for r in rs]
        hours = [r["plant_hours_to_threshold"] for r in rs]
        out.append(f"| {name} | {len(rs)} | {int(np.median(hits))} [{min(hits)}-{max(hits)}] | "
                   f"{_median_range(hours, '.2f')} | "
                   f"{_median_range([r['after_average'] for r in rs], '.3f')} | "
                   f"{_median_range([r['after_bound_fraction'] for r in rs], '.1%')} |")
    return out


def variance_choice(rows: list[dict], keep: float | None = None) -> list[str]:
    """The variance scan's rule (issue 13, fixed in docs/results.md before its figures were
    in), per member (algorithm and variant without the variance) run at several exploration
    variances: the variance at which the most seeds reach the threshold, ties broken by the
    lower median of trials to it, a seed that did not reach it counted as beyond any that did.
    Only the seeds that every variance of the member ran take part. Ties left (the same count
    and median) go to ``keep`` (the profiles' variance) if it is among them, else to the lower
    variance. One table row per member; [] when no member ran at two variances."""
    by: dict[str, dict[float, dict[int, dict]]] = defaultdict(lambda: defaultdict(dict))
    for r in rows:
        by[r["member"]][r["variance"]][r["seed"]] = r
    out = []
    for member, at in sorted(by.items()):
        if len(at) < 2:
            continue
        seeds = sorted(set.intersection(*(set(v) for v in at.values())))
        if not seeds:
            continue
        score = {}
        for v, runs in at.items():
            hits = [runs[s]["to_threshold"] for s in seeds]
            reached = sum(h is not None for h in hits)
            median = float(np.median([math.inf if h is None else h for h in hits]))
            score[v] = (-reached, median, v != keep, v)
        chosen = min(score, key=score.__getitem__)
        cells = [f"{-score[v][0]}/{len(seeds)}, "
                 + ("-" if math.isinf(score[v][1]) else f"{score[v][1]:g}") for v in sorted(at)]
        out.append(f"| {member} | {', '.join(map(str, seeds))} | "
                   + " | ".join(f"{v:g}: {c}" for v, c in zip(sorted(at), cells, strict=True))
                   + f" | **{chosen:g}** |")
    if not out:
        return []
    width = max(line.count("|") for line in out) - 4
    return ["| member | seeds | " + " | ".join(["variance: reached, median trials"] * width)
            + " | chosen |", "|---|---|" + "---|" * width + "---|", *out]


def plot_runs(groups: dict[str, list[dict]], out: Path, threshold: float,
              plant: str = "cartpole", window: int = 10, clock: str = "lockstep") -> Path:
    """Per algorithm: the mean over seeds with its min-max band, to the shortest run's end,
    and every seed's own curve, thin, to its end (runs stop at the threshold or a cap)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.8), dpi=110)
    for name, runs in sorted(groups.items()):
        curves = [step_weighted_curve(r["total_reward"], r["steps"], window) for r in runs]
        n = min(len(c) for c in curves)
        C = np.stack([c[:n] for c in curves])
        x = np.arange(window, window + n)
        seeds = ", ".join(str(r["config"]["seed"]) for r in runs)
        what = f"mean of seeds {seeds}" if len(runs) > 1 else f"seed {seeds}"
        (line,) = ax.plot(x, C.mean(0), lw=2, label=f"{name} ({what})")
        ax.fill_between(x, C.min(0), C.max(0), alpha=0.2, color=line.get_color())
        if len(runs) > 1:
            for c in curves:
                ax.plot(np.arange(window, window + len(c)), c, lw=0.6, alpha=0.5,
                        color=line.get_color())
    ax.axhline(threshold, ls="--", color="k", lw=1, label=f"threshold {threshold}")
    ax.set(xlabel="trial", ylabel=f"average reinforcement (step-weighted, {window} trials)",
           ylim=ylim(plant), title=f"{FIGURES.get(plant, {}).get('title', plant)}, {clock}")
    if max(len(r["steps"]) for rs in groups.values() for r in rs) > 1000:
        ax.set_xscale("log")
    return save_figure(fig, ax, out)


def report(paths: list[str], out: str | None, threshold: float | None = None,
           first: int | None = None, window: int = 10) -> str:
    """Tables (per run, per algorithm) and, with ``out``, the curves; ``first`` keeps only each
    run's first trials (to compare runs of different lengths); ``window`` smooths the curves
    only (the tables' thresholds are always over 10 trials)."""
    runs = [load_run(p) for p in run_files(paths)]
    plant = plant_of(runs)
    threshold = thesis_threshold(plant) if threshold is None else threshold
    if threshold is None:
        raise ConfigError(f"plant {plant!r} has no threshold in the thesis: give --threshold")
    if first is not None:
        for run in runs:
            for k in ("steps", "total_reward", "terminal", "wall_s", "x0"):
                if k in run:
                    run[k] = run[k][:first]
    t = f"{threshold:g}"
    lines = [f"| algorithm | seed | trials run | trials to {t} | plant time to {t} | "
             "avg. trials 201-300 | worst 10-trial window 201-300 | unacceptable 201-300 | "
             "avg. last 100 | unacceptable last 100 |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    groups: dict[str, list[dict]] = defaultdict(list)
    rows = []
    # Runs of one algorithm with different exploration variances are told apart by it.
    variances: dict[str, set] = defaultdict(set)
    for run in runs:
        variances[run["config"]["algorithm"]["name"]].add(_variance(run))
    for run in runs:
        row = run_row(run, threshold)
        several = len(variances[row["algorithm"]]) > 1
        row["name"] = row["algorithm"] + _variant(run, several)
        row["member"], row["variance"] = row["algorithm"] + _variant(run), _variance(run)
        rows.append(row)
        groups[row["name"]].append(run)

        def f(v, fmt):
            return "-" if v is None else format(v, fmt)

        lines.append(
            f"| {row['name']} | {row['seed']} | {row['trials']} | "
            f"{f(row['to_threshold'], 'd')} | {f(row['plant_hours_to_threshold'], '.2f')} h | "
            f"{f(row.get('late_average'), '.3f')} | {f(row.get('late_min_window'), '.3f')} | "
            f"{f(row.get('late_bound_fraction'), '.1%')} | {row['last100_average']:.3f} | "
            f"{row['last100_bound_fraction']:.1%} |"
        )
    lines += ["", *summary_table(rows, plant, threshold)]
    if after := after_table(rows, threshold):  # only the runs that reached it and went on
        lines += ["", *after]
    if choice := variance_choice(rows, keep=PROFILES_VARIANCE.get(plant)):
        lines += ["", "The variance scan's choice (docs/results.md says the rule):", "",
                  *choice]
    if out:
        png = plot_runs(groups, Path(out), threshold, plant, window)
        lines.append(f"\n![learning curves]({png.name})")
    return "\n".join(lines)


def _variance(run: dict):
    return run["config"].get("distribution", {}).get("variance")


def _variant(run: dict, with_variance: bool = False) -> str:
    mb = run["config"]["algorithm"].get("minibatch", MINIBATCH_DEFAULT)
    plain = run["config"]["algorithm"]["name"] == "rawc" or mb == MINIBATCH_DEFAULT
    tags = [] if plain else [f"minibatch {mb}"]
    if with_variance:
        tags.append(f"variance {_variance(run):g}")
    init = run["config"]["algorithm"].get("hidden_init_variance")
    if init not in (None, "1/d"):  # SPEC-NOTES 13: the initial hidden weights' variance
        tags.append(f"initial weights N(0, {init:g})")
    return f" ({', '.join(tags)})" if tags else ""
