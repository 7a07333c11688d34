"""URDF swap-in through the Python API: any fixed-base arm solves open loop and closes the loop.

Arms: example-robot-data's ``double_pendulum`` (2 DoF, no limits), ``ur5`` (6 DoF), ``panda``
(7 DoF, fingers locked by default), a 3-link planar URDF written here, and ``ur5`` with its
wrist locked (3 DoF).  Each goes through ``make_ocp("terminal-penalty", ...)`` (N = 20,
h = 0.1 s), ``SQPSolver`` with OSQP, and a short RTI closed loop.

Goals are rest states held against gravity: the tracking OCPs weight ``u - G(q_goal)``, so the
goal is the closed loop's equilibrium (``ocp.u_ref`` is checked too).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from arm_sqp import Arm, InputError, ModelError
from arm_sqp.model.robots import ROBOTS, load_robot, robot_urdf
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
from arm_sqp.ocp import make_ocp
from arm_sqp.sqp import SQPOptions, SQPSolver

UR5_UPRIGHT = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])
PANDA_READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])  # 22 Nm on joint 4
UR5_WRIST = ("wrist_1_joint", "wrist_2_joint", "wrist_3_joint")


def _link(name: str, length: float, mass: float) -> str:
    izz = mass * length**2 / 12
    i_axis = min(1e-4, izz)  # a rod's moment about its own axis (triangle inequality holds)
    return f"""
  <link name="{name}">
    <inertial>
      <origin xyz="0 0 {-length / 2}"/>
      <mass value="{mass}"/>
      <inertia ixx="{izz}" ixy="0" ixz="0" iyy="{izz}" iyz="0" izz="{i_axis}"/>
    </inertial>
    <visual><origin xyz="0 0 {-length / 2}"/>
      <geometry><cylinder radius="0.02" length="{length}"/></geometry></visual>
  </link>"""


def _joint(name: str, parent: str, child: str, z: float, extra: str = "") -> str:
    return f"""
  <joint name="{name}" type="revolute">
    <parent link="{parent}"/><child link="{child}"/>
    <origin xyz="0 0 {z}"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.5" velocity="3.0" effort="60.0"/>{extra}
  </joint>"""


def three_link_urdf(*, mimic_finger: bool = False) -> str:
    """A 3-link planar arm hanging along -z (q = 0 is a rest state with zero gravity torque).

    Joint 2 carries ``<armature value="0.05"/>``; with ``mimic_finger`` a two-finger gripper is
    added whose second finger mimics the first.
    """
    links = [_link("base", 0.1, 1.0), _link("l1", 0.5, 2.0), _link("l2", 0.4, 1.5)]
    links.append(_link("l3", 0.3, 1.0))
    joints = [
        _joint("j1", "base", "l1", 0.0),
        _joint("j2", "l1", "l2", -0.5, '\n    <armature value="0.05"/>'),
        _joint("j3", "l2", "l3", -0.4),
    ]
    tail = """
  <link name="tool"/>
  <joint name="tool_joint" type="fixed">
    <parent link="l3"/><child link="tool"/><origin xyz="0 0 -0.3"/>
  </joint>"""
    if mimic_finger:
        for side, sign in (("left", 1), ("right", -1)):
            links.append(_link(f"finger_{side}", 0.05, 0.05))
            mimic = '\n    <mimic joint="finger_left_joint"/>' if side == "right" else ""
            tail += f"""
  <joint name="finger_{side}_joint" type="prismatic">
    <parent link="l3"/><child link="finger_{side}"/>
    <origin xyz="0 {sign * 0.02} -0.3"/><axis xyz="0 {sign} 0"/>
    <limit lower="0" upper="0.04" velocity="0.2" effort="20"/>{mimic}
  </joint>"""
    body = "".join(links + joints) + tail
    return f'<?xml version="1.0"?>\n<robot name="three_link">{body}\n</robot>'


@pytest.fixture(scope="module")
def three_link_path(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("urdf") / "three_link.urdf"
    path.write_text(three_link_urdf())
    return path


@dataclass(frozen=True)
class Case:
    """An arm and a rest-to-rest move: ``q0 = q_goal + offset``."""

    q_goal: np.ndarray
    offset: np.ndarray


CASES = {
    "double_pendulum": Case(np.array([0.5, -0.3]), np.array([0.3, -0.2])),
    "ur5": Case(np.zeros(6), np.array([0.2, 0.1, -0.1, 0.1, 0.2, -0.2])),  # upper arm level
    "panda": Case(PANDA_READY, np.full(7, -0.1)),
    "three_link": Case(np.array([0.5, -0.3, 0.2]), np.array([0.3, -0.2, 0.1])),
    "ur5_3dof": Case(np.array([0.3, -1.0, 0.8]), np.array([0.2, 0.1, -0.1])),
}


def make_arm(name: str, three_link_path: Path) -> Arm:
    if name == "three_link":
        return Arm.from_urdf(three_link_path)
    if name == "ur5_3dof":  # wrist locked upright: the 3-DoF arm is gravity-free upright
        return load_robot(
            "ur5", locked_joints=UR5_WRIST, reference_configuration={"wrist_1_joint": -np.pi / 2}
        )
    return load_robot(name)


@pytest.fixture(scope="module", params=sorted(CASES))
def arm_case(request, three_link_path) -> tuple[str, Arm, np.ndarray, np.ndarray]:
    name = request.param
    arm = make_arm(name, three_link_path)
    case = CASES[name]
    zeros = np.zeros(arm.nq)
    x_goal = np.concatenate([case.q_goal, zeros])
    x0 = np.concatenate([case.q_goal + case.offset, zeros])
    return name, arm, x0, x_goal


# -- the arms themselves ---------------------------------------------------------------------
def test_arm_sizes(three_link_path):
    sizes = {name: make_arm(name, three_link_path).nq for name in CASES}
    assert load_robot("panda").locked_joints == ("panda_finger_joint1", "panda_finger_joint2")
    assert sizes == {"double_pendulum": 2, "ur5": 6, "panda": 7, "three_link": 3, "ur5_3dof": 3}
    three = Arm.from_urdf(three_link_path)
    assert three.joint_names == ("j1", "j2", "j3") and three.ee_frame == "tool"
    np.testing.assert_array_equal(three.armature, [0.0, 0.05, 0.0])
    np.testing.assert_allclose(three.gravity(np.zeros(3)), 0.0, atol=1e-12)
    np.testing.assert_allclose(three.end_effector(np.zeros(3)), [0, 0, -1.2], atol=1e-12)
    ur3 = make_arm("ur5_3dof", three_link_path)
    assert ur3.joint_names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint")
    np.testing.assert_allclose(ur3.gravity(UR5_UPRIGHT[:3]), 0.0, atol=1e-9)
    # the locked wrist keeps its full-arm dynamics: equal to the 6-DoF arm with the wrist at rest
    ur5 = load_robot("ur5")
    q6 = UR5_UPRIGHT + [0.3, -0.4, 0.5, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(ur3.gravity(q6[:3]), ur5.gravity(q6)[:3], rtol=1e-12, atol=1e-12)


def _urdf_limits(path: Path, joints) -> dict[str, np.ndarray]:
    """Effort, velocity and position limits read from the URDF text, independently of Pinocchio."""
    by_name = {j.get("name"): j for j in ET.parse(path).getroot().findall("joint")}
    out: dict[str, list[float]] = {"effort": [], "velocity": [], "lower": [], "upper": []}
    for name in joints:
        limit = by_name[name].find("limit")
        for key in out:
            out[key].append(float(limit.get(key)))
    return {k: np.array(v) for k, v in out.items()}


def test_bounds_come_from_the_urdf_limits(arm_case, three_link_path):
    name, arm, x0, x_goal = arm_case
    ocp = make_ocp("terminal-penalty", arm, N=20, h=0.1, x0=x0, x_goal=x_goal)
    nq = arm.nq
    np.testing.assert_array_equal(ocp.u_upper, arm.effort_limit)
    np.testing.assert_array_equal(ocp.u_lower, -arm.effort_limit)
    np.testing.assert_array_equal(ocp.x_upper[nq:], arm.velocity_limit)
    np.testing.assert_array_equal(ocp.x_lower[nq:], -arm.velocity_limit)
    np.testing.assert_array_equal(ocp.x_lower[:nq], arm.position_lower)
    np.testing.assert_array_equal(ocp.x_upper[:nq], arm.position_upper)
    # the torque reference of the R term holds the goal at rest (not zero: gravity loads it)
    np.testing.assert_allclose(ocp.u_ref, arm.gravity(x_goal[:nq]), rtol=1e-12, atol=1e-12)
    assert name == "double_pendulum" or np.abs(ocp.u_ref).max() > 0.5
    assert within(ocp.u_ref, ocp.u_lower, ocp.u_upper)
    path = three_link_path if name == "three_link" else robot_urdf(name.split("_3dof")[0])
    limits = _urdf_limits(path, arm.joint_names)
    if name == "double_pendulum":  # its URDF writes 0 everywhere: no limit at all
        assert np.all(limits["effort"] == 0) and np.all(limits["upper"] == limits["lower"])
        assert np.all(np.isinf(ocp.u_upper)) and np.all(np.isinf(ocp.x_upper))
        return
    np.testing.assert_array_equal(ocp.u_upper, limits["effort"])
    np.testing.assert_array_equal(ocp.x_upper[nq:], limits["velocity"])
    np.testing.assert_array_equal(ocp.x_lower[:nq], limits["lower"])
    np.testing.assert_array_equal(ocp.x_upper[:nq], limits["upper"])


def within(values: np.ndarray, lower: np.ndarray, upper: np.ndarray, tol: float = 1e-9) -> bool:
    return bool(np.all(values >= lower - tol) and np.all(values <= upper + tol))


# -- open loop ---------------------------------------------------------------------------------
def test_sqp_solves_a_rest_to_rest_move(arm_case):
    name, arm, x0, x_goal = arm_case
    ocp = make_ocp("terminal-penalty", arm, N=20, h=0.1, x0=x0, x_goal=x_goal)
    res = SQPSolver(ocp).solve()
    assert res.converged, (name, res.status, res.message, res.residuals)
    assert res.max_constraint_violation < 1e-8
    assert res.X.shape == (21, arm.nx) and res.U.shape == (20, arm.nu)
    np.testing.assert_allclose(res.X[0], x0, atol=1e-9)
    assert np.linalg.norm(res.X[-1] - x_goal) < 1e-3  # P = 1e8: the goal is (nearly) reached
    assert within(res.U, ocp.u_lower, ocp.u_upper) and within(res.X, ocp.x_lower, ocp.x_upper)
    # every node follows from the previous one under the arm's dynamics (an open-loop rollout
    # would not do: the upright pendulum amplifies 1e-10 defects to O(1) in 2 s)
    step = ocp.make_integrator().step(arm, res.X[:-1], res.U, ocp.h)
    np.testing.assert_allclose(step, res.X[1:], rtol=0, atol=1e-8)


# -- closed loop -------------------------------------------------------------------------------
def test_rti_closed_loop_reaches_the_goal(arm_case):
    name, arm, x0, x_goal = arm_case
    config = ClosedLoopConfig(
        scenario="nominal", N=20, max_samples=60, x0=tuple(x0), x_goal=tuple(x_goal),
        h=0.1, sample_time=0.1, substeps=2, converge="first",
    )  # fmt: skip
    res = run_closed_loop(config, arm)
    assert res.init_status == "converged", name
    assert not any(res.fallback), res.fallback
    errors = res.errors
    assert errors[0] > 0.2
    assert res.converged or res.samples_run == 60  # it stops early only at ||x - x_goal|| < 1e-3
    assert errors[-1] < 0.02 * errors[0], (name, errors[::5])
    assert np.max(errors[-10:]) < 0.05 * errors[0], (name, errors[::5])  # and it stays there
    assert res.max_input_violation <= 1e-9


# -- joints that need care ---------------------------------------------------------------------
def test_continuous_joints_load_as_unbounded_revolute():
    assert "double_pendulum_continuous" in ROBOTS
    text = robot_urdf("double_pendulum_continuous").read_text()
    assert text.count('type="continuous"') == 2
    arm = load_robot("double_pendulum_continuous")
    assert arm.nq == 2 and [j.shortname() for j in arm.model.joints[1:]] == ["JointModelRX"] * 2
    assert np.all(arm.position_lower == -np.inf) and np.all(arm.position_upper == np.inf)
    # same dynamics as the revolute version of the same pendulum
    revolute = load_robot("double_pendulum")
    x, u = np.array([0.4, -1.3, 0.7, 0.2]), np.array([0.05, -0.02])
    np.testing.assert_allclose(arm.dynamics(x, u), revolute.dynamics(x, u), rtol=1e-12)
    ocp = make_ocp("terminal-penalty", arm, N=20, h=0.1, x0=np.zeros(4), x_goal=[0.3, -0.2, 0, 0])
    assert np.all(np.isinf(ocp.x_lower[:2])) and np.all(np.isinf(ocp.x_upper[:2]))
    res = SQPSolver(ocp).solve()
    assert res.converged and res.max_constraint_violation < 1e-8
    # the angle is not wrapped: a goal one full turn further is a different, real move.  (From
    # the straight-line guess the default Gauss-Newton SQP stalls at max_iter on this large
    # move with P = 1e8 and the exact Hessian converges; from the default tracking rollout it
    # is the other way round.)
    far = ocp.with_options(x_goal=[0.3 + 2 * np.pi, -0.2, 0, 0])
    res_far = SQPSolver(far, SQPOptions(qp_solver="piqp")).solve()
    assert res_far.converged and res_far.max_constraint_violation < 1e-8
    assert abs(res_far.X[-1, 0] - (0.3 + 2 * np.pi)) < 1e-5
    assert np.abs(res_far.X[:, 2]).max() > 2.0  # it spins the first joint round


def test_mimic_joints_are_refused_unless_locked(tmp_path):
    path = tmp_path / "gripper.urdf"
    path.write_text(three_link_urdf(mimic_finger=True))
    with pytest.raises(ModelError, match=r"joint 'finger_right_joint' is a mimic joint; lock it"):
        Arm.from_urdf(path)
    # locking only the driving finger still leaves the mimic one
    with pytest.raises(ModelError, match="'finger_right_joint' is a mimic joint"):
        Arm.from_urdf(path, locked_joints=["finger_left_joint"])
    arm = Arm.from_urdf(path, locked_joints=["finger_left_joint", "finger_right_joint"])
    assert arm.joint_names == ("j1", "j2", "j3")
    assert arm.locked_joints == ("finger_left_joint", "finger_right_joint")
    # the locked fingers' mass stays on the last link
    plain = tmp_path / "plain.urdf"
    plain.write_text(three_link_urdf())
    g_plain = Arm.from_urdf(plain).gravity([0.5, 0.0, 0.0])
    g_grip = arm.gravity([0.5, 0.0, 0.0])
    assert abs(g_grip[0]) > abs(g_plain[0])
    with pytest.raises(ModelError, match="'panda_finger_joint2' is a mimic joint"):
        load_robot("panda", locked_joints=["panda_finger_joint1"])


def test_mismatch_model_of_an_arm_with_locked_mimic_joints(tmp_path):
    """The mismatch scenario's controller model of an arm whose locked joints include a mimic
    joint (the Panda's fingers): every inertia scaled, the locked fingers still locked."""
    from arm_sqp.mpc.closed_loop import scenario_models

    path = tmp_path / "gripper.urdf"
    path.write_text(three_link_urdf(mimic_finger=True))
    arm = Arm.from_urdf(path, locked_joints=["finger_left_joint", "finger_right_joint"])
    config = ClosedLoopConfig(scenario="mismatch", mismatch_scale=0.8)
    ctrl = scenario_models(config, arm)
    assert ctrl.joint_names == arm.joint_names
    q = np.array([0.4, -0.3, 0.7])
    np.testing.assert_allclose(ctrl.mass_matrix(q), 0.8 * arm.mass_matrix(q), rtol=1e-12)
    np.testing.assert_allclose(ctrl.gravity(q), 0.8 * arm.gravity(q), rtol=1e-12)


def test_closed_loop_config_takes_the_arms_default_task(three_link_path):
    """``ClosedLoopConfig()`` runs on any arm: the start and goal not given are the arm's
    default rest task (the report's on the report's arm), and a wrong-sized one is refused."""
    from arm_sqp.ocp.rest_task import default_rest_task

    arm = Arm.from_urdf(three_link_path)
    x0, xg = default_rest_task(arm)
    assert x0.shape == xg.shape == (6,) and np.linalg.norm(xg - x0) > 0.1
    res = run_closed_loop(ClosedLoopConfig(max_samples=3), arm)
    assert res.config.x0 == tuple(x0) and res.config.x_goal == tuple(xg)
    assert ClosedLoopConfig.for_model(arm).x_goal == tuple(xg)
    report = ClosedLoopConfig.for_model(Arm.from_urdf())
    assert report.x0 == (-5.0, -4.0, 0.0, 0.0) and report.x_goal[0] == pytest.approx(np.pi / 2)
    with pytest.raises(InputError, match="x0 has 4 entries but the state .* has 6"):
        run_closed_loop(ClosedLoopConfig(x0=(0.1, 0.2, 0.0, 0.0), max_samples=3), arm)


@pytest.mark.parametrize("source", ["ur5", "urdf"])
def test_unknown_locked_joint_is_refused_with_the_joint_names(source, three_link_path):
    with pytest.raises(ModelError) as info:
        if source == "ur5":
            load_robot("ur5", locked_joints=["wrist_1_joint", "wrist_4_joint"])
        else:
            Arm.from_urdf(three_link_path, locked_joints=["j4"])
    message = str(info.value)
    unknown, known = ("wrist_4_joint", "elbow_joint") if source == "ur5" else ("j4", "j3")
    assert message.startswith(f"cannot lock ['{unknown}']"), message
    assert known in message  # the message lists the joints that do exist
    if source == "ur5":
        assert "wrist_1_joint" in message.split(":", 1)[1]
