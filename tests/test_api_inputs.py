"""The Python API refuses malformed arguments with the package's own errors, naming the
argument: text, ragged lists and mappings where numbers belong, a solver without a problem, a
controller used before its first plan, a NaN torque for the plant, bad closed-loop settings."""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import ArmSQPError, InputError, LagrangianArm
from arm_sqp.mpc.closed_loop import ClosedLoopConfig
from arm_sqp.mpc.plant import Plant
from arm_sqp.mpc.rti import RTIController
from arm_sqp.ocp import make_ocp
from arm_sqp.sqp import SQPSolver

ARM = LagrangianArm.exact()


@pytest.mark.parametrize(
    "field, value, named",
    [
        ("x0", "abc", "x0"),
        ("x0", [[1.0, 2.0], [3.0]], "x0"),
        ("x0", {"q1": 0.0}, "x0"),
        ("x_goal", "1,2,3,4", "x_goal"),
        ("x_goal", [1.0, 0.0, None, 0.0], "x_goal"),
        ("h", "0.05", "h"),
        ("w_T", "1", "w_T"),
        ("w_T", [1.0, 2.0], "w_T"),
        ("Q", "10", "Q"),
        ("R", [[1.0], [2.0, 3.0]], "R"),
        ("P", {"a": 1}, "P"),
        ("u_lower", "x", "u_lower"),
        ("u_ref", {"a": 1}, "u_ref"),
        ("substeps", "2", "substeps"),
        ("substeps", 1.5, "substeps"),
        ("integrator", ["rk4"], "integrator"),
        ("N", "60", "N"),
    ],
)
def test_ocp_refuses_malformed_values_naming_the_argument(field, value, named):
    with pytest.raises(ArmSQPError, match=named) as info:
        make_ocp("terminal-penalty", ARM, **{field: value})
    assert isinstance(info.value, ValueError)  # InputError and ProblemError are ValueErrors


def test_free_time_values_must_be_numbers():
    with pytest.raises(InputError, match="tf_guess"):
        make_ocp("min-time", ARM, tf_guess="2")
    with pytest.raises(ArmSQPError, match="tf_bounds"):
        make_ocp("min-time", ARM, tf_bounds=("a", "b"))


def test_numbers_in_numpy_form_are_still_accepted():
    ocp = make_ocp(
        "terminal-penalty",
        ARM,
        x0=np.array([-5.0, -4.0, 0.0, 0.0]),
        h=np.float64(0.05),
        N=np.int64(10),
        substeps=2.0,
        Q=np.array([10.0, 10.0, 1.0, 1.0]),
    )
    assert ocp.N == 10 and ocp.substeps == 2 and ocp.h == 0.05
    assert isinstance(ocp.h, float)


@pytest.mark.parametrize("ocp", [None, "terminal-penalty", 3])
def test_solver_needs_an_ocp(ocp):
    with pytest.raises(InputError, match="SQPSolver needs an OCP"):
        SQPSolver(ocp)


def test_solver_options_must_be_sqp_options():
    with pytest.raises(InputError, match="SQPOptions"):
        SQPSolver(make_ocp("terminal-penalty", ARM, N=5), {"max_iter": 3})


def test_feedback_before_initialize_says_what_to_call():
    ctrl = RTIController(make_ocp("terminal-penalty", ARM, N=5))
    with pytest.raises(InputError, match="before initialize"):
        ctrl.feedback(np.zeros(4))
    with pytest.raises(InputError, match="RTIController needs an OCP"):
        RTIController(None)


@pytest.mark.parametrize("u", [np.nan, [np.nan, 0.0], [np.inf, 1.0], [1.0, 2.0, 3.0], "1,2"])
def test_plant_refuses_non_finite_or_misshaped_torques(u):
    plant = Plant(ARM, np.zeros(4))
    with pytest.raises(InputError, match="plant input u"):
        plant.step(u)
    np.testing.assert_array_equal(plant.x, np.zeros(4))  # the state did not move


def test_plant_refuses_a_negative_seed():
    with pytest.raises(InputError, match="seed"):
        Plant(ARM, np.zeros(4), seed=-1)


@pytest.mark.parametrize(
    "kw, named",
    [
        ({"seed": -1}, "seed"),
        ({"seed": 1.5}, "seed"),
        ({"x0": "abc"}, "x0"),
        ({"x0": (1.0, np.nan, 0.0, 0.0)}, "x0"),
        ({"x_goal": {"a": 1}}, "x_goal"),
        ({"x0": (0.0, 0.0), "x_goal": (0.0,) * 4}, "x0 has 2 entries"),
        ({"x0": (0.0, 0.0, 0.0)}, "x0 has 3 entries: a state"),
        ({"max_samples": "abc"}, "max_samples"),
        ({"sample_time": "0.1"}, "sample_time"),
        ({"h": [0.05]}, "h"),
        ({"N": 0}, "N"),
        ({"P": "1e8"}, "P"),
        ({"mismatch_scale": 0.0}, "mismatch_scale"),
        ({"plant_method": "euler"}, "plant_method"),
        ({"rti": {"qp_solver": "osqp"}}, "rti"),
        ({"scenario": ["nominal"]}, "scenario"),
    ],
)
def test_closed_loop_config_refuses_bad_settings(kw, named):
    with pytest.raises(InputError, match=named):
        ClosedLoopConfig(**kw)


def test_closed_loop_config_normalises_numbers():
    cfg = ClosedLoopConfig(x0=np.array([-5, -4, 0, 0]), seed=np.int64(3), max_samples=10.0)
    assert cfg.x0 == (-5.0, -4.0, 0.0, 0.0) and all(type(v) is float for v in cfg.x0)
    assert cfg.seed == 3 and cfg.max_samples == 10 and type(cfg.max_samples) is int
