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
  exactly (:mod:`arm_sqp.active_set`), and the solve ends as soon as that succeeds.  This is what
  makes OSQP reliable on problem (16) with ``P = 1e8``, where plain ADMM needs tens of thousands
  of iterations to reach 1e-8.
* any solver of ``qpsolvers`` by name (``piqp``, ``proxqp``, ``clarabel``, ``daqp``, ...) --
  the whole problem is handed over per solve (these solvers have no update interface through
  qpsolvers), with tight default tolerances, then polished the same way.
"""

from __future__ import annotations

import time
import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from .active_set import ActiveSetRefiner
from .errors import SolverError

QP_STATUSES = ("solved", "inaccurate", "infeasible", "max_iter", "failed")

_OSQP_STATUS = {1: "solved", 2: "inaccurate", 3: "infeasible", 4: "infeasible", 7: "max_iter"}

# tolerances that let interior-point backends reach the SQP's 1e-8 feasibility
_QPSOLVERS_DEFAULTS = {
    "piqp": dict(eps_abs=1e-10, eps_rel=1e-10),
    "proxqp": dict(eps_abs=1e-7),  # tighter makes proxqp report "not found" on problem (16)
    "clarabel": dict(tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10),
    "osqp": dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=100000, polishing=True),
}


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
        Backend iterations (ADMM or interior-point), 0 when the backend does not say.
    solve_time_s : float
        Wall time of the solve, polishing included [s].
    info : dict
        Backend details (``refined``: polished to an exact KKT point).
    message : str
        Why the solve did not end ``solved``: the backend's own error (exception type and
        text) or what stopped it; ``""`` when solved.

    Only an :attr:`ok` result may be used: ``max_iter`` and ``inaccurate`` results carry an
    ``x`` that solves the QP to no known accuracy, so the SQP stops on them and the RTI
    controller falls back (and says so) instead of applying them.
    """

    status: str
    x: np.ndarray | None
    y_eq: np.ndarray | None
    y_box: np.ndarray | None
    iterations: int = 0
    solve_time_s: float = 0.0
    info: dict = field(default_factory=dict)
    message: str = ""

    @property
    def ok(self) -> bool:
        """Solved, with a finite ``x``: the only result the SQP steps on or the RTI applies."""
        return self.status == "solved" and self.x is not None and bool(np.all(np.isfinite(self.x)))

    def describe(self) -> str:
        """``status`` and, when there is one, the reason: ``"failed (TypeError: ...)"``."""
        return f"{self.status} ({self.message})" if self.message else self.status


def _exception_text(exc: Exception, limit: int = 300) -> str:
    """``"Type: first line of the message"``, at most ``limit`` characters."""
    text = str(exc).strip().splitlines()
    line = f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _polished(out, t0: float, how: str) -> QPResult | None:
    """The result of a polish that settled without the solver (``None`` passes through)."""
    if out is None:
        return None
    x, y_eq, y_box, steps = out
    info = {how: True, "refined": True, "active_set_steps": steps}
    return QPResult("solved", x, y_eq, y_box, 0, time.perf_counter() - t0, info)


class QPBackend(ABC):
    """A QP solver kept alive across solves with a fixed sparsity pattern.

    Parameters
    ----------
    refine : bool
        Polish every solution on its active set (exact KKT solve).
    warm_polish_steps : int
        Active-set corrections tried from the warm start's active set before running the
        solver at all (0: always run the solver).
    """

    name = "abstract"

    def __init__(self, refine: bool = True, warm_polish_steps: int = 6) -> None:
        self.refine = refine
        self.warm_polish_steps = warm_polish_steps if refine else 0

    def setup(self, P: sp.csc_matrix, q, A_eq: sp.csc_matrix, b_eq, lb, ub) -> None:
        """Fix the pattern (``P`` upper triangle, ``A_eq``) and set the first values."""
        self.n, self.m = P.shape[0], A_eq.shape[0]
        self.P, self.A_eq = P.copy(), A_eq.copy()
        self.q, self.b_eq = np.array(q, float), np.array(b_eq, float)
        self.lb, self.ub = np.array(lb, float), np.array(ub, float)
        self._refiner = ActiveSetRefiner(self.P, self.A_eq) if self.refine else None
        self._setup()

    def update(self, *, Px=None, q=None, Ax=None, b_eq=None, lb=None, ub=None) -> None:
        """Refresh values; ``Px``/``Ax`` are the ``.data`` arrays in the setup pattern."""
        for new, old in (
            (Px, self.P.data),
            (Ax, self.A_eq.data),
            (q, self.q),
            (b_eq, self.b_eq),
            (lb, self.lb),
            (ub, self.ub),
        ):
            if new is not None:
                old[:] = new
        if Px is not None or Ax is not None:
            self._prepared_ok = False
        self._update(
            Px is not None,
            Ax is not None,
            q is not None,
            b_eq is not None or lb is not None or ub is not None,
        )

    def _polish(self, x, y_box, max_steps: int | None = None):
        """Exact KKT point on the active set suggested by ``(x, y_box)``, or ``None``."""
        if self._refiner is None or x is None:
            return None
        return self._refiner.refine(
            self.P.data, self.q, self.A_eq.data, self.b_eq, self.lb, self.ub, x, y_box, max_steps
        )

    def _warm_polish(self, x0, y_box0, t0: float) -> QPResult | None:
        """Try the warm start's active set first: in SQP the active set of one subproblem is
        mostly that of the last, and a successful polish is the exact QP solution."""
        if self._refiner is None or x0 is None or y_box0 is None or self.warm_polish_steps < 1:
            return None
        return _polished(self._polish(x0, y_box0, self.warm_polish_steps), t0, "warm_polish")

    def prepare_active_set(self, x, y_box) -> bool:
        """Factorise now, for the active set predicted by ``(x, y_box)``, so that the next
        :meth:`solve` (after only ``q``, ``b_eq`` or the box changed) can finish with one
        back-substitution.  Any change of P or A cancels it.  Returns whether it worked."""
        if self._refiner is None:
            return False
        ok = self._refiner.prepare(self.P.data, self.A_eq.data, x, y_box, self.lb, self.ub)
        self._prepared_ok = ok
        return ok

    def _solve_prepared(self, t0: float) -> QPResult | None:
        if not getattr(self, "_prepared_ok", False):
            return None
        self._prepared_ok = False
        out = self._refiner.solve_prepared(self.q, self.b_eq, self.lb, self.ub)
        return _polished(out, t0, "prepared")

    def polish_with(self, P_data, q, x, y_box):
        """Exact KKT point of the QP with Hessian ``P_data`` and gradient ``q`` instead of the
        loaded ones (same constraints), on the active set suggested by ``(x, y_box)``.

        The SQP uses it to take the Newton step of an indefinite Lagrangian Hessian on the
        active set that the convexified QP found.  Returns ``(x, y_eq, y_box, steps)`` or None.
        """
        if self._refiner is None:
            return None
        return self._refiner.refine(
            P_data, q, self.A_eq.data, self.b_eq, self.lb, self.ub, x, y_box
        )

    @abstractmethod
    def _setup(self) -> None: ...

    def _update(self, Px: bool, Ax: bool, q: bool, bounds: bool) -> None:  # noqa: B027
        """Push changed values to the solver (default: nothing, data is read at solve)."""

    @abstractmethod
    def solve(self, x0: np.ndarray | None = None, y_eq0=None, y_box0=None) -> QPResult:
        """Solve with the current values, warm-started from ``x0``/``y`` where supported."""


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
    warm_polish_steps : int
        See :class:`QPBackend`.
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
        **settings,
    ) -> None:
        super().__init__(refine, warm_polish_steps)
        self.max_iter, self.first_chunk = max_iter, first_chunk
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

    def _setup(self) -> None:
        import osqp  # noqa: F401  (fail at setup, not mid-solve, if OSQP is missing)

        n = self.n
        A_ids = self.A_eq.copy()
        A_ids.data = np.arange(1, A_ids.nnz + 1, dtype=float)
        eye = sp.identity(n, format="csc")
        eye.data = np.arange(A_ids.nnz + 1, A_ids.nnz + n + 1, dtype=float)
        full = sp.vstack([A_ids, eye], format="csc")
        full.sort_indices()
        self._perm = full.data.astype(np.int64) - 1
        self._Avals = np.concatenate([self.A_eq.data, np.ones(n)])
        full.data = self._Avals[self._perm]
        self._l = np.concatenate([self.b_eq, self.lb])
        self._u = np.concatenate([self.b_eq, self.ub])
        self._A_full = full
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
        self._dirty = tuple(a or b for a, b in zip(self._dirty, (Px, Ax, q, bounds), strict=True))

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
            )
        prepared = self._solve_prepared(t0) or self._warm_polish(x0, y_box0, t0)
        if prepared is not None:
            return prepared
        self._push()
        if x0 is not None:
            y = None if y_eq0 is None or y_box0 is None else np.concatenate([y_eq0, y_box0])
            self.solver.warm_start(x=x0, y=y)
        # ADMM in growing chunks; OSQP resumes from its own iterate when solve() is called again
        iters, polished = 0, None
        chunk = self.first_chunk if self.refine else self.max_iter
        while True:
            self._set_max_iter(max(1, min(chunk, self.max_iter - iters)))
            res = self.solver.solve(raise_error=False)
            iters += int(res.info.iter)
            status = _OSQP_STATUS.get(res.info.status_val, "failed")
            if status in ("infeasible", "failed") or res.x is None:
                break
            polished = self._polish(res.x, res.y[self.m :])
            if polished is not None or iters >= self.max_iter or status == "solved":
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
            return QPResult("solved", x, y_eq, y_box, iters, dt, info)
        if status == "inaccurate" and res.info.status_polish == 1:
            status = "solved"
        message = ""
        if status != "solved":
            message = f"OSQP: {res.info.status} after {iters} ADMM iterations"
            if self.refine:
                message += "; the active-set polish did not settle"
        if status in ("infeasible", "failed") or res.x is None:
            return QPResult(status, None, None, None, iters, dt, info, message)
        return QPResult(
            status,
            np.array(res.x),
            np.array(res.y[: self.m]),
            np.array(res.y[self.m :]),
            iters,
            dt,
            info,
            message,
        )


class QpsolversBackend(QPBackend):
    """Any solver of ``qpsolvers`` by name; the whole problem is handed over per solve.

    Parameters
    ----------
    solver : str
        A name in ``qpsolvers.available_solvers``.
    refine : bool
        Polish the solution on its active set.
    **settings
        Passed to the solver (defaults: tight tolerances, see ``_QPSOLVERS_DEFAULTS``).
    """

    def __init__(
        self, solver: str, refine: bool = True, warm_polish_steps: int = 6, **settings
    ) -> None:
        import qpsolvers

        super().__init__(refine, warm_polish_steps)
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
                return QPResult(
                    "failed",
                    None,
                    None,
                    None,
                    0,
                    time.perf_counter() - t0,
                    {"error": f"{type(exc).__name__}: {exc}"},
                    f"{self.name} raised {_exception_text(exc)}",
                )
        notes = [str(w.message) for w in caught]
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            status = "infeasible" if _says_infeasible(sol, notes) else "failed"
            return QPResult(
                status,
                None,
                None,
                None,
                0,
                time.perf_counter() - t0,
                {"found": bool(sol.found), "warnings": notes},
                f"{self.name} found no solution" + (f": {notes[0]}" if notes else ""),
            )
        x = np.asarray(sol.x, float)
        y_eq = np.zeros(self.m) if sol.y is None else np.asarray(sol.y, float)
        y_box = np.zeros(self.n) if sol.z_box is None else np.asarray(sol.z_box, float)
        info = {"refined": False}
        polished = self._polish(x, y_box)
        if polished is not None:
            x, y_eq, y_box, steps = polished
            info.update(refined=True, active_set_steps=steps)
        extras = getattr(sol, "extras", {}) or {}
        iters = next((int(extras[k]) for k in ("iter", "iterations") if k in extras), 0)
        return QPResult("solved", x, y_eq, y_box, iters, time.perf_counter() - t0, info)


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
