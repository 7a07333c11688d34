"""Direct multiple shooting of an :class:`~arm_sqp.ocp.OCP`: layout, sparsity, derivatives.

Decision vector ``z`` (stage-major, so the KKT matrix is banded)::

    z = [x_0, (T_0), u_0,  x_1, (T_1), u_1,  ...,  x_{N-1}, (T_{N-1}), u_{N-1},  x_N, (T_N),
         (s_1, ..., s_N), (s_T)]

``T_k`` is present only for free-final-time problems: every node carries a copy of ``t_f`` with
``T_{k+1} = T_k`` and ``h_k = T_k / N``.  Copies keep the Lagrangian Hessian block-diagonal per
stage (block ``(x_k, T_k, u_k)``), which is what makes per-block convexification cheap.

Equality constraints ``c(z) = 0``, in row order::

    x_0 - x0                                  (nx rows)
    x_{k+1} - F(x_k, u_k, T_k / N)  [and T_{k+1} - T_k]     for k = 0..N-1
    x_N - x_goal                              (nx rows, if terminal_constraint)
    g(x_k) + s_k                              (ng rows per node k = 1..N, path constraints)
    g_T(x_N) + s_T                            (nt rows, terminal inequalities)

Path inequalities ``g(x_k) <= 0`` (:mod:`arm_sqp.ocp.terms`) enter with slacks ``s_k >= 0``
at the end of ``z``: the QP keeps its form (equality rows, box bounds) for every backend; the
slacks have no cost, no curvature, the box ``[0, inf)``, and ``max(0, -g)`` in a guess
(:meth:`MultipleShooting.pack`).  The stage-wise QP path takes their rows at fixed final
time (:mod:`arm_sqp.qp.riccati`: an active slack's row is a Schur row on its node).
Terminal inequalities ``g_T(x_N) <= 0`` (the terminal region of :mod:`arm_sqp.ocp.terminal`)
take the same form with their slacks ``s_T`` last (such a QP takes the general path).  The
objective, gradient and Gauss-Newton blocks come from the cost terms
(:class:`~arm_sqp.ocp.evaluation.TermObjective`).

The sparsity patterns of the constraint Jacobian and of the (upper-triangular) Hessian are
built once; :meth:`MultipleShooting.linearize` only computes values, in their order.  The
integrator steps of all intervals are evaluated by one
:class:`~arm_sqp.dynamics.kernels.StepKernel` (:attr:`MultipleShooting.kernel`): generated C
for an :class:`~arm_sqp.Arm` when ``ocp.dynamics == "compiled"`` (the default) and it can be
built, else the interpreted path.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..dynamics.kernels import StepKernel, gravity_rows, make_step_kernel
from .curvature import dynamics_curvature
from .evaluation import PathRows, TerminalRows, TermObjective
from .problem import OCP
from .sparsity import build_bounds, build_patterns


@dataclass
class Linearization:
    """Values at one iterate ``z`` (all arrays owned by the caller until the next call)."""

    objective: float
    gradient: np.ndarray  # (nz,)
    constraints: np.ndarray  # (neq,)
    jac_values: np.ndarray  # (nnz_A,) in CSC order of MultipleShooting.A
    F: np.ndarray  # (N, nx) end states of the intervals
    Fx: np.ndarray  # (N, nx, nx)
    Fu: np.ndarray  # (N, nx, nu)
    Ft: np.ndarray  # (N, nx) derivative wrt T_k (i.e. dF/dh / N); zeros for fixed time
    hessian: tuple = ()  # Gauss-Newton blocks (H_stage (N, nb, nb), H_final) of the costs


class MultipleShooting:
    """The transcription of ``ocp``; holds the layout and the fixed sparsity patterns.

    Parameters
    ----------
    ocp : OCP
    kernel : StepKernel, optional
        Evaluates the integrator steps; default
        :func:`~arm_sqp.dynamics.kernels.make_step_kernel` of
        the OCP's model, integrator and ``dynamics`` choice.
    """

    def __init__(self, ocp: OCP, kernel: StepKernel | None = None) -> None:
        self.ocp = ocp
        self.model = ocp.model
        self.integrator = ocp.make_integrator()
        self.kernel = kernel or make_step_kernel(self.model, self.integrator, ocp.dynamics)
        m = self.model
        self.nx, self.nu, self.N = m.nx, m.nu, ocp.N
        self.free_time = ocp.free_time
        self.na = self.nx + (1 if self.free_time else 0)  # node size (x and the T copy)
        self.nb = self.na + self.nu  # stage size
        N, nx, nu, na, nb = self.N, self.nx, self.nu, self.na, self.nb
        self.path = PathRows(ocp)
        self.ng = ng = self.path.ng  # path-constraint rows per node
        self.ends = TerminalRows(ocp)
        self.nt = nt = self.ends.nt  # terminal-inequality rows
        self.n_slack = N * ng + nt
        self.nz = N * nb + na + self.n_slack
        base = np.arange(N + 1) * nb
        self.ix = base[:, None] + np.arange(nx)  # (N+1, nx)
        self.iu = base[:N, None] + na + np.arange(nu)  # (N, nu)
        self.iT = base + nx if self.free_time else None  # (N+1,)
        self.i_s = (N * nb + na + np.arange(N * ng)).reshape(N, ng)  # slacks of nodes 1..N
        self.n_cont = N * na
        self.path_row0 = nx + self.n_cont + (nx if ocp.terminal_constraint else 0)
        self.i_t = N * nb + na + N * ng + np.arange(nt)  # slacks of the terminal rows
        self.term_row0 = self.path_row0 + N * ng
        self.neq = self.term_row0 + nt
        self._build_patterns()
        self._build_bounds()
        self.costs = TermObjective(self)
        self.constant_hessian = self.costs.constant and not self.nt
        """Whether the Gauss-Newton Hessian is constant (every cost residual linear)."""
        self.x0 = ocp.x0.copy()  # the initial-state constraint; moved by an MPC every sample
        self._build_compiled_rows()
        self._prelinearize = False  # see merit_terms
        self.merit_linearize_s = 0.0
        self._kept: tuple | None = None
        self._kept_sens: tuple | None = None

    def set_initial_state(self, x0: np.ndarray) -> None:
        """Change the right-hand side of ``x_0 = x0`` (the measured state in MPC)."""
        self.x0[:] = x0

    # -- patterns ---------------------------------------------------------------------------
    def _build_patterns(self) -> None:
        build_patterns(self)

    def _build_bounds(self) -> None:
        build_bounds(self)

    # -- packing ----------------------------------------------------------------------------
    def pack(self, X: np.ndarray, U: np.ndarray, T: float | None = None) -> np.ndarray:
        """Decision vector from states ``X (N+1, nx)``, inputs ``U (N, nu)`` and ``t_f``; the
        slacks of the path constraints are ``max(0, -g(x_k))`` (the rows hold where ``g <=
        0``, and a violated row starts with its violation ``g``)."""
        z = np.empty(self.nz)
        z[self.ix] = X
        z[self.iu] = U
        if self.free_time:
            z[self.iT] = self.ocp.tf_guess if T is None else T
        if self.ng:
            z[self.i_s] = np.maximum(0.0, -self.path.value(np.asarray(X)[1:]))
        if self.nt:
            z[self.i_t] = np.maximum(0.0, -self.ends.value(np.asarray(X)[-1]))
        return z

    def unpack(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(X (N+1, nx), U (N, nu), t_f)`` from a decision vector."""
        tf = float(z[self.iT[0]]) if self.free_time else self.ocp.N * self.ocp.h
        return z[self.ix].copy(), z[self.iu].copy(), tf

    def interval_lengths(self, z: np.ndarray) -> np.ndarray:
        """Interval lengths ``h_k`` [s], shape (N,): ``T_k / N`` for free time, else ``h``."""
        if self.free_time:
            return z[self.iT[: self.N]] / self.N
        return np.full(self.N, self.ocp.h)

    def initial_guess(self) -> np.ndarray:
        """Straight line in state space from x0 to x_goal (at rest: zero velocities); the
        inputs ``u_k = G(q_k)`` clipped into the bounds hold each pose.  ``G`` is the
        kernel's compiled gravity (one call for all nodes) where it has one, else the model's.
        """
        ocp = self.ocp
        s = np.linspace(0.0, 1.0, self.N + 1)[:, None]
        X = (1 - s) * self.x0 + s * ocp.x_goal
        X = np.clip(X, ocp.x_lower, ocp.x_upper)
        U = gravity_rows(self.kernel, self.model, X[:-1, : self.model.nq])
        U = np.clip(U, ocp.u_lower, ocp.u_upper)
        return self.pack(X, U)

    # -- values -----------------------------------------------------------------------------
    def objective(self, z: np.ndarray) -> float:
        """The sum of the cost terms at ``z`` (``sum_k e_k' Q e_k + v_k' R v_k + e_N' P e_N
        (+ w_T t_f)`` for the quadratic fields, ``e_k = x_k - x_goal``, ``v_k = u_k - u_ref``)."""
        return self.costs.value(z)

    def gradient(self, z: np.ndarray) -> np.ndarray:
        """Gradient of :meth:`objective`, shape ``(nz,)``."""
        return self.costs.value_gradient(z, hessian=False)[1]

    def _fill_constraints(self, z: np.ndarray, F: np.ndarray, G=None) -> np.ndarray:
        """``c(z)`` from the interval end states ``F`` and the path values ``G (N, ng)``."""
        ocp, N, nx, na = self.ocp, self.N, self.nx, self.na
        c = np.empty(self.neq)
        X = z[self.ix]
        c[:nx] = X[0] - self.x0
        cont = c[nx : nx + self.n_cont].reshape(N, na)
        cont[:, :nx] = X[1:] - F
        if self.free_time:
            T = z[self.iT]
            cont[:, nx] = T[1:] - T[:-1]
        if ocp.terminal_constraint:
            c[nx + self.n_cont : self.path_row0] = X[-1] - ocp.x_goal
        if self.ng:
            G = self.path.value(X[1:]) if G is None else G
            c[self.path_row0 : self.term_row0] = (G + z[self.i_s]).reshape(-1)
        if self.nt:
            c[self.term_row0 :] = self.ends.value(X[-1]) + z[self.i_t]
        return c

    def constraints(self, z: np.ndarray) -> np.ndarray:
        """Equality residuals ``c(z)`` (see the module docstring for the row order)."""
        F = self.kernel.step(z[self.ix[:-1]], z[self.iu], self.interval_lengths(z))
        return self._fill_constraints(z, F)

    def merit_terms(self, z: np.ndarray) -> tuple[float, np.ndarray]:
        """``(objective, constraint residuals)`` at ``z`` (one batched rollout).

        After :meth:`linearize_next_merit` this call computes the dynamics' sensitivities at
        ``z`` instead of the step alone (they cost about 1.4 times the step, and their end
        states are the step's, bit for bit) and keeps them for a :meth:`linearize` at the same
        ``z``: the SQP's full step, once accepted, is the next iterate, which then needs no
        second evaluation of the dynamics.  Only the sensitivities are kept, not the whole
        linearisation: the full step is rejected more often than not (on 30 energy-time (22)
        tasks 717 of 2879 such trials became the iterate), and the rest of a linearisation
        costs about twice a merit evaluation.  On the compiled fixed-time rows
        (:meth:`_linearize_compiled`, one call for the sensitivities and the rows) the whole
        linearisation is computed and kept.  The seconds the sensitivities took are added to
        :attr:`merit_linearize_s` (the SQP books them as linearisation time).
        """
        if not self._prelinearize:
            return self.objective(z), self.constraints(z)
        self._prelinearize = False
        t0 = time.perf_counter()
        if self._rows_in_c is not None:
            lin = self._linearize(z)
            self.merit_linearize_s += time.perf_counter() - t0
            self._kept = (z.copy(), self.x0.copy(), lin)
            return lin.objective, lin.constraints.copy()
        z = np.array(z, dtype=float)  # (kept: the caller's array may change)
        sens = self.kernel.sensitivities(z[self.ix[:-1]], z[self.iu], self.interval_lengths(z))
        self._kept_sens = (z, sens)
        self.merit_linearize_s += time.perf_counter() - t0
        return self.objective(z), self._fill_constraints(z, sens[0])

    def linearize_next_merit(self, on: bool = True) -> None:
        """Let the next :meth:`merit_terms` linearise (see there); ``on=False`` cancels it."""
        self._prelinearize = on

    def linearize(self, z: np.ndarray) -> Linearization:
        """Objective, gradient, constraints and constraint Jacobian values at ``z``.

        The linearisation kept by :meth:`merit_terms` is returned (once) when ``z`` and the
        initial state are bit for bit those it was computed at."""
        kept, self._kept = self._kept, None
        if kept is not None and np.array_equal(kept[0], z) and np.array_equal(kept[1], self.x0):
            return kept[2]
        return self._linearize(z)

    def _linearize(self, z: np.ndarray) -> Linearization:
        if self._rows_in_c is not None:
            return self._linearize_compiled(z)
        kept, self._kept_sens = self._kept_sens, None
        if kept is not None and np.array_equal(kept[0], z):  # (see merit_terms)
            F, Fx, Fu, Fh = kept[1]
        else:
            h = self.interval_lengths(z)
            F, Fx, Fu, Fh = self.kernel.sensitivities(z[self.ix[:-1]], z[self.iu], h)
        Ft = Fh / self.N if self.free_time else np.zeros_like(F)
        self._write_jac(Fx, Fu, Ft)
        G = None
        if self.ng:
            G, dG = self.path.jacobian(z[self.ix[1:]])
            self._A_vals[self._path_entries] = dG.reshape(-1)
        if self.nt:
            self._A_vals[self._term_entries] = self.ends.jacobian(z[self.ix[-1]])[1].reshape(-1)
        objective, gradient, hessian = self.costs.value_gradient(z)
        return Linearization(
            objective=objective,
            gradient=gradient,
            constraints=self._fill_constraints(z, F, G),
            jac_values=self._A_vals[self._A_perm],  # (a fresh array: fancy indexing copies)
            F=F,
            Fx=Fx,
            Fu=Fu,
            Ft=Ft,
            hessian=hessian,
        )

    def _linearize_compiled(self, z: np.ndarray) -> Linearization:
        """:meth:`_linearize` of a fixed-time transcription on the compiled kernel: the
        sensitivities, Jacobian values and residuals in one call (the same arithmetic, so the
        same bits as the numpy path; ``tests/test_compiled.py``)."""
        z = np.ascontiguousarray(z, dtype=float)
        plan = self._rows_in_c
        if plan[5][1] is not self.x0:  # (the plan reads x0 through its address)
            self._build_compiled_rows()
            plan = self._rows_in_c
        F, Fx, Fu, Fh, jac, c = self.kernel.linearize_rows(z, plan)
        objective, gradient, hessian = self.costs.value_gradient(z)
        return Linearization(objective, gradient, c, jac, F, Fx, Fu, np.zeros_like(F), hessian)

    def _build_compiled_rows(self) -> None:
        """Where the compiled kernel writes ``-Fx_k``, ``-Fu_k`` in the Jacobian's values
        (:meth:`_linearize_compiled`); fixed final time without path constraints and a kernel
        that has the call only."""
        self._rows_in_c = None
        if self.free_time or self.n_slack or not hasattr(self.kernel, "linearize_rows"):
            return
        where = np.empty(len(self._A_perm), dtype=np.int64)
        where[self._A_perm] = np.arange(len(self._A_perm))
        pos = np.ascontiguousarray(where[: self.n_var_entries], dtype=np.int32)
        vals = self._A_vals.copy()
        vals[: self.n_var_entries] = 0.0  # (written by the kernel at every call)
        ocp = self.ocp
        h = np.full(self.N, ocp.h)
        self._rows_in_c = self.kernel.linearize_plan(
            h, self.x0, ocp.x_goal, ocp.terminal_constraint, pos, vals[self._A_perm]
        )

    def _write_jac(self, Fx, Fu, Ft) -> None:
        N, nx, nu = self.N, self.nx, self.nu
        per = nx * nx + nx * nu + (nx if self.free_time else 0)
        blk = self._A_vals[: self.n_var_entries].reshape(N, per)
        blk[:, : nx * nx] = -Fx.reshape(N, -1)
        blk[:, nx * nx : nx * nx + nx * nu] = -Fu.reshape(N, -1)
        if self.free_time:
            blk[:, nx * nx + nx * nu :] = -Ft

    # -- Hessian ----------------------------------------------------------------------------
    compiled_curvature = True
    """Whether the dynamics curvature may use the compiled Hessian (False: finite differences)."""

    def objective_hessian_blocks(self, z: np.ndarray | None = None):
        """Gauss-Newton Hessian ``2 J' W J`` of the cost terms: ``(H_stage (N, nb, nb),
        H_final (na, na))`` in the stage order ``(x, T, u)``; constant (``z`` not needed)
        when :attr:`constant_hessian`, else at ``z``.  For the quadratic objectives of the
        report's problems it is the exact Hessian ``2Q, 2R, 2P``."""
        return self.costs.hessian_blocks(z)

    def constraint_hessian_blocks(
        self, z: np.ndarray, y_cont: np.ndarray, lin: Linearization, rel_step: float = 1e-6
    ) -> np.ndarray:
        """Stage blocks of ``sum_k y_k' d^2 c_k`` (``c_k = x_{k+1} - F_k``), shape (N, nb, nb):
        :func:`arm_sqp.ocp.curvature.dynamics_curvature` (the compiled exact Hessian unless
        :attr:`compiled_curvature` is set False on the instance: then finite differences)."""
        return dynamics_curvature(self, z, y_cont, lin, rel_step, compiled=self.compiled_curvature)

    def hessian_values(self, H_stage: np.ndarray, H_final: np.ndarray) -> np.ndarray:
        """Upper-triangular values of the block Hessian in the CSC order of ``P``."""
        iu_, ju_ = self._triu_stage
        ia, ja = self._triu_final
        vals = np.concatenate([H_stage[:, iu_, ju_].reshape(-1), H_final[ia, ja]])
        return vals[self._P_perm]

    def hessian_matvec(self, H_stage: np.ndarray, H_final: np.ndarray, z: np.ndarray):
        """``H z`` for the block-diagonal Hessian."""
        N, nb, na = self.N, self.nb, self.na
        out = np.zeros(self.nz)  # (the slacks have no curvature)
        out[: N * nb] = np.einsum("kij,kj->ki", H_stage, z[: N * nb].reshape(N, nb)).reshape(-1)
        out[N * nb : N * nb + na] = H_final @ z[N * nb : N * nb + na]
        return out

    def terminal_curvature(self, z: np.ndarray, y_eq: np.ndarray | None) -> np.ndarray:
        """The terminal inequalities' part of the Lagrangian Hessian, on the last node's block
        (na, na): ``sum_j max(y_j, 0) d^2 g_j(x_N)`` with the rows' multipliers ``y_j`` (>= 0
        at an active row in the convention ``P w + q + A'y + y_box = 0``; clipped at zero, so a
        convex row adds a positive semi-definite block).  Zero without such rows or
        multipliers."""
        out = np.zeros((self.na, self.na))
        if self.nt and y_eq is not None:
            y = np.asarray(y_eq, dtype=float)[self.term_row0 :]
            out[: self.nx, : self.nx] = self.ends.curvature(z[self.ix[-1]], y)
        return out

    def continuity_multipliers(self, y_eq: np.ndarray) -> np.ndarray:
        """Multipliers of the state-continuity rows, shape (N, nx)."""
        nx = self.nx
        return y_eq[nx : nx + self.n_cont].reshape(self.N, self.na)[:, :nx]
