"""Plants behind one gymnasium-style interface (``reset``/``step``), built by profile name."""

from __future__ import annotations

import dataclasses
from typing import Any

from irl.core.plants.base import Plant, StepResult
from irl.core.plants.cartpole import CartPoleParams, CartPoleSwingUp
from irl.core.plants.gym_plant import PREFIX as GYM_PREFIX
from irl.core.plants.gym_plant import GymParams, GymPlant
from irl.core.plants.mimo import MIMOParams, NarendraMIMO
from irl.core.plants.weightlifting import Weightlifting, WeightliftingParams

# name -> (plant class, its frozen params dataclass)
PLANTS: dict[str, tuple[type[Plant], type]] = {
    "cartpole": (CartPoleSwingUp, CartPoleParams),
    "weightlifting": (Weightlifting, WeightliftingParams),
    "mimo": (NarendraMIMO, MIMOParams),
}


def plant_class(name: str) -> tuple[type[Plant], type]:
    """(plant class, params dataclass) of plant ``name``: one of ``PLANTS`` or ``gym:<env id>``."""
    if name.startswith(GYM_PREFIX):
        return GymPlant, GymParams
    if name not in PLANTS:
        raise ValueError(f"unknown plant {name!r}; known: {sorted(PLANTS)} or 'gym:<env id>'")
    return PLANTS[name]


def plant_params(name: str, params: dict[str, Any] | None = None):
    """The params dataclass of plant ``name`` with ``params`` set; a ValueError names the
    unknown or invalid field (so a profile's typo fails before any process starts)."""
    cls = plant_class(name)[1]
    if cls is GymParams:
        params = {"env_id": name.removeprefix(GYM_PREFIX), **(params or {})}
    params = dict(params or {})
    known = {f.name for f in dataclasses.fields(cls)}
    if stray := sorted(set(params) - known):
        raise ValueError(f"{stray} are not parameters of plant {name!r}; it has {sorted(known)}")
    from pydantic import TypeAdapter, ValidationError

    try:  # the dataclass's field types checked (and TOML lists made tuples), then its own checks
        return TypeAdapter(cls).validate_python(params)
    except ValidationError as e:
        err = e.errors()[0]
        where = ".".join(str(x) for x in err["loc"])
        raise ValueError(f"plant {name!r} parameter {where}: {err['msg']}") from None
    except (TypeError, ValueError) as e:
        raise ValueError(f"plant {name!r}: {e}") from None


def build_plant(cfg: Any) -> Plant:
    """The plant of run config ``cfg`` (an ``irl.core.config.RunConfig``; not imported here,
    the config imports the plants) from its typed, validated params: no second validation."""
    plant = plant_class(cfg.plant.name)[0](cfg.plant.params)
    plant.reset()
    return plant


def make_plant(name: str, seed: int | None = None, **params) -> Plant:
    """Build a plant by its profile name; ``params`` go to its parameters dataclass."""
    p = plant_params(name, params)
    plant = plant_class(name)[0](p)
    plant.reset(seed=seed)
    return plant


__all__ = [
    "PLANTS",
    "CartPoleParams",
    "CartPoleSwingUp",
    "GymParams",
    "GymPlant",
    "MIMOParams",
    "NarendraMIMO",
    "Plant",
    "StepResult",
    "Weightlifting",
    "WeightliftingParams",
    "build_plant",
    "make_plant",
    "plant_class",
    "plant_params",
]
