"""Plants behind one gymnasium-style interface (``reset``/``step``)."""

from core.plants.base import Plant, StepResult
from core.plants.cartpole import CartPoleParams, CartPoleSwingUp

PLANTS: dict[str, type[Plant]] = {"cartpole": CartPoleSwingUp}


def make_plant(name: str, seed: int | None = None, **params) -> Plant:
    """Build a plant by its profile name (``cartpole``); ``params`` go to its parameters."""
    if name == "cartpole":
        plant: Plant = CartPoleSwingUp(CartPoleParams(**params))
    else:
        raise ValueError(f"unknown plant {name!r}; known: {sorted(PLANTS)}")
    plant.reset(seed=seed)
    return plant


__all__ = ["PLANTS", "CartPoleParams", "CartPoleSwingUp", "Plant", "StepResult", "make_plant"]
