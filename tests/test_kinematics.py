"""Frame kinematics of every model against Pinocchio and finite differences; inverse kinematics.

The two-link arm has two independent implementations (Pinocchio on the packaged URDF and the
closed form of :class:`LagrangianArm`), which must agree on every frame.  On the UR5 and the
Panda the Pinocchio path is held against finite differences of its own positions (the
Jacobians) and of ``J(q) v`` (the velocity Jacobians), and positions against Pinocchio's
``framesForwardKinematics`` called directly.  The compiled frame kernels
(arm_sqp.dynamics.frames) are held against Pinocchio to 1e-12 on the three arms; without a
compiler they fall back.
"""

from __future__ import annotations

import pickle

import numpy as np
import pinocchio as pin
import pytest

from arm_sqp import PACKAGED_URDF, Arm, LagrangianArm
from arm_sqp.dynamics import frames, kernels
from arm_sqp.dynamics.compiled import CompiledPathError
from arm_sqp.dynamics.integrators import Integrator
from arm_sqp.dynamics.kernels import FallbackWarning
from arm_sqp.errors import InputError, ProblemError
from arm_sqp.model.kinematics import inverse_kinematics, pinocchio_frame_terms
from arm_sqp.model.robots import load_robot
from compiler_check import needs_cc, without_compiler
from fd import central_difference


@pytest.fixture(scope="module")
def two_link() -> Arm:
    return Arm.from_urdf()


@pytest.fixture(scope="module", params=["ur5", "panda"])
def robot(request) -> Arm:
    return load_robot(request.param)


def states(model, n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    lo = np.maximum(model.position_lower, -np.pi)
    hi = np.minimum(model.position_upper, np.pi)
    return rng.uniform(lo, hi, (n, model.nq)), rng.uniform(-2.0, 2.0, (n, model.nq))


def test_two_link_closed_form_equals_pinocchio_on_every_frame(two_link):
    closed = LagrangianArm.exact()
    assert closed.frame_names == two_link.frame_names
    assert closed.ee_frame == two_link.ee_frame == "ee"
    Q, V = states(two_link, 20)
    names = list(two_link.frame_names)
    np.testing.assert_allclose(
        closed.frame_position(Q, names), two_link.frame_position(Q, names), atol=1e-14
    )
    for a, b in zip(
        closed.frame_jacobian(Q, names), two_link.frame_jacobian(Q, names), strict=True
    ):
        np.testing.assert_allclose(a, b, atol=1e-14)
    got = closed.frame_velocity_jacobian(Q, V, names)
    ref = two_link.frame_velocity_jacobian(Q, V, names)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-13)
    # the elbow is a1 along link 1, the tip the report's end effector
    q = Q[3]
    np.testing.assert_allclose(
        closed.frame_position(q, "joint2"), [np.cos(q[0]), 0, np.sin(q[0])], atol=1e-15
    )
    np.testing.assert_allclose(closed.frame_position(q), closed.end_effector(q), atol=0)
    np.testing.assert_allclose(closed.skeleton_points(q), two_link.skeleton_points(q), atol=1e-14)
    assert closed.skeleton_points(q).shape == (3, 3)


@pytest.mark.parametrize("model_kind", ["pinocchio", "closed-form"])
def test_two_link_derivatives_match_finite_differences(two_link, model_kind):
    model = two_link if model_kind == "pinocchio" else LagrangianArm.exact()
    Q, V = states(model, 4, seed=1)
    for q, v in zip(Q, V, strict=True):
        for frame in ("ee", "joint2", "base_link"):
            p, J = model.frame_jacobian(q, frame)
            fd = central_difference(lambda x, f=frame: model.frame_position(x, f), q)
            np.testing.assert_allclose(J, fd, atol=1e-8)
            pdot, dq, dv = model.frame_velocity_jacobian(q, v, frame)
            np.testing.assert_allclose(pdot, J @ v, atol=1e-13)
            np.testing.assert_array_equal(dv, J)
            fd = central_difference(lambda x, f=frame, v=v: model.frame_jacobian(x, f)[1] @ v, q)
            np.testing.assert_allclose(dq, fd, atol=1e-8)


def test_robot_frames_against_pinocchio_and_finite_differences(robot):
    Q, V = states(robot, 3, seed=2)
    frames = [robot.ee_frame, robot.frame_names[len(robot.frame_names) // 2]]
    data = robot.model.createData()
    P, J = robot.frame_jacobian(Q, frames)
    pdot, dq, dv = robot.frame_velocity_jacobian(Q, V, frames)
    assert P.shape == (3, 2, 3) and J.shape == (3, 2, 3, robot.nq) and dq.shape == J.shape
    for k, (q, v) in enumerate(zip(Q, V, strict=True)):
        pin.framesForwardKinematics(robot.model, data, q)
        for j, name in enumerate(frames):
            fid = robot._frame_pin_ids[robot.frame_names.index(name)]
            np.testing.assert_allclose(P[k, j], data.oMf[fid].translation, atol=1e-15)
            fd = central_difference(lambda x, f=name: robot.frame_position(x, f), q)
            np.testing.assert_allclose(J[k, j], fd, atol=1e-8)
            fd = central_difference(lambda x, f=name, v=v: robot.frame_jacobian(x, f)[1] @ v, q)
            np.testing.assert_allclose(dq[k, j], fd, atol=1e-7)
            np.testing.assert_allclose(pdot[k, j], J[k, j] @ v, atol=1e-13)
            np.testing.assert_array_equal(dv[k, j], J[k, j])
    # batched equals one row at a time, and repeated calls agree
    np.testing.assert_array_equal(robot.frame_position(Q[1], frames[0]), P[1, 0])
    np.testing.assert_array_equal(robot.frame_jacobian(Q, frames)[1], J)
    np.testing.assert_array_equal(robot.end_effector(Q), P[:, 0])


def test_skeleton_starts_at_the_base_and_ends_at_the_end_effector(robot):
    q = states(robot, 1, seed=3)[0][0]
    pts = robot.skeleton_points(q)
    np.testing.assert_array_equal(pts[0], np.zeros(3))
    np.testing.assert_allclose(pts[-1], robot.end_effector(q), atol=1e-15)
    assert np.all(np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9)


def test_bad_frame_shape_and_nan_are_refused(two_link):
    closed = LagrangianArm()
    for model in (two_link, closed):
        with pytest.raises(InputError, match=r"no frame 'tip'.*'ee'"):
            model.frame_position(np.zeros(2), "tip")
        with pytest.raises(InputError, match="no frame"):
            model.frame_jacobian(np.zeros(2), ["ee", 3])
        for bad in (3, b"ee", {"ee"}):
            with pytest.raises(InputError, match="frame must be a frame name"):
                model.frame_position(np.zeros(2), bad)
        with pytest.raises(InputError, match="non-empty"):
            model.frame_jacobian(np.zeros(2), [])
        with pytest.raises(InputError, match=r"shape \(2,\) or \(N, 2\)"):
            model.frame_jacobian(np.zeros(3))
        with pytest.raises(InputError, match="non-finite"):
            model.frame_position([0.0, np.nan])
        with pytest.raises(InputError, match="non-finite"):
            model.frame_velocity_jacobian(np.zeros(2), [np.inf, 0.0])
        with pytest.raises(InputError, match="same number of rows"):
            model.frame_velocity_jacobian(np.zeros((3, 2)), np.zeros((2, 2)))
        with pytest.raises(InputError, match="shape"):
            model.skeleton_points(np.zeros((2, 2)))


@pytest.mark.parametrize("name", ["two_link", "closed", "ur5", "panda"])
def test_inverse_kinematics_reaches_a_reachable_target(two_link, name):
    model = {"two_link": two_link, "closed": LagrangianArm()}.get(name) or load_robot(name)
    # a target the arm reaches by construction: the end effector at a random configuration
    q_true = states(model, 1, seed=4)[0][0]
    target = model.frame_position(q_true)
    q = inverse_kinematics(model, target)
    assert np.linalg.norm(model.frame_position(q) - target) <= 1e-9
    assert np.all(q >= model.position_lower) and np.all(q <= model.position_upper)
    np.testing.assert_array_equal(inverse_kinematics(model, target), q)  # deterministic


def test_inverse_kinematics_respects_bounds_and_refuses_out_of_reach(two_link):
    # the two-link arm reaches 2 m: 3 m away is 1 m out of reach
    with pytest.raises(ProblemError, match=r"closest point found is 1 m away"):
        inverse_kinematics(two_link, [3.0, 0.0, 0.0])
    # straight up needs q1 = pi/2, q2 = 0: with |q_i| <= 1 the closest is 0.28 m away
    with pytest.raises(ProblemError, match="cannot reach"):
        inverse_kinematics(two_link, [0.0, 0.0, 2.0], bounds=([-1.0, -1.0], [1.0, 1.0]))
    q = inverse_kinematics(two_link, [1.0, 0.0, 1.0], bounds=([0.0, -3.0], [3.0, 0.0]))
    np.testing.assert_allclose(q, [np.pi / 2, -np.pi / 2], atol=1e-9)  # of two, the q2 < 0 one
    np.testing.assert_allclose(two_link.frame_position(q), [1.0, 0.0, 1.0], atol=1e-9)
    with pytest.raises(InputError, match="target"):
        inverse_kinematics(two_link, [1.0, np.nan, 0.0])
    with pytest.raises(InputError, match="lower <= upper"):
        inverse_kinematics(two_link, [1.0, 0.0, 0.0], bounds=([1.0, 1.0], [0.0, 0.0]))
    with pytest.raises(InputError, match="no frame"):
        inverse_kinematics(two_link, [1.0, 0.0, 0.0], frame="hand")
    with pytest.raises(InputError, match="seed"):
        inverse_kinematics(two_link, [1.0, 0.0, 0.0], seed=-1)
    with pytest.raises(InputError, match="q0"):
        inverse_kinematics(two_link, [1.0, 0.0, 0.0], q0=[0.0, np.nan])


# -- compiled frame kernels (arm_sqp.dynamics.frames) -------------------------------------------
def interpreted_terms(arm, names, Q, V):
    """Pinocchio's own answer for ``names`` (never a registered compiled kernel)."""
    data = arm.model.createData()
    fids = [arm._frame_pin_ids[arm.frame_names.index(n)] for n in names]
    return (
        *pinocchio_frame_terms(arm.model, data, fids, Q, 1),
        *pinocchio_frame_terms(arm.model, data, fids, Q, 2, V),
    )


@needs_cc
@pytest.mark.parametrize("name", ["two_link", "ur5", "panda"])
def test_compiled_frames_equal_pinocchio(two_link, name):
    arm = Arm.from_urdf() if name == "two_link" else load_robot(name)
    # the end effector, a frame on the base (no joint above it) and one mid-chain
    names = [arm.ee_frame, arm.frame_names[1], arm.frame_names[len(arm.frame_names) // 2]]
    kernel = frames.frame_kernel(arm, names)
    assert kernel.path == "compiled" and kernel.frames == tuple(names)
    assert kernel.check_error <= frames.TOLERANCE
    Q, V = states(arm, 40, seed=5)
    got = (*kernel.jacobian(Q), *kernel.velocity_jacobian(Q, V))
    ref = interpreted_terms(arm, names, Q, V)
    for a, b in zip(got, ref, strict=True):
        assert a.shape == b.shape
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * max(1.0, np.abs(b).max()))
    np.testing.assert_array_equal(kernel.position(Q), got[0])
    # registered: the arm's own methods now run on the kernel, with the same results
    assert arm._frame_kernels[arm.frame_ids(names)[0]] is kernel
    np.testing.assert_array_equal(arm.frame_jacobian(Q, names)[1], got[1])
    np.testing.assert_array_equal(arm.frame_velocity_jacobian(Q[3], V[3], names)[1], got[3][3])
    # a pickled arm leaves the kernel behind and computes the same through Pinocchio
    copy = pickle.loads(pickle.dumps(arm))
    assert copy._frame_kernels == {}
    np.testing.assert_allclose(copy.frame_position(Q, names), got[0], atol=1e-12)


@needs_cc
def test_compiled_frame_kernel_is_refused_for_another_model(two_link):
    kernel = frames.frame_kernel(two_link, ["ee"])
    other = Arm.from_urdf(PACKAGED_URDF)
    assert frames.verify(kernel, other, [other.ee_frame_id]) < 1e-12
    ur5 = load_robot("ur5")
    with pytest.raises(CompiledPathError, match="differ from Pinocchio"):
        frames.verify(frames.frame_kernel(ur5, "wrist_1_link"), ur5, [ur5.ee_frame_id])


def test_frame_kernel_falls_back_without_a_compiler(monkeypatch, tmp_path, two_link):
    without_compiler(monkeypatch, tmp_path, frames)
    arm = Arm.from_urdf()
    with pytest.warns(FallbackWarning, match="frame kinematics unavailable.*not found"):
        kernel = frames.make_frame_kernel(arm, ["ee", "joint2"])
    assert kernel.path == "pinocchio" and "not found" in kernel.note
    assert arm._frame_kernels == {}
    Q, V = states(arm, 5, seed=6)
    np.testing.assert_array_equal(kernel.jacobian(Q)[1], arm.frame_jacobian(Q, ["ee", "joint2"])[1])
    closed = frames.make_frame_kernel(LagrangianArm.exact())  # no compiled path, no warning
    assert closed.path == "closed-form" and closed.frames == ("ee",) and closed.note == ""
    np.testing.assert_allclose(
        closed.velocity_jacobian(Q, V)[1], kernel.velocity_jacobian(Q, V)[1][:, :1], atol=1e-13
    )
    with pytest.raises(InputError, match="unknown dynamics"):
        frames.make_frame_kernel(arm, dynamics="fast")
    with pytest.raises(InputError, match="no frame 'hand'"):
        frames.make_frame_kernel(arm, ["ee", "hand"])


@needs_cc
def test_compiled_dynamics_turn_the_frame_jacobians_compiled():
    arm = Arm.from_urdf()
    assert not arm.compiled_frames
    Q, V = states(arm, 6, seed=7)
    names = ["ee", "link1"]
    ref = arm.frame_velocity_jacobian(Q, V, names)
    assert arm._frame_kernels == {}  # Pinocchio: nothing built
    kernels.make_step_kernel(arm, Integrator("rk4", 1))
    assert arm.compiled_frames
    arm.frame_position(Q, names)  # positions alone never build a kernel
    assert arm._frame_kernels == {}
    got = arm.frame_velocity_jacobian(Q, V, names)
    kernel = arm._frame_kernels[arm.frame_ids(names)[0]]
    assert kernel.path == "compiled" and kernel.frames == tuple(names)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(arm.frame_position(Q, names), kernel.position(Q))  # now it
