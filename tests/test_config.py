"""Bad profiles and command-line values fail before any process starts, naming the field."""

from __future__ import annotations

import subprocess
import sys

import pytest

from irl.core.config import ConfigError
from irl.tools.profiles import build_config, parse_set


def test_profiles_load_with_table_7_4_values():
    irawc = build_config("cartpole-irawc")
    a = irawc.algorithm
    assert (a.name, a.beta_actor, a.beta_critic, a.n_inf, a.n1) == ("irawc", 1e-3, 1e-3, 1000, 0.25)
    assert (a.hidden_actor, a.hidden_critic, a.gamma, a.rho_b) == (20, 40, 0.95, 5.0)
    rawc = build_config("cartpole-rawc").algorithm
    assert (rawc.name, rawc.beta_actor, rawc.beta_critic) == ("rawc", 3e-3, 3e-3)


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"algorithm.beta_actor": -1.0}, "algorithm.beta_actor"),
        ({"algorithm.name": "sarsa"}, "algorithm.name"),
        ({"clock": "sometimes"}, "clock"),
        ({"distribution.variance": 0.0}, "distribution"),
        ({"algorithm.bogus": 1}, "algorithm.bogus"),
        ({"run_id": "has space"}, "run_id"),
        ({"zenoh.base_port": 80}, "zenoh.base_port"),
    ],
)
def test_bad_values_name_the_field(overrides, field):
    with pytest.raises(ConfigError) as e:
        build_config("cartpole-irawc", overrides)
    assert f"config field {field}" in str(e.value)
    assert "\n" not in str(e.value)


def test_unknown_profile_and_bad_set():
    with pytest.raises(ConfigError, match="unknown profile"):
        build_config("no-such-profile")
    with pytest.raises(ConfigError, match="key=value"):
        parse_set(["algorithm.minibatch"])
    assert parse_set(["algorithm.minibatch=64", "clock=realtime"]) == {
        "algorithm.minibatch": 64, "clock": "realtime"}


def test_cli_reports_one_line_and_starts_nothing(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "irl.tools", "launch", "--set", "algorithm.n1=-3",
         "--recordings", str(tmp_path)],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "algorithm.n1" in r.stderr
    assert list(tmp_path.iterdir()) == []  # no config, no log, no recording: nothing started


def test_a_field_of_another_algorithm_is_refused_with_one_line(tmp_path):
    """One model per algorithm: ``n2`` (SIRAWC's window) on an IRAWC run is an error naming
    the field, not silently ignored."""
    with pytest.raises(ConfigError, match=r"algorithm\.n2: not a parameter of algorithm 'irawc'"):
        build_config("cartpole-irawc", {"algorithm.n2": 5})
    assert build_config("cartpole-sirawc", {"algorithm.n2": 5}).algorithm.n2 == 5
    r = subprocess.run(
        [sys.executable, "-m", "irl.tools", "launch", "--profile", "cartpole-irawc", "--set",
         "algorithm.n2=5", "--recordings", str(tmp_path)],
        capture_output=True, text=True, timeout=60,
    )
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "algorithm.n2" in r.stderr, r.stderr
    assert list(tmp_path.iterdir()) == []


def test_every_plant_parameter_is_typed_in_its_plant_model():
    """plant.params is the plant's own params dataclass, validated once: typed fields (the
    control period among them), an unknown one named."""
    from irl.core.plants.cartpole import CartPoleParams
    from irl.core.plants.weightlifting import WeightliftingParams

    cfg = build_config("cartpole-irawc", {"plant.params": {"dt": 0.01}})
    assert isinstance(cfg.plant.params, CartPoleParams) and cfg.plant.dt == 0.01
    lift = build_config("lift-ilrawc")
    assert isinstance(lift.plant.params, WeightliftingParams)
    with pytest.raises(ConfigError, match=r"plant\.params\.subteps: not a parameter"):
        build_config("cartpole-irawc", {"plant.params": {"subteps": 5}})


def test_recorded_configs_of_the_flat_algorithm_model_still_load():
    """Before config_version 2 every algorithm's hyperparameters were dumped: those the
    recorded algorithm never read are dropped, the rest kept."""
    from irl.core.config import RunConfig

    old = build_config("cartpole-rawc").model_dump(mode="json")
    del old["config_version"]
    old["algorithm"].update(n2=2000, minibatch=32, theta_low=-10.0, lambda_max=0.5)
    new = RunConfig.from_recorded(old)
    assert new.algorithm == build_config("cartpole-rawc").algorithm
    with pytest.raises(ValueError, match="n2"):
        RunConfig.model_validate(old)


def test_until_off_clears_the_profile_average():
    from irl.tools.profiles import CLEAR

    assert build_config("cartpole-irawc").stop.average == 0.75
    assert build_config("cartpole-irawc", {"stop.average": CLEAR}).stop.average is None


def test_a_recording_before_version_5_supervised_what_it_could_and_reads_as_today():
    """Version 5 added the recorder to the supervised services. A config recorded before,
    with the default of its day (explorer and learner), is today's default config, so a sweep's
    finished run is still finished; a list the user chose stays as chosen."""
    from irl.core.config import RunConfig

    today = build_config("cartpole-irawc")
    assert today.supervise.processes == ["explorer", "learner", "recorder"]
    old = today.model_dump(mode="json")
    old["config_version"] = 4
    old["supervise"]["processes"] = ["explorer", "learner"]
    assert RunConfig.from_recorded(old) == today
    old["supervise"]["processes"] = ["learner"]
    assert RunConfig.from_recorded(old).supervise.processes == ["learner"]
    old["config_version"] = 5
    old["supervise"]["processes"] = ["explorer", "learner"]  # chosen today: kept
    assert RunConfig.from_recorded(old).supervise.processes == ["explorer", "learner"]


def test_control_cpu_is_unpinned_by_default_and_none_or_off_unpins():
    """``control_cpu`` is opt-in (two runs pinned to one CPU contend); ``--set`` speaks TOML,
    which has no null, so 'none' and 'off' read as not pinned."""
    assert build_config("cartpole-irawc").control_cpu is None
    for unpinned in ("none", "off"):
        assert build_config("cartpole-irawc", {"control_cpu": unpinned}).control_cpu is None
    assert build_config("cartpole-irawc", {"control_cpu": 1}).control_cpu == 1
    assert build_config("cartpole-irawc", {"control_cpu": "auto"}).control_cpu == "auto"


def test_a_lockstep_recording_before_version_6_reads_control_sched_as_today():
    """control_sched's default became FIFO in config_version 6. A lockstep run never reads it,
    so an older lockstep recording's nice is today's default (a sweep's finished run is still
    finished); a realtime recording ran at nice, and says so still."""
    from irl.core.config import RunConfig

    today = build_config("cartpole-irawc")
    assert today.clock == "lockstep" and today.control_sched == "fifo"
    old = today.model_dump(mode="json")
    old["config_version"] = 5
    old["control_sched"] = "nice"
    assert RunConfig.from_recorded(old) == today
    old["clock"] = "realtime"
    assert RunConfig.from_recorded(old).control_sched == "nice"
    old["config_version"] = 6
    old["clock"] = "lockstep"  # chosen today: kept
    assert RunConfig.from_recorded(old).control_sched == "nice"


def test_a_recording_before_version_4_without_minibatch_meant_32():
    """The default minibatch became Table 7.2's per-sample loop (1) in config_version 4: a
    recorded config of an earlier version that left it unset ran with 32, and replays so."""
    from irl.core.config import MINIBATCH_DEFAULT, RunConfig

    assert MINIBATCH_DEFAULT == 1 and build_config("cartpole-irawc").algorithm.minibatch == 1
    old = build_config("cartpole-irawc").model_dump(mode="json")
    old["config_version"] = 3
    del old["algorithm"]["minibatch"]
    assert RunConfig.from_recorded(old).algorithm.minibatch == 32
    old["config_version"] = 4
    assert RunConfig.from_recorded(old).algorithm.minibatch == 1
    rawc = build_config("cartpole-rawc").model_dump(mode="json")
    rawc["config_version"] = 3  # an algorithm without a minibatch gets none
    assert RunConfig.from_recorded(rawc).algorithm == build_config("cartpole-rawc").algorithm


def test_a_warm_wait_must_leave_the_explorer_asleep_for_part_of_the_period():
    from irl.core.config import ConfigError
    from irl.tools.profiles import build_config

    assert build_config("cartpole-irawc", {"warm_wait_ms": 2.0}).warm_wait_ms == 2.0
    with pytest.raises(ConfigError, match="less than half the control period") as e:
        build_config("cartpole-irawc", {"warm_wait_ms": 50.0})
    assert "\n" not in str(e.value) and "got {" not in str(e.value)


def test_a_prewarm_must_leave_the_control_processes_asleep_for_part_of_the_period():
    from irl.core.config import ConfigError
    from irl.tools.profiles import build_config

    assert build_config("cartpole-irawc", {"prewarm_ms": 2.0}).prewarm_ms == 2.0
    with pytest.raises(ConfigError, match="prewarm_ms 50: must be less than half") as e:
        build_config("cartpole-irawc", {"prewarm_ms": 50.0})
    assert "\n" not in str(e.value)
