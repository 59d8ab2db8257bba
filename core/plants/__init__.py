"""Plants behind one gymnasium-style interface (``reset``/``step``)."""

from core.plants.base import Plant, StepResult
from core.plants.cartpole import CartPoleParams, CartPoleSwingUp
from core.plants.weightlifting import Weightlifting, WeightliftingParams

PLANTS: dict[str, type[Plant]] = {"cartpole": CartPoleSwingUp, "weightlifting": Weightlifting}


def make_plant(name: str, seed: int | None = None, **params) -> Plant:
    """Build a plant by its profile name (``cartpole``, ``weightlifting``); ``params`` go to its
    parameters dataclass."""
    if name == "cartpole":
        plant: Plant = CartPoleSwingUp(CartPoleParams(**params))
    elif name == "weightlifting":
        plant = Weightlifting(WeightliftingParams(**params))
    else:
        raise ValueError(f"unknown plant {name!r}; known: {sorted(PLANTS)}")
    plant.reset(seed=seed)
    return plant


__all__ = [
    "PLANTS",
    "CartPoleParams",
    "CartPoleSwingUp",
    "Plant",
    "StepResult",
    "Weightlifting",
    "WeightliftingParams",
    "make_plant",
]
