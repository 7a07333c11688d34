"""Property-based tests (hypothesis) of the models and integrators over the documented ranges.

Ranges: ``|q| <= 2 pi`` [rad], ``|dq| <= 3 pi / 2`` [rad/s], ``|tau| <= 1000`` [Nm] (the
report's bounds; the swap-in arms use their own effort limits), interval length
``1e-3 <= h <= 0.1`` [s], ``1 <= substeps <= 4``.  Examples are derandomised, so a run is
repeatable; a failure prints the example that broke the property.

What ``tests/test_model.py`` and ``tests/test_integrators.py`` already check at random or fixed
states is not repeated here: this file adds the Jacobians of Pinocchio against the closed form,
the integrator sensitivities against finite differences for any step size and substep count,
the substep rule for the sensitivities too, the inertia matrix of the swap-in arms, and the
power balance ``dE/dt = dq' tau``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arm_sqp import Arm, LagrangianArm
from arm_sqp.dynamics.integrators import INTEGRATORS, Integrator
from arm_sqp.model.robots import load_robot
from fd import central_difference

QMAX, VMAX, UMAX = 2 * np.pi, 1.5 * np.pi, 1000.0
HMIN, HMAX = 1e-3, 0.1

PIN = Arm.from_urdf()
EXACT = LagrangianArm.exact()
TWO_LINK = {"pinocchio": PIN, "closed_form": EXACT}
SWAP_IN = {name: load_robot(name) for name in ("double_pendulum", "ur5", "panda")}

FEW = settings(max_examples=50, deadline=None, derandomize=True)
SOME = settings(max_examples=200, deadline=None, derandomize=True)


def _floats(bound: float) -> st.SearchStrategy[float]:
    return st.floats(-bound, bound, allow_nan=False, allow_infinity=False)


def vectors(n: int, bound: float) -> st.SearchStrategy[np.ndarray]:
    return st.lists(_floats(bound), min_size=n, max_size=n).map(np.array)


def states(n: int = 2) -> st.SearchStrategy[np.ndarray]:
    return st.tuples(vectors(n, QMAX), vectors(n, VMAX)).map(np.concatenate)


def arm_state(arm) -> st.SearchStrategy[tuple[np.ndarray, np.ndarray]]:
    """``(x, tau)`` inside the arm's position limits (or +-2 pi) and its effort limits."""
    lo = np.maximum(np.where(np.isfinite(arm.position_lower), arm.position_lower, -QMAX), -QMAX)
    hi = np.minimum(np.where(np.isfinite(arm.position_upper), arm.position_upper, QMAX), QMAX)
    umax = np.where(np.isfinite(arm.effort_limit), arm.effort_limit, 1.0)
    unit = vectors(arm.nq, 1.0)
    return st.tuples(unit, vectors(arm.nq, VMAX), unit).map(
        lambda t: (np.concatenate([lo + (hi - lo) * (t[0] + 1) / 2, t[1]]), umax * t[2])
    )


steps = st.floats(HMIN, HMAX, allow_nan=False)
substeps = st.integers(1, 4)
schemes = st.sampled_from(INTEGRATORS)


# -- Pinocchio == closed form: the derivatives -------------------------------------------------
@SOME
@given(x=states(), tau=vectors(2, UMAX))
def test_pinocchio_jacobians_equal_closed_form(x, tau):
    f_p, A_p, B_p = PIN.dynamics_jacobians(x, tau)
    f_c, A_c, B_c = EXACT.dynamics_jacobians(x, tau)
    for p, c in ((f_p, f_c), (A_p, A_c), (B_p, B_c)):
        np.testing.assert_allclose(p, c, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(c).max()))


@FEW
@given(
    X=st.lists(states(), min_size=1, max_size=7).map(np.array),
    U=st.lists(vectors(2, UMAX), min_size=7, max_size=7).map(np.array),
)
def test_batched_ddq_equals_closed_form(X, U):
    U = U[: len(X)]
    ddq_p = PIN.forward_dynamics(X[:, :2], X[:, 2:], U)
    ddq_c = EXACT.forward_dynamics(X[:, :2], X[:, 2:], U)
    assert ddq_p.shape == (len(X), 2)
    np.testing.assert_allclose(ddq_p, ddq_c, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(ddq_c).max()))


# -- integrators ---------------------------------------------------------------------------------
@FEW
@given(
    which=st.sampled_from(sorted(TWO_LINK)),
    name=schemes,
    k=substeps,
    h=steps,
    x=states(),
    u=vectors(2, UMAX),
)
def test_sensitivities_equal_finite_differences(which, name, k, h, x, u):
    model, integ = TWO_LINK[which], Integrator(name, k)
    x_next, Sx, Su, Sh = integ.step_sensitivities(model, x, u, h)
    np.testing.assert_allclose(x_next, integ.step(model, x, u, h), rtol=0, atol=1e-12)
    Sx_fd = central_difference(lambda xx: integ.step(model, xx, u, h), x, 1e-6)
    Su_fd = central_difference(lambda uu: integ.step(model, x, uu, h), u, 1e-2)
    Sh_fd = central_difference(lambda hh: integ.step(model, x, u, hh[0]), h, 1e-3 * h)[:, 0]
    np.testing.assert_allclose(Sx, Sx_fd, rtol=0, atol=1e-6 * max(1.0, np.abs(Sx_fd).max()))
    np.testing.assert_allclose(Su, Su_fd, rtol=0, atol=1e-7 * max(1e-3, np.abs(Su_fd).max()))
    np.testing.assert_allclose(Sh, Sh_fd, rtol=0, atol=1e-5 * max(1.0, np.abs(Sh_fd).max()))


@FEW
@given(name=schemes, k=substeps, h=steps, data=st.data())
def test_sensitivities_of_a_swap_in_arm_equal_finite_differences(name, k, h, data):
    arm = SWAP_IN["ur5"]
    x, u = data.draw(arm_state(arm))
    integ = Integrator(name, k)
    _, Sx, Su, _ = integ.step_sensitivities(arm, x, u, h)
    Sx_fd = central_difference(lambda xx: integ.step(arm, xx, u, h), x, 1e-6)
    Su_fd = central_difference(lambda uu: integ.step(arm, x, uu, h), u, 1e-3)
    np.testing.assert_allclose(Sx, Sx_fd, rtol=0, atol=1e-6 * max(1.0, np.abs(Sx_fd).max()))
    np.testing.assert_allclose(Su, Su_fd, rtol=0, atol=1e-6 * max(1e-3, np.abs(Su_fd).max()))


@SOME
@given(
    which=st.sampled_from(sorted(TWO_LINK)),
    name=schemes,
    k=substeps,
    h=steps,
    x=states(),
    u=vectors(2, UMAX),
)
def test_substeps_equal_repeated_short_intervals(which, name, k, h, x, u):
    """One interval of h with K substeps is K intervals of h / K: state and sensitivities."""
    model = TWO_LINK[which]
    x_k, Sx_k, Su_k, Sh_k = Integrator(name, k).step_sensitivities(model, x, u, h)
    one = Integrator(name, 1)
    xi, Sx, Su, Sh = x, np.eye(4), np.zeros((4, 2)), np.zeros(4)
    for _ in range(k):
        xi, Ax, Au, Ah = one.step_sensitivities(model, xi, u, h / k)
        # chain rule; the i-th short interval starts at i h / K, so it moves with h as well
        Sx, Su, Sh = Ax @ Sx, Ax @ Su + Au, Ax @ Sh + Ah / k
    scale = max(1.0, np.abs(x_k).max())
    np.testing.assert_allclose(x_k, xi, rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(Sx_k, Sx, rtol=0, atol=1e-10 * max(1.0, np.abs(Sx).max()))
    np.testing.assert_allclose(Su_k, Su, rtol=0, atol=1e-10 * max(1e-3, np.abs(Su).max()))
    np.testing.assert_allclose(Sh_k, Sh, rtol=0, atol=1e-10 * max(1.0, np.abs(Sh).max()))


# -- the inertia matrix of any arm ---------------------------------------------------------------
@SOME
@given(which=st.sampled_from(sorted(SWAP_IN)), data=st.data())
def test_mass_matrix_symmetric_positive_definite(which, data):
    arm = SWAP_IN[which]
    x, _ = data.draw(arm_state(arm))
    q, v = x[: arm.nq], x[arm.nq :]
    M = arm.mass_matrix(q)
    np.testing.assert_array_equal(M, M.T)
    w = np.linalg.eigvalsh(M)
    assert w.min() > 0, w
    # B is the Hessian of the kinetic energy in dq: 0.5 v' B v is the kinetic energy
    kinetic = arm.energy(np.concatenate([q, v])) - arm.energy(np.concatenate([q, 0 * v]))
    assert kinetic == pytest.approx(0.5 * v @ M @ v, rel=1e-9, abs=1e-12)


# -- power balance -------------------------------------------------------------------------------
def _power_defect(model, x: np.ndarray, tau: np.ndarray) -> tuple[float, float]:
    """``(dE/dt - dq' tau, scale)``, dE/dt by central differences of E along the flow.

    Richardson extrapolation of two central differences (error O(eps^4)) lets the step stay
    large enough that rounding of E (~1e3 J) does not swamp small powers.
    """
    f = model.dynamics(x, tau)
    eps = 1e-3 / max(1.0, np.abs(f).max())

    def rate(e: float) -> float:
        return (model.energy(x + e * f) - model.energy(x - e * f)) / (2 * e)

    dE = (4 * rate(eps / 2) - rate(eps)) / 3
    v = x[model.nq :]
    power = float(v @ tau)
    scale = 1.0 + np.abs(v) @ np.abs(tau) + np.abs(v) @ np.abs(model.gravity(x[: model.nq]))
    return dE - power, scale


@SOME
@given(which=st.sampled_from(sorted(TWO_LINK)), x=states(), tau=vectors(2, UMAX))
def test_energy_rate_equals_input_power(which, x, tau):
    """``dE/dt = dq' tau``: gravity is in E, Coriolis forces do no work (physical c1 > 0)."""
    defect, scale = _power_defect(TWO_LINK[which], x, tau)
    assert abs(defect) < 1e-6 * scale, (defect, scale)


@FEW
@given(which=st.sampled_from(sorted(SWAP_IN)), data=st.data())
def test_energy_rate_equals_input_power_swap_in(which, data):
    arm = SWAP_IN[which]
    x, tau = data.draw(arm_state(arm))
    defect, scale = _power_defect(arm, x, tau)
    assert abs(defect) < 1e-6 * scale, (defect, scale)


@SOME
@given(x=states(), tau=vectors(2, UMAX))
def test_table_i_sign_breaks_the_power_balance(x, tau):
    """Table I's c1 = -25 makes the Coriolis forces work: ``dE/dt - dq' tau = 2 dq' C dq``.

    With ``C`` the physical matrix (c1 = +25), ``0.5 dq' dB/dt dq = dq' C dq``; Table I's
    dynamics use ``-C``, so the balance is off by ``dq' C dq + dq' C dq``.
    """
    table = LagrangianArm.table_i()
    defect, scale = _power_defect(table, x, tau)
    v = x[2:]
    C_phys = table.with_parameters(c1=25.0).coriolis_matrix(x[:2], v)
    expected = 2.0 * float(v @ C_phys @ v)
    assert abs(defect - expected) < 1e-6 * scale + 1e-6 * abs(expected), (defect, expected)
