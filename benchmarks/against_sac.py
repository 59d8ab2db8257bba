"""Side by side on the thesis's cart-pole: Stable-Baselines3's SAC and this project's profiles.

    python -m benchmarks.against_sac [--seeds 1 2 3 4 5] [--trials 300] [--greedy 100]
                                     [--profiles cartpole-irawc ...] [--out DIR] [--jobs 2]

Every learner meets the same plant, through the same trial protocol: the thesis's Cart-Pole
Swing-Up (7.2, B.1) with its random trial durations, a trial ending at the track bound
(``terminated``) or when its time runs out. SAC runs through the project's own gymnasium
environment ``irl/CartPoleSwingUp-v0`` with the plant's normalised features (7.2.1) as its
observation, SB3's defaults but gamma 0.95 (the profiles'); the project's profiles run as
``irl train`` runs them (lockstep, in process). Each run learns for ``--trials`` trials; then its
policy acts greedily (theta(x) for ours, SAC's mean action) for ``--greedy`` trials from initial
states drawn the same for every learner. Printed, per learner, one row: median [range] over
seeds of trials and of plant minutes to a 10-trial step-weighted average of 0.75 (SPEC-NOTES 14),
the step-weighted average and the share of trials ending at the bound over trials 201-300, and
the same two for the greedy trials.

Each run leaves ``<out>/<learner>-seed<k>.json`` (its trials, then its greedy trials); a run whose
file says ``finished`` is read, not rerun, so a second invocation only prints the table. SB3 is
the optional extra ``peers`` (``pip install -e .[peers]``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from irl.core.metrics import step_weighted_average, trials_to_threshold

THRESHOLD = 0.75
LATE = (200, 300)  # trials 201-300
GREEDY_SEED = 10_000  # the greedy trials' plant seed, plus the run's seed: the same for all
SAC_GAMMA = 0.95  # the cart-pole profiles' gamma; every other SAC setting is SB3's default


def cartpole_features_env():
    """``irl/CartPoleSwingUp-v0`` observing the plant's features instead of its raw state."""
    import gymnasium

    import irl.core.plants.gym_env  # noqa: F401  (registers the environments)

    env = gymnasium.make("irl/CartPoleSwingUp-v0")
    plant = env.unwrapped.plant
    box = gymnasium.spaces.Box(-np.inf, np.inf, (plant.feature_dim,), np.float64)
    return gymnasium.wrappers.TransformObservation(env, plant.features, box)


def _trial_row(steps: int, total: float, terminated: bool) -> list:
    return [steps, total, bool(terminated)]


def run_sac(seed: int, trials: int, greedy: int) -> dict:
    """SAC learning for ``trials`` trials, then ``greedy`` trials of its mean action."""
    import torch
    from stable_baselines3 import SAC
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    rows: list[list] = []

    class Trials(BaseCallback):  # one row per finished trial; stop after ``trials``
        def __init__(self) -> None:
            super().__init__()
            self.steps, self.total = 0, 0.0

        def _on_step(self) -> bool:
            self.steps += 1
            self.total += float(self.locals["rewards"][0])
            if self.locals["dones"][0]:
                info = self.locals["infos"][0]
                rows.append(_trial_row(self.steps, self.total,
                                       not info.get("TimeLimit.truncated", False)))
                self.steps, self.total = 0, 0.0
            return len(rows) < trials

    env = cartpole_features_env()
    model = SAC("MlpPolicy", env, gamma=SAC_GAMMA, seed=seed, verbose=0, device="cpu")
    t0 = time.monotonic()
    model.learn(total_timesteps=10**9, callback=Trials())
    wall = time.monotonic() - t0

    def act(obs: np.ndarray) -> np.ndarray:
        return model.predict(obs, deterministic=True)[0]

    ev = cartpole_features_env()
    return {"learner": "sac", "seed": seed, "trials": rows, "wall_s": wall,
            "greedy": greedy_trials(ev, act, seed, greedy),
            "settings": {"gamma": SAC_GAMMA, "sb3_defaults": True}}


def run_profile(profile: str, seed: int, trials: int, greedy: int, out: Path) -> dict:
    """One of the project's profiles as ``irl train`` runs it, then its greedy trials."""
    from irl.core.policy import make_policy
    from irl.tools.profiles import CLEAR, build_config
    from irl.tools.results import load_run
    from irl.tools.train import train

    cfg = build_config(profile, {"seed": seed, "stop.trials": trials, "stop.average": CLEAR,
                                 "stop.after_average": 0})
    path = train(cfg, out / "runs", quiet=True)
    run = load_run(path)
    w = json.loads(path.with_suffix(".weights.json").read_text())
    env = cartpole_features_env()
    plant = env.unwrapped.plant
    policy = make_policy(cfg, plant)
    policy.actor.set_flat(np.asarray(w["actor"], dtype=float))
    raw = env.unwrapped  # our policy acts on the raw state (it computes its features itself)
    return {"learner": profile, "seed": seed, "wall_s": run["wall_s"][-1],
            "trials": [_trial_row(*t) for t in zip(run["steps"], run["total_reward"],
                                                    run["terminal"], strict=True)],
            "greedy": greedy_trials(raw, policy.theta, seed, greedy),
            "settings": {"profile": profile}}


def greedy_trials(env, act, seed: int, n: int) -> list[list]:
    """``n`` trials of ``act(obs)``, the plant seeded ``GREEDY_SEED + seed`` once, so every
    learner of a seed meets the same initial states (each row ends with its own)."""
    rows = []
    obs, _ = env.reset(seed=GREEDY_SEED + seed)
    for _ in range(n):
        steps, total, x0 = 0, 0.0, env.unwrapped.plant.state.tolist()
        while True:
            obs, r, terminated, truncated, _ = env.step(act(obs))
            steps, total = steps + 1, total + float(r)
            if terminated or truncated:
                rows.append([*_trial_row(steps, total, terminated), x0])
                break
        obs, _ = env.reset()
    return rows


def run_one(task: tuple, trials: int, greedy: int, out: Path) -> dict:
    """A (learner, seed) task, or its finished file read back."""
    learner, seed = task
    path = out / f"{learner}-seed{seed}.json"
    if path.exists() and (d := json.loads(path.read_text())).get("finished") \
            and len(d["trials"]) >= trials and len(d["greedy"]) >= greedy:
        return d
    d = run_sac(seed, trials, greedy) if learner == "sac" else \
        run_profile(learner, seed, trials, greedy, out)
    d["finished"] = True
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(d))
    tmp.replace(path)
    return d


def row_of(d: dict, dt: float = 0.1) -> dict:
    """One run's figures: trials and plant minutes to the threshold, late and greedy ones."""
    s, r, term = (np.array(c) for c in zip(*d["trials"], strict=True))
    hit = trials_to_threshold(r, s, THRESHOLD)
    lo, hi = LATE
    gs, gr, gterm = (np.array(c) for c in list(zip(*d["greedy"], strict=True))[:3]) \
        if d["greedy"] else (np.ones(1), np.zeros(1), np.zeros(1))
    return {"to": hit, "minutes": float(s[:hit].sum() * dt / 60) if hit else None,
            "late": step_weighted_average(r[lo:hi], s[lo:hi]) if len(r) >= hi else None,
            "late_bound": float(term[lo:hi].mean()) if len(r) >= hi else None,
            "greedy": step_weighted_average(gr, gs), "greedy_bound": float(gterm.mean())}


def _med(xs: list, fmt: str) -> str:
    got = [x for x in xs if x is not None]
    if not got:
        return "-"
    miss = len(xs) - len(got)
    return (f"{np.median(got):{fmt}} [{min(got):{fmt}}, {max(got):{fmt}}]"
            + (f", {miss} not" if miss else ""))


def table(runs: list[dict]) -> list[str]:
    by: dict[str, list[dict]] = {}
    for d in runs:
        by.setdefault(d["learner"], []).append(row_of(d))
    out = ["| learner | seeds | trials to 0.75 | plant minutes to 0.75 | avg. 201-300 | "
           "at the bound 201-300 | greedy avg. | greedy at the bound |",
           "|---|---|---|---|---|---|---|---|"]
    for name, rs in by.items():
        def col(k: str, fmt: str, rs: list[dict] = rs) -> str:
            return _med([x[k] for x in rs], fmt)
        out.append(f"| {name} | {len(rs)} | {col('to', '.0f')} | {col('minutes', '.1f')} | "
                   f"{col('late', '.3f')} | {col('late_bound', '.1%')} | {col('greedy', '.3f')} "
                   f"| {col('greedy_bound', '.1%')} |")
    return out


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--trials", type=int, default=300, help="learning trials per run")
    ap.add_argument("--greedy", type=int, default=100, help="greedy trials after learning")
    ap.add_argument("--profiles", nargs="+", default=["cartpole-irawc"])
    ap.add_argument("--no-sac", action="store_true", help="only the project's profiles")
    ap.add_argument("--out", type=Path, default=Path("docs/results/against-sac"))
    ap.add_argument("--jobs", type=int, default=2, help="runs at a time (one core each)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    learners = ([] if a.no_sac else ["sac"]) + a.profiles
    tasks = [(name, seed) for name in learners for seed in a.seeds]
    args = ([a.trials] * len(tasks), [a.greedy] * len(tasks), [a.out] * len(tasks))
    if a.jobs <= 1:
        runs = [run_one(t, a.trials, a.greedy, a.out) for t in tasks]
    else:
        with ProcessPoolExecutor(a.jobs, mp_context=mp.get_context("spawn")) as ex:
            runs = list(ex.map(run_one, tasks, *args))
    print(f"{len(tasks)} runs, {a.trials} learning and {a.greedy} greedy trials each, "
          f"into {a.out}/")
    print("\n".join(table(runs)))


if __name__ == "__main__":
    main()
