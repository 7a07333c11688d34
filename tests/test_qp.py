"""QP backends and the active-set polish on real SQP subproblems of the report's OCPs."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from arm_sqp import LagrangianArm
from arm_sqp.errors import SolverError
from arm_sqp.ocp import make_ocp
from arm_sqp.qp import OSQPBackend, available_backends, make_backend
from arm_sqp.qp.active_set import ActiveSetRefiner
from arm_sqp.sqp import SQPSolver


def _subproblem(name: str, iterations: int):
    """The scaled QP an SQP solve meets after ``iterations`` iterations, as plain data."""
    ocp = make_ocp(name, LagrangianArm.exact(), integrator="heun", N=30, h=0.1)
    solver = SQPSolver(ocp)
    if iterations:
        from arm_sqp.sqp import SQPOptions

        solver.options = SQPOptions(max_iter=iterations)
        z = solver.solve().z
    else:
        z = solver.ms.initial_guess()
    ms = solver.ms
    lin = ms.linearize(z)
    (Hs, Hf), _ = solver._hessian(z, lin, np.zeros(ms.neq))
    Px, q, Ax, b = solver._qp_values(z, lin, Hs, Hf)
    P = ms.P.copy()
    P.data = Px
    A = ms.A.copy()
    A.data = Ax
    return P, q, A, b, solver._lb_s.copy(), solver._ub_s.copy(), z / solver.D


def _kkt_error(P, q, A, b, lb, ub, x, y_eq, y_box) -> float:
    Pf = P + sp.triu(P, 1).T
    stat = np.abs(Pf @ x + q + A.T @ y_eq + y_box).max() / (1 + np.abs(q).max())
    feas = max(np.abs(A @ x - b).max(), np.max(lb - x), np.max(x - ub), 0.0)
    # a bound multiplier may only push on an active bound, with the right sign
    upper_bad = np.where(y_box > 1e-9, ub - x, 0.0).max()
    lower_bad = np.where(y_box < -1e-9, x - lb, 0.0).max()
    return float(max(stat, feas, upper_bad, lower_bad))


@pytest.mark.parametrize("name", ["terminal-penalty", "terminal-constraint"])
@pytest.mark.parametrize("iterations", [0, 3])
def test_osqp_backend_reaches_an_exact_kkt_point(name, iterations) -> None:
    P, q, A, b, lb, ub, _ = _subproblem(name, iterations)
    backend = OSQPBackend()
    backend.setup(P, q, A, b, lb, ub)
    res = backend.solve()
    assert res.status == "solved" and res.info["refined"]
    assert _kkt_error(P, q, A, b, lb, ub, res.x, res.y_eq, res.y_box) < 1e-8


def test_osqp_without_polish_is_far_less_accurate() -> None:
    """The polish is what makes OSQP usable at P = 1e8: plain ADMM (no polish of any kind)
    stops far from the KKT point."""
    P, q, A, b, lb, ub, _ = _subproblem("terminal-penalty", 0)
    plain = OSQPBackend(refine=False, polishing=False, max_iter=2000)
    plain.setup(P, q, A, b, lb, ub)
    res = plain.solve()
    polished = OSQPBackend()
    polished.setup(P, q, A, b, lb, ub)
    exact = polished.solve()
    err_plain = _kkt_error(P, q, A, b, lb, ub, res.x, res.y_eq, res.y_box)
    err_exact = _kkt_error(P, q, A, b, lb, ub, exact.x, exact.y_eq, exact.y_box)
    assert err_exact < 1e-8 < err_plain


@pytest.mark.parametrize("solver", [s for s in available_backends() if s != "osqp"])
def test_every_backend_agrees_with_osqp(solver) -> None:
    P, q, A, b, lb, ub, _ = _subproblem("terminal-penalty", 2)
    ref = make_backend("osqp")
    ref.setup(P, q, A, b, lb, ub)
    x_ref = ref.solve().x
    other = make_backend(solver, **({"eps_abs": 1e-7} if solver == "proxqp" else {}))
    other.setup(P, q, A, b, lb, ub)
    res = other.solve()
    assert res.status == "solved"
    assert np.abs(res.x - x_ref).max() < 1e-6 * (1 + np.abs(x_ref).max())


def test_prepared_factorisation_gives_the_same_solution_after_a_new_initial_state() -> None:
    """RTI: factorise in the preparation phase, then only the initial-state rows change."""
    P, q, A, b, lb, ub, _ = _subproblem("terminal-penalty", 3)
    backend = OSQPBackend()
    backend.setup(P, q, A, b, lb, ub)
    first = backend.solve()
    assert backend.prepare_active_set(first.x, first.y_box)
    b2 = b.copy()
    b2[:4] += np.array([1e-3, -2e-3, 5e-3, 0.0])  # a slightly different measured state
    backend.update(b_eq=b2)
    fast = backend.solve(first.x, first.y_eq, first.y_box)
    assert fast.info.get("prepared")
    slow = OSQPBackend(warm_polish_steps=0)
    slow.setup(P, q, A, b2, lb, ub)
    ref = slow.solve()
    assert np.abs(fast.x - ref.x).max() < 1e-8 * (1 + np.abs(ref.x).max())
    assert _kkt_error(P, q, A, b2, lb, ub, fast.x, fast.y_eq, fast.y_box) < 1e-8


def test_refiner_corrects_a_wrong_active_set_guess() -> None:
    P, q, A, b, lb, ub, x0 = _subproblem("terminal-constraint", 3)
    backend = OSQPBackend()
    backend.setup(P, q, A, b, lb, ub)
    sol = backend.solve()
    refiner = ActiveSetRefiner(P, A)
    # start from a guess with one active bound dropped and one wrong bound added
    y_guess = sol.y_box.copy()
    active = np.flatnonzero(np.abs(y_guess) > 0)
    # a free input in the middle of the horizon (the first nodes are pinned by x_0 = x0)
    inactive = np.flatnonzero(
        (y_guess == 0) & np.isfinite(ub) & (np.arange(len(ub)) > len(ub) // 2)
    )
    if active.size:
        y_guess[active[0]] = 0.0
    y_guess[inactive[0]] = 1.0
    x_guess = sol.x.copy()
    x_guess[inactive[0]] = ub[inactive[0]]
    out = refiner.refine(P.data, q, A.data, b, lb, ub, x_guess, y_guess)
    assert out is not None
    x, y_eq, y_box, steps = out
    assert steps >= 2
    assert np.abs(x - sol.x).max() < 1e-8 * (1 + np.abs(sol.x).max())


def test_infeasible_qp_is_reported() -> None:
    P = sp.csc_matrix(np.eye(2))
    A = sp.csc_matrix(np.array([[1.0, 0.0]]))
    for name in ("osqp", "piqp"):
        if name not in available_backends():
            continue
        backend = make_backend(name)
        backend.setup(
            sp.triu(P, format="csc"), np.zeros(2), A, np.array([1.0]), np.zeros(2), np.zeros(2)
        )
        assert backend.solve().status == "infeasible"


def test_unknown_backend_names_the_available_ones() -> None:
    with pytest.raises(SolverError, match="available here: osqp"):
        make_backend("nope")
