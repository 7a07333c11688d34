"""The QP subproblem of the SQP layer: assembly, scaling, loading, the prepare/solve split.

At an iterate ``z`` with linearisation ``lin`` (:meth:`MultipleShooting.linearize`) and stage
Hessian blocks ``H``, the subproblem is, in the scaled variables ``w = z_new / D``::

    min  0.5 w' (D H D) w + (D (grad f(z) - H z))' w
    s.t. (J(z) D) w = J(z) z - c(z),     lb / D <= w <= ub / D

(the SQP step is ``z_new - z``).  ``D`` is half the input range for inputs (torques O(1), which
is what lets OSQP converge on problem (16)) and 1 for every other variable.

:class:`Subproblem` is the public face the SQP solver and the RTI controller share: ``values``
/ ``push`` (or ``load``, both at once) put a subproblem into the QP backend, ``set_initial_state``
changes only the ``x_0 = x`` rows, ``prepare`` factorises for a predicted active set and
``solve`` returns the QP result with the new iterate and multipliers in unscaled units.
The transcription's stage layout (:func:`arm_sqp.qp.riccati.stage_layout`, fixed or free final
time) makes the backend's polish the compiled Riccati path of :mod:`arm_sqp.qp.riccati`, and for
free time its cold start the interior point of :mod:`arm_sqp.qp.stage_ipm`.
"""

from __future__ import annotations

import numpy as np

from ..ocp.transcription import Linearization, MultipleShooting
from ..qp.backends import QPBackend, QPResult
from ..qp.riccati import stage_layout
from .hot_costs import HotCosts
from .term_kernel import TermKernel


class Subproblem:
    """The SQP subproblem of one transcription, loaded into one QP backend.

    Parameters
    ----------
    ms : MultipleShooting
    backend : QPBackend
        Set up at the first :meth:`push`, updated afterwards.
    scale_inputs : bool
        Scale inputs by half their range (``D``); otherwise ``D = 1``.
    """

    def __init__(self, ms: MultipleShooting, backend: QPBackend, scale_inputs: bool = True):
        self.ms, self.backend = ms, backend
        ocp = ms.ocp
        self.D = np.ones(ms.nz)
        if scale_inputs:
            half = 0.5 * (ocp.u_upper - ocp.u_lower)
            self.D[ms.iu] = np.where(np.isfinite(half) & (half > 0), half, 1.0)
        self.gauss_newton = ms.objective_hessian_blocks() if ms.constant_hessian else None
        """``(H_stage (N, nb, nb), H_final)``: the constant Gauss-Newton Hessian of the cost
        terms (``2Q, 2R, 2P`` for the quadratic fields), or ``None`` when a cost residual is
        nonlinear (then each linearisation carries its own, ``Linearization.hessian``)."""
        self.lb, self.ub = ms.lb / self.D, ms.ub / self.D
        self._P_scale = self.D[ms.P_rows] * self.D[ms.P_cols]
        self._A_scale = self.D[ms.A_cols]
        self.layout, self.stage_reason = stage_layout(ms)
        # the pattern work (Riccati maps, the backend's own) once, here: every solve's setup
        # then only sets values
        self._stages = self.layout if self.layout is not None else self.stage_reason
        self._P, self._A = ms.P.copy(), ms.A.copy()
        backend.set_pattern(self._P, self._A, self._stages)
        self._setup_done = False
        self._gn_loaded = False
        self._gn_pushed = False
        self._b_eq: np.ndarray | None = None
        self._nx = ms.nx
        self._hot: dict | None = None
        self._hot_costs: HotCosts | None = None
        self._terms: TermKernel | None | bool = False  # (False: not made yet)
        self._input_box: tuple | None = None  # (set_input_bounds: views of the input boxes)
        if ms.ng:  # where the path rows' g_r (source order (k, r, i)) sit in A's CSC data
            where = np.empty(len(ms._A_perm), dtype=np.int64)
            where[ms._A_perm] = np.arange(len(ms._A_perm))
            self._path_pos = where[ms._path_entries]
            self._path_scale = self._A_scale[self._path_pos]
            self._path_rows = slice(ms.path_row0, ms.term_row0)

    def restart(self) -> None:
        """Forget what is loaded: the next :meth:`push` sets the backend up afresh (its ADMM
        iterate, step size, factorisations and loaded values dropped; only the pattern work of
        construction is kept).  Every SQP solve starts with this, so that a repeated solve
        equals a fresh solver's."""
        self._setup_done = False
        self._gn_loaded = False
        self._gn_pushed = False
        self._hot = None

    # -- assembly ---------------------------------------------------------------------------
    def values(
        self, z: np.ndarray, lin: Linearization, H=None, hessian: bool = True, rows: bool = True
    ):
        """``(Px, q, Ax, b_eq)`` of the scaled subproblem at ``z``.

        ``H = (H_stage, H_final)`` defaults to the Gauss-Newton Hessian at the linearisation
        (``lin.hessian``, :attr:`gauss_newton` when constant); ``hessian=False`` skips
        ``Px`` (returned as ``None``) when the caller knows it is already loaded;
        ``rows=False`` skips ``Ax`` and ``b_eq`` (``None``: the Newton QP of an iteration has
        the constraint rows of its convexified QP).
        """
        ms, D = self.ms, self.D
        Hs, Hf = lin.hessian if H is None else H
        Px = ms.hessian_values(Hs, Hf) * self._P_scale if hessian else None
        q = (lin.gradient - ms.hessian_matvec(Hs, Hf, z)) * D
        if not rows:
            return Px, q, None, None
        Ax = lin.jac_values * self._A_scale
        A = ms.A
        A.data = lin.jac_values
        b_eq = A @ z - lin.constraints
        return Px, q, Ax, b_eq

    def push(self, Px, q, Ax, b_eq, gauss_newton: bool) -> None:
        """Load values into the backend (its ``setup`` the first time).

        ``gauss_newton`` says that ``Px`` is the Gauss-Newton Hessian.  When it is constant
        (every cost residual linear, ``ms.constant_hessian``: the least-squares problems (12)
        and (16), and ``D`` is fixed) it is pushed once and not again, so the backend keeps its
        factorisable pattern values and the RTI preparation never refreshes P.  A Gauss-Newton
        Hessian of nonlinear residuals (a frame target) changes with the iterate and is
        pushed every time, as any other Hessian, which clears that state.  A model or weight
        change needs a new :class:`Subproblem`.
        """
        if not self._setup_done:
            P, A = self._P, self._A
            P.data, A.data = Px, Ax
            self.backend.setup(P, q, A, b_eq, self.lb, self.ub, stages=self._stages)
            self._setup_done = True
        else:
            same = gauss_newton and self._gn_loaded
            self.backend.update(Px=None if same else Px, q=q, Ax=Ax, b_eq=b_eq)
        self._gn_loaded = gauss_newton and self.ms.constant_hessian
        self._gn_pushed = gauss_newton
        self._b_eq = self.backend.b_eq

    def load(self, z: np.ndarray, lin: Linearization, H=None) -> None:
        """Assemble and push the subproblem at ``z``; ``H=None`` is the Gauss-Newton Hessian
        (pushed once when constant, see :meth:`push`)."""
        gn = H is None
        Px, q, Ax, b_eq = self.values(z, lin, H, hessian=not (gn and self._gn_loaded))
        self.push(Px, q, Ax, b_eq, gauss_newton=gn)

    def set_initial_state(self, x: np.ndarray) -> None:
        """Put ``x`` into the right-hand side of the ``x_0 = x`` rows (they are linear, so the
        right-hand side is ``x`` itself whatever the linearisation point)."""
        self.ms.set_initial_state(x)
        self.backend.update_rows(slice(0, self._nx), x)

    def set_input_bounds(self, lower: np.ndarray, upper: np.ndarray) -> None:
        """Move the input box of every stage to ``[lower, upper]`` (unscaled, shape ``(nu,)``)
        in the transcription, here and in the backend; the sparsity and a prepared
        factorisation stay (only the box changed).  The offset-free controller moves the box
        of its model input ``v = u + d`` by the disturbance estimate at every feedback
        (:mod:`arm_sqp.mpc.offset_free`).  No checks (hot path)."""
        ms, b = self.ms, self.backend
        views = self._input_box
        if views is None or views[0] is not b.lb:  # (a setup gives the backend new arrays)
            stage = slice(ms.na, ms.na + ms.nu)
            box = [a[: ms.N * ms.nb].reshape(ms.N, ms.nb)[:, stage]
                   for a in (ms.lb, ms.ub, self.lb, self.ub, b.lb, b.ub)]  # fmt: skip
            inv_D = 1.0 / self.D[ms.iu[0]]
            views = self._input_box = (b.lb, *box, inv_D, np.empty(ms.nu), np.empty(ms.nu))
        _, ms_lo, ms_hi, lo, hi, b_lo, b_hi, inv_D, s_lo, s_hi = views
        ms_lo[:] = lower
        ms_hi[:] = upper
        np.multiply(lower, inv_D, out=s_lo)
        np.multiply(upper, inv_D, out=s_hi)
        lo[:] = b_lo[:] = s_lo
        hi[:] = b_hi[:] = s_hi
        b.update(lb=b.lb)  # (marks the box changed: a solver that keeps its own copy reloads it)

    @property
    def gauss_newton_loaded(self) -> bool:
        """Whether the backend holds the (constant) Gauss-Newton Hessian, so that
        :meth:`values` may skip ``Px`` (``hessian=False``) before the next Gauss-Newton push."""
        return self._gn_loaded

    # -- the RTI hot path -------------------------------------------------------------------
    @property
    def gauss_newton_hot_path(self) -> bool:
        """Whether :meth:`prepare_gauss_newton` can run: a Gauss-Newton subproblem was loaded
        last and the backend has the compiled stage-wise path (fixed final time, no terminal
        inequalities: the one-call preparation writes dense ``A_k, B_k`` blocks)."""
        ms = self.ms
        return self._gn_pushed and self.backend.has_stage_path and not ms.free_time and not ms.nt

    def prepare_gauss_newton(
        self, z: np.ndarray, y_box: np.ndarray, lin: Linearization | None = None
    ) -> bool:
        """Linearise at ``z`` and factorise, for the Gauss-Newton subproblem: one batched
        sensitivity call into preallocated arrays and one compiled call
        (:meth:`arm_sqp.qp.QPBackend.prepare_dynamics`).  With ``lin``, a linearisation
        already made at ``z`` (the SQP's), its sensitivities are used instead of a new call.

        What it relies on (:attr:`gauss_newton_hot_path` checks that this subproblem was last
        loaded with the Gauss-Newton Hessian, at fixed final time):

        * when the Gauss-Newton Hessian is **constant** (every cost residual linear: the
          least-squares OCPs (12) and (16)), ``P`` stays as loaded, and the objective is
          exactly quadratic with that Hessian, so the QP gradient ``D (grad f(z) - H z)`` does
          not depend on ``z`` either and ``q`` stays as loaded; then only the dynamics change:
          ``A`` and the continuity rows of ``b_eq``, computed in C from the sensitivities
          exactly as :meth:`values` computes them;
        * otherwise (a frame target) ``P`` and ``q`` are computed from the linearisation at
          ``z`` (its Gauss-Newton blocks and gradient, as :meth:`values` does) and written
          into the backend's arrays first; the compiled call then reads them;
        * path constraints: their rows (``dg/dx`` and the right-hand sides at ``z``) are
          written into the backend's ``A`` and ``b_eq`` first (:meth:`_load_path_rows`); the
          compiled call reads their ``g_r`` and guesses the slacks' active bounds with the rest;
        * without ``lin``, where :class:`~arm_sqp.sqp.term_kernel.TermKernel` applies (frame
          targets, spheres and half-spaces besides linear terms) and a C compiler is there,
          the last two items are one compiled call (the same values to rounding; 240 -> 20 us
          on the UR5 task); else the numpy path above.

        Returns whether the factorisation succeeded (else :meth:`solve` takes the general
        path on the updated data).
        """
        ms = self.ms
        if lin is not None:
            F, Fx, Fu = (np.ascontiguousarray(a, dtype=float) for a in (lin.F, lin.Fx, lin.Fu))
            z, y_box = (np.ascontiguousarray(a, dtype=float) for a in (z, y_box))
        else:
            z, y_box, (F, Fx, Fu) = self._hot_sensitivities(z, y_box)
        kernel = self._term_kernel() if lin is None else None
        if kernel is not None and kernel.evaluate(z):  # targets and path rows in one C call
            if kernel.has_targets:
                self.backend.update(Px=kernel.Px, q=kernel.q)
            return self.backend.prepare_dynamics(z, F, Fx, Fu, self.D, y_box)
        kin = None  # (the frames of the costs and the path rows at every node: one call)
        if lin is None and (ms.ng or not ms.constant_hessian):
            kin = ms.costs.node_kinematics(z)
        if not ms.constant_hessian and lin is None and HotCosts.applies(ms):
            if self._hot_costs is None:
                self._hot_costs = HotCosts(self)
            Px, q = self._hot_costs.values(z, kin)
            self.backend.update(Px=Px, q=q)
        elif not ms.constant_hessian:
            if lin is not None:
                grad, (Hs, Hf) = lin.gradient, lin.hessian
            else:
                _, grad, (Hs, Hf) = ms.costs.value_gradient(z, kin=kin)
            self.backend.update(
                Px=ms.hessian_values(Hs, Hf) * self._P_scale,
                q=(grad - ms.hessian_matvec(Hs, Hf, z)) * self.D,
            )
        if ms.ng:
            self._load_path_rows(z, lin, kin)
        return self.backend.prepare_dynamics(z, F, Fx, Fu, self.D, y_box)

    def _term_kernel(self) -> TermKernel | None:
        """The compiled term values of this subproblem (:mod:`arm_sqp.sqp.term_kernel`),
        made at the first preparation; None where it does not apply or cannot be built."""
        if self._terms is False:
            self._terms = TermKernel.make(self)
        return self._terms

    def _hot_sensitivities(self, z, y_box):
        """``(z, y_box, (F, Fx, Fu))``: copies of ``z``, ``y_box`` in preallocated buffers and
        the sensitivities of all intervals at ``z`` (one batched kernel call)."""
        ms = self.ms
        if self._hot is None:
            N, nx, nu, nb = ms.N, ms.nx, ms.nu, ms.nb
            zb, yb = np.empty(ms.nz), np.empty(ms.nz)
            stages = zb[: N * nb].reshape(N, nb)
            self._hot = dict(
                z=zb, y_box=yb, X=stages[:, :nx], U=stages[:, nx:], h=ms.interval_lengths(z),
                Xc=np.empty((N, nx)), Uc=np.empty((N, nu)),
                out=(np.empty((N, nx)), np.empty((N, nx, nx)), np.empty((N, nx, nu)),
                     np.empty((N, nx))),
            )  # fmt: skip
        hot = self._hot
        np.copyto(hot["z"], z)  # preallocated: the kernel reads and writes fixed buffers
        np.copyto(hot["y_box"], y_box)
        X, U = hot["Xc"], hot["Uc"]
        np.copyto(X, hot["X"])
        np.copyto(U, hot["U"])
        F, Fx, Fu, _ = _sensitivities(ms, X, U, hot["h"], hot["out"])
        return hot["z"], hot["y_box"], (F, Fx, Fu)

    def _load_path_rows(self, z, lin: Linearization | None, kin=None) -> None:
        """Write the path rows ``g_r' x_k + s_r = b_r`` of the subproblem at ``z`` into the
        backend's ``A`` values and ``b_eq``: ``g_r = dg/dx`` at ``x_k``, ``b_r = g_r' x_k -
        g(x_k)`` (``= A z - c`` on those rows: the slack cancels).  From ``lin`` when given
        (its constraint Jacobian holds them), else from ``kin`` (the costs'
        :meth:`~arm_sqp.ocp.evaluation.TermObjective.node_kinematics` at ``z``) or one
        evaluation of the path terms."""
        ms, be = self.ms, self.backend
        X = z[ms.ix[1:]]
        if lin is not None:
            dG = lin.jac_values[self._path_pos].reshape(ms.N, ms.ng, ms.nx)
            g = lin.constraints[self._path_rows].reshape(ms.N, ms.ng) - z[ms.i_s]
        elif kin is not None:
            g, dG = ms.path.jacobian(X, (kin[0][1:], kin[1][1:], ms.costs.frames))
        else:
            g, dG = ms.path.jacobian(X)
        be.A_eq.data[self._path_pos] = dG.reshape(-1) * self._path_scale
        be.b_eq[self._path_rows] = (np.matmul(dG, X[:, :, None])[:, :, 0] - g).reshape(-1)

    # -- solving ----------------------------------------------------------------------------
    def prepare(self, z: np.ndarray, y_box: np.ndarray) -> bool:
        """Factorise for the active set predicted by ``(z, y_box)`` (unscaled) ahead of the
        next :meth:`solve`; False when that system is singular."""
        return self.backend.prepare_active_set(z / self.D, y_box * self.D)

    def solve(self, z, y_eq=None, y_box=None) -> tuple[QPResult, np.ndarray | None, ...]:
        """Solve the loaded subproblem warm-started at ``(z, y_eq, y_box)`` (unscaled).

        Returns ``(qp, z_new, y_eq_new, y_box_new)``; the last three are ``None`` unless
        :attr:`QPResult.ok` (``qp.describe()`` says why).
        """
        D = self.D
        # (the backend tries a prepared factorisation first: then no solver runs)
        qp = self.backend.solve(z / D, y_eq, None if y_box is None else y_box * D)
        if not qp.ok:
            return qp, None, None, None
        return qp, qp.x * D, qp.y_eq, qp.y_box / D


def _sensitivities(ms: MultipleShooting, X, U, h, out):
    """``(F, Fx, Fu, Fh)`` of all intervals, written into ``out`` by the transcription's step
    kernel (one compiled call on the compiled model path)."""
    return ms.kernel.sensitivities(X, U, h, out=out)
