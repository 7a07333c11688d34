"""The QP pattern work is done once per solver; every value and every piece of solver state is
set afresh by each setup, so a solve on a used solver or backend equals one on a new one.

(:meth:`arm_sqp.qp.QPBackend.set_pattern` at the construction of a
:class:`~arm_sqp.sqp.subproblem.Subproblem`; :meth:`~arm_sqp.qp.QPBackend.setup` per solve.)
"""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.ocp import make_ocp
from arm_sqp.ocp.transcription import MultipleShooting
from arm_sqp.qp import available_backends, make_backend
from arm_sqp.qp.riccati import stage_layout
from arm_sqp.sqp import SQPSolver


@pytest.fixture(scope="module")
def arm() -> Arm:
    return Arm.from_urdf()


def assert_same(a, b) -> None:
    assert (a.status, a.iterations, a.qp_iterations) == (b.status, b.iterations, b.qp_iterations)
    assert a.objective == b.objective
    np.testing.assert_array_equal(a.z, b.z)
    np.testing.assert_array_equal(a.y_eq, b.y_eq)
    np.testing.assert_array_equal(a.y_box, b.y_box)
    assert [(e.qp_status, e.alpha) for e in a.log] == [(e.qp_status, e.alpha) for e in b.log]


@pytest.mark.parametrize("backend", ["osqp"] + (["piqp"] if "piqp" in available_backends() else []))
@pytest.mark.parametrize("kind", ["terminal-penalty", "terminal-constraint"])
def test_solves_in_a_row_equal_a_fresh_solver(arm, kind, backend) -> None:
    ocp = make_ocp(kind, arm, integrator="rk4", N=60, h=0.05)
    fresh = SQPSolver(ocp, None, make_backend(backend)).solve()
    assert fresh.converged, fresh.message
    solver = SQPSolver(ocp, None, make_backend(backend))
    for _ in range(2):
        assert_same(solver.solve(), fresh)


def test_a_backend_shared_by_two_patterns_rebuilds_what_differs(arm) -> None:
    """Two solvers of different horizons on one backend, solved in turn: the backend's pattern
    is the last constructed one's, so each setup checks it and rebuilds where it differs."""
    ocps = [make_ocp("terminal-penalty", arm, integrator="rk4", N=N, h=3.0 / N) for N in (30, 60)]
    fresh = [SQPSolver(ocp).solve() for ocp in ocps]
    shared = make_backend("osqp")
    solvers = [SQPSolver(ocp, backend=shared) for ocp in ocps]
    for i in (0, 1, 0, 1):
        assert_same(solvers[i].solve(), fresh[i])


def stage_qp(arm, seed: int):
    """A subproblem of (16) at a perturbed guess, with box bounds, in the SQP's own pattern."""
    solver = SQPSolver(make_ocp("terminal-penalty", arm, integrator="rk4", N=30, h=0.1))
    ms: MultipleShooting = solver.ms
    rng = np.random.default_rng(seed)
    z = np.clip(ms.initial_guess() + 0.05 * rng.standard_normal(ms.nz), ms.lb, ms.ub)
    Px, q, Ax, b = solver.subproblem.values(z, ms.linearize(z))
    P, A = ms.P.copy(), ms.A.copy()
    P.data, A.data = Px, Ax
    return ms, P, q, A, b, solver.subproblem.lb, solver.subproblem.ub


@pytest.mark.parametrize(
    "settings", [{}, {"stage_path": False}, {"refine": False}], ids=["riccati", "band-lu", "plain"]
)
def test_setup_on_a_used_backend_equals_a_new_backend(arm, settings) -> None:
    """OSQP's ADMM (no warm start) and the polish, after the backend solved another QP of the
    same pattern: the same bits as a new backend.  Without the polish (``plain``) the answer
    is ADMM's own iterate, which a stale OSQP object (its warm start, its step size) would
    change."""
    ms, P, q, A, b, lb, ub = stage_qp(arm, 0)
    other = stage_qp(arm, 1)[1:]
    layout = stage_layout(ms)[0]
    used = make_backend("osqp", **settings)
    used.setup(*other, stages=layout)
    first = used.solve()
    assert first.ok and first.iterations > 0  # ADMM ran and left its state behind
    used.setup(P, q, A, b, lb, ub, stages=layout)
    new = make_backend("osqp", **settings)
    new.setup(P, q, A, b, lb, ub, stages=layout)
    got, want = used.solve(), new.solve()
    assert got.ok and (got.path, got.iterations) == (want.path, want.iterations)
    for a, b_ in ((got.x, want.x), (got.y_eq, want.y_eq), (got.y_box, want.y_box)):
        np.testing.assert_array_equal(a, b_)


@pytest.mark.parametrize("kind", ["terminal-penalty", "terminal-constraint"])
def test_prepared_gauss_newton_qps_equal_the_assembled_ones(arm, kind, monkeypatch) -> None:
    """Once the active set has settled, the SQP's Gauss-Newton QPs are written and factorised
    by the compiled preparation from the linearisation's sensitivities (the RTI's path); the
    iterates equal those of QPs assembled in Python and pushed, to rounding."""
    from arm_sqp.sqp.subproblem import Subproblem

    ocp = make_ocp(kind, arm, integrator="rk4", N=60, h=0.05)
    paths: list[dict] = []
    solver = SQPSolver(ocp)
    if not solver.backend.has_stage_path:
        pytest.skip("no compiled stage-wise path here")
    solve = solver.backend.solve

    def spy(*args, **kwargs):
        res = solve(*args, **kwargs)
        paths.append(res.info)
        return res

    monkeypatch.setattr(solver.backend, "solve", spy)
    fast = solver.solve()
    assert sum(bool(info.get("prepared")) for info in paths) >= 2
    monkeypatch.setattr(Subproblem, "gauss_newton_hot_path", property(lambda self: False))
    slow = SQPSolver(ocp).solve()
    assert (fast.status, fast.iterations) == (slow.status, slow.iterations)
    scale = np.max(np.abs(slow.z))
    assert np.max(np.abs(fast.z - slow.z)) <= 1e-10 * scale
    assert abs(fast.objective - slow.objective) <= 1e-12 * slow.objective
