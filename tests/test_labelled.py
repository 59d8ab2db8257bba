"""The labelled family (6.4) and the two new plants' profiles, in process."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from irl.core.algorithms import make_algorithm
from irl.core.plants import build_plant
from irl.core.plants.base import label_of
from irl.core.policy import make_policy
from irl.core.runner import run_lockstep
from irl.core.seeding import derive_seeds
from irl.tools.profiles import build_config

PROFILES = sorted(p.stem for p in Path("deploy/profiles").glob("*.toml")
                  if p.stem.startswith(("lift-", "mimo-")))


def test_labelled_algorithms_need_a_plant_with_labels():
    from irl.core.config import ConfigError

    with pytest.raises(ConfigError, match="labels"):  # at config time, before any process
        build_config("cartpole-irawc", {"algorithm.name": "ilrawc"})
    with pytest.raises(ConfigError, match="normal"):
        build_config("lift-ilrawc", {"distribution.variance": [25.0] * 21})


def test_plant_params_are_checked_by_type_and_range():
    from irl.core.config import ConfigError

    for bad, field in (({"substeps": 0}, "substeps"), ({"dt": -1.0}, "dt"),
                       ({"substeps": "x"}, "substeps"), ({"sbsteps": 5}, "sbsteps")):
        with pytest.raises(ConfigError, match=field):
            build_config("cartpole-irawc", {"plant.params": bad})
    with pytest.raises(ConfigError, match="a_scale"):
        build_config("mimo-irawc", {"plant.params": {"a_scale": [1.0]}})
    # a config recorded before plant.params still loads (irl learn / --resume on old files)
    from irl.core.config import RunConfig

    old = build_config("cartpole-irawc", {}).model_dump(mode="json")
    old["plant"] = {"name": "cartpole", "substeps": 50}
    del old["config_version"]  # recorded before versions
    assert RunConfig.from_recorded(old).plant.params.substeps == 50


@pytest.mark.parametrize("alg", ["ilrawc", "ilrawc_lambda", "silrawc", "silrawc_lambda"])
def test_stored_label_density_is_what_the_loop_recomputes_at_the_acting_theta(alg):
    cfg = build_config("lift-ilrawc", {"algorithm.name": alg})
    plant = build_plant(cfg)
    algo = make_algorithm(cfg, plant, 0)
    assert algo.labelled and algo.db.action_dim == 18  # L (2 x 3 torques) and H (2 x 6 states)
    policy = make_policy(cfg, plant)
    policy.actor.set_flat(algo.actor.get_flat())
    rng = np.random.default_rng(3)
    x, _ = plant.reset(seed=3)
    for _ in range(5):
        dec = policy.act(x, rng)
        res = plant.step(dec.u)
        lh, logphi = algo.dist.stored(label_of(res.info), dec.theta)
        np.testing.assert_array_equal(lh[:6], res.info["label"].astype(np.float32))
        # what the internal loop recomputes from the float32 database at the same theta
        again = algo.dist.log_prob(torch.as_tensor(lh.astype(np.float32)[None]).double(),
                                   torch.as_tensor(dec.theta[None]))
        assert float(again[0]) == logphi
        x = res.obs


def test_theta_penalty_reaches_the_learner_not_the_plant():
    cfg = build_config("lift-irawc", {})
    plant = build_plant(cfg)
    policy = make_policy(cfg, plant)
    w = policy.actor.get_flat()
    w[3:12] = 400.0  # K_p^B (the bending law acts at the bottom) far outside [-100, 100]
    policy.actor.set_flat(w)
    x, _ = plant.reset(seed=0)
    theta = policy.theta(x)
    expected = -0.03 * float(np.abs(theta - np.clip(theta, -100, 100)).sum())
    assert expected < -1.0
    assert policy.learning_reward(1.0, x) == pytest.approx(1.0 + expected)
    cart = build_config("cartpole-irawc", {})
    cp = make_policy(cart, build_plant(cart))
    assert cp.learning_reward(0.5, np.zeros(4)) == 0.5  # no theta-dependent term


@pytest.mark.parametrize("profile", PROFILES)
def test_every_lift_and_mimo_profile_learns_in_process(profile):
    cfg = build_config(profile, {"stop.trials": 2, "stop.average": None})
    res = run_lockstep(cfg, max_steps=60, keep_transitions=True)
    algo = res.algorithm
    assert res.steps == 60 and algo.n_observed == 60
    assert np.all(np.isfinite(algo.actor.get_flat()))
    assert np.all(np.isfinite(algo.critic.get_flat()))
    assert algo.total_updates > 0
    fresh = make_algorithm(cfg, build_plant(cfg), derive_seeds(cfg.seed)["learner"])
    assert not np.array_equal(algo.critic.get_flat(), fresh.critic.get_flat())  # it learned
