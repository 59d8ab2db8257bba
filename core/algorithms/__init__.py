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
from irl.core.config import ALGORITHM_CONFIGS, ALGORITHM_NAMES, RunConfig
from irl.core.plants import Plant

ALGORITHMS: dict[str, type[Algorithm]] = {
    cls.name: cls
    for cls in (
        RAWC,  # Table 4.1
        RAWCLambda,  # Table 4.2
        SIRAWC,  # Table 6.1 / 7.1.3
        IRAWC,  # Table 7.2
        IRAWCLambda,  # 6.1, 6.2 / 7.1.3
        SIRAWCLambda,  # 6.3 / 7.1.3
        ADHDP,  # Table 7.5
        OLMHDP,  # Table 7.6
        ILRAWC,  # 6.4 (labels), Table 7.9
        ILRAWCLambda,
        SILRAWC,
        SILRAWCLambda,
    )
}
# The config's list of algorithms (core/config.py) is the one source of names and of the
# labelled set; every name has exactly one implementation here.
if set(ALGORITHMS) != set(ALGORITHM_NAMES) or any(
    cls.labelled != ALGORITHM_CONFIGS[name].labelled for name, cls in ALGORITHMS.items()
):
    raise ImportError("core.algorithms.ALGORITHMS does not match core.config.ALGORITHM_CONFIGS")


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
