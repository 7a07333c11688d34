"""QP backend base: one interface with a fixed sparsity pattern, two paths.

The form of every QP, the multiplier convention and the two paths (stage-wise Riccati and
general) are described in :mod:`arm_sqp.qp`; this module holds what every backend shares: the
pattern and values (:meth:`QPBackend.setup` / :meth:`QPBackend.update`), the active-set polish
(the compiled Riccati of :mod:`arm_sqp.qp.riccati` where the QP has a stage layout, else the band
LU of :mod:`arm_sqp.qp.active_set`), the prepared factorisation of the RTI feedback and the
labelling of every :class:`~arm_sqp.qp.result.QPResult` with the path that solved it.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod

import numpy as np
import scipy.sparse as sp

from .active_set import ActiveSetRefiner
from .result import QP_STATUSES, QPResult, polished
from .riccati import RiccatiSolver, StageLayout
from .settings import BackendSettings
from .stage_ipm import StageIPM

__all__ = ["QP_STATUSES", "QPBackend", "QPResult"]


class QPBackend(ABC):
    """A QP solver kept alive across solves with a fixed sparsity pattern.

    Parameters
    ----------
    settings : BackendSettings
        The polish and stage-wise path settings (:class:`~arm_sqp.qp.settings.BackendSettings`,
        whose fields the subclass's keyword settings also accept).
    """

    name = "abstract"

    def __init__(self, settings: BackendSettings | None = None) -> None:
        settings = settings or BackendSettings()
        self.config = settings
        self.refine = settings.refine
        self.warm_polish_steps = settings.warm_polish_steps if settings.refine else 0
        self.stage_path = bool(settings.stage_path)
        self.stage_polish_steps = int(settings.stage_polish_steps)
        self.stage_ipm = settings.stage_ipm

    def set_pattern(
        self, P: sp.csc_matrix, A_eq: sp.csc_matrix, stages: StageLayout | str | None = None
    ) -> None:
        """Build what depends only on the sparsity pattern (``P`` upper triangle, ``A_eq``) and
        on ``stages`` (see :meth:`setup`): the Riccati kernel and its index maps, the backend's
        own pattern work.  :meth:`setup` with the same pattern then only sets values, so a
        solver that builds the pattern once (at construction) pays no pattern work per solve.
        Values are ignored here."""
        self.n, self.m = P.shape[0], A_eq.shape[0]
        self.P, self.A_eq = P.copy(), A_eq.copy()
        Pp, Ap = self.P, self.A_eq
        self._pattern = (P.shape, A_eq.shape, Pp.indptr, Pp.indices, Ap.indptr, Ap.indices,
                         stages)  # fmt: skip
        self._band = None  # the band-LU polish, built when first needed (see _band_lu)
        self._stage = None
        if not self.refine:
            self.stage_reason = "no polish (refine=False)"
        elif not self.stage_path:
            self.stage_reason = "stage-wise path switched off (stage_path=False)"
        elif isinstance(stages, StageLayout):
            self._stage, self.stage_reason = RiccatiSolver.create(self.P, self.A_eq, stages)
        else:
            self.stage_reason = stages or "a general QP (no stage layout given)"
        self._ipm = None
        free_time = isinstance(stages, StageLayout) and stages.n0 < stages.nx
        ipm_ok = self._stage is not None and self._stage.has_interior_point
        if ipm_ok and (self.stage_ipm is True or (self.stage_ipm and free_time)):
            self._ipm = StageIPM(self._stage)
        self._setup_pattern()

    def _same_pattern(self, P: sp.csc_matrix, A_eq: sp.csc_matrix, stages) -> bool:
        old = getattr(self, "_pattern", None)
        if old is None or old[:2] != (P.shape, A_eq.shape) or old[6] != stages:
            return False
        new = (P.indptr, P.indices, A_eq.indptr, A_eq.indices)
        return all(a is b or np.array_equal(a, b) for a, b in zip(old[2:6], new, strict=True))

    def setup(
        self,
        P: sp.csc_matrix,
        q,
        A_eq: sp.csc_matrix,
        b_eq,
        lb,
        ub,
        stages: StageLayout | str | None = None,
    ) -> None:
        """Fix the pattern (``P`` upper triangle, ``A_eq``) and set the first values.

        ``stages`` is the block structure of a fixed-time multiple-shooting QP (enables the
        stage-wise path), or a sentence saying why the QP has none.  The pattern work is done
        only when the pattern differs from the last one (:meth:`set_pattern`); every value and
        every piece of solver state (warm starts, factorisations, the solver object of the
        backend) is set afresh, so a setup with a known pattern equals one on a new backend.
        """
        if not self._same_pattern(P, A_eq, stages):
            self.set_pattern(P, A_eq, stages)
        self.P.data[:] = P.data
        self.A_eq.data[:] = A_eq.data
        self.q, self.b_eq = np.array(q, float), np.array(b_eq, float)
        self.lb, self.ub = np.array(lb, float), np.array(ub, float)
        if self._stage is not None:
            self._stage.reset()
        if self._band is not None:
            self._band.reset()
        self._why = self.stage_reason
        self._prepared_ok = False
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

    def update_solver_settings(self, **settings) -> None:
        """Change settings of the backend's own solver (OSQP's ``polishing``, ...) for the
        solves that follow, keeping the loaded values and the solver's state (its iterate,
        step size, factorisation).  A backend whose solver has none to change refuses."""
        from ..errors import SolverError

        raise SolverError(
            f"the {self.name} backend cannot change its solver's settings "
            f"({', '.join(settings)}) after it is made; make a new one"
        )

    def update_rows(self, rows: slice, values) -> None:
        """Change a slice of ``b_eq`` only (the RTI feedback's ``x_0 = x`` rows); a prepared
        factorisation stays valid."""
        self.b_eq[rows] = values
        self._update(False, False, False, True)

    def _band_lu(self) -> ActiveSetRefiner:
        """The band-LU polish of this pattern (its band ordering costs milliseconds, so it is
        made only when a QP needs it: no stage-wise path, or a numerical failure there)."""
        if self._band is None:
            self._band = ActiveSetRefiner(self.P, self.A_eq)
        return self._band

    def _either(self, call):
        """``(call(polisher), polish)``: the Riccati first, the band LU when there is no stage
        path or the Riccati failed numerically (an active set that does not settle would not
        settle with the band LU either).  Records the Riccati's failure in ``self._why``."""
        if self._stage is not None:
            out = call(self._stage)
            if out is not None:
                return out, "riccati"
            self._why = self._stage.last_failure
            if not self._stage.numerical_failure:
                return None, ""
        out = call(self._band_lu())
        return out, ("band-lu" if out is not None else "")

    def _polish(self, x, y_box, max_steps: int | None = None, stage_steps: int | None = None):
        """``(x, y_eq, y_box, steps)`` exact on the active set suggested by ``(x, y_box)`` and
        the polish that found it, or ``(None, "")``.  ``stage_steps`` corrections (default
        ``max_steps``) on the Riccati path, ``max_steps`` on the band LU."""
        if not self.refine or x is None:
            return None, ""
        args = (self.P.data, self.q, self.A_eq.data, self.b_eq, self.lb, self.ub, x, y_box)
        stage_steps = stage_steps or max_steps
        return self._either(
            lambda r: r.refine(*args, stage_steps if r is self._stage else max_steps)
        )

    def _warm_polish(self, x0, y_box0, t0: float) -> QPResult | None:
        """Try the warm start's active set first: in SQP the active set of one subproblem is
        mostly that of the last, and a successful polish is the exact QP solution.  A Riccati
        correction costs tens of microseconds, so the stage-wise path tries up to
        ``stage_polish_steps`` of them (a band-LU one costs about as much as 20 ADMM
        iterations, hence only ``warm_polish_steps``), or ``warm_polish_steps`` and no band
        LU when the interior point of ``stage_ipm`` comes next (a failed long polish costs
        more than it; where the Riccati fails numerically, on a degenerate active set, the
        band LU mostly fails too)."""
        if not self.refine or self.warm_polish_steps < 1:
            return None
        if x0 is None or y_box0 is None:
            self._why = self._why or "no warm start to take an active set from"
            return None
        steps = self.warm_polish_steps
        if self._ipm is not None:
            # with the interior point behind it, a long failing warm polish costs more than
            # the interior point and its polish: the Riccati alone, with the band LU's budget
            args = (self.P.data, self.q, self.A_eq.data, self.b_eq, self.lb, self.ub)
            out = self._stage.refine(*args, x0, y_box0, steps)
            if out is None:
                self._why = self._stage.last_failure
            return polished(out, t0, "warm_polish", "riccati", "")
        out, how = self._polish(x0, y_box0, steps, max(steps, self.stage_polish_steps))
        return polished(out, t0, "warm_polish", how, self._reason(how))

    def _interior_point(self, x0, t0: float) -> QPResult | None:
        """The QP solved by the stage-wise interior-point method (:mod:`arm_sqp.qp.stage_ipm`)
        and the polish of its active set, or ``None`` (then the backend's solver runs; the
        reason is kept for its result)."""
        if self._ipm is None:
            return None
        data = (self.P.data, self.q, self.A_eq.data, self.b_eq, self.lb, self.ub)
        out = self._ipm.solve(*data, x0)
        if out is None:
            self._why = self._ipm.last_failure
            return None
        x, y_eq, y_box, iters, converged = out
        why = self._why
        # the Riccati alone: where it fails numerically (a degenerate active set: dependent
        # active bounds make its Schur complement singular) the band LU fails too
        args = (self.P.data, self.q, self.A_eq.data, self.b_eq, self.lb, self.ub, x, y_box)
        polished = self._stage.refine(*args, self.stage_polish_steps)
        if polished is None:
            self._why = self._stage.last_failure
        info = {"ipm_iterations": iters, "refined": polished is not None}
        if polished is None and not converged:
            self._why = f"{self._ipm.last_failure}; {self._why}"
            return None
        if polished is None:
            # a degenerate active set (dependent active bounds: the polish's system is
            # singular): the interior point itself, converged to ``StageIPM.tol``, is the
            # solution (as an ADMM solution that the polish could not finish is)
            path, why = "ipm", f"{why}; the polish of the interior point failed: {self._why}"
        else:
            x, y_eq, y_box, info["active_set_steps"] = polished
            path = "ipm+riccati"
        dt = time.perf_counter() - t0
        return QPResult("solved", x, y_eq, y_box, iters, dt, info, path=path, fallback_reason=why)

    def _reason(self, how: str) -> str:
        return "" if how == "riccati" else self._why

    def prepare_active_set(self, x, y_box) -> bool:
        """Factorise now, for the active set predicted by ``(x, y_box)``, so that the next
        :meth:`solve` (after only ``q``, ``b_eq`` or the box changed) can finish with one
        back-substitution.  Any change of P or A cancels it.  Returns whether it worked."""
        if not self.refine:
            return False
        args = (self.P.data, self.A_eq.data, x, y_box, self.lb, self.ub)
        ok, how = self._either(lambda r: r.prepare(*args) or None)
        self._prepared_ok, self._prepared_by = bool(ok), how
        return self._prepared_ok

    @property
    def has_stage_path(self) -> bool:
        """Whether the compiled stage-wise path is set up for the loaded pattern."""
        return self._stage is not None

    def prepare_dynamics(self, z, F, Fx, Fu, D, y_box) -> bool:
        """RTI preparation on the stage-wise path in one compiled call: the dynamics values
        (``A``, continuity rows of ``b_eq``) from the sensitivities at the unscaled iterate
        ``z``, written into this backend's arrays, then the factorisation for the active set
        predicted by ``(z / D, y_box * D)``.  ``P`` and ``q`` stay as loaded (see
        :meth:`arm_sqp.sqp.subproblem.Subproblem.prepare_gauss_newton`).  Needs
        :attr:`has_stage_path`; returns whether the factorisation succeeded (if not, the next
        :meth:`solve` takes the general path on the same, updated, data)."""
        st = self._stage
        ok = st.prepare_dynamics(
            self.P.data, self.q, self.A_eq.data, self.b_eq, self.lb, self.ub,
            z, F, Fx, Fu, D, y_box,
        )  # fmt: skip
        if not ok:
            self._why = st.last_failure
        self._update(False, True, False, True)
        self._prepared_ok, self._prepared_by = ok, "riccati"
        return ok

    def solve_prepared(self) -> QPResult | None:
        """Solve with the factorisation of :meth:`prepare_active_set` (after only ``q``,
        ``b_eq`` or the box changed), or ``None`` when there is none or its active set was
        wrong beyond repair; then :meth:`solve` runs the general path."""
        t0 = time.perf_counter()
        self._begin()
        return self._solve_prepared(t0)

    def _solve_prepared(self, t0: float) -> QPResult | None:
        if not self._prepared_ok:
            return None
        self._prepared_ok = False
        args = (self.q, self.b_eq, self.lb, self.ub)
        if self._prepared_by == "riccati":
            out = self._stage.solve_prepared(*args)
            if out is None:
                self._why = self._stage.last_failure
            return polished(out, t0, "prepared", "riccati", "")
        out = self._band_lu().solve_prepared(*args)
        return polished(out, t0, "prepared", "band-lu", self._why)

    def polish_with(self, P_data, q, x, y_box, max_steps: int | None = None):
        """Exact KKT point of the QP with Hessian ``P_data`` and gradient ``q`` instead of the
        loaded ones (same constraints), on the active set suggested by ``(x, y_box)``;
        ``max_steps`` active-set corrections on the Riccati path (default: its own budget).

        The SQP uses it to take the Newton step of an indefinite Lagrangian Hessian on the
        active set that the convexified QP found.  Returns ``(x, y_eq, y_box, steps)`` or None.
        Its guess fixes every copy ``T_k`` at a bound, as the band LU's does (so, as on the
        general path, there is no Newton step while ``t_f`` sits at a bound: fixing one copy
        gave Newton steps that jumped to ``tf_min`` in the first iteration of (20) and then
        needed the elastic mode).
        """
        if not self.refine:
            return None
        self._prepared_ok = False
        args = (P_data, q, self.A_eq.data, self.b_eq, self.lb, self.ub, x, y_box)
        return self._either(
            lambda r: (
                r.refine(*args, max_steps, indefinite=True, tie_copies=False)
                if r is self._stage
                else r.refine(*args)
            )
        )[0]

    def _general(self, res: QPResult, polish: str) -> QPResult:
        """Label a result the general solver produced."""
        res.path = self.name + (f"+{polish}" if polish else "")
        res.fallback_reason = self._why or "the stage-wise path did not solve this QP"
        return res

    def _begin(self) -> None:
        self._why = self.stage_reason

    def _setup_pattern(self) -> None:  # noqa: B027
        """The backend's own pattern-only work (default: none), before :meth:`_setup`."""

    @abstractmethod
    def _setup(self) -> None:
        """Set the backend up for the values of :meth:`setup` (its pattern work is done)."""

    def _update(self, Px: bool, Ax: bool, q: bool, bounds: bool) -> None:  # noqa: B027
        """Push changed values to the solver (default: nothing, data is read at solve)."""

    @abstractmethod
    def solve(self, x0: np.ndarray | None = None, y_eq0=None, y_box0=None) -> QPResult:
        """Solve with the current values, warm-started from ``x0``/``y`` where supported."""
