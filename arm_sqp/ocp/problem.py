"""Optimal control problems as plain, validated data, and the report's four problems.

An :class:`OCP` describes a rest-to-rest problem transcribed by direct multiple shooting with
``N`` intervals and piecewise-constant inputs::

    min   sum_{k<N} (x_k - x_g)' Q (x_k - x_g) + (u_k - u_r)' R (u_k - u_r)
          + (x_N - x_g)' P (x_N - x_g)
          + w_T t_f
    s.t.  x_0 = x0,   x_{k+1} = F(x_k, u_k, h),   x_N = x_g (if terminal_constraint),
          x_lower <= x_k <= x_upper,  u_lower <= u_k <= u_upper,
          h = t_f / N,  t_f fixed or free in [tf_min, tf_max].

Stage sums are plain sums over k, as in the report (not multiplied by h).  Bounds default to
the model's limits (URDF ``<limit>``: position, velocity, effort).

The input reference ``u_r`` is zero in the report.  The tracking problems (12) and (16) use
``u_r = G(q_goal)``, the torque that holds the goal at rest: for the report's upright goal
``G = 0`` (to 1e-13 Nm, so nothing changes), but for a goal held against gravity a zero
reference would make the closed loop settle where the torque and state penalties balance,
off the goal.  The energy problem (22) keeps ``u_r = 0`` (its ``u'Ru`` is the effort).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..dynamics.integrators import INTEGRATORS, Integrator
from ..dynamics.kernels import DYNAMICS
from ..errors import InputError, ProblemError
from ..limits import current_limits, format_bytes, how_to_raise, transcription_size
from ..model.base import ArmModel, as_count, as_float_array, as_scalar, as_vector

REPORT_X0 = np.array([-5.0, -4.0, 0.0, 0.0])
"""The report's start state (rad, rad, rad/s, rad/s)."""
REPORT_GOAL = np.array([np.pi / 2, 0.0, 0.0, 0.0])
"""The report's goal, the upper end position."""


def _weight(value, size: int, name: str) -> np.ndarray:
    """Scalar -> scalar * I, vector -> diag, matrix -> itself; must be symmetric PSD."""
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
    low = float(np.linalg.eigvalsh(arr).min())
    if low < -1e-12 * (1 + np.abs(arr).max()):
        raise InputError(
            f"weight {name} must be positive semi-definite, got smallest eigenvalue {low:g}"
        )
    return arr


def _check_size(nx: int, nu: int, N: int, free_time: bool, terminal_constraint: bool) -> None:
    """Refuse a transcription beyond :attr:`SizeLimits.variables`, saying how large it is."""
    size = transcription_size(
        nx, nu, N, free_time=free_time, terminal_constraint=terminal_constraint
    )
    limit = current_limits().variables
    if size["variables"] > limit:
        raise ProblemError(
            f"the OCP is too large: {N:,} intervals give {size['variables']:,} variables and "
            f"{size['constraints']:,} equality constraints (about "
            f"{format_bytes(size['bytes'])} of memory); the limit is {limit:,} variables "
            f"(a longer interval h or a smaller N helps; {how_to_raise('variables')})"
        )


@dataclass(frozen=True, eq=False)
class OCP:
    """A rest-to-rest optimal control problem (see the module docstring for the formulation).

    Parameters
    ----------
    model : ArmModel
        The arm (Pinocchio :class:`~arm_sqp.Arm` or closed-form :class:`~arm_sqp.LagrangianArm`).
    x0, x_goal : array (nx,)
        Start and goal state ``[q, dq]`` [rad, rad/s].
    N : int
        Number of shooting intervals.
    integrator : {"euler", "heun", "rk4"}
    substeps : int
        Integrator steps per interval.
    h : float
        Interval length [s] for a fixed final time ``t_f = N h``; ignored when ``free_time``.
    free_time : bool
        Final time is a decision variable (dynamics on ``h = t_f / N``).
    tf_bounds : (float, float)
        Bounds on a free ``t_f`` [s].
    tf_guess : float
        Initial guess of a free ``t_f`` [s].
    Q, R, P : scalar, vector or matrix
        Stage state weight, stage input weight, terminal weight (``P = 0``: none).
    u_ref : array (nu,), "gravity" or None
        Input reference of the ``R`` term [Nm]; ``"gravity"`` is ``G(q_goal)``; None is 0.
    terminal_constraint : bool
        Impose ``x_N = x_goal``.
    w_T : float
        Weight of ``t_f`` in the objective [1/s].
    x_lower, x_upper, u_lower, u_upper : array, optional
        Bounds; default from the model's limits (``inf`` entries mean unbounded).
    name : str
        Label used in logs and figures.
    dynamics : {"compiled", "interpreted"}
        How the integrator steps are evaluated: generated C of the model (an ``Arm``; falls
        back to the interpreted path with a warning when no C compiler is found) or the
        model's Python path (Pinocchio calls, or numpy for the closed form).  Same results
        to 1e-10; see :mod:`arm_sqp.dynamics.kernels`.
    """

    model: ArmModel
    x0: np.ndarray = field(default_factory=lambda: REPORT_X0.copy())
    x_goal: np.ndarray = field(default_factory=lambda: REPORT_GOAL.copy())
    N: int = 60
    integrator: str = "rk4"
    substeps: int = 1
    h: float = 0.05
    free_time: bool = False
    tf_bounds: tuple[float, float] = (0.1, 10.0)
    tf_guess: float = 3.0
    Q: np.ndarray | float = 10.0
    R: np.ndarray | float = 0.1
    P: np.ndarray | float = 0.0
    u_ref: np.ndarray | str | None = None
    terminal_constraint: bool = False
    w_T: float = 0.0
    x_lower: np.ndarray | None = None
    x_upper: np.ndarray | None = None
    u_lower: np.ndarray | None = None
    u_upper: np.ndarray | None = None
    name: str = "ocp"
    dynamics: str = "compiled"

    def __post_init__(self) -> None:
        m = self.model
        if not isinstance(m, ArmModel):
            raise InputError(f"model must be an ArmModel (Arm or LagrangianArm), got {type(m)}")
        if self.dynamics not in DYNAMICS:
            raise InputError(f"unknown dynamics {self.dynamics!r}; choose one of {DYNAMICS}")
        nx, nu = m.nx, m.nu
        setv = object.__setattr__
        setv(self, "x0", as_vector(self.x0, nx, "x0"))
        setv(self, "x_goal", as_vector(self.x_goal, nx, "x_goal"))
        try:
            setv(self, "N", as_count(self.N, "N (number of intervals)"))
        except InputError as exc:
            raise ProblemError(str(exc)) from None
        _check_size(nx, nu, self.N, bool(self.free_time), bool(self.terminal_constraint))
        if not isinstance(self.integrator, str) or self.integrator not in INTEGRATORS:
            raise InputError(f"unknown integrator {self.integrator!r}; choose from {INTEGRATORS}")
        setv(self, "substeps", Integrator(self.integrator, self.substeps).substeps)
        setv(self, "h", as_scalar(self.h, "interval length h [s]", finite=False))
        if not self.free_time and not (np.isfinite(self.h) and self.h > 0):
            raise ProblemError(f"interval length h must be positive and finite, got {self.h}")
        bounds = as_float_array(self.tf_bounds, "tf_bounds (tf_min, tf_max) [s]")
        if bounds.shape != (2,):
            raise ProblemError(
                f"tf_bounds must be two numbers (tf_min, tf_max) [s], got {self.tf_bounds!r}"
            )
        lo_t, hi_t = (float(v) for v in bounds)
        if not (np.isfinite(lo_t) and np.isfinite(hi_t) and 0 < lo_t <= hi_t):
            raise ProblemError(f"tf_bounds must satisfy 0 < tf_min <= tf_max, got {self.tf_bounds}")
        setv(self, "tf_bounds", (lo_t, hi_t))
        setv(self, "tf_guess", as_scalar(self.tf_guess, "tf_guess [s]", finite=False))
        if self.free_time and not (lo_t <= self.tf_guess <= hi_t):
            raise ProblemError(f"tf_guess {self.tf_guess} lies outside tf_bounds {self.tf_bounds}")
        for key, size in (("Q", nx), ("R", nu), ("P", nx)):
            setv(self, key, _weight(getattr(self, key), size, key))
        if self.u_ref is None:
            setv(self, "u_ref", np.zeros(nu))
        elif isinstance(self.u_ref, str):
            if self.u_ref != "gravity":
                raise InputError(f"u_ref must be an array, 'gravity' or None, got {self.u_ref!r}")
            setv(self, "u_ref", np.asarray(m.gravity(self.x_goal[: m.nq]), dtype=float))
        else:
            setv(self, "u_ref", as_vector(self.u_ref, nu, "u_ref"))
        setv(self, "w_T", as_scalar(self.w_T, "w_T (weight of t_f) [1/s]", finite=False))
        if not (np.isfinite(self.w_T) and self.w_T >= 0):
            raise InputError(f"w_T must be a non-negative number, got {self.w_T}")
        defaults = {
            "x_lower": np.concatenate([m.position_lower, -m.velocity_limit]),
            "x_upper": np.concatenate([m.position_upper, m.velocity_limit]),
            "u_lower": -np.asarray(m.effort_limit, dtype=float),
            "u_upper": np.asarray(m.effort_limit, dtype=float),
        }
        for key, default in defaults.items():
            value = default if getattr(self, key) is None else getattr(self, key)
            arr = as_float_array(value, key).reshape(-1)
            size = nx if key.startswith("x") else nu
            if arr.shape != (size,) or np.any(np.isnan(arr)):
                raise InputError(f"{key} must have shape ({size},) without NaN, got {arr}")
            setv(self, key, arr)
        for lo, hi, label in (
            (self.x_lower, self.x_upper, "state bounds x_lower > x_upper"),
            (self.u_lower, self.u_upper, "input bounds u_lower > u_upper"),
        ):
            bad = np.flatnonzero(lo > hi)
            if bad.size:
                i = int(bad[0])
                raise ProblemError(f"{label} at index {i}: {lo[i]} > {hi[i]}")
        if not np.any(self.x_goal[m.nq :]):  # a rest goal must be holdable within the bounds
            hold = np.asarray(m.gravity(self.x_goal[: m.nq]), dtype=float)
            bad = np.flatnonzero((hold < self.u_lower - 1e-9) | (hold > self.u_upper + 1e-9))
            if bad.size:
                i = int(bad[0])
                raise ProblemError(
                    f"the goal cannot be held at rest: joint {i} needs {hold[i]:.6g} against "
                    f"gravity, outside the input bounds [{self.u_lower[i]}, {self.u_upper[i]}]"
                )
        for vec, label in ((self.x0, "start x0"), (self.x_goal, "goal x_goal")):
            out = np.flatnonzero((vec < self.x_lower - 1e-12) | (vec > self.x_upper + 1e-12))
            if out.size:
                i = int(out[0])
                raise ProblemError(
                    f"{label} is outside the state bounds at index {i}: {vec[i]} not in "
                    f"[{self.x_lower[i]}, {self.x_upper[i]}]"
                )

    @property
    def t_final(self) -> float | None:
        """Final time [s] of a fixed-time problem (``None`` when it is free)."""
        return None if self.free_time else self.N * self.h

    def make_integrator(self) -> Integrator:
        return Integrator(self.integrator, self.substeps)

    def with_options(self, **changes) -> OCP:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)
