"""Constraint terms of an OCP: path inequalities ``g(x_k) <= 0`` at the nodes 1..N on frame
positions (:class:`KeepOutSphere`, :class:`HalfSpace`), and the box bounds and terminal
equality as terms (:class:`JointBounds`, :class:`TerminalConstraint`); see
:mod:`arm_sqp.ocp.terms` for the conventions (binding, frames, units).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ..errors import InputError
from ..model.base import ArmModel, as_scalar, as_vector
from .term_base import TermContext, _frames


class ConstraintTerm(ABC):
    """Base of the constraint terms: ``name`` and ``kind`` (``"path"``: ``g(x_k) <= 0`` at
    nodes 1..N; ``"bounds"``: the box of every node and input; ``"terminal"``: ``x_N =
    x_ref``)."""

    name: str
    kind: str = "path"

    @abstractmethod
    def bind(self, ctx: TermContext) -> ConstraintTerm:
        """The validated copy of this term for ``ctx``'s model."""


class PathConstraint(ConstraintTerm):
    """``g(x) <= 0`` on frame positions, one row per frame (:attr:`frames`)."""

    kind = "path"
    frames: Any = None

    def size(self) -> int:
        """Rows ``ng`` per node (one per frame of a bound term)."""
        return len(self.frames)

    def value(self, ctx: TermContext, X) -> np.ndarray:
        """``g`` at the rows ``X (K, nx)``, shape ``(K, ng)`` [m]."""
        P = ctx.model.frame_position(X[:, : ctx.nq], list(self.frames))
        return self._g(P)

    def jacobian(self, ctx: TermContext, X) -> np.ndarray:
        """``dg/dx`` at the rows ``X``, shape ``(K, ng, nx)`` [m/rad]."""
        nq = ctx.nq
        P, J = ctx.model.frame_jacobian(X[:, :nq], list(self.frames))  # (K,F,3), (K,F,3,nq)
        out = np.zeros((X.shape[0], self.size(), ctx.nx))
        out[:, :, :nq] = np.einsum("kfi,kfij->kfj", self._dg_dp(P), J)
        return out

    def signed_distance(self, model: ArmModel, Q) -> np.ndarray:
        """Signed distance ``-g`` [m] of each frame at the joint positions ``Q (K, nq)``
        (``>= 0`` is safe), shape ``(K, ng)``."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        return -self._g(model.frame_position(Q, list(self.frames)))

    def point_distance(self, point) -> float:
        """Signed distance [m] of one world point (3,) to this constraint's boundary."""
        return float(-self._g(np.asarray(point, dtype=float).reshape(1, 1, 3))[0, 0])

    @abstractmethod
    def _g(self, P: np.ndarray) -> np.ndarray:
        """``g`` of frame positions ``P (K, F, 3)``: ``(K, F)``."""

    @abstractmethod
    def _dg_dp(self, P: np.ndarray) -> np.ndarray:
        """``dg/dp`` per frame: ``(K, F, 3)``."""


@dataclass(frozen=True, eq=False)
class KeepOutSphere(PathConstraint):
    """``|p_f(q) - center| >= radius`` for each frame: a spherical obstacle [m].

    ``g = radius - |p_f - center|``.  Its gradient ``-(p - c)' / |p - c|`` is undefined at the
    centre; there the world z axis is used (a frame exactly at the centre of an obstacle is
    deep inside it, and any direction out is a descent direction of the violation).
    """

    center: Any
    radius: Any
    frames: Any = None
    name: str = "sphere"

    def bind(self, ctx):
        radius = as_scalar(self.radius, f"{self.name}: radius [m]")
        if radius <= 0:
            raise InputError(f"{self.name}: radius must be positive [m], got {radius}")
        return replace(
            self,
            center=as_vector(self.center, 3, f"{self.name}: center [m]"),
            radius=radius,
            frames=_frames(ctx.model, self.frames, self.name),
        )

    def _g(self, P):
        return self.radius - np.linalg.norm(P - self.center, axis=-1)

    def _dg_dp(self, P):
        d = P - self.center
        n = np.linalg.norm(d, axis=-1, keepdims=True)
        unit = np.where(n > 1e-12, d / np.maximum(n, 1e-300), np.array([0.0, 0.0, 1.0]))
        return -unit


@dataclass(frozen=True, eq=False)
class HalfSpace(PathConstraint):
    """``normal' p_f(q) >= offset`` for each frame: a floor or table [m].

    The normal is normalised (and the offset with it), so ``g = offset - n' p`` is the
    signed distance to the plane with its sign flipped.  A floor at height ``z``:
    ``HalfSpace((0, 0, 1), z)``.
    """

    normal: Any
    offset: Any
    frames: Any = None
    name: str = "half_space"

    def bind(self, ctx):
        n = as_vector(self.normal, 3, f"{self.name}: normal")
        norm = float(np.linalg.norm(n))
        if norm == 0:
            raise InputError(f"{self.name}: normal must not be zero")
        offset = as_scalar(self.offset, f"{self.name}: offset [m]")
        return replace(
            self,
            normal=n / norm,
            offset=offset / norm,
            frames=_frames(ctx.model, self.frames, self.name),
        )

    def _g(self, P):
        return self.offset - P @ self.normal

    def _dg_dp(self, P):
        return np.broadcast_to(-self.normal, P.shape)


_EPS2 = 0.01
"""Smoothing of the norm in :class:`TerminalRegion` (its value at the goal: -0.905)."""


class TerminalInequality(ConstraintTerm):
    """``g(x_N) <= 0`` at the last node only (rows with slacks after the path slacks)."""

    kind = "terminal_inequality"

    @abstractmethod
    def size(self) -> int:
        """Rows ``nt`` of the term."""

    @abstractmethod
    def value(self, ctx: TermContext, X) -> np.ndarray:
        """``g`` at the rows ``X (K, nx)``: ``(K, nt)``."""

    @abstractmethod
    def jacobian(self, ctx: TermContext, X) -> np.ndarray:
        """``dg/dx`` at the rows ``X``: ``(K, nt, nx)``."""

    @abstractmethod
    def hessian(self, ctx: TermContext, x) -> np.ndarray:
        """``d^2 g / dx^2`` at one state ``x (nx,)``: ``(nt, nx, nx)``.  The SQP and the RTI
        add ``sum_j max(y_j, 0) d^2 g_j`` to the last node's Hessian block (see
        :meth:`arm_sqp.ocp.transcription.MultipleShooting.terminal_curvature`)."""


@dataclass(frozen=True, eq=False)
class TerminalRegion(TerminalInequality):
    """``(x_N - x_ref)' P (x_N - x_ref) <= alpha``: the end of the horizon inside an ellipsoid
    (the terminal region of :mod:`arm_sqp.ocp.terminal`).

    The row is convex; its curvature enters the Hessian with the row's multiplier (without
    it the QP may put ``x_N`` anywhere on the tangent half-space, and the SQP oscillated:
    measured, ``max_iter`` from the report's start even for ``P = I``).
    The row is written as a (smoothed) norm, ``g = sqrt(r + eps^2) - sqrt(1 + eps^2)`` with the
    level ``r = e' P e / alpha`` and ``eps^2 = 0.01``: the same set ``r <= 1``, dimensionless.
    The quadratic form ``r - 1`` itself was measured first: its linearisation only halves the
    distance to the region per SQP step (the constraint's curvature ``2 P / alpha`` is not in the
    Gauss-Newton Hessian), and from the report's start the SQP ended ``max_iter`` at N = 60 with
    ``r = 43``.  The norm's linearisation from far away reaches the boundary in one step along
    ``e``, as for the distance of :class:`KeepOutSphere`; ``eps`` keeps it smooth at the goal.
    ``x_ref`` defaults to the OCP's goal.
    """

    P: Any
    alpha: Any
    x_ref: Any = None
    name: str = "terminal_region"

    def size(self) -> int:
        return 1

    def bind(self, ctx):
        nx = ctx.nx
        P = np.asarray(self.P, dtype=float)
        if P.shape != (nx, nx) or not np.all(np.isfinite(P)) or not np.allclose(P, P.T):
            raise InputError(f"{self.name}: P must be a finite symmetric ({nx}, {nx}) matrix")
        if np.linalg.eigvalsh(0.5 * (P + P.T)).min() <= 0:
            raise InputError(f"{self.name}: P must be positive definite")
        alpha = as_scalar(self.alpha, f"{self.name}: alpha")
        if not alpha > 0:
            raise InputError(f"{self.name}: alpha must be positive, got {alpha}")
        x_ref = ctx.x_goal if self.x_ref is None else self.x_ref
        x_ref = as_vector(x_ref, nx, f"{self.name}: x_ref")
        return replace(self, P=0.5 * (P + P.T), alpha=alpha, x_ref=x_ref)

    def level(self, X) -> np.ndarray:
        """``(x - x_ref)' P (x - x_ref)`` at the rows ``X (K, nx)``."""
        E = np.atleast_2d(np.asarray(X, dtype=float)) - self.x_ref
        return np.einsum("ki,ij,kj->k", E, self.P, E)

    def value(self, ctx, X):
        r = self.level(X) / self.alpha
        return (np.sqrt(r + _EPS2) - np.sqrt(1.0 + _EPS2))[:, None]

    def jacobian(self, ctx, X):
        E = np.atleast_2d(np.asarray(X, dtype=float)) - self.x_ref
        r = self.level(X) / self.alpha
        return ((E @ self.P) / (self.alpha * np.sqrt(r + _EPS2))[:, None])[:, None, :]

    def hessian(self, ctx, x):
        M = self.P / self.alpha
        Me = M @ (np.asarray(x, dtype=float) - self.x_ref)
        root = float(np.sqrt(self.level(x)[0] / self.alpha + _EPS2))
        return (M / root - np.outer(Me, Me) / root**3)[None]


@dataclass(frozen=True, eq=False)
class JointBounds(ConstraintTerm):
    """The box ``x_lower <= x_k <= x_upper`` (nodes 1..N), ``u_lower <= u_k <= u_upper``
    [rad, rad/s, Nm]: the OCP's bound fields as a term (kept as box bounds of the QP)."""

    x_lower: np.ndarray
    x_upper: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    name: str = "joint_bounds"
    kind = "bounds"

    def bind(self, ctx):
        return self

    def violation(self, X, U) -> float:
        """Largest bound violation of the rows ``X``, ``U`` (0 when inside)."""
        parts = [self.x_lower - X, X - self.x_upper, self.u_lower - U, U - self.u_upper]
        return float(max(0.0, *(np.max(p, initial=0.0) for p in parts)))


@dataclass(frozen=True, eq=False)
class TerminalConstraint(ConstraintTerm):
    """``x_N = x_ref`` (the OCP's goal): equality rows of the transcription."""

    x_ref: np.ndarray
    name: str = "terminal_constraint"
    kind = "terminal"

    def bind(self, ctx):
        return self

    def residual(self, X_final) -> np.ndarray:
        return np.asarray(X_final, dtype=float) - self.x_ref


__all__ = [
    "ConstraintTerm",
    "HalfSpace",
    "JointBounds",
    "KeepOutSphere",
    "PathConstraint",
    "TerminalConstraint",
    "TerminalInequality",
    "TerminalRegion",
]
