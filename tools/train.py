"""``irl train``: the lockstep run in one process (core/runner.py), for long experiments.

Writes ``<out>/<run_id>-seed<k>.json`` (config and per-trial steps, reward, end) and a
learning-curve PNG; the figures in docs/results.md come from these files.

Progress bars (tqdm) go to stderr only, so stdout and the files are the same with or without
them: by default they are drawn only when stderr is a terminal; ``IRL_PROGRESS=1`` forces them
on (e.g. under ``tee`` or in a test), ``IRL_PROGRESS=0`` off (``progress_bar``).
"""

from __future__ import annotations

import functools
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from irl.core.config import RunConfig
from irl.core.metrics import step_weighted_curve
from irl.core.runner import run_lockstep

PROGRESS_ENV = "IRL_PROGRESS"
_ON, _OFF = {"1", "true", "yes", "on"}, {"0", "false", "no", "off"}


def progress_enabled(progress: bool | None = None) -> bool | None:
    """Whether to draw progress bars: ``progress`` if given, else ``IRL_PROGRESS`` (1/0) if set,
    else None: tqdm decides (a bar only on a terminal, so logs and pipes stay clean)."""
    if progress is not None:
        return progress
    v = os.environ.get(PROGRESS_ENV, "").strip().lower()
    return True if v in _ON else False if v in _OFF else None


def progress_bar(progress: bool | None = None, **kw: Any) -> tqdm:
    """A tqdm bar on stderr (never stdout: what the tools print there is their output), shown
    as ``progress_enabled`` says; ``kw`` as tqdm's (total, desc, unit, leave, ...)."""
    on = progress_enabled(progress)
    return tqdm(file=sys.stderr, disable=None if on is None else not on, dynamic_ncols=True,
                **kw)


def train_many(cfgs: list[RunConfig], out_dir: str | Path, jobs: int = 1,
               progress: bool | None = None) -> list[Path]:
    """Several (profile, seed) runs, ``jobs`` at a time in spawned processes (one core each).
    One progress bar over the runs done (and, one run at a time, each run's own below it)."""
    if len(cfgs) == 1:
        return [train(cfgs[0], out_dir, progress=progress)]
    with progress_bar(progress, total=len(cfgs), desc="runs", unit="run") as bar:
        if jobs <= 1:
            out = []
            for c in cfgs:
                out.append(train(c, out_dir, progress=progress, leave=False))
                bar.update(1)
            return out
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # The workers draw no bars: several processes' bars on one terminal garble each other.
        task = functools.partial(train, out_dir=out_dir, progress=False)
        with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as ex:
            futures = [ex.submit(task, c) for c in cfgs]
            for _ in as_completed(futures):
                bar.update(1)
            return [f.result() for f in futures]  # in cfgs' order; the first failure raises


def run_stem(cfg: RunConfig, out_dir: str | Path) -> Path:
    """``<out>/<run_id>-seed<k>``: the run's JSON, weights and PNG are this with a suffix."""
    return Path(out_dir) / f"{cfg.run_id}-seed{cfg.seed}"


def train(cfg: RunConfig, out_dir: str | Path, duration_s: float | None = None,
          quiet: bool = False, progress: bool | None = None, leave: bool = True) -> Path:
    """One lockstep run; stops at cfg.stop (trials / average) or after ``duration_s`` of wall
    time (default: cfg.stop.duration_s), always writing its JSON (trials; ``finished`` once
    the run has stopped), its final weights (``.weights.json``) and PNG. ``quiet``: no line
    every 10 trials. ``progress``: a bar over the trials (``progress_enabled``; total: the
    stop rule's trials, if it has a cap), the last 10 trials' step-weighted average beside it;
    ``leave``: the bar stays when the run is done."""
    import torch

    torch.set_num_threads(1)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = run_stem(cfg, out)
    rows: list[list] = []
    t0 = time.monotonic()
    limit = duration_s if duration_s is not None else cfg.stop.duration_s
    last_save = t0
    bar = progress_bar(progress, total=cfg.stop.trials, desc=f"{cfg.run_id} seed {cfg.seed}",
                       unit="trial", leave=leave)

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
        if not bar.disable:  # over the last (up to) 10 trials, as step_weighted_curve
            last = rows[-10:]
            avg = sum(r[1] for r in last) / max(1, sum(r[0] for r in last))
            bar.set_postfix_str(f"avg10 {avg:+.3f}", refresh=False)
            bar.update(1)  # draws at most every tqdm's mininterval: no slower for short trials
        if len(rows) % 10 == 0 and not quiet:
            c = step_weighted_curve([r[1] for r in rows[-10:]], [r[0] for r in rows[-10:]])
            # tqdm.write: the same line on stdout, the bar (stderr) cleared and redrawn around it
            tqdm.write(f"{cfg.algorithm.name} seed {cfg.seed} trial {len(rows):>5}  avg10 "
                       f"{c[-1]:+.3f}  updates {algo.total_updates}  {now - t0:7.1f}s")
            sys.stdout.flush()
        if now - last_save > 10:  # a crash loses at most ~10 s of a long run
            save()
            last_save = now
        return limit is not None and now - t0 >= limit

    with bar:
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
