"""The elastic and restoration QPs of :mod:`arm_sqp.sqp.elastic` against an independent solve.

Issue 14's (12) task from the straight-line guess has an infeasible first QP; the elastic
subproblem of that iteration (its data captured as the SQP passes it) is rebuilt here from the
definition -- ``min 0.5 x'P x + q'x + nu ||A x - b||_1`` over the box with the ``x_0 = x0``
rows exact, slacks ``p, n >= 0`` written out by this test -- and solved by Clarabel through
qpsolvers.  The step the SQP takes (PIQP and the band-LU polish by default) must reach the
same optimal value, be feasible for the rows without slacks and the box, and report the
violation it leaves; the restoration QP's least violation must be Clarabel's too.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from arm_sqp import Arm
from arm_sqp.errors import SolverError
from arm_sqp.ocp import make_ocp
from arm_sqp.qp.backends import OSQPBackend, QpsolversBackend
from arm_sqp.sqp import SQPOptions, SQPSolver
from arm_sqp.sqp import elastic as elastic_mod
from arm_sqp.sqp.elastic import RESTORATION_PROX, ElasticSubproblem, elastic_backend

qpsolvers = pytest.importorskip("qpsolvers")
if "clarabel" not in qpsolvers.available_solvers or "piqp" not in qpsolvers.available_solvers:
    pytest.skip("needs clarabel and piqp", allow_module_level=True)

ISSUE_START = (-0.195, 0.660, 0.0, 0.0)
ISSUE_GOAL = (2.583, -1.525, 0.0, 0.0)


@pytest.fixture(scope="module")
def captured():
    """``(subproblem, args, step)`` of the first elastic step of issue 14's (12) task."""
    calls = []
    orig = ElasticSubproblem.step

    def spy(self, *args):
        out = orig(self, *args)
        calls.append((self, [np.array(a, float) if np.ndim(a) else a for a in args], out))
        return out

    ElasticSubproblem.step = spy
    try:
        ocp = make_ocp("terminal-constraint", Arm.from_urdf(), x0=ISSUE_START, x_goal=ISSUE_GOAL)
        SQPSolver(ocp, SQPOptions(initial_guess="line", max_iter=1)).solve()
    finally:
        ElasticSubproblem.step = orig
    assert calls, "the first QP of this task is no longer infeasible"
    return calls[0]


def _clarabel_elastic(sub: ElasticSubproblem, P_upper, q, A, b, lb, ub, price):
    """Optimal ``(x, value)`` of the elastic QP, built here from its definition."""
    n, rows = A.shape[1], sub.rows
    me = len(rows)
    E = sp.csc_matrix((np.ones(me), (rows, np.arange(me))), shape=(A.shape[0], me))
    Pn = P_upper + sp.triu(P_upper, 1).T
    Pe = sp.block_diag([Pn, sp.csc_matrix((2 * me, 2 * me))], format="csc")
    Ae = sp.hstack([A, -E, E], format="csc")
    qe = np.concatenate([q, np.full(2 * me, price)])
    lbe = np.concatenate([lb, np.zeros(2 * me)])
    ube = np.concatenate([ub, np.full(2 * me, np.inf)])
    tol = dict(tol_gap_abs=1e-11, tol_gap_rel=1e-11, tol_feas=1e-11)
    problem = qpsolvers.Problem(Pe, qe, None, None, Ae, b, lbe, ube)
    sol = qpsolvers.solve_problem(problem, solver="clarabel", **tol)
    assert sol.found
    return sol.x[:n], float(0.5 * sol.x @ Pe @ sol.x + qe @ sol.x)


def _value(P_upper, q, A, b, rows, price, x) -> float:
    """The elastic objective at ``x`` with the optimal slacks ``|A x - b|`` on ``rows``."""
    Pn = P_upper + sp.triu(P_upper, 1).T
    r = (A @ x - b)[rows]
    return float(0.5 * x @ Pn @ x + q @ x + price * np.sum(np.abs(r)))


def _data(sub: ElasticSubproblem, args):
    Px, q, Ax, b, lb, ub, x_now, _ = args
    P = sub.P[: sub.n, : sub.n].tocsc()
    P.data = Px
    A = sub._J.copy()
    A.data = Ax
    return P, q, A, b, lb, ub, x_now


def test_elastic_step_matches_an_independent_solve(captured) -> None:
    sub, args, step = captured
    P, q, A, b, lb, ub, x_now = _data(sub, args)
    assert step.best_solved and step.qp.status == "solved"
    # the default backend of these QPs (the SQP's is OSQP)
    assert step.qp.path.startswith("piqp")
    x = step.x
    rows = sub.rows
    fixed = np.setdiff1d(np.arange(A.shape[0]), rows)
    assert np.max(np.abs((A @ x - b)[fixed])) <= 1e-8  # x_0 = x0 has no slack
    assert np.all(x >= lb - 1e-9) and np.all(x <= ub + 1e-9)
    assert step.violation == pytest.approx(np.sum(np.abs(A @ x - b)), rel=1e-12)
    if step.y_eq is None:  # the steering rule took the restoration step
        Pr = P.copy()
        Pr.data[:] = 0.0
        Pr.setdiag(RESTORATION_PROX)
        q_r, price = -RESTORATION_PROX * x_now, 1.0
    else:
        Pr, q_r, price = P, q, step.penalty
    x_ref, v_ref = _clarabel_elastic(sub, sp.triu(Pr).tocsc(), q_r, A, b, lb, ub, price)
    v = _value(sp.triu(Pr).tocsc(), q_r, A, b, rows, price, x)
    assert v == pytest.approx(v_ref, rel=1e-8, abs=1e-9 * price)
    # the restoration QP's least violation is the independent one's too
    Pr = P.copy()
    Pr.data[:] = 0.0
    Pr.setdiag(RESTORATION_PROX)
    x_best, _ = _clarabel_elastic(
        sub, sp.triu(Pr).tocsc(), -RESTORATION_PROX * x_now, A, b, lb, ub, 1.0
    )
    v_best = float(np.sum(np.abs(A @ x_best - b)))
    assert step.best_violation == pytest.approx(v_best, rel=1e-6)
    assert step.best_violation < np.sum(np.abs(A @ x_now - b))


def test_elastic_step_is_repeatable(captured) -> None:
    sub, args, step = captured
    again = sub.step(*args)
    assert np.array_equal(again.x, step.x) and again.penalty == step.penalty
    assert again.violation == step.violation and again.best_violation == step.best_violation


def test_same_step_with_osqp_on_the_elastic_qps(captured) -> None:
    """OSQP (the SQP's own backend, ADMM and polish) reaches the same elastic optimum."""
    sub, args, step = captured
    slow = ElasticSubproblem(sub.P[: sub.n, : sub.n].tocsc(), sub._J, sub.rows, OSQPBackend())
    other = slow.step(*args)
    P, q, A, b, *_ = _data(sub, args)
    if other.qp.status == "solved" and other.penalty == step.penalty and step.y_eq is not None:
        v1 = _value(sp.triu(P).tocsc(), q, A, b, sub.rows, step.penalty, step.x)
        v2 = _value(sp.triu(P).tocsc(), q, A, b, sub.rows, step.penalty, other.x)
        assert v1 <= v2 + 1e-8 * abs(v2)
    assert other.best_violation == pytest.approx(step.best_violation, rel=1e-4)


def test_elastic_backend_choice(monkeypatch) -> None:
    b = elastic_backend("osqp", {"warm_polish_steps": 3, "rho": 0.2})
    assert isinstance(b, QpsolversBackend) and b.name == "piqp"
    assert b.warm_polish_steps == 3  # the polish settings carry over, OSQP's own do not
    assert "rho" not in b.settings
    assert elastic_backend("clarabel", {}).name == "clarabel"  # a user's choice stays
    # without PIQP the SQP's own backend solves them
    monkeypatch.setattr(elastic_mod, "ELASTIC_SOLVER", "no-such-solver")
    with pytest.raises(SolverError, match="no-such-solver"):
        elastic_mod.make_backend("no-such-solver")
    assert isinstance(elastic_backend("osqp", {"rho": 0.2}), OSQPBackend)
