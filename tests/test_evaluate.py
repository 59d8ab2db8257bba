"""The MIMO robustness evaluation (7.4.3) on weights written by irl train."""

from __future__ import annotations

import json

import numpy as np

from core.plants.mimo import MIMOParams, NarendraMIMO
from services.evaluate import mimo_robustness
from services.profiles import build_config


def test_mimo_robustness_table(tmp_path):
    cfg = build_config("mimo-irawc", {"seed": 4})
    from core.policy import make_policy
    from core.runner import build_plant

    policy = make_policy(cfg, build_plant(cfg))
    w = np.random.default_rng(1).normal(0, 0.3, policy.actor.n_params)
    path = tmp_path / "m.weights.json"
    path.write_text(json.dumps({"config": cfg.model_dump(mode="json"), "trials": 7,
                                "actor": w.tolist(), "critic": []}))
    table = mimo_robustness([str(path)], levels=(0.0, 0.2), plants=4).splitlines()
    assert len(table) == 4 and "nominal" in table[2] and "U(0.80, 1.20), 4 plants" in table[3]
    # The nominal row: the policy's mean action on the deterministic reference, by hand.
    policy.actor.set_flat(w)
    plant = NarendraMIMO(MIMOParams(deterministic_reference=True))
    x, _ = plant.reset(seed=0)
    rewards = []
    for _ in range(200):
        res = plant.step(policy.theta(x))
        rewards.append(res.reward)
        x = res.obs
    assert f"| {np.mean(rewards):.4f} |" in table[2]
