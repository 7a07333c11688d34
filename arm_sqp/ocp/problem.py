"""Optimal control problems as plain, validated data (presets: :mod:`arm_sqp.ocp.presets`).

An :class:`OCP` describes a rest-to-rest problem transcribed by direct multiple shooting with
``N`` intervals and piecewise-constant inputs::

    min   sum_{k<N} (x_k - x_g)' Q (x_k - x_g) + (u_k - u_r)' R (u_k - u_r)
          + (x_N - x_g)' P (x_N - x_g)
          + w_T t_f
          + the cost terms of ``costs`` (:mod:`arm_sqp.ocp.terms`)
    s.t.  x_0 = x0,   x_{k+1} = F(x_k, u_k, h),   x_N = x_g (if terminal_constraint),
          x_lower <= x_k <= x_upper,  u_lower <= u_k <= u_upper,
          g(x_k) <= 0 for k = 1..N (the path constraints of ``constraints``),
          h = t_f / N,  t_f fixed or free in [tf_min, tf_max].

The quadratic fields ``Q, R, P, w_T, u_ref`` are terms too: :meth:`OCP.cost_terms` lists
them (those with a non-zero weight) before the extra ``costs``, and the transcription sees
only that list; :meth:`OCP.constraint_terms` likewise lists the bounds, the terminal
constraint and the path constraints.

Stage sums are plain sums over k, as in the report (not multiplied by h).  Bounds default to
the model's limits (URDF ``<limit>``: position, velocity, effort).

The input reference ``u_r`` is zero in the report.  The tracking problems (12) and (16) use
``u_r = G(q_goal)``, the torque that holds the goal at rest: for the report's upright goal
``G = 0`` (to 1e-13 Nm, so nothing changes), but for a goal held against gravity a zero
reference would make the closed loop settle where the torque and state penalties balance,
off the goal.  The energy problem (22) keeps ``u_r = 0`` (its ``u'Ru`` is the effort).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..dynamics.integrators import INTEGRATORS, Integrator
from ..dynamics.kernels import DYNAMICS
from ..errors import InputError, ProblemError
from ..limits import current_limits, format_bytes, how_to_raise, transcription_size
from ..model.base import ArmModel, as_count, as_float_array, as_scalar, as_vector
from .terms import (
    ConstraintTerm,
    CostTerm,
    FinalTimeCost,
    FramePositionCost,
    InputCost,
    JointBounds,
    PathConstraint,
    StateCost,
    TermContext,
    TerminalConstraint,
    TerminalInequality,
    TerminalStateCost,
    weight_matrix,
)

REPORT_X0 = np.array([-5.0, -4.0, 0.0, 0.0])
"""The report's start state (rad, rad, rad/s, rad/s)."""
REPORT_GOAL = np.array([np.pi / 2, 0.0, 0.0, 0.0])
"""The report's goal, the upper end position."""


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
    x0, x_goal : array (nx,) or None
        Start and goal state ``[q, dq]`` [rad, rad/s]; ``None`` (default): the arm's default
        rest task (:func:`~arm_sqp.ocp.rest_task.default_rest_task`: the report's start and
        goal on the report's arm), as the CLI and ``ClosedLoopConfig`` take it.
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
    costs : tuple of CostTerm
        Cost terms added to the quadratic ones (:mod:`arm_sqp.ocp.terms`): frame targets, ...
    constraints : tuple of PathConstraint or TerminalInequality
        Path inequalities ``g(x_k) <= 0`` at nodes 1..N (:class:`~arm_sqp.ocp.terms.KeepOutSphere`,
        :class:`~arm_sqp.ocp.terms.HalfSpace`).  Refused when one holds a frame inside at the
        start or the goal (an obstacle there, a floor above it): no trajectory could meet it.
        Inequalities of the last node alone (:class:`~arm_sqp.ocp.terms.TerminalRegion`);
        refused when the goal itself violates one.
    """

    model: ArmModel
    x0: np.ndarray | None = None
    x_goal: np.ndarray | None = None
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
    costs: tuple = ()
    constraints: tuple = ()

    def __post_init__(self) -> None:
        m = self.model
        if not isinstance(m, ArmModel):
            raise InputError(f"model must be an ArmModel (Arm or LagrangianArm), got {type(m)}")
        if self.dynamics not in DYNAMICS:
            raise InputError(f"unknown dynamics {self.dynamics!r}; choose one of {DYNAMICS}")
        nx, nu = m.nx, m.nu
        setv = object.__setattr__
        if self.x0 is None or self.x_goal is None:
            from .rest_task import default_rest_task

            x0, x_goal = default_rest_task(m)
            setv(self, "x0", x0 if self.x0 is None else self.x0)
            setv(self, "x_goal", x_goal if self.x_goal is None else self.x_goal)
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
            setv(self, key, weight_matrix(getattr(self, key), size, key))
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
        self._bind_terms()

    # -- terms ------------------------------------------------------------------------------
    def term_context(self) -> TermContext:
        """What the terms are evaluated against (model, goal, input reference)."""
        return TermContext(self.model, self.x_goal, self.u_ref)

    def _bind_terms(self) -> None:
        """Validate ``costs`` and ``constraints`` and keep their bound copies."""
        ctx = self.term_context()
        bases = {"costs": CostTerm, "constraints": (PathConstraint, TerminalInequality)}
        for key, base in bases.items():
            value = getattr(self, key)
            if isinstance(value, (CostTerm, ConstraintTerm)):
                value = (value,)
            try:
                value = tuple(value)
            except TypeError:
                raise InputError(f"{key} must be a sequence of terms, got {value!r:.80}") from None
            for term in value:
                if isinstance(term, (JointBounds, TerminalConstraint)):
                    raise InputError(
                        f"{key}: {type(term).__name__} is given by the OCP's fields (x_lower, "
                        "x_upper, u_lower, u_upper, terminal_constraint), not as a term"
                    )
                if not isinstance(term, base):
                    kinds = " or ".join(
                        b.__name__ for b in (base if isinstance(base, tuple) else (base,))
                    )
                    raise InputError(
                        f"{key} must hold {kinds} objects (arm_sqp.ocp.terms), got {term!r:.80}"
                    )
            object.__setattr__(self, key, value)
        costs = tuple(t.bind(ctx) for t in self.costs)
        for t in costs:
            if t.stage == "final_time" and not self.free_time:
                raise ProblemError(
                    f"cost term {t.name!r} (FinalTimeCost) needs a free final time "
                    "(free_time=True); this OCP has t_f fixed at N h"
                )
        paths = tuple(t.bind(ctx) for t in self.constraints if isinstance(t, PathConstraint))
        ends = tuple(t.bind(ctx) for t in self.constraints if isinstance(t, TerminalInequality))
        for t in ends:
            g = t.value(ctx, self.x_goal[None])[0]
            if np.any(g > 0):
                raise ProblemError(
                    f"terminal inequality {t.name!r} excludes the goal x_goal itself "
                    f"(g = {float(g.max()):.6g} > 0)"
                )
        nq = self.model.nq
        for t in paths:
            for q, where in ((self.x0[:nq], "start x0"), (self.x_goal[:nq], "goal x_goal")):
                dist = t.signed_distance(self.model, q)[0]
                if np.any(dist < 0):
                    i = int(np.argmin(dist))
                    raise ProblemError(
                        f"path constraint {t.name!r}: frame {t.frames[i]!r} at the {where} is "
                        f"inside it (signed distance {dist[i]:.6g} m); no trajectory from "
                        "there can satisfy it"
                    )
            for c in costs:
                if isinstance(c, FramePositionCost) and c.frame in t.frames:
                    dist = t.point_distance(c.target)
                    if dist < 0:
                        raise ProblemError(
                            f"cost term {c.name!r}: its target {c.target.tolist()} m is inside "
                            f"path constraint {t.name!r} (signed distance {dist:.6g} m)"
                        )
        object.__setattr__(self, "_costs_bound", costs)
        object.__setattr__(self, "_paths_bound", paths)
        object.__setattr__(self, "_ends_bound", ends)

    def cost_terms(self) -> tuple[CostTerm, ...]:
        """Every cost term of the objective, validated: the quadratic fields' terms with a
        non-zero weight first (``Q``: :class:`StateCost`, ``R``: :class:`InputCost` at
        ``u_ref``, ``P``: :class:`TerminalStateCost`, ``w_T``: :class:`FinalTimeCost` on a
        free-time problem), then ``costs``."""
        ctx = self.term_context()
        quad = []
        if np.any(self.Q):
            quad.append(StateCost(self.Q, self.x_goal).bind(ctx))
        if np.any(self.R):
            quad.append(InputCost(self.R, self.u_ref).bind(ctx))
        if np.any(self.P):
            quad.append(TerminalStateCost(self.P, self.x_goal).bind(ctx))
        if self.free_time and self.w_T != 0:
            quad.append(FinalTimeCost(self.w_T).bind(ctx))
        return (*quad, *self._costs_bound)

    def constraint_terms(self) -> tuple[ConstraintTerm, ...]:
        """Every constraint term: the box bounds (:class:`JointBounds`), ``x_N = x_goal``
        (:class:`TerminalConstraint`, when ``terminal_constraint``), then the path
        inequalities of ``constraints`` (validated)."""
        out: list[ConstraintTerm] = [
            JointBounds(self.x_lower, self.x_upper, self.u_lower, self.u_upper)
        ]
        if self.terminal_constraint:
            out.append(TerminalConstraint(self.x_goal))
        return (*out, *self._paths_bound, *self._ends_bound)

    def path_constraints(self) -> tuple[PathConstraint, ...]:
        """The validated path inequalities alone (``constraint_terms()`` of kind ``path``)."""
        return self._paths_bound

    def terminal_inequalities(self) -> tuple[TerminalInequality, ...]:
        """The validated inequalities of the last node (kind ``terminal_inequality``)."""
        return self._ends_bound

    @property
    def t_final(self) -> float | None:
        """Final time [s] of a fixed-time problem (``None`` when it is free)."""
        return None if self.free_time else self.N * self.h

    def make_integrator(self) -> Integrator:
        return Integrator(self.integrator, self.substeps)

    def with_options(self, **changes) -> OCP:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)
