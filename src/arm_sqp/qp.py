"""QP backends with one interface and a fixed sparsity pattern.

Every SQP subproblem (and every RTI step) has the form::

    min  0.5 x' P x + q' x     s.t.   A_eq x = b_eq,   lb <= x <= ub

with ``P`` given as its upper triangle.  The pattern of ``P`` and ``A_eq`` is fixed at
:meth:`QPBackend.setup`; later calls only :meth:`QPBackend.update` values.  Multipliers follow
one convention for every backend: ``P x + q + A_eq' y_eq + y_box = 0`` (``y_box > 0`` where an
upper bound is active, ``< 0`` at a lower bound).

Backends (:func:`make_backend`):

* ``"osqp"`` (default) -- one persistent ``osqp.OSQP`` object: ``setup`` once, then
  ``update(Px=, Ax=, q=, l=, u=)`` and a primal-dual warm start per solve, with solution
  polishing so that the ADMM answer is refined to the accuracy of a direct KKT solve.
* any solver of ``qpsolvers`` by name (``piqp``, ``proxqp``, ``clarabel``, ``daqp``, ...) --
  the problem is passed whole at each solve; the box is passed as ``lb/ub``.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .errors import SolverError

QP_STATUSES = ("solved", "inaccurate", "infeasible", "max_iter", "failed")


@dataclass
class QPResult:
    """How one QP solve ended.

    Attributes
    ----------
    status : str
        One of ``solved``, ``inaccurate``, ``infeasible``, ``max_iter``, ``failed``.
    x, y_eq, y_box : arrays
        Primal solution and multipliers (``None`` when the backend returned none).
    iterations : int
        Backend iterations (ADMM or interior-point), 0 when unknown.
    solve_time_s : float
        Wall time of the backend call [s].
    """

    status: str
    x: np.ndarray | None
    y_eq: np.ndarray | None
    y_box: np.ndarray | None
    iterations: int = 0
    solve_time_s: float = 0.0
    info: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "solved" and self.x is not None and bool(np.all(np.isfinite(self.x)))


class QPBackend(ABC):
    """A QP solver kept alive across solves with a fixed sparsity pattern."""

    name = "abstract"

    def setup(self, P: sp.csc_matrix, q, A_eq: sp.csc_matrix, b_eq, lb, ub) -> None:
        """Fix the pattern (``P`` upper triangle, ``A_eq``) and set the first values."""
        self.n, self.m = P.shape[0], A_eq.shape[0]
        self.P, self.A_eq = P.copy(), A_eq.copy()
        self.q, self.b_eq = np.array(q, float), np.array(b_eq, float)
        self.lb, self.ub = np.array(lb, float), np.array(ub, float)
        self._setup()

    def update(self, *, Px=None, q=None, Ax=None, b_eq=None, lb=None, ub=None) -> None:
        """Refresh values; ``Px``/``Ax`` are the ``.data`` arrays in the setup pattern."""
        if Px is not None:
            self.P.data[:] = Px
        if Ax is not None:
            self.A_eq.data[:] = Ax
        if q is not None:
            self.q[:] = q
        if b_eq is not None:
            self.b_eq[:] = b_eq
        if lb is not None:
            self.lb[:] = lb
        if ub is not None:
            self.ub[:] = ub
        self._update(Px is not None, Ax is not None, q is not None, b_eq is not None,
                     lb is not None or ub is not None)

    @abstractmethod
    def _setup(self) -> None: ...

    def _update(self, Px: bool, Ax: bool, q: bool, beq: bool, box: bool) -> None:
        """Push changed values to the solver (default: nothing, data is read at solve)."""

    def set_tolerance(self, eps: float) -> None:
        """Ask for accuracy ``eps`` in the next solves (inexact SQP); default: ignored."""

    @abstractmethod
    def solve(self, x0: np.ndarray | None = None, y_eq0=None, y_box0=None) -> QPResult:
        """Solve with the current values, warm-started from ``x0``/``y`` where supported."""


class OSQPBackend(QPBackend):
    """Persistent OSQP: equality rows and an identity block for the box, one pattern.

    Parameters
    ----------
    eps_abs, eps_rel : float
        ADMM tolerances; polishing then refines the solution on the detected active set.
    max_iter : int
    polish : bool
    rho, sigma, alpha, scaling, adaptive_rho_interval : OSQP settings
    """

    name = "osqp"

    def __init__(self, eps_abs: float = 1e-6, eps_rel: float = 1e-6, max_iter: int = 20000,
                 polish: bool = True, eps_min: float = 1e-9, eps_max: float = 1e-3,
                 **settings) -> None:
        self.eps_min, self.eps_max = eps_min, eps_max
        self._eps = eps_abs
        self.settings = dict(
            eps_abs=eps_abs, eps_rel=eps_rel, max_iter=max_iter, polishing=polish,
            polish_refine_iter=10, verbose=False, warm_starting=True, check_termination=10,
            eps_prim_inf=1e-7, eps_dual_inf=1e-7,
        )
        self.settings.update(settings)

    def _setup(self) -> None:
        import osqp

        n, m = self.n, self.m
        A_ids = self.A_eq.copy()
        A_ids.data = np.arange(1, A_ids.nnz + 1, dtype=float)
        eye = sp.identity(n, format="csc") * 0.0
        eye.data = np.arange(A_ids.nnz + 1, A_ids.nnz + n + 1, dtype=float)
        full = sp.vstack([A_ids, eye], format="csc")
        full.sort_indices()
        self._perm = full.data.astype(np.int64) - 1
        self._Avals = np.concatenate([self.A_eq.data, np.ones(n)])
        full.data = self._Avals[self._perm]
        self._A_full = full
        self._l = np.concatenate([self.b_eq, self.lb])
        self._u = np.concatenate([self.b_eq, self.ub])
        self.solver = osqp.OSQP()
        try:
            self.solver.setup(self.P, self.q, full, self._l, self._u, **self.settings)
        except Exception as exc:  # OSQP raises ValueError/OSQPException on bad data
            raise SolverError(f"OSQP setup failed: {exc}") from None
        self._m_full = m + n

    def set_tolerance(self, eps: float) -> None:
        eps = float(min(max(eps, self.eps_min), self.eps_max))
        if eps != self._eps:
            self.solver.update_settings(eps_abs=eps, eps_rel=eps)
            self._eps = eps

    def _update(self, Px, Ax, q, beq, box) -> None:
        kw = {}
        if Px:
            kw["Px"] = self.P.data
        if Ax:
            self._Avals[: self.A_eq.nnz] = self.A_eq.data
            kw["Ax"] = self._Avals[self._perm]
        if q:
            kw["q"] = self.q
        if beq or box:
            self._l[: self.m], self._u[: self.m] = self.b_eq, self.b_eq
            self._l[self.m :], self._u[self.m :] = self.lb, self.ub
            kw["l"], kw["u"] = self._l, self._u
        if kw:
            self.solver.update(**kw)

    def solve(self, x0=None, y_eq0=None, y_box0=None) -> QPResult:
        if x0 is not None:
            y = None
            if y_eq0 is not None and y_box0 is not None:
                y = np.concatenate([y_eq0, y_box0])
            self.solver.warm_start(x=x0, y=y)
        t0 = time.perf_counter()
        res = self.solver.solve(raise_error=False)
        dt = time.perf_counter() - t0
        info = res.info
        code = info.status_val
        status = {1: "solved", 2: "inaccurate", 3: "infeasible", 4: "infeasible",
                  7: "max_iter"}.get(code, "failed")
        if status == "inaccurate" and info.status_polish == 1:
            status = "solved"
        x = res.x if status in ("solved", "inaccurate", "max_iter") else None
        y = res.y
        return QPResult(
            status=status,
            x=None if x is None else np.array(x),
            y_eq=None if x is None else np.array(y[: self.m]),
            y_box=None if x is None else np.array(y[self.m :]),
            iterations=int(info.iter),
            solve_time_s=dt,
            info={"osqp_status": info.status, "polish": int(info.status_polish),
                  "prim_res": float(info.prim_res), "dual_res": float(info.dual_res)},
        )


class QpsolversBackend(QPBackend):
    """Any solver of ``qpsolvers`` by name; the whole problem is handed over per solve."""

    def __init__(self, solver: str, **settings) -> None:
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise SolverError(
                f"QP solver {solver!r} is not installed; available here: "
                f"{', '.join(available_backends())}"
            )
        self.name = solver
        self.settings = settings

    def _setup(self) -> None:
        # qpsolvers wants the full symmetric P
        self._diag = None

    def solve(self, x0=None, y_eq0=None, y_box0=None) -> QPResult:
        from qpsolvers import Problem, solve_problem

        Pu = self.P
        Pfull = (Pu + sp.triu(Pu, 1).T).tocsc()
        problem = Problem(P=Pfull, q=self.q, A=self.A_eq, b=self.b_eq, lb=self.lb, ub=self.ub)
        t0 = time.perf_counter()
        try:
            sol = solve_problem(problem, solver=self.name, initvals=x0, **self.settings)
        except Exception as exc:  # a backend error is a failed solve, not a crash
            return QPResult("failed", None, None, None, 0, time.perf_counter() - t0,
                            {"error": f"{type(exc).__name__}: {exc}"})
        dt = time.perf_counter() - t0
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            return QPResult("failed", None, None, None, 0, dt, {"found": bool(sol.found)})
        y_eq = np.zeros(self.m) if sol.y is None else np.asarray(sol.y, float)
        y_box = np.zeros(self.n) if sol.z_box is None else np.asarray(sol.z_box, float)
        iters = 0
        extras = getattr(sol, "extras", {}) or {}
        for key in ("iter", "iterations", "iter_count"):
            if key in extras:
                iters = int(extras[key])
        return QPResult("solved", np.asarray(sol.x, float), y_eq, y_box, iters, dt)


def available_backends() -> list[str]:
    """Names accepted by :func:`make_backend` on this machine."""
    import qpsolvers

    names = ["osqp"] + [s for s in qpsolvers.available_solvers if s != "osqp"]
    return names


def make_backend(name: str = "osqp", **settings) -> QPBackend:
    """A QP backend by name: ``"osqp"`` (persistent, warm-started) or a qpsolvers solver.

    ``"qpsolvers:osqp"`` selects OSQP through qpsolvers (a fresh setup per solve).
    """
    if name == "osqp":
        return OSQPBackend(**settings)
    if name.startswith("qpsolvers:"):
        return QpsolversBackend(name.split(":", 1)[1], **settings)
    import qpsolvers

    if name in qpsolvers.available_solvers:
        return QpsolversBackend(name, **settings)
    raise SolverError(
        f"unknown QP solver {name!r}; available here: {', '.join(available_backends())}"
    )
