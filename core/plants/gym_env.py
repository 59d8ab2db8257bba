"""Any core ``Plant`` as a ``gymnasium.Env`` (the optional ``gym`` extra).

    import irl.core.plants.gym_env  # registers "irl/CartPoleSwingUp-v0", "irl/NarendraMIMO-v0"
    env = gymnasium.make("irl/NarendraMIMO-v0", deterministic_reference=True)

Every plant in ``irl.core.plants.PLANTS`` is registered as ``irl/<ClassName>-v0``; keyword
arguments of ``gymnasium.make`` go to the plant's parameters dataclass. The wrapper is thin:
observations are the plant's raw states (not ``features``), actions go to the plant unchanged,
so an action outside the Box gets the thesis's own treatment (clipping and a reward penalty);
only actions beyond ``plant.action_limit`` (malformed, as the plant service rejects them) or
not finite raise ``ValueError``. The plant ends its own trials (``truncated``), so no
``max_episode_steps`` is registered.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from irl.core.plants import PLANTS, CartPoleSwingUp, Plant, make_plant


def nominal_action_bounds(plant: Plant) -> tuple[float, float]:
    """The Box of meaningful controls: ``plant.action_bounds`` if the plant declares it, the
    cart-pole's force clip [-f_max, f_max] (7.2.1), else +-``action_limit`` (maybe infinite)."""
    bounds = getattr(plant, "action_bounds", None)
    if bounds is not None:
        return float(bounds[0]), float(bounds[1])
    if isinstance(plant, CartPoleSwingUp):
        return -plant.p.f_max, plant.p.f_max
    return -plant.action_limit, plant.action_limit


class PlantEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """gymnasium's API over a core Plant; ``plant`` is an instance or a ``make_plant`` name."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"]}

    def __init__(
        self,
        plant: Plant | str,
        render_mode: str | None = None,
        action_low: float | None = None,
        action_high: float | None = None,
        **plant_params: Any,
    ) -> None:
        if render_mode not in (None, "rgb_array"):
            # "human": gymnasium.make wraps rgb_array in its HumanRendering (pygame, a display)
            raise ValueError(f"render_mode {render_mode!r} is not supported (None or "
                             "'rgb_array'; 'human' through gymnasium.make)")
        if isinstance(plant, str):
            plant = make_plant(plant, **plant_params)
        elif plant_params:
            raise TypeError("plant parameters only go with a plant name, not an instance")
        self.plant = plant
        self.render_mode = render_mode
        lo, hi = nominal_action_bounds(plant)
        lo = lo if action_low is None else action_low
        hi = hi if action_high is None else action_high
        self.action_space = spaces.Box(lo, hi, (plant.action_dim,), np.float64)
        # Plant states are unbounded in general (the MIMO's z1 has no bound in B.3).
        self.observation_space = spaces.Box(-np.inf, np.inf, (plant.state_dim,), np.float64)
        # The trial length in plant time and the control period, for real-time users.
        self.metadata = {**self.metadata, "dt": plant.dt, "render_fps": round(1 / plant.dt)}
        self._obs = np.zeros(plant.state_dim)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """``options`` are accepted and ignored (none is defined yet)."""
        super().reset(seed=seed)
        obs, info = self.plant.reset(seed=seed)
        # One generator for env and plant: env.np_random is the one the trial is drawn from.
        self._np_random = self.plant.np_random
        self._obs = np.asarray(obs, dtype=np.float64)
        return self._obs.copy(), dict(info)

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        u = np.asarray(action, dtype=np.float64).reshape(-1)
        if u.shape != (self.plant.action_dim,):
            raise ValueError(f"action must have shape ({self.plant.action_dim},), got {u.shape}")
        if not np.all(np.isfinite(u)) or np.any(np.abs(u) > self.plant.action_limit):
            lim = self.plant.action_limit
            raise ValueError(f"malformed action {u}: beyond +-{lim} or not finite")
        res = self.plant.step(u)
        self._obs = np.asarray(res.obs, dtype=np.float64)
        return (
            self._obs.copy(),
            float(res.reward),
            bool(res.terminated),
            bool(res.truncated),
            dict(res.info),
        )

    def render(self) -> np.ndarray | None:
        """With ``render_mode="rgb_array"`` the plant at its last observation
        (``core/plants/draw.py``), as an (H, W, 3) uint8 array; else None."""
        if self.render_mode != "rgb_array":
            return None
        from irl.core.plants.draw import frame

        return frame(self.plant.name, self._obs, getattr(self.plant, "p", None))


def env_id(plant_cls: type[Plant]) -> str:
    return f"irl/{plant_cls.__name__}-v0"


def register_envs() -> list[str]:
    """Register every plant of ``PLANTS`` with gymnasium (idempotent); returns the ids."""
    ids = []
    for name, (cls, _params) in PLANTS.items():
        eid = env_id(cls)
        if eid not in gymnasium.registry:
            gymnasium.register(
                id=eid,
                entry_point="irl.core.plants.gym_env:PlantEnv",
                kwargs={"plant": name},
                nondeterministic=False,
            )
        ids.append(eid)
    return ids


ENV_IDS = register_envs()
