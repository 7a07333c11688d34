"""The stage-wise (Riccati) QP path with path-constraint rows ``g_r' x_k + s_r = b_r, s_r >= 0``
against independent solves of the same QPs: a sparse LU of the KKT system on the same active
set, the band-LU polish, an interior point (Clarabel), and OSQP with its band-LU polish on the
real QPs of an RTI loop with an obstacle and the floor."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.mpc import RTIController, RTIOptions
from arm_sqp.ocp import ee_goal_ocp
from arm_sqp.ocp.terms import KeepOutSphere
from arm_sqp.ocp.transcription import MultipleShooting
from arm_sqp.qp import make_backend
from arm_sqp.qp.active_set import ActiveSetRefiner
from arm_sqp.qp.riccati import stage_layout
from test_riccati import (
    _Kernel,
    clarabel_solution,
    close,
    kkt_solve,
    needs_cc,
    random_values,
    solver_for,
)

sys.path.insert(0, str(Path(__file__).parent))

X0 = np.array([-1.0, 0.0, 0.0, 0.0])
TARGET = np.array([1.5, 0.0, 0.8])
SPHERE = KeepOutSphere((1.55, 0.0, -0.45), 0.35)
QUANTILE = 0.99


@pytest.fixture(scope="module")
def two_link() -> Arm:
    return Arm.from_urdf()


def random_path_qp(
    model, seed: int, N: int = 20, slack_cost: bool = False, box: bool = True, terminal=False
):
    """A random QP in the pattern of an end-effector problem with a sphere and a floor (two
    path rows per node): SPD stage blocks, dynamics near the identity, random rows ``g_r``
    on the positions and right-hand sides; slacks in ``[0, inf)``, a box on velocities and
    inputs when ``box``
    (cutting the unconstrained solution), a linear cost on the slacks if ``slack_cost``.

    Returns the QP and a guess: the solution without the slacks' bounds (a guess from zero
    fixes every slack, an ill-conditioned system of two rows per node on two inputs)."""
    rng = np.random.default_rng(seed)
    ocp = ee_goal_ocp(model, TARGET, x0=X0, N=N, obstacles=(SPHERE,), floor=-1.9)
    if terminal:  # x_N = x_goal rows between the continuity and the path rows
        ocp = ocp.with_options(terminal_constraint=True)
    ms = MultipleShooting(ocp)
    nx, ng = ms.nx, ms.ng
    Px = random_values(ms, rng)
    G = np.zeros((N, ng, nx))  # (on the positions, as a frame's rows are)
    G[:, :, : model.nq] = rng.standard_normal((N, ng, model.nq))
    ms._A_vals[ms._path_entries] = G.reshape(-1)
    P, A = ms.P.copy(), ms.A.copy()
    P.data, A.data = Px, ms._A_vals[ms._A_perm].copy()
    q, b = rng.standard_normal(ms.nz), rng.standard_normal(ms.neq)
    q[ms.i_s] = rng.standard_normal((N, ng)) if slack_cost else 0.0
    lb, ub = np.full(ms.nz, -np.inf), np.full(ms.nz, np.inf)
    free = ActiveSetRefiner(P, A).refine(P.data, q, A.data, b, lb, ub, 0 * q, 0 * q)[0]
    # right-hand sides that leave about a third of the first rows and none of the second
    # violated at the unconstrained solution (each stage has nu = 2 inputs to meet them:
    # two active rows on consecutive nodes and a bound are a singular active set)
    s_free = np.c_[rng.normal(0.5, 1.0, N), 1.0 + rng.random(N)]
    rows = slice(ms.path_row0, None)
    b[rows] += (s_free - free[ms.i_s]).reshape(-1)
    free[ms.i_s] = s_free
    lb[ms.i_s] = 0.0
    if box:
        for idx in (ms.ix[1:, model.nq :].ravel(), ms.iu.ravel()):
            cut = np.quantile(np.abs(free[idx]), QUANTILE)
            lb[idx], ub[idx] = -cut, cut
    return ms, P, q, A, b, lb, ub, free


# (seed, slack cost): QPs whose solution has active slacks, velocity and input bounds; on
# others of these random QPs the band LU and the Riccati alike meet a singular active set
# (each stage has two inputs to meet the active rows and bounds of the next node)
# (seed, slack cost, terminal rows x_N = x_goal)
CASES = [(1, False, False), (6, False, False), (8, False, False), (5, True, False),
         (8, True, False), (4, False, True), (6, False, True)]  # fmt: skip


@needs_cc
@pytest.mark.parametrize(("seed", "slack_cost", "terminal"), CASES)
def test_path_rows_equal_kkt_band_lu_and_clarabel(two_link, seed, slack_cost, terminal) -> None:
    ms, P, q, A, b, lb, ub, guess = random_path_qp(
        two_link, seed, slack_cost=slack_cost, terminal=terminal
    )
    assert stage_layout(ms)[0].n_terminal == (ms.nx if terminal else 0)
    assert stage_layout(ms)[0].ng == ms.ng == 2
    solver = solver_for(ms, P, A, max_steps=80)
    out = solver.refine(P.data, q, A.data, b, lb, ub, guess, 0 * q)
    assert out is not None, solver.last_failure
    x, y_eq, y_box, steps = out
    fixed = y_box != 0
    n_slacks = int(np.count_nonzero(fixed[ms.i_s]))
    assert n_slacks > 0 and np.any(fixed[ms.ix[1:]]) and np.any(fixed[ms.iu])
    assert np.all(x[ms.i_s] >= 0.0) and np.all(y_box[ms.i_s] <= 0.0)
    # the sparse KKT solve on the same active set
    xr, yr, ybr = kkt_solve(P, q, A, b, fixed, np.where(y_box > 0, ub, lb))
    assert close(x, xr) and close(y_eq, yr) and close(y_box, ybr)
    # the band LU takes the same corrections to the same point
    band = ActiveSetRefiner(P, A, max_steps=80)
    xb, yb, ybb, steps_b = band.refine(P.data, q, A.data, b, lb, ub, guess, 0 * q)
    assert steps == steps_b
    assert close(x, xb) and close(y_eq, yb) and close(y_box, ybb)
    # an interior point finds the same minimiser
    ref = clarabel_solution(P, q, A, b, lb, ub)
    assert ref.found and close(x, ref.x, 1e-7)


@needs_cc
def test_inactive_path_rows_only_define_their_slacks(two_link) -> None:
    """With every slack off its bound the rows leave the recursion: the solution is the
    unconstrained one, ``s = b - g' x_k`` and the rows' multipliers are ``-q_s`` (zero)."""
    ms, P, q, A, b, lb, ub, guess = random_path_qp(two_link, 5, box=False)
    lb[ms.i_s] = -np.inf
    solver = solver_for(ms, P, A)
    x, y_eq, y_box, steps = solver.refine(P.data, q, A.data, b, lb, ub, guess, 0 * q)
    assert steps == 1 and not np.any(y_box)
    xr, yr, _ = kkt_solve(P, q, A, b, np.zeros(ms.nz, bool), np.zeros(ms.nz))
    assert close(x, xr) and close(y_eq, yr)
    np.testing.assert_array_equal(y_eq[ms.path_row0 :], 0.0)
    assert close(A @ x, b)


@needs_cc
@pytest.mark.parametrize("seed", [7, 8])
def test_path_row_refactor_is_the_full_factorisation(two_link, seed) -> None:
    """``rc_refactor`` after a slack's correction (the Schur complement rebuilt from the kept
    columns) gives bit for bit what a full ``rc_factor`` gives."""
    ms, P, q, A, b, lb, ub, guess = random_path_qp(two_link, seed)
    runs = {}
    for full in (False, True):
        solver = solver_for(ms, P, A, max_steps=80)
        solver.lib = kernel = _Kernel(solver.lib, solver._ws, full)
        runs[full] = solver.refine(P.data, q, A.data, b, lb, ub, guess, 0 * q)
        changed = kernel.changed
    slack_changes = [j for j in changed if j >= ms.N * ms.nb + ms.nx]
    assert slack_changes, "no slack was corrected: the refactorisation of a path row untested"
    for a, c in zip(runs[False], runs[True], strict=True):
        np.testing.assert_array_equal(a, c)


@pytest.fixture(scope="module")
def ur5_loop():
    """The UR5 end-effector target with a sphere on the way and the floor, N = 40 (the
    benchmark's problem), and its RTI controller after the initial solve."""
    from arm_sqp.model.robots import load_robot
    from terms_cases import CASES, case_ocp

    arm = load_robot("ur5")
    ocp = case_ocp(CASES["ur5-obstacle"], arm, 40, 0.05, floor=0.0)
    ctrl = RTIController(ocp, RTIOptions(), sample_time=0.1)
    ctrl.initialize(ocp.x0)
    return ctrl


@needs_cc
def test_rti_qps_with_path_rows_equal_osqp_and_band_lu(ur5_loop) -> None:
    """Every QP of the loop's first samples is solved on the prepared Riccati path, and its
    solution equals that of OSQP with the band-LU polish (the stage path off) on the same
    loaded data to 1e-10; some of them have active path rows."""
    ctrl = ur5_loop
    ms = ctrl.ms
    x = ctrl.ocp.x0
    n_active = 0
    for _ in range(12):
        be = ctrl.subproblem.backend
        data = (be.P.copy(), be.q.copy(), be.A_eq.copy(), be.b_eq.copy(), be.lb.copy(),
                be.ub.copy())  # fmt: skip
        D, z, yb = ctrl.subproblem.D, ctrl.z.copy(), ctrl.y_box.copy()
        fb = ctrl.feedback(x)
        assert fb.qp_path == "riccati" and not fb.fallback
        z_new, y_eq, y_box = ctrl.z, ctrl.y_eq, ctrl.y_box
        P, q, A, b, lb, ub = data
        b[: ms.nx] = x
        general = make_backend("osqp", stage_path=False, eps_abs=1e-9, eps_rel=1e-9)
        general.setup(P, q, A, b, lb, ub, stages="general")
        ref = general.solve(z / D, None, yb * D)
        assert ref.ok and ref.path.endswith("band-lu"), (ref.status, ref.path)
        x_ref = np.clip(ref.x * D, ms.lb, ms.ub)
        assert close(z_new, x_ref), float(np.max(np.abs(z_new - x_ref)))
        assert close(y_eq, ref.y_eq) and close(y_box, ref.y_box / D)
        n_active += int(np.count_nonzero(y_box[ms.i_s]))
        x = ctrl.plan[0][ctrl.m]
        ctrl.shift()
        ctrl.prepare()
    assert n_active > 0, "no path row was active: the Schur rows of the slacks untested"


@needs_cc
def test_rti_hot_preparation_loads_the_general_subproblem(ur5_loop) -> None:
    """The one-call preparation with path rows (their ``g_r``, ``b_r`` written first, one
    kinematics call shared with the costs) loads the subproblem that the general assembly
    (:meth:`Subproblem.values` of a fresh linearisation) gives, to 1e-10."""
    ctrl = ur5_loop
    sub, ms = ctrl.subproblem, ctrl.ms
    assert sub.gauss_newton_hot_path
    ctrl.feedback(ctrl.plan[0][0])
    ctrl.shift()
    ctrl.prepare()
    be = sub.backend
    Px, q, Ax, b = sub.values(ctrl.z, ms.linearize(ctrl.z))
    for got, want in ((be.P.data, Px), (be.q, q), (be.A_eq.data, Ax), (be.b_eq, b)):
        assert close(got, want), float(np.max(np.abs(got - want)))
    assert np.all(np.abs(be.b_eq[ms.path_row0 :]) > 0)  # (the path rows are loaded)


def test_hot_costs_equal_the_general_assembly(ur5_loop) -> None:
    """:class:`HotCosts` (the linear terms' values made once, the frame targets' position
    blocks per iterate) gives the ``P`` and ``q`` of the general assembly (every term's
    Gauss-Newton block and gradient, ``D (grad - H z)``) to 1e-12, at a plan and away from
    it."""
    from arm_sqp.sqp.hot_costs import HotCosts

    ctrl = ur5_loop
    sub, ms = ctrl.subproblem, ctrl.ms
    assert HotCosts.applies(ms)
    hot = HotCosts(sub)
    rng = np.random.default_rng(0)
    for z in (ctrl.z, ctrl.z + 0.05 * rng.standard_normal(ms.nz)):
        Px, q = hot.values(z, ms.costs.node_kinematics(z))
        _, grad, (Hs, Hf) = ms.costs.value_gradient(z)
        Px_ref = ms.hessian_values(Hs, Hf) * sub._P_scale
        q_ref = (grad - ms.hessian_matvec(Hs, Hf, z)) * sub.D
        assert close(Px, Px_ref, 1e-12) and close(q, q_ref, 1e-12)
