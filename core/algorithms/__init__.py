"""The learning algorithms, one module per table of the thesis, behind one interface."""

from core.algorithms.base import Algorithm, Transition
from core.algorithms.irawc import IRAWC
from core.algorithms.rawc import RAWC
from core.config import RunConfig
from core.plants import Plant

ALGORITHMS: dict[str, type[Algorithm]] = {"rawc": RAWC, "irawc": IRAWC}


def make_algorithm(cfg: RunConfig, plant: Plant, seed: int) -> Algorithm:
    return ALGORITHMS[cfg.algorithm.name](cfg, plant, seed)


__all__ = ["ALGORITHMS", "IRAWC", "RAWC", "Algorithm", "Transition", "make_algorithm"]
