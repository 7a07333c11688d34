"""What an SQP iteration keeps from one evaluation for the next (``MultipleShooting.merit_terms``
after ``linearize_next_merit``): the kept values must be those a fresh evaluation gives, bit for
bit, and must never be used at another point or initial state."""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.ocp import make_ocp
from arm_sqp.ocp.transcription import Linearization, MultipleShooting


@pytest.fixture(scope="module")
def arm():
    return Arm.from_urdf()


def fields(lin: Linearization) -> dict:
    return {k: getattr(lin, k) for k in ("gradient", "constraints", "jac_values", "F", "Fx")}


def assert_same(a: Linearization, b: Linearization) -> None:
    assert a.objective == b.objective
    for name, value in fields(a).items():
        np.testing.assert_array_equal(value, fields(b)[name], err_msg=name)
    np.testing.assert_array_equal(a.hessian[0], b.hessian[0])


@pytest.mark.parametrize(
    "problem, integrator, N", [("energy-time", "heun", 30), ("terminal-penalty", "rk4", 20)]
)
def test_flagged_merit_equals_plain_and_keeps_an_exact_linearisation(arm, problem, integrator, N):
    ms = MultipleShooting(make_ocp(problem, arm, integrator=integrator, N=N))
    fresh = MultipleShooting(make_ocp(problem, arm, integrator=integrator, N=N))
    rng = np.random.default_rng(3)
    z = np.clip(ms.initial_guess() + 0.05 * rng.standard_normal(ms.nz), ms.lb, ms.ub)
    f_plain, c_plain = fresh.merit_terms(z)
    ms.linearize_next_merit()
    f, c = ms.merit_terms(z)
    np.testing.assert_array_equal(c, c_plain)
    assert f == f_plain
    # the kept evaluation, used by linearize at the same z, is a fresh linearisation's
    assert_same(ms.linearize(z.copy()), fresh.linearize(z))
    # and it is used once: the next linearisation at z is computed again, equal too
    assert_same(ms.linearize(z), fresh.linearize(z))


def test_kept_values_are_not_used_elsewhere(arm):
    ms = MultipleShooting(make_ocp("energy-time", arm, integrator="heun", N=30))
    fresh = MultipleShooting(make_ocp("energy-time", arm, integrator="heun", N=30))
    z = ms.initial_guess()
    other = z.copy()
    other[ms.iu[3, 0]] += 1e-9  # one input moved: another point
    ms.linearize_next_merit()
    ms.merit_terms(z)
    assert_same(ms.linearize(other), fresh.linearize(other))
    # a caller that changes its array after the merit evaluation does not change what is kept
    w = z.copy()
    ms.linearize_next_merit()
    ms.merit_terms(w)
    w[ms.iu[0, 0]] += 0.1
    assert_same(ms.linearize(w), fresh.linearize(w))


def test_kept_linearisation_follows_the_initial_state(arm):
    """(The fixed-time compiled rows keep the whole linearisation, whose x_0 row depends on
    the initial state: a moved x0 (MPC) must not get the old one.)"""
    ms = MultipleShooting(make_ocp("terminal-penalty", arm, integrator="rk4", N=20))
    z = ms.initial_guess()
    ms.linearize_next_merit()
    ms.merit_terms(z)
    ms.set_initial_state(ms.x0 + 0.01)
    lin = ms.linearize(z)
    np.testing.assert_array_equal(lin.constraints[: ms.nx], z[ms.ix[0]] - ms.x0)


def at_a_newton_polish(arm, check):
    """Run ``check(backend, Px, q, x, y_box)`` inside a (22) solve, right after its first
    Newton polish that the Riccati path solved (the band LU takes the others): the backend
    then holds that iteration's QP, ``(Px, q)`` is the Newton QP and ``(x, y_box)`` the
    convexified QP's solution (the polish's warm start)."""
    from arm_sqp.sqp import SQPOptions, SQPSolver

    ocp = make_ocp("energy-time", arm, integrator="heun", N=100)
    solver = SQPSolver(ocp, SQPOptions(max_iter=30))
    newton, done = solver._newton_on_active_set, []

    def spy(z, lin, H_exact, qp):
        out = newton(z, lin, H_exact, qp)
        if out is not None and solver.backend._stage._kept_factor is not None and not done:
            Px, q = solver._newton_qp
            check(solver.backend, Px, q, qp.x.copy(), qp.y_box.copy())
            done.append(True)
        return out

    solver._newton_on_active_set = spy
    solver.solve()
    assert done


def equal(a, b) -> None:
    for u, v in zip(a[:3], b[:3], strict=True):
        np.testing.assert_array_equal(u, v)


def check_reuse(backend, Px, q, x, y_box) -> None:
    stage = backend._stage
    A = backend.A_eq.data
    first = backend.polish_with(Px, q, x, y_box, 40)
    assert first is not None and stage._holds_factor(Px, A)  # (kept, and it fits)
    again = backend.polish_with(Px, q, first[0], first[2], 40)  # the same active set
    assert again is not None and stage._kept_factor is not None
    stage._workspace_changed()  # forget it: the next polish factorises afresh
    fresh = backend.polish_with(Px, q, first[0], first[2], 40)
    equal(again, fresh)
    # other Hessian values (one entry moved by 1e-9): not the kept factorisation, and the
    # polish equals a fresh one
    Px2 = Px.copy()
    Px2[len(Px2) // 2] *= 1 + 1e-9
    backend.polish_with(Px, q, first[0], first[2], 40)
    assert not stage._holds_factor(Px2, A)
    moved = backend.polish_with(Px2, q, first[0], first[2], 40)
    assert moved is not None and np.abs(moved[0] - again[0]).max() > 0
    stage._workspace_changed()
    equal(moved, backend.polish_with(Px2, q, first[0], first[2], 40))
    # a convexified QP solve in between (another factorisation) is not mistaken for it
    backend.polish_with(Px, q, first[0], first[2], 40)
    backend.solve(x, None, y_box)
    assert not stage._holds_factor(Px, A)


def test_riccati_polish_reuses_its_factorisation_only_when_it_fits(arm):
    at_a_newton_polish(arm, check_reuse)
