"""Elastic (l1-penalised) SQP subproblems, for iterations whose QP is infeasible.

A linearisation can be infeasible far from a solution although the problem is not: the
linearised dynamics, chained over the horizon, cannot reach the terminal constraint within the
velocity and input boxes from this guess (issue 14's example: problem (12) from start
(-0.195, 0.660) to (2.583, -1.525), where IPOPT solves the problem and every QP backend calls
the first subproblem infeasible).  As in SL1QP (Fletcher) and SNOPT's elastic mode, the
constraint rows ``E`` that can be infeasible -- continuity and terminal, not the always
satisfiable ``x_0 = x0`` rows -- get slacks ``p, n >= 0`` priced in the l1 norm::

    min  0.5 d' H d + g' d + nu 1'(p + n)   s.t.  J d + c = E (p - n),   z + d in the box

This QP is always feasible, and its objective is the l1 merit function's model with the same
``nu`` as :mod:`arm_sqp.sqp`'s line search, so its step is a descent direction of that merit
function.  ``nu`` is chosen by the steering rule of Byrd, Nocedal and Waltz (2008): the
*restoration* QP ``min ||c + J d||_1 + (eps / 2) ||d||^2`` (a tiny proximal term keeps the
KKT system nonsingular and does not move the stationary points of the violation) gives the
best linearised reduction of the violation, and ``nu`` grows by 10 (at most three times) until
the elastic step reaches a tenth of it; failing that, the restoration step itself is taken.
When the restoration QP cannot reduce the violation at all, the iterate is stationary for the
constraint violation: the problem is (locally) infeasible, and only then does the SQP report
``infeasible``.

The slack variables make a second QP pattern ``[A, -E, E]``; its backend
(:func:`elastic_backend`) is created at the first infeasible iteration of a solve and dropped
with the solve.  With the default OSQP backend of the SQP, these QPs go to PIQP's interior
point instead: the ``2 me`` slack columns carry no curvature and a price ``nu`` of 1 to 1e3, a
nearly linear program on which ADMM converges slowly.  On a min-time (20) solve from a poor
guess (``benchmarks/bench_elastic.py``) OSQP spent its 10000 iterations (0.4-0.7 s) on 25 of
29 such QPs, and the steering rule then fell back on an unconverged restoration step; PIQP
solves each in about 16 iterations, 5-10 ms with the active-set polish (band LU) on top, to
the same objective as Clarabel within 1e-8.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from ..qp.backends import QPBackend, QPResult, make_backend
from ..qp.registry import DEFAULT_BACKEND
from ..qp.settings import BackendSettings

#: relative proximal weight of the restoration QP (scaled variables)
RESTORATION_PROX = 1e-4
#: penalty increases tried by the steering rule (factor 10 each)
STEERING_STEPS = 3
#: fraction of the restoration QP's reduction of the violation an elastic step must reach
STEERING_FRACTION = 0.1
#: backend of the elastic and restoration QPs when the SQP's own is the default (OSQP)
ELASTIC_SOLVER = "piqp"


def elastic_backend(qp_solver: str, qp_settings: dict) -> QPBackend:
    """A fresh backend for the elastic and restoration QPs of an SQP whose backend is
    ``qp_solver`` with ``qp_settings`` (:class:`~arm_sqp.sqp.SQPOptions`).

    The default OSQP is replaced by :data:`ELASTIC_SOLVER` (see the module docstring for
    why), with the polish settings (:class:`~arm_sqp.qp.settings.BackendSettings` fields) of
    ``qp_settings`` and without OSQP's own; OSQP stays when PIQP is not installed.  Any
    other backend is the user's choice and is used as it is.
    """
    if qp_solver != DEFAULT_BACKEND:
        return make_backend(qp_solver, **qp_settings)
    names = {f.name for f in fields(BackendSettings)}
    shared = {k: v for k, v in qp_settings.items() if k in names}
    base = qp_settings.get("settings")
    if isinstance(base, BackendSettings):
        shared = {n: getattr(base, n) for n in names} | shared
    try:
        return make_backend(ELASTIC_SOLVER, **shared)
    except SolverError:  # not installed: ADMM is slow on these QPs, but it solves them
        return make_backend(qp_solver, **qp_settings)


@dataclass
class ElasticStep:
    """What an elastic subproblem gave.

    Attributes
    ----------
    x : array (n,)
        Scaled primal point ``(z + d) / D`` of the QP variables (slacks dropped).
    y_eq, y_box : arrays or None
        Multipliers of the equality rows and of the box on the QP variables (scaled);
        ``None`` for the restoration step, whose multipliers belong to another objective.
    penalty : float
        The l1 penalty ``nu`` that the step was computed with.
    violation : float
        ``||c + J d||_1`` of the step (the linearised violation that remains).
    best_violation : float
        ``||c + J d||_1`` of the restoration QP (the least the linearisation allows).
    best_solved : bool
        Whether the restoration QP was solved (status ``solved``): only then does
        ``best_violation`` say what the linearisation allows.
    qp : QPResult
        The elastic QP's own result.
    """

    x: np.ndarray
    y_eq: np.ndarray
    y_box: np.ndarray
    penalty: float
    violation: float
    best_violation: float
    best_solved: bool
    qp: QPResult


class ElasticSubproblem:
    """Elastic and restoration versions of one SQP subproblem pattern.

    Parameters
    ----------
    P, A : csc_matrix
        The SQP subproblem's patterns (upper triangle of P; equality rows A), in the scaled
        variables.
    rows : array of int
        Equality rows that get slacks.
    backend : QPBackend
        A fresh backend for the elastic pattern (set up here).
    """

    def __init__(self, P: sp.csc_matrix, A: sp.csc_matrix, rows: np.ndarray, backend) -> None:
        n, m = P.shape[0], A.shape[0]
        self.n, self.m, self.rows = n, m, np.asarray(rows)
        me = len(self.rows)
        self.me = me
        E = sp.csc_matrix((np.ones(me), (self.rows, np.arange(me))), shape=(m, me))
        # columns of A first, then -E and E: .data is [A.data, -1..., +1...] in this order
        self.A = sp.hstack([A, -E, E], format="csc")
        self.P = sp.block_diag([P, sp.csc_matrix((2 * me, 2 * me))], format="csc")
        self._diag = np.flatnonzero(P.indices == np.repeat(np.arange(n), np.diff(P.indptr)))
        self._J = A.copy()  # the rows' Jacobian, its values set per call
        self.backend: QPBackend = backend
        self._ready = False
        self._lb_s = np.zeros(2 * me)
        self._ub_s = np.full(2 * me, np.inf)

    def _solve(self, Px, q, Ax, b_eq, lb, ub, price: float, x0, y_eq0) -> QPResult:
        me = self.me
        Pe = np.asarray(Px, float)
        Ae = np.concatenate([Ax, -np.ones(me), np.ones(me)])
        qe = np.concatenate([q, np.full(2 * me, price)])
        lbe, ube = np.concatenate([lb, self._lb_s]), np.concatenate([ub, self._ub_s])
        if not self._ready:
            P = self.P.copy()
            P.data = Pe
            A = self.A.copy()
            A.data = Ae
            self.backend.setup(P, qe, A, b_eq, lbe, ube)
            self._ready = True
        else:
            self.backend.update(Px=Pe, q=qe, Ax=Ae, b_eq=b_eq, lb=lbe, ub=ube)
        xe = None
        if x0 is not None:
            r = self._residual_rows(Ax, x0, b_eq)
            xe = np.concatenate([x0, np.maximum(r, 0.0), np.maximum(-r, 0.0)])
        return self.backend.solve(xe, y_eq0, None if y_eq0 is None else np.zeros(self.n + 2 * me))

    def _residual_rows(self, Ax, x, b_eq) -> np.ndarray:
        """``(A x - b)`` on the elastic rows (what the slacks must absorb at ``x``)."""
        self._J.data[:] = Ax
        return (self._J @ x - b_eq)[self.rows]

    def violation(self, Ax, x, b_eq) -> float:
        """``||A x - b||_1`` over all rows (the linearised violation at the QP point ``x``)."""
        self._J.data[:] = Ax
        return float(np.sum(np.abs(self._J @ x - b_eq)))

    def restoration(self, Ax, b_eq, lb, ub, x_now) -> QPResult:
        """``min ||A x - b||_1 + (eps/2) ||x - x_now||^2`` over the box (scaled variables)."""
        Px = np.zeros(self.P.nnz)
        Px[self._diag] = RESTORATION_PROX
        return self._solve(Px, -RESTORATION_PROX * x_now, Ax, b_eq, lb, ub, 1.0, x_now, None)

    def step(self, Px, q, Ax, b_eq, lb, ub, x_now, penalty: float) -> ElasticStep | None:
        """The elastic step for the subproblem ``(Px, q, Ax, b_eq, lb, ub)``, ``None`` when the
        backend fails on the restoration QP.  ``penalty`` is the smallest ``nu`` tried; when
        ``STEERING_STEPS`` increases do not reach a tenth of the restoration QP's reduction of
        the violation, the restoration step itself is returned (multipliers ``None``)."""
        best = self.restoration(Ax, b_eq, lb, ub, x_now)
        if best.x is None or not np.all(np.isfinite(best.x)):
            return None
        n = self.n
        v_now = self.violation(Ax, x_now, b_eq)
        v_best = self.violation(Ax, best.x[:n], b_eq)
        solved = best.status == "solved"
        nu = penalty
        for _ in range(STEERING_STEPS):
            qp = self._solve(Px, q, Ax, b_eq, lb, ub, nu, x_now, None)
            if qp.status == "solved":
                v = self.violation(Ax, qp.x[:n], b_eq)
                if v_now - v >= STEERING_FRACTION * (v_now - v_best):
                    return ElasticStep(qp.x[:n], qp.y_eq, qp.y_box[:n], nu, v, v_best, solved, qp)
            nu *= 10.0
        return ElasticStep(best.x[:n], None, None, penalty, v_best, v_best, solved, best)
