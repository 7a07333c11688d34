"""Mismatched controller models of sweeps, checked against independent constructions: the URDF
rewritten by urdf_tools, Pinocchio inertias edited by hand, the closed form against the URDF."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from arm_sqp import Arm, LagrangianArm
from arm_sqp.errors import InputError
from arm_sqp.model.urdf_tools import scale_inertia, scale_inertials
from arm_sqp.sweep.mismatch import controller_model, mismatch_names

RNG = np.random.default_rng(7)
Q = RNG.uniform(-3, 3, (6, 2))
V = RNG.uniform(-2, 2, (6, 2))


def terms(model):
    return (
        np.array([model.mass_matrix(q) for q in Q]),
        np.array([model.coriolis_matrix(q, v) for q, v in zip(Q, V, strict=True)]),
        np.array([model.gravity(q) for q in Q]),
    )


def assert_same_dynamics(a, b, rtol=1e-12):
    for x, y in zip(terms(a), terms(b), strict=True):
        np.testing.assert_allclose(x, y, rtol=rtol, atol=1e-10)


@pytest.fixture(scope="module")
def arm():
    return Arm.from_urdf()


@pytest.mark.parametrize("factor", [0.8, 1.17])
def test_scale_on_the_pinocchio_model_equals_the_rewritten_urdf(arm, factor):
    fast = controller_model(arm, {"mismatch.scale": factor})
    path = scale_inertia(arm.urdf_path, factor)
    try:
        slow = Arm.from_urdf(path)
    finally:
        path.unlink()
    assert_same_dynamics(fast, slow)
    assert not np.allclose(terms(fast)[0], terms(arm)[0])  # it did change the model


def test_closed_form_scale_equals_the_scaled_urdf(arm):
    cf = controller_model(LagrangianArm.exact(), {"mismatch.scale": 0.85})
    urdf = controller_model(arm, {"mismatch.scale": 0.85})
    assert_same_dynamics(cf, urdf, rtol=1e-9)


def test_closed_form_parameters_are_set():
    m = controller_model(LagrangianArm.exact(), {"mismatch.b1": 180.0, "mismatch.b2": 45.0})
    assert (m.b1, m.b2, m.b3) == (180.0, 45.0, LagrangianArm.exact().b3)


def test_per_link_mass_and_inertia_match_edited_pinocchio_inertias(arm):
    """link2 is the body of joint2 (the ``ee`` frame carries no inertial)."""
    got = controller_model(
        arm, {"mismatch.mass.link2": 1.3, "mismatch.inertia.link2": 0.7, "mismatch.scale": 0.9}
    )
    model = pin.Model(arm.model)
    for i in range(1, model.njoints):
        Y = model.inertias[i]
        mass, inertia = Y.mass * 0.9, Y.inertia * 0.9
        if i == model.getJointId("joint2"):
            mass, inertia = mass * 1.3, inertia * 0.7
        model.inertias[i] = pin.Inertia(mass, Y.lever, inertia)
    model.armature = arm.model.armature * 0.9
    want = Arm(model, urdf_path=arm.urdf_path)
    assert_same_dynamics(got, want)


def test_armature_per_joint(arm):
    got = controller_model(arm, {"mismatch.armature.joint1": 0.5})
    np.testing.assert_allclose(got.armature, arm.armature * [0.5, 1.0])


def test_names_and_bad_factors(arm):
    names = mismatch_names(arm)
    assert "mismatch.scale.link1" in names and "mismatch.armature.joint2" in names
    assert "mismatch.b1" in mismatch_names(LagrangianArm.exact())
    with pytest.raises(InputError, match="positive"):
        controller_model(arm, {"mismatch.scale": 0.0})
    with pytest.raises(InputError, match="positive"):
        scale_inertials(arm.urdf_path, mass={"link1": -1.0})
