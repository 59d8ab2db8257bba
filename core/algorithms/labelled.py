"""The labelled family of section 6.4: ILRAWC, ILRAWC(lambda), SILRAWC, SILRAWC(lambda).

For a hierarchical controller the action u_t only parametrises the low-level law a = C(x; u_t)
(6.17); what drives the future rewards is the pair of trajectories <X_t, A_t>. Instead of
<x_t, u_t, phi_t> the database keeps

    H_t = H(X_t)  (6.20),   L_t = L(A_t)  (6.19),   phi^L_t = phi^L(L_t; H_t, theta(x_t; w_theta)),

and the internal loop raises (or lowers) the density phi^L(L_i; H_i, theta(x_i; w_theta)) of
labels that lead to large future rewards. With n = 2, delta_1 = 0, delta_2 = Delta/2 (7.3.2)
L is the pair of PD torques before clipping and H the pair of states (spec-deviations 9); for
u ~ N(theta, sigma^2 I) phi^L is normal (core/labels.PDLabelDensity).

Everything else is the unlabelled algorithm's: the estimators, the intensity, the bounded
database of the semi-intensive versions. So each class here is its parent with phi replaced by
phi^L and the action column of D holding [L_t, H_t] (``LabelPhi``: phi^L as a density of that
concatenation, with the interface of core.distributions).
"""

from __future__ import annotations

import numpy as np
import torch

from irl.core.algorithms.irawc import IRAWC
from irl.core.algorithms.irawc_lambda import IRAWCLambda
from irl.core.algorithms.sirawc import SIRAWC
from irl.core.algorithms.sirawc_lambda import SIRAWCLambda
from irl.core.config import RunConfig
from irl.core.labels import PDLabelDensity
from irl.core.plants import Plant


class LabelPhi:
    """phi^L(L; H, theta) as a density of the stored vector ``[L, H]`` given theta."""

    def __init__(self, density: PDLabelDensity) -> None:
        self.density = density
        self.dim = density.dim  # theta's dimension
        self.k = density.label_dim
        self.u_dim = density.label_dim + density.h_dim

    def log_prob(self, lh: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        return self.density.log_prob(lh[:, : self.k], lh[:, self.k :], theta)

    def grad_log_prob(self, lh: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
        return self.density.grad_log_prob(lh[:, : self.k], lh[:, self.k :], theta)

    def sample(self, theta: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        raise TypeError("phi^L is a density of labels: actions are drawn from phi")

    def stored(self, lh, theta: np.ndarray) -> tuple[np.ndarray, float]:
        """[L_t, H_t] as D stores it and ln phi^L_t at the theta the action was drawn with.
        Rounded to the database's float32 first, so that the stored label itself adds no
        rounding to the density ratio (D's float32 x and ln phi_t still do: |ln rho| ~ 1e-7
        at an unchanged theta)."""
        lh = np.asarray(lh, dtype=np.float64).astype(np.float32).astype(np.float64)
        if lh.shape != (self.u_dim,):
            raise ValueError(f"a label [L, H] has {self.u_dim} numbers, got shape {lh.shape}")
        t = torch.as_tensor(np.asarray(theta, dtype=np.float64)[None])
        return lh, float(self.log_prob(torch.as_tensor(lh[None]), t)[0])


def make_label_phi(cfg: RunConfig, plant: Plant) -> LabelPhi:
    """phi^L for the run's plant and phi (a normal N(theta, sigma^2 I))."""
    if not plant.has_labels:
        raise ValueError(f"{cfg.algorithm.name} needs a plant that reports labels (6.4); "
                         f"{plant.name} does not")
    d = cfg.distribution
    if d.kind != "normal" or isinstance(d.variance, list):
        raise ValueError("the labelled algorithms need phi = N(theta, sigma^2 I): "
                         "distribution.kind = 'normal' with one variance")
    return LabelPhi(PDLabelDensity(float(d.variance)))


class _Labelled:
    """Mixin: phi -> phi^L and D's action column -> [L, H]; the parent does the rest."""

    labelled = True
    anneals = False  # phi^L's variance is the labels' (spec-deviations 9)

    def stored_action_dim(self) -> int:
        # Called from IRAWC.__init__ (after Algorithm.__init__ has set phi): swap phi for phi^L.
        self.dist = make_label_phi(self.cfg, self.plant)
        return self.dist.u_dim


class ILRAWC(_Labelled, IRAWC):  # 6.4; Table 7.9 column ILRAWC
    name = "ilrawc"


class ILRAWCLambda(_Labelled, IRAWCLambda):  # 6.4 with the lambda-estimators of 6.1-6.2
    name = "ilrawc_lambda"


class SILRAWC(_Labelled, SIRAWC):  # 6.3 + 6.4
    name = "silrawc"


class SILRAWCLambda(_Labelled, SIRAWCLambda):  # 6.3 + 6.4 with lambda-estimators
    name = "silrawc_lambda"
