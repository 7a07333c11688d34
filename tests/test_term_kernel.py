"""The compiled term kernel (:mod:`arm_sqp.sqp.term_kernel`, ``csrc/terms.c``) against the numpy
hot path it replaces: the frame targets' ``P`` and ``q`` of :class:`HotCosts` (itself held
against the general assembly in ``test_riccati_path_rows.py``) and the path rows of
``Subproblem._load_path_rows``, at random iterates, to 1e-10; with the compiled frame kernel
and with the model's own kinematics; and where it must step aside."""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.model.robots import load_robot
from arm_sqp.ocp import OCP, ee_goal_ocp, terms
from arm_sqp.sqp import SQPSolver
from arm_sqp.sqp import term_kernel as tk
from arm_sqp.sqp.hot_costs import HotCosts
from arm_sqp.sqp.term_kernel import TermKernel
from compiler_check import needs_cc, without_compiler

pytestmark = needs_cc


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def loaded(ocp):
    """A subproblem of ``ocp`` with the general assembly at the default guess loaded."""
    solver = SQPSolver(ocp)
    sub, ms = solver.subproblem, solver.ms
    z = ms.initial_guess()
    sub.load(z, ms.linearize(z))
    return sub


def random_z(ms, rng) -> np.ndarray:
    """An iterate with positions inside the limits, random velocities, inputs and slacks."""
    z = ms.initial_guess() + 0.1 * rng.standard_normal(ms.nz)
    model = ms.model
    lo, hi = np.maximum(model.position_lower, -3.0), np.minimum(model.position_upper, 3.0)
    z[ms.ix[:, : model.nq]] = rng.uniform(lo, hi, (ms.N + 1, model.nq))
    return np.ascontiguousarray(z)


def numpy_values(sub, z):
    """``(Px, q, A values, b_eq)`` of the numpy hot path at ``z`` (the backend left as it
    was)."""
    ms, be = sub.ms, sub.backend
    kin = ms.costs.node_kinematics(z)
    Px = q = None
    if not ms.constant_hessian:
        Px, q = HotCosts(sub).values(z, kin)
    A0, b0 = be.A_eq.data.copy(), be.b_eq.copy()
    if ms.ng:
        sub._load_path_rows(z, None, kin)
    out = (Px, q, be.A_eq.data.copy(), be.b_eq.copy())
    be.A_eq.data[:], be.b_eq[:] = A0, b0
    return out


def assert_kernel_matches(sub, z, tol=1e-10) -> TermKernel:
    kernel = TermKernel.make(sub)
    assert kernel is not None
    Px, q, Ad, b = numpy_values(sub, z)
    assert kernel.evaluate(z)
    be = sub.backend
    pairs = [(be.A_eq.data, Ad), (be.b_eq, b)]
    if Px is not None:
        pairs += [(kernel.Px, Px), (kernel.q, q)]
    for got, want in pairs:
        err = float(np.max(np.abs(got - want)) / max(1.0, float(np.max(np.abs(want)))))
        assert err <= tol, err
    return kernel


def many_frames_ocp(arm, dynamics="compiled") -> OCP:
    """Targets on two frames (running and terminal, full weight matrices), a sphere on two
    frames and a half-space on a third: the kernel's frame columns and row order."""
    x0 = np.r_[0.0, -1.2, 1.5, -1.9, -1.57, 0.0, np.zeros(6)]
    W = np.array([[3.0, 0.5, 0.1], [0.5, 2.0, -0.2], [0.1, -0.2, 1.0]])
    return OCP(
        arm, x0=x0, x_goal=x0, N=12, h=0.05, Q=0.0, R=1e-6, dynamics=dynamics,
        costs=(
            terms.FramePositionCost((0.3, 0.2, 0.4), 10 * W, frame="wrist_2_link", stage="running"),
            terms.FramePositionCost((0.4, 0.1, 0.3), 1e3 * W),
            terms.StateCost(np.diag([0.0] * 6 + [1e-2] * 6)),
            terms.InputCost(0.1 * np.eye(6)),
        ),
        constraints=(
            terms.KeepOutSphere((0.6, 0.3, 0.4), 0.05, frames=("tool0", "wrist_1_link")),
            terms.HalfSpace((0.1, 0.0, 1.0), -0.3, frames=("wrist_3_link",)),
        ),
    )  # fmt: skip


def test_ur5_task_targets_and_path_rows_equal_numpy(ur5) -> None:
    """The benchmark's task (target, sphere and floor on tool0), compiled frames: equal to the
    numpy path at random iterates."""
    ocp = ee_goal_ocp(ur5, (0.45, 0.25, 0.08), x0=np.r_[0.0, -1.57, 0, -1.57, 0, 0, [0] * 6],
                      obstacles=[(0.672, 0.319, 0.397, 0.08)], floor=0.0)  # fmt: skip
    sub = loaded(ocp)
    rng = np.random.default_rng(1)
    for _ in range(3):
        kernel = assert_kernel_matches(sub, random_z(sub.ms, rng))
    assert kernel.compiled_frames and kernel.has_targets
    z = random_z(sub.ms, rng)
    strided = np.empty(2 * z.size)[::2]  # (not contiguous: evaluated from a copy)
    strided[:] = z
    assert kernel.evaluate(z)
    Px, q = kernel.Px.copy(), kernel.q.copy()
    assert kernel.evaluate(strided)
    assert np.array_equal(kernel.Px, Px) and np.array_equal(kernel.q, q)


@pytest.mark.parametrize("dynamics", ["compiled", "interpreted"])
def test_several_frames_equal_numpy(ur5, dynamics) -> None:
    """Targets, sphere and half-space on different frames; with the compiled frame kernel
    (called from C) and with Pinocchio's kinematics (interpreted: the C does the rest)."""
    arm = ur5 if dynamics == "compiled" else load_robot("ur5")  # (no kernels registered)
    sub = loaded(many_frames_ocp(arm, dynamics))
    rng = np.random.default_rng(2)
    for _ in range(3):
        kernel = assert_kernel_matches(sub, random_z(sub.ms, rng))
    assert kernel.compiled_frames == (dynamics == "compiled")
    assert sub.ms.ng == 3 and len(kernel._frames) == 4


def test_two_link_and_path_rows_alone() -> None:
    """Another size (nq = 2), and a constant Hessian with path rows only (no targets)."""
    arm = Arm.from_urdf()
    x0 = np.array([-1.0, 0.0, 0.0, 0.0])
    path = (terms.KeepOutSphere((1.55, 0.0, -0.45), 0.35), terms.HalfSpace((0, 0, 1), -1.9))
    ocp = OCP(arm, x0=x0, x_goal=np.array([0.5, 0.3, 0, 0]), N=10, h=0.05, constraints=path)
    sub = loaded(ocp)
    assert sub.ms.constant_hessian
    kernel = assert_kernel_matches(sub, random_z(sub.ms, np.random.default_rng(3)))
    assert not kernel.has_targets


def test_frame_at_a_sphere_centre_takes_the_z_axis(ur5) -> None:
    """A frame exactly at a sphere's centre: the row's gradient is the world z axis, as
    :class:`~arm_sqp.ocp.terms.KeepOutSphere` defines it."""
    base = many_frames_ocp(ur5)
    rng = np.random.default_rng(4)
    ms = loaded(base).ms
    z = random_z(ms, rng)
    q5 = z[ms.ix[5, :6]]
    centre = ur5.frame_position(q5, "tool0")
    ocp = base.with_options(constraints=(terms.KeepOutSphere(centre, 0.01, frames=("tool0",)),))
    sub = loaded(ocp)
    assert_kernel_matches(sub, z)
    be = sub.backend
    row = sub.ms.path_row0 + 4  # node 5's row (rows start at node 1)
    J = ur5.frame_jacobian(q5, "tool0")[1]
    assert np.allclose(be.b_eq[row], -J[2] @ q5 - 0.01, atol=1e-12)


def test_non_finite_positions_write_nothing(ur5) -> None:
    sub = loaded(many_frames_ocp(ur5))
    kernel = TermKernel.make(sub)
    z = random_z(sub.ms, np.random.default_rng(5))
    be = sub.backend
    before = (kernel.Px.copy(), kernel.q.copy(), be.A_eq.data.copy(), be.b_eq.copy())
    z[sub.ms.ix[3, 1]] = np.nan
    assert not kernel.evaluate(z)
    after = (kernel.Px, kernel.q, be.A_eq.data, be.b_eq)
    assert all(np.array_equal(a, b) for a, b in zip(before, after, strict=True))


def test_other_terms_keep_the_numpy_path(ur5) -> None:
    """A frame-velocity cost or a path term of another kind: no kernel (numpy path)."""
    base = many_frames_ocp(ur5)
    velocity = base.with_options(costs=(*base.costs, terms.FrameVelocityCost(1.0)))
    assert not TermKernel.applies(loaded(velocity).ms)

    class Plane(terms.HalfSpace):  # (a user's own path term: its _g may differ)
        pass

    other = base.with_options(constraints=(Plane((0, 0, 1), -0.3),))
    assert not TermKernel.applies(loaded(other).ms)
    assert TermKernel.applies(loaded(base).ms)


def test_without_a_compiler_there_is_no_kernel(monkeypatch, tmp_path) -> None:
    sub = loaded(many_frames_ocp(load_robot("ur5"), "interpreted"))
    without_compiler(monkeypatch, tmp_path, tk)
    assert TermKernel.make(sub) is None
    assert "no compiled term kernel" in tk.load_library()[1]


def test_rti_loop_with_and_without_the_kernel_agree(ur5, monkeypatch) -> None:
    """Ten RTI samples of the UR5 task with sphere and floor (N = 20): the kernel's loop
    gives the numpy path's inputs to 1e-9, every QP on the prepared Riccati path."""
    from arm_sqp.mpc import RTIController, RTIOptions

    ocp = ee_goal_ocp(ur5, (0.45, 0.25, 0.08), x0=np.r_[0.0, -1.57, 0, -1.57, 0, 0, [0] * 6],
                      N=20, obstacles=[(0.672, 0.319, 0.397, 0.08)], floor=0.0)  # fmt: skip

    def loop():
        ctrl = RTIController(ocp, RTIOptions(), sample_time=0.1)
        ctrl.initialize(ocp.x0)
        inputs, x = [], ocp.x0
        for _ in range(10):
            fb = ctrl.feedback(x)
            assert fb.qp_path == "riccati" and not fb.fallback
            inputs.append(fb.u_plan)
            x = ctrl.plan[0][ctrl.m] + 1e-3  # (a measurement off the plan)
            ctrl.shift()
            ctrl.prepare()
        return np.array(inputs), ctrl.subproblem._terms

    U, kernel = loop()
    assert isinstance(kernel, TermKernel)
    monkeypatch.setattr(TermKernel, "make", classmethod(lambda cls, sub: None))
    U_numpy, none = loop()
    assert none is None
    scale = max(1.0, float(np.abs(U_numpy).max()))
    assert float(np.abs(U - U_numpy).max()) <= 1e-9 * scale, float(np.abs(U - U_numpy).max())
