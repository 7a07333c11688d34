"""The OSQP backend after a failed stage-wise interior point: ``fallback_solver`` (PIQP)
first, ADMM only when that fails too (:class:`arm_sqp.qp.settings.OSQPSettings`).

Checked against independent solves: Clarabel's solution of the same feasible QP, and scipy's
``linprog`` saying that the constraints of the infeasible one have no point at all.
"""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp
from scipy.optimize import linprog

from arm_sqp import LagrangianArm
from arm_sqp.qp import make_backend
from arm_sqp.qp.riccati import stage_layout
from test_riccati import close, needs_cc, random_stage_qp
from test_riccati_free_time import free_time_qp

if "piqp" not in qpsolvers.available_solvers:
    pytest.skip("needs piqp", allow_module_level=True)


def _solve(ms, P, q, A, b, lb, ub, fail: bool = False, **settings):
    """The OSQP backend's result (``fail``: as if its interior point had failed)."""
    backend = make_backend("osqp", **settings)
    backend.setup(P, q, A, b, lb, ub, stages=stage_layout(ms)[0])
    assert backend._ipm is not None
    if fail:
        backend._interior_point = lambda x0, t0: None
    return backend.solve()


@needs_cc
def test_failed_interior_point_then_piqp_gives_the_solution() -> None:
    ms, P, q, A, b, lb, ub = free_time_qp("energy-time", 0, t_bound=3)
    res = _solve(ms, P, q, A, b, lb, ub, fail=True)
    assert res.status == "solved" and res.path == "piqp+riccati" and res.info["refined"]
    Pf = (P + sp.triu(P, 1).T).tocsc()
    tol = dict(tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    ref = qpsolvers.solve_problem(
        qpsolvers.Problem(Pf, q, A=A, b=b, lb=lb, ub=ub), solver="clarabel", **tol
    )
    assert ref.found and close(res.x, ref.x, 1e-6)
    # without the fallback solver, ADMM finds the same point
    admm = _solve(ms, P, q, A, b, lb, ub, fail=True, fallback_solver="")
    assert admm.path.startswith("osqp") and admm.info["admm_iterations"] > 0
    assert admm.status == "solved" and close(admm.x, res.x, 1e-6)


@needs_cc
def test_infeasible_qp_is_certified_by_piqp_not_by_admm() -> None:
    ms, P, q, A, b, lb, ub = free_time_qp("energy-time", 1)
    # the first joint velocity of node 1 boxed far from where x_0 = x0 and one step of the
    # dynamics near the identity can take it
    i = ms.ix[1][2]
    lb[i], ub[i] = 1e3, 1e3 + 1.0
    lp = linprog(np.zeros(len(q)), A_eq=A, b_eq=b, bounds=list(zip(lb, ub, strict=True)))
    assert lp.status == 2  # infeasible, independently of the QP solvers
    res = _solve(ms, P, q, A, b, lb, ub)
    assert res.status == "infeasible" and res.path == "piqp" and res.x is None
    assert "interior-point" in res.fallback_reason  # why the stage-wise path did not
    assert "interior point" in res.message
    admm = _solve(ms, P, q, A, b, lb, ub, fallback_solver="")
    assert admm.status in ("infeasible", "max_iter") and admm.path.startswith("osqp")
    assert admm.iterations > 0 and res.iterations == 0


def test_fallback_solver_not_installed_means_admm() -> None:
    backend = make_backend("osqp", fallback_solver="no-such-solver")
    assert backend.fallback_solver == "no-such-solver"
    backend._ipm = object()  # only its presence matters to the fallback
    assert backend._second_opinion(0.0, "a test") is None
    assert backend.fallback_solver == ""  # not asked again


def test_long_admm_on_the_general_path_asks_piqp() -> None:
    """Fixed time, no stage layout given (the general path, no interior point): after
    ``fallback_after`` ADMM iterations PIQP is asked.  The QP: a box ``|w| <= s`` at 0.95 of
    the smallest ``s`` that ``linprog`` finds feasible (mildly infeasible: ADMM's
    certificate takes well over a thousand iterations)."""
    ms, P, q, A, b, *_ = random_stage_qp(LagrangianArm.exact(), "terminal-constraint", 20, 0)
    n = len(q)

    def feasible(s: float) -> bool:
        bounds = [(-s, s)] * n
        return linprog(np.zeros(n), A_eq=A, b_eq=b, bounds=bounds).status == 0

    lo, hi = 1e-2, 1e2
    assert not feasible(lo) and feasible(hi)
    for _ in range(30):
        mid = np.sqrt(lo * hi)
        lo, hi = (lo, mid) if feasible(mid) else (mid, hi)
    box = np.full(n, 0.95 * hi)
    runs = {}
    for after in (700, 10**9):
        backend = make_backend("osqp", fallback_after=after)
        backend.setup(P, q, A, b, -box, box)
        runs[after] = backend.solve()
    asked, admm = runs[700], runs[10**9]
    assert admm.path == "osqp" and admm.status in ("infeasible", "max_iter")
    assert admm.iterations > 1000
    assert asked.status == "infeasible" and asked.path == "piqp"
    assert "after 700 ADMM iterations" in asked.message
