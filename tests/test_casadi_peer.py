"""Sanity tests of the independent CasADi + IPOPT peer (``tests/casadi_peer.py``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from casadi_peer import (  # noqa: E402
    EXACT_PARAMS,
    TABLE_PARAMS,
    X0_DEFAULT,
    X_GOAL_DEFAULT,
    CasadiNMPC,
    CasadiOCP,
    closed_form_dynamics,
    default_initial_guess,
    energy,
    make_step,
    numpy_dynamics,
    weight_matrix,
)


@pytest.mark.parametrize("params", [EXACT_PARAMS, TABLE_PARAMS, dict(TABLE_PARAMS, c1=-25.0)])
def test_closed_form_matches_numpy_eq8(params: dict[str, float]) -> None:
    """The CasADi expression equals a literal numpy transcription of eq. 8."""
    rng = np.random.default_rng(0)
    f = closed_form_dynamics(params)
    for _ in range(50):
        x = rng.uniform([-7, -7, -5, -5], [7, 7, 5, 5])
        u = rng.uniform(-1000, 1000, size=2)
        np.testing.assert_allclose(
            np.asarray(f(x, u)).ravel(), numpy_dynamics(x, u, params), rtol=1e-12, atol=1e-12
        )


def test_gravity_holds_arm_at_rest() -> None:
    """``u = G(q)`` at zero velocity gives zero acceleration (the default guess's input)."""
    f = closed_form_dynamics(EXACT_PARAMS)
    X, U = default_initial_guess(10, X0_DEFAULT, X_GOAL_DEFAULT, EXACT_PARAMS, 1000.0)
    assert X.shape == (11, 4) and U.shape == (10, 2)
    np.testing.assert_allclose(X[0], X0_DEFAULT)
    np.testing.assert_allclose(X[-1], X_GOAL_DEFAULT)
    xr = np.array([0.3, -1.1, 0.0, 0.0])
    _, Ur = default_initial_guess(1, xr, xr, EXACT_PARAMS, 1e9)
    np.testing.assert_allclose(np.asarray(f(xr, Ur[0])).ravel(), 0.0, atol=1e-12)
    _, Uc = default_initial_guess(1, xr, xr, EXACT_PARAMS, 100.0)
    assert np.all(np.abs(Uc) <= 100.0)


def test_weight_matrix_forms() -> None:
    np.testing.assert_allclose(weight_matrix(2.0, 3), 2 * np.eye(3))
    np.testing.assert_allclose(weight_matrix([1, 2], 2), np.diag([1.0, 2.0]))
    with pytest.raises(ValueError):
        weight_matrix([1, 2, 3], 2)


def test_integrator_orders() -> None:
    """Global error of Euler, Heun, RK4 over 0.5 s falls like h, h^2, h^4."""
    f = closed_form_dynamics(EXACT_PARAMS)
    x0 = np.array([0.4, -0.7, 1.0, -0.5])
    u = np.array([300.0, 100.0])
    ref = np.asarray(make_step(f, "rk4", 2000)(x0, u, 0.5)).ravel()
    for method, order in (("euler", 1), ("heun", 2), ("rk4", 4)):
        e = [
            np.linalg.norm(np.asarray(make_step(f, method, k)(x0, u, 0.5)).ravel() - ref)
            for k in (40, 80)
        ]
        assert math.log2(e[0] / e[1]) == pytest.approx(order, abs=0.3), method


def test_energy_conserved_only_with_physical_c1() -> None:
    """With zero torque, energy is conserved for c1 = +25 and not for Table I's c1 = -25."""
    x0 = np.array([-0.3, 0.8, 1.5, -2.0])
    drift = {}
    for c1 in (25.0, -25.0):
        params = dict(EXACT_PARAMS, c1=c1)
        step = make_step(closed_form_dynamics(params), "rk4", 10)
        x = x0.copy()
        e0 = energy(x, params)
        worst = 0.0
        for _ in range(40):  # 2 s in 0.05 s intervals of 10 RK4 substeps
            x = np.asarray(step(x, np.zeros(2), 0.05)).ravel()
            worst = max(worst, abs(energy(x, params) - e0))
        drift[c1] = worst / abs(e0)
    assert drift[25.0] < 1e-8
    assert drift[-25.0] > 1e-3


def test_ocp16_heun_n30_solves() -> None:
    """OCP (16) with Heun, N = 30, h = 0.1 succeeds, ends near the goal, respects the bounds."""
    ocp = CasadiOCP("terminal-penalty", integrator="heun", N=30, h=0.1)
    res = ocp.solve(X0_DEFAULT)
    assert res.success, res.status
    assert res.status == "Solve_Succeeded"
    assert res.X.shape == (31, 4) and res.U.shape == (30, 2)
    np.testing.assert_allclose(res.X[0], X0_DEFAULT, atol=1e-9)
    # P = 1e8 against a large torque cost at t_f = 3 s: a few 1e-3 remain (cost ~ 1e3 of 3.5e5)
    assert np.linalg.norm(res.X[-1] - np.array(X_GOAL_DEFAULT)) < 1e-2
    assert np.all(np.abs(res.X[:, 2:]) <= 1.5 * math.pi + 1e-6)
    assert np.all(np.abs(res.U) <= 1000.0 + 1e-6)
    F = ocp.F
    for k in range(30):
        xn = np.asarray(F(res.X[k], res.U[k], 0.1)).ravel()
        np.testing.assert_allclose(res.X[k + 1], xn, atol=1e-8)
    # objective recomputed by hand (plain sums, Q = 10 I, R = 0.1 I, P = 1e8 I)
    e = res.X - np.array(X_GOAL_DEFAULT)
    J = 10 * np.sum(e[:-1] ** 2) + 0.1 * np.sum(res.U**2) + 1e8 * np.sum(e[-1] ** 2)
    assert pytest.approx(res.objective, rel=1e-9) == J


def test_ocp12_terminal_constraint_holds() -> None:
    ocp = CasadiOCP("terminal-constraint", integrator="heun", N=30, h=0.1)
    res = ocp.solve(X0_DEFAULT)
    assert res.success, res.status
    np.testing.assert_allclose(res.X[-1], X_GOAL_DEFAULT, atol=1e-8)


def test_nmpc_warm_steps() -> None:
    """A few NMPC steps (short horizon for speed) succeed and warm steps need few iterations."""
    nmpc = CasadiNMPC(N=20, h=0.1, substeps=1)
    step = make_step(closed_form_dynamics(EXACT_PARAMS), "rk4", 10)
    x = np.array([1.0, -0.5, 0.0, 0.0])
    iters = []
    for _ in range(4):
        u, info = nmpc.step(x)
        assert info["success"], info["status"]
        assert u.shape == (2,)
        iters.append(info["iterations"])
        x = np.asarray(step(x, u, 0.1)).ravel()
    assert max(iters[1:]) < iters[0]
