"""A primal-dual interior-point cold start for stage-wise QPs, on the compiled Riccati.

The free-time problems (20) and (22) have bang-bang inputs: from one SQP iteration to the next
most input bounds switch, the warm start's active set is far from the new one, and ADMM
(OSQP) needs 700-3000 iterations before its active set is good enough for the polish.  An
interior-point method does not need the active set: each iteration is one Newton step of the
perturbed KKT conditions, a QP with the box replaced by a diagonal barrier term, which is an
*unbounded* stage-wise QP -- one compiled Riccati factorisation and two back-substitutions
(:class:`arm_sqp.riccati.RiccatiSolver`, no bound fixed).  Fifteen to thirty such iterations
identify the active set; the exact solution is then the polish's (:mod:`arm_sqp.qp_base`), as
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
import scipy.sparse as sp

from .riccati import RiccatiSolver


class StageIPM:
    """Interior-point solves of the QPs of one stage-wise pattern.

    Parameters
    ----------
    stage : RiccatiSolver
        The compiled Riccati of the pattern (its workspace is used; a later polish sets up
        its own active set again).
    P_upper : csc_matrix
        The pattern of ``P`` (upper triangle); every diagonal entry must be stored.
    A : csc_matrix
        The pattern of ``A_eq``.
    max_iter : int
        Interior-point iterations at most.
    tol : float
        Relative tolerance on the residuals and the duality measure.
    """

    def __init__(
        self,
        stage: RiccatiSolver,
        P_upper: sp.csc_matrix,
        A: sp.csc_matrix,
        max_iter: int = 50,
        tol: float = 1e-9,
    ) -> None:
        self.stage, self.max_iter, self.tol = stage, max_iter, tol
        n = P_upper.shape[0]
        Pc = P_upper.tocoo()
        diag = np.flatnonzero(Pc.row == Pc.col)
        if len(diag) != n or not np.array_equal(np.sort(Pc.row[diag]), np.arange(n)):
            raise ValueError("the pattern of P must store every diagonal entry")
        self._diag = diag[np.argsort(Pc.row[diag])]  # position in P.data of P[j, j]
        self._P = P_upper.copy()
        self._A = A.copy()
        self._n, self._m = n, A.shape[0]
        self._free = np.full(n, -np.inf), np.full(n, np.inf)
        self.last_failure = ""

    def solve(self, P_data, q, A_data, b, lb, ub, x0=None):
        """``(x, y_eq, y_box, iterations, converged)``: the last interior point (near the
        QP's solution when ``converged``), or ``None`` on a numerical failure; the reason is
        in :attr:`last_failure`."""
        n, st = self._n, self.stage
        il, iu = np.flatnonzero(np.isfinite(lb)), np.flatnonzero(np.isfinite(ub))
        lo_b, up_b = lb[il], ub[iu]
        both = np.isfinite(ub[il])
        if np.any(lo_b[both] >= ub[il][both]):
            self.last_failure = "a box with no interior (lb >= ub)"
            return None
        # start strictly inside the box: the warm start moved in by a tenth of the width
        # (at most 1)
        width = np.where(np.isfinite(lb) & np.isfinite(ub), ub - lb, 10.0)
        margin = np.minimum(0.1 * width, 1.0)
        x = np.zeros(n) if x0 is None else np.array(x0, float)
        x[il] = np.maximum(x[il], lo_b + margin[il])
        x[iu] = np.minimum(x[iu], up_b - margin[iu])
        y = np.zeros(self._m)
        zl, zu = np.ones(len(il)), np.ones(len(iu))
        n_box = max(len(il) + len(iu), 1)
        P, A = self._P, self._A
        P.data, A.data = P_data, A_data
        PT, AT = P.T.tocsr(), A.T.tocsr()
        Pd = np.array(P_data, float)
        lb_f, ub_f = self._free
        scale_q = 1.0 + float(np.max(np.abs(q), initial=0.0))
        scale_b = 1.0 + float(np.max(np.abs(b), initial=0.0))
        d_P = P_data[self._diag]
        y_box = np.zeros(n)
        for it in range(1, self.max_iter + 1):
            sl, su = x[il] - lo_b, up_b - x[iu]
            Px = P @ x + PT @ x - d_P * x
            y_box[:] = 0.0
            y_box[iu] = zu
            y_box[il] -= zl
            r_p = b - A @ x
            mu = (float(sl @ zl) + float(su @ zu)) / n_box
            z_scale = 1.0 + float(np.max(np.abs(y_box), initial=0.0))
            if (
                mu <= self.tol * z_scale
                and np.max(np.abs(r_p), initial=0.0) <= self.tol * scale_b
                and np.max(np.abs(Px + q + AT @ y + y_box)) <= self.tol * max(scale_q, z_scale)
            ):
                self.last_failure = ""
                return x, y, y_box, it - 1, True
            Pd[:] = P_data
            Pd[self._diag[il]] += zl / sl
            Pd[self._diag[iu]] += zu / su
            if not st.factor_unbounded(Pd, A_data, lb_f, ub_f):
                self.last_failure = f"interior-point iteration {it}: {st.last_failure}"
                return None
            point = (Px + q, r_p, il, iu, sl, su, zl, zu)
            aff = _direction(st, point, 0.0, 0.0, 0.0)
            if aff is None:
                self.last_failure = f"interior-point iteration {it}: {st.last_failure}"
                return None
            dsl, dsu = aff[0][il], -aff[0][iu]
            a_aff = _step_length(((sl, dsl), (su, dsu), (zl, aff[2]), (zu, aff[3])), 1.0)
            mu_aff = float((sl + a_aff * dsl) @ (zl + a_aff * aff[2]))
            mu_aff += float((su + a_aff * dsu) @ (zu + a_aff * aff[3]))
            sigma = min(1.0, (mu_aff / n_box / mu) ** 3) if mu > 0 else 0.0
            cor = _direction(st, point, sigma * mu, dsl * aff[2], dsu * aff[3])
            if cor is None:
                self.last_failure = f"interior-point iteration {it}: {st.last_failure}"
                return None
            dx, y_new, dzl, dzu = cor
            alpha = _step_length(((sl, dx[il]), (su, -dx[iu]), (zl, dzl), (zu, dzu)), 0.995)
            x = x + alpha * dx
            y = y + alpha * (y_new - y)
            zl = zl + alpha * dzl
            zu = zu + alpha * dzu
            if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
                self.last_failure = f"interior-point iteration {it}: non-finite iterate"
                return None
        self.last_failure = f"no interior-point convergence in {self.max_iter} iterations"
        return x, y, y_box, self.max_iter, False


def _direction(st: RiccatiSolver, point, target: float, cl, cu):
    """``(dx, y_new, dz_l, dz_u)`` of the Newton step for the complementarity target
    ``target`` with corrector terms ``cl``, ``cu`` (module docstring), or ``None``."""
    g0, r_p, il, iu, sl, su, zl, zu = point
    gl, gu = (target - cl) / sl, (target - cu) / su
    g = g0.copy()
    g[il] -= gl
    g[iu] += gu
    out = st.solve_unbounded(g, r_p)
    if out is None:
        return None
    dx, y_new = out
    return dx, y_new, gl - zl / sl * dx[il] - zl, gu + zu / su * dx[iu] - zu


def _step_length(pairs, frac: float) -> float:
    """The largest step in (0, 1] that keeps ``frac`` of every positive ``v`` of the
    ``(v, dv)`` pairs: ``v + alpha dv >= (1 - frac) v``."""
    alpha = 1.0
    for v, dv in pairs:
        neg = dv < 0
        if neg.any():
            alpha = min(alpha, frac * float(np.min(v[neg] / -dv[neg])))
    return alpha
