"""A primal-dual interior-point cold start for stage-wise QPs, on the compiled Riccati.

The free-time problems (20) and (22) have bang-bang inputs: from one SQP iteration to the next
most input bounds switch, the warm start's active set is far from the new one, and ADMM
(OSQP) needs 700-3000 iterations before its active set is good enough for the polish.  An
interior-point method does not need the active set: each iteration is one Newton step of the
perturbed KKT conditions, a QP with the box replaced by a diagonal barrier term, which is an
*unbounded* stage-wise QP -- one compiled Riccati factorisation and two back-substitutions
(:class:`arm_sqp.qp.riccati.RiccatiSolver`, no bound fixed).  Fifteen to thirty such iterations
identify the active set; the exact solution is then the polish's (:mod:`arm_sqp.qp.base`), as
for every other backend, so the iterate of the SQP is the same exact QP solution whichever
solver found the active set.

The method (Mehrotra's predictor-corrector, one step length for primal and dual), for::

    min 0.5 x'P x + q'x   s.t.  A x = b,  lb <= x <= ub   (infinite bounds allowed)

with slacks ``s_l = x - lb``, ``s_u = ub - x`` (kept positive; ``x`` starts strictly inside
the box) and bound multipliers ``z_l, z_u > 0`` (``y_box = z_u - z_l``, the package's
convention ``P x + q + A' y + y_box = 0``).  A Newton step for the target ``sigma mu`` and
the corrector terms ``c_l = dx_aff dz_l_aff``, ``c_u = -dx_aff dz_u_aff`` solves::

    min 0.5 dx'(P + S) dx + (P x + q - (sigma mu - c_l) / s_l + (sigma mu - c_u) / s_u)' dx
    s.t. A dx = b - A x,          S = diag(z_l / s_l + z_u / s_u),

whose multiplier is the new ``y`` directly; then ``z_l + dz_l = (sigma mu - c_l) / s_l -
(z_l / s_l) dx`` and ``z_u + dz_u = (sigma mu - c_u) / s_u + (z_u / s_u) dx``.  The step
length keeps 99.5 % of the distance to the boundary; ``sigma = (mu_aff / mu)^3``.  It stops
when the residuals are below ``tol`` (relative) and the duality measure below ``tol`` times
the scale of the multipliers, or returns ``None`` after ``max_iter`` iterations or on a
numerical failure (then the caller's general solver runs, as before).
"""

from __future__ import annotations

import numpy as np

from .riccati import RiccatiSolver


class StageIPM:
    """Interior-point solves of the QPs of one stage-wise pattern (``rc_ipm`` of
    ``csrc/riccati.c``, on the workspace of the pattern's Riccati solver).

    Parameters
    ----------
    stage : RiccatiSolver
        The compiled Riccati of the pattern (its workspace is used; a later polish sets up
        its own active set again).
    max_iter : int
        Interior-point iterations at most.
    tol : float
        Relative tolerance on the residuals and the duality measure.
    """

    def __init__(self, stage: RiccatiSolver, max_iter: int = 50, tol: float = 1e-9) -> None:
        self.stage, self.max_iter, self.tol = stage, max_iter, tol
        lay = stage.layout
        self._n, self._m = (
            lay.N * (lay.nx + lay.nu) + lay.nx,
            lay.n0 + lay.N * lay.nx + lay.n_terminal,
        )
        self._work = np.zeros(stage.ipm_work_size())
        self.last_failure = ""

    def solve(self, P_data, q, A_data, b, lb, ub, x0=None):
        """``(x, y_eq, y_box, iterations, converged)``: the last interior point (near the
        QP's solution when ``converged``), or ``None`` on a numerical failure; the reason is
        in :attr:`last_failure`."""
        x = np.zeros(self._n) if x0 is None else np.array(x0, dtype=float)
        y, y_box = np.zeros(self._m), np.zeros(self._n)
        data = (P_data, q, A_data, b, lb, ub)
        rc, why = self.stage.interior_point(*data, x, y, y_box, self._work, self.max_iter, self.tol)
        if rc == -1000000:
            self.last_failure = f"interior point: {why}"
            return None
        if rc == -1 - self.max_iter:
            self.last_failure = f"no interior-point convergence in {self.max_iter} iterations"
            return x, y, y_box, self.max_iter, False
        if rc < 0:
            self.last_failure = f"interior point stopped after {-1 - rc} iterations: {why}"
            return x, y, y_box, -1 - rc, False
        self.last_failure = ""
        return x, y, y_box, rc, True
