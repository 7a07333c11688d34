"""The persistent OSQP backend (the default): one ``osqp.OSQP`` object per pattern.

``setup`` once, then ``update(Px=, Ax=, q=, l=, u=)`` and a primal-dual warm start per solve.
ADMM runs in growing chunks (100, 200, 400, ... iterations); after each chunk the active set it
suggests is polished exactly (:mod:`arm_sqp.qp.base`), and the solve ends as soon as that
succeeds.  This is what makes OSQP reliable on problem (16) with ``P = 1e8``, where plain ADMM
needs tens of thousands of iterations to reach 1e-8.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from .base import QPBackend
from .result import QPResult
from .settings import OSQPSettings, split_settings

__all__ = ["OSQPBackend"]

_OSQP_STATUS = {1: "solved", 2: "inaccurate", 3: "infeasible", 4: "infeasible", 7: "max_iter"}


class OSQPBackend(QPBackend):
    """Persistent OSQP: equality rows and an identity block for the box, one pattern.

    Parameters
    ----------
    settings : OSQPSettings, optional
        The backend's settings (:class:`~arm_sqp.qp.settings.OSQPSettings`: ADMM tolerances
        and budget, polish, stage-wise path); keywords naming its fields override them.
    **osqp_settings
        Those keywords, and any other OSQP setting (``rho``, ``sigma``, ``alpha``,
        ``scaling``, ``polishing``, ...).
    """

    name = "osqp"

    def __init__(self, settings: OSQPSettings | None = None, **osqp_settings) -> None:
        config, rest = split_settings(OSQPSettings, {"settings": settings, **osqp_settings})
        super().__init__(config)
        self.max_iter, self.first_chunk = config.max_iter, config.first_chunk
        self.ipm_fallback_iter = int(config.ipm_fallback_iter)
        self.fallback_solver, self.fallback_after = config.fallback_solver, config.fallback_after
        self._fallback = None  # its backend, made when first needed
        self.settings = dict(
            eps_abs=config.eps_abs,
            eps_rel=config.eps_rel,
            max_iter=config.max_iter,
            polishing=not config.refine,
            polish_refine_iter=10,
            verbose=False,
            warm_starting=True,
            check_termination=10,
            eps_prim_inf=1e-7,
            eps_dual_inf=1e-7,
        )
        self.settings.update(rest)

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

    def update_solver_settings(self, **settings) -> None:
        """OSQP's own settings for the solves that follow (``polishing=False``, ``eps_abs``,
        ...: those OSQP's ``update_settings`` accepts), its iterate and step size kept."""
        self.settings.update(settings)
        if getattr(self, "solver", None) is not None:  # (made at the first ADMM run)
            try:
                self.solver.update_settings(**settings)
            except Exception as exc:  # OSQP refuses a setting it cannot change after setup
                raise SolverError(f"OSQP cannot change {', '.join(settings)}: {exc}") from None

    def _set_max_iter(self, k: int) -> None:
        if k != self._chunk:
            self.solver.update_settings(max_iter=k)
            self._chunk = k

    def _second_opinion(self, t0: float, after: str) -> QPResult | None:
        """``fallback_solver`` on the loaded QP, which ``after`` says did not solve it (the
        stage-wise interior point, or ``fallback_after`` ADMM iterations): its ``infeasible``
        (its message names both, in the order they ran), or its
        solution polished on the active set (unpolished where the polish fails, as the
        interior point's own), or ``None`` (then ADMM runs on, as without it)."""
        if not self.fallback_solver:
            return None
        if self._fallback is None:
            from .qpsolvers_backend import QpsolversBackend

            try:
                self._fallback = QpsolversBackend(self.fallback_solver, refine=False)
            except SolverError:  # not installed: ADMM as before
                self.fallback_solver = ""
                return None
        be, why, name = self._fallback, self._why, self.fallback_solver
        be.setup(self.P, self.q, self.A_eq, self.b_eq, self.lb, self.ub)
        res = be.solve()
        if res.status == "infeasible":  # in the order they ran: what failed, then the verdict
            out = QPResult.failure("infeasible", f"{after}, then {res.message}", t0)
            out.path, out.fallback_reason = name, why
            return out
        if res.status != "solved":
            self._why = f"{why}; {after}, then {name}: {res.describe()}"
            return None
        x, y_eq, y_box = res.x, res.y_eq, res.y_box
        polished, how = self._polish(x, y_box, self.stage_polish_steps)
        info = {"refined": polished is not None, f"{name}_iterations": res.iterations}
        if polished is not None:
            x, y_eq, y_box, info["active_set_steps"] = polished
        path = name + (f"+{how}" if how else "")
        dt = time.perf_counter() - t0
        return QPResult("solved", x, y_eq, y_box, res.iterations, dt, info, path=path,
                        fallback_reason=why)  # fmt: skip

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
            res = QPResult.failure(
                "failed",
                "non-finite QP data (NaN or inf in P, q, A or b)",
                t0,
                error="non-finite QP data",
            )
            res.path, res.fallback_reason = self.name, "non-finite QP data"
            return res
        prepared = self._warm_polish(x0, y_box0, t0) or self._interior_point(x0, t0)
        asked = prepared is None and self._ipm is not None
        if asked:
            prepared = self._second_opinion(t0, "the stage-wise interior point failed")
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
            if not asked and iters >= self.fallback_after:
                asked = True
                other = self._second_opinion(
                    t0, f"no solution after {iters} ADMM iterations of {self.name}"
                )
                if other is not None:
                    other.info["admm_iterations"] = iters
                    other.iterations += iters
                    return other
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
