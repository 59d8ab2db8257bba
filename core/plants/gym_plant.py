"""Any gymnasium environment with a Box action space as a plant: ``plant.name = "gym:<env id>"``.

The episode is the trial: ``terminated`` is the thesis's terminal event (no bootstrapping),
``truncated`` a time-out (gymnasium's ``TimeLimit`` or the env's own). The control period is
``params.dt``, by default the env's own (``env.unwrapped.dt``, else ``1 / render_fps``).

Actions are normalised, as MIMO's are (7.4.1): the actor and the exploration distribution work
in [-1, 1]^m, and the plant maps u to the env's Box, ``center + half_width * clip(u, -1, 1)``.
So a profile's exploration variance means the same fraction of the action range on every env.

Inputs are normalised too (the approximators want them of order one, 7.1): features are
``(obs - obs_center) / obs_scale``, from the observation space's bounds where they are finite
(center and half width), else from a random-policy probe (``probe_steps`` uniform actions from
seed ``probe_seed``: the mean and twice the standard deviation), else the user's own
``obs_center`` / ``obs_scale``. They are resolved once, when the config is validated
(``resolve``), and stay in the config: every process, the recording and a resumed run read the
same numbers, and the probe never runs twice.

A non-finite observation at run time ends the trial as a time-out (its transition is learned
from as if it ended there, with the last finite state) and is counted in ``rejected``; one in
the probe is a config error before any process starts.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import ConfigDict

from irl.core.plants.base import Plant, StepResult

PREFIX = "gym:"


@dataclass(frozen=True)
class GymParams:
    """``plant.params`` of a ``gym:<env id>`` plant."""

    __pydantic_config__ = ConfigDict(extra="forbid")

    env_id: str = ""  # set from the plant's name; not written by hand
    kwargs: dict[str, Any] = field(default_factory=dict)  # to gymnasium.make
    dt: float | None = None  # control period [s]; None: the env's own
    obs_center: tuple[float, ...] | None = None  # None: from the bounds or the probe
    obs_scale: tuple[float, ...] | None = None
    normalisation: str = ""  # how center and scale were found: "bounds", "probe", "user"
    probe_steps: int = 2000
    probe_seed: int = 0

    def __post_init__(self) -> None:
        if self.dt is not None and not self.dt > 0:
            raise ValueError(f"dt must be > 0, got {self.dt}")
        if self.obs_scale is not None and not all(s > 0 for s in self.obs_scale):
            raise ValueError(f"obs_scale must be > 0, got {self.obs_scale}")
        if self.probe_steps < 10:
            raise ValueError(f"probe_steps must be at least 10, got {self.probe_steps}")


def make_env(env_id: str, kwargs: dict[str, Any]):
    """``gymnasium.make`` with the errors a user can cause turned into one-line ValueErrors."""
    try:
        import gymnasium
    except ImportError:
        raise ValueError(f"plant 'gym:{env_id}' needs gymnasium: pip install -e .[gym]") from None
    try:
        return gymnasium.make(env_id, **kwargs)
    except gymnasium.error.Error as e:  # unknown id, unregistered namespace, wrong version
        raise ValueError(f"plant 'gym:{env_id}': {str(e).splitlines()[0]}") from None
    except (TypeError, ImportError, ModuleNotFoundError) as e:  # bad kwargs, a missing extra
        raise ValueError(f"plant 'gym:{env_id}': {e}") from None


def _box_of(env, env_id: str, which: str):
    from gymnasium import spaces

    space = getattr(env, which)
    if not isinstance(space, spaces.Box) or len(space.shape) != 1:
        kind = type(space).__name__
        raise ValueError(f"plant 'gym:{env_id}': its {which.replace('_', ' ')} is {kind} "
                         f"{getattr(space, 'shape', '')}; a plant needs a 1-D Box")
    return space


def resolve(params: GymParams) -> GymParams:
    """``params`` with the control period and the input normalisation found (see the module
    doc); a ValueError of one line for an env that cannot be a plant."""
    env = make_env(params.env_id, params.kwargs)
    try:
        act = _box_of(env, params.env_id, "action_space")
        obs = _box_of(env, params.env_id, "observation_space")
        if not (np.all(np.isfinite(act.low)) and np.all(np.isfinite(act.high))):
            raise ValueError(f"plant 'gym:{params.env_id}': its action Box is unbounded; "
                             "normalised actions need finite bounds")
        dt = params.dt
        if dt is None:
            dt = getattr(env.unwrapped, "dt", None)
        if dt is None and (fps := env.metadata.get("render_fps")):
            dt = 1.0 / fps
        if dt is None:
            raise ValueError(f"plant 'gym:{params.env_id}': the env has no control period; "
                             "set plant.params.dt")
        center, scale, how = params.obs_center, params.obs_scale, "user"
        if center is None or scale is None:
            lo, hi = obs.low.astype(float), obs.high.astype(float)
            bounded = np.isfinite(lo) & np.isfinite(hi)
            c, s = np.where(bounded, lo, 0.0) / 2 + np.where(bounded, hi, 0.0) / 2, \
                np.maximum(np.where(bounded, hi, 1.0) / 2 - np.where(bounded, lo, 0.0) / 2, 1e-9)
            how = "bounds"
            if not bounded.all():  # the unbounded coordinates from the probe
                pc, ps = _probe(env, params)
                c, s, how = np.where(bounded, c, pc), np.where(bounded, s, ps), "probe"
            center = tuple(map(float, c)) if center is None else center
            scale = tuple(map(float, s)) if scale is None else scale
        if len(center) != obs.shape[0] or len(scale) != obs.shape[0]:
            raise ValueError(f"plant 'gym:{params.env_id}': obs_center and obs_scale need "
                             f"{obs.shape[0]} values, got {len(center)} and {len(scale)}")
        return dataclasses.replace(params, dt=float(dt), obs_center=tuple(center),
                                   obs_scale=tuple(scale), normalisation=how)
    finally:
        env.close()


def _probe(env, params: GymParams) -> tuple[np.ndarray, np.ndarray]:
    """The mean and twice the standard deviation of the observations under uniform random
    actions (a scale that keeps most inputs within [-1, 1])."""
    env.action_space.seed(params.probe_seed)
    x, _ = env.reset(seed=params.probe_seed)
    seen = [x]
    for _ in range(params.probe_steps):
        x, _r, terminated, truncated, _ = env.step(env.action_space.sample())
        seen.append(x)
        if terminated or truncated:
            x, _ = env.reset()
            seen.append(x)
    a = np.asarray(seen, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"plant 'gym:{params.env_id}': the env returned a non-finite "
                         "observation in the random-policy probe")
    return a.mean(axis=0), np.maximum(2 * a.std(axis=0), 1e-6)


class GymPlant(Plant):
    """A gymnasium env behind the plant interface (see the module doc); ``params`` resolved."""

    actor_kind = "mlp"
    action_limit = 100.0  # normalised: far beyond [-1, 1] is a malformed action
    action_bounds = (-1.0, 1.0)  # the normalised cube (the gym wrapper's Box)

    def __init__(self, params: GymParams) -> None:
        super().__init__()
        if params.obs_center is None or params.dt is None:
            params = resolve(params)
        self.p = params
        self.name = PREFIX + params.env_id
        self.env = make_env(params.env_id, params.kwargs)
        act = self.env.action_space
        self._center = (act.high + act.low).astype(float) / 2
        self._half = (act.high - act.low).astype(float) / 2
        self._obs_center = np.asarray(params.obs_center, dtype=float)
        self._obs_scale = np.asarray(params.obs_scale, dtype=float)
        self.state_dim = self.feature_dim = int(self.env.observation_space.shape[0])
        self.action_dim = int(act.shape[0])
        self.dt = float(params.dt)
        self.state = np.zeros(self.state_dim)
        self.rejected = 0  # non-finite observations, each ending its trial

    def reset(self, *, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:  # the env's own generator, seeded from ours (gymnasium semantics)
            self.np_random = np.random.default_rng(seed)
            x, info = self.env.reset(seed=int(self.np_random.integers(2**31)))
        else:
            x, info = self.env.reset()
        self.state = np.asarray(x, dtype=float)
        return self.state.copy(), dict(info)

    def step(self, action: np.ndarray) -> StepResult:
        u = np.clip(np.asarray(action, dtype=float).reshape(-1), -1.0, 1.0)
        a = (self._center + self._half * u).astype(self.env.action_space.dtype)
        x, r, terminated, truncated, info = self.env.step(a)
        x = np.asarray(x, dtype=float)
        info = {**info, "applied": u}
        if not np.all(np.isfinite(x)) or not np.isfinite(r):
            self.rejected += 1
            info["rejected"] = "non-finite observation or reward"
            return StepResult(self.state.copy(), 0.0, False, True, info)
        self.state = x
        return StepResult(x.copy(), float(r), bool(terminated), bool(truncated), info)

    def features(self, states: np.ndarray) -> np.ndarray:
        return (np.asarray(states, dtype=float) - self._obs_center) / self._obs_scale
