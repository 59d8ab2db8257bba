"""Message models. Every message carries the run id, its publisher's sequence number (from 0,
without gaps), the plant time it refers to and the wall time it was sent."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

Vector = list[float]


class Header(BaseModel):
    # NaN and infinities are rejected at parse time: they never reach a plant or a policy.
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    run_id: str = Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")
    seq: int = Field(ge=0, description="per-publisher sequence number")
    plant_time: float = Field(ge=0, description="plant time [s] the message refers to")
    wall_time: float = Field(description="sender's wall clock, Unix time [s]")


class PlantState(Header):
    """The plant's state at a control instant, with the reward for arriving in it."""

    step: int = Field(ge=0, description="global control step of the run")
    trial: int = Field(ge=0)
    trial_step: int = Field(ge=0, description="0 for a trial's initial state")
    x: Vector
    reward: float | None = Field(None, description="r_{t+1}; None at a trial's initial state")
    terminal: bool = Field(False, description="x is not acceptable: the trial ends, no bootstrap")
    truncated: bool = Field(False, description="the trial's random duration ran out")
    force: float | None = Field(None, description="cart-pole: force applied over the last period")
    label: Vector | None = Field(
        None, description="plants with labels (6.4): [L, H] of the last period, (6.19), (6.20)"
    )
    answered_step: int | None = Field(None, description="step whose action was applied")
    action_missed: bool = Field(False, description="realtime: no action by its deadline")
    action_latency: float | None = Field(
        None, ge=0, description="seconds from publishing the previous state to its action's arrival"
    )
    deadline_misses: int = Field(0, ge=0, description="running count of missed actions")
    fault: bool = Field(
        False, description="control fault: the plant's safe action was applied over the last "
        "period and the trial ends (reason 'fault'); the state also has truncated set"
    )


class Action(Header):
    """u_t ~ phi(. ; theta(x_t; w)), the answer to one PlantState."""

    step: int = Field(ge=0, description="the PlantState.step this answers")
    u: Vector
    theta: Vector
    logphi: float = Field(description="ln phi(u_t; theta_t)")
    weights_version: int = Field(ge=0)


class TransitionMsg(Header):
    """The five <x_t, u_t, r_{t+1}, x_{t+1}, phi_t> with its terminal flag and trial."""

    step: int = Field(ge=0, description="step of x_t")
    trial: int = Field(ge=0)
    x: Vector
    u: Vector
    r: float
    x_next: Vector
    logphi: float
    terminal: bool
    truncated: bool
    weights_version: int = Field(ge=0)
    label: Vector | None = Field(
        None, description="the labelled family (6.4): [L_t, H_t] stored in place of u_t"
    )
    label_logphi: float | None = Field(
        None, description="the labelled family: ln phi^L(L_t; H_t, theta(x_t)) in place of logphi"
    )


class PolicyWeights(Header):
    """The actor's flat weight vector; ``version`` = transitions the learner has processed."""

    version: int = Field(ge=0)
    algorithm: str
    n_params: int = Field(ge=1)
    weights: Vector


class TrialEvent(Header):
    kind: Literal["start", "end"]
    trial: int = Field(ge=0)
    steps: int = Field(0, ge=0)
    total_reward: float = 0.0
    # "fault": the explorer fell silent (token gone, or fault_misses actions missed in a row).
    reason: Literal["", "unacceptable", "timeout", "stopped", "fault"] = ""
    deadline_misses: int = Field(0, ge=0, description="running count of missed actions")


class LearnerStats(Header):
    version: int = Field(ge=0)
    db_size: int = Field(ge=0)
    updates: int = Field(ge=0, description="sample updates for the latest transition")
    owed: int = Field(ge=0, description="sample updates the intensity asked for")
    total_updates: int = Field(ge=0)
    mean_abs_td: float
    mean_rho: float
    updates_per_s: float = Field(ge=0)


class RunMeta(Header):
    """Full config and seeds; also written as MCAP metadata."""

    config: dict[str, Any]
    seeds: dict[str, int]
    versions: dict[str, str]


class ProcessEvent(Header):
    """The launcher's supervisor: a service is up for the first time (its liveliness token),
    died, was restarted (and is alive again), or the restart limit was reached and the run is
    given up."""

    process: Literal["plant", "explorer", "learner", "recorder"]
    kind: Literal["started", "died", "restarted", "gave_up"]
    exit_code: int | None = Field(None, description="the dead process's; -N = killed by signal N")
    restart_count: int = Field(0, ge=0, description="restarts of this process so far in the run")
    downtime_s: float | None = Field(
        None, ge=0, description="started: from the launch; restarted: from the death seen, "
        "to the (new) process's liveliness token"
    )


# The views' own channels (the live Foxglove server, the browser page, the recordings' view
# channels): derived from the run's messages by ``services/view.py``, never on the bus. Plain
# models without the Header: a viewer plots them by field name, whatever the run.


class CurvePoint(BaseModel):
    """The learning curve, one point per finished trial: the step-weighted average of the last
    ``window`` trials (7.2.2's figures; fewer while there are fewer)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    trial: int = Field(ge=1, description="trials finished")
    steps: int = Field(ge=0, description="the trial's steps")
    reward_per_step: float = Field(description="the trial's total reward over its steps")
    average: float = Field(description="step-weighted average of the last `window` trials")
    window: int = Field(ge=1)
    plant_time: float = Field(ge=0, description="plant time [s] at the trial's end")


class PlantSeries(BaseModel):
    """One control instant's plot-ready values, by name: the plant's outputs (and, for MIMO,
    their references), the reward and the last action."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    trial: int = Field(ge=0)
    step: int = Field(ge=0)
    plant_time: float = Field(ge=0)
    values: dict[str, float]
