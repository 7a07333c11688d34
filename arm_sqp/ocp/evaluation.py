"""The terms of an OCP evaluated on a multiple-shooting layout: objective, gradient,
Gauss-Newton Hessian blocks (:class:`TermObjective`) and path-constraint rows
(:class:`PathRows`).

Every cost term is a least-squares term ``r' W r`` (or the linear ``w_T t_f``), so at an
iterate the objective's gradient is ``2 J' W r`` and its Gauss-Newton Hessian ``2 J' W J``,
block-diagonal per stage ``(x_k, [T_k], u_k)`` and for the final node.  Why Gauss-Newton and
not the exact Hessian of the costs: it is positive semi-definite by construction, so a sum of
terms never makes the QP non-convex, and the neglected part ``2 sum_i (W r)_i d^2 r_i``
vanishes with the residuals (a reached target); the dynamics' curvature is what the exact mode
of the SQP adds (:func:`arm_sqp.ocp.curvature.dynamics_curvature`).
When every term is ``linear`` the blocks do not depend on the iterate: they are computed once
(:attr:`TermObjective.constant`), which is what the compiled hot paths of the SQP and the RTI
rely on; otherwise they are recomputed at every linearisation.

Terms whose Jacobian is the identity on the state or the input (:class:`StateCost`,
:class:`InputCost`, :class:`TerminalStateCost`) add ``2 W r`` and ``2 W`` directly, the same
arithmetic as the quadratic objective of earlier versions (so the gradients of the report's
problems are bit for bit those; the objective's sum is ordered per term, equal to 1e-15).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .terms import FramePositionCost, InputCost, PathConstraint, StateCost, TerminalStateCost


class TermObjective:
    """The cost terms of ``ms.ocp`` over the layout of ``ms`` (a
    :class:`~arm_sqp.ocp.transcription.MultipleShooting`).

    Attributes
    ----------
    constant : bool
        Every residual is linear: the Gauss-Newton blocks are those of construction.
    """

    def __init__(self, ms) -> None:
        ocp = ms.ocp
        self.ms = ms
        self.ctx = ocp.term_context()
        terms = ocp.cost_terms()
        self.terms = terms
        self.running = tuple(t for t in terms if t.stage == "running")
        self.terminal = tuple(t for t in terms if t.stage == "terminal")
        self.w_time = float(sum(t.weight for t in terms if t.stage == "final_time"))
        self.constant = all(t.linear for t in terms)
        # the frame-position targets (running and terminal): one kinematics call on every
        # node for all of them, at every linearisation (value_gradient)
        self._frame_terms = tuple(t for t in terms if type(t) is FramePositionCost)
        self._frames = list(dict.fromkeys(t.frame for t in self._frame_terms))
        path = getattr(ms, "path", None)
        self.frames = list(dict.fromkeys(self._frames + (path.frames() if path else [])))
        """The frames of the frame targets and of the path terms (:meth:`node_kinematics`)."""
        self._blocks = None
        if self.constant:  # (linear residuals: the blocks at any point, here zero)
            self._blocks = self.value_gradient(np.zeros(ms.nz))[2]

    # -- values -----------------------------------------------------------------------------
    def value(self, z: np.ndarray) -> float:
        """The objective at ``z``."""
        ms, ctx = self.ms, self.ctx
        X, U = z[ms.ix], z[ms.iu]
        f = 0.0
        for t in self.running:
            r = t.residual(ctx, X[:-1], U)
            f += float(np.sum(r * (r @ t.weight)))
        for t in self.terminal:
            r = t.residual(ctx, X[-1:], None)
            f += float(np.sum(r * (r @ t.weight)))
        if self.w_time:
            f += self.w_time * float(z[ms.iT[0]])
        return f

    def node_kinematics(self, z: np.ndarray):
        """``(p (N+1, F, 3), J (N+1, F, 3, nq))`` of :attr:`frames` at every node of ``z``
        (one kinematics call), or ``None`` when there are none."""
        if not self.frames:
            return None
        return self.ctx.model.frame_jacobian(z[self.ms.ix][:, : self.ctx.nq], self.frames)

    def value_gradient(
        self, z: np.ndarray, hessian: bool = True, kin=None, linear_only: bool = False
    ):
        """``(objective, gradient (nz,), (H_stage (N, nb, nb), H_final (na, na)))`` at ``z``;
        the blocks are the Gauss-Newton Hessian (``None`` when ``hessian`` is False and they
        are not constant).  Each term's residual and Jacobian are evaluated once; ``kin``:
        :meth:`node_kinematics` at ``z`` when the caller has it; ``linear_only``: the sum of
        the linear terms alone (:mod:`arm_sqp.sqp.hot_costs`)."""
        ms, ctx = self.ms, self.ctx
        N, nx, na, nb = ms.N, ms.nx, ms.na, ms.nb
        X, U = z[ms.ix], z[ms.iu]
        grad = np.zeros(ms.nz)
        gs = grad[: N * nb].reshape(N, nb)
        gf = grad[N * nb : N * nb + na]
        blocks = self._blocks
        fresh = blocks is None and hessian
        if fresh:
            blocks = (np.zeros((N, nb, nb)), np.zeros((na, na)))
        Hs, Hf = blocks
        f = 0.0
        frames = self.frames
        running, terminal = self.running, self.terminal
        if linear_only:
            running = tuple(t for t in running if t.linear)
            terminal = tuple(t for t in terminal if t.linear)
        elif self._frames and kin is None:  # p, J of every node and frame (one call)
            kin = ctx.model.frame_jacobian(X[:, : ctx.nq], frames)
        for t in running:
            if kin is not None and type(t) is FramePositionCost:
                f += _frame_target(t, kin, frames, slice(None, -1), gs, Hs, fresh, ctx.nq)
                continue
            if isinstance(t, (StateCost, InputCost)):
                r = t.residual(ctx, X[:-1], U)
                Wr = r @ t.weight
                f += float(np.sum(r * Wr))
                sl = slice(None, nx) if isinstance(t, StateCost) else slice(na, None)
                gs[:, sl] += 2.0 * Wr
                if fresh:
                    Hs[:, sl, sl] += 2.0 * t.weight
                continue
            r, Jx, Ju = t.linearize(ctx, X[:-1], U)
            Wr = r @ t.weight
            f += float(np.sum(r * Wr))
            gs[:, :nx] += 2.0 * np.matmul(Wr[:, None, :], Jx)[:, 0]
            if Ju is not None:
                gs[:, na:] += 2.0 * np.matmul(Wr[:, None, :], Ju)[:, 0]
            if fresh:
                _add_running(Hs, Jx, Ju, 2.0 * t.weight, nx, na)
        for t in terminal:
            if kin is not None and type(t) is FramePositionCost:
                gN, HN = gf[None, :], Hf[None]
                f += _frame_target(t, kin, frames, slice(-1, None), gN, HN, fresh, ctx.nq)
                continue
            if isinstance(t, TerminalStateCost):
                r = t.residual(ctx, X[-1:], None)
                Wr = r @ t.weight
                f += float(np.sum(r * Wr))
                gf[:nx] += 2.0 * Wr[0]
                if fresh:
                    Hf[:nx, :nx] += 2.0 * t.weight
                continue
            r, Jx, _ = t.linearize(ctx, X[-1:], None)
            Wr = r @ t.weight
            f += float(np.sum(r * Wr))
            gf[:nx] += 2.0 * Jx[0].T @ Wr[0]
            if fresh:
                Hf[:nx, :nx] += Jx[0].T @ (2.0 * t.weight) @ Jx[0]
        if self.w_time:
            f += self.w_time * float(z[ms.iT[0]])
            grad[ms.iT[0]] += self.w_time
        return f, grad, (blocks if hessian or self._blocks is not None else None)

    def hessian_blocks(self, z: np.ndarray | None = None):
        """The Gauss-Newton blocks: the constant ones, or those at ``z`` (needed then)."""
        if self._blocks is not None:
            return self._blocks
        if z is None:
            raise InputError("the Gauss-Newton Hessian of nonlinear cost terms needs an iterate z")
        return self.value_gradient(z)[2]


def _frame_target(t, kin, frames, nodes: slice, gs, Hs, fresh: bool, nq: int) -> float:
    """A :class:`FramePositionCost` at the ``nodes`` from the kinematics ``kin = (p, J)`` of
    every node: adds ``2 J' W r`` to the stage gradients ``gs`` and, if ``fresh``, ``2 J' W
    J`` to the blocks ``Hs`` (on the positions: ``r`` does not depend on anything else);
    returns ``sum r' W r``."""
    i = frames.index(t.frame)
    r = kin[0][nodes, i] - t.target  # (K, 3)
    J = kin[1][nodes, i]  # (K, 3, nq)
    Wr = r @ t.weight
    gs[:, :nq] += 2.0 * np.matmul(Wr[:, None, :], J)[:, 0]
    if fresh:
        Hs[:, :nq, :nq] += np.matmul(J.transpose(0, 2, 1), np.matmul(2.0 * t.weight, J))
    return float(np.sum(r * Wr))


def _add_running(Hs, Jx, Ju, W2, nx: int, na: int) -> None:
    """``Hs += 2 J' W J`` over the stage variables ``(x, [T], u)`` (``W2 = 2 W``)."""
    J = Jx if Ju is None else np.concatenate([Jx, Ju], axis=2)
    H = np.matmul(J.transpose(0, 2, 1), np.matmul(W2, J))  # (matmul: einsum of three is slow)
    Hs[:, :nx, :nx] += H[:, :nx, :nx]
    if Ju is not None:
        Hs[:, :nx, na:] += H[:, :nx, nx:]
        Hs[:, na:, :nx] += H[:, nx:, :nx]
        Hs[:, na:, na:] += H[:, nx:, nx:]


class PathRows:
    """The path constraints ``g(x_k) <= 0`` of ``ocp`` at the nodes 1..N, stacked: ``ng``
    rows per node (every term's, in order)."""

    def __init__(self, ocp) -> None:
        self.ctx = ocp.term_context()
        self.terms: tuple[PathConstraint, ...] = ocp.path_constraints()
        self.ng = int(sum(t.size() for t in self.terms))
        self._cols = None  # (frames, each term's columns in them), made at first use

    def value(self, X: np.ndarray) -> np.ndarray:
        """``g`` at the rows ``X (K, nx)``: ``(K, ng)`` [m]."""
        if not self.terms:
            return np.zeros((X.shape[0], 0))
        return np.concatenate([t.value(self.ctx, X) for t in self.terms], axis=1)

    def frames(self) -> list[str]:
        """The frames of all terms, each once."""
        return list(dict.fromkeys(f for t in self.terms for f in t.frames))

    def jacobian(self, X: np.ndarray, kin=None) -> tuple[np.ndarray, np.ndarray]:
        """``(g (K, ng), dg/dx (K, ng, nx))`` at the rows ``X``: one kinematics call for the
        frames of all terms (``g`` and ``dg/dp`` of each term from its frames' positions,
        ``dg/dq = dg/dp J``), none with ``kin = (p (K, F, 3), J (K, F, 3, nq), frames)``
        already computed at ``X`` (``frames`` a list that holds :meth:`frames`)."""
        K, nx, nq = X.shape[0], X.shape[1], self.ctx.nq
        dG = np.zeros((K, self.ng, nx))
        if not self.terms:
            return np.zeros((K, 0)), dG
        if kin is None:
            frames = self.frames()
            P, J = self.ctx.model.frame_jacobian(X[:, :nq], frames)  # (K,F,3), (K,F,3,nq)
        else:
            P, J, frames = kin
        if self._cols is None or self._cols[0] != frames:
            cols = [_columns([frames.index(f) for f in t.frames]) for t in self.terms]
            self._cols = (frames, cols)
        g, row = np.empty((K, self.ng)), 0
        for t, cols in zip(self.terms, self._cols[1], strict=True):
            Pt, n = P[:, cols], len(t.frames)
            g[:, row : row + n] = t._g(Pt)
            dG[:, row : row + n, :nq] = np.matmul(t._dg_dp(Pt)[:, :, None, :], J[:, cols])[:, :, 0]
            row += n
        return g, dG

    def names(self) -> list[str]:
        """One label per row: ``term:frame``."""
        return [f"{t.name}:{f}" for t in self.terms for f in t.frames]


def _columns(cols: list[int]):
    """A slice for consecutive frame columns (a view, no copy), else the list."""
    if cols == list(range(cols[0], cols[0] + len(cols))):
        return slice(cols[0], cols[0] + len(cols))
    return cols


class TerminalRows:
    """The terminal inequalities ``g(x_N) <= 0`` of ``ocp``, stacked: ``nt`` rows."""

    def __init__(self, ocp) -> None:
        self.ctx = ocp.term_context()
        self.terms = ocp.terminal_inequalities()
        self.nt = int(sum(t.size() for t in self.terms))

    def value(self, x: np.ndarray) -> np.ndarray:
        """``g`` at the last node ``x (nx,)``: ``(nt,)``."""
        if not self.terms:
            return np.zeros(0)
        return np.concatenate([t.value(self.ctx, x[None])[0] for t in self.terms])

    def jacobian(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(g (nt,), dg/dx (nt, nx))`` at the last node."""
        if not self.terms:
            return np.zeros(0), np.zeros((0, x.size))
        g = self.value(x)
        return g, np.concatenate([t.jacobian(self.ctx, x[None])[0] for t in self.terms])

    def curvature(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """``sum_j max(y_j, 0) d^2 g_j(x)`` (nx, nx) for the rows' multipliers ``y (nt,)``."""
        out = np.zeros((x.size, x.size))
        if not self.terms:
            return out
        H = np.concatenate([t.hessian(self.ctx, x) for t in self.terms])
        return np.einsum("j,jab->ab", np.maximum(np.asarray(y, dtype=float), 0.0), H)

    def names(self) -> list[str]:
        return [t.name for t in self.terms for _ in range(t.size())]
