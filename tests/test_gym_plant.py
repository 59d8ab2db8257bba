"""gymnasium environments as plants (issue 16): ``plant.name = "gym:<env id>"``."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces

from irl.core.config import ConfigError
from irl.core.plants import GymPlant, make_plant
from irl.core.runner import run_lockstep
from irl.services.launcher import launch
from irl.services.recordings import iter_messages
from irl.tools.profiles import build_config
from tests.conftest import launch_config
from tests.recording_checks import check_recording


class NaNAfter(gymnasium.Env):
    """A 1-D toy whose observation space is unbounded (so the probe runs) and whose state turns
    NaN from step ``nan_at`` of an episode on (the default: in the probe already)."""

    def __init__(self, nan_at: int = 1) -> None:
        self.action_space = spaces.Box(-2.0, 2.0, (1,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float64)
        self.metadata = {"render_fps": 20}
        self.nan_at, self.t = nan_at, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return self.np_random.normal(size=2), {}

    def step(self, action):
        self.t += 1
        x = np.array([float(action[0]), 3.0 * self.t])
        if self.t >= self.nan_at:
            x[0] = np.nan
        return x, -abs(float(action[0])), False, self.t >= 50, {}


gymnasium.register("irl-test/NaNAfter-v0", entry_point=NaNAfter)


def test_the_pendulum_plant_maps_normalised_actions_and_features_from_its_bounds() -> None:
    plant = make_plant("gym:Pendulum-v1", seed=3)
    assert isinstance(plant, GymPlant) and plant.dt == 0.05
    assert (plant.state_dim, plant.action_dim, plant.feature_dim) == (3, 1, 3)
    assert plant.p.normalisation == "bounds" and plant.p.obs_scale == (1.0, 1.0, 8.0)
    res = plant.step(np.array([3.0]))  # beyond the normalised range: clipped to 1
    assert res.info["applied"].tolist() == [1.0]
    assert plant.env.unwrapped.last_u == pytest.approx(2.0)  # the env's max torque
    plant.step(np.array([-0.5]))
    assert plant.env.unwrapped.last_u == pytest.approx(-1.0)
    assert np.all(np.abs(plant.features(res.obs)) <= 1.0)
    # A seed fixes the trial: two plants seeded alike start alike, and go on alike.
    a, b = make_plant("gym:Pendulum-v1", seed=11), make_plant("gym:Pendulum-v1", seed=11)
    for _ in range(3):
        xa, _ = a.reset()
        xb, _ = b.reset()
        assert np.array_equal(xa, xb)


def test_an_unbounded_observation_is_normalised_from_a_probe_recorded_in_the_config() -> None:
    cfg = build_config("gym-pendulum-irawc", {"plant.name": "gym:irl-test/NaNAfter-v0",
                                              "plant.params.kwargs": {"nan_at": 10**9}})
    p = cfg.plant.params
    assert p.normalisation == "probe" and p.dt == pytest.approx(0.05)
    assert p.obs_center[1] > 10 and p.obs_scale[1] > 10  # the second coordinate grows 3 a step
    again = type(cfg).model_validate_json(cfg.model_dump_json())
    assert again == cfg and again.plant.params.obs_scale == p.obs_scale  # read, not re-probed


@pytest.mark.parametrize(("name", "params", "said"), [
    ("cartpol", {}, "unknown plant 'cartpol'; known: 'cartpole', 'weightlifting', 'mimo', "
                    "'gym:<env id>'"),
    ("gym:NoSuchEnv-v0", {}, "doesn't exist"),
    ("gym:CartPole-v1", {}, "action space is Discrete"),
    ("gym:irl-test/NaNAfter-v0", {}, "non-finite observation in the random-policy probe"),
    ("gym:Pendulum-v1", {"dt": -1.0}, "dt must be > 0"),
    ("gym:Pendulum-v1", {"kwargs": {"no_such_arg": 1}}, "no_such_arg"),
])
def test_a_plant_that_cannot_be_is_one_line_before_any_process_starts(name, params, said):
    with pytest.raises(ConfigError) as e:
        build_config("gym-pendulum-irawc", {"plant.name": name, "plant.params": params})
    assert said in str(e.value) and "\n" not in str(e.value)


def test_a_non_finite_observation_at_run_time_ends_its_trial_and_is_counted() -> None:
    plant = make_plant("gym:irl-test/NaNAfter-v0", seed=1, kwargs={"nan_at": 4},
                       obs_center=(0.0, 0.0), obs_scale=(1.0, 1.0))
    steps = [plant.step(np.array([0.1])) for _ in range(4)]
    assert [s.truncated for s in steps] == [False, False, False, True]
    assert plant.rejected == 1 and np.all(np.isfinite(steps[-1].obs))
    assert steps[-1].obs.tolist() == steps[-2].obs.tolist()  # the last finite state


@pytest.mark.parametrize(("env", "how"), [
    ("Pendulum-v1", "bounds"), ("MountainCarContinuous-v0", "bounds"),
    ("InvertedPendulum-v5", "probe"), ("InvertedDoublePendulum-v5", "probe"),  # MuJoCo
])
def test_the_covered_envs_learn_in_process_as_plants(env, how) -> None:
    cfg = build_config("gym-pendulum-irawc", {"plant.name": f"gym:{env}", "stop.trials": 3,
                                              "algorithm.n_inf": 20})
    assert cfg.plant.params.normalisation == how and cfg.plant.params.dt > 0
    res = run_lockstep(cfg, keep_transitions=True)
    assert len(res.trials) == 3 and res.steps == len(res.transitions) > 3
    plant = GymPlant(cfg.plant.params)
    feats = plant.features(np.array([t.x for t in res.transitions]))
    assert np.all(np.isfinite(feats))
    assert np.mean(np.abs(feats) <= 3.0) > 0.9  # inputs of order one (7.1)
    assert sorted({t.trial for t in res.transitions}) == [0, 1, 2]  # one trial an episode
    assert [r.steps for r in res.trials] == [
        sum(t.trial == k for t in res.transitions) for k in range(3)]


def test_a_gym_plant_runs_through_the_four_processes_as_in_process(tmp_path) -> None:
    cfg = launch_config(tmp_path, "gym1", profile="gym-pendulum-irawc",
                        **{"stop.trials": 2, "seed": 4,
                           "plant.params.kwargs": {"max_episode_steps": 60}})
    res = launch(cfg, quiet=True)
    assert res.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    trs = check_recording(cfg, res.recording, trials=2)["explorer/transition"]
    assert len(trs) == 120 and len({t.trial for t in trs}) == 2  # two 60-step episodes
    inproc = run_lockstep(cfg, keep_transitions=True).transitions
    assert [(tuple(t.x), tuple(t.u), t.r) for t in trs] == \
        [(tuple(t.x), tuple(t.u), t.r) for t in inproc]


def test_irl_results_reads_a_gym_run_in_its_own_control_period(tmp_path) -> None:
    from irl.tools.results import load_run, report, run_row
    from irl.tools.train import train

    cfg = build_config("gym-pendulum-irawc", {"stop.trials": 10, "algorithm.n_inf": 20})
    path = train(cfg, tmp_path, quiet=True)
    row = run_row(load_run(path), threshold=-100.0)  # reached at the first 10 trials
    assert row["to_threshold"] == 10
    assert row["plant_hours_to_threshold"] == pytest.approx(10 * 200 * 0.05 / 3600)
    assert "| irawc | 1 | 10 [10] |" in report([str(tmp_path)], None, threshold=-100.0)
    with pytest.raises(ConfigError, match="give --threshold"):
        report([str(tmp_path)], None)


@pytest.mark.realtime
def test_a_gym_plant_runs_in_realtime_at_its_own_period(tmp_path) -> None:
    cfg = launch_config(tmp_path, "gymrt", profile="gym-pendulum-irawc",
                        **{"clock": "realtime", "stop.trials": 2,
                           "plant.params.kwargs": {"max_episode_steps": 30}})
    res = launch(cfg, quiet=True)
    assert res.exit_codes == {"plant": 0, "explorer": 0, "learner": 0, "recorder": 0}
    states = [m for _t, m in iter_messages(res.recording, {"plant/state"})]
    assert len({s.trial for s in states}) == 2 and max(s.trial_step for s in states) == 30
    t = np.array([s.wall_time for s in states if s.trial_step > 0])
    assert np.median(np.diff(t)) == pytest.approx(0.05, abs=0.005)  # the env's dt, not 0.1
    # loose: a busy 2-core machine may miss a few; most states are answered in time
    assert states[-1].deadline_misses <= 6
