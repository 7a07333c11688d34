"""QP backends with one interface and a fixed sparsity pattern.

Every SQP subproblem (and every RTI step) has the form::

    min  0.5 x' P x + q' x     s.t.   A_eq x = b_eq,   lb <= x <= ub

with ``P`` given as its upper triangle.  The pattern of ``P`` and ``A_eq`` is fixed at
:meth:`QPBackend.setup`; later calls only :meth:`QPBackend.update` values.  Multipliers follow
one convention for every backend: ``P x + q + A_eq' y_eq + y_box = 0`` (``y_box > 0`` where an
upper bound is active, ``< 0`` at a lower bound).

Backends (:func:`make_backend`):

* ``"osqp"`` (default) -- one persistent ``osqp.OSQP`` object: ``setup`` once, then
  ``update(Px=, Ax=, q=, l=, u=)`` and a primal-dual warm start per solve.  ADMM runs in growing
  chunks (50, 100, 200, ... iterations); after each chunk the active set it suggests is polished
  exactly (:mod:`arm_sqp.qp.active_set`), and the solve ends as soon as that succeeds.  This is what
  makes OSQP reliable on problem (16) with ``P = 1e8``, where plain ADMM needs tens of thousands
  of iterations to reach 1e-8.
* any solver of ``qpsolvers`` by name (``piqp``, ``proxqp``, ``clarabel``, ``daqp``, ...) --
  the whole problem is handed over per solve (these solvers have no update interface through
  qpsolvers), with tight default tolerances, then polished the same way.

Two paths (``QPResult.path`` says which one solved each QP, ``fallback_reason`` why the
stage-wise path did not):

* **stage-wise** (``"riccati"``): when :meth:`QPBackend.setup` gets a
  :class:`~arm_sqp.qp.riccati.StageLayout` (multiple shooting, fixed or free final time) and a C
  compiler is there, the polish is the compiled Riccati recursion of :mod:`arm_sqp.qp.riccati`; a
  prepared factorisation or the warm start's active set then solves the QP without the
  backend at all.  For free time, when the warm start's active set does not solve it, the
  interior point of :mod:`arm_sqp.qp.stage_ipm` on the same Riccati finds the active set
  (``"ipm+riccati"``; ``"ipm"`` when a degenerate active set leaves the converged interior
  point unpolished) before ADMM would run (``stage_ipm`` setting).
* **general** (the backend's name, e.g. ``"osqp+riccati"`` when ADMM ran and the Riccati
  polished its active set, ``"osqp+band-lu"`` with the band-LU polish of
  :mod:`arm_sqp.qp.active_set`): any QP, and the fallback when the stage-wise path cannot be
  built (no compiler) or fails (reduced Hessian not positive definite,
  predicted active set wrong).  A numerical failure of the Riccati polish falls back to the
  band LU on the same active set.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from .base import QP_STATUSES, QPBackend, QPResult

__all__ = [
    "QP_STATUSES",
    "OSQPBackend",
    "QPBackend",
    "QPResult",
    "QpsolversBackend",
    "available_backends",
    "make_backend",
]


def _exception_text(exc: Exception, limit: int = 300) -> str:
    """``"Type: first line of the message"``, at most ``limit`` characters."""
    text = str(exc).strip().splitlines()
    line = f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")
    return line if len(line) <= limit else line[: limit - 3] + "..."


_OSQP_STATUS = {1: "solved", 2: "inaccurate", 3: "infeasible", 4: "infeasible", 7: "max_iter"}

# tolerances that let interior-point backends reach the SQP's 1e-8 feasibility
_QPSOLVERS_DEFAULTS = {
    "piqp": dict(eps_abs=1e-10, eps_rel=1e-10),
    "proxqp": dict(eps_abs=1e-7),  # tighter makes proxqp report "not found" on problem (16)
    "clarabel": dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10),
    "osqp": dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=100000, polishing=True),
}


class OSQPBackend(QPBackend):
    """Persistent OSQP: equality rows and an identity block for the box, one pattern.

    Parameters
    ----------
    eps_abs, eps_rel : float
        ADMM tolerances (the polish, not ADMM, provides the final accuracy).
    max_iter : int
        ADMM iterations per solve at most, over all chunks.
    first_chunk : int
        ADMM iterations before the first polish attempt; chunks then double.
    refine : bool
        Polish on the active set (``False``: plain OSQP with its own polishing).
    warm_polish_steps, stage_path, stage_polish_steps, stage_ipm
        See :class:`QPBackend`.
    ipm_fallback_iter : int
        ADMM iterations at most when the stage-wise interior point ran and failed on the QP.
        It fails mostly on infeasible QPs, whose certificate ADMM needed up to 7000
        iterations for (about 0.2 s at N = 100); the SQP treats ``max_iter`` as it treats
        ``infeasible`` (the elastic step), so the budget only bounds that cost.
    **settings
        Any other OSQP setting (``rho``, ``sigma``, ``alpha``, ``scaling``, ...).
    """

    name = "osqp"

    def __init__(
        self,
        eps_abs: float = 1e-6,
        eps_rel: float = 1e-6,
        max_iter: int = 10000,
        first_chunk: int = 100,
        refine: bool = True,
        warm_polish_steps: int = 6,
        stage_path: bool = True,
        stage_polish_steps: int = 40,
        stage_ipm: bool | str = "auto",
        ipm_fallback_iter: int = 2000,
        **settings,
    ) -> None:
        super().__init__(refine, warm_polish_steps, stage_path, stage_polish_steps, stage_ipm)
        self.max_iter, self.first_chunk = max_iter, first_chunk
        self.ipm_fallback_iter = int(ipm_fallback_iter)
        self.settings = dict(
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            polishing=not refine,
            polish_refine_iter=10,
            verbose=False,
            warm_starting=True,
            check_termination=10,
            eps_prim_inf=1e-7,
            eps_dual_inf=1e-7,
        )
        self.settings.update(settings)

    def _setup_pattern(self) -> None:
        import osqp  # noqa: F401  (fail at setup, not mid-solve, if OSQP is missing)

        n = self.n
        A_ids = self.A_eq.copy()
        A_ids.data = np.arange(1, A_ids.nnz + 1, dtype=float)
        eye = sp.identity(n, format="csc")
        eye.data = np.arange(A_ids.nnz + 1, A_ids.nnz + n + 1, dtype=float)
        full = sp.vstack([A_ids, eye], format="csc")
        full.sort_indices()
        self._perm = full.data.astype(np.int64) - 1
        self._A_full = full

    def _setup(self) -> None:
        full, n = self._A_full, self.n
        self._Avals = np.concatenate([self.A_eq.data, np.ones(n)])
        full.data = self._Avals[self._perm]
        self._l = np.concatenate([self.b_eq, self.lb])
        self._u = np.concatenate([self.b_eq, self.ub])
        # the OSQP object (and its KKT factorisation) is made at the first ADMM run: solves
        # that finish on the polish alone never pay for it
        self.solver = None
        self._chunk = None
        self._dirty = (False, False, False, False)

    def _create(self) -> None:
        import osqp

        self._l[: self.m], self._u[: self.m] = self.b_eq, self.b_eq
        self._l[self.m :], self._u[self.m :] = self.lb, self.ub
        self._Avals[: self.A_eq.nnz] = self.A_eq.data
        self._A_full.data = self._Avals[self._perm]
        self.solver = osqp.OSQP()
        try:
            self.solver.setup(self.P, self.q, self._A_full, self._l, self._u, **self.settings)
        except Exception as exc:  # OSQP raises ValueError/OSQPException on bad data
            raise SolverError(f"OSQP setup failed: {exc}") from None
        self._chunk = None
        self._dirty = (False, False, False, False)

    def _update(self, Px, Ax, q, bounds) -> None:
        # values reach OSQP lazily, at the next ADMM run: a feedback that finishes on the
        # prepared factorisation never pays for OSQP's own refactorisation
        d = self._dirty  # (plain tuple arithmetic: this runs in every RTI feedback)
        self._dirty = (d[0] or Px, d[1] or Ax, d[2] or q, d[3] or bounds)

    def _push(self) -> None:
        if self.solver is None:
            self._create()
            return
        Px, Ax, q, bounds = self._dirty
        self._dirty = (False, False, False, False)
        kw = {}
        if Px:
            kw["Px"] = self.P.data
        if Ax:
            self._Avals[: self.A_eq.nnz] = self.A_eq.data
            kw["Ax"] = self._Avals[self._perm]
        if q:
            kw["q"] = self.q
        if bounds:
            self._l[: self.m], self._u[: self.m] = self.b_eq, self.b_eq
            self._l[self.m :], self._u[self.m :] = self.lb, self.ub
            kw["l"], kw["u"] = self._l, self._u
        if kw:
            self.solver.update(**kw)

    def _set_max_iter(self, k: int) -> None:
        if k != self._chunk:
            self.solver.update_settings(max_iter=k)
            self._chunk = k

    def solve(self, x0=None, y_eq0=None, y_box0=None) -> QPResult:
        t0 = time.perf_counter()
        self._begin()
        prepared = self._solve_prepared(t0)  # first: the RTI feedback's one back-substitution
        if prepared is not None:
            return prepared
        if not (
            np.all(np.isfinite(self.q))
            and np.all(np.isfinite(self.b_eq))
            and np.all(np.isfinite(self.P.data))
            and np.all(np.isfinite(self.A_eq.data))
        ):
            return QPResult(
                "failed",
                None,
                None,
                None,
                0,
                time.perf_counter() - t0,
                {"error": "non-finite QP data"},
                "non-finite QP data (NaN or inf in P, q, A or b)",
                path=self.name,
                fallback_reason="non-finite QP data",
            )
        prepared = self._warm_polish(x0, y_box0, t0) or self._interior_point(x0, t0)
        if prepared is not None:
            return prepared
        self._push()
        if x0 is not None:
            y = None if y_eq0 is None or y_box0 is None else np.concatenate([y_eq0, y_box0])
            self.solver.warm_start(x=x0, y=y)
        # ADMM in growing chunks; OSQP resumes from its own iterate when solve() is called again
        iters, polished = 0, None
        max_iter = (
            self.max_iter if self._ipm is None else min(self.max_iter, self.ipm_fallback_iter)
        )
        chunk = self.first_chunk if self.refine else max_iter
        while True:
            self._set_max_iter(max(1, min(chunk, max_iter - iters)))
            res = self.solver.solve(raise_error=False)
            iters += int(res.info.iter)
            status = _OSQP_STATUS.get(res.info.status_val, "failed")
            if status in ("infeasible", "failed") or res.x is None:
                break
            polished, how = self._polish(res.x, res.y[self.m :])
            if polished is not None or iters >= max_iter or status == "solved":
                break
            chunk *= 2
        dt = time.perf_counter() - t0
        info = {
            "osqp_status": res.info.status,
            "admm_iterations": iters,
            "refined": polished is not None,
        }
        if polished is not None:
            x, y_eq, y_box, steps = polished
            info["active_set_steps"] = steps
            return self._general(QPResult("solved", x, y_eq, y_box, iters, dt, info), how)
        if status == "inaccurate" and res.info.status_polish == 1:
            status = "solved"
        message = ""
        if status != "solved":
            message = f"OSQP: {res.info.status} after {iters} ADMM iterations"
            if self.refine:
                message += "; the active-set polish did not settle"
        if status in ("infeasible", "failed") or res.x is None:
            res_ = QPResult(status, None, None, None, iters, dt, info, message)
            return self._general(res_, "")
        return self._general(
            QPResult(
                status,
                np.array(res.x),
                np.array(res.y[: self.m]),
                np.array(res.y[self.m :]),
                iters,
                dt,
                info,
                message,
            ),
            "",
        )


class QpsolversBackend(QPBackend):
    """Any solver of ``qpsolvers`` by name; the whole problem is handed over per solve.

    Parameters
    ----------
    solver : str
        A name in ``qpsolvers.available_solvers``.
    refine : bool
        Polish the solution on its active set.
    warm_polish_steps, stage_path, stage_polish_steps
        See :class:`QPBackend`.
    **settings
        Passed to the solver (defaults: tight tolerances, see ``_QPSOLVERS_DEFAULTS``).
    """

    def __init__(
        self,
        solver: str,
        refine: bool = True,
        warm_polish_steps: int = 6,
        stage_path: bool = True,
        stage_polish_steps: int = 40,
        **settings,
    ) -> None:
        import qpsolvers

        super().__init__(refine, warm_polish_steps, stage_path, stage_polish_steps)
        if solver not in qpsolvers.available_solvers:
            raise SolverError(
                f"QP solver {solver!r} is not installed; available here: "
                f"{', '.join(available_backends())}"
            )
        self.name = solver
        self.settings = {**_QPSOLVERS_DEFAULTS.get(solver, {}), **settings}

    def _setup(self) -> None:
        pass

    def solve(self, x0=None, y_eq0=None, y_box0=None) -> QPResult:
        from qpsolvers import Problem, solve_problem

        t0 = time.perf_counter()
        self._begin()
        prepared = self._solve_prepared(t0) or self._warm_polish(x0, y_box0, t0)
        if prepared is not None:
            return prepared
        Pfull = (self.P + sp.triu(self.P, 1).T).tocsc()
        problem = Problem(P=Pfull, q=self.q, A=self.A_eq, b=self.b_eq, lb=self.lb, ub=self.ub)
        with warnings.catch_warnings(record=True) as caught:  # backends warn on failures
            warnings.simplefilter("always")
            try:
                sol = solve_problem(problem, solver=self.name, initvals=x0, **self.settings)
            except Exception as exc:  # a backend error is a failed solve, not a crash
                return self._general(
                    QPResult(
                        "failed",
                        None,
                        None,
                        None,
                        0,
                        time.perf_counter() - t0,
                        {"error": f"{type(exc).__name__}: {exc}"},
                        f"{self.name} raised {_exception_text(exc)}",
                    ),
                    "",
                )
        notes = [str(w.message) for w in caught]
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            status = "infeasible" if _says_infeasible(sol, notes) else "failed"
            return self._general(
                QPResult(
                    status,
                    None,
                    None,
                    None,
                    0,
                    time.perf_counter() - t0,
                    {"found": bool(sol.found), "warnings": notes},
                    f"{self.name} found no solution" + (f": {notes[0]}" if notes else ""),
                ),
                "",
            )
        x = np.asarray(sol.x, float)
        y_eq = np.zeros(self.m) if sol.y is None else np.asarray(sol.y, float)
        y_box = np.zeros(self.n) if sol.z_box is None else np.asarray(sol.z_box, float)
        info = {"refined": False}
        polished, how = self._polish(x, y_box)
        if polished is not None:
            x, y_eq, y_box, steps = polished
            info.update(refined=True, active_set_steps=steps)
        extras = getattr(sol, "extras", {}) or {}
        iters = next((int(extras[k]) for k in ("iter", "iterations") if k in extras), 0)
        res = QPResult("solved", x, y_eq, y_box, iters, time.perf_counter() - t0, info)
        return self._general(res, how)


def _says_infeasible(sol, notes: list[str]) -> bool:
    """Whether a qpsolvers result (status in ``extras``, or a warning) reports infeasibility."""
    extras = getattr(sol, "extras", {}) or {}
    texts = [str(extras.get("status", ""))] + notes
    info = extras.get("info")
    if info is not None:
        texts.append(str(getattr(info, "status", "")))
    return any("infeasible" in t.lower() for t in texts)


def available_backends() -> list[str]:
    """Names accepted by :func:`make_backend` on this machine."""
    import qpsolvers

    return ["osqp"] + [s for s in qpsolvers.available_solvers if s != "osqp"]


EXTRA_QP_SOLVERS = ("piqp", "proxqp", "clarabel", "daqp")
"""The backends the ``qp`` extra installs (``pip install "arm-sqp[qp]"``)."""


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
    if name in EXTRA_QP_SOLVERS:
        raise SolverError(
            f'QP solver {name!r} is not installed: pip install "arm-sqp[qp]" adds '
            f"{', '.join(EXTRA_QP_SOLVERS)}; available here: {', '.join(available_backends())}"
        )
    raise SolverError(
        f"unknown QP solver {name!r}; available here: {', '.join(available_backends())}"
    )
