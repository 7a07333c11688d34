"""The OSQP backend after a failed stage-wise interior point: ``ipm_fallback_solver`` (PIQP)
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

from arm_sqp.qp import make_backend
from arm_sqp.qp.riccati import stage_layout
from test_riccati import close, needs_cc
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
    admm = _solve(ms, P, q, A, b, lb, ub, fail=True, ipm_fallback_solver="")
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
    admm = _solve(ms, P, q, A, b, lb, ub, ipm_fallback_solver="")
    assert admm.status in ("infeasible", "max_iter") and admm.path.startswith("osqp")
    assert admm.iterations > 0 and res.iterations == 0


def test_ipm_fallback_solver_not_installed_means_admm() -> None:
    backend = make_backend("osqp", ipm_fallback_solver="no-such-solver")
    assert backend.ipm_fallback_solver == "no-such-solver"
    backend._ipm = object()  # only its presence matters to the fallback
    assert backend._after_interior_point(0.0) is None
    assert backend.ipm_fallback_solver == ""  # not asked again
