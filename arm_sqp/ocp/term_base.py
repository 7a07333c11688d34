"""What every term of :mod:`arm_sqp.ocp.terms` and :mod:`arm_sqp.ocp.constraints` shares: the
evaluation context, the weight validation and the frame lookup."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError, ProblemError
from ..model.base import ArmModel, as_float_array, as_vector

STAGES = ("running", "terminal", "final_time")
"""Where a cost term is summed: every stage, the last node, or on ``t_f``."""


def weight_matrix(value, size: int, name: str) -> np.ndarray:
    """A weight as a ``(size, size)`` matrix: scalar -> scalar * I, vector -> diag, matrix ->
    itself; it must be finite, symmetric and positive semi-definite (InputError naming
    ``name`` otherwise)."""
    arr = as_float_array(value, f"weight {name}")
    if arr.ndim == 0 and np.isfinite(arr):
        arr = float(arr) * np.eye(size)
    elif arr.ndim == 1:
        arr = np.diag(as_vector(arr, size, name))
    if arr.shape != (size, size) or not np.all(np.isfinite(arr)):
        shown = arr.tolist() if arr.size <= 16 else f"an array of shape {arr.shape}"
        raise InputError(
            f"weight {name} must be a finite scalar, ({size},) or ({size}, {size}), got {shown}"
        )
    if not np.allclose(arr, arr.T):
        raise InputError(f"weight {name} must be symmetric, got {arr.tolist()}")
    arr = 0.5 * (arr + arr.T)  # (exactly symmetric: W r = r W; unchanged if it was)
    low = float(np.linalg.eigvalsh(arr).min())
    if low < -1e-12 * (1 + np.abs(arr).max()):
        raise InputError(
            f"weight {name} must be positive semi-definite, got smallest eigenvalue {low:g}"
        )
    return arr


@dataclass(frozen=True)
class TermContext:
    """What a term is evaluated against: the controller's model (its kinematics) and the
    OCP's defaults for references (``x_goal``, ``u_ref`` [Nm])."""

    model: ArmModel
    x_goal: np.ndarray
    u_ref: np.ndarray

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def nx(self) -> int:
        return self.model.nx

    @property
    def nu(self) -> int:
        return self.model.nu


def _frame(model: ArmModel, frame, term: str) -> str:
    """``frame`` (None: the end effector) checked against the model's frames."""
    name = model.ee_frame if frame is None else frame
    try:
        model.frame_ids(name)
    except InputError as exc:
        raise ProblemError(f"{term}: {exc}") from None
    return name


def _frames(model: ArmModel, frames, term: str) -> tuple[str, ...]:
    if frames is None or isinstance(frames, str):
        return (_frame(model, frames, term),)
    out = tuple(_frame(model, f, term) for f in frames)
    if not out:
        raise InputError(f"{term}: frames must be None (the end effector), a name or names")
    return out
