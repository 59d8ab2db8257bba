"""The learning algorithms, one module per table of the thesis, behind one interface."""

from core.algorithms.adhdp import ADHDP
from core.algorithms.base import Algorithm, Transition
from core.algorithms.irawc import IRAWC
from core.algorithms.irawc_lambda import IRAWCLambda
from core.algorithms.labelled import ILRAWC, SILRAWC, ILRAWCLambda, SILRAWCLambda
from core.algorithms.olmhdp import OLMHDP
from core.algorithms.rawc import RAWC
from core.algorithms.rawc_lambda import RAWCLambda
from core.algorithms.sirawc import SIRAWC
from core.algorithms.sirawc_lambda import SIRAWCLambda
from core.config import RunConfig
from core.plants import Plant

ALGORITHMS: dict[str, type[Algorithm]] = {
    "rawc": RAWC,  # Table 4.1
    "rawc_lambda": RAWCLambda,  # Table 4.2
    "sirawc": SIRAWC,  # Table 6.1 / 7.1.3
    "irawc": IRAWC,  # Table 7.2
    "irawc_lambda": IRAWCLambda,  # 6.1, 6.2 / 7.1.3
    "sirawc_lambda": SIRAWCLambda,  # 6.3 / 7.1.3
    "adhdp": ADHDP,  # Table 7.5
    "olmhdp": OLMHDP,  # Table 7.6
    "ilrawc": ILRAWC,  # 6.4 (labels), Table 7.9
    "ilrawc_lambda": ILRAWCLambda,
    "silrawc": SILRAWC,
    "silrawc_lambda": SILRAWCLambda,
}


def make_algorithm(cfg: RunConfig, plant: Plant, seed: int) -> Algorithm:
    return ALGORITHMS[cfg.algorithm.name](cfg, plant, seed)


__all__ = [
    "ADHDP",
    "ALGORITHMS",
    "ILRAWC",
    "IRAWC",
    "OLMHDP",
    "RAWC",
    "SILRAWC",
    "SIRAWC",
    "Algorithm",
    "ILRAWCLambda",
    "IRAWCLambda",
    "RAWCLambda",
    "SILRAWCLambda",
    "SIRAWCLambda",
    "Transition",
    "make_algorithm",
]
