"""Plants behind one gymnasium-style interface (``reset``/``step``)."""

from core.plants.base import Plant, StepResult
from core.plants.cartpole import CartPoleParams, CartPoleSwingUp
from core.plants.mimo import MIMOParams, NarendraMIMO

PLANTS: dict[str, type[Plant]] = {"cartpole": CartPoleSwingUp, "mimo": NarendraMIMO}


def make_plant(name: str, seed: int | None = None, **params) -> Plant:
    """Build a plant by its profile name (``cartpole``, ``mimo``); ``params`` go to its
    parameters dataclass (e.g. ``make_plant("mimo", deterministic_reference=True)``)."""
    if name == "cartpole":
        plant: Plant = CartPoleSwingUp(CartPoleParams(**params))
    elif name == "mimo":
        plant = NarendraMIMO(MIMOParams(**params))
    else:
        raise ValueError(f"unknown plant {name!r}; known: {sorted(PLANTS)}")
    plant.reset(seed=seed)
    return plant


__all__ = [
    "PLANTS",
    "CartPoleParams",
    "CartPoleSwingUp",
    "MIMOParams",
    "NarendraMIMO",
    "Plant",
    "StepResult",
    "make_plant",
]
