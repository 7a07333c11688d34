"""The compiled stage Hessian of the dynamics (arm_sqp.dynamics.c_hessian) against finite
differences: of the exact gradient (central) and the SQP's own fallback (forward).

The UR5's generated Hessian takes gcc about 3 minutes (Heun); its check runs with
``ARM_SQP_FULL_HESSIAN=1`` only (see the README's "Tests").
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.dynamics import c_hessian, compiled
from arm_sqp.dynamics.integrators import Integrator
from arm_sqp.dynamics.kernels import InterpretedKernel
from arm_sqp.model.robots import load_robot
from arm_sqp.ocp import MultipleShooting, make_ocp
from arm_sqp.ocp.curvature import dynamics_curvature, fd_dynamics_curvature
from arm_sqp.sqp import SQPSolver

FULL = os.environ.get("ARM_SQP_FULL_HESSIAN") == "1"
CASES = [
    ("two-link", "heun", 1),
    ("two-link", "rk4", 2),
    pytest.param("ur5", "heun", 1, marks=pytest.mark.skipif(not FULL, reason="3 min of gcc")),
]


def _arm(name: str):
    return Arm.from_urdf() if name == "two-link" else load_robot("ur5")


def _kernel_and_hessian(name: str, integrator: str, substeps: int):
    arm = _arm(name)
    kernel = compiled.compiled_kernel(arm, Integrator(integrator, substeps))
    hess = c_hessian.stage_hessian(kernel, max_instructions=None)
    assert hess is not None and hess.check_error <= c_hessian.TOLERANCE
    return arm, kernel, hess


@pytest.mark.parametrize(("name", "integrator", "substeps"), CASES)
def test_compiled_hessian_matches_central_differences_of_the_gradient(name, integrator, substeps):
    arm, kernel, hess = _kernel_and_hessian(name, integrator, substeps)
    rng = np.random.default_rng(11)
    X, U, h = compiled.check_states(arm, 6, rng)
    Y = rng.standard_normal(X.shape)
    H = hess(X, U, h, Y)
    ref = c_hessian.central_gradient_hessian(kernel, X, U, h, Y)
    scale = np.abs(ref).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(H - ref) <= 1e-6 * scale)
    np.testing.assert_allclose(H, H.transpose(0, 2, 1), rtol=0, atol=1e-12 * scale.max())
    assert np.array_equal(hess(X, U, h, Y), H)  # repeated calls agree
    # a multiplier scaled by 2 doubles the Hessian (it is linear in y)
    np.testing.assert_allclose(hess(X, U, h, 2 * Y), 2 * H, rtol=1e-13, atol=1e-13 * scale.max())


@pytest.mark.parametrize("kind", ["terminal-constraint", "energy-time"], ids=["fixed", "free"])
@pytest.mark.parametrize(("name", "integrator", "substeps"), CASES)
def test_compiled_curvature_matches_the_finite_difference_fallback(
    name, integrator, substeps, kind
):
    arm, kernel, hess = _kernel_and_hessian(name, integrator, substeps)
    nq = arm.nq
    x0, xg = np.zeros(arm.nx), np.r_[np.full(nq, 0.3), np.zeros(nq)]
    kw = dict(integrator=integrator, substeps=substeps, N=5, x0=x0, x_goal=xg)
    if kind == "terminal-constraint":
        kw["h"] = 0.02
    ms = MultipleShooting(make_ocp(kind, arm, **kw), kernel=kernel)
    rng = np.random.default_rng(5)
    X, U, h = compiled.check_states(arm, ms.N + 1, rng)
    z = ms.pack(X, U[:-1], 0.1 if ms.free_time else None)
    if ms.free_time:
        z[ms.iT] = rng.uniform(0.08, 0.12, ms.N + 1)  # distinct T copies: h from the stage's
    y = rng.standard_normal((ms.N, ms.nx))
    lin = ms.linearize(z)
    # force the compiled Hessian whatever its size: the one the kernel was asked for above
    kernel._stage_hessian = {c_hessian.MAX_INSTRUCTIONS: hess}
    H = dynamics_curvature(ms, z, y, lin)
    H_fd = fd_dynamics_curvature(ms, z[ms.ix[:-1]], z[ms.iu], ms.interval_lengths(z), y, lin)
    assert H.shape == H_fd.shape == (ms.N, ms.nb, ms.nb)
    scale = np.abs(H_fd).max()
    np.testing.assert_allclose(H, H_fd, rtol=0, atol=2e-5 * scale)
    assert np.abs(H - H_fd).max() > 0  # the two are different computations
    np.testing.assert_array_equal(dynamics_curvature(ms, z, y, lin, compiled=False), H_fd)


def test_size_limit_and_interpreted_kernel_fall_back() -> None:
    arm = Arm.from_urdf()
    heun = compiled.compiled_kernel(arm, Integrator("heun", 1))
    rk4 = compiled.compiled_kernel(arm, Integrator("rk4", 2))
    assert c_hessian.stage_hessian(heun) is not None  # small enough: used by default
    assert c_hessian.stage_hessian(rk4, max_instructions=1000) is None
    interpreted = InterpretedKernel(arm, Integrator("heun", 1))
    assert c_hessian.stage_hessian(interpreted) is None
    ms = MultipleShooting(make_ocp("energy-time", arm, integrator="heun", N=5), interpreted)
    z = ms.initial_guess()
    y = np.random.default_rng(2).standard_normal((ms.N, ms.nx))
    lin = ms.linearize(z)
    H = dynamics_curvature(ms, z, y, lin)
    H_fd = fd_dynamics_curvature(ms, z[ms.ix[:-1]], z[ms.iu], ms.interval_lengths(z), y, lin)
    np.testing.assert_array_equal(H, H_fd)


@pytest.mark.parametrize("kind", ["energy-time", "min-time"])
@pytest.mark.parametrize("task", [0, 1])
def test_sqp_iterates_agree_with_the_finite_difference_hessian(kind, task) -> None:
    arm = Arm.from_urdf()
    rng = np.random.default_rng(100 + task)
    q0, qg = rng.uniform(-2.0, 2.0, 2), rng.uniform(-2.0, 2.0, 2)
    ocp = make_ocp(kind, arm, integrator="heun", N=40, x0=np.r_[q0, 0, 0], x_goal=np.r_[qg, 0, 0])
    results = []
    for comp in (True, False):
        solver = SQPSolver(ocp)
        solver.ms.compiled_curvature = comp
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            results.append(solver.solve())
    exact, fd = results
    assert exact.status == fd.status == "converged"
    assert exact.objective == pytest.approx(fd.objective, rel=1e-8)
    assert abs(exact.iterations - fd.iterations) <= 3
