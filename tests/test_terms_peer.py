"""Issue 11: an end-effector target with a sphere in the straight path, against IPOPT.

The two-link arm goes from rest at q0 = (-0.5, 1.5) to rest with its end effector at
(1.2, 0, 0.6) m in 2 s (RK4, N = 40, h = 0.05 s, the report's bounds), under the default
``ee_goal_ocp`` costs plus a terminal frame-velocity term, keeping out of a sphere of radius
0.1 m centred on the midpoint of the straight segment from the start to the target.  The
reference is :mod:`casadi_terms_peer`: the closed-form model with its own forward kinematics
and its own transcription of the same costs (weights from :class:`EEGoalWeights` and the arm's
limits, as ``ee_goal_ocp`` documents them), solved by IPOPT.  The problem has two local minima
(the two sides of the sphere): both solvers start from the same two guesses, our default
(the straight line in state space) and the solution without the sphere, and must agree on
each to 1e-6 in the objective, relative to IPOPT's.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import casadi_terms_peer as tp
from arm_sqp import Arm, LagrangianArm
from arm_sqp.ocp import ee_goal_ocp
from arm_sqp.ocp.terms import FrameVelocityCost
from arm_sqp.sqp import SQPOptions, SQPSolver
from terms_cases import peer_task

Q0 = (-0.5, 1.5)
TARGET = np.array([1.2, 0.0, 0.6])
N, H = 40, 0.05
RADIUS = 0.1
W_FRAME_VEL = 1.0
"""Terminal frame-velocity weight [s^2/m^2] added to the default costs."""
OBJ_RTOL = 1e-6
"""|J_ours - J_ipopt| / |J_ipopt|."""


@pytest.fixture(scope="module")
def peer_arm() -> tp.PeerArm:
    return tp.two_link_arm()


def _start_and_centre(peer_arm) -> tuple[np.ndarray, np.ndarray]:
    x0 = np.array([*Q0, 0.0, 0.0])
    p0 = peer_arm.positions(np.array(Q0))[0]
    return x0, 0.5 * (p0 + TARGET)


def _ocp(model, x0, obstacles):
    ocp = ee_goal_ocp(model, TARGET, x0=x0, N=N, h=H, obstacles=obstacles)
    extra = FrameVelocityCost(W_FRAME_VEL, name="frame_velocity")
    return ocp.with_options(costs=(*ocp.costs, extra))


def _task(peer_arm, ocp, spheres) -> tp.EETask:
    return peer_task(peer_arm, ocp, TARGET, spheres, W_vel=W_FRAME_VEL)


def _solver(ocp) -> SQPSolver:
    return SQPSolver(ocp, SQPOptions(initial_guess="line"))


@pytest.mark.parametrize("model", ["pinocchio", "closed-form"])
def test_sphere_in_the_straight_path_matches_ipopt(peer_arm, model):
    arm = Arm.from_urdf() if model == "pinocchio" else LagrangianArm.exact()
    x0, c = _start_and_centre(peer_arm)
    sphere = ((c, RADIUS),)

    free = _ocp(arm, x0, ())
    task_free = _task(peer_arm, free, sphere)  # the sphere only to measure distances
    # the problem is the documented one: rest pose at the target (peer's FK), gravity input
    np.testing.assert_allclose(peer_arm.positions(free.x_goal[:2])[0], TARGET, atol=1e-6)
    np.testing.assert_allclose(free.u_ref, task_free.u_ref, rtol=1e-9, atol=1e-9)
    ours_free = _solver(free).solve()
    assert ours_free.status == "converged"
    ref_free = tp.TermsOCP(peer_arm, replace(task_free, spheres=())).solve(
        X=ours_free.X, U=ours_free.U
    )
    assert ours_free.objective == pytest.approx(ref_free.objective, rel=OBJ_RTOL)
    # the sphere blocks both the straight segment (its centre is on it) and the solution
    # without it (which passes at least 4 cm inside)
    for X in (ours_free.X, ref_free.X):
        assert tp.signed_distances(peer_arm, task_free, X).min() < -0.04

    ocp = _ocp(arm, x0, [(*c, RADIUS)])
    task = _task(peer_arm, ocp, sphere)
    peer = tp.TermsOCP(peer_arm, task)
    solver = _solver(ocp)
    # two guesses, two local minima (the two sides of the sphere): our default guess, the
    # straight line in state space, and the solution without the sphere; both solvers start
    # from each, and must agree on each
    guesses = {
        "line": solver.ms.unpack(solver.ms.initial_guess())[:2],
        "free": (ours_free.X, ours_free.U),
    }
    found = {}
    for name, (X0, U0) in guesses.items():
        ours = solver.solve(None if name == "line" else solver.ms.pack(X0, U0))
        assert ours.status == "converged", (name, ours.message)
        # the objective as the peer writes it, at our solution: the cost definitions agree
        assert tp.objective(peer_arm, task, ours.X, ours.U) == pytest.approx(ours.objective, 1e-10)
        ref = peer.solve(X=X0, U=U0)
        assert ref.success, (name, ref.status)
        rel = abs(ours.objective - ref.objective) / abs(ref.objective)
        assert rel <= OBJ_RTOL, (name, ours.objective, ref.objective)
        for X in (ours.X, ref.X):
            assert tp.signed_distances(peer_arm, task, X[1:]).min() >= -1e-6
        # the sphere is active: without it the objective is lower
        assert ours.objective > ours_free.objective * (1 + 1e-3)
        found[name] = ours.objective
    # the guesses did lead to different local minima (else one of them tests nothing new)
    assert abs(found["line"] - found["free"]) > 1e-3 * found["free"]


def test_peer_kinematics_and_gravity_agree_with_pinocchio(peer_arm):
    """The peer's own models (closed form; adam for the UR5) against Pinocchio's."""
    from arm_sqp.model.robots import robot_urdf
    from terms_cases import PinArm

    rng = np.random.default_rng(3)
    urdf = Path(__file__).resolve().parents[1] / "arm_sqp" / "data" / "two_link.urdf"
    arms = [(peer_arm, PinArm("two-link", "ee", (), str(urdf)))]
    ur5 = PinArm.of("ur5")
    arms.append((tp.urdf_arm(str(robot_urdf("ur5")), ur5.joint_names, "tool0"), ur5))
    for peer, pa in arms:
        Q = rng.uniform(-3, 3, (5, peer.nq))
        np.testing.assert_allclose(peer.positions(Q), pa.positions(Q), atol=1e-12)
        for q in Q:
            g = pin.computeGeneralizedGravity(pa.model, pa.data, q)
            np.testing.assert_allclose(np.asarray(peer.G(q)).ravel(), g, rtol=1e-9, atol=1e-9)
