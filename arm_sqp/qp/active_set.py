"""Active-set refinement ("polish") of an approximate QP solution, on a fixed KKT pattern.

ADMM (OSQP) finds the active bounds of the SQP subproblems long before it reaches a tight
tolerance: on the report's problems it identifies them, or all but one or two, within a few
hundred iterations but needs thousands more (or never gets there, with ``P = 1e8``) to reach
1e-8; interior-point backends stop with duals that are only approximately complementary.  Given
the bounds believed active, one sparse LU solve of the equality-constrained KKT system gives the
exact solution for that active set.  The set is then corrected one bound at a time (release
the bound whose multiplier has the wrong sign most clearly, else add the most violated bound):
a primal-dual active-set method made conservative, because switching every wrong index at once
(Hintermueller-Ito-Kunisch) diverges on these problems.  When nothing is left to correct, the
point satisfies the QP's KKT conditions to rounding error -- OSQP's "polish" carried to its fixed
point instead of tried once.

A fixed variable's row and column of ``K = [[P, A'], [A, 0]]`` become the identity, so the
pattern (built once, with the whole diagonal stored) and the symmetry never change.  A
multiple-shooting KKT matrix is banded once its rows are ordered stage by stage; the ordering
is found once (reverse Cuthill-McKee) and every factorisation is a LAPACK band LU (``gbtrf``,
half-bandwidth about ``2 nx + nu``), four times faster than a general sparse LU here.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import lapack
from scipy.sparse.csgraph import reverse_cuthill_mckee


class ActiveSetRefiner:
    """Polish QP solutions for one QP pattern.

    Parameters
    ----------
    P_upper : csc_matrix (n, n)
        Pattern of the upper triangle of P (values ignored).
    A : csc_matrix (m, n)
        Pattern of the equality constraints.
    max_steps : int
        Active-set corrections tried before giving up.
    tol : float
        Tolerance on bound violation (relative to the bound's width) and multiplier sign.
    """

    def __init__(
        self, P_upper: sp.csc_matrix, A: sp.csc_matrix, max_steps: int = 8, tol: float = 1e-9
    ) -> None:
        self.max_steps, self.tol = max_steps, tol
        n, m = P_upper.shape[0], A.shape[0]
        self.n, self.m = n, m
        Pc, Ac = P_upper.tocoo(), A.tocoo()
        off = Pc.row != Pc.col
        # sources of K's entries: P upper, P mirrored (off-diagonal), A (lower), A' (upper),
        # and a zero on every diagonal entry of the top block
        self._nP, self._nA = Pc.nnz, Ac.nnz
        self._off = off
        rows = np.concatenate([Pc.row, Pc.col[off], n + Ac.row, Ac.col, np.arange(n)])
        cols = np.concatenate([Pc.col, Pc.row[off], Ac.col, n + Ac.row, np.arange(n)])
        ids = np.arange(1, len(rows) + 1, dtype=float)
        K = sp.csc_matrix((ids, (rows, cols)), shape=(n + m, n + m))
        K.sort_indices()
        # entries may coincide (a stored diagonal of P and the added zero): sum them by id lists
        coo = sp.coo_matrix((ids, (rows, cols)), shape=K.shape)
        order = np.lexsort((coo.row, coo.col))
        r_sorted, c_sorted = coo.row[order], coo.col[order]
        first = np.ones(len(order), dtype=bool)
        first[1:] = (r_sorted[1:] != r_sorted[:-1]) | (c_sorted[1:] != c_sorted[:-1])
        self._slot = np.cumsum(first) - 1  # slot in K.data of each sorted source entry
        self._order = order
        self._K = K
        self._K.data = np.zeros(K.nnz)
        self._k_rows = K.indices
        self._k_cols = np.repeat(np.arange(n + m), np.diff(K.indptr))
        self._diag = self._k_rows == self._k_cols
        self._prepared = None
        # band ordering, found once for the pattern
        perm = reverse_cuthill_mckee(K.tocsr(), symmetric_mode=True)
        where = np.empty_like(perm)
        where[perm] = np.arange(len(perm))
        pr, pc = where[self._k_rows], where[self._k_cols]
        self._kl, self._ku = int(np.max(pr - pc)), int(np.max(pc - pr))
        self._perm = perm
        self._band = (self._kl + self._ku) < (n + m) // 4
        self._ab_rows = self._kl + self._ku + pr - pc
        self._ab_cols = pc

    # -- pieces ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Drop the prepared factorisation (the pattern work is kept)."""
        self._prepared = None

    def load(self, P_data, A_data) -> None:
        """Assemble the KKT matrix values for P (upper triangle data) and A."""
        src = np.concatenate([P_data, P_data[self._off], A_data, A_data, np.zeros(self.n)])
        data = np.zeros(self._K.nnz)
        np.add.at(data, self._slot, src[self._order])
        self._K.data = data
        self._prepared = None

    def _guess(self, x, y_box, lb, ub):
        tol = self.tol
        upper = (x + y_box > ub - tol) & np.isfinite(ub)
        lower = (x + y_box < lb + tol) & np.isfinite(lb) & ~upper
        return upper, lower

    def _factor(self, upper, lower):
        """Factorised KKT matrix with the active variables fixed, or None if singular."""
        keep = np.concatenate([~(upper | lower), np.ones(self.m, dtype=bool)])
        vals = np.where(keep[self._k_rows] & keep[self._k_cols], self._K.data, 0.0)
        vals[self._diag & ~keep[self._k_rows]] = 1.0
        Kd = self._K.copy()
        Kd.data = vals
        if self._band:
            kl, ku = self._kl, self._ku
            ab = np.zeros((2 * kl + ku + 1, Kd.shape[0]))
            ab[self._ab_rows, self._ab_cols] = vals
            lu, piv, info = lapack.dgbtrf(ab, kl, ku)
            if info != 0:
                return None
            return ("band", lu, piv, Kd), keep
        try:
            return ("splu", spla.splu(Kd), None, Kd), keep
        except RuntimeError:
            return None

    def _solve(self, fac, rhs: np.ndarray) -> np.ndarray:
        kind, lu, piv, Kd = fac
        if kind == "splu":
            return lu.solve(rhs)
        perm, kl, ku = self._perm, self._kl, self._ku
        x = np.empty_like(rhs)
        x[perm] = lapack.dgbtrs(lu, kl, ku, rhs[perm], piv)[0]
        # one step of iterative refinement: P = 1e8 makes the system badly scaled
        r = rhs - Kd @ x
        dx = np.empty_like(rhs)
        dx[perm] = lapack.dgbtrs(lu, kl, ku, r[perm], piv)[0]
        return x + dx

    def _step(self, factor, upper, lower, q, b, lb, ub):
        """Solve for one active set: ``(x, y_eq, y_box, n_wrong)`` with ``n_wrong`` the number
        of wrong-signed multipliers and violated bounds (0: a KKT point); the sets are corrected
        in place by one bound when ``n_wrong > 0``.  None when the solution is not finite."""
        n, m, tol = self.n, self.m, self.tol
        fac, keep = factor
        active = ~keep[:n]
        fixed = np.concatenate([np.where(upper, ub, np.where(lower, lb, 0.0)), np.zeros(m)])
        # fixed variables: their columns go to the right-hand side, identity rows/cols
        rhs = np.where(keep, np.concatenate([-q, b]) - self._K @ fixed, fixed)
        sol = self._solve(fac, rhs)
        if not np.all(np.isfinite(sol)):
            return None
        x_new, y_eq = sol[:n], sol[n:]
        grad = (self._K @ sol)[:n] + q  # P x + q + A' y
        y_new = np.where(active, -grad, 0.0)
        scale = 1.0 + np.max(np.abs(y_new), initial=0.0)
        wrong_sign = np.where(upper, -y_new, 0.0) + np.where(lower, y_new, 0.0)
        width = np.where(np.isfinite(ub - lb), np.maximum(ub - lb, 1e-12), 1.0)
        violation = np.where(active, 0.0, np.maximum(x_new - ub, lb - x_new) / width)
        wrong = wrong_sign > tol * scale
        violated = violation > tol
        n_bad = int(np.count_nonzero(wrong) + np.count_nonzero(violated))
        if wrong.any():
            j = int(np.argmax(wrong_sign))
            upper[j] = lower[j] = False
        elif violated.any():
            j = int(np.argmax(violation))
            upper[j] = x_new[j] > ub[j]
            lower[j] = not upper[j]
        return x_new, y_eq, y_new, n_bad

    def _iterate(self, upper, lower, q, b, lb, ub, factor=None, steps=None):
        steps = steps or self.max_steps
        for step in range(1, steps + 1):
            factor = factor or self._factor(upper, lower)
            if factor is None:
                return None
            out = self._step(factor, upper, lower, q, b, lb, ub)
            if out is None:
                return None
            if out[3] == 0:
                return out[0], out[1], out[2], step
            if out[3] > 2 * (steps - step) + 1:
                # far more wrong bounds than corrections left (one per step; a correction
                # often settles a neighbour too, hence the factor 2): give up early
                return None
            factor = None
        return None

    # -- public -----------------------------------------------------------------------------
    def prepare(self, P_data, A_data, x, y_box, lb, ub) -> bool:
        """Factorise ahead of time for the active set predicted by ``(x, y_box)``.

        Used by the RTI preparation phase: the feedback phase then needs one back-substitution
        when the prediction holds.  Returns False when the predicted system is singular.
        """
        self.load(P_data, A_data)
        upper, lower = self._guess(x, y_box, lb, ub)
        factor = self._factor(upper, lower)
        self._prepared = None if factor is None else (factor, upper, lower)
        return factor is not None

    def solve_prepared(self, q, b, lb, ub):
        """Solve with the prepared factorisation (corrected if needed), or None."""
        if self._prepared is None:
            return None
        factor, upper, lower = self._prepared
        return self._iterate(upper.copy(), lower.copy(), q, b, lb, ub, factor=factor)

    def refine(self, P_data, q, A_data, b, lb, ub, x, y_box, max_steps: int | None = None):
        """Polish ``(x, y_box)`` to an exact KKT point of the QP, or return ``None``.

        ``P_data``/``A_data`` are the ``.data`` of P's upper triangle and A in the patterns
        given at construction.  Returns ``(x, y_eq, y_box, steps)`` with
        ``P x + q + A' y_eq + y_box = 0``, or ``None`` when the corrections do not settle
        within ``max_steps`` or a KKT system is singular.
        """
        self.load(P_data, A_data)
        upper, lower = self._guess(x, y_box, lb, ub)
        return self._iterate(upper, lower, q, b, lb, ub, steps=max_steps)
