"""Terminal ingredients (issue 13): LQR / Lyapunov P, the gain, and the certified region.

The checks are independent of the code that computed the ingredients: the Riccati residual is
formed here, the linearisation is held against finite differences of the interpreted
(Pinocchio) step, and the decrease is re-checked on states drawn here with other seeds, stepped
with the interpreted path rather than the compiled kernel the certificate used.
"""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import InputError, ProblemError, load_robot, make_ocp
from arm_sqp.dynamics.integrators import Integrator
from arm_sqp.dynamics.kernels import make_step_kernel
from arm_sqp.ocp.terminal import terminal_ingredients
from fd import central_difference

UR5_REST = np.concatenate([[0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0], np.zeros(6)])


@pytest.fixture(scope="module")
def report():
    ocp = make_ocp("terminal-penalty")
    return ocp, terminal_ingredients(ocp)


@pytest.fixture(scope="module")
def ur5():
    arm = load_robot("ur5")
    ocp = make_ocp("terminal-penalty", arm, x0=UR5_REST, x_goal=UR5_REST, N=20)
    return ocp, terminal_ingredients(ocp)


def _draw(ing, n: int, seed: int) -> np.ndarray:
    """States in {e' P e <= alpha}: half uniform in volume, half on the boundary (own code)."""
    rng = np.random.default_rng(seed)
    nx = len(ing.x_goal)
    Y = rng.standard_normal((n, nx))
    Y /= np.linalg.norm(Y, axis=1, keepdims=True)
    Y[: n // 2] *= rng.random((n // 2, 1)) ** (1 / nx)
    w, V = np.linalg.eigh(ing.P)
    E = (Y * np.sqrt(ing.alpha / w)) @ V.T
    return ing.x_goal + E


def _recheck(ocp, ing, seed: int, n: int = 10_000):
    X = _draw(ing, n, seed)
    E = X - ing.x_goal
    assert np.einsum("ni,ij,nj->n", E, ing.P, E).max() <= ing.alpha * (1 + 1e-9)
    U = ing.u_ref + E @ ing.K.T
    kernel = make_step_kernel(ocp.model, ocp.make_integrator(), "interpreted")
    Xn = kernel.step(X, U, np.full(n, ocp.h))
    En = Xn - ing.x_goal
    V = np.einsum("ni,ij,nj->n", E, ing.P, E)
    Vn = np.einsum("ni,ij,nj->n", En, ing.P, En)
    dU = U - ing.u_ref
    stage = np.einsum("ni,ij,nj->n", E, ocp.Q, E) + np.einsum("ni,ij,nj->n", dU, ocp.R, dU)
    margin = V - Vn - stage
    return margin, Vn, U, X


def test_riccati_equation_and_stability(report):
    ocp, ing = report
    A, B, Q, R, P = ing.A, ing.B, ocp.Q, ocp.R, ing.P_riccati
    res = A.T @ P @ A - P - A.T @ P @ B @ np.linalg.inv(R + B.T @ P @ B) @ B.T @ P @ A + Q
    assert np.linalg.norm(res) <= 1e-9 * np.linalg.norm(P)
    K = -np.linalg.inv(R + B.T @ P @ B) @ B.T @ P @ A
    assert np.allclose(ing.K, K, rtol=1e-9, atol=1e-9 * np.abs(K).max())
    assert np.max(np.abs(np.linalg.eigvals(A + B @ ing.K))) < 1.0
    assert ing.spectral_radius < 1.0
    # Lyapunov P with the LQR gain is (1 + kappa) times the Riccati P
    AK = A + B @ ing.K
    lyap = AK.T @ ing.P @ AK - ing.P + (1 + ing.kappa) * (Q + ing.K.T @ R @ ing.K)
    assert np.linalg.norm(lyap) <= 1e-8 * np.linalg.norm(ing.P)
    assert np.allclose(ing.P, (1 + ing.kappa) * P, rtol=1e-7)


def test_linearisation_against_finite_differences(report):
    ocp, ing = report
    step = Integrator(ocp.integrator, ocp.substeps)
    nx = ocp.model.nx

    def F(w):
        return step.step(ocp.model, w[:nx], w[nx:], ocp.h)

    J = central_difference(F, np.concatenate([ing.x_goal, ing.u_ref]), eps=1e-6)
    assert np.allclose(J[:, :nx], ing.A, atol=1e-7)
    assert np.allclose(J[:, nx:], ing.B, atol=1e-7)


def test_region_is_certified_and_rechecked_with_other_seeds(report):
    ocp, ing = report
    cert = ing.certificate
    assert cert.holds and cert.samples == 10_000 and cert.worst_margin >= 0
    assert 0 < ing.alpha <= cert.alpha_bounds
    for seed in (12345, 777):
        margin, Vn, U, X = _recheck(ocp, ing, seed)
        assert margin.min() >= 0, f"seed {seed}: decrease violated by {margin.min():.3g}"
        assert Vn.max() <= ing.alpha  # invariance (Assumption 6)
        assert np.all((ocp.u_lower <= U) & (ocp.u_upper >= U))
        assert np.all((ocp.x_lower <= X) & (ocp.x_upper >= X))


def test_region_is_not_too_small(report):
    """Outside the certified level the decrease really fails somewhere (bisection found the
    edge, not an arbitrary small level): at 3 alpha some state violates it."""
    ocp, ing = report
    from dataclasses import replace

    bigger = replace(ing, certificate=replace(ing.certificate, alpha=3 * ing.alpha))
    margin, *_ = _recheck(ocp, bigger, seed=5, n=20_000)
    assert margin.min() < 0


def test_riccati_p_alone_has_no_region(report):
    """With kappa = 0 the linear decrease is an equality; the nonlinear step breaks it."""
    ocp, _ = report
    ing = terminal_ingredients(ocp, "lqr", samples=500)
    assert ing.alpha == 0 and not ing.certificate.holds
    assert ing.certificate.limited_by == "none found"


def test_repeated_calls_agree(report):
    ocp, ing = report
    again = terminal_ingredients(ocp)
    assert again.alpha == ing.alpha
    assert np.array_equal(again.P, ing.P) and np.array_equal(again.K, ing.K)


def test_ur5_ingredients_hold(ur5):
    ocp, ing = ur5
    assert ing.certificate.holds and ing.spectral_radius < 1
    margin, Vn, U, _ = _recheck(ocp, ing, seed=4242)
    assert margin.min() >= 0 and Vn.max() <= ing.alpha
    assert np.all((ocp.u_lower <= U) & (ocp.u_upper >= U))


def test_bad_inputs():
    ocp = make_ocp("terminal-penalty")
    with pytest.raises(InputError, match="unknown terminal method"):
        terminal_ingredients(ocp, "dare")
    with pytest.raises(InputError, match="kappa"):
        terminal_ingredients(ocp, kappa=-1)
    with pytest.raises(ProblemError, match="fixed interval"):
        terminal_ingredients(make_ocp("min-time"))
    with pytest.raises(ProblemError, match="rest goal"):
        terminal_ingredients(ocp.with_options(x_goal=[np.pi / 2, 0, 0.1, 0]))
    with pytest.raises(ProblemError, match="does not hold the goal"):
        terminal_ingredients(ocp.with_options(x_goal=[0.3, 0.2, 0, 0], u_ref=None))
