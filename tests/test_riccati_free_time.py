"""The stage-wise QP path on free-time problems: the Riccati with the free initial ``T_0``,
the interior-point cold start on it, and the SQP on that path against the general one."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp

from arm_sqp import Arm, LagrangianArm
from arm_sqp.ocp import make_ocp
from arm_sqp.qp import make_backend
from arm_sqp.qp.active_set import ActiveSetRefiner
from arm_sqp.qp.riccati import stage_layout
from arm_sqp.qp.stage_ipm import StageIPM
from arm_sqp.sqp import SQPOptions, SQPSolver
from test_riccati import box_from, close, kkt_solve, needs_cc, random_stage_qp, solver_for


def free_time_qp(name: str, seed: int, t_bound=None):
    """A random QP of the free-time pattern with a box cutting 5 % of the unbounded solution
    (states and inputs); ``t_bound`` = None, "all" or a node index: which copies ``T_k`` get a
    bound at half the unbounded ``T`` (on the side that makes it active)."""
    ms, P, q, A, b, lb, ub = random_stage_qp(LagrangianArm.exact(), name, 25, seed)
    x_free = solver_for(ms, P, A).refine(P.data, q, A.data, b, lb, ub, 0 * q, 0 * q)[0]
    lb, ub = box_from(ms, x_free, 0.95)
    lb[ms.iT], ub[ms.iT] = -np.inf, np.inf
    if t_bound is not None:
        t = x_free[ms.iT[0]]
        sel = ms.iT if t_bound == "all" else ms.iT[t_bound]
        (ub if t > 0 else lb)[sel] = 0.5 * t  # the zero warm start lies inside it
    return ms, P, q, A, b, lb, ub


@needs_cc
@pytest.mark.parametrize("name", ["min-time", "energy-time"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_free_time_riccati_equals_the_sparse_kkt_solve_without_bounds(name, seed) -> None:
    """T_0 has no initial row: it minimises the stage-0 value function."""
    ms, P, q, A, b, lb, ub = random_stage_qp(LagrangianArm.exact(), name, 25, seed)
    assert stage_layout(ms)[0].n0 == ms.nx < ms.na
    x, y_eq, y_box, steps = solver_for(ms, P, A).refine(P.data, q, A.data, b, lb, ub, 0 * q, 0 * q)
    xr, yr, _ = kkt_solve(P, q, A, b, np.zeros(ms.nz, bool), np.zeros(ms.nz))
    assert steps == 1 and not np.any(y_box)
    assert close(x, xr) and close(y_eq, yr)


@needs_cc
@pytest.mark.parametrize("seed", [0, 2])
@pytest.mark.parametrize("t_bound", [None, "all", 0, 7, 25])
def test_free_time_riccati_with_active_bounds_equals_kkt_and_band_lu(seed, t_bound) -> None:
    """Active input and state bounds, and a bound on T at node 0 (fixed in the initial
    minimisation), in the middle (a stage-crossing constraint) or at the last node; with a
    bound on every copy, one copy is fixed and its multiplier then spread over all of them."""
    ms, P, q, A, b, lb, ub = free_time_qp("min-time", seed, t_bound)
    out = solver_for(ms, P, A, max_steps=60).refine(P.data, q, A.data, b, lb, ub, 0 * q, 0 * q)
    assert out is not None
    x, y_eq, y_box, steps = out
    fixed = y_box != 0
    assert fixed[ms.iu].any() and fixed[ms.ix[1:]].any()
    # the KKT conditions, checked directly
    Pf = (P + sp.triu(P, 1).T).tocsc()
    assert np.max(np.abs(Pf @ x + q + A.T @ y_eq + y_box)) < 1e-9 * (1 + np.max(np.abs(q)))
    assert np.max(np.abs(A @ x - b)) < 1e-10 * (1 + np.max(np.abs(b)))
    assert np.all(x >= lb - 1e-10) and np.all(x <= ub + 1e-10)
    assert np.all(np.where(y_box > 0, np.abs(x - ub), 0) < 1e-9)
    assert np.all(np.where(y_box < 0, np.abs(x - lb), 0) < 1e-9)
    # the band LU (its guess, one correction at a time) reaches the same point; its one
    # fixed copy of T carries what the Riccati spreads
    band = ActiveSetRefiner(P, A, max_steps=60)
    xb, yb, ybb, steps_b = band.refine(P.data, q, A.data, b, lb, ub, 0 * q, 0 * q)
    other = np.setdiff1d(np.arange(ms.nz), ms.iT)
    assert steps == steps_b and close(x, xb) and close(y_box[other], ybb[other])
    assert abs(y_box[ms.iT].sum() - ybb[ms.iT].sum()) <= 1e-10 * (1 + np.max(np.abs(ybb)))
    if t_bound is not None:
        n_fixed = np.count_nonzero(fixed[ms.iT])
        assert n_fixed == (len(ms.iT) if t_bound == "all" else 1)
        assert np.allclose(y_box[ms.iT][fixed[ms.iT]], y_box[ms.iT][fixed[ms.iT]][0])
    if t_bound != "all":  # one copy fixed: the sparse KKT solve on the same active set
        xr, yr, ybr = kkt_solve(P, q, A, b, fixed, np.where(y_box > 0, ub, lb))
        assert close(x, xr) and close(y_eq, yr) and close(y_box, ybr)


@needs_cc
@pytest.mark.parametrize("seed", [0, 1])
def test_interior_point_finds_the_minimiser_and_the_backend_polishes_it(seed) -> None:
    ms, P, q, A, b, lb, ub = free_time_qp("energy-time", seed, t_bound=3)
    stage = solver_for(ms, P, A)
    x, y_eq, y_box, iters, converged = StageIPM(stage).solve(P.data, q, A.data, b, lb, ub)
    assert converged and 3 < iters < 50
    Pf = (P + sp.triu(P, 1).T).tocsc()
    ref = qpsolvers.solve_problem(
        qpsolvers.Problem(Pf, q, A=A, b=b, lb=lb, ub=ub), solver="clarabel", tol_gap_abs=1e-12,
        tol_gap_rel=1e-12, tol_feas=1e-12,
    )  # fmt: skip
    assert ref.found and close(x, ref.x, 1e-6)
    assert np.max(np.abs(Pf @ x + q + A.T @ y_eq + y_box)) < 1e-6 * (1 + np.max(np.abs(q)))
    # the OSQP backend with no warm start: the interior point, then the Riccati polish, and
    # ADMM never runs; the same QP with the interior point off goes through ADMM
    runs = {}
    for ipm in ("auto", False):
        backend = make_backend("osqp", stage_ipm=ipm)
        backend.setup(P, q, A, b, lb, ub, stages=stage_layout(ms)[0])
        runs[ipm] = backend.solve()
    fast, ref_admm = runs["auto"], runs[False]
    assert fast.path == "ipm+riccati" and fast.info["ipm_iterations"] == fast.iterations > 0
    assert ref_admm.path == "osqp+riccati" and ref_admm.info["admm_iterations"] > 0
    assert close(fast.x, ref_admm.x) and close(fast.y_box, ref_admm.y_box)
    fixed = fast.y_box != 0
    xr, _, _ = kkt_solve(P, q, A, b, fixed, np.where(fast.y_box > 0, ub, lb))
    assert close(fast.x, xr)


def test_stage_ipm_setting_is_checked() -> None:
    with pytest.raises(ValueError, match="stage_ipm"):
        make_backend("osqp", stage_ipm="yes")


@needs_cc
@pytest.mark.parametrize("name", ["min-time", "energy-time"])
def test_free_time_sqp_on_the_stage_path_equals_the_general_path(name) -> None:
    """The SQP's iterates do not depend on the QP path: the Riccati with the interior-point
    cold start against the band LU with ADMM, (20) and (22) with Heun, N = 40; one solve from
    the default guess (for (20) without the polish and the swings of arm_sqp.sqp.min_time,
    whose swings' first QPs are infeasible and go to the elastic mode)."""
    ocp = make_ocp(name, Arm.from_urdf(), integrator="heun", N=40)
    paths = []
    one = dict(min_time_smoothing=0.0, min_time_swings=0.0)
    fast = SQPSolver(ocp, SQPOptions(**one))
    solve = fast.backend.solve

    def spy(*a, **k):
        res = solve(*a, **k)
        paths.append(res.path)
        return res

    fast.backend.solve = spy
    res = fast.solve()
    ref = SQPSolver(ocp, SQPOptions(qp_settings={"stage_path": False}, **one)).solve()
    assert res.converged and ref.converged and res.iterations == ref.iterations
    assert abs(res.objective - ref.objective) <= 1e-8 * abs(ref.objective)
    assert close(res.z, ref.z, 1e-6)
    assert paths and all("riccati" in p or p == "ipm" for p in paths)
    assert not any(p.startswith("osqp") for p in paths)  # ADMM never ran


@needs_cc
@pytest.mark.parametrize("name", ["min-time", "terminal-constraint"])
@pytest.mark.parametrize("bounds", [False, True])
def test_newton_polish_of_an_indefinite_hessian_on_the_riccati(name, bounds) -> None:
    """``polish_with`` (the SQP's Newton step of the unconvexified Hessian) on a QP with a
    stage whose input block is indefinite: the Riccati with LU-factorised blocks gives the
    KKT point of the band LU and of the sparse KKT solve on the same active set."""
    ms, P, q, A, b, lb, ub = random_stage_qp(LagrangianArm.exact(), name, 25, 8, indefinite=True)
    if bounds:
        x_ref = ActiveSetRefiner(P, A).refine(P.data, q, A.data, b, lb, ub, 0 * q, 0 * q)[0]
        lb, ub = box_from(ms, x_ref, 0.97)
        lb[ms.iu[ms.N // 2]], ub[ms.iu[ms.N // 2]] = -np.inf, np.inf  # (keep it indefinite)
    backend = make_backend("osqp")
    backend.setup(P, q, A, b, lb, ub, stages=stage_layout(ms)[0])
    seen = []
    backend._band_lu = lambda: seen.append(1)  # the band LU must not be needed
    out = backend.polish_with(P.data, q, 0 * q, 0 * q)
    assert out is not None and not seen
    x, y_eq, y_box, _ = out
    fixed = y_box != 0
    assert fixed.any() == bounds
    xr, yr, ybr = kkt_solve(P, q, A, b, fixed, np.where(y_box > 0, ub, lb))
    assert close(x, xr) and close(y_eq, yr) and close(y_box, ybr)
    band = ActiveSetRefiner(P, A).refine(P.data, q, A.data, b, lb, ub, 0 * q, 0 * q)
    assert band is not None and close(x, band[0]) and close(y_box, band[2])


@needs_cc
def test_a_bound_on_every_copy_of_t_fixes_one_copy() -> None:
    """A warm start with every ``T_k`` at its bound: the Riccati fixes the first copy only
    (fixing two tied copies would be singular), and the result is the KKT point; the band LU's
    guess (every copy) fails, and so does the Riccati's with ``tie_copies=False``."""
    ms, P, q, A, b, lb, ub = free_time_qp("min-time", 0, t_bound="all")
    solver = solver_for(ms, P, A, max_steps=60)
    x, y_eq, y_box, _ = solver.refine(P.data, q, A.data, b, lb, ub, 0 * q, 0 * q)
    assert np.all(y_box[ms.iT] != 0)  # spread over every copy
    out = solver.refine(P.data, q, A.data, b, lb, ub, x, y_box)
    assert out is not None and out[3] == 1  # the warm start's active set, no correction
    assert close(out[0], x) and close(out[1], y_eq) and close(out[2], y_box)
    assert solver.refine(P.data, q, A.data, b, lb, ub, x, y_box, tie_copies=False) is None
    assert ActiveSetRefiner(P, A).refine(P.data, q, A.data, b, lb, ub, x, y_box) is None


@needs_cc
@pytest.mark.parametrize("name, bounds", [("min-time", (2.5, 10.0)), ("energy-time", (0.1, 3.0))])
def test_sqp_with_t_f_at_its_bound(name, bounds) -> None:
    """t_f ends at a bound of ``tf_bounds`` (every copy of T active): the stage-wise path
    converges to the general path's objective (there the polish cannot fix every copy either,
    and ADMM's solution is taken unpolished)."""
    kw = dict(w_T=1e3) if name == "energy-time" else {}
    ocp = make_ocp(name, Arm.from_urdf(), integrator="heun", N=40, tf_bounds=bounds, **kw)
    # (one start: the paths are compared on the same iterates' QPs)
    res = SQPSolver(ocp, SQPOptions(initial_guess="rollout")).solve()
    ref = SQPSolver(
        ocp, SQPOptions(initial_guess="rollout", qp_settings={"stage_path": False})
    ).solve()
    assert res.converged and ref.converged
    assert abs(res.t_final - bounds[0 if name == "min-time" else 1]) < 1e-9
    assert abs(res.objective - ref.objective) <= 1e-7 * abs(ref.objective)
