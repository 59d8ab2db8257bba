"""Typed run configuration. One pydantic model tree, recorded whole in every MCAP file.

Defaults are Table 7.4 (IRAWC column; lambda and n2 from its RAWC(lambda) and SIRAWC columns)
and section 7.2.2 for the Cart-Pole Swing-Up.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, model_validator


class ConfigError(ValueError):
    """A bad profile, config file or command-line value: one line that names the field."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PlantConfig(_Strict):
    """Which plant, and any of its parameters (the fields of its params dataclass:
    core/plants/cartpole.CartPoleParams, weightlifting.WeightliftingParams, mimo.MIMOParams)."""

    name: Literal["cartpole", "weightlifting", "mimo"] = "cartpole"
    params: dict[str, Any] = Field(
        default_factory=dict, description="plant parameters, e.g. {substeps = 50} (cartpole)"
    )

    @model_validator(mode="before")
    @classmethod
    def _migrate(cls, data: Any) -> Any:
        """Configs recorded before ``params``: the cart-pole's ``substeps`` moves into it."""
        if isinstance(data, dict) and "substeps" in data:
            data = dict(data)
            data["params"] = {"substeps": data.pop("substeps"), **data.get("params", {})}
        return data

    @model_validator(mode="after")
    def _params(self) -> PlantConfig:
        from irl.core.plants import plant_params  # the plants do not import the config

        plant_params(self.name, self.params)  # raises ValueError naming a bad field
        return self


_DIST_PARAMS: dict[str, tuple[str, ...]] = {
    "normal": ("variance",),
    "lognormal": ("sigma",),
    "finite": ("controls", "theta_bound"),
    "ordered": ("sigma", "low", "high"),
}


class DistributionConfig(_Strict):
    """phi of section 3.3; each kind takes only its own parameters (``params``)."""

    kind: Literal["normal", "lognormal", "finite", "ordered"] = "normal"
    variance: float | list[float] = Field(4.0, description="C of N(theta, C); Table 7.4: 4")
    sigma: PositiveFloat | list[PositiveFloat] | None = Field(
        None, description="lognormal: std of ln u (3.3.2), per coordinate; ordered: sigma (3.3.4)"
    )
    controls: list[float] | list[list[float]] | None = Field(
        None, description="finite: the control values u^1..u^n (3.3.3)"
    )
    theta_bound: PositiveFloat | None = Field(
        None, description="finite: M of theta_i in (-M, M) (3.3.3)"
    )
    low: int | None = Field(None, description="ordered: n of U = {n, ..., N} (3.3.4)")
    high: int | None = Field(None, description="ordered: N of U = {n, ..., N} (3.3.4)")

    @model_validator(mode="after")
    def _check(self) -> DistributionConfig:
        v = self.variance if isinstance(self.variance, list) else [self.variance]
        if not v or any(x <= 0 for x in v):
            raise ValueError("variance must be positive")
        need = _DIST_PARAMS[self.kind]
        other = {p for ps in _DIST_PARAMS.values() for p in ps} - set(need)
        # "Set" = not the default, so that a dumped config (all fields) validates again.
        fields = type(self).model_fields
        if stray := sorted(p for p in other if getattr(self, p) != fields[p].default):
            raise ValueError(f"{stray} are not parameters of kind {self.kind!r} (it takes {need})")
        if missing := [p for p in need if getattr(self, p) is None]:
            raise ValueError(f"kind {self.kind!r} requires {missing}")
        if self.kind == "ordered":
            if isinstance(self.sigma, list):
                raise ValueError("ordered: sigma must be a single number")
            if self.low >= self.high:
                raise ValueError(f"ordered: need low < high, got {self.low}, {self.high}")
        if self.kind == "finite":
            c = [tuple(x) if isinstance(x, list) else (x,) for x in self.controls]
            if len(c) < 2 or len(set(c)) < len(c) or len({len(x) for x in c}) != 1:
                raise ValueError("finite: need at least 2 distinct controls of one length")
        return self

    @property
    def params(self) -> dict[str, Any]:
        """The keyword parameters of ``make_distribution`` for this kind."""
        return {p: getattr(self, p) for p in _DIST_PARAMS[self.kind]}


LABELLED = ("ilrawc", "ilrawc_lambda", "silrawc", "silrawc_lambda")  # section 6.4


class AlgorithmConfig(_Strict):
    name: Literal[
        "rawc", "rawc_lambda", "sirawc", "irawc", "adhdp", "olmhdp",
        "irawc_lambda", "sirawc_lambda", "ilrawc", "ilrawc_lambda", "silrawc", "silrawc_lambda",
    ] = "irawc"
    gamma: float = Field(0.95, gt=0, lt=1, description="discount (7.2.2)")
    hidden_actor: int = Field(20, ge=1, description="M^theta")
    hidden_critic: int = Field(40, ge=1, description="M^V (AD-HDP: M^Q of its Q, Table 7.8)")
    beta_actor: float = Field(1e-3, gt=0, description="beta^theta, step per sample")
    beta_critic: float = Field(
        1e-3, gt=0, description="beta^V, step per sample (AD-HDP: beta^Q, Table 7.8)"
    )
    n_inf: int = Field(1000, ge=0, description="max absolute intensity of the internal loop")
    n1: float = Field(0.25, ge=0, description="max intensity relative to #D")
    rho_b: float = Field(5.0, gt=0, description="upper bound b of rho (7.1.2)")
    theta_low: float = Field(-10.0, description="box of theta for G (7.2.2)")
    theta_high: float = Field(10.0, description="box of theta for G (7.2.2)")
    g_c: float = Field(0.2, gt=0, description="c of G (7.1)")
    lam: float = Field(
        0.5, ge=0, le=1, description="lambda of RAWC(lambda)'s traces (Table 4.2); 7.1: 0.5"
    )
    n2: int = Field(2000, ge=1, description="SIRAWC: events kept, the n2 most recent (7.1.3)")
    minibatch: int = Field(
        32, ge=1, description="sample gradients evaluated at one point; 1 = per-sample loop"
    )
    lambda_max: float = Field(
        0.5, ge=0, lt=1,
        description="IRAWC(lambda): lambda_max, bound of every lambda_i (6.2, (6.15)); 7.1: 0.5",
    )
    upsilon_max: float = Field(
        5.0, gt=0,
        description="IRAWC(lambda): Upsilon_max, bound of Upsilon_i (6.2, (6.15)); 7.1: 5",
    )
    # On-Line Modeling HDP's model networks (Tables 7.6, 7.7, 7.8) and the ACDs' action input.
    hidden_r: int = Field(40, ge=1, description="M^R of R~ (2.4), OLM-HDP; Table 7.8: 40")
    hidden_s: int = Field(40, ge=1, description="M^S of S~ (2.5), OLM-HDP; Table 7.8: 40")
    beta_r: float = Field(0.01, gt=0, description="beta^R of R~, OLM-HDP; Table 7.8: 0.01")
    beta_s: float = Field(0.01, gt=0, description="beta^S of S~, OLM-HDP; Table 7.8: 0.01")
    action_scale: float = Field(
        5.0, gt=0, description="assumed std of u as an input of Q, R~, S~ (7.1; not in 7.8)"
    )

    @property
    def labelled(self) -> bool:
        """The labelled family of 6.4: D stores labels [L, H] in place of u."""
        return self.name in LABELLED

    @model_validator(mode="after")
    def _box(self) -> AlgorithmConfig:
        if self.theta_low >= self.theta_high:
            raise ValueError("theta_low must be below theta_high")
        return self


class StopConfig(_Strict):
    trials: int | None = Field(None, ge=1, description="stop after this many trials")
    duration_s: float | None = Field(None, gt=0, description="stop after this much wall time")
    average: float | None = Field(
        None, description="stop once the step-weighted average of the last 10 trials reaches it"
    )

    def reached(self, rewards: list[float], steps: list[int]) -> bool:
        """The trial-count or average-reinforcement stop condition (SPEC-NOTES 14)."""
        if self.trials is not None and len(rewards) >= self.trials:
            return True
        if self.average is None or len(rewards) < 10:
            return False
        return sum(rewards[-10:]) / sum(steps[-10:]) >= self.average


class ZenohConfig(_Strict):
    host: str = Field("127.0.0.1", description="loopback host of the embedded peer mesh")
    base_port: int = Field(7447, ge=1024, le=65000, description="first of 5 consecutive ports")
    config_file: str | None = Field(
        None, description="a Zenoh JSON5 config to use instead, for every process"
    )
    config_dir: str | None = Field(
        None, description="a directory of per-process Zenoh configs <process>.json5; a process "
        "without one falls back to config_file"
    )
    configs: dict[Literal["plant", "explorer", "learner", "recorder", "launcher"], str] = Field(
        default_factory=dict, description="per-process Zenoh config files, before config_dir"
    )
    control_qos: bool = Field(
        True, description="states and actions at Zenoh priority REAL_TIME, express (no "
        "batching); off: DATA priority, batched, as every other topic"
    )


class PersistConfig(_Strict):
    """The learner's store (``<recordings_dir>/<run_id>.learner/``); resuming a recording."""

    checkpoint_every: int = Field(
        200, ge=1, description="learner: checkpoint the whole algorithm every N transitions"
    )
    checkpoint_period_s: float = Field(
        5.0, gt=0, description="learner: and at least this often [s] while transitions arrive"
    )
    resume: str | None = Field(
        None, description="an MCAP recording whose database and last weights this run starts from"
    )


class SuperviseConfig(_Strict):
    """The launcher's supervisor (``irl launch``): a service that dies (non-zero exit, killed)
    is started again, at most ``max_restarts`` times per process within any ``window_s``;
    every death and restart is published on ``launcher/process`` and so recorded."""

    enabled: bool | None = Field(
        None, description="restart dead services; None: on for realtime runs, off for lockstep"
    )
    processes: list[Literal["explorer", "learner"]] = Field(
        ["explorer", "learner"],
        description="the services restarted; a dead plant or recorder ends the run",
    )
    max_restarts: int = Field(3, ge=0, description="restarts of one process within window_s")
    window_s: float = Field(60.0, gt=0, description="the window of max_restarts [s]")

    def on(self, clock: str) -> bool:
        return self.enabled if self.enabled is not None else clock == "realtime"


class RunConfig(_Strict):
    run_id: str = Field("run", pattern=r"^[A-Za-z0-9_-]{1,64}$")
    seed: int = Field(1, ge=0)
    clock: Literal["lockstep", "realtime"] = "lockstep"
    plant: PlantConfig = PlantConfig()
    distribution: DistributionConfig = DistributionConfig()
    algorithm: AlgorithmConfig = AlgorithmConfig()
    stop: StopConfig = StopConfig(trials=150)
    zenoh: ZenohConfig = ZenohConfig()
    recordings_dir: str = "recordings"
    persist: PersistConfig = PersistConfig()
    action_guard_ms: float = Field(
        2.0, ge=0, description="realtime: an action later than the next deadline minus this misses"
    )
    fault_misses: int = Field(
        3, ge=1, description="realtime: this many missed actions in a row are a control fault"
    )
    supervise: SuperviseConfig = SuperviseConfig()

    @model_validator(mode="after")
    def _fits(self) -> RunConfig:
        """The labelled family (6.4) needs a plant that reports labels and phi = N(theta,
        sigma^2 I): checked here, before any process starts."""
        if self.algorithm.name in LABELLED:
            from irl.core.plants import PLANTS

            if not PLANTS[self.plant.name][0].has_labels:
                raise ValueError(f"algorithm {self.algorithm.name!r} needs a plant that reports "
                                 f"labels (6.4), e.g. weightlifting; {self.plant.name!r} does not")
            d = self.distribution
            if d.kind != "normal" or isinstance(d.variance, list):
                raise ValueError(f"algorithm {self.algorithm.name!r} needs distribution.kind "
                                 "'normal' with one variance (phi = N(theta, sigma^2 I))")
        return self
