"""Model mismatch of a sweep: the controller's model from the plant's and sampled factors.

Names of the mismatch inputs (``mismatch.<what>``):

* closed-form arm (:class:`~arm_sqp.LagrangianArm`): ``mismatch.b1`` ... ``mismatch.b5``,
  ``mismatch.c1``, ``mismatch.g1``, ``mismatch.g2`` set that parameter of the controller's
  model (absolute values, as the report's b1 = 180, b2 = 45); ``mismatch.scale`` multiplies
  all of b1..b5, c1, g1, g2, which is what scaling every mass and inertia does;
* URDF arm (:class:`~arm_sqp.Arm`): ``mismatch.scale`` multiplies the masses, inertias and
  armature of every link (as :func:`arm_sqp.model.urdf_tools.scale_inertia`);
  ``mismatch.scale.<link>``
  the mass and inertia of one link, ``mismatch.mass.<link>`` its mass only,
  ``mismatch.inertia.<link>`` its rotational inertia only, ``mismatch.armature.<joint>`` one
  joint's armature.

The sampled factors define the controller's error completely (starting from the exact plant
model): the scenario's default error (b1 = 180, b2 = 45, or x0.9) applies only to sweeps that
sample no mismatch input.  ``mismatch.scale`` alone on a URDF arm is applied directly to the
Pinocchio model (spatial inertias and armature are linear in the factor, so this equals the
URDF rewrite, see ``tests/test_sweep_mismatch.py``) because a yourdfpy rewrite costs ~0.5 s;
per-link inputs go through :func:`arm_sqp.model.urdf_tools.scale_inertials`.
"""

from __future__ import annotations

from ..errors import InputError
from ..model.base import ArmModel
from ..model.lagrangian import LagrangianArm
from .spec import FACTOR_KINDS

CLOSED_FORM_PARAMETERS = ("b1", "b2", "b3", "b4", "b5", "c1", "g1", "g2")
"""Closed-form parameters a sweep may set; ``mismatch.scale`` multiplies all of them."""
LINK_KINDS = ("scale", "mass", "inertia")


def mismatch_names(model: ArmModel) -> list[str]:
    """Every ``mismatch.*`` input valid for ``model``."""
    if isinstance(model, LagrangianArm):
        return ["mismatch.scale", *(f"mismatch.{p}" for p in CLOSED_FORM_PARAMETERS)]
    names = ["mismatch.scale"]
    for kind in LINK_KINDS:
        names += [f"mismatch.{kind}.{link}" for link in link_names(model)]
    names += [f"mismatch.armature.{j}" for j in model.joint_names]
    return names


def link_names(model: ArmModel) -> list[str]:
    """Links of a URDF arm that carry an inertial (the Pinocchio body frames)."""
    import pinocchio as pin

    return [f.name for f in model.model.frames if f.type == pin.BODY]


def controller_model(plant: ArmModel, values: dict) -> ArmModel:
    """The controller's model: ``plant`` with the ``mismatch.*`` entries of ``values``."""
    factors = {
        k[len("mismatch.") :]: float(v) for k, v in values.items() if k.startswith("mismatch.")
    }
    for key, value in factors.items():
        if key.split(".")[0] in FACTOR_KINDS and not value > 0:
            raise InputError(f"mismatch.{key} must be a positive scale factor, got {value!r}")
    if isinstance(plant, LagrangianArm):
        scale = factors.pop("scale", 1.0)
        params = {p: getattr(plant, p) * scale for p in CLOSED_FORM_PARAMETERS}
        params.update(factors)
        return plant.with_parameters(**params)
    if set(factors) <= {"scale"}:
        return _scaled_arm(plant, factors.get("scale", 1.0))
    return _urdf_scaled_arm(plant, factors)


def _scaled_arm(arm, factor: float):
    """Copy of ``arm`` with every spatial inertia and the armature multiplied by ``factor``."""
    import pinocchio as pin

    from ..model.arm import Arm

    model = pin.Model(arm.model)
    for i in range(1, model.njoints):
        Y = model.inertias[i]
        model.inertias[i] = pin.Inertia(Y.mass * factor, Y.lever, Y.inertia * factor)
    model.armature = arm.model.armature * factor
    return Arm(
        model,
        urdf_path=arm.urdf_path,
        package_dirs=arm.package_dirs,
        locked_joints=arm.locked_joints,
        reference_configuration=arm.reference_configuration,
        end_effector=arm.ee_frame,
        name=f"{arm.name} (inertia x{factor:g})",
    )


def _urdf_scaled_arm(arm, factors: dict):
    """Per-link factors: the URDF rewritten by :func:`~arm_sqp.model.urdf_tools.scale_inertials`."""
    import numpy as np

    from ..model.arm import Arm
    from ..model.urdf_tools import scale_inertials

    scale = factors.pop("scale", 1.0)
    links = link_names(arm)
    mass = dict.fromkeys(links, scale)
    inertia = dict.fromkeys(links, scale)
    armature = arm.armature * scale
    for key, value in factors.items():
        kind, name = key.split(".", 1)
        if kind in ("scale", "mass"):
            mass[name] *= value
        if kind in ("scale", "inertia"):
            inertia[name] *= value
        if kind == "armature":
            armature[arm.joint_names.index(name)] *= value
    path = scale_inertials(arm.urdf_path, mass=mass, inertia=inertia, locked=arm.locked_joints)
    try:
        return Arm.from_urdf(
            path,
            armature=np.asarray(armature),
            locked_joints=arm.locked_joints,
            reference_configuration=arm.reference_configuration if arm.locked_joints else None,
            end_effector=arm.ee_frame,
            package_dirs=arm.package_dirs,
            name=f"{arm.name} (mismatch)",
        )
    finally:
        path.unlink(missing_ok=True)
