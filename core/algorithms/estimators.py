"""The math the algorithms share: the one-step temporal difference, rho of (3.12) with its
gradient factor, and G of (7.1).

- ``one_step_td``: d_i = q_i(w_V) - V(x_i), q_i = r_{i+1} + gamma V(x_{i+1}) of (5.3)
  (Table 7.2 step 4(a)); d_i = r_{i+1} - V(x_i) after an unacceptable x_{i+1}
  (spec-deviations 2). IRAWC's step 4(a) (irawc.py) and every level of IRAWC(lambda)'s
  recursion (6.14) (irawc_lambda.py).
- ``rho_and_grad_coef``: rho_i = min(phi(u_i; theta) / phi_i, b) of (3.12) and (6.8), b = 5 in
  7.1.2, and its gradient in theta. IRAWC and its family (Table 7.2 steps 4(b), 4(c); the rho's
  of (6.10) in IRAWC(lambda)'s recursion and of (6.15)'s lambdas).
- ``bound_G``: G of (7.1), which keeps theta(x) in a box. IRAWC (Table 7.2 step 4(c)), AD-HDP
  (Table 7.5 step 3) and OLM-HDP (Table 7.6 step 4).
"""

from __future__ import annotations

import torch


def one_step_td(r, boot, v_next, v):
    """d_i = r_{i+1} + gamma V(x_{i+1}) - V(x_i), q_i of (5.3) less V(x_i) (Table 7.2 step 4(a)).

    ``boot`` is gamma, or 0 where x_{i+1} was not acceptable (spec-deviations 2: then
    d_i = r_{i+1} - V(x_i); a time-out is not terminal and bootstraps). Elementwise, on tensors
    or arrays alike.
    """
    return r + boot * v_next - v


def rho_and_grad_coef(
    logp_now: torch.Tensor, logp_old: torch.Tensor, b: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """rho = min(phi/phi_t, b) of (3.12), (6.8) (b = 5, 7.1.2), from ln phi(u; theta(x)) and
    ln phi_t, and the factor c with d rho/d theta = c * d ln phi/d theta.

    Below b, d rho/d theta = (phi/phi_t) d ln phi/d theta, so c = phi/phi_t; where the ratio is
    clipped at b, rho is flat in theta and c = 0 (spec-deviations 3). The g_i^Phi of 7.1.2 is
    c * d ln phi/d theta.
    """
    ratio = torch.exp(logp_now - logp_old)
    rho = torch.clamp(ratio, max=b)
    coef = torch.where(ratio < b, ratio, torch.zeros_like(ratio))
    return rho, coef


def bound_G(g: torch.Tensor, theta: torch.Tensor, low: float, high: float,
            c: float) -> torch.Tensor:
    """G of (7.1), coordinatewise: G_j(g, theta) = g_j if theta_j in [theta_j^m, theta_j^M],
    max{g_j, c} if theta_j < theta_j^m, min{g_j, -c} if theta_j > theta_j^M (c > 0): outside the
    box the step must point back by at least c. Rows of g and theta are samples."""
    g = torch.where(theta < low, torch.clamp(g, min=c), g)
    return torch.where(theta > high, torch.clamp(g, max=-c), g)
