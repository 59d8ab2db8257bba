"""The learning algorithms, one module per table of the thesis, behind one interface."""

from irl.core.algorithms.adhdp import ADHDP
from irl.core.algorithms.base import Algorithm, Transition
from irl.core.algorithms.irawc import IRAWC
from irl.core.algorithms.irawc_lambda import IRAWCLambda
from irl.core.algorithms.labelled import ILRAWC, SILRAWC, ILRAWCLambda, SILRAWCLambda
from irl.core.algorithms.olmhdp import OLMHDP
from irl.core.algorithms.rawc import RAWC
from irl.core.algorithms.rawc_lambda import RAWCLambda
from irl.core.algorithms.sirawc import SIRAWC
from irl.core.algorithms.sirawc_lambda import SIRAWCLambda
from irl.core.config import RunConfig
from irl.core.plants import Plant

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
