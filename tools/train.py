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
from irl.core.runner import Lockstep
from irl.services.archive import ArchiveError, read_archive, write_archive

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
               progress: bool | None = None, checkpoint_s: float = 60.0) -> list[Path]:
    """Several (profile, seed) runs, ``jobs`` at a time in spawned processes (one core each).
    One progress bar over the runs done (and, one run at a time, each run's own below it)."""
    if len(cfgs) == 1:
        return [train(cfgs[0], out_dir, progress=progress, checkpoint_s=checkpoint_s)]
    with progress_bar(progress, total=len(cfgs), desc="runs", unit="run") as bar:
        if jobs <= 1:
            out = []
            for c in cfgs:
                out.append(train(c, out_dir, progress=progress, leave=False,
                                 checkpoint_s=checkpoint_s))
                bar.update(1)
            return out
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # The workers draw no bars: several processes' bars on one terminal garble each other.
        task = functools.partial(train, out_dir=out_dir, progress=False,
                                 checkpoint_s=checkpoint_s)
        with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as ex:
            futures = [ex.submit(task, c) for c in cfgs]
            for _ in as_completed(futures):
                bar.update(1)
            return [f.result() for f in futures]  # in cfgs' order; the first failure raises


def run_stem(cfg: RunConfig, out_dir: str | Path) -> Path:
    """``<out>/<run_id>-seed<k>``: the run's JSON, weights and PNG are this with a suffix."""
    return Path(out_dir) / f"{cfg.run_id}-seed{cfg.seed}"


def checkpoint_path(cfg: RunConfig, out_dir: str | Path) -> Path:
    """``<stem>.lockstep.npz``: an unfinished run's state between two trials (removed once the
    run is finished)."""
    stem = run_stem(cfg, out_dir)
    return stem.with_name(stem.name + ".lockstep.npz")


CHECKPOINT_FORMAT, CHECKPOINT_VERSION = "irl-lockstep", 1


def write_checkpoint(path: Path, run: Lockstep, wall_s: list[float]) -> None:
    """The run's state (``Lockstep.state_dict``), its config and its trials' wall times."""
    write_archive(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION,
                  {"config": run.cfg.model_dump(mode="json"), "wall_s": wall_s},
                  run.state_dict())


def resume(run: Lockstep, path: Path) -> list[float] | None:
    """Pour the checkpoint at ``path`` into ``run`` (freshly built) if it is one of this run's
    config; its trials' wall times, or None (no checkpoint, or one of another config: the run
    starts afresh). A damaged checkpoint is one line on stderr, then a fresh start."""
    if not path.exists():
        return None
    try:
        header, arrays = read_archive(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION,
                                      {"config": dict, "wall_s": list})
        if not same_config(header["config"], run.cfg):
            return None
        run.load_state_dict({**header["state"], **arrays})
    except (ArchiveError, ValueError, TypeError, KeyError) as e:
        print(f"irl train: {path.name}: not resumed, starting afresh ({e})", file=sys.stderr)
        return None
    return [float(w) for w in header["wall_s"]]


def same_config(recorded: dict[str, Any], cfg: RunConfig) -> bool:
    """Whether a recorded config is ``cfg``, fields added since taking their defaults."""
    try:
        return RunConfig.from_recorded(recorded) == cfg
    except ValueError:  # not a config (pydantic's ValidationError is one)
        return False


def train(cfg: RunConfig, out_dir: str | Path, duration_s: float | None = None,
          quiet: bool = False, progress: bool | None = None, leave: bool = True,
          checkpoint_s: float = 60.0) -> Path:
    """One lockstep run; stops at cfg.stop (trials / average) or after ``duration_s`` of wall
    time (default: cfg.stop.duration_s), always writing its JSON (trials; ``finished`` once
    the run has stopped), its final weights (``.weights.json``) and PNG. ``quiet``: no line
    every 10 trials. ``progress``: a bar over the trials (``progress_enabled``; total: the
    stop rule's trials, if it has a cap), the last 10 trials' step-weighted average beside it;
    ``leave``: the bar stays when the run is done.

    Every ``checkpoint_s`` of wall time (0: after every trial) the run's whole state goes to
    ``checkpoint_path`` with the JSON; a run started again with the same config goes on from
    there (a sweep's run killed with its machine loses at most that much). Where it checkpoints
    changes nothing of what it computes (tests/test_lockstep_resume.py)."""
    limit = duration_s if duration_s is not None else cfg.stop.duration_s
    st = cfg.stop
    if st.trials is None and st.average is None and st.steps is None and limit is None:
        raise ValueError("a lockstep run needs stop.trials, stop.steps, stop.average or a "
                         "duration")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = run_stem(cfg, out)
    ck = checkpoint_path(cfg, out)
    run = Lockstep(cfg)
    wall = resume(run, ck)
    if wall is None:
        wall = []
    elif not quiet:
        tqdm.write(f"{cfg.run_id} seed {cfg.seed}: resumed at trial {len(wall)} ({ck.name})")
    t0 = time.monotonic() - (wall[-1] if wall else 0.0)  # wall times go on from the last
    started = last_save = last_checkpoint = time.monotonic()
    bar = progress_bar(progress, total=cfg.stop.trials, initial=len(wall),
                       desc=f"{cfg.run_id} seed {cfg.seed}", unit="trial", leave=leave)
    with bar:
        while not (run.trials and run.stopped()):
            run.trial()
            now = time.monotonic()
            wall.append(round(now - t0, 2))
            _show(bar, run, now - t0, quiet)
            if now - last_checkpoint >= checkpoint_s:
                write_checkpoint(ck, run, wall)
                last_checkpoint = now
            if now - last_save > 10:  # the JSON too: a crash loses at most ~10 s of the curve
                _save(stem, cfg, _rows(run, wall), finished=False)
                last_save = now
            if limit is not None and now - started >= limit:
                break
    res = run.result()
    # The learned weights, for evaluation (e.g. MIMO's robustness, 7.4.3) or a new run.
    stem.with_suffix(".weights.json").write_text(json.dumps({
        "config": cfg.model_dump(mode="json"), "trials": len(res.trials),
        "actor": res.algorithm.actor.get_flat().tolist(),
        "critic": res.algorithm.critic.get_flat().tolist()}))
    rows = _rows(run, wall)
    _plot(stem, cfg, rows)
    _save(stem, cfg, rows, finished=True)  # a run is done once its JSON says so (irl sweep)
    ck.unlink(missing_ok=True)
    return stem.with_suffix(".json")


COLUMNS = ["steps", "total_reward", "terminal", "wall_s", "x0"]


def _rows(run: Lockstep, wall: list[float]) -> list[list]:
    """The JSON's rows (COLUMNS) of the run's trials."""
    return [[t.steps, t.total_reward, t.terminal, w, list(t.x0)]
            for t, w in zip(run.trials, wall, strict=True)]


def _save(stem: Path, cfg: RunConfig, rows: list[list], finished: bool) -> None:
    tmp = stem.with_name(stem.name + ".json.tmp")  # renamed: a reader never sees half
    tmp.write_text(json.dumps({"config": cfg.model_dump(mode="json"), "columns": COLUMNS,
                               "trials": rows, "finished": finished}))
    tmp.replace(stem.with_suffix(".json"))


def _show(bar: tqdm, run: Lockstep, elapsed: float, quiet: bool) -> None:
    """The bar's step (with the last 10 trials' step-weighted average), and a line every 10
    trials unless ``quiet``."""
    last = run.trials[-10:]
    avg = sum(t.total_reward for t in last) / max(1, sum(t.steps for t in last))
    if not bar.disable:
        bar.set_postfix_str(f"avg10 {avg:+.3f}", refresh=False)
        bar.update(1)  # draws at most every tqdm's mininterval: no slower for short trials
    n = len(run.trials)
    if n % 10 == 0 and not quiet:
        c = step_weighted_curve([t.total_reward for t in last], [t.steps for t in last])
        # tqdm.write: the same line on stdout, the bar (stderr) cleared and redrawn around it
        tqdm.write(f"{run.cfg.algorithm.name} seed {run.cfg.seed} trial {n:>5}  avg10 "
                   f"{c[-1]:+.3f}  updates {run.algo.total_updates}  {elapsed:7.1f}s")
        sys.stdout.flush()


def _plot(stem: Path, cfg: RunConfig, rows: list[list]) -> None:
    from irl.tools.plots import plot_curve

    plot_curve([r[1] for r in rows], [r[0] for r in rows], cfg.model_dump(mode="json"),
               stem.with_suffix(".png"))
