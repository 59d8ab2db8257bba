"""``irl train``: the lockstep run in one process (core/runner.py), for long experiments.

Writes ``<out>/<run_id>-seed<k>.json`` (config and per-trial steps, reward, end) and a
learning-curve PNG; the figures in docs/results.md come from these files.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from irl.core.config import RunConfig
from irl.core.metrics import step_weighted_curve
from irl.core.runner import run_lockstep


def train_many(cfgs: list[RunConfig], out_dir: str | Path, jobs: int = 1) -> list[Path]:
    """Several (profile, seed) runs, ``jobs`` at a time in spawned processes (one core each)."""
    if jobs <= 1 or len(cfgs) == 1:
        return [train(c, out_dir) for c in cfgs]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as ex:
        return list(ex.map(train, cfgs, [out_dir] * len(cfgs)))


def run_stem(cfg: RunConfig, out_dir: str | Path) -> Path:
    """``<out>/<run_id>-seed<k>``: the run's JSON, weights and PNG are this with a suffix."""
    return Path(out_dir) / f"{cfg.run_id}-seed{cfg.seed}"


def train(cfg: RunConfig, out_dir: str | Path, duration_s: float | None = None,
          quiet: bool = False) -> Path:
    """One lockstep run; stops at cfg.stop (trials / average) or after ``duration_s`` of wall
    time (default: cfg.stop.duration_s), always writing its JSON (trials; ``finished`` once
    the run has stopped), its final weights (``.weights.json``) and PNG. ``quiet``: no line
    every 10 trials."""
    import torch

    torch.set_num_threads(1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = run_stem(cfg, out)
    rows: list[list] = []
    t0 = time.monotonic()
    limit = duration_s if duration_s is not None else cfg.stop.duration_s
    last_save = t0

    def save(finished: bool = False) -> None:
        tmp = stem.with_name(stem.name + ".json.tmp")  # renamed: a reader never sees half
        tmp.write_text(json.dumps(
            {"config": cfg.model_dump(mode="json"), "columns": ["steps", "total_reward",
             "terminal", "wall_s", "x0"], "trials": rows, "finished": finished}))
        tmp.replace(stem.with_suffix(".json"))

    def on_trial(rec, algo) -> bool:
        nonlocal last_save
        now = time.monotonic()
        rows.append([rec.steps, rec.total_reward, rec.terminal, round(now - t0, 2),
                     list(rec.x0)])
        if len(rows) % 10 == 0 and not quiet:
            c = step_weighted_curve([r[1] for r in rows[-10:]], [r[0] for r in rows[-10:]])
            print(f"{cfg.algorithm.name} seed {cfg.seed} trial {len(rows):>5}  avg10 "
                  f"{c[-1]:+.3f}  updates {algo.total_updates}  {now - t0:7.1f}s", flush=True)
        if now - last_save > 10:  # a crash loses at most ~10 s of a long run
            save()
            last_save = now
        return limit is not None and now - t0 >= limit

    res = run_lockstep(cfg, on_trial=on_trial)
    # The learned weights, for evaluation (e.g. MIMO's robustness, 7.4.3) or a new run.
    stem.with_suffix(".weights.json").write_text(json.dumps({
        "config": cfg.model_dump(mode="json"), "trials": len(rows),
        "actor": res.algorithm.actor.get_flat().tolist(),
        "critic": res.algorithm.critic.get_flat().tolist()}))
    _plot(stem, cfg, rows)
    save(finished=True)  # last: a run is done once its JSON says so (irl sweep resumes by it)
    return stem.with_suffix(".json")


def _plot(stem: Path, cfg: RunConfig, rows: list[list]) -> None:
    from irl.tools.plots import plot_curve

    plot_curve([r[1] for r in rows], [r[0] for r in rows], cfg.model_dump(mode="json"),
               stem.with_suffix(".png"))
