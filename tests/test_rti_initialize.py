"""The RTI controller's first plan: solved from the measurement as its own problem, with the
terminal-weight continuation, and equal to IPOPT's minimum.

The reference is the independent CasADi + IPOPT peer (``tests/casadi_peer.py``) on the
mismatched closed-loop OCP (b1 = 180, b2 = 45, N = 60, h = 0.1 s, RK4 with 2 substeps,
P = 1e8).  A direct exact-Hessian SQP from the straight-line guess lands on 483,934 there;
IPOPT finds 28,403.9.
"""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import LagrangianArm
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, controller_ocp, scenario_models
from arm_sqp.mpc.rti import RTIController

casadi_peer = pytest.importorskip("casadi_peer")


@pytest.fixture(scope="module")
def mismatch_ocp():
    # the 6 s-horizon controller (h = 0.1 s, two RK4 substeps), where the poor minimum was seen
    plant = LagrangianArm.exact()
    config = ClosedLoopConfig.for_model(
        plant, scenario="mismatch", h=0.1, sample_time=0.1, substeps=2
    )
    model = scenario_models(config, plant)
    return config, model, controller_ocp(config, model)


def _ipopt(config, model, x0):
    params = {k: getattr(model, k) for k in casadi_peer.EXACT_PARAMS}
    peer = casadi_peer.CasadiOCP(
        "terminal-penalty",
        integrator="rk4",
        N=config.N,
        h=config.h,
        substeps=config.substeps,
        x_goal=config.x_goal,
        Q=config.Q,
        R=config.R,
        P=config.P,
        params=params,
        ipopt_options={"bound_relax_factor": 0.0},
    )
    return peer.solve(x0)


def test_first_plan_reaches_ipopts_minimum(mismatch_ocp):
    config, model, ocp = mismatch_ocp
    ref = _ipopt(config, model, ocp.x0)
    assert ref.success, ref.status
    ctrl = RTIController(ocp)
    first = ctrl.initialize(ocp.x0)
    assert first.converged, first.message
    assert abs(first.objective - ref.objective) <= 1e-6 * ref.objective, (
        first.objective,
        ref.objective,
    )
    X, U = ctrl.plan
    np.testing.assert_allclose(U, ref.U, atol=1e-3 * np.abs(ref.U).max())


def test_initialize_solves_the_problem_from_the_measurement(mismatch_ocp):
    """``initialize(x)`` must not move the solver's start behind ``ocp.x0``: the solver's
    problem says where it starts, the caller's OCP is left as it was, and re-initialising the
    same controller from another state gives what a fresh controller gives."""
    config, model, ocp = mismatch_ocp
    x_a = ocp.x0 + np.array([0.05, -0.05, 0.0, 0.0])
    x_b = ocp.x0 + np.array([-0.1, 0.1, 0.0, 0.0])
    ctrl = RTIController(ocp)
    ctrl.initialize(x_a)
    np.testing.assert_array_equal(ctrl.solver.ocp.x0, x_a)
    np.testing.assert_array_equal(ctrl.solver.ms.x0, ctrl.solver.ocp.x0)
    np.testing.assert_array_equal(ocp.x0, np.asarray(config.x0, float))
    again = ctrl.initialize(x_b)
    fresh = RTIController(ocp).initialize(x_b)
    assert again.objective == fresh.objective
    np.testing.assert_array_equal(again.z, fresh.z)
    np.testing.assert_array_equal(ctrl.solver.ocp.x0, x_b)


def test_initialize_from_a_measurement_outside_the_state_bounds(mismatch_ocp):
    """Noise can put the first measurement just outside a bound: x_0 has no box in the
    transcription, so the first plan starts there all the same."""
    _, _, ocp = mismatch_ocp
    x = ocp.x0.copy()
    x[2] = ocp.x_upper[2] + 1e-3  # above the velocity bound
    ctrl = RTIController(ocp)
    first = ctrl.initialize(x)
    np.testing.assert_array_equal(ctrl.solver.ms.x0, x)
    assert first.converged, first.message
    np.testing.assert_allclose(first.X[0], x, rtol=0, atol=1e-9)


def test_reset_after_initialize_is_a_new_controller(mismatch_ocp):
    """``reset()`` drops the solver built for the first measurement: the solver's problem and
    its transcription start at the controller's own ``ocp.x0`` again, and the next
    ``initialize`` gives what a fresh controller gives."""
    config, model, ocp = mismatch_ocp
    x_a = ocp.x0 + np.array([0.05, -0.05, 0.0, 0.0])
    ctrl = RTIController(ocp)
    ctrl.initialize(x_a)
    ctrl.reset()
    assert ctrl.initial_result is None
    np.testing.assert_array_equal(ctrl.solver.ocp.x0, ocp.x0)
    np.testing.assert_array_equal(ctrl.solver.ms.x0, ocp.x0)
    again = ctrl.initialize(ocp.x0)
    fresh = RTIController(ocp).initialize(ocp.x0)
    assert again.objective == fresh.objective
    np.testing.assert_array_equal(again.z, fresh.z)
