"""The compiled stage-wise (Riccati) QP path against independent solves, and its fallbacks."""

from __future__ import annotations

import numpy as np
import pytest
import qpsolvers
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from arm_sqp import Arm, LagrangianArm
from arm_sqp.model.robots import load_robot
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
from arm_sqp.mpc.rti import RTIOptions
from arm_sqp.ocp import make_ocp
from arm_sqp.ocp.transcription import MultipleShooting
from arm_sqp.qp import make_backend, riccati_kernel
from arm_sqp.qp import riccati as ric
from arm_sqp.qp.active_set import ActiveSetRefiner
from arm_sqp.qp.riccati import RiccatiSolver, stage_layout
from arm_sqp.sqp import SQPOptions, SQPSolver

needs_cc = pytest.mark.skipif(
    ric.load_library(4, 2)[0] is None, reason="no C compiler: the stage-wise path is off"
)


def random_stage_qp(model, name: str, N: int, seed: int, indefinite: bool = False):
    """A random QP in the multiple-shooting pattern of ``name``: SPD stage blocks (one
    indefinite block if asked), dynamics near the identity, unbounded."""
    rng = np.random.default_rng(seed)
    nx = model.nx
    ends = {}  # the report's start and goal, or mid-range at rest for other arms
    if nx != 4:
        mid = np.concatenate(
            [0.5 * (model.position_lower + model.position_upper), 0 * rng.random(nx // 2)]
        )
        ends = {"x0": mid, "x_goal": mid}
    free = name in ("min-time", "energy-time")
    grid = dict(integrator="heun", N=N) if free else dict(integrator="rk4", N=N, h=0.1)
    ocp = make_ocp(name, model, **grid, **ends)
    ms = MultipleShooting(ocp)
    nx, na = ms.nx, ms.na
    Px = random_values(ms, rng, indefinite, free)
    P, A = ms.P.copy(), ms.A.copy()
    P.data, A.data = Px, ms._A_vals[ms._A_perm].copy()
    q, b = rng.standard_normal(ms.nz), rng.standard_normal(ms.neq)
    if free:  # T_{k+1} = T_k holds exactly in every SQP subproblem (the rows are linear)
        b[nx + np.arange(N) * na + nx] = 0.0
    lb, ub = np.full(ms.nz, -np.inf), np.full(ms.nz, np.inf)
    return ms, P, q, A, b, lb, ub


def random_values(ms, rng, indefinite: bool = False, free: bool = False) -> np.ndarray:
    """Random SPD stage blocks (one indefinite input block if asked) and dynamics near the
    identity written into ``ms``'s Jacobian values; returns the Hessian's values."""
    N, nx, nu, nb, na = ms.N, ms.nx, ms.nu, ms.nb, ms.na
    Hs = np.empty((N, nb, nb))
    for k in range(N):
        M = rng.standard_normal((nb, nb))
        Hs[k] = M @ M.T + 0.1 * np.eye(nb)
    if indefinite:
        Hs[N // 2, na:, na:] = -50.0 * np.eye(nu)
    M = rng.standard_normal((na, na))
    Px = ms.hessian_values(Hs, M @ M.T + 0.1 * np.eye(na))
    ms._write_jac(
        np.eye(nx) + 0.1 * rng.standard_normal((N, nx, nx)),
        0.3 * rng.standard_normal((N, nx, nu)),
        0.3 * rng.standard_normal((N, nx)) if free else None,
    )
    return Px


def box_from(ms, x, frac: float):
    """A box that cuts the largest ``1 - frac`` of ``|x|`` (x_0 left free)."""
    box = np.quantile(np.abs(x[ms.nx :]), frac)
    lb, ub = np.full(ms.nz, -box), np.full(ms.nz, box)
    lb[ms.ix[0]], ub[ms.ix[0]] = -np.inf, np.inf
    return lb, ub


def kkt_solve(P, q, A, b, fixed: np.ndarray, value: np.ndarray):
    """Sparse LU of the KKT system with the ``fixed`` variables at ``value`` (independent of
    both the Riccati and the band LU)."""
    n, m = P.shape[0], A.shape[0]
    Pf = (P + sp.triu(P, 1).T).tocsc()
    free = ~fixed
    E = sp.identity(n, format="csr")[np.flatnonzero(fixed)]
    K = sp.bmat([[Pf, A.T, E.T], [A, None, None], [E, None, None]], format="csc")
    sol = spla.spsolve(K, np.concatenate([-q, b, value[fixed]]))
    x, y_eq, mu = sol[:n], sol[n : n + m], sol[n + m :]
    y_box = np.zeros(n)
    y_box[fixed] = mu
    assert np.all(free | fixed)
    return x, y_eq, y_box


def clarabel_solution(P, q, A, b, lb, ub):
    """The QP (``P`` upper triangle) solved by Clarabel to 1e-12 (an interior point,
    independent of the active-set polishes)."""
    Pf = (P + sp.triu(P, 1).T).tocsc()
    return qpsolvers.solve_problem(
        qpsolvers.Problem(Pf, q, A=A, b=b, lb=lb, ub=ub),
        solver="clarabel",
        tol_gap_abs=1e-12,
        tol_gap_rel=1e-12,
        tol_feas=1e-12,
    )


def solver_for(ms, P, A, **kw) -> RiccatiSolver:
    layout, why = stage_layout(ms)
    solver, why = RiccatiSolver.create(P, A, layout, **kw)
    assert solver is not None, why
    return solver


def close(a, b, tol=1e-10) -> bool:
    return float(np.max(np.abs(a - b))) <= tol * (1.0 + float(np.max(np.abs(b))))


@needs_cc
@pytest.mark.parametrize("name", ["terminal-penalty", "terminal-constraint"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_riccati_equals_the_sparse_kkt_solve_without_bounds(name, seed) -> None:
    ms, P, q, A, b, lb, ub = random_stage_qp(LagrangianArm.exact(), name, 25, seed)
    solver = solver_for(ms, P, A)
    x, y_eq, y_box, steps = solver.refine(P.data, q, A.data, b, lb, ub, np.zeros(ms.nz), 0 * q)
    xr, yr, _ = kkt_solve(P, q, A, b, np.zeros(ms.nz, bool), np.zeros(ms.nz))
    assert steps == 1 and not np.any(y_box)
    assert close(x, xr) and close(y_eq, yr)


@needs_cc
@pytest.mark.parametrize("name", ["terminal-penalty", "terminal-constraint"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_riccati_with_active_bounds_equals_kkt_band_lu_and_clarabel(name, seed) -> None:
    ms, P, q, A, b, lb, ub = random_stage_qp(LagrangianArm.exact(), name, 25, seed)
    solver = solver_for(ms, P, A, max_steps=60)
    x_free = solver.refine(P.data, q, A.data, b, lb, ub, np.zeros(ms.nz), 0 * q)[0]
    lb, ub = box_from(ms, x_free, 0.95)
    out = solver.refine(P.data, q, A.data, b, lb, ub, np.zeros(ms.nz), 0 * q)
    assert out is not None, solver.last_failure
    x, y_eq, y_box, steps = out
    fixed = y_box != 0
    n_states = int(np.count_nonzero(fixed[ms.ix[1:]]))
    n_inputs = int(np.count_nonzero(fixed[ms.iu]))
    assert n_states > 0 and n_inputs > 0  # both kinds of bound are active
    # the sparse KKT solve on the same active set
    xr, yr, ybr = kkt_solve(P, q, A, b, fixed, np.where(y_box > 0, ub, lb))
    assert close(x, xr) and close(y_eq, yr) and close(y_box, ybr)
    # the band LU takes the same corrections to the same point
    band = ActiveSetRefiner(P, A, max_steps=60)
    xb, yb, ybb, steps_b = band.refine(P.data, q, A.data, b, lb, ub, np.zeros(ms.nz), 0 * q)
    assert steps == steps_b and close(x, xb) and close(y_box, ybb)
    # an independent QP solver (interior point) finds the same minimiser
    ref = clarabel_solution(P, q, A, b, lb, ub)
    assert ref.found and close(x, ref.x, 1e-7)


class _Kernel:
    """The loaded kernel with ``rc_refactor`` replaced (``full``: by ``rc_factor``) and the
    bound each correction changed recorded (read from the workspace before the call)."""

    def __init__(self, lib, ws, full: bool):
        self._lib, self._ws, self._full, self.changed = lib, ws, full, []

    def __getattr__(self, name):
        return getattr(self._lib, name)

    def rc_refactor(self, ref):
        self.changed.append(self._ws.changed)
        return (self._lib.rc_factor if self._full else self._lib.rc_refactor)(ref)


@needs_cc
@pytest.mark.parametrize("name", ["terminal-penalty", "terminal-constraint", "min-time"])
@pytest.mark.parametrize("seed", [0, 1])
def test_refactor_after_a_correction_equals_the_full_factorisation(name, seed) -> None:
    """rc_refactor (after a state-bound correction only the Schur complement rebuilt, after
    an input-bound one the recursion from that stage down) takes the same corrections to
    the same point, bit for bit, as rc_factor after every one."""
    ms, P, q, A, b, lb, ub = random_stage_qp(LagrangianArm.exact(), name, 25, seed)
    outs, kernels = [], []
    for full in (False, True):
        solver = solver_for(ms, P, A, max_steps=60)
        x_free = solver.refine(P.data, q, A.data, b, lb, ub, np.zeros(ms.nz), 0 * q)[0]
        box_lb, box_ub = box_from(ms, x_free, 0.95)
        solver.lib = kernel = _Kernel(solver.lib, solver._ws, full)
        outs.append(solver.refine(P.data, q, A.data, b, box_lb, box_ub, 0 * q, 0 * q))
        kernels.append(kernel)
    assert outs[0] is not None and outs[1] is not None, solver.last_failure
    assert outs[0][3] == outs[1][3] > 2
    for a, c in zip(outs[0][:3], outs[1][:3], strict=True):
        assert np.array_equal(a, c)
    nb, nx = ms.nx + ms.nu, ms.nx
    states = [j for j in kernels[0].changed if j >= nb and j % nb < nx]
    assert states and len(states) < len(kernels[0].changed)  # both kinds of correction ran


@needs_cc
def test_riccati_for_a_seven_dof_arm() -> None:
    """The kernel is compiled per (nx, nu): the panda's 14 states and 7 inputs."""
    ms, P, q, A, b, lb, ub = random_stage_qp(load_robot("panda"), "terminal-penalty", 10, 4)
    solver = solver_for(ms, P, A, max_steps=60)
    x_free = solver.refine(P.data, q, A.data, b, lb, ub, np.zeros(ms.nz), 0 * q)[0]
    xr, yr, _ = kkt_solve(P, q, A, b, np.zeros(ms.nz, bool), np.zeros(ms.nz))
    assert close(x_free, xr)
    lb, ub = box_from(ms, x_free, 0.97)
    x, y_eq, y_box, _ = solver.refine(P.data, q, A.data, b, lb, ub, np.zeros(ms.nz), 0 * q)
    fixed = y_box != 0
    xr, yr, ybr = kkt_solve(P, q, A, b, fixed, np.where(y_box > 0, ub, lb))
    assert fixed.any() and close(x, xr) and close(y_eq, yr) and close(y_box, ybr)


@needs_cc
def test_repeated_prepared_solves_agree() -> None:
    ms, P, q, A, b, lb, ub = random_stage_qp(LagrangianArm.exact(), "terminal-penalty", 25, 5)
    solver = solver_for(ms, P, A)
    x0 = solver.refine(P.data, q, A.data, b, lb, ub, np.zeros(ms.nz), 0 * q)[0]
    lb, ub = box_from(ms, x0, 0.97)
    x, _, y_box, _ = solver.refine(P.data, q, A.data, b, lb, ub, np.zeros(ms.nz), 0 * q)
    outs = []
    for _ in range(3):
        assert solver.prepare(P.data, A.data, x, y_box, lb, ub)
        outs.append(solver.solve_prepared(q, b, lb, ub))
    assert all(o[3] == 1 for o in outs)  # the prepared active set is right: one solve
    assert all(np.array_equal(o[0], outs[0][0]) for o in outs)


@needs_cc
def test_indefinite_stage_falls_back_to_the_band_lu_with_a_reason() -> None:
    ms, P, q, A, b, lb, ub = random_stage_qp(
        LagrangianArm.exact(), "terminal-penalty", 25, 6, indefinite=True
    )
    backend = make_backend("osqp")
    backend.setup(P, q, A, b, lb, ub, stages=stage_layout(ms)[0])
    assert backend.polish_with(P.data, q, np.zeros(ms.nz), 0 * q) is not None
    res = backend.solve(np.zeros(ms.nz), np.zeros(ms.neq), np.zeros(ms.nz))
    assert res.path == "band-lu"
    assert "not positive definite" in res.fallback_reason
    xr, _, _ = kkt_solve(P, q, A, b, np.zeros(ms.nz, bool), np.zeros(ms.nz))
    assert close(res.x, xr)


@needs_cc
def test_sqp_on_the_stage_path_equals_the_general_path() -> None:
    """OCP (16), RK4, N = 60 on the Pinocchio arm: same iterates, and every QP solved on the
    stage-wise path says so."""
    ocp = make_ocp("terminal-penalty", Arm.from_urdf(), integrator="rk4", N=60, h=0.05)
    paths = []
    fast = SQPSolver(ocp, SQPOptions())
    solve = fast.backend.solve

    def spy(*a, **k):
        res = solve(*a, **k)
        paths.append((res.path, res.fallback_reason))
        return res

    fast.backend.solve = spy
    res = fast.solve()
    ref = SQPSolver(ocp, SQPOptions(qp_settings={"stage_path": False})).solve()
    assert res.converged and ref.converged and res.iterations == ref.iterations
    assert close(res.z, ref.z, 1e-8) and abs(res.objective - ref.objective) < 1e-8 * ref.objective
    # every QP was finished by the Riccati; where ADMM had to run first, the result says why
    assert all(p.endswith("riccati") and (p == "riccati") == (not why) for p, why in paths)
    assert sum(p == "riccati" for p, _ in paths) >= len(paths) - 1


@needs_cc
def test_rti_inputs_equal_across_paths_on_the_nominal_loop() -> None:
    """The report's nominal loop (Pinocchio arm, N = 60, h = 0.05 s, sample 0.1 s): the Riccati
    feedback gives the inputs of the band-LU path to 1e-8, and every sample used it."""
    arm = Arm.from_urdf()
    runs = {}
    for stage in (True, False):
        cfg = ClosedLoopConfig(rti=RTIOptions(qp_settings={"stage_path": stage}))
        runs[stage] = run_closed_loop(cfg, arm)
    fast, ref = runs[True], runs[False]
    assert fast.converged and ref.converged and fast.samples_run == ref.samples_run
    assert np.max(np.abs(fast.U - ref.U)) < 1e-8
    assert not any(fast.fallback)


def test_no_compiler_falls_back_and_says_why(monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    monkeypatch.setenv("ARM_SQP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(riccati_kernel, "_LIBS", {})
    monkeypatch.setattr(riccati_kernel, "_LIB_ERROR", "")
    monkeypatch.setattr(riccati_kernel, "_WARNED", set())
    ms, P, q, A, b, lb, ub = random_stage_qp(LagrangianArm.exact(), "terminal-penalty", 10, 7)
    backend = make_backend("osqp")
    with pytest.warns(RuntimeWarning, match="no-such-cc") as caught:
        backend.setup(P, q, A, b, lb, ub, stages=stage_layout(ms)[0])
        make_backend("osqp").setup(P, q, A, b, lb, ub, stages=stage_layout(ms)[0])
    assert len([w for w in caught if "no-such-cc" in str(w.message)]) == 1  # said once
    res = backend.solve(np.zeros(ms.nz), np.zeros(ms.neq), np.zeros(ms.nz))
    assert res.status == "solved" and res.path == "band-lu"
    assert "no compiled stage-wise QP path" in res.fallback_reason
    assert "no-such-cc" in res.fallback_reason
    xr, _, _ = kkt_solve(P, q, A, b, np.zeros(ms.nz, bool), np.zeros(ms.nz))
    assert close(res.x, xr)


def _shifted_rti_controller():
    """The report's RTI controller after its first sample and shift (the hot path ready)."""
    from arm_sqp.mpc.closed_loop import controller_ocp
    from arm_sqp.mpc.rti import RTIController

    arm = Arm.from_urdf()
    cfg = ClosedLoopConfig.for_model(arm)
    ctrl = RTIController(controller_ocp(cfg, arm), RTIOptions(), sample_time=cfg.sample_time)
    ctrl.initialize(np.asarray(cfg.x0))
    ctrl.feedback(np.asarray(cfg.x0))
    ctrl.shift()
    return ctrl


@needs_cc
def test_rti_hot_path_loads_the_same_qp_as_the_general_assembly() -> None:
    """The one-call preparation writes the A values and right-hand sides that
    Subproblem.values computes, and factorises for the same active set."""
    ctrl = _shifted_rti_controller()
    sub, backend = ctrl.subproblem, ctrl.subproblem.backend
    assert sub.gauss_newton_hot_path
    z, y_box = ctrl.z.copy(), ctrl.y_box.copy()
    assert sub.prepare_gauss_newton(z, y_box)
    A_hot, b_hot, q_hot = backend.A_eq.data.copy(), backend.b_eq.copy(), backend.q.copy()
    x_hot = backend.solve_prepared().x
    sub.load(z, ctrl.ms.linearize(z))
    assert sub.prepare(z, y_box)
    assert close(A_hot, backend.A_eq.data, 1e-14)
    nx = ctrl.ms.nx
    assert close(b_hot[nx:], backend.b_eq[nx:], 1e-12)
    assert close(q_hot, backend.q, 1e-12)  # the Gauss-Newton gradient is constant
    assert close(x_hot, backend.solve_prepared().x, 1e-10)


@needs_cc
def test_rti_hot_path_repeated_at_new_iterates_matches_the_general_assembly() -> None:
    """The cached call of prepare_dynamics (the same arrays again, refreshed in place) gives,
    iterate after iterate, the QP and solution of the general assembly."""
    ctrl = _shifted_rti_controller()
    sub, backend = ctrl.subproblem, ctrl.subproblem.backend
    rng = np.random.default_rng(5)
    z0, y_box = ctrl.z.copy(), ctrl.y_box.copy()
    for trial in range(3):
        z = z0 + 1e-3 * trial * rng.standard_normal(z0.shape)
        cached = backend._stage._hot_prepare
        assert sub.prepare_gauss_newton(z, y_box)
        if trial:  # the second call on: the same arrays, the cached call (not rebuilt)
            assert cached is not None and backend._stage._hot_prepare is cached
        A_hot, x_hot = backend.A_eq.data.copy(), backend.solve_prepared().x
        sub.load(z, ctrl.ms.linearize(z))
        assert sub.prepare(z, y_box)
        assert close(A_hot, backend.A_eq.data, 1e-14)
        assert close(x_hot, backend.solve_prepared().x, 1e-10)
