"""Per-solve state, infeasible subproblems and what the statuses mean (issues 9 and 14).

* A second ``solve()`` on the same :class:`SQPSolver` equals a fresh solver's, to the last bit
  (before: the merit penalty and a Gauss-Newton QP Hessian left over from an exact-Hessian
  switch carried over, and the second call on ``N = 120`` stopped at ``max_iter``).
* A QP that is infeasible at some iteration is replaced by its elastic version and the solve
  goes on (issue 14's example reaches IPOPT's objective); the log keeps the QP's status.
* ``infeasible`` is returned only at a point that is stationary for the constraint violation,
  with that violation in the residuals; feasible problems that used to be called infeasible
  (``--vmax 1e-9`` on (16)) converge to IPOPT's objective.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog

pytest.importorskip("casadi")

from arm_sqp import Arm  # noqa: E402
from arm_sqp.ocp import REPORT_X0, make_ocp  # noqa: E402
from arm_sqp.sqp import SQP_STATUSES, SQPOptions, SQPSolver  # noqa: E402
from casadi_peer import EXACT_PARAMS, CasadiOCP  # noqa: E402

REL_TOL = 1e-6
# issue 14: every QP backend calls the first subproblem of this (12) task infeasible from the
# straight-line guess, while IPOPT solves the problem (objective 9.60e6)
ISSUE_START = (-0.195, 0.660, 0.0, 0.0)
ISSUE_GOAL = (2.583, -1.525, 0.0, 0.0)


@pytest.fixture(scope="module")
def arm() -> Arm:
    return Arm.from_urdf()


def ipopt(kind: str, x0, goal, **kw):
    peer = CasadiOCP(
        kind,
        params=EXACT_PARAMS,
        ipopt_options={"bound_relax_factor": 0.0},
        u_ref="gravity",
        **kw,
    )
    res = peer.solve(x0, x_goal=goal)
    assert res.success, res.status
    return res


def assert_same(a, b) -> None:
    assert (a.status, a.iterations) == (b.status, b.iterations)
    assert a.objective == b.objective
    np.testing.assert_array_equal(a.z, b.z)
    np.testing.assert_array_equal(a.y_eq, b.y_eq)


# == issue 9: the answer depends only on the inputs ===============================================
def test_repeated_solves_equal_a_fresh_solver(arm) -> None:
    """Before: 22 iterations on the first call, 73 on the second (the issue's own case,
    N = 120, gave 79 / max_iter / 1,238,610 on three calls, at 10 s a solve here)."""
    ocp = make_ocp("terminal-penalty", arm, N=80, h=0.05)
    opts = SQPOptions(initial_guess="line")
    fresh = SQPSolver(ocp, opts).solve()
    assert fresh.converged, fresh.message
    solver = SQPSolver(ocp, opts)
    assert fresh.iterations > SQPOptions().auto_switch  # the Hessian switch happens
    for _ in range(2):
        assert_same(solver.solve(), fresh)


@pytest.mark.parametrize("kind", ["terminal-constraint", "energy-time"])
def test_a_solve_after_another_start_equals_a_fresh_one(arm, kind) -> None:
    """A solve from another guess (and with another QP history) leaves nothing behind."""
    N = 40 if kind == "energy-time" else 60
    ocp = make_ocp(kind, arm, N=N)
    fresh = SQPSolver(ocp).solve()
    solver = SQPSolver(ocp)
    other = solver.ms.initial_guess()  # the straight line instead of the rollout
    solver.solve(other)
    assert_same(solver.solve(), fresh)


# == issue 14: infeasible subproblems are part of the algorithm ===================================
def test_infeasible_first_qp_is_solved_elastically(arm) -> None:
    ocp = make_ocp("terminal-constraint", arm, x0=ISSUE_START, x_goal=ISSUE_GOAL)
    res = SQPSolver(ocp, SQPOptions(initial_guess="line")).solve()
    assert res.log[0].qp_status == "infeasible"  # the QP of iteration 0 stays in the log
    assert res.log[0].elastic and res.log[0].elastic_penalty > 0
    assert res.log[0].elastic_violation > 0
    assert "elastic" in res.log[0].line()
    assert res.converged, res.message
    ref = ipopt("terminal-constraint", ISSUE_START, ISSUE_GOAL)
    assert (res.objective - ref.objective) / ref.objective <= REL_TOL


def test_elastic_off_says_the_qp_not_the_problem_is_infeasible(arm) -> None:
    ocp = make_ocp("terminal-constraint", arm, x0=ISSUE_START, x_goal=ISSUE_GOAL)
    res = SQPSolver(ocp, SQPOptions(initial_guess="line", elastic=False)).solve()
    assert res.status == "qp_infeasible" and res.status in SQP_STATUSES
    assert "iteration 0" in res.message and "elastic" in res.message
    assert res.log[0].qp_status == "infeasible"


def test_tiny_velocity_bound_is_feasible_and_solved(arm) -> None:
    """``--vmax 1e-9`` on (16): the arm can stay at rest; "infeasible" before this change."""
    v = 1e-9
    ocp = make_ocp(
        "terminal-penalty", arm, x_lower=[-np.inf, -np.inf, -v, -v], x_upper=[np.inf, np.inf, v, v]
    )
    res = SQPSolver(ocp).solve()
    assert res.converged, res.message
    ref = ipopt("terminal-penalty", REPORT_X0, ocp.x_goal, v_max=v)
    assert abs(res.objective - ref.objective) / ref.objective <= REL_TOL


def test_infeasible_only_where_the_violation_is_stationary(arm) -> None:
    """|tau| <= 1 Nm cannot hold the arm: IPOPT says infeasible; so does the SQP, with the
    violation it cannot reduce, and the restoration QP finds no step at the returned point."""
    ocp = make_ocp(
        "terminal-constraint",
        arm,
        integrator="heun",
        N=30,
        h=0.10,
        u_lower=[-1.0, -1.0],
        u_upper=[1.0, 1.0],
    )
    peer = CasadiOCP(
        "terminal-constraint",
        integrator="heun",
        N=30,
        h=0.10,
        u_max=1.0,
        params=EXACT_PARAMS,
        ipopt_options={"bound_relax_factor": 0.0},
        u_ref="gravity",
    )
    assert peer.solve(REPORT_X0, x_goal=ocp.x_goal).status == "Infeasible_Problem_Detected"
    solver = SQPSolver(ocp, SQPOptions(max_iter=40))
    res = solver.solve()
    assert res.status == "infeasible", res.message
    assert res.residuals["violation_l1"] > 1.0
    assert res.residuals["primal"] > 1e-3
    assert "stationary" in res.message
    # independently of the SQP's own QPs: at the returned point, the least l1 violation of
    # the linearised constraints over the bounds, an LP solved by HiGHS
    ms = solver.ms
    lin = ms.linearize(res.z)
    J = ms.A.copy()
    J.data = lin.jac_values
    rows = np.arange(ms.nx, ms.neq)  # x_0 = x0 is linear and always met
    E = sp.csc_matrix((np.ones(rows.size), (rows, np.arange(rows.size))), shape=(ms.neq, rows.size))
    A_eq = sp.hstack([J, -E, E], format="csc")
    cost = np.concatenate([np.zeros(ms.nz), np.ones(2 * rows.size)])
    bounds = [(lo - z, hi - z) for lo, hi, z in zip(ms.lb, ms.ub, res.z, strict=True)]
    bounds += [(0, None)] * (2 * rows.size)
    bounds = [
        (None if not np.isfinite(lo) else lo, None if hi is None or not np.isfinite(hi) else hi)
        for lo, hi in bounds
    ]
    lp = linprog(cost, A_eq=A_eq, b_eq=-lin.constraints, bounds=bounds, method="highs")
    assert lp.status == 0, lp.message
    c_l1 = res.residuals["violation_l1"]
    assert c_l1 == pytest.approx(np.sum(np.abs(lin.constraints)))
    assert c_l1 - lp.fun <= 1e-3 * c_l1, (c_l1, lp.fun)


def test_cli_tiny_velocity_bound_converges(capsys) -> None:
    """``arm-sqp solve --ocp terminal-penalty --vmax 1e-9``: exit 1 and "infeasible" before."""
    from cli_helpers import last_json, run_main

    code, out, err = run_main(
        capsys, "solve", "--ocp", "terminal-penalty", "--vmax", "1e-9", "--json"
    )
    assert code == 0, err
    res = last_json(out)
    assert res["status"] == "converged"
    assert res["max_constraint_violation"] < 1e-8
