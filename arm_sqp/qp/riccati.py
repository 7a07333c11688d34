"""Stage-wise QP solver: a compiled Riccati recursion with the active-set polish on top.

The multiple-shooting QP of a fixed-time problem (:mod:`arm_sqp.ocp.transcription`, scaled by the
SQP) is, in the variables ``w = [x_0, u_0, ..., x_{N-1}, u_{N-1}, x_N]``::

    min  sum_k 0.5 [x_k; u_k]' H_k [x_k; u_k] + q_k' [x_k; u_k] + 0.5 x_N' H_N x_N + q_N' x_N
    s.t. x_0 = xbar,  x_{k+1} = A_k x_k + B_k u_k + c_k,  (x_N = x_goal),  lb <= w <= ub.

:class:`RiccatiSolver` has the interface of :class:`arm_sqp.qp.active_set.ActiveSetRefiner`
(``prepare`` / ``solve_prepared`` / ``refine``) and makes the same decisions: the same guess of
the active set from ``(x, y_box)``, the same one-bound-at-a-time corrections, the same early
abandon.  Only the linear algebra differs: instead of a band LU of the whole KKT matrix, a
fixed input is eliminated from its stage and the Riccati recursion runs over the free inputs;
fixed states and the terminal rows (problem (12)) are equality constraints across stages,
handled by a Schur complement on top of the recursion.  The factorisation (``rc_factor``) and
the solve with its KKT check (``rc_solve``) are hand-written C (``csrc/riccati.c``), built once
by :func:`arm_sqp.dynamics.codegen.build_library` and called through ctypes on preallocated arrays.

After a correction the factorisation is redone only where the corrected bound changes it
(``rc_refactor``), bit for bit what a full ``rc_factor`` gives: the recursion sees input
bounds only (and node 0's), so a state bound of nodes 1..N keeps it and rebuilds the Schur
complement from the kept columns ``E K^-1 e_l`` (one vector pass for an added bound, none for a
released one), and an input bound of stage ``k`` redoes the recursion of stages ``k..0`` and
every Schur column; the stage data are not gathered again.  The corrections stay one bound at
a time, so the SQP's iterates do not change (`benchmarks/README.md` has the timing).

Path rows (``StageLayout.ng`` per node ``k = 1..N``, fixed time): ``g_r' x_k + s_r = b_r``
with slacks ``s >= 0`` after ``x_N``.  A free slack defines ``s_r`` and its row leaves the
recursion; a slack at its bound makes ``g_r' x_k = b_r - s_r`` a Schur row like a fixed
state's (a row vector on node ``k`` instead of a unit row); a slack correction refactorises
as a state bound does.  The interior point does not take them.

Free final time: every node carries its copy ``T_k`` of ``t_f`` (``T_{k+1} = T_k``), so the
"state" of the recursion is the node ``(x_k, T_k)``; ``A_k`` is then sparse (its T row is
``[0, 1, 0]``, entries outside the pattern stay zero) and only the first ``n0 = nx`` components
of node 0 have initial rows.  The others (``T_0``) are chosen to minimise the stage-0 value
function ``0.5 w' P_0 w + p_0' w`` (a Cholesky of ``P_0`` over them), or sit at their bound when
it is active; a bound on a later copy is a stage-crossing constraint like any fixed state.

Reduced stage Hessians must be positive definite (the Gauss-Newton Hessian and the convexified
exact Hessian are); ``refine(..., indefinite=True)`` (the unconvexified Newton polish of
:mod:`arm_sqp.sqp`, through :meth:`arm_sqp.qp.QPBackend.polish_with`) LU-factorises a block
that is not, and fails (for the band LU to take over) when the solution's residual stays above
1e-8.  ``rc_ipm`` (:mod:`arm_sqp.qp.stage_ipm`) runs an interior-point method on the same
workspace.  Every failure leaves a reason in :attr:`RiccatiSolver.last_failure`.
"""

from __future__ import annotations

import ctypes

import numpy as np
import scipy.sparse as sp

from .riccati_kernel import Workspace, load_library, warn_once, workspace_arrays
from .riccati_reuse import FactorReuse
from .stage_layout import StageLayout, _maps, stage_layout

__all__ = ["RiccatiSolver", "StageLayout", "load_library", "stage_layout", "warn_once"]

_I32 = np.int32


class RiccatiSolver(FactorReuse):
    """Polish / solve QPs of one stage layout with the compiled Riccati recursion.

    Build with :meth:`create`; the methods mirror :class:`~arm_sqp.qp.active_set.ActiveSetRefiner`
    and return ``(x, y_eq, y_box, steps)`` or ``None`` (reason in :attr:`last_failure`).

    Parameters
    ----------
    lib : the loaded kernel;  maps : from :func:`_maps`;  layout : StageLayout
    max_steps : int, active-set corrections tried;  tol : float, as in ActiveSetRefiner.
    """

    def __init__(self, lib, maps, layout: StageLayout, max_steps: int = 8, tol: float = 1e-9):
        self.lib, self.layout, self.max_steps, self.tol = lib, layout, max_steps, tol
        N, nx, nu, nt, n0 = layout.N, layout.nx, layout.nu, layout.n_terminal, layout.n0
        nb, ng = nx + nu, layout.ng
        nz, m = N * nb + nx, layout.m  # (nz: the stage variables; nzs with the slacks)
        nzs = layout.nz
        pmap1, amap, self._const = maps[0], maps[2], maps[3]
        nsmax = N * nx + nt + N * ng
        self._arrays = a = workspace_arrays(layout, maps)
        self._addresses = {name: arr.ctypes.data for name, arr in a.items()}
        # (not S, W: up to (N nx)^2 entries, of which the kernel writes what it reads (the
        # leading ns x ns block, the fixed set's columns) first; zeroing costs more than a solve)
        kept = ("pmap1", "pmap2", "amap", "apos", "gpos", "S", "W")
        self._values = [arr for name, arr in a.items() if name not in kept]
        ws = Workspace()
        ws.N, ws.nx, ws.nu, ws.nz, ws.m, ws.nterm = N, nx, nu, nz, m, nt
        ws.nP, ws.nA, ws.nsmax, ws.tol, ws.refine = len(pmap1), len(amap), nsmax, tol, 1
        ws.n0, ws.tie, ws.ng, ws.nzs = n0, 1, ng, nzs
        self._ws, self._ref = ws, ctypes.byref(ws)
        self._pointers: dict[int, tuple[np.ndarray, int]] = {}
        self.reset()

    def reset(self) -> None:
        """Back to the state of a new solver (the pattern's maps kept): every value and
        workspace array zero (the Schur block ``S`` is written before it is read), nothing
        bound, nothing factorised."""
        for arr in self._values:
            arr.fill(0)
        self._workspace_changed()
        ws = self._ws
        for name, address in self._addresses.items():
            setattr(ws, name, address)
        ws.ns = ws.n_bad = ws.n_refined = ws.schur_ok = 0
        ws.changed = -1
        self._factored = False
        self._bound: dict[str, np.ndarray] = {}
        self._pointers.clear()
        self._hot_prepare: tuple | None = None
        self.last_failure = ""
        self._unsettled = False

    @classmethod
    def create(
        cls, P_upper: sp.csc_matrix, A: sp.csc_matrix, layout: StageLayout, **kw
    ) -> tuple[RiccatiSolver | None, str]:
        """A solver for the patterns of ``P_upper`` and ``A``, or ``None`` and the reason."""
        lib, why = load_library(layout.nx, layout.nu)
        if lib is None:
            return None, why
        maps = _maps(P_upper, A, layout)
        if isinstance(maps, str):
            return None, f"not a stage-structured QP: {maps}"
        return cls(lib, maps, layout, **kw), ""

    # -- pieces -----------------------------------------------------------------------------
    def _bind(self, name: str, val) -> None:
        """Let the kernel read ``val`` in place when it is a float64 C array of the right size
        (the backend's own arrays, refreshed in place: no copy per call), else a copy."""
        if val is self._bound.get(name):
            return
        self._hot_prepare = None  # a binding changes: the cached call of prepare_dynamics too
        own = self._arrays[name]
        if (
            isinstance(val, np.ndarray)
            and val.dtype == np.float64
            and val.flags.c_contiguous
            and val.shape == own.shape
        ):
            setattr(self._ws, name, val.ctypes.data)
            self._bound[name] = val
        else:
            np.copyto(own, val)
            setattr(self._ws, name, own.ctypes.data)
            self._bound.pop(name, None)

    def _load(self, P_data, A_data, q=None, b=None, lb=None, ub=None) -> bool:
        pairs = ("Pd", P_data), ("Ad", A_data), ("q", q), ("b", b), ("lb", lb), ("ub", ub)
        for name, val in pairs:
            if val is not None:
                self._bind(name, val)
        if A_data is not None:
            self._factored = False
            if not np.all(np.asarray(A_data)[self._const] == 1.0):
                self.last_failure = "the constant entries of A are not the pattern's ones"
                return False
        return True

    def _factor(self) -> bool:
        return self._factored_as(self.lib.rc_factor(self._ref))

    def _factored_as(self, rc: int) -> bool:
        self._workspace_changed()
        self._factored = rc == 0
        self._unsettled = False
        if rc > 0:
            self.last_failure = f"stage {rc - 1}: reduced input Hessian not positive definite"
        elif rc == -1:
            self.last_failure = "fixed states / terminal rows: Schur complement singular"
        elif rc == -3:
            self.last_failure = "a bound on x_0 is active (x_0 is pinned by its equality)"
        elif rc == -4:
            self.last_failure = "node 0: value function not positive definite in T_0"
        elif rc == -5:
            self.last_failure = "the RTI preparation needs a fixed-time layout"
        return self._factored

    def _guess(self, x, y_box) -> None:
        x = np.ascontiguousarray(x, float)
        y_box = np.ascontiguousarray(y_box, float)
        self.lib.rc_guess(self._ref, x.ctypes.data, y_box.ctypes.data)

    def _iterate(self, steps: int, factored: bool):
        a = self._arrays
        self._unsettled = False
        lib = self.lib
        seen: set[bytes] = set()  # the active sets tried (a repeated one would cycle)
        for step in range(1, steps + 1):
            if not factored:  # (after a correction: only what it changed, see the top)
                rc = (lib.rc_refactor if step > 1 else lib.rc_factor)(self._ref)
                if not self._factored_as(rc):
                    return None
            factored = False
            n_bad = self.lib.rc_solve(self._ref)
            if n_bad < 0:
                self.last_failure = "non-finite solution"
                return None
            if n_bad == 0:
                self.last_failure = ""
                x, y, y_box = a["x"].copy(), a["y"].copy(), a["ybox"].copy()
                if self.layout.n0 < self.layout.nx:
                    self._spread_tied(x, y, y_box)
                return x, y, y_box, step
            self._factored = False  # the kernel corrected the active set: refactorise
            if n_bad > 2 * (steps - step) + 1:
                break  # far more wrong bounds than corrections left (as ActiveSetRefiner)
            if steps > 8:  # (deterministic corrections: an active set met again would cycle)
                key = a["fix"].tobytes()
                if key in seen:
                    self.last_failure = f"the active set cycled after {step} corrections"
                    self._unsettled = True
                    return None
                seen.add(key)
        self.last_failure = f"the active set did not settle in {steps} corrections"
        self._unsettled = True
        return None

    def _spread_tied(self, x, y, y_box) -> None:
        """Spread the bound multiplier of a fixed tied copy (``T_k``, see ``rc_guess``) evenly
        over every copy at that bound, and move the multipliers of the rows
        ``T_{k+1} - T_k = 0`` with it: an equally exact KKT point, whose multipliers do not
        depend on which copy the guess fixed (the SQP's merit penalty grows with
        ``max |y|``; the interior point's multipliers are spread so too)."""
        lay = self.layout
        N, nx, nb, n0 = lay.N, lay.nx, lay.nx + lay.nu, lay.n0
        lb, ub = (
            self._bound.get("lb", self._arrays["lb"]),
            self._bound.get("ub", self._arrays["ub"]),
        )
        for i in range(n0, nx):
            idx = np.arange(N + 1) * nb + i
            fixed = np.flatnonzero(y_box[idx])
            if len(fixed) != 1:
                continue
            j = idx[fixed[0]]
            side = ub if y_box[j] > 0 else lb
            bound = side[j]
            at = (side[idx] == bound) & (np.abs(x[idx] - bound) <= 1e-9 * max(1.0, abs(bound)))
            if at.sum() < 2:
                continue
            new = np.where(at, y_box[j] / at.sum(), 0.0)
            delta = new - y_box[idx]
            y_box[idx] = new
            rows = n0 + np.arange(N) * nx + i  # the row T_{k+1} - T_k = 0 of interval k
            y[rows] += np.cumsum(delta[:-1])

    @property
    def numerical_failure(self) -> bool:
        """Whether the last call failed for a numerical reason (not positive definite,
        singular, non-finite), where the band LU on the same active set may still succeed;
        an active set that does not settle would not settle there either."""
        return bool(self.last_failure) and not self._unsettled

    # -- public (as ActiveSetRefiner) -------------------------------------------------------
    def prepare(self, P_data, A_data, x, y_box, lb, ub) -> bool:
        """Factorise for the active set predicted by ``(x, y_box)``; False if that failed."""
        if not self._load(P_data, A_data, lb=lb, ub=ub):
            return False
        self._guess(x, y_box)
        return self._factor()

    def prepare_dynamics(self, P_data, q, A_data, b, lb, ub, z, F, Fx, Fu, D, y_box) -> bool:
        """The RTI preparation in one compiled call (``rc_prepare_dynamics``).

        From the sensitivities ``F (N, nx)``, ``Fx (N, nx, nx)``, ``Fu (N, nx, nu)`` at the
        unscaled iterate ``z``, it writes the dynamics values of the QP *into* ``A_data`` and
        the continuity rows of ``b`` (the backend's own arrays: both paths then see them),
        guesses the active set from ``(z / D, y_box * D)`` and factorises.  ``P_data`` and
        ``q`` must already hold the subproblem's (constant Gauss-Newton) values.  All arrays
        are float64 and C-contiguous.  Returns whether the factorisation succeeded.
        """
        args = (P_data, q, A_data, b, lb, ub, z, F, Fx, Fu, D, y_box)
        hot = self._hot_prepare  # the same arrays as last time: bindings, addresses stand
        if hot is not None and all(a is h for a, h in zip(args, hot[0], strict=True)):
            return self._factored_as(self.lib.rc_prepare_dynamics(*hot[1]))
        for name, val in (("Pd", P_data), ("q", q), ("Ad", A_data), ("b", b)):
            self._bind(name, val)
            if self._bound.get(name) is not val:
                raise ValueError(f"{name} must be a C-contiguous float64 array written in place")
        self._bind("lb", lb)
        self._bind("ub", ub)
        ptr = self._pointer
        c_args = (self._ref, ptr(z), ptr(F), ptr(Fx), ptr(Fu), ptr(D), ptr(y_box))
        rc = self.lib.rc_prepare_dynamics(*c_args)
        if self._bound.get("lb") is lb and self._bound.get("ub") is ub:
            self._hot_prepare = (args, c_args)
        return self._factored_as(rc)

    def ipm_work_size(self) -> int:
        """Length of the float64 work array :meth:`interior_point` needs (the barrier stage
        blocks and the interior point's vectors)."""
        lay = self.layout
        nb = lay.nx + lay.nu
        n, m = lay.N * nb + lay.nx, lay.n0 + lay.N * lay.nx + lay.n_terminal
        return lay.N * nb * nb + lay.nx * lay.nx + 13 * n + 2 * m

    @property
    def has_interior_point(self) -> bool:
        """Whether :meth:`interior_point` can run on this layout (not with path rows)."""
        return self.layout.ng == 0

    def interior_point(
        self, P_data, q, A_data, b, lb, ub, x, y, y_box, work, max_iter: int, tol: float
    ) -> tuple[int, str]:
        """Run the interior point ``rc_ipm`` (:mod:`arm_sqp.qp.stage_ipm`) on this QP from
        ``x``, on this solver's workspace; ``x``, ``y``, ``y_box`` (C-contiguous float64) hold
        the last iterate afterwards, ``work`` is :meth:`ipm_work_size` long.

        Returns ``(rc, why)``: ``rc >= 0`` converged in ``rc`` iterations; ``-1 - max_iter``
        not converged; ``-1 - k`` stopped after ``k`` iterations by a numerical failure;
        ``-1000000`` failed before a first iterate (also when the values could not be
        loaded).  ``why`` says what failed (``""`` when nothing did).  Any prepared
        factorisation is gone afterwards (the workspace holds the barrier system)."""
        if not self.has_interior_point:
            return -1000000, "the interior point does not take path rows"
        if not self._load(P_data, A_data, q, b, lb, ub):
            return -1000000, self.last_failure
        ptr = lambda a: a.ctypes.data  # noqa: E731
        rc = self.lib.rc_ipm(self._ref, ptr(x), ptr(y), ptr(y_box), ptr(work), max_iter, tol)
        self._factored = False
        self._workspace_changed()
        if rc >= 0 or rc == -1 - max_iter:
            return rc, ""
        code = self._ws.n_bad
        if code == -20:
            return rc, "a box with no interior (lb >= ub)"
        if code == 0:
            return rc, "non-finite step"
        self._factored_as(code)  # (code != 0: names the failure, leaves nothing factorised)
        return rc, self.last_failure

    def _pointer(self, arr: np.ndarray) -> int:
        """Data address of a float64 C array (cached for reused buffers: ``.ctypes.data``
        costs microseconds, more than the kernel's stage loop)."""
        hit = self._pointers.get(id(arr))
        if hit is not None and hit[0] is arr:
            return hit[1]
        if arr.dtype != np.float64 or not arr.flags.c_contiguous:
            raise ValueError("the RTI preparation needs C-contiguous float64 arrays")
        if len(self._pointers) > 64:
            self._pointers.clear()
        ptr = arr.ctypes.data
        self._pointers[id(arr)] = (arr, ptr)
        return ptr

    def solve_prepared(self, q, b, lb, ub):
        """Solve with the prepared factorisation (corrected if needed), or ``None``."""
        if not self._factored:
            self.last_failure = "nothing prepared"
            return None
        self._load(None, None, q, b, lb, ub)
        return self._iterate(self.max_steps, factored=True)

    def refine(
        self,
        P_data,
        q,
        A_data,
        b,
        lb,
        ub,
        x,
        y_box,
        max_steps: int | None = None,
        indefinite: bool = False,
        tie_copies: bool = True,
    ):
        """Exact KKT point on the active set suggested by ``(x, y_box)``, or ``None``.

        ``indefinite``: a reduced stage Hessian that is not positive definite is factorised by
        an LU with pivoting instead of failing (the KKT point of an indefinite QP on its
        active set, as the band LU gives it; a solution whose residual stays above 1e-8 after
        refinement fails, so that the band LU takes over).

        ``tie_copies``: of the tied node components without initial rows (the copies ``T_k``)
        only the first one guessed at a bound is fixed (``False``: every one, as the band LU
        guesses; that system is singular when two are)."""
        if not self._load(P_data, A_data, q, b, lb, ub):
            return None
        self._ws.tie = int(tie_copies)
        self._guess(x, y_box)
        self._ws.tie = 1
        if not indefinite:
            return self._iterate(max_steps or self.max_steps, factored=False)
        self._ws.indefinite = 1
        try:  # (the last indefinite polish's factorisation, when it fits: riccati_reuse)
            held = self._holds_factor(P_data, A_data)
            out = self._iterate(max_steps or self.max_steps, factored=held)
            self._keep_factor(out, P_data, A_data)
            return out
        finally:
            self._ws.indefinite = 0
            self._factored = False  # (not a factorisation solve_prepared may reuse)
