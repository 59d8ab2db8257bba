"""The MIMO robustness evaluation (7.4.3) on weights written by irl train."""

from __future__ import annotations

import json

import numpy as np
import pytest

from irl.core.plants.mimo import MIMOParams, NarendraMIMO
from irl.tools.evaluate import mimo_robustness
from irl.tools.profiles import build_config


def _weights(tmp_path, variance: float = 0.003):
    """A MIMO weights file as irl train writes it (random actor), and a policy with that actor."""
    cfg = build_config("mimo-irawc", {"seed": 4, "distribution.variance": variance})
    from irl.core.plants import build_plant
    from irl.core.policy import make_policy

    policy = make_policy(cfg, build_plant(cfg))
    w = np.random.default_rng(1).normal(0, 0.3, policy.actor.n_params)
    path = tmp_path / f"v{variance}.weights.json"
    path.write_text(json.dumps({"config": cfg.model_dump(mode="json"), "trials": 7,
                                "actor": w.tolist(), "critic": []}))
    policy.actor.set_flat(w)
    return path, policy


def test_mimo_robustness_table(tmp_path):
    path, policy = _weights(tmp_path)
    table = mimo_robustness([str(path)], levels=(0.0, 0.2), plants=4).splitlines()
    assert len(table) == 4 and "nominal" in table[2] and "U(0.80, 1.20), 4 plants" in table[3]
    # The nominal row: the policy's mean action on the deterministic reference, by hand.
    plant = NarendraMIMO(MIMOParams(deterministic_reference=True))
    x, _ = plant.reset(seed=0)
    rewards = []
    for _ in range(200):
        res = plant.step(policy.theta(x))
        rewards.append(res.reward)
        x = res.obs
    assert f"| {np.mean(rewards):.4f} |" in table[2]


def test_mimo_gap_columns_price_noise_and_reference(tmp_path):
    from irl.tools.evaluate import mimo_gap

    def cells(variance):
        row = mimo_gap([str(_weights(tmp_path, variance)[0])], trials=5).splitlines()[2]
        return [float(c) for c in row.strip("|").split("|")[1:]]

    # The noise-free deterministic cell is the robustness table's nominal row.
    nominal = mimo_robustness([str(_weights(tmp_path)[0])], levels=(0.0,)).splitlines()[2]
    quiet, noisy = cells(1e-14), cells(0.3)
    assert f"| {quiet[0]:.4f} |" in nominal
    # Negligible exploration changes nothing; the random reference does.
    assert quiet[1] == pytest.approx(quiet[0], abs=1e-4)
    assert quiet[3] == pytest.approx(quiet[2], abs=1e-4)
    assert abs(quiet[2] - quiet[0]) > 1e-3
    # Large exploration costs reward under both references.
    assert noisy[1] < quiet[1] - 0.01 and noisy[3] < quiet[3] - 0.01
