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
