"""The arm as Meshcat draws it: its visual geometry from the URDF (reduced like the arm's
model when joints are locked) and its reach, which sizes the camera distance and markers."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from ..errors import ModelError


def visual_models(arm: Any) -> pin.GeometryModel:
    """Build the visual geometry of ``arm``, reduced like ``arm.model`` when joints are locked.

    Parameters
    ----------
    arm : arm_sqp.Arm
        Uses ``urdf_path``, ``package_dirs`` (where meshes are found), ``model``,
        ``locked_joints`` (joint names) and ``reference_configuration`` (q of the full model,
        shape (nq_full,), [rad] or [m]).

    Returns
    -------
    pin.GeometryModel
        Visual geometry whose parent joints and frames refer to ``arm.model``.

    Raises
    ------
    ModelError
        When the URDF cannot be read, a locked joint is unknown, or the rebuilt model does not
        match ``arm.model`` (different joints or frames).
    """
    try:
        full, visual = pin.buildModelsFromUrdf(
            str(arm.urdf_path), list(arm.package_dirs), geometry_types=pin.GeometryType.VISUAL
        )
    except (RuntimeError, ValueError) as exc:
        raise ModelError(f"cannot read the visuals of {arm.urdf_path}: {exc}") from exc
    model = full
    locked = tuple(arm.locked_joints)
    if locked:
        unknown = [name for name in locked if not full.existJointName(name)]
        if unknown:
            raise ModelError(f"locked joints {unknown} are not joints of {arm.urdf_path}")
        q_ref = np.asarray(arm.reference_configuration, dtype=float)
        if q_ref.shape != (full.nq,):
            raise ModelError(
                f"reference_configuration has shape {q_ref.shape}, the full model of "
                f"{arm.urdf_path} needs ({full.nq},)"
            )
        ids = [full.getJointId(name) for name in locked]
        model, visual = pin.buildReducedModel(full, visual, ids, q_ref)
    if list(model.names) != list(arm.model.names) or model.nframes != arm.model.nframes:
        raise ModelError(
            f"the visual model rebuilt from {arm.urdf_path} (joints {list(model.names)[1:]}) "
            f"does not match arm.model (joints {list(arm.model.names)[1:]}); build the Arm "
            "from this URDF with the same locked joints"
        )
    return visual


def reach_of(model: pin.Model) -> float:
    """Upper bound [m] of the distance from the base to any frame, from the kinematic tree."""
    bound = np.zeros(model.njoints)
    for j in range(1, model.njoints):
        bound[j] = bound[model.parents[j]] + np.linalg.norm(model.jointPlacements[j].translation)
    return float(
        max(bound[f.parentJoint] + np.linalg.norm(f.placement.translation) for f in model.frames)
    )


__all__ = ["reach_of", "visual_models"]
