"""Typed run configuration. One pydantic model tree, recorded whole in every MCAP file.

Defaults are Table 7.4 (IRAWC column; lambda and n2 from its RAWC(lambda) and SIRAWC columns)
and section 7.2.2 for the Cart-Pole Swing-Up.
"""

from __future__ import annotations

import dataclasses
from typing import Annotated, Any, ClassVar, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    PositiveFloat,
    PrivateAttr,
    Tag,
    TypeAdapter,
    ValidationError,
    field_validator,
    model_validator,
)

from irl.core.plants.cartpole import CartPoleParams
from irl.core.plants.gym_plant import PREFIX as GYM_PREFIX
from irl.core.plants.gym_plant import GymParams
from irl.core.plants.mimo import MIMOParams
from irl.core.plants.weightlifting import WeightliftingParams
from irl.messages.topics import Process


class ConfigError(ValueError):
    """A bad profile, config file or command-line value: one line that names the field."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class _PlantBase(_Strict):
    @property
    def dt(self) -> float:
        """The control period [s of plant time]: ``params.dt``."""
        return self.params.dt


class CartPolePlant(_PlantBase):
    """The Cart-Pole Swing-Up (7.2, B.1); ``params``: core/plants/cartpole.CartPoleParams."""

    name: Literal["cartpole"] = "cartpole"
    params: CartPoleParams = CartPoleParams()


class WeightliftingPlant(_PlantBase):
    """Robot Weightlifting (7.3, B.2); ``params``: core/plants/weightlifting.WeightliftingParams."""

    name: Literal["weightlifting"] = "weightlifting"
    params: WeightliftingParams = WeightliftingParams()


class MIMOPlant(_PlantBase):
    """Narendra's MIMO (7.4, B.3); ``params``: core/plants/mimo.MIMOParams."""

    name: Literal["mimo"] = "mimo"
    params: MIMOParams = MIMOParams()


class GymPlantConfig(_PlantBase):
    """A gymnasium environment with a Box action space, ``name = "gym:<env id>"`` (issue 16);
    ``params``: core/plants/gym_plant.GymParams. The control period and the input
    normalisation are resolved here, when the config is validated (the env is made, maybe
    probed), so that they are recorded with the config and every process reads the same."""

    name: str = Field(pattern=r"^gym:\S+$")
    params: GymParams = GymParams()

    @model_validator(mode="after")
    def _resolve(self) -> GymPlantConfig:
        from irl.core.plants.gym_plant import resolve

        p = self.params
        if p.env_id and p.env_id != self.name.removeprefix(GYM_PREFIX):
            raise ValueError(f"params.env_id {p.env_id!r} is not the plant's {self.name!r}")
        p = dataclasses.replace(p, env_id=self.name.removeprefix(GYM_PREFIX))
        if p.dt is None or p.obs_center is None or p.obs_scale is None:
            p = resolve(p)
        object.__setattr__(self, "params", p)  # frozen: set once, here
        return self


def _plant_tag(v: Any) -> str | None:
    """The plant union's tag: the plant's name, every ``gym:<env id>`` under one."""
    name = v.get("name") if isinstance(v, dict) else getattr(v, "name", None)
    return "gym" if isinstance(name, str) and name.startswith(GYM_PREFIX) else name


# Which plant, and its parameters typed by that plant's own params dataclass.
PlantConfig = Annotated[
    Annotated[CartPolePlant, Tag("cartpole")] | Annotated[WeightliftingPlant, Tag("weightlifting")]
    | Annotated[MIMOPlant, Tag("mimo")] | Annotated[GymPlantConfig, Tag("gym")],
    Discriminator(_plant_tag),
]


_DIST_PARAMS: dict[str, tuple[str, ...]] = {
    "normal": ("variance",),
    "lognormal": ("sigma",),
    "finite": ("controls", "theta_bound"),
    "ordered": ("sigma", "low", "high"),
}


class VarianceAnneal(_Strict):
    """An exploration variance that shrinks as the policy's recent quality grows (issue 14,
    not in the thesis): C = ``variance`` while the step-weighted average reward of the last
    ``window`` trials is at most ``from_average``, C = ``final`` from ``to_average`` on, and
    geometric in between (core/exploration.py). Set at each trial's start, by the explorer and
    the learner alike from the transitions they share."""

    final: PositiveFloat = Field(description="the variance once the average reaches to_average")
    from_average: float = Field(description="the average up to which C stays the initial")
    to_average: float = Field(description="the average from which C is final")
    window: int = Field(10, ge=1, description="trials in the average (SPEC-NOTES 14's 10)")
    step_power: float = Field(
        1.0, ge=0.0, le=2.0, description="beta^theta times (C / C_0)^step_power: 0 leaves it; "
        "1 makes a sample's step shrink as sqrt(C) instead of growing as 1 / sqrt(C)")

    @model_validator(mode="after")
    def _check(self) -> VarianceAnneal:
        if not self.from_average < self.to_average:
            raise ValueError(f"anneal: need from_average < to_average, got "
                             f"{self.from_average}, {self.to_average}")
        return self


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
    anneal: VarianceAnneal | None = Field(
        None, description="normal, one variance: shrink it as the average reward grows")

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
        if self.anneal is not None and (self.kind != "normal" or isinstance(self.variance, list)):
            raise ValueError("anneal takes kind 'normal' with one variance")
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


# The algorithms with a compiled internal loop (core/kernels); the others run on torch only.
NUMBA_ALGORITHMS: frozenset[str] = frozenset({
    "rawc", "rawc_lambda", "adhdp", "olmhdp", "irawc_lambda", "sirawc_lambda", "irawc", "sirawc",
    "ilrawc", "silrawc", "ilrawc_lambda", "silrawc_lambda",
})
# Sample gradients per evaluation point of the internal loop: 1 is Table 7.2's per-sample loop.
# Minibatches of 32 were the default while only torch ran the loop (2 600 updates/s per
# sample); with the compiled kernels per sample runs at ~1 M/s, and 5 seeds of cart-pole IRAWC
# and IRAWC(lambda) learned no better with 32 (docs/results.md, "Per sample or minibatch").
MINIBATCH_DEFAULT = 1


class _AlgorithmBase(_Strict):
    """What every algorithm takes: the discount, the two approximators and their steps."""

    labelled: ClassVar[bool] = False  # the labelled family of 6.4 stores [L, H] in place of u
    gamma: float = Field(0.95, gt=0, lt=1, description="discount (7.2.2)")
    hidden_actor: int = Field(20, ge=1, description="M^theta")
    hidden_critic: int = Field(40, ge=1, description="M^V (AD-HDP: M^Q of its Q, Table 7.8)")
    beta_actor: float = Field(1e-3, gt=0, description="beta^theta, step per sample")
    beta_critic: float = Field(
        1e-3, gt=0, description="beta^V, step per sample (AD-HDP: beta^Q, Table 7.8)"
    )
    hidden_init_variance: PositiveFloat | Literal["1/d"] = Field(
        "1/d", description="variance of the networks' initial hidden weights and biases (7.1): "
        "'1/d', d the network's input dimension, or a number; the text prints N(0, 1) "
        "(SPEC-NOTES 13: a reading to choose per plant, the profiles say which)"
    )
    backend: Literal["torch", "numba"] = Field(
        "torch", description="the learner's arithmetic: 'numba', compiled kernels "
        "(core/kernels), or 'torch', the readable reference they are tested equal to"
    )

    @field_validator("hidden_init_variance", mode="before")
    @classmethod
    def _init_variance(cls, v: Any) -> Any:
        return "1/d" if v is None else v  # None: how the first runs with the field wrote 1/d

    @property
    def init_variance(self) -> float | None:
        """The initial hidden weights' variance, None for 1/d (ArctanMLP's default)."""
        v = self.hidden_init_variance
        return None if v == "1/d" else float(v)

    @model_validator(mode="after")
    def _has_kernel(self) -> _AlgorithmBase:
        if self.backend == "numba" and self.name not in NUMBA_ALGORITHMS:
            raise ValueError(f"algorithm {self.name!r} has no numba kernel yet; "
                             "use backend = 'torch'")
        return self

    @property
    def theta_box(self) -> tuple[float, float] | None:
        """The box of theta that G of (7.1) keeps the actor in; None: no G."""
        return None


class _Bounded(_AlgorithmBase):
    """Algorithms whose actor step goes through G of (7.1)."""

    theta_low: float = Field(-10.0, description="box of theta for G (7.2.2)")
    theta_high: float = Field(10.0, description="box of theta for G (7.2.2)")
    g_c: float = Field(0.2, gt=0, description="c of G (7.1)")

    @property
    def theta_box(self) -> tuple[float, float]:
        return self.theta_low, self.theta_high

    @model_validator(mode="after")
    def _box(self) -> _Bounded:
        if self.theta_low >= self.theta_high:
            raise ValueError("theta_low must be below theta_high")
        return self


class RAWCConfig(_AlgorithmBase):
    """RAWC, Table 4.1."""

    name: Literal["rawc"] = "rawc"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_onestep.py


class RAWCLambdaConfig(_AlgorithmBase):
    """RAWC(lambda), Table 4.2."""

    name: Literal["rawc_lambda"] = "rawc_lambda"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_onestep.py
    lam: float = Field(
        0.5, ge=0, le=1, description="lambda of RAWC(lambda)'s traces (Table 4.2); 7.1: 0.5"
    )


class IRAWCConfig(_Bounded):
    """IRAWC, Table 7.2: the intensive internal loop over the whole database."""

    name: Literal["irawc"] = "irawc"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_irawc.py
    n_inf: int = Field(1000, ge=0, description="max absolute intensity of the internal loop")
    n1: float = Field(0.25, ge=0, description="max intensity relative to #D")
    rho_b: float = Field(5.0, gt=0, description="upper bound b of rho (7.1.2)")
    minibatch: int = Field(
        MINIBATCH_DEFAULT, ge=1,
        description="sample gradients evaluated at one point; 1 = the per-sample loop",
    )


class _SemiIntensive(_Bounded):
    n2: int = Field(2000, ge=1, description="events kept in D, the n2 most recent (7.1.3)")


class _Lambda(_Bounded):
    lambda_max: float = Field(
        0.5, ge=0, lt=1,
        description="lambda_max, bound of every lambda_i (6.2, (6.15)); 7.1: 0.5",
    )
    upsilon_max: float = Field(
        5.0, gt=0, description="Upsilon_max, bound of Upsilon_i (6.2, (6.15)); 7.1: 5"
    )


class SIRAWCConfig(_SemiIntensive, IRAWCConfig):
    """SIRAWC, Table 6.1 / 7.1.3: IRAWC on the n2 most recent events."""

    name: Literal["sirawc"] = "sirawc"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_irawc.py


class IRAWCLambdaConfig(_Lambda, IRAWCConfig):
    """IRAWC(lambda), 6.1-6.2 / 7.1.3."""

    name: Literal["irawc_lambda"] = "irawc_lambda"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_irawc_lambda.py


class SIRAWCLambdaConfig(_SemiIntensive, _Lambda, IRAWCConfig):
    """SIRAWC(lambda), 6.3 / 7.1.3."""

    name: Literal["sirawc_lambda"] = "sirawc_lambda"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_irawc_lambda.py


class ILRAWCConfig(IRAWCConfig):
    """ILRAWC, 6.4 / Table 7.9: IRAWC on labels."""

    labelled: ClassVar[bool] = True
    name: Literal["ilrawc"] = "ilrawc"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_irawc.py


class ILRAWCLambdaConfig(IRAWCLambdaConfig):
    """ILRAWC(lambda), 6.4 with the lambda-estimators of 6.1-6.2."""

    labelled: ClassVar[bool] = True
    name: Literal["ilrawc_lambda"] = "ilrawc_lambda"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_irawc_lambda.py


class SILRAWCConfig(SIRAWCConfig):
    """SILRAWC, 6.3 + 6.4."""

    labelled: ClassVar[bool] = True
    name: Literal["silrawc"] = "silrawc"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_irawc.py


class SILRAWCLambdaConfig(SIRAWCLambdaConfig):
    """SILRAWC(lambda), 6.3 + 6.4 with the lambda-estimators."""

    labelled: ClassVar[bool] = True
    name: Literal["silrawc_lambda"] = "silrawc_lambda"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_irawc_lambda.py


class _ACD(_Bounded):
    action_scale: float = Field(
        5.0, gt=0, description="assumed std of u as an input of Q, R~, S~ (7.1; not in 7.8)"
    )


class ADHDPConfig(_ACD):
    """Randomized AD-HDP, Table 7.5."""

    name: Literal["adhdp"] = "adhdp"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_onestep.py


class OLMHDPConfig(_ACD):
    """On-Line Modeling HDP, Table 7.6, with its model networks R~ (2.4) and S~ (2.5)."""

    name: Literal["olmhdp"] = "olmhdp"
    backend: Literal["torch", "numba"] = "numba"  # tests/test_kernels_onestep.py
    hidden_r: int = Field(40, ge=1, description="M^R of R~ (2.4); Table 7.8: 40")
    hidden_s: int = Field(40, ge=1, description="M^S of S~ (2.5); Table 7.8: 40")
    beta_r: float = Field(0.01, gt=0, description="beta^R of R~; Table 7.8: 0.01")
    beta_s: float = Field(0.01, gt=0, description="beta^S of S~; Table 7.8: 0.01")


# The one list of algorithms: each name's config model. The registry of implementations
# (core/algorithms/__init__.py) is checked against it.
ALGORITHM_CONFIGS: dict[str, type[_AlgorithmBase]] = {
    m.model_fields["name"].default: m
    for m in (RAWCConfig, RAWCLambdaConfig, SIRAWCConfig, IRAWCConfig, ADHDPConfig, OLMHDPConfig,
              IRAWCLambdaConfig, SIRAWCLambdaConfig, ILRAWCConfig, ILRAWCLambdaConfig,
              SILRAWCConfig, SILRAWCLambdaConfig)
}
ALGORITHM_NAMES: tuple[str, ...] = tuple(ALGORITHM_CONFIGS)
LABELLED: tuple[str, ...] = tuple(n for n, m in ALGORITHM_CONFIGS.items() if m.labelled)  # 6.4

# One model per algorithm, chosen by ``name``: a field the chosen algorithm does not take is
# an error that names it.
AlgorithmConfig = Annotated[
    RAWCConfig | RAWCLambdaConfig | SIRAWCConfig | IRAWCConfig | ADHDPConfig | OLMHDPConfig
    | IRAWCLambdaConfig | SIRAWCLambdaConfig | ILRAWCConfig | ILRAWCLambdaConfig
    | SILRAWCConfig | SILRAWCLambdaConfig,
    Field(discriminator="name"),
]


class StopConfig(_Strict):
    trials: int | None = Field(None, ge=1, description="stop after this many trials")
    duration_s: float | None = Field(None, gt=0, description="stop after this much wall time")
    steps: int | None = Field(
        None, ge=1, description="stop after the trial in which the run's plant steps reach this "
        "(a budget of plant time, steps x dt, for plants whose trials grow as they learn)"
    )
    average: float | None = Field(
        None, description="stop once the step-weighted average of the last 10 trials reaches it"
    )
    after_average: int = Field(
        0, ge=0, description="... and this many trials more (the late average, the bound "
        "hits); ``trials`` still caps the run"
    )
    _hit: int | None = PrivateAttr(None)  # trials after which the average was first reached

    def reached(self, rewards: list[float], steps: list[int]) -> bool:
        """The trial-count, plant-step or average-reinforcement stop condition (spec-deviations
        14), in plant terms only; called after every trial, in order."""
        n = len(rewards)
        if self.trials is not None and n >= self.trials:
            return True
        if self.steps is not None and sum(steps) >= self.steps:
            return True
        if self.average is None or n < 10:
            return False
        if self._hit is not None and self._hit > n:  # another run's lists: start again
            self._hit = None
        if self._hit is None and sum(rewards[-10:]) / sum(steps[-10:]) >= self.average:
            self._hit = n
        return self._hit is not None and n >= self._hit + self.after_average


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
    configs: dict[Process, str] = Field(
        default_factory=dict, description="per-process Zenoh config files, before config_dir"
    )
    control_qos: bool = Field(
        True, description="states and actions at Zenoh priority REAL_TIME, express (no "
        "batching), and in lockstep the transitions and weights express too (each step waits "
        "for all four in turn); off: DATA priority, batched, as every other topic"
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
    fsync_period_s: float | None = Field(
        1.0, ge=0, description="learner: the store's transitions reach the disk (fsync) within "
        "this [s] of their write (0: each one; None: never, the OS's write-back); checkpoints "
        "are fsynced before they replace the last one (docs/reliability.md, power cuts)"
    )


class RecordConfig(_Strict):
    """What the recorder writes: every state, action, transition, event and statistic, and the
    learner's weights as often as a replay needs them."""

    weights_every: int = Field(
        100, ge=1, description="lockstep: the weights of every N-th version and the run's last "
        "(the 141 float64 of the cart-pole's actor are 5/6 of a step's bytes; a lockstep "
        "learner's other versions are relearned from the transitions bit for bit, "
        "irl.services.restore.relearn). Realtime records every version whatever N: its "
        "learner's weights depend on timing and cannot be relearned"
    )
    fsync_period_s: float | None = Field(
        1.0, ge=0, description="the MCAP file reaches the disk (fsync) within this [s] of a "
        "chunk's write; chunks are written every 0.5 s (0: each chunk; None: never, the OS's "
        "write-back)"
    )
    view: bool = Field(
        True, description="also the views' channels, derived from the states and trial ends "
        "(irl.services.view): /scene (the plant in Foxglove's 3D panel), /plant/series and "
        "/learning_curve, so the file plays back in Foxglove as the live view shows a run"
    )


class LiveConfig(_Strict):
    """The live view (``irl launch --live``, ``services/live.py``), served by the recorder from
    the messages it records: a Foxglove WebSocket server on ``port`` and, with ``web_port``, the
    browser page. Loopback by default: the protocol has no authentication and the run's
    messages carry its config and weights."""

    enabled: bool = False
    host: str = "127.0.0.1"
    port: int = Field(8765, ge=0, le=65535, description="Foxglove WebSocket (8765: its default)")
    web_port: int | None = Field(None, ge=0, le=65535, description="the page; None: no page")


class SuperviseConfig(_Strict):
    """The launcher's supervisor (``irl launch``): a service that dies (non-zero exit, killed)
    is started again, at most ``max_restarts`` times per process within any ``window_s``;
    every death and restart is published on ``launcher/process`` and so recorded."""

    enabled: bool | None = Field(
        None, description="restart dead services; None: on for realtime runs, off for lockstep"
    )
    processes: list[Literal["explorer", "learner", "recorder"]] = Field(
        ["explorer", "learner", "recorder"],
        description="the services restarted (a restarted recorder writes the run's next "
                    "file, <run>.<n>.mcap); a dead plant ends the run",
    )
    max_restarts: int = Field(3, ge=0, description="restarts of one process within window_s")
    window_s: float = Field(60.0, gt=0, description="the window of max_restarts [s]")

    def on(self, clock: str) -> bool:
        return self.enabled if self.enabled is not None else clock == "realtime"


# 2: one model per algorithm and per plant (the tagged unions above); 3: algorithm.backend;
# 4: minibatch's default 1; 5: the recorder supervised too
CONFIG_VERSION = 6
OLD_SUPERVISED = ["explorer", "learner"]  # supervise.processes's default before version 5


class RunConfig(_Strict):
    config_version: int = Field(
        CONFIG_VERSION, description="the layout of this config; older ones are migrated"
    )
    run_id: str = Field("run", pattern=r"^[A-Za-z0-9_-]{1,64}$")
    seed: int = Field(1, ge=0)
    clock: Literal["lockstep", "realtime"] = "lockstep"
    plant: PlantConfig = CartPolePlant()
    distribution: DistributionConfig = DistributionConfig()
    algorithm: AlgorithmConfig = IRAWCConfig()
    stop: StopConfig = StopConfig(trials=150)
    zenoh: ZenohConfig = ZenohConfig()
    recordings_dir: str = "recordings"
    persist: PersistConfig = PersistConfig()
    record: RecordConfig = RecordConfig()
    live: LiveConfig = LiveConfig()
    action_guard_ms: float = Field(
        2.0, ge=0, description="realtime: an action later than the next deadline minus this misses"
    )
    control_sched: Literal["nice", "fifo"] = Field(
        "fifo", description="realtime: the plant's and explorer's CPU priority, the real-time "
        "policy SCHED_FIFO or nice -10 (either needs root or CAP_SYS_NICE; without it they "
        "warn and run at the default). docs/benchmarks.md, 2-core VM, learner busy: at 10 ms, "
        "FIFO missed no deadline outside the host's stalls in 6 runs (22 560 such states), "
        "nice 0-0.23 % of them per run (12 of 11 913); state -> action p50 1.5-1.7 against "
        "2.2-2.7 ms. At 0.1 s in minutes of host stalls its whole-run p99 was worse (13.7-16.6 "
        "against 5.1-8.0 ms, no deadline missed): nice where that tail matters more"
    )
    control_cpu: int | Literal["auto"] | None = Field(
        None, description="realtime: pin the plant and the explorer, their Zenoh threads too, "
        "to this CPU ('auto': the lowest this run may use; None: not pinned), so that each hop "
        "of the control path wakes a process on the CPU already running: a woken SCHED_FIFO "
        "task goes to the CPU it last ran on, on a VM often another vCPU the host must first "
        "wake. docs/benchmarks.md, 'Where a woken control process waits' (2-core VM, FIFO, "
        "learner busy, 0.1 s): state -> action p99 10.9 ms unpinned, 3.9 ms on CPU 0. Opt-in: "
        "two runs pinned to one CPU contend for it"
    )
    deadline_spin_ms: float = Field(
        0.0, ge=0, description="realtime: the plant sleeps to this long before a state's "
        "deadline and spins the rest (at most action_guard_ms): no late wake-up, at this CPU "
        "cost a period. docs/benchmarks.md: 2 ms takes the period's jitter p99 from ~1 ms to "
        "0.06-0.19 ms; under nice it raised latency p99 (4.6-5.0 -> 6.5-6.8 ms), under "
        "control_sched = fifo hardly (3.8 -> 4.3 ms)"
    )
    warm_wait_ms: float = Field(
        0.0, ge=0, description="realtime, opt-in and not yet measured: the plant after each "
        "state (up to this long) and the explorer from this long before a state is due (up to "
        "twice this) poll for their answer instead of sleeping, yielding the GIL and the core "
        "between looks; meant for the wake-up of a halted vCPU (docs/benchmarks.md, issue 12); "
        "costs up to that CPU a period in each"
    )
    prewarm_ms: float = Field(
        0.0, ge=0, description="realtime, opt-in: this long before a state is due, the plant "
        "and the explorer run their Python of one exchange on a dummy message (nothing sent, "
        "no random number drawn from the run's streams), so that the real one finds its code "
        "in the CPU's caches: after 0.1 s asleep that code runs 9 times slower than warm; "
        "the explorer adopts the weights that came meanwhile there too. docs/benchmarks.md: "
        "beside two burners under FIFO, 2 ms took latency p50 / p99 from 1.63 / 2.35 to "
        "1.29 / 2.06 ms; about 0.3 ms of CPU a period in each"
    )
    fault_misses: int = Field(
        3, ge=1, description="realtime: this many missed actions in a row are a control fault"
    )
    supervise: SuperviseConfig = SuperviseConfig()

    @field_validator("control_cpu", mode="before")
    @classmethod
    def _unpinned(cls, v: Any) -> Any:
        """``--set control_cpu=none`` (TOML, which ``--set`` speaks, has no null)."""
        return None if isinstance(v, str) and v.lower() in ("none", "off", "null") else v

    @model_validator(mode="before")
    @classmethod
    def _default_names(cls, data: Any) -> Any:
        """The tagged unions' defaults: a plant without a name is the cart-pole, an
        algorithm without one IRAWC (as the defaults of the whole config are)."""
        if isinstance(data, dict):
            data = dict(data)
            for part, name in (("plant", "cartpole"), ("algorithm", "irawc")):
                if isinstance(data.get(part), dict):
                    data[part] = {"name": name, **data[part]}
        return data

    @classmethod
    def from_recorded(cls, data: dict[str, Any]) -> RunConfig:
        """A config as a recording holds it, of any ``config_version``. Before version 2 the
        algorithm config was one flat model of every algorithm's hyperparameters (dumped
        whole), so the fields the recorded algorithm never read are dropped; older still,
        the cart-pole's ``substeps`` stood beside ``plant.params``. Before version 3 every run
        was torch's; before version 4 an unset ``minibatch`` meant 32; before version 5 the
        supervisor could not restart the recorder, and its default list is read as today's;
        before version 6 ``control_sched`` defaulted to nice, which a lockstep run never reads
        (the plant and the explorer raise their priority only in realtime), so a lockstep
        recording's is read as today's default too."""
        data = dict(data)
        if data.get("config_version", 1) < 2:
            plant = dict(data.get("plant", {}))
            if "substeps" in plant:
                plant["params"] = {"substeps": plant.pop("substeps"), **plant.get("params", {})}
            data["plant"] = plant
            algo = {"name": "irawc", **data.get("algorithm", {})}
            if (model := ALGORITHM_CONFIGS.get(algo["name"])) is not None:
                algo = {k: v for k, v in algo.items() if k in model.model_fields}
            data["algorithm"] = algo
        if data.get("config_version", 1) < 3:  # recorded before backends: torch's arithmetic
            data["algorithm"] = {"backend": "torch", **data.get("algorithm", {})}
        algo = data.get("algorithm", {})
        model = ALGORITHM_CONFIGS.get(algo.get("name", "irawc"))
        if data.get("config_version", 1) < 4 and model and "minibatch" in model.model_fields:
            data["algorithm"] = {"minibatch": 32, **algo}  # the default before version 4
        if data.get("config_version", 1) < 5 and (
                data.get("supervise", {}).get("processes") == OLD_SUPERVISED):
            # The default of its day, when a recorder could not be restarted: today's default.
            data["supervise"] = {k: v for k, v in data["supervise"].items() if k != "processes"}
        if (data.get("config_version", 1) < 6 and data.get("clock") == "lockstep"
                and data.get("control_sched") == "nice"):
            data["control_sched"] = cls.model_fields["control_sched"].default
        data["config_version"] = CONFIG_VERSION
        return cls.model_validate(data)

    @model_validator(mode="after")
    def _fits(self) -> RunConfig:
        """The labelled family (6.4) needs a plant that reports labels and phi = N(theta,
        sigma^2 I), and the explorer's warm wait (twice ``warm_wait_ms``) and prewarm must leave
        it asleep for part of the period: checked here, before any process starts."""
        if 2 * self.warm_wait_ms >= 1000 * self.plant.dt:
            raise ValueError(f"warm_wait_ms {self.warm_wait_ms:g}: must be less than half the "
                             f"control period ({1000 * self.plant.dt:g} ms)")
        if 2 * self.prewarm_ms >= 1000 * self.plant.dt:
            raise ValueError(f"prewarm_ms {self.prewarm_ms:g}: must be less than half the "
                             f"control period ({1000 * self.plant.dt:g} ms)")
        if self.algorithm.labelled:
            from irl.core.plants import plant_class

            if not plant_class(self.plant.name)[0].has_labels:
                raise ValueError(f"algorithm {self.algorithm.name!r} needs a plant that reports "
                                 f"labels (6.4), e.g. weightlifting; {self.plant.name!r} does not")
            d = self.distribution
            if d.kind != "normal" or isinstance(d.variance, list):
                raise ValueError(f"algorithm {self.algorithm.name!r} needs distribution.kind "
                                 "'normal' with one variance (phi = N(theta, sigma^2 I))")
        return self


def algorithm_config(name: str = "irawc", **fields: Any) -> _AlgorithmBase:
    """The config model of algorithm ``name`` with ``fields`` set (validated)."""
    return TypeAdapter(AlgorithmConfig).validate_python({"name": name, **fields})


def error_line(e: ValidationError) -> str:
    """A config's validation error as one line naming the field: ``algorithm.n2``, not the
    tagged union's ``algorithm.irawc.n2``."""
    err = e.errors()[0]
    loc = [str(x) for x in err["loc"]]
    got = err.get("input")
    more = f" (and {e.error_count() - 1} more)" if e.error_count() > 1 else ""
    if err["type"] == "union_tag_invalid":  # an unknown plant or algorithm name
        ctx = err.get("ctx", {})
        known = str(ctx.get("expected_tags")).replace("'gym'", "'gym:<env id>'")
        return (f"config field {'.'.join(loc)}.name: unknown {loc[-1]} {ctx.get('tag')!r}; "
                f"known: {known}")
    tag = loc.pop(1) if len(loc) > 1 and loc[0] in ("plant", "algorithm") else None
    field = ".".join(loc) or "(config)"
    if err["type"] in ("extra_forbidden", "unexpected_keyword_argument") and tag:
        msg = f"not a parameter of {loc[0]} {tag!r}"
    else:
        msg = err["msg"].removeprefix("Value error, ")
    if isinstance(got, dict):  # a check of the whole config or section: its message names it
        return f"config field {field}: {msg}{more}"
    return f"config field {field}: {msg} (got {got!r}){more}"
