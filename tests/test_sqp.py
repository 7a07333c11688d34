"""The SQP solver against an independent CasADi + IPOPT peer, and its building blocks.

* Objectives of the report's four OCPs equal IPOPT's on the same discretisation to 1e-6
  (relative): the SQP runs on the Pinocchio model of the packaged URDF, the peer on the
  closed form (eq. 8) with the exact parameters that the URDF reproduces.
* Derivatives of the transcription (constraint Jacobian in its fixed sparsity pattern,
  objective gradient, constraint Hessian blocks) against central finite differences, for fixed
  and free final time, both models and every integrator.
* Every QP backend available here reaches the IPOPT objective on OCP (16).
* The result object, the fixed sparsity pattern (one OSQP ``setup`` per solve) and the
  reporting of failed solves.

IPOPT relaxes variable bounds by ``bound_relax_factor = 1e-8`` by default, which lets it
exceed the velocity bound by ~5e-8 rad/s and lowers (16)'s objective by ~1.4e-8 relative.
The peer is therefore built with ``bound_relax_factor = 0`` so that both solvers solve exactly
the same problem.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

pytest.importorskip("casadi")

from arm_sqp import Arm, LagrangianArm  # noqa: E402
from arm_sqp.ocp import REPORT_GOAL, REPORT_X0, make_ocp  # noqa: E402
from arm_sqp.ocp.transcription import MultipleShooting  # noqa: E402
from arm_sqp.qp import available_backends  # noqa: E402
from arm_sqp.sqp import SQP_STATUSES, SQPOptions, SQPSolver  # noqa: E402
from casadi_peer import EXACT_PARAMS, CasadiOCP  # noqa: E402
from fd import central_difference  # noqa: E402

REL_TOL = 1e-6  # objective agreement with IPOPT (relative)
VIOLATION_TOL = 1e-8  # largest equality or bound violation of a converged SQP solution
TIMING_KEYS = ("linearize", "hessian", "qp_update", "qp_solve", "line_search", "total")


def rel_diff(a: float, b: float) -> float:
    return abs(a - b) / max(1.0, abs(b))


# ------------------------------------------------------------------------------------------
# fixtures: models and the IPOPT peer (each CasadiOCP built once per module)
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def arm() -> Arm:
    return Arm.from_urdf()


@pytest.fixture(scope="module")
def closed_form() -> LagrangianArm:
    return LagrangianArm.exact()


@pytest.fixture(scope="module")
def peer():
    """``peer(kind, integrator, N, h)`` -> the prebuilt :class:`CasadiOCP` (cached)."""
    cache: dict[tuple, CasadiOCP] = {}

    def get(kind: str, integrator: str, N: int, h: float | None = None) -> CasadiOCP:
        key = (kind, integrator, N, h)
        if key not in cache:
            cache[key] = CasadiOCP(
                kind,
                integrator=integrator,
                N=N,
                h=0.05 if h is None else h,
                params=EXACT_PARAMS,
                x_goal=REPORT_GOAL,
                ipopt_options={"bound_relax_factor": 0.0},
            )
        return cache[key]

    return get


@pytest.fixture(scope="module")
def ipopt(peer):
    """``ipopt(kind, integrator, N, h, tf_init)`` -> IPOPT's result from the default guess."""
    cache: dict[tuple, object] = {}

    def get(kind, integrator, N, h=None, tf_init=3.0):
        key = (kind, integrator, N, h, tf_init)
        if key not in cache:
            res = peer(kind, integrator, N, h).solve(REPORT_X0, tf_init=tf_init)
            assert res.success, f"IPOPT failed on {key}: {res.status}"
            cache[key] = res
        return cache[key]

    return get


def report_ocp(kind: str, model, integrator: str, N: int, h: float | None = None, **kw):
    opts = dict(integrator=integrator, N=N, x0=REPORT_X0, x_goal=REPORT_GOAL, **kw)
    if h is not None:
        opts["h"] = h
    return make_ocp(kind, model, **opts)


def assert_converged(res) -> None:
    assert res.status == "converged", f"{res.status}: {res.message}; residuals {res.residuals}"
    assert res.max_constraint_violation < VIOLATION_TOL


# ------------------------------------------------------------------------------------------
# the report's OCPs against IPOPT (default backend, OSQP)
# ------------------------------------------------------------------------------------------
FIXED_TIME_CASES = [
    pytest.param(kind, integ, N, h, id=f"{kind}-{integ}-h{h}")
    for kind in ("terminal-constraint", "terminal-penalty")
    for integ in ("heun", "rk4")
    for N, h in ((60, 0.05), (30, 0.10))
]


@pytest.mark.parametrize(("kind", "integrator", "N", "h"), FIXED_TIME_CASES)
def test_fixed_time_ocp_matches_ipopt(arm, ipopt, kind, integrator, N, h) -> None:
    """OCPs (12) and (16): SQP objective equals IPOPT's on the same discretisation."""
    ocp = report_ocp(kind, arm, integrator, N, h)
    res = SQPSolver(ocp, SQPOptions()).solve()
    ref = ipopt(kind, integrator, N, h)
    assert_converged(res)
    assert res.t_final == pytest.approx(N * h, rel=1e-15)
    assert rel_diff(res.objective, ref.objective) < REL_TOL, (res.objective, ref.objective)
    if kind == "terminal-constraint":
        np.testing.assert_allclose(res.X[-1], REPORT_GOAL, atol=VIOLATION_TOL)


def test_min_time_ocp_matches_ipopt(arm, ipopt) -> None:
    """OCP (20), Heun, N = 100: the same minimum time as IPOPT from the same default guess."""
    ocp = report_ocp("min-time", arm, "heun", 100)
    res = SQPSolver(ocp, SQPOptions()).solve()
    ref = ipopt("min-time", "heun", 100, tf_init=ocp.tf_guess)
    assert_converged(res)
    assert res.objective == pytest.approx(res.t_final, rel=1e-14)  # objective is t_f itself
    assert rel_diff(res.t_final, ref.t_final) < REL_TOL, (res.t_final, ref.t_final)
    np.testing.assert_allclose(res.X[-1], REPORT_GOAL, atol=VIOLATION_TOL)


def test_energy_time_ocp_matches_best_ipopt(arm, peer, ipopt) -> None:
    """OCP (22), Heun, N = 100: the SQP reaches the best of several IPOPT starts.

    (22) is non-convex (gravity and the inertia matrix are trigonometric in q, and t_f scales
    every interval), and it has several local minima that differ in how long the arm takes:
    from the default guess with ``tf_init = 3`` s IPOPT's barrier path ends in a minimum with
    a longer final time (about 5.2 s) and an objective about 17 % higher than the one it finds
    from ``tf_init = 2`` s (t_f about 4.56 s).  The SQP's merit line search, started from the
    same default guess (``tf_guess = 3`` s), ends in the better one.  So: its objective must
    equal the best IPOPT value over the starts (2 s, 3 s, and a warm start from the SQP's own
    solution, where IPOPT should stay if the SQP point is a minimum of the independent NLP)
    and must not be worse than IPOPT from the same default guess.
    """
    ocp = report_ocp("energy-time", arm, "heun", 100)
    res = SQPSolver(ocp, SQPOptions()).solve()
    assert_converged(res)
    same_guess = ipopt("energy-time", "heun", 100, tf_init=ocp.tf_guess)
    other = ipopt("energy-time", "heun", 100, tf_init=2.0)
    warm = peer("energy-time", "heun", 100).solve(REPORT_X0, res.X, res.U, tf_init=res.t_final)
    candidates = [r.objective for r in (same_guess, other, warm) if r.success]
    best = min(candidates)
    assert rel_diff(res.objective, best) < REL_TOL, (res.objective, candidates)
    assert res.objective <= same_guess.objective * (1 + REL_TOL), (res.objective, candidates)
    np.testing.assert_allclose(res.X[-1], REPORT_GOAL, atol=VIOLATION_TOL)


# ------------------------------------------------------------------------------------------
# every QP backend on OCP (16), Heun, N = 30
# ------------------------------------------------------------------------------------------
# Settings handed to backends whose (arm_sqp) defaults stop short on (16), whose P = 1e8 makes
# the QP badly conditioned.  The SQP tolerances themselves stay the defaults for every backend.
BACKEND_QP_SETTINGS: dict[str, dict] = {
    # ProxQP cannot reach eps_abs <= 1e-8 on the first subproblems of (16): it returns "not
    # found" after ~0.7 s (qpsolvers' found = False) and the SQP stops with "qp_failed".  With
    # 1e-7 it solves them, and the backend's active-set polish makes the step exact.
    "proxqp": dict(eps_abs=1e-7),
}


@pytest.mark.parametrize("backend", available_backends())
def test_every_backend_reaches_ipopt_on_terminal_penalty(arm, ipopt, backend) -> None:
    ocp = report_ocp("terminal-penalty", arm, "heun", 30, 0.10)
    opts = SQPOptions(qp_solver=backend, qp_settings=BACKEND_QP_SETTINGS.get(backend, {}))
    res = SQPSolver(ocp, opts).solve()
    ref = ipopt("terminal-penalty", "heun", 30, 0.10)
    assert_converged(res)
    assert rel_diff(res.objective, ref.objective) < REL_TOL, (res.objective, ref.objective)


def test_osqp_is_a_backend_and_the_default() -> None:
    names = available_backends()
    assert names[0] == "osqp"
    assert SQPOptions().qp_solver == "osqp"
    assert len(set(names)) == len(names)


# ------------------------------------------------------------------------------------------
# derivatives of the transcription against central finite differences
# ------------------------------------------------------------------------------------------
MODELS = ("pinocchio", "closed-form")
SCHEMES = [("euler", 1), ("heun", 1), ("rk4", 1), ("rk4", 2)]


def small_ms(model, kind: str, integrator: str, substeps: int, N: int = 4) -> MultipleShooting:
    kw = dict(integrator=integrator, substeps=substeps, N=N)
    if kind in ("terminal-constraint", "terminal-penalty"):
        kw["h"] = 0.07
    return MultipleShooting(make_ocp(kind, model, **kw))


def random_z(ms: MultipleShooting, seed: int) -> np.ndarray:
    """States, inputs and (distinct) t_f copies well inside the bounds."""
    rng = np.random.default_rng(seed)
    z = np.empty(ms.nz)
    n = ms.N + 1
    z[ms.ix] = np.hstack([rng.uniform(-np.pi, np.pi, (n, 2)), rng.uniform(-4.0, 4.0, (n, 2))])
    z[ms.iu] = rng.uniform(-900.0, 900.0, (ms.N, ms.nu))
    if ms.free_time:
        z[ms.iT] = rng.uniform(1.5, 4.0, n)
    return z


def jacobian_matrix(ms: MultipleShooting, z: np.ndarray) -> np.ndarray:
    A = ms.A.copy()
    A.data = ms.linearize(z).jac_values
    return A.toarray()


@pytest.fixture(params=MODELS)
def model(request, arm, closed_form):
    return arm if request.param == "pinocchio" else closed_form


@pytest.mark.parametrize("kind", ["terminal-constraint", "energy-time"], ids=["fixed", "free"])
@pytest.mark.parametrize(("integrator", "substeps"), SCHEMES)
def test_constraint_jacobian_matches_finite_differences(model, kind, integrator, substeps):
    ms = small_ms(model, kind, integrator, substeps)
    z = random_z(ms, seed=1)
    J = jacobian_matrix(ms, z)
    J_fd = central_difference(ms.constraints, z, relative=True)
    assert J.shape == (ms.neq, ms.nz)
    # the pattern holds every non-zero (entries outside it would show up as a mismatch)
    np.testing.assert_allclose(J, J_fd, rtol=0, atol=1e-6 * max(1.0, np.abs(J_fd).max()))
    assert np.abs(J - J_fd).max() < 1e-6 * np.abs(J_fd).max()
    # and the rows/cols of the pattern are those of the returned values
    A = ms.A.copy()
    A.data = ms.linearize(z).jac_values
    assert A.nnz == ms.A.nnz
    assert np.all(A.indptr == ms.A.indptr) and np.all(A.indices == ms.A.indices)


@pytest.mark.parametrize("kind", ["terminal-constraint", "terminal-penalty", "energy-time"])
def test_gradient_matches_finite_differences(arm, kind) -> None:
    ms = small_ms(arm, kind, "rk4", 1)
    z = random_z(ms, seed=2)
    g = ms.gradient(z)
    # the objective is quadratic: central differences are exact up to rounding
    g_fd = central_difference(lambda v: np.array([ms.objective(v)]), z, 1e-4, relative=True)[0]
    np.testing.assert_allclose(g, g_fd, rtol=1e-7, atol=1e-7 * np.abs(g_fd).max())
    lin = ms.linearize(z)
    np.testing.assert_array_equal(lin.gradient, g)
    assert lin.objective == ms.objective(z)


@pytest.mark.parametrize("kind", ["terminal-constraint", "energy-time"], ids=["fixed", "free"])
@pytest.mark.parametrize(("integrator", "substeps"), [("heun", 1), ("rk4", 2)])
def test_constraint_hessian_blocks_match_finite_differences(model, kind, integrator, substeps):
    """Stage blocks of ``d^2 (y' c) / dz^2`` against central differences of ``J(z)' y``."""
    ms = small_ms(model, kind, integrator, substeps)
    z = random_z(ms, seed=3)
    y = np.random.default_rng(4).standard_normal(ms.neq)
    lin = ms.linearize(z)
    Hs = ms.constraint_hessian_blocks(z, ms.continuity_multipliers(y), lin)
    assert Hs.shape == (ms.N, ms.nb, ms.nb)

    def jty(v):
        A = ms.A.copy()
        A.data = ms.linearize(v).jac_values
        return A.T @ y

    H_fd = central_difference(jty, z, 1e-5, relative=True)
    H_fd = 0.5 * (H_fd + H_fd.T)
    scale = np.abs(H_fd).max()
    H = np.zeros((ms.nz, ms.nz))
    for k in range(ms.N):
        sl = slice(k * ms.nb, (k + 1) * ms.nb)
        H[sl, sl] = Hs[k]
    # the constraint curvature is block-diagonal per stage (the final node has none)
    np.testing.assert_allclose(H, H_fd, rtol=0, atol=5e-5 * scale)
    np.testing.assert_allclose(Hs, Hs.transpose(0, 2, 1), atol=1e-12 * scale)


# ------------------------------------------------------------------------------------------
# result object, fixed sparsity pattern, failure reporting
# ------------------------------------------------------------------------------------------
def test_result_object(arm) -> None:
    ocp = report_ocp("terminal-penalty", arm, "heun", 30, 0.10)
    res = SQPSolver(ocp, SQPOptions()).solve()
    assert res.status in SQP_STATUSES and res.status == "converged" and res.converged
    assert isinstance(res.iterations, int) and res.iterations >= 1
    assert len(res.log) == res.iterations + 1
    assert [e.iteration for e in res.log] == list(range(res.iterations + 1))
    assert res.log[-1].objective == pytest.approx(res.objective, rel=1e-14)
    assert res.qp_iterations == sum(e.qp_iterations for e in res.log)
    for key in TIMING_KEYS:
        assert key in res.timings and res.timings[key] >= 0.0, (key, res.timings)
    parts = sum(res.timings[k] for k in TIMING_KEYS if k != "total")
    assert parts <= res.timings["total"] * (1 + 1e-9)
    assert set(res.residuals) >= {"primal", "stationarity", "complementarity"}
    assert res.X.shape == (ocp.N + 1, 4) and res.U.shape == (ocp.N, 2)
    np.testing.assert_allclose(res.X[0], REPORT_X0, rtol=0, atol=SQPOptions().tol_primal)
    assert res.t_final == pytest.approx(3.0)
    np.testing.assert_allclose(res.times[[0, -1]], [0.0, 3.0])
    assert np.all((ocp.u_lower <= res.U) & (ocp.u_upper >= res.U))
    summary = json.loads(json.dumps(res.summary()))
    assert summary["status"] == "converged"
    assert summary["iterations"] == res.iterations
    assert summary["objective"] == res.objective
    assert isinstance(res.message, str) and res.message


def test_max_iter_status(arm) -> None:
    ocp = report_ocp("terminal-penalty", arm, "heun", 30, 0.10)
    res = SQPSolver(ocp, SQPOptions(max_iter=1)).solve()
    assert res.status == "max_iter" and not res.converged
    assert res.iterations == 1 and len(res.log) == 2
    assert res.residuals["primal"] > SQPOptions().tol_primal  # one step does not get there
    assert "1" in res.message


@pytest.mark.parametrize("kind", ["terminal-penalty", "energy-time"])
def test_pattern_fixed_and_one_osqp_setup_per_solve(arm, monkeypatch, kind) -> None:
    """The QP pattern is built once: OSQP ``setup`` once per solve, only ``update`` after."""
    import osqp

    calls = {"setup": 0, "update": 0}
    nnz: dict[str, int] = {}
    orig_setup, orig_update = osqp.OSQP.setup, osqp.OSQP.update

    def setup(self, P, q, A, *args, **kwargs):
        calls["setup"] += 1
        nnz["P"], nnz["A"] = P.nnz, A.nnz
        return orig_setup(self, P, q, A, *args, **kwargs)

    def update(self, *args, **kwargs):
        calls["update"] += 1
        for key, name in (("Px", "P"), ("Ax", "A")):
            if kwargs.get(key) is not None:
                assert len(kwargs[key]) == nnz[name]
        return orig_update(self, *args, **kwargs)

    monkeypatch.setattr(osqp.OSQP, "setup", setup)
    monkeypatch.setattr(osqp.OSQP, "update", update)
    N = 30 if kind == "terminal-penalty" else 40
    h = 0.10 if kind == "terminal-penalty" else None
    # the general path with ADMM on every QP (on the stage-wise path, or with the warm-start
    # polish, OSQP is not even needed for (16))
    # (one start: a multi-start solve is several solves, each with its own setup)
    options = SQPOptions(
        qp_solver="osqp",
        qp_settings={"stage_path": False, "warm_polish_steps": 0},
        initial_guess="rollout",
    )
    solver = SQPSolver(report_ocp(kind, arm, "heun", N, h), options)
    ms = solver.ms
    indices, indptr = ms.A.indices.copy(), ms.A.indptr.copy()
    seen = []
    linearize = ms.linearize

    def spy(z):
        lin = linearize(z)
        seen.append((ms.A.indices.copy(), ms.A.indptr.copy(), lin.jac_values.size))
        return lin

    monkeypatch.setattr(ms, "linearize", spy)
    res = solver.solve()
    assert res.iterations >= 3, res.message  # enough iterations for the check to mean much
    assert calls["setup"] == 1
    # (``update`` may be skipped when a QP is solved without OSQP, e.g. by a warm-start polish;
    # whenever it is called, Px/Ax have the lengths fixed at setup, checked in ``update``)
    assert len(seen) >= res.iterations
    for ind, ptr, n_values in seen:
        np.testing.assert_array_equal(ind, indices)
        np.testing.assert_array_equal(ptr, indptr)
        assert n_values == ms.A.nnz
    # a second solve with the same solver reuses the OSQP object
    solver.solve(res.z)
    assert calls["setup"] <= 2


def test_unreachable_goal_under_input_bounds_is_reported(arm) -> None:
    """|tau| <= 1 Nm cannot even hold the arm against gravity (~800 Nm): not converged."""
    ocp = report_ocp(
        "terminal-constraint", arm, "heun", 30, 0.10, u_lower=[-1.0, -1.0], u_upper=[1.0, 1.0]
    )
    res = SQPSolver(ocp, SQPOptions(max_iter=30)).solve()
    assert_failure_reported(res)


@pytest.mark.parametrize("backend", available_backends())
def test_unreachable_goal_is_not_converged_with_any_backend(arm, backend) -> None:
    ocp = report_ocp(
        "terminal-constraint", arm, "heun", 30, 0.10, u_lower=[-1.0, -1.0], u_upper=[1.0, 1.0]
    )
    opts = SQPOptions(
        qp_solver=backend, qp_settings=BACKEND_QP_SETTINGS.get(backend, {}), max_iter=30
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # qpsolvers warns when a backend detects infeasibility
        res = SQPSolver(ocp, opts).solve()
    assert res.status != "converged" and res.message
    assert res.residuals["primal"] > 1e-3


def test_too_short_horizon_is_reported(arm) -> None:
    """t_f = 0.1 s while |dq| <= 3 pi / 2 rad/s needs well over 1 s to turn q1 by 6.6 rad."""
    ocp = report_ocp("terminal-constraint", arm, "heun", 10, 0.01)
    res = SQPSolver(ocp, SQPOptions(max_iter=30)).solve()
    assert_failure_reported(res)


def assert_failure_reported(res) -> None:
    assert res.status in ("infeasible", "max_iter"), (res.status, res.message)
    assert res.message
    assert set(res.residuals) >= {"primal", "stationarity", "complementarity"}
    assert all(np.isfinite(v) for v in res.residuals.values())
    assert res.residuals["primal"] > 1e-3  # the goal is visibly missed
    assert res.max_constraint_violation >= res.residuals["primal"]
    assert len(res.log) == res.iterations + 1
    json.dumps(res.summary())
