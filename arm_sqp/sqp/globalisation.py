"""Globalisation of the SQP: the l1-merit line search and the elastic steps of infeasible QPs.

A mixin of :class:`arm_sqp.sqp.SQPSolver` (it uses the solver's transcription ``ms``, scaling
``D``, backend and per-solve penalty ``_nu``); see the module docstrings of :mod:`arm_sqp.sqp`
and :mod:`arm_sqp.sqp.elastic` for the mathematics.
"""

from __future__ import annotations

import time

import numpy as np

from ..ocp.transcription import Linearization
from .elastic import ElasticStep, ElasticSubproblem, elastic_backend

WATCHDOG_STALL = 5
WATCHDOG_TRIAL = 5


class Globalisation:
    """Line search and elastic steps (mixed into :class:`~arm_sqp.sqp.SQPSolver`)."""

    # -- infeasible subproblems ------------------------------------------------------------
    def _elastic_step(self, z, lin: Linearization, Px, q, Ax, b_eq, y_eq) -> ElasticStep | None:
        """The step of the elastic QP of this iteration (see :mod:`arm_sqp.sqp.elastic`)."""
        if self._elastic is None:
            rows = np.arange(self.ms.nx, self.ms.neq)  # x_0 = x0 can always be met
            backend = elastic_backend(self.options.qp_solver, self.options.qp_settings)
            self._elastic = ElasticSubproblem(self.ms.P, self.ms.A, rows, backend)
        nu0 = max(
            self._nu,
            1.1 * float(np.max(np.abs(y_eq), initial=0.0)),
            float(np.max(np.abs(lin.gradient * self.D), initial=0.0)),
            1.0,
        )
        return self._elastic.step(Px, q, Ax, b_eq, self._lb_s, self._ub_s, z / self.D, nu0)

    def _elastic_or_stop(self, it, z, lin: Linearization, qp_data, y_eq, entry):
        """The elastic step of iteration ``it``, or ``(status, message, extra)`` to stop with
        (``{why}`` in the message stands for what happened to the QP itself)."""
        Px, q, Ax, b_eq = qp_data
        t0 = time.perf_counter()
        elastic = self._elastic_step(z, lin, Px, q, Ax, b_eq, y_eq)
        self._elastic_time += time.perf_counter() - t0
        if elastic is None:
            return "qp_failed", "{why}, and the backend failed on its elastic version too", {}
        entry.elastic_penalty = elastic.penalty
        entry.elastic_violation = elastic.violation
        self._elastic_iters += elastic.qp.iterations
        c_l1 = float(np.sum(np.abs(lin.constraints)))
        stuck = c_l1 - elastic.best_violation <= self.options.infeasibility_tol * c_l1
        primal = float(np.max(np.abs(lin.constraints), initial=0.0))
        if elastic.best_solved and stuck and primal <= self.options.tol_primal:
            # a feasible iterate (||c||_1 at rounding level) whose QP the backend could not
            # solve: that says nothing about the problem's feasibility
            return "qp_failed", "{why}; the iterate is feasible, and the elastic step is null", {}
        if elastic.best_solved and stuck and c_l1 > 0:
            message = (
                f"{{why}}, and no step within the bounds reduces the linearised "
                f"constraint violation (||c||_1 = {c_l1:.3e}, max |c| = {primal:.3e}): the "
                "iterate is stationary for the violation"
            )
            return "infeasible", message, dict(violation_l1=c_l1)
        return elastic

    def _elastic_point(self, elastic: ElasticStep, y_eq, y_box):
        """``(x, y_eq, y_box)`` of an elastic step (a restoration step keeps the multipliers)."""
        if elastic.y_eq is None:
            return elastic.x, y_eq, y_box
        return elastic.x, elastic.y_eq, elastic.y_box / self.D

    def _elastic_penalty(self, elastic: ElasticStep, lin: Linearization, d) -> float:
        """Merit penalty for an elastic step: its own, or enough to make ``d`` a descent
        direction, ``nu > 2 g'd / (||c||_1 - ||c + J d||_1)``."""
        A = self.ms.A
        A.data = lin.jac_values
        pred = float(np.sum(np.abs(lin.constraints)) - np.sum(np.abs(lin.constraints + A @ d)))
        need = 2.0 * float(lin.gradient @ d) / pred if pred > 0 else 0.0
        return max(elastic.penalty, need)

    def _line_search(
        self,
        z,
        d,
        lin: Linearization,
        y_eq_qp,
        b_eq,
        nu_min: float = 0.0,
        y_box_qp=None,
        newton: bool = False,
        full_only: bool = False,
    ) -> tuple[float, np.ndarray]:
        """Step length along ``d`` (and possibly a corrected ``d``) by l1-merit backtracking.

        The predicted decrease is that of the merit function's model,
        ``g' d - nu (||c||_1 - ||c + J d||_1)``: ``c + J d = 0`` for a solved QP, and the
        linearised violation an elastic step leaves (``nu_min > 0``: its penalty) counts.
        ``newton=True`` marks the Newton step of an indefinite Hessian: an ascent direction
        of the merit function is then rejected (``alpha = 0``, the caller takes the convexified
        QP step).  The convexified QP's own step is a descent direction up to the accuracy of
        the QP solution; one without predicted decrease (in the last iterations of (22) tasks
        its slope was positive by the QP's inaccuracy, ``|c + J d|`` ~ 1e-6) is taken whole,
        because it only refines the KKT point (rejecting it stopped such a task
        ``line_search_failed`` at 6e-8 from IPOPT's objective).
        When the full step is rejected, one second-order correction is tried first (not for an
        elastic step, whose QP is infeasible): the same QP re-solved with its constraint
        right-hand side moved by the constraint curvature seen at ``z + d``
        (``b_eq = J (z + d) - c(z + d)``), which avoids the Maratos effect that otherwise
        stalls the last iterations at tiny step lengths.  It is warm-started from the step's
        multipliers ``(y_eq_qp, y_box_qp)``: only ``b_eq`` changed, so the active set of the
        step mostly solves it, and the backend's active-set polish finishes it without its
        solver (ADMM) running at all.  A Newton step (``newton=True``) is corrected with its
        own system, the exact-Hessian QP on the active set of the step
        (:meth:`_newton_correction`), not with the convexified QP: the convexified QP's
        correction is its own (short, linearly converging) step with the right-hand side
        moved, which discards the Newton step.  Measured on 40 energy-time (22) tasks of
        ``bench_random_tasks.py --seed 1``: median 41.5 SQP iterations before, 12.5 after
        (the full Newton step of those solves is rejected by its second-order constraint
        violation times a penalty ``nu ~ 1e7``, the Maratos effect); the same objectives on
        all 40 and the same tasks worse than IPOPT; (20) unchanged.

        Penalty: ``nu >= 1.1 ||y_qp||_inf`` (and an elastic step's own).  For fixed time it
        never decreases during a solve.  For free time it follows Powell's rule,
        ``nu_k = max(need_k, (nu_{k-1} + need_k) / 2)``: the excess over what this iteration
        needs halves per iteration.  A monotone penalty stayed at what one degenerate QP's
        multipliers had asked for: three energy-time (22) tasks of ``bench_random_tasks.py
        --seed 1`` (130, 165, 197) ended ``max_iter`` or ``line_search_failed`` with ``nu``
        at 70x, 2e13x and 4x the need (6.8e20 on task 165), where every step with some
        constraint curvature is cut to ``alpha ~ 1e-5``; with Powell's rule all three converge
        to IPOPT's objective, and the first 40 tasks of (20) and (22) end at the same
        objectives as before in fewer iterations ((22): 1700 in all instead of 1962).

        ``full_only=True`` tries the full step and its correction only, and keeps what the
        backtracking needs (``phi0``, slope, ``nu``) for :meth:`_backtrack_newton`: a Newton
        step cut short wins only when it is longer than the convexified QP's accepted step,
        so its backtracking runs after that step's search and only down to its length (the
        same decisions as backtracking it in full first, fewer merit evaluations).
        """
        opts, ms = self.options, self.ms
        if not opts.line_search:
            return 1.0, d
        need = max(nu_min, 1.1 * float(np.max(np.abs(y_eq_qp), initial=0.0)))
        self._nu = max(self._nu, need, 0.5 * (self._nu_prev + need))
        nu = self._nu
        c_norm = float(np.sum(np.abs(lin.constraints)))
        phi0 = lin.objective + nu * c_norm
        if nu_min > 0:
            A = ms.A
            A.data = lin.jac_values
            c_norm -= float(np.sum(np.abs(lin.constraints + A @ d)))
        slope = float(lin.gradient @ d) - nu * c_norm
        rounding = 64 * np.finfo(float).eps * max(1.0, abs(phi0))
        if newton and slope > rounding:
            # an ascent direction of the merit function (the Newton step of an indefinite
            # Hessian can be one): no step length helps
            return 0.0, d
        if slope >= -rounding:
            # the predicted decrease is below rounding of phi: the iterate is as good as the
            # merit function can tell; take the full step, which only refines the KKT point
            return 1.0, d

        def merit(step):
            return self._merit(z, step, nu)

        phi, c_full = merit(d)
        if np.isfinite(phi) and phi <= phi0 + opts.armijo * slope:
            return 1.0, d
        c_scale = max(1.0, float(np.max(np.abs(lin.constraints), initial=0.0)))
        if (
            opts.second_order_correction
            and nu_min == 0
            and np.all(np.isfinite(c_full))
            and float(np.max(np.abs(c_full), initial=0.0)) < 1e6 * c_scale
        ):
            # (a trial point that blew up is no basis for a correction)
            A = ms.A
            A.data = lin.jac_values
            self.backend.update(b_eq=A @ (z + d) - c_full)
            if newton:  # the Newton step's own system (exact Hessian, same active-set polish)
                x_soc = self._newton_correction(z + d, y_box_qp)
            else:
                y_box = None if y_box_qp is None else y_box_qp * self.D
                qp = self.backend.solve(z / self.D + d / self.D, y_eq_qp, y_box)
                x_soc = qp.x * self.D if qp.ok else None
            self.backend.update(b_eq=b_eq)
            if x_soc is not None:
                d_soc = x_soc - z
                phi_soc, _ = merit(d_soc)
                if np.isfinite(phi_soc) and phi_soc <= phi0 + opts.armijo * slope:
                    return 1.0, d_soc
        if full_only:
            self._pending = (z, d, phi0, slope, nu)
            return 0.0, d
        return self._backtrack(z, d, phi0, slope, nu, 0.0), d

    def _watchdog(self, it, point, alpha: float, d, y_qp):
        """The watchdog of a stalled line search (Chamberlain et al.): the step to take now,
        ``(point, alpha, d, y_qp)``, possibly not the line search's, or ``None`` to take that.

        ``point`` is ``(z, y_eq, y_box, lin)``, ``y_qp`` the QP's multipliers
        ``(y_eq_qp, y_box_qp)``.  After ``WATCHDOG_STALL`` iterations in a row whose step was
        cut to ``alpha <= 1/16``, the full step is taken instead, whatever the merit function
        says, and the point kept; if none of the next ``WATCHDOG_TRIAL`` iterates is below
        the merit the cut step would have reached (at the kept penalty), the solve goes back
        to the kept point and takes the cut step.

        Why: energy-time (22) task 9 of ``bench_random_tasks.py --seed 2`` (from the folded
        swing its screening picks) cut every step to 1/16 - 1/64 for about 350 iterations
        (Newton steps rejected, penalty about 1.4e7) and ended ``max_iter`` 60 % below
        IPOPT's objective; without any line search its full steps converged in 68.  With
        the watchdog: converged in 54 iterations.  On the 200 tasks of seeds 1 and 2:
        (20) 195 -> 196 and 194 -> 195 at IPOPT's ``t_f`` or lower, (22) the same 194 and
        190 -> 191 with every task converged, no task lost.
        """
        z, y_eq, y_box, lin = point
        watch = self._watch
        if watch is not None:
            nu, phi_cut, it0, kept = watch
            if lin.objective + nu * float(np.sum(np.abs(lin.constraints))) <= phi_cut:
                self._watch, self._short = None, 0  # the full steps paid: go on from here
                return None
            if it - it0 < WATCHDOG_TRIAL:
                return None
            self._watch, self._short = None, 0  # they did not: back, and the cut step
            return kept
        self._short = self._short + 1 if alpha <= 1 / 16 else 0
        if self._short < WATCHDOG_STALL:
            return None
        nu = self._nu
        phi_cut, _ = self._merit(z, alpha * d, nu)
        self._watch = (nu, phi_cut, it, (point, alpha, d, y_qp))
        return point, 1.0, d, y_qp

    def _merit(self, z, step, nu: float):
        """``(phi, c)`` at ``z + step`` (clipped into the bounds), penalty ``nu``."""
        ms = self.ms
        f, c = ms.merit_terms(np.clip(z + step, ms.lb, ms.ub))
        return f + nu * float(np.sum(np.abs(c))), c

    def _backtrack(self, z, d, phi0: float, slope: float, nu: float, floor: float) -> float:
        """The first ``alpha = backtrack^i`` (i >= 1) above ``floor`` with Armijo decrease of
        the merit function along ``d``, or 0."""
        opts = self.options
        alpha = opts.backtrack
        while alpha >= opts.min_step and alpha > floor:
            phi, _ = self._merit(z, alpha * d, nu)
            if np.isfinite(phi) and phi <= phi0 + opts.armijo * alpha * slope:
                return alpha
            alpha *= opts.backtrack
        return 0.0

    def _backtrack_newton(self, floor: float) -> float:
        """Backtracking of the Newton step whose full step :meth:`_line_search` rejected
        (``full_only=True``), with that search's merit function, down to ``floor``
        (exclusive); 0 when none, or when there is no such step."""
        pending, self._pending = getattr(self, "_pending", None), None
        if pending is None:
            return 0.0
        return self._backtrack(*pending, floor)
