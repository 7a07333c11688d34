"""Costs and constraints of an OCP as named terms (the objective and the path constraints).

The objective is the plain sum (no 1/2, as in the report) of every cost term::

    running   sum_{k<N} r(x_k, u_k)' W r(x_k, u_k)        (nodes 0 .. N-1)
    terminal  r(x_N)' W r(x_N)
    time      w_T t_f                                     (free final time only)

Each least-squares term supplies its residual ``r`` and its Jacobian, batched over the ``K``
nodes it is evaluated at; the transcription forms the gradient ``2 J' W r`` and the
Gauss-Newton Hessian block ``2 J' W J`` per stage.  A term is ``linear`` when its residual is
affine in ``(x, u)`` (constant Jacobian): only when every term is, is the Gauss-Newton
Hessian constant (see :mod:`arm_sqp.ocp.evaluation`).

Path constraints are inequalities ``g(x_k) <= 0`` at the nodes ``k = 1 .. N`` (node 0 is the
measured start, which no controller can move); :meth:`PathConstraint.signed_distance` is
``-g`` in metres (``>= 0`` is safe).  :class:`JointBounds` and :class:`TerminalConstraint`
describe the OCP's box bounds and ``x_N = x_goal`` (:meth:`arm_sqp.ocp.OCP.constraint_terms`
lists them); the transcription keeps them as box bounds and equality rows.

A term is frozen data as the user wrote it; :meth:`CostTerm.bind` (called by the OCP) returns the
validated copy with its weight as a matrix, its references and frame names resolved.  Frame
terms call the model's kinematics (:meth:`~arm_sqp.model.ArmModel.frame_jacobian`,
:meth:`~arm_sqp.model.ArmModel.frame_velocity_jacobian`): frames are the URDF's, ``None``
is the model's end effector.  Only frame origins are constrained, not the links' volumes:
an obstacle radius should include the margin of the link around the frame.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import InputError, ProblemError
from ..model.base import as_scalar, as_vector
from .constraints import (  # (their own module; importable from here too)
    ConstraintTerm,
    HalfSpace,
    JointBounds,
    KeepOutSphere,
    PathConstraint,
    TerminalConstraint,
    TerminalInequality,
    TerminalRegion,
)
from .term_base import STAGES, TermContext, _frame, weight_matrix


# -- cost terms -----------------------------------------------------------------------------
class CostTerm(ABC):
    """Base of the cost terms: ``name``, ``weight`` (the ``W`` of ``r' W r``), ``stage`` (one
    of :data:`STAGES`) and ``linear`` (residual affine in ``(x, u)``).

    A least-squares term implements :meth:`residual` and :meth:`jacobian` on the rows
    ``X (K, nx)`` (and ``U (K, nu)`` for running terms, ``None`` for terminal ones);
    :meth:`bind` validates it for a model.
    """

    name: str
    weight: Any
    stage: str = "running"
    linear: bool = True

    @abstractmethod
    def bind(self, ctx: TermContext) -> CostTerm:
        """The validated copy of this term for ``ctx``'s model (weight as a matrix, references
        and frames resolved); InputError or ProblemError naming the term otherwise."""

    def residual(self, ctx: TermContext, X, U=None) -> np.ndarray:
        """``r`` at the rows ``X (K, nx)``, ``U (K, nu)`` (None at the last node): ``(K, nr)``."""
        raise ProblemError(f"{self.name}: {type(self).__name__} has no residual")

    def jacobian(self, ctx: TermContext, X, U=None):
        """``(Jx (K, nr, nx), Ju (K, nr, nu) or None)``: ``dr/dx``, ``dr/du`` at the rows."""
        raise ProblemError(f"{self.name}: {type(self).__name__} has no residual")

    def linearize(self, ctx: TermContext, X, U=None):
        """``(r, Jx, Ju)`` at the rows in one evaluation (frame terms share one kinematics
        call); by default :meth:`residual` and :meth:`jacobian`."""
        return (self.residual(ctx, X, U), *self.jacobian(ctx, X, U))

    def cost(self, ctx: TermContext, X, U=None) -> float:
        """``sum_k r_k' W r_k`` over the rows given (a bound term)."""
        r = self.residual(ctx, np.atleast_2d(X), None if U is None else np.atleast_2d(U))
        return float(np.einsum("ki,ij,kj->", r, self.weight, r))


def _stage(stage: str, allowed: tuple[str, ...], term: str) -> str:
    if stage not in allowed:
        raise InputError(f"{term}: stage must be one of {allowed}, got {stage!r}")
    return stage


@dataclass(frozen=True, eq=False)
class StateCost(CostTerm):
    """``(x_k - x_ref)' Q (x_k - x_ref)`` at every stage (``x_ref`` None: the OCP's goal)."""

    weight: Any
    x_ref: Any = None
    name: str = "state"
    stage = "running"
    linear = True
    letter = "Q"  # (the weight's name in messages)

    def bind(self, ctx):
        ref = ctx.x_goal if self.x_ref is None else self.x_ref
        return replace(
            self,
            weight=weight_matrix(self.weight, ctx.nx, f"{self.name} ({self.letter})"),
            x_ref=as_vector(ref, ctx.nx, f"{self.name}: x_ref"),
        )

    def residual(self, ctx, X, U=None):
        return X - (ctx.x_goal if self.x_ref is None else self.x_ref)

    def jacobian(self, ctx, X, U=None):
        K, nx = X.shape
        return np.broadcast_to(np.eye(nx), (K, nx, nx)), None


@dataclass(frozen=True, eq=False)
class InputCost(CostTerm):
    """``(u_k - u_ref)' R (u_k - u_ref)`` at every stage (``u_ref`` None: the OCP's
    ``u_ref``) [Nm]."""

    weight: Any
    u_ref: Any = None
    name: str = "input"
    stage = "running"
    linear = True

    def bind(self, ctx):
        ref = ctx.u_ref if self.u_ref is None else self.u_ref
        return replace(
            self,
            weight=weight_matrix(self.weight, ctx.nu, f"{self.name} (R)"),
            u_ref=as_vector(ref, ctx.nu, f"{self.name}: u_ref"),
        )

    def residual(self, ctx, X, U=None):
        return U - (ctx.u_ref if self.u_ref is None else self.u_ref)

    def jacobian(self, ctx, X, U=None):
        K, nu = U.shape
        return np.zeros((K, nu, X.shape[1])), np.broadcast_to(np.eye(nu), (K, nu, nu))


@dataclass(frozen=True, eq=False)
class TerminalStateCost(CostTerm):
    """``(x_N - x_ref)' P (x_N - x_ref)`` (``x_ref`` None: the OCP's goal)."""

    weight: Any
    x_ref: Any = None
    name: str = "terminal_state"
    stage = "terminal"
    linear = True
    letter = "P"

    bind = StateCost.bind
    residual = StateCost.residual
    jacobian = StateCost.jacobian


@dataclass(frozen=True, eq=False)
class FinalTimeCost(CostTerm):
    """``w_T t_f`` [w_T in 1/s]: the final time of a free-time problem (linear in ``t_f``, no
    residual, so :meth:`residual` raises; the OCP refuses it on a fixed-time problem)."""

    weight: Any
    name: str = "final_time"
    stage = "final_time"
    linear = True

    def bind(self, ctx):
        w = as_scalar(self.weight, f"{self.name}: weight w_T [1/s]", finite=False)
        if not (np.isfinite(w) and w >= 0):
            raise InputError(f"{self.name}: weight w_T must be a non-negative number, got {w}")
        return replace(self, weight=w)

    def cost(self, ctx, X=None, U=None, t_final: float = 0.0) -> float:
        """``w_T t_f`` for ``t_final`` [s]."""
        return float(self.weight) * float(t_final)


@dataclass(frozen=True, eq=False)
class FramePositionCost(CostTerm):
    """``(p_f(q) - target)' W (p_f(q) - target)``: a frame's world position [m] at a target,
    at the last node (``stage="terminal"``) or at every stage (``"running"``)."""

    target: Any
    weight: Any = 1.0
    frame: str | None = None
    stage: str = "terminal"
    name: str = "frame_position"
    linear = False

    def bind(self, ctx):
        _stage(self.stage, ("running", "terminal"), self.name)
        return replace(
            self,
            target=as_vector(self.target, 3, f"{self.name}: target [m]"),
            weight=weight_matrix(self.weight, 3, f"{self.name} (W)"),
            frame=_frame(ctx.model, self.frame, self.name),
        )

    def residual(self, ctx, X, U=None):
        return ctx.model.frame_position(X[:, : ctx.nq], self.frame) - self.target

    def jacobian(self, ctx, X, U=None):
        return self.linearize(ctx, X, U)[1:]

    def linearize(self, ctx, X, U=None):
        K, nq = X.shape[0], ctx.nq
        p, J = ctx.model.frame_jacobian(X[:, :nq], self.frame)
        Jx = np.zeros((K, 3, ctx.nx))
        Jx[:, :, :nq] = J
        return p - self.target, Jx, None


@dataclass(frozen=True, eq=False)
class FrameVelocityCost(CostTerm):
    """``pdot' W pdot`` at the last node, ``pdot = J_f(q) dq`` the frame's world velocity
    [m/s]: a rest condition on the frame when the joint state itself is not targeted."""

    weight: Any = 1.0
    frame: str | None = None
    name: str = "frame_velocity"
    stage = "terminal"
    linear = False

    def bind(self, ctx):
        return replace(
            self,
            weight=weight_matrix(self.weight, 3, f"{self.name} (W)"),
            frame=_frame(ctx.model, self.frame, self.name),
        )

    def residual(self, ctx, X, U=None):
        nq = ctx.nq
        return ctx.model.frame_velocity_jacobian(X[:, :nq], X[:, nq:], self.frame)[0]

    def jacobian(self, ctx, X, U=None):
        return self.linearize(ctx, X, U)[1:]

    def linearize(self, ctx, X, U=None):
        nq = ctx.nq
        v, dq, dv = ctx.model.frame_velocity_jacobian(X[:, :nq], X[:, nq:], self.frame)
        return v, np.concatenate([dq, dv], axis=2), None


__all__ = [
    "STAGES",
    "ConstraintTerm",
    "CostTerm",
    "FinalTimeCost",
    "FramePositionCost",
    "FrameVelocityCost",
    "HalfSpace",
    "InputCost",
    "JointBounds",
    "KeepOutSphere",
    "PathConstraint",
    "StateCost",
    "TermContext",
    "TerminalConstraint",
    "TerminalInequality",
    "TerminalRegion",
    "TerminalStateCost",
    "weight_matrix",
]
