"""``irl sweep SPEC.toml``: many ``irl train`` runs, each a task of Ray.

A spec is profiles x seeds x overrides, with stop rules in plant terms only (trials, a threshold
reached plus N trials: ``stop.after_average``), never wall time, so no result depends on the
machine's speed or load::

    out = "docs/results/cartpole"          # every run's JSON (and weights, PNG) goes here
    seeds = [1, 2, 3, 4, 5]

    [[group]]
    profiles = ["cartpole-irawc", "cartpole-irawc-lambda"]
    stop = {trials = 3000, average = 0.75, after_average = 300}  # replaces the profile's
    set = {"algorithm.backend" = "numba"}    # optional: overrides, as ``--set``
    scan = {"distribution.variance" = [10.0, 25.0]}  # optional: one run per value
    seeds = [1, 2, 3]                         # optional: the group's own seeds
    tag = "init1"                             # optional: appended to the group's run ids

A run's id is its profile's, then ``-<tag>``, then ``-<field><value>`` per scanned field (a
value's "." written "p": ``variance0p003``), and its files are
``<out>/<run_id>-seed<k>.*`` (``irl.tools.train.run_stem``). A run whose JSON says
``finished`` with the same config is skipped, so a second invocation resumes; a run that fails
is reported (one line) and the others go on; the exit status says whether any failed. A run
cut short (its machine stopped, the sweep killed) goes on from the checkpoint it left beside
its JSON, at most a minute of it lost (``irl.tools.train.train``).

The engine is Ray: ``ray.init()`` starts a local one on this machine's cores (one run per core);
``--address`` joins a running cluster (``ray start --head`` on one host, ``ray start --address``
on the others), where each run is scheduled on any node with a free CPU.

Besides its lines, a sweep draws a progress bar over the runs to do, the failed ones beside it,
on stderr as ``irl.tools.train.progress_bar`` says (a terminal, or ``IRL_PROGRESS=1``); the
lines are written around it (``tqdm.write``), the same with or without it.
"""

from __future__ import annotations

import itertools
import json
import sys
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from irl.core.config import ConfigError, RunConfig
from irl.tools.profiles import build_config
from irl.tools.train import progress_bar, run_stem, same_config

SPEC_KEYS = {"out", "seeds", "group"}
GROUP_KEYS = {"profiles", "stop", "set", "scan", "seeds", "tag"}


@dataclass
class Run:
    cfg: RunConfig
    json: Path

    @property
    def name(self) -> str:
        return f"{self.cfg.run_id} seed {self.cfg.seed}"

    def finished(self) -> bool:
        """Its JSON is there, says finished, and was run with this config (read as a config:
        a field added since with its default is no change)."""
        try:
            d = json.loads(self.json.read_text())
            return d.get("finished") is True and same_config(d["config"], self.cfg)
        except (OSError, ValueError, KeyError, TypeError):
            return False


def load_spec(path: str | Path) -> tuple[Path, list[Run]]:
    """The spec's output folder and its runs in order; ConfigError (one line) for a bad spec."""
    path = Path(path)
    try:
        spec = tomllib.loads(path.read_text())
    except OSError as e:
        raise ConfigError(f"sweep {path}: cannot read ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"sweep {path}: not valid TOML: {e}") from None
    if unknown := set(spec) - SPEC_KEYS:
        raise ConfigError(f"sweep {path}: unknown key(s) {sorted(unknown)}; known: "
                          f"{sorted(SPEC_KEYS)}")
    if "out" not in spec or not spec.get("group"):
        raise ConfigError(f"sweep {path}: needs out = \"DIR\" and at least one [[group]]")
    out = Path(spec["out"])
    runs: list[Run] = []
    for i, g in enumerate(spec["group"], 1):
        where = f"sweep {path}, group {i}"
        if unknown := set(g) - GROUP_KEYS:
            raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; known: "
                              f"{sorted(GROUP_KEYS)}")
        if not g.get("profiles"):
            raise ConfigError(f"{where}: needs profiles = [...]")
        seeds = g.get("seeds", spec.get("seeds", [1]))
        stop = g.get("stop")  # the runs' whole stop rule: the profile's is replaced
        if not isinstance(stop, dict) or not stop.get("trials"):
            raise ConfigError(f"{where}: needs stop = {{trials = N, ...}} (a cap in trials; "
                              "average and after_average optional)")
        if "duration_s" in stop:
            raise ConfigError(f"{where}: stop.duration_s: a sweep stops in plant terms only "
                              "(trials, average, after_average)")
        scan = g.get("scan", {})
        for values in itertools.product(*scan.values()):
            point = dict(zip(scan, values, strict=True))
            for profile in g["profiles"]:
                base = build_config(profile)
                tag = (f"-{g['tag']}" if g.get("tag") else "") + "".join(
                    f"-{k.rsplit('.', 1)[-1]}{_value(v)}" for k, v in point.items())
                for seed in seeds:
                    try:
                        cfg = build_config(profile, {
                            **g.get("set", {}), **point, "stop": stop, "seed": seed,
                            "run_id": base.run_id + tag})
                    except ConfigError as e:
                        raise ConfigError(f"{where}, {profile}: {e}") from None
                    runs.append(Run(cfg, run_stem(cfg, out).with_suffix(".json")))
    names = [r.json for r in runs]
    if len(set(names)) != len(names):
        raise ConfigError(f"sweep {path}: two runs write the same file; scan or split them")
    return out, runs


def _value(v: Any) -> str:
    return (f"{v:g}" if isinstance(v, float) else str(v)).replace(".", "p")


def _train_task(cfg_json: str, out: str) -> str:
    """One run, in a Ray worker (its own process: torch and numba set up there)."""
    from irl.tools.train import train

    # No bar in a worker: its stderr is Ray's log file, and the driver's bar counts the runs.
    return str(train(RunConfig.model_validate_json(cfg_json), out, quiet=True, progress=False))


def sweep(spec: str | Path, address: str | None = None, jobs: int | None = None,
          stream=sys.stdout, progress: bool | None = None) -> int:
    """Run the spec's unfinished runs; returns the number that failed. ``progress``: the bar
    over the runs (``irl.tools.train.progress_enabled``)."""
    import ray

    out, runs = load_spec(spec)
    out.mkdir(parents=True, exist_ok=True)
    todo = [r for r in runs if not r.finished()]
    print(f"sweep {spec}: {len(runs)} runs, {len(runs) - len(todo)} finished already, "
          f"{len(todo)} to run, into {out}/", file=stream, flush=True)
    if not todo:
        return 0
    init: dict[str, Any] = {"address": address, "log_to_driver": False,
                            "include_dashboard": False, "configure_logging": False}
    if address is None:
        init["num_cpus"] = jobs
    ray.init(**{k: v for k, v in init.items() if v is not None or k == "address"})
    try:
        task = ray.remote(num_cpus=1)(_train_task)
        futures = {task.remote(r.cfg.model_dump_json(), str(out)): r for r in todo}
        return _follow(futures, len(todo), stream, progress)
    finally:
        ray.shutdown()


def _follow(futures: dict, total: int, stream, progress: bool | None = None) -> int:
    """Wait for the runs, a line per finished one and the sweep's progress."""
    import ray
    from tqdm import tqdm

    t0, done, failed = time.monotonic(), 0, []
    slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
    pending = list(futures)
    with progress_bar(progress, total=total, desc="sweep", unit="run") as bar:
        bar.set_postfix_str(f"{min(total, slots)} running, 0 failed", refresh=False)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=30.0)
            if not ready:
                bar.refresh()  # the elapsed time moves on while no run finishes
            for f in ready:
                run = futures[f]
                try:
                    ray.get(f)
                    done += 1
                    status = "done"
                except Exception as e:  # the run's own error, reported; the sweep goes on
                    failed.append(run.name)
                    status = "FAILED: " + " ".join(
                        str(getattr(e, "cause", e) or e).split())[-300:]
                left = total - done - len(failed)
                eta = ""
                if left:  # from the sweep's throughput so far (runs queue behind the slots)
                    s = (time.monotonic() - t0) / (done + len(failed)) * left
                    eta = (f", about {s / 60:.0f} min left" if s >= 90
                           else f", about {s:.0f} s left")
                bar.set_postfix_str(f"{min(left, slots)} running, {len(failed)} failed",
                                    refresh=False)
                bar.update(1)
                # tqdm.write: the bar is cleared and redrawn around the line where both share
                # a terminal (stdout and stderr); the line itself is as print wrote it.
                tqdm.write(f"[{done + len(failed)}/{total}] {run.name}: {status}  ({done} "
                           f"done, {min(left, slots)} running, {len(failed)} failed{eta})",
                           file=stream)
                stream.flush()
    print(f"sweep: {done} runs done, {len(failed)} failed"
          + (f": {', '.join(failed)}" if failed else "")
          + f", {(time.monotonic() - t0) / 60:.1f} min", file=stream, flush=True)
    return len(failed)
