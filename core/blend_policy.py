"""The Robot Weightlifting actor of section 7.3.1: two PD regulators blended by the load's height.

theta(x; w_theta) (21 numbers ``[k_c, K_p, K_v]``) is the right-hand side of (7.3)-(7.5):

    theta = w(x) [k_c^B, K_p^B, K_v^B] + (1 - w(x)) [0, K_p^S, K_v^S],
    w = 0.5 (1 - sin(pi y_3 / divisor)),  y_3 = cos alpha_1 + cos alpha_2 + cos alpha_3,

with divisor 6 (spec-deviations 7; printed 3). The 39 parameters w_theta, one flat float64 vector:
``[k_c^B (3), K_p^B (9), K_v^B (9), K_p^S (9), K_v^S (9)]`` (matrices row-major; k_c^S = 0).
Initial values (7.3.1): K_v^B = K_v^S = 50 I, the rest 0.

It mirrors core/approximators.ArctanMLP's interface -- ``forward(X) -> (Y, cache)``, ``__call__``,
``vjp(cache, G)``, ``input_vjp(cache, G)``, ``n_params``, ``params`` (a flat tensor updated in
place by the learners), ``get_flat``/``set_flat``, ``n_in``/``n_out`` -- so the algorithms can use
it in place of the actor MLP. Its input X is the plant's features (Weightlifting.features:
``[alpha_1/3, alpha_dot_1/4, alpha_2/3, ...]``), from which it recovers the angles.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from irl.core.approximators import DTYPE, FlatParams


class BlendPDPolicy(FlatParams):
    n_in = 6
    n_out = 21
    n_params = 39

    def __init__(
        self,
        rng: np.random.Generator | None = None,
        *,
        blend_divisor: float = 6.0,
        angle_scale: float = 3.0,
        initial_kv: float = 50.0,
    ) -> None:
        del rng  # deterministic initialisation (7.3.1); kept for ArctanMLP's call signature
        self.divisor = float(blend_divisor)
        self.angle_scale = float(angle_scale)  # features carry alpha / 3 (7.3.1)
        self.params = torch.zeros(self.n_params, dtype=DTYPE)
        eye = torch.eye(3, dtype=DTYPE).reshape(9) * initial_kv
        self.params[12:21] = eye  # K_v^B
        self.params[30:39] = eye  # K_v^S
        self._grad = torch.empty(self.n_params, dtype=DTYPE)
        self._zeros3 = torch.zeros(3, dtype=DTYPE)

    def _straight(self) -> torch.Tensor:
        """[k_c^S = 0, K_p^S, K_v^S] as a 21-vector."""
        return torch.cat([self._zeros3, self.params[21:39]])

    def forward(self, X: torch.Tensor) -> tuple[torch.Tensor, tuple[torch.Tensor, ...]]:
        """theta (B, 21) for features X (B, 6), and the cache that ``vjp``/``input_vjp`` need."""
        alpha = X[:, 0::2] * self.angle_scale
        y3 = torch.cos(alpha).sum(1, keepdim=True)
        arg = math.pi * y3 / self.divisor
        w = 0.5 * (1.0 - torch.sin(arg))  # (B, 1)
        bend, straight = self.params[:21], self._straight()
        Y = straight + w * (bend - straight)
        return Y, (alpha, arg, w)

    def __call__(self, X: torch.Tensor) -> torch.Tensor:
        return self.forward(X)[0]

    def vjp(self, cache: tuple[torch.Tensor, ...], G: torch.Tensor) -> torch.Tensor:
        """sum_i (d theta_i / d w_theta)^T G_i, flat (39,); a shared buffer like ArctanMLP's."""
        _alpha, _arg, w = cache
        grad = self._grad
        torch.sum(w * G, 0, out=grad[:21])
        torch.sum((1.0 - w) * G[:, 3:], 0, out=grad[21:])
        return grad

    def input_vjp(self, cache: tuple[torch.Tensor, ...], G: torch.Tensor) -> torch.Tensor:
        """(d theta_i / d X_i)^T G_i per sample, shape (B, 6); only the angle features matter."""
        alpha, arg, _w = cache
        dtheta_dw = self.params[:21] - self._straight()
        dw_dy3 = -0.5 * torch.cos(arg) * math.pi / self.divisor  # (B, 1)
        g_alpha = (G @ dtheta_dw)[:, None] * dw_dy3 * (-torch.sin(alpha)) * self.angle_scale
        out = torch.zeros(G.shape[0], self.n_in, dtype=DTYPE)
        out[:, 0::2] = g_alpha
        return out
