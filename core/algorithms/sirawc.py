"""SIRAWC, Table 6.1 as implemented in 7.1.3: Table 7.2 over the n2 most recent events only.

Exploration loop, step 3: add the five <x_t, u_t, r_{t+1}, x_{t+1}, phi_t> to D "and remove from
the database all events up to the step t - n" (n = n2 of Table 7.4): D is a ring of n2 slots, the
newest five overwriting the oldest (core/database.py, ``max_len``).

Internal loop, step 4: IRAWC's (irawc.py, unchanged): min(n1 #D, n_inf) sample updates per control
step, now with #D <= n2, on indexes drawn by reshuffling the held events, each one

  (a) d_i = r + gamma V(x') - V(x)        (d_i = r - V(x) if x' is not acceptable)
  (b) w_V     += beta^V d_i rho_i dV(x)/dw_V
  (c) w_theta += beta^theta dtheta(x)/dw_theta G(d_i d rho_i/d theta, theta(x))

which are stochastic steps of the quasi-minimization of Psi^n_t and the maximization of Phi^n_t
(section 6.3: the sums (5.5) and (5.11) over i = t-n+1..t, divided by n). Because #D stops growing
at n2, the intensity stops at min(n1 n2, n_inf): "a number of optimization steps performed between
consecutive control steps must be limited" (6.3, difference 2); Table 7.4 caps it at n_inf = 10.

The internal loop is IRAWC's on either backend: ``algorithm.backend = "numba"`` runs the same
compiled kernel (core/kernels/irawc.py) on the ring's slots, which the Reshuffler draws as it
does IRAWC's; tests/test_kernels_irawc.py checks it equal to torch on a wrapped ring.
"""

from __future__ import annotations

from irl.core.algorithms.irawc import IRAWC


class SIRAWC(IRAWC):
    name = "sirawc"

    def max_events(self) -> int | None:
        """D of Table 6.1 step 3: the n2 most recent fives."""
        return self.a.n2
