"""Unreliable QP results are never used, and a backend's own error reaches the user.

* A QP that ends ``max_iter`` or ``inaccurate`` still carries an ``x``; the SQP must not step
  on it and the RTI controller must not apply it without flagging the sample.
* A backend exception (e.g. a misspelt clarabel setting) keeps its cause in the QP result and
  in the SQP result's message, instead of the bare word "failed".
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.sparse as sp

from arm_sqp import LagrangianArm
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, controller_ocp
from arm_sqp.mpc.rti import RTIController
from arm_sqp.ocp import make_ocp
from arm_sqp.ocp.guess import initial_guess
from arm_sqp.qp import OSQPBackend, QpsolversBackend, available_backends
from arm_sqp.sqp import SQPOptions, SQPSolver


@pytest.fixture(scope="module")
def arm() -> LagrangianArm:
    return LagrangianArm.exact()


def _tiny_qp(backend) -> None:
    P = sp.triu(sp.csc_matrix(np.eye(2))).tocsc()
    A = sp.csc_matrix(np.ones((1, 2)))
    backend.setup(P, np.ones(2), A, np.ones(1), -np.ones(2), np.ones(2))


@pytest.mark.skipif("clarabel" not in available_backends(), reason="clarabel not installed")
def test_backend_exception_keeps_its_cause_in_the_qp_result():
    backend = QpsolversBackend("clarabel", tol_gapp_abs=1e-8)  # typo of tol_gap_abs
    _tiny_qp(backend)
    res = backend.solve()
    assert res.status == "failed" and res.x is None
    assert "tol_gapp_abs" in res.message
    assert "AttributeError" in res.message


@pytest.mark.skipif("clarabel" not in available_backends(), reason="clarabel not installed")
def test_sqp_message_names_the_backend_error(arm):
    ocp = make_ocp("terminal-penalty", arm, N=30, h=0.1)
    # the general path without the warm-start polish: the stage-wise (Riccati) path, or the
    # polish of the warm start's active set, would solve every subproblem before clarabel is
    # ever called
    settings = {"tol_gapp_abs": 1e-8, "stage_path": False, "warm_polish_steps": 0}
    res = SQPSolver(ocp, SQPOptions(qp_solver="clarabel", qp_settings=settings))
    out = res.solve()
    assert out.status == "qp_failed"
    assert "tol_gapp_abs" in out.message, out.message
    assert "failed: failed" not in out.message


def test_sqp_does_not_step_on_an_unfinished_qp(arm):
    """OSQP without the polish and with 20 ADMM iterations ends ``max_iter`` with an x."""
    ocp = make_ocp("terminal-penalty", arm, N=30, h=0.1)
    backend = OSQPBackend(refine=False, max_iter=20)
    # by default the step of such an iteration is the elastic QP's (issue 14), not the x of
    # the unfinished QP
    solver = SQPSolver(ocp, backend=backend)
    out = solver.solve()
    assert out.log[0].qp_status == "max_iter" and out.log[0].elastic
    # without the elastic mode the solve stops there
    solver = SQPSolver(ocp, SQPOptions(elastic=False), backend=backend)
    out = solver.solve()
    first = out.log[0]
    assert first.qp_status == "max_iter"
    assert out.status == "qp_failed", (out.status, out.message)
    assert "max_iter" in out.message
    # nothing was stepped on: the result is the starting point
    z0 = np.clip(initial_guess(solver.ms, solver.options.initial_guess), solver.ms.lb, solver.ms.ub)
    np.testing.assert_array_equal(out.z, z0)
    assert out.iterations == 0


@pytest.mark.parametrize("status", ["max_iter", "inaccurate"])
def test_rti_does_not_apply_an_unreliable_qp_unflagged(arm, monkeypatch, status):
    config = ClosedLoopConfig.for_model(arm)
    ctrl = RTIController(controller_ocp(config, arm))
    x0 = np.asarray(config.x0, float)
    ctrl.initialize(x0)
    planned_u = ctrl.plan[1][0].copy()  # the previous plan's input for this sample
    backend = ctrl.solver.backend
    solve = backend.solve

    def unreliable(*args, **kwargs):
        res = solve(*args, **kwargs)
        return dataclasses.replace(res, status=status, x=res.x + 0.3)  # an x, but untrusted

    monkeypatch.setattr(backend, "solve", unreliable)
    fb = ctrl.feedback(x0)
    assert fb.fallback == "qp_failed"
    assert fb.qp_status == status
    np.testing.assert_array_equal(fb.u, np.clip(planned_u, ctrl.ocp.u_lower, ctrl.ocp.u_upper))
