"""Integrators: exact sensitivities of the discrete step, convergence order, batching, checks."""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import Arm, InputError, LagrangianArm
from arm_sqp.dynamics.integrators import INTEGRATORS, Integrator, get_integrator
from fd import central_difference

SCHEMES = [(name, substeps) for name in ("euler", "heun", "rk4") for substeps in (1, 3)]
ORDERS = {"euler": 1, "heun": 2, "rk4": 4}


@pytest.fixture(scope="module", params=["closed_form", "pinocchio"])
def model(request):
    return LagrangianArm.exact() if request.param == "closed_form" else Arm.from_urdf()


def random_xu(n: int, seed: int):
    rng = np.random.default_rng(seed)
    x = np.hstack([rng.uniform(-np.pi, np.pi, (n, 2)), rng.uniform(-3, 3, (n, 2))])
    u = rng.uniform(-1000, 1000, (n, 2))
    return x, u


def test_names():
    assert set(INTEGRATORS) == {"euler", "heun", "rk4"}
    for name, order in ORDERS.items():
        assert Integrator(name).order == order
    assert get_integrator("heun", 2) == Integrator("heun", 2)


@pytest.mark.parametrize(("name", "substeps"), SCHEMES)
def test_sensitivities_vs_finite_differences(name, substeps, model):
    integ = Integrator(name, substeps)
    X, U = random_xu(4, seed=10)
    h = 0.05
    xn, Sx, Su, Sh = integ.step_sensitivities(model, X, U, h)
    np.testing.assert_allclose(xn, integ.step(model, X, U, h), rtol=0, atol=1e-12)
    for k in range(4):
        Sx_fd = central_difference(lambda x, k=k: integ.step(model, x, U[k], h), X[k], 1e-6)
        Su_fd = central_difference(lambda u, k=k: integ.step(model, X[k], u, h), U[k], 1e-3)
        Sh_fd = central_difference(lambda hh, k=k: integ.step(model, X[k], U[k], hh[0]), h, 1e-7)
        np.testing.assert_allclose(Sx[k], Sx_fd, rtol=0, atol=1e-6 * max(1, np.abs(Sx_fd).max()))
        np.testing.assert_allclose(Su[k], Su_fd, rtol=0, atol=1e-9 * max(1, np.abs(Su_fd).max()))
        np.testing.assert_allclose(
            Sh[k], Sh_fd[:, 0], rtol=0, atol=1e-5 * max(1, np.abs(Sh_fd).max())
        )


@pytest.mark.parametrize("name", ["euler", "heun", "rk4"])
def test_convergence_order(name):
    """Error at t_f against a fine RK4 reference at h, h/2, h/4, h/8: slope = order."""
    arm = LagrangianArm.exact()
    x0, u, t_f = np.array([-5.0, -4.0, 1.0, -2.0]), np.array([300.0, -200.0]), 0.5
    n_ref = 4096
    ref = Integrator("rk4").simulate(arm, x0, np.tile(u, (n_ref, 1)), t_f / n_ref)[-1]
    counts = [8, 16, 32, 64] if name == "rk4" else [16, 32, 64, 128]
    steps, errors = [], []
    for n in counts:
        x_end = Integrator(name).simulate(arm, x0, np.tile(u, (n, 1)), t_f / n)[-1]
        steps.append(t_f / n)
        errors.append(np.linalg.norm(x_end - ref))
    slope = np.polyfit(np.log(steps), np.log(errors), 1)[0]
    assert abs(slope - ORDERS[name]) < 0.3, (slope, errors)


@pytest.mark.parametrize(("name", "substeps"), SCHEMES)
def test_substeps_equal_repeated_steps(name, substeps):
    arm = LagrangianArm.exact()
    X, U = random_xu(3, seed=11)
    h = 0.06
    one = Integrator(name, 1)
    x = X.copy()
    for _ in range(substeps):
        x = one.step(arm, x, U, h / substeps)
    np.testing.assert_allclose(Integrator(name, substeps).step(arm, X, U, h), x, atol=1e-12)


@pytest.mark.parametrize(("name", "substeps"), SCHEMES)
def test_batch_equals_loop(name, substeps, model):
    integ = Integrator(name, substeps)
    X, U = random_xu(9, seed=12)
    h = np.linspace(0.02, 0.1, 9)  # one length per interval
    batch = integ.step_sensitivities(model, X, U, h)
    steps = integ.step(model, X, U, h)
    for k in range(9):
        single = integ.step_sensitivities(model, X[k], U[k], h[k])
        for b, s in zip(batch, single, strict=True):
            np.testing.assert_allclose(b[k], s, rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(steps[k], integ.step(model, X[k], U[k], h[k]), atol=1e-13)


def test_simulate(model):
    integ = Integrator("rk4", 2)
    x0 = np.array([-5.0, -4.0, 0.0, 0.0])
    U = np.random.default_rng(13).uniform(-500, 500, (7, 2))
    X = integ.simulate(model, x0, U, 0.1)
    assert X.shape == (8, 4)
    np.testing.assert_array_equal(X[0], x0)
    for k in range(7):
        np.testing.assert_allclose(X[k + 1], integ.step(model, X[k], U[k], 0.1), atol=1e-13)


@pytest.mark.parametrize("h", [0.0, -0.05, np.nan, np.inf])
def test_bad_step_length(h):
    arm = LagrangianArm.exact()
    integ = Integrator("rk4")
    x, u = np.zeros(4), np.zeros(2)
    with pytest.raises(InputError, match="interval length h must be positive and finite"):
        integ.step(arm, x, u, h)
    with pytest.raises(InputError, match="interval length h"):
        integ.step_sensitivities(arm, x, u, h)
    with pytest.raises(InputError, match="interval length h"):
        integ.simulate(arm, x, np.zeros((3, 2)), h)


def test_bad_shapes():
    arm = LagrangianArm.exact()
    integ = Integrator("heun")
    with pytest.raises(InputError, match=r"x must have shape \(4,\)"):
        integ.step(arm, np.zeros(3), np.zeros(2), 0.1)
    with pytest.raises(InputError, match=r"u must have shape \(2,\)"):
        integ.step(arm, np.zeros(4), np.zeros(3), 0.1)
    with pytest.raises(InputError, match="same number of rows"):
        integ.step_sensitivities(arm, np.zeros((5, 4)), np.zeros((4, 2)), 0.1)
    with pytest.raises(InputError, match=r"h must be a scalar or have shape \(5,\)"):
        integ.step(arm, np.zeros((5, 4)), np.zeros((5, 2)), np.full(4, 0.1))
    with pytest.raises(InputError, match=r"x0 must have shape \(4,\)"):
        integ.simulate(arm, np.zeros(2), np.zeros((3, 2)), 0.1)
    with pytest.raises(InputError, match=r"U must have shape"):
        integ.simulate(arm, np.zeros(4), np.zeros((3, 3)), 0.1)
    with pytest.raises(InputError, match="non-finite"):
        integ.step(arm, np.array([0.0, np.nan, 0.0, 0.0]), np.zeros(2), 0.1)


def test_bad_integrator_settings():
    with pytest.raises(InputError, match="unknown integrator 'rk5'"):
        Integrator("rk5")
    with pytest.raises(InputError, match="substeps must be a positive integer, got 0"):
        Integrator("rk4", 0)
    with pytest.raises(InputError, match="substeps must be a positive integer"):
        Integrator("rk4", 1.5)
