"""The default rest-to-rest task of an arm: the report's start and goal on the report's arm,
elsewhere a short move from the neutral pose.

Commands and configurations that are not given a start or a goal take them from here, so
every arm runs with the same calls (``ClosedLoopConfig.for_model``, the CLI, sweeps).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .problem import REPORT_GOAL, REPORT_X0

GOAL_STEP = 0.5
"""Default goal offset of each joint from the start for arms other than the report's [rad/m]."""


def is_report_arm(model) -> bool:
    """Whether ``model`` is the report's two-link arm: the closed form, or the packaged URDF
    loaded without locked joints."""
    from ..model.arm import PACKAGED_URDF, Arm
    from ..model.lagrangian import LagrangianArm

    if isinstance(model, LagrangianArm):
        return True
    if isinstance(model, Arm):
        same = Path(model.urdf_path).resolve() == PACKAGED_URDF.resolve()
        return same and not model.locked_joints
    return False


def default_rest_task(model, report: bool | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(x0, x_goal)``, both at rest: the report's on its arm, otherwise the neutral pose
    (clipped into the joint range) and a goal ``GOAL_STEP`` away per joint, toward the middle
    of the range and at most a quarter of it.

    ``report`` says whether ``model`` is the report's arm (default :func:`is_report_arm`).
    """
    if report is None:
        report = is_report_arm(model)
    if report:
        return REPORT_X0.copy(), REPORT_GOAL.copy()
    lo, hi = np.asarray(model.position_lower), np.asarray(model.position_upper)
    pin_model = getattr(model, "model", None)
    if pin_model is not None and hasattr(pin_model, "njoints"):
        import pinocchio as pin

        q0 = np.array(pin.neutral(pin_model), dtype=float)
    else:
        q0 = np.zeros(model.nq)
    q0 = np.clip(q0, lo, hi)
    bounded = np.isfinite(lo) & np.isfinite(hi)
    span = np.where(bounded, hi - lo, np.inf)
    step = np.minimum(GOAL_STEP, 0.25 * span)
    mid = np.where(bounded, 0.5 * (np.where(bounded, lo, 0.0) + np.where(bounded, hi, 0.0)), np.inf)
    direction = np.where(mid >= q0, 1.0, -1.0)
    qg = np.clip(q0 + direction * step, lo, hi)
    zeros = np.zeros(model.nq)
    return np.concatenate([q0, zeros]), np.concatenate([qg, zeros])
