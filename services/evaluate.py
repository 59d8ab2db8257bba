"""``irl evaluate mimo-robustness WEIGHTS.json ...``: the learned MIMO policy on mismatched plants.

In the manner of 7.4.3 (after [32]): the policy learned on the nominal plant drives plants whose
thirteen alpha parameters are each multiplied by an independent U(1 - p, 1 + p), p up to 20 %,
following the deterministic reference (xi = 1). The policy acts with theta(x; w), its mean
action, without exploration. Per p: the average reward per step (one 200-step trial per plant)
over ``plants`` random plants, its worst plant, and the nominal plant for comparison.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from core.plants import make_plant
from core.plants.mimo import MIMOParams, NarendraMIMO
from services.profiles import config_from


def _trial(plant: NarendraMIMO, policy) -> float:
    x, _ = plant.reset(seed=0)
    total, n = 0.0, 0
    while True:
        res = plant.step(policy.theta(x))
        total, n, x = total + res.reward, n + 1, res.obs
        if res.terminated or res.truncated:
            return total / n


def mimo_robustness(paths: list[str], levels=(0.0, 0.05, 0.1, 0.2), plants: int = 30,
                    seed: int = 0) -> str:
    from core.policy import make_policy

    lines = ["| policy (seed, trials learned) | alpha mismatch | mean reward per step | "
             "worst plant |", "|---|---|---|---|"]
    for p in paths:
        d = json.loads(Path(p).read_text())
        cfg = config_from(d["config"])
        if cfg.plant.name != "mimo":
            raise ValueError(f"{p}: not a MIMO run ({cfg.plant.name})")
        nominal = MIMOParams(**{**cfg.plant.params, "deterministic_reference": True})
        policy = make_policy(cfg, make_plant("mimo", **cfg.plant.params))
        policy.actor.set_flat(np.asarray(d["actor"]))
        rng = np.random.default_rng(seed)
        for rel in levels:
            params = [nominal] if rel == 0 else [nominal.perturbed(rng, rel) for _ in range(plants)]
            r = np.array([_trial(NarendraMIMO(q), policy) for q in params])
            name = f"{cfg.algorithm.name} (seed {cfg.seed}, {d['trials']} trials)"
            what = ("nominal" if rel == 0 else
                    f"each alpha x U({1 - rel:.2f}, {1 + rel:.2f}), {plants} plants")
            lines.append(f"| {name} | {what} | {r.mean():.4f} | {r.min():.4f} |")
    return "\n".join(lines)
