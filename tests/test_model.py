"""Pinocchio (`Arm.from_urdf()` on the packaged URDF) against the report's closed form.

The closed form is an independent implementation of the same arm: B, C, G, ddq and every
Jacobian must agree to rounding.  The sign of c1 is settled here: Pinocchio equals the closed
form with c1 = +25, for which ``dB/dt - 2C`` is skew-symmetric and energy is conserved; Table I's
c1 = -25 breaks both.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arm_sqp import PACKAGED_URDF, Arm, LagrangianArm
from arm_sqp.dynamics.integrators import Integrator
from fd import central_difference

QMAX, VMAX, UMAX = 2 * np.pi, 1.5 * np.pi, 1000.0  # documented ranges of the states
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def pin_arm() -> Arm:
    return Arm.from_urdf()


@pytest.fixture(scope="module")
def exact() -> LagrangianArm:
    return LagrangianArm.exact()


def random_states(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(-QMAX, QMAX, (n, 2))
    v = rng.uniform(-VMAX, VMAX, (n, 2))
    u = rng.uniform(-UMAX, UMAX, (n, 2))
    return np.hstack([q, v]), u


def rel_err(a, b) -> float:
    a, b = np.asarray(a), np.asarray(b)
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1.0))


# -- Pinocchio == closed form ----------------------------------------------------------------
def test_pinocchio_equals_closed_form(pin_arm, exact):
    X, U = random_states(200, seed=1)
    for x, u in zip(X, U, strict=True):
        q, v = x[:2], x[2:]
        assert rel_err(pin_arm.mass_matrix(q), exact.mass_matrix(q)) < 1e-9
        assert rel_err(pin_arm.coriolis_matrix(q, v), exact.coriolis_matrix(q, v)) < 1e-9
        assert rel_err(pin_arm.gravity(q), exact.gravity(q)) < 1e-9
        assert rel_err(pin_arm.forward_dynamics(q, v, u), exact.forward_dynamics(q, v, u)) < 1e-9
    assert rel_err(pin_arm.dynamics(X, U), exact.dynamics(X, U)) < 1e-9


def test_gravity_derivative(pin_arm, exact):
    """``dG/dq``: Pinocchio's analytic derivative (Arm) against central differences of G
    (test-side), and against the closed form's own differences (the base class); the UR5's
    too."""
    from arm_sqp.model.robots import load_robot

    X, _ = random_states(20, seed=4)
    for q in X[:, :2]:
        K = pin_arm.gravity_derivative(q)
        assert K.shape == (2, 2)
        assert rel_err(K, central_difference(pin_arm.gravity, q)) < 1e-7
        assert rel_err(exact.gravity_derivative(q), K) < 1e-7
    ur5 = load_robot("ur5")
    q = np.random.default_rng(5).uniform(-np.pi, np.pi, ur5.nq)
    K = ur5.gravity_derivative(q)
    assert rel_err(K, central_difference(ur5.gravity, q)) < 1e-7
    assert np.allclose(K, K.T, atol=1e-9 * np.abs(K).max())  # a Hessian (of the potential)


def test_table_i_differs_by_the_sign_of_c1(pin_arm):
    table = LagrangianArm.table_i()
    assert table.c1 == -25.0
    # Table I with the physical sign (and unrounded b1, g2) is exactly Pinocchio
    fixed = table.with_parameters(c1=25.0, b1=200.01, g2=245.25)
    X, _ = random_states(50, seed=2)
    worst_c = 0.0
    for x in X:
        q, v = x[:2], x[2:]
        C_pin = pin_arm.coriolis_matrix(q, v)
        assert rel_err(table.coriolis_matrix(q, v), -C_pin) < 1e-9
        assert rel_err(fixed.coriolis_matrix(q, v), C_pin) < 1e-9
        assert rel_err(fixed.mass_matrix(q), pin_arm.mass_matrix(q)) < 1e-9
        # B and G differ only by Table I's rounding (b1 200.0 vs 200.01, g2 245.3 vs 245.25)
        assert rel_err(table.mass_matrix(q), pin_arm.mass_matrix(q)) < 1e-4
        assert rel_err(table.gravity(q), pin_arm.gravity(q)) < 1e-3
        worst_c = max(worst_c, rel_err(table.coriolis_matrix(q, v), C_pin))
    assert worst_c > 1.0  # the sign flip is not a rounding effect


# -- Jacobians ---------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["pinocchio", "closed_form", "table_i"])
def test_dynamics_jacobians_vs_finite_differences(which, pin_arm, exact):
    model = {"pinocchio": pin_arm, "closed_form": exact, "table_i": LagrangianArm.table_i()}[which]
    X, U = random_states(20, seed=3)
    f, A, B = model.dynamics_jacobians(X, U)
    assert f.shape == (20, 4) and A.shape == (20, 4, 4) and B.shape == (20, 4, 2)
    for k in range(20):
        A_fd = central_difference(lambda x, k=k: model.dynamics(x, U[k]), X[k], eps=1e-6)
        B_fd = central_difference(lambda u, k=k: model.dynamics(X[k], u), U[k], eps=1e-3)
        scale_a = max(np.abs(A_fd).max(), 1.0)
        np.testing.assert_allclose(A[k], A_fd, rtol=0, atol=1e-6 * scale_a)
        np.testing.assert_allclose(B[k], B_fd, rtol=0, atol=1e-9)


def test_pinocchio_and_closed_form_jacobians_agree(pin_arm, exact):
    X, U = random_states(100, seed=4)
    for a, b in zip(pin_arm.dynamics_jacobians(X, U), exact.dynamics_jacobians(X, U), strict=True):
        assert rel_err(a, b) < 1e-9


# -- passivity and energy ----------------------------------------------------------------------
def _skew_defect(model, q: np.ndarray, v: np.ndarray, eps: float = 1e-6) -> float:
    """``|| N + N' ||`` for ``N = dB/dt - 2C``, dB/dt by central differences along dq."""
    dB = (model.mass_matrix(q + eps * v) - model.mass_matrix(q - eps * v)) / (2 * eps)
    N = dB - 2 * model.coriolis_matrix(q, v)
    return float(np.abs(N + N.T).max())


@pytest.mark.parametrize("which", ["pinocchio", "closed_form"])
def test_physical_sign_is_skew_symmetric(which, pin_arm, exact):
    model = pin_arm if which == "pinocchio" else exact
    X, _ = random_states(50, seed=5)
    for x in X:
        assert _skew_defect(model, x[:2], x[2:]) < 1e-6


def test_table_i_sign_is_not_skew_symmetric():
    table = LagrangianArm.table_i()
    X, _ = random_states(50, seed=5)
    defects = [_skew_defect(table, x[:2], x[2:]) for x in X]
    assert np.median(defects) > 10.0  # O(c1 |dq|) = tens of kg m^2/s, not rounding


def test_energy_conserved_only_with_the_physical_sign(pin_arm, exact):
    x0 = np.array([-5.0, -4.0, 1.0, -2.0])
    U = np.zeros((3000, 2))  # 3 s with tau = 0
    rk4 = Integrator("rk4")
    drifts = {}
    for name, model in (
        ("pinocchio", pin_arm),
        ("closed_form", exact),
        ("table_i", LagrangianArm.table_i()),
    ):
        X = rk4.simulate(model, x0, U, 1e-3)
        E = model.energy(X)
        drifts[name] = np.abs(E - E[0]).max() / abs(E[0])
        assert np.abs(X[:, 2:]).max() > 3.0  # the arm really moves
    assert drifts["pinocchio"] < 1e-10
    assert drifts["closed_form"] < 1e-10
    assert drifts["table_i"] > 0.1  # Table I's sign injects/removes energy


# -- kinematics, URDF, armature ------------------------------------------------------------------
def test_end_effector_position(pin_arm, exact):
    X, _ = random_states(50, seed=6)
    q1, q2 = X[:, 0], X[:, 1]
    expected = np.stack(
        [np.cos(q1) + np.cos(q1 + q2), np.zeros_like(q1), np.sin(q1) + np.sin(q1 + q2)], axis=1
    )
    np.testing.assert_allclose(pin_arm.end_effector(X[:, :2]), expected, atol=1e-12)
    np.testing.assert_allclose(exact.end_effector(X[:, :2]), expected, atol=1e-12)
    np.testing.assert_allclose(pin_arm.end_effector([np.pi / 2, 0.0]), [0, 0, 2], atol=1e-12)
    assert pin_arm.ee_frame == "ee"


def test_top_level_urdf_is_the_packaged_one():
    assert (REPO / "urdf" / "two_link.urdf").read_bytes() == PACKAGED_URDF.read_bytes()


def test_armature_comes_from_the_urdf(pin_arm, tmp_path):
    tree = ET.parse(PACKAGED_URDF)
    removed = 0
    for joint in tree.getroot().iter("joint"):
        for element in joint.findall("armature"):
            joint.remove(element)
            removed += 1
    assert removed == 2
    path = tmp_path / "no_armature.urdf"
    tree.write(path)
    bare = Arm.from_urdf(path)
    np.testing.assert_array_equal(pin_arm.armature, [100.0, 99.0])
    np.testing.assert_array_equal(bare.armature, [0.0, 0.0])
    for x in random_states(20, seed=7)[0]:
        diff = pin_arm.mass_matrix(x[:2]) - bare.mass_matrix(x[:2])
        np.testing.assert_allclose(diff, np.diag([100.0, 99.0]), rtol=0, atol=1e-10)


def test_armature_override(pin_arm):
    q = np.array([0.4, -1.1])
    zero = Arm.from_urdf(armature=[0.0, 0.0])
    np.testing.assert_allclose(
        pin_arm.mass_matrix(q) - zero.mass_matrix(q), np.diag([100.0, 99.0]), atol=1e-10
    )
    partial = Arm.from_urdf(armature={"joint2": 50.0})
    np.testing.assert_array_equal(partial.armature, [100.0, 50.0])
    np.testing.assert_allclose(
        pin_arm.mass_matrix(q) - partial.mass_matrix(q), np.diag([0.0, 49.0]), atol=1e-10
    )
    # the override reaches the dynamics (ABA), not only CRBA
    x, u = np.array([0.4, -1.1, 0.5, -0.3]), np.array([100.0, -50.0])
    expected = LagrangianArm.exact().with_parameters(b1=100.01, b5=23.5)
    assert rel_err(zero.dynamics(x, u), expected.dynamics(x, u)) < 1e-9


@pytest.mark.parametrize("which", ["pinocchio", "closed_form"])
def test_batched_equals_unbatched(which, pin_arm, exact):
    model = pin_arm if which == "pinocchio" else exact
    X, U = random_states(13, seed=8)
    f_b = model.dynamics(X, U)
    f_j, A_j, B_j = model.dynamics_jacobians(X, U)
    for k in range(13):
        np.testing.assert_array_equal(model.dynamics(X[k], U[k]), f_b[k])
        f1, A1, B1 = model.dynamics_jacobians(X[k], U[k])
        np.testing.assert_array_equal(f1, f_j[k])
        np.testing.assert_array_equal(A1, A_j[k])
        np.testing.assert_array_equal(B1, B_j[k])
    # one input broadcast to every state
    np.testing.assert_allclose(model.dynamics(X, U[0]), model.dynamics(X, np.tile(U[0], (13, 1))))
    if which == "closed_form":
        Ms = model.mass_matrix(X[:, :2])
        for k in range(13):
            np.testing.assert_array_equal(Ms[k], model.mass_matrix(X[k, :2]))


# -- property-based ----------------------------------------------------------------------------
_angle = st.floats(-QMAX, QMAX, allow_nan=False)
_rate = st.floats(-VMAX, VMAX, allow_nan=False)
_torque = st.floats(-UMAX, UMAX, allow_nan=False)
_PIN = Arm.from_urdf()
_EXACT = LagrangianArm.exact()


@settings(max_examples=300, deadline=None, derandomize=True)
@given(q1=_angle, q2=_angle, v1=_rate, v2=_rate, t1=_torque, t2=_torque)
def test_property_pinocchio_equals_closed_form(q1, q2, v1, v2, t1, t2):
    q, v, tau = np.array([q1, q2]), np.array([v1, v2]), np.array([t1, t2])
    assert rel_err(_PIN.mass_matrix(q), _EXACT.mass_matrix(q)) < 1e-9
    assert rel_err(_PIN.coriolis_matrix(q, v), _EXACT.coriolis_matrix(q, v)) < 1e-9
    assert rel_err(_PIN.gravity(q), _EXACT.gravity(q)) < 1e-9
    assert rel_err(_PIN.forward_dynamics(q, v, tau), _EXACT.forward_dynamics(q, v, tau)) < 1e-9


@settings(max_examples=300, deadline=None, derandomize=True)
@given(q1=_angle, q2=_angle)
def test_property_mass_matrix_symmetric_positive_definite(q1, q2):
    q = np.array([q1, q2])
    for model in (_PIN, _EXACT, LagrangianArm.table_i()):
        M = model.mass_matrix(q)
        np.testing.assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 100.0  # the minimum over q2 is ~106, at q2 = 0
