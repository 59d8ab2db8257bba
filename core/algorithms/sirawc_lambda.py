"""SIRAWC(lambda) (6.3, 7.1.3): IRAWC(lambda) over the n2 most recent events only.

"It is similar to the implementation of IRAWC(lambda) yet only n2 most recent events are kept in
the database" (7.1.3): the estimators Phi^{n*}_t, Psi^{n*}_t of 6.3 average U-hat*_i and
e-hat^{2*}_i (6.10), (6.11) over i = t-n+1..t. So the internal loop is IRAWC(lambda)'s
(irawc_lambda.py: d_i = q-hat*_{t_i} - V(x_{t_i}), q-hat* by (6.14) with the lambdas of (6.15)) and
the database and intensity are SIRAWC's (sirawc.py, `max_events`: a ring of n2 slots,
min(n1 #D, n_inf)).

The recursion follows an event to the next control step of its trial only while that step is
held, and never past the newest event: in the ring the slot after the newest event holds the
oldest one, which is not its successor. IRAWCLambda keeps the successor of every slot as a link,
set when the next step arrives and cleared when the slot is overwritten (the ring drops the
oldest first, so a successor never goes before its predecessor), so a recursion neither wraps
from the newest event to the oldest nor crosses a trial's end; the newest event is "x_{i+2}
unknown" of (6.14) and bootstraps from V(x_{i+1}).

The numba backend runs IRAWC(lambda)'s kernel (core/kernels/irawc_lambda.py) on this ring: it
follows the same successor links and reads the ring's slots as they are
(tests/test_kernels_irawc_lambda.py checks it equal to torch on a ring that has wrapped).
"""

from __future__ import annotations

from irl.core.algorithms.irawc_lambda import IRAWCLambda
from irl.core.algorithms.sirawc import SIRAWC


class SIRAWCLambda(IRAWCLambda, SIRAWC):
    """IRAWC(lambda)'s step 4(a) (IRAWCLambda) on SIRAWC's bounded database (``max_events``)."""

    name = "sirawc_lambda"
