"""The gymnasium wrapper over core plants (core/plants/gym_env.py)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

from irl.core.plants import PLANTS, make_plant  # noqa: E402
from irl.core.plants.gym_env import ENV_IDS, PlantEnv  # noqa: E402

IDS = {"cartpole": "irl/CartPoleSwingUp-v0", "mimo": "irl/NarendraMIMO-v0"}


def test_every_plant_is_registered():
    assert set(IDS.values()) <= set(ENV_IDS)
    assert {f"irl/{cls.__name__}-v0" for cls, _ in PLANTS.values()} == set(ENV_IDS)
    for eid in ENV_IDS:
        assert eid in gymnasium.registry


@pytest.mark.parametrize("name", sorted(IDS))
def test_check_env_passes(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any other checker warning fails the test
        # Deliberate: unbounded observation Boxes (plant states have no bound in general), the
        # cart-pole's force Box in newtons, and no render modes to test.
        warnings.filterwarnings("ignore", message=".*Box observation space m.*infinity")
        warnings.filterwarnings("ignore", message=".*symmetric and normalized space")
        warnings.filterwarnings("ignore", message=".*alternative render modes")
        check_env(gymnasium.make(IDS[name]).unwrapped)
        check_env(PlantEnv(name))


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_spaces_match_plant_dims(name):
    env = PlantEnv(name)
    p = env.plant
    assert env.observation_space.shape == (p.state_dim,)
    assert env.action_space.shape == (p.action_dim,)
    assert env.observation_space.dtype == env.action_space.dtype == np.float64
    assert env.render_mode is None
    assert env.metadata["dt"] == p.dt


def test_action_boxes_are_the_nominal_controls():
    cp, mimo = PlantEnv("cartpole"), PlantEnv("mimo")
    assert np.array_equal(cp.action_space.low, [-10.0]) and np.array_equal(cp.action_space.high,
                                                                             [10.0])
    assert np.array_equal(mimo.action_space.low, [-1, -1])
    assert np.array_equal(mimo.action_space.high, [1, 1])
    assert np.array_equal(PlantEnv("mimo", action_low=-2, action_high=2).action_space.high, [2, 2])


def rollout(env, seed: int, steps: int):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    rows = [obs]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        rows.append(np.r_[obs, r])
        if term or trunc:
            break
    return rows


@pytest.mark.parametrize("name", sorted(IDS))
def test_seeding_is_reproducible(name):
    a = rollout(gymnasium.make(IDS[name]), 7, 30)
    b = rollout(gymnasium.make(IDS[name]), 7, 30)
    c = rollout(gymnasium.make(IDS[name]), 8, 30)
    assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=False))
    # The same trial as the bare plant with that seed; one generator for env and plant.
    env = PlantEnv(name)
    obs, _ = env.reset(seed=7)
    assert np.array_equal(obs, make_plant(name, seed=7).reset(seed=7)[0])
    assert env.np_random is env.plant.np_random


def test_random_policy_mimo_rollout_is_one_200_step_trial():
    env = gymnasium.make(IDS["mimo"])
    env.reset(seed=0)
    env.action_space.seed(0)
    total, steps = 0.0, 0
    while steps < 1000:  # bounded: a plant that never ends its trial fails, not hangs
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        assert obs in env.observation_space and isinstance(r, float)
        total, steps = total + r, steps + 1
        if term or trunc:
            break
    assert (steps, term, trunc) == (200, False, True)
    assert -20.0 < total / steps < 0.0  # random controls track badly, but finitely


def test_random_policy_cartpole_rollout():
    env = gymnasium.make(IDS["cartpole"])
    env.reset(seed=1)
    env.action_space.seed(1)
    for _ in range(20):
        obs, r, term, trunc, _ = env.step(env.action_space.sample())
        assert obs.shape == (4,) and np.isfinite(r)
        if term or trunc:
            env.reset()


def test_make_passes_plant_parameters():
    env = gymnasium.make(IDS["mimo"], deterministic_reference=True, alpha3=2.2)
    assert env.unwrapped.plant.p.deterministic_reference
    env.reset(seed=0)
    obs, *_ = env.step(np.array([1.0, 0.0]))
    assert obs[0] == pytest.approx(2.2 * 0.8)


def test_malformed_actions_and_render_modes_raise():
    env = PlantEnv("mimo")
    env.reset(seed=0)
    for bad in (np.zeros(3), np.array([np.nan, 0.0]), np.array([1e3, 0.0])):
        with pytest.raises(ValueError):
            env.step(bad)
    env.step(np.array([1.5, -1.5]))  # outside the Box but a control: the plant penalises it
    with pytest.raises(ValueError):
        PlantEnv("mimo", render_mode="human")
    with pytest.raises(TypeError):
        PlantEnv(make_plant("mimo"), alpha1=1.0)
