"""Any solver of ``qpsolvers`` as a backend: the whole problem is handed over per solve.

These solvers (``piqp``, ``proxqp``, ``clarabel``, ``daqp``, ...) have no update interface
through qpsolvers, so each solve sets the problem up afresh, with tight default tolerances
(:data:`QPSOLVERS_DEFAULTS`), and the solution is then polished on its active set as every
backend's (:mod:`arm_sqp.qp.base`).  A backend exception is a ``failed`` result whose
``error`` names it, not a crash.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from .base import QPBackend
from .result import QPResult, exception_text
from .settings import BackendSettings, split_settings

__all__ = ["QPSOLVERS_DEFAULTS", "QpsolversBackend"]

QPSOLVERS_DEFAULTS = {
    "piqp": dict(eps_abs=1e-10, eps_rel=1e-10),
    "proxqp": dict(eps_abs=1e-7),  # tighter makes proxqp report "not found" on problem (16)
    "clarabel": dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10),
    "osqp": dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=100000, polishing=True),
}
"""Solver settings per qpsolvers name: tolerances that let interior-point backends reach the
SQP's 1e-8 feasibility (a user's settings override them)."""


class QpsolversBackend(QPBackend):
    """Any solver of ``qpsolvers`` by name; the whole problem is handed over per solve.

    Parameters
    ----------
    solver : str
        A name in ``qpsolvers.available_solvers``.
    settings : BackendSettings, optional
        The polish and stage-wise path settings (:class:`~arm_sqp.qp.settings.BackendSettings`);
        keywords naming its fields override them.
    **solver_settings
        Those keywords, and settings passed to the solver (defaults: tight tolerances, see
        :data:`QPSOLVERS_DEFAULTS`).
    """

    def __init__(
        self, solver: str, settings: BackendSettings | None = None, **solver_settings
    ) -> None:
        import qpsolvers

        config, rest = split_settings(BackendSettings, {"settings": settings, **solver_settings})
        super().__init__(config)
        if solver not in qpsolvers.available_solvers:
            raise SolverError(
                f"QP solver {solver!r} is not installed; qpsolvers has here: "
                f"{', '.join(qpsolvers.available_solvers)}"
            )
        self.name = solver
        self.settings = {**QPSOLVERS_DEFAULTS.get(solver, {}), **rest}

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
                error = exception_text(exc)
                res = QPResult.failure("failed", f"{self.name} raised {error}", t0, error=error)
                return self._general(res, "")
        notes = [str(w.message) for w in caught]
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            status = "infeasible" if _says_infeasible(sol, notes) else "failed"
            message = f"{self.name} found no solution" + (f": {notes[0]}" if notes else "")
            res = QPResult.failure(status, message, t0, warnings=notes)
            return self._general(res, "")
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
