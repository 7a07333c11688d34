"""Every example-robot-data arm of ``arm_sqp.model.robots`` in every closed-loop scenario, from
the command line (``arm-sqp closed-loop --robot X --scenario S``, also with ``--lock``) and
from Python (``run_closed_loop`` with the config's defaults), reaches its loop.

The failures this catches come before the loop runs: a controller model that cannot be made
(the Panda's mimic finger joints in the mismatch scenarios), a start or goal of the wrong size
(Python defaults), a scenario that silently leaves the controller's model exact.  So the quick
mode (the default, in CI) runs a short loop on the interpreted model path: N = 10 intervals,
two samples, every arm and scenario; the slow tests run the issue's commands as given
(compiled model, N = 60) on the UR5 and the Panda.  ``ARM_SQP_FULL_ARMS=1`` runs every arm and
scenario with the default settings to the end (150 samples at most, compiled where a compiler
is): every nominal loop converges, no loop falls back or fails, and an off-target end is said.
"""

from __future__ import annotations

import functools
import os

import numpy as np
import pytest

from arm_sqp.model.robots import ROBOTS, load_robot, robot_names
from arm_sqp.mpc import SCENARIOS, ClosedLoopConfig, run_closed_loop
from arm_sqp.mpc.closed_loop import INITIAL_SOLVE_USABLE, scenario_models
from arm_sqp.ocp.rest_task import default_rest_task
from cli_helpers import last_json, run_main

FULL = os.environ.get("ARM_SQP_FULL_ARMS") == "1"
QUICK = {"N": 10, "max_samples": 2, "dynamics": "interpreted"}
"""The quick loop (the full mode: the defaults)."""
SETTINGS = {} if FULL else QUICK
CLI = [] if FULL else ["--N", "10", "--max-samples", "2", "--model", "pinocchio"]
CASES = [(name, s) for name in robot_names() if name in ROBOTS for s in SCENARIOS]
full_only = pytest.mark.skipif(not FULL, reason="ARM_SQP_FULL_ARMS=1 runs it")
# the double pendulums' URDFs give no effort or velocity limits (effort=0): said once per load
pytestmark = pytest.mark.filterwarnings("ignore:URDF .*effort=0:arm_sqp.errors.ModelWarning")


@functools.cache
def robot(name: str, lock: str | None = None):
    locked = [*ROBOTS[name].locked_joints, *([lock] if lock else [])]
    return load_robot(name, locked_joints=list(dict.fromkeys(locked)))


def last_joint(name: str) -> str:
    """The joint that ``--lock`` takes away in these tests: the arm's last one."""
    return robot(name).joint_names[-1]


def total_mass(arm) -> float:
    return float(sum(inertia.mass for inertia in arm.model.inertias))


def check_ran(res, arm, scenario: str) -> None:
    """The loop ran: a usable first plan, every sample, no fallback, finite states, the
    arm's default task, and the outcome reported as it is."""
    cfg = res.config
    assert res.init_status in INITIAL_SOLVE_USABLE, (res.init_status, res.init_message)
    assert res.status in ("converged", "max_samples"), res.status
    if not FULL:
        assert res.samples_run == cfg.max_samples == 2
    assert res.fallback_samples == 0 and np.all(np.isfinite(res.X))
    x0, x_goal = default_rest_task(arm)
    np.testing.assert_array_equal(cfg.x0, x0)
    np.testing.assert_array_equal(res.x_goal, x_goal)
    assert res.off_target == (res.final_error >= cfg.tol)
    if FULL and scenario == "nominal":
        assert res.converged, (arm.name, res.final_error)
    if FULL and scenario == "noise":
        assert res.final_error < 0.1  # near the goal, at the noise's level


@pytest.mark.parametrize("name, scenario", CASES)
def test_python(name, scenario):
    """``run_closed_loop(ClosedLoopConfig(scenario=S), arm)``: the start and goal left out
    are the arm's; in a mismatch scenario the controller's arm is 10 % lighter."""
    arm = robot(name)
    config = ClosedLoopConfig(scenario=scenario, **SETTINGS)
    assert config.x0 is None  # filled from the arm when the loop runs
    res = run_closed_loop(config, arm)
    check_ran(res, arm, scenario)
    model = scenario_models(res.config, arm)
    if "mismatch" in scenario:  # read back by Pinocchio from the rewritten URDF
        assert total_mass(model) == pytest.approx(0.9 * total_mass(arm), rel=1e-9)
        assert model.joint_names == arm.joint_names
    else:
        assert model is arm


@pytest.mark.parametrize("name, scenario", CASES)
def test_command_line(capsys, name, scenario):
    arm = robot(name)
    code, out, err = run_main(
        capsys, "closed-loop", "--robot", name, "--scenario", scenario, "--json", *CLI
    )
    s = last_json(out)
    assert code in (0, 1), err  # 2 is bad input: what went wrong before the loop
    lines = err.strip().splitlines()
    if code == 1:
        assert lines[-1].startswith("arm-sqp: closed-loop did not converge: "), err
    assert not [line for line in lines if "Traceback" in line or "error:" in line], err
    assert s["arm"] == name and s["scenario"] == scenario
    assert s["initial_solve"]["status"] in INITIAL_SOLVE_USABLE
    assert s["fallback_samples"] == 0 and len(s["x0"]) == arm.nx
    assert s["final_offset"]["joints"] == list(arm.joint_names)
    if not FULL:
        assert s["samples_run"] == 2
    if FULL and scenario == "nominal":
        assert code == 0 and s["status"] == "converged"


LOCK_SCENARIOS = SCENARIOS if FULL else ("mismatch",)
"""Locking rewrites the controller's URDF in the mismatch scenarios: the quick mode runs that."""


@pytest.mark.parametrize("scenario", LOCK_SCENARIOS)
@pytest.mark.parametrize("name", [n for n in robot_names() if n in ROBOTS])
def test_command_line_with_lock(capsys, name, scenario):
    """``--lock`` takes the arm's last joint away, in the plant and the controller."""
    joint = last_joint(name)
    arm = robot(name, joint)
    assert arm.nq == robot(name).nq - 1 and joint not in arm.joint_names
    code, out, err = run_main(
        capsys, "closed-loop", "--robot", name, "--scenario", scenario, "--lock", joint,
        "--json", *CLI,
    )  # fmt: skip
    s = last_json(out)
    assert code in (0, 1), err
    assert s["initial_solve"]["status"] in INITIAL_SOLVE_USABLE and s["fallback_samples"] == 0
    assert len(s["x0"]) == 2 * arm.nq and s["final_offset"]["joints"] == list(arm.joint_names)
    if not FULL:
        assert s["samples_run"] == 2


@pytest.mark.parametrize("scenario", LOCK_SCENARIOS)
@pytest.mark.parametrize("name", [n for n in robot_names() if n in ROBOTS])
def test_python_with_lock(name, scenario):
    arm = robot(name, last_joint(name))
    res = run_closed_loop(ClosedLoopConfig.for_model(arm, scenario=scenario, **SETTINGS), arm)
    check_ran(res, arm, scenario)
    assert scenario_models(res.config, arm).joint_names == arm.joint_names


@pytest.mark.slow
@pytest.mark.parametrize(
    "argv",
    [
        ["--robot", "panda", "--scenario", "mismatch"],
        ["--robot", "panda", "--scenario", "mismatch+noise"],
        ["--robot", "panda", "--scenario", "mismatch", "--lock", "panda_finger_joint2"],
        ["--robot", "ur5", "--scenario", "mismatch"],
    ],
    ids=["panda-mismatch", "panda-mismatch+noise", "panda-lock-finger", "ur5-mismatch"],
)
def test_the_issue_commands_with_the_default_controller(capsys, argv):
    """The issue's commands as given (compiled model path, N = 60), a few samples."""
    code, out, err = run_main(capsys, "closed-loop", *argv, "--max-samples", "3", "--json")
    s = last_json(out)
    assert code == 1 and s["samples_run"] == 3, err
    assert s["initial_solve"]["status"] == "converged" and s["N"] == 60
    assert len(s["x0"]) == 2 * (7 if "panda" in argv else 6)


@full_only
def test_full_mode_is_on():
    """(Listed so that a full run shows it ran the long loops.)"""
    assert SETTINGS == {} and CLI == []


@pytest.mark.parametrize("name", [n for n in robot_names() if n in ROBOTS])
def test_make_ocp_takes_the_arms_rest_task(name):
    """``make_ocp(problem, arm)`` without a start or goal: the arm's rest task, as the loop's
    (it was the report's two-link start, of the wrong size, on every other arm)."""
    from arm_sqp.ocp import OCP_NAMES, make_ocp

    arm = robot(name)
    x0, x_goal = default_rest_task(arm)
    for problem in OCP_NAMES:
        ocp = make_ocp(problem, arm)
        np.testing.assert_array_equal(ocp.x0, x0)
        np.testing.assert_array_equal(ocp.x_goal, x_goal)
    given = make_ocp("terminal-penalty", arm, x_goal=x0)  # one given, the other the arm's
    np.testing.assert_array_equal(given.x_goal, x0)
    np.testing.assert_array_equal(given.x0, x0)


def test_make_ocp_keeps_the_reports_task_on_the_reports_arm():
    from arm_sqp import Arm, LagrangianArm
    from arm_sqp.ocp import OCP, REPORT_GOAL, REPORT_X0, make_ocp

    for model in (Arm.from_urdf(), LagrangianArm.exact()):
        ocp = make_ocp("terminal-penalty", model)
        np.testing.assert_array_equal(ocp.x0, REPORT_X0)
        np.testing.assert_array_equal(ocp.x_goal, REPORT_GOAL)
        np.testing.assert_array_equal(OCP(model).x0, [-5.0, -4.0, 0.0, 0.0])
