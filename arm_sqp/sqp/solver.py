"""A sequential-QP solver for the multiple-shooting transcription of an OCP.

Mathematical choices (the report leaves them open):

* **Hessian.**  ``gauss-newton`` uses the Gauss-Newton Hessian of the cost terms,
  ``2 J' W J`` per stage (:mod:`arm_sqp.ocp.evaluation`): for (12) and (16) the objective's
  own ``2Q``, ``2R``, ``2P``, PSD and constant, so the QP's ``P`` never changes; with a
  nonlinear residual (a frame target) it is recomputed at every iterate.  ``exact`` adds the
  dynamics' curvature ``sum_k y_k' d^2 c_k`` (generated C where small, else differences of
  the exact sensitivities: :mod:`arm_sqp.ocp.curvature`), which the free-time problems need
  (no curvature in ``t_f`` or the states from the objective).  Omitted in both modes: the
  cost residuals' own curvature (it vanishes as a target is reached and keeps every cost
  block PSD) and the path constraints' ``y' d^2 g`` (rows entered by their linearisation, as
  in a Gauss-Newton SQP); the convex terminal region's is added.  The QP's Hessian clips
  each stage block's eigenvalues at ``regularization``, and drops the dynamics' curvature in
  the inputs where the costs give them none (minimum time: see
  :meth:`~arm_sqp.sqp.steps.SQPSteps._hessian`); the Newton step of the unconvexified
  Hessian is then taken on the active set the convex QP found, when the l1 merit function
  accepts it whole (next item).  Blocks stay small (``nx + 1 + nu``) because every node
  carries its own copy of ``t_f``.  ``auto``: Gauss-Newton for fixed time, switched to the
  Lagrangian Hessian after ``auto_switch`` iterations without convergence (large terminal
  multipliers, e.g. long moves with P = 1e8), the Lagrangian Hessian for free time.
* **Globalisation.**  Backtracking line search on the l1 merit function
  ``phi = f + nu ||c||_1`` with the Armijo condition; ``nu`` stays above
  ``1.1 ||y||_inf`` so the QP step is a descent direction (for free time it may come down
  again by Powell's rule, see :meth:`Globalisation._line_search`).  This keeps the default
  straight-line guess from being thrown to a poor local minimum by a full first step.  The
  Newton step of the unconvexified Hessian is kept only when the line search accepts it with
  the full step (``alpha = 1``, possibly after its second-order correction, solved with the
  Newton step's own exact-Hessian system) and only when it is a descent direction of the
  merit function; otherwise the convexified QP's own step is line-searched.  Far from a
  solution the indefinite Newton step is a poor direction that the line search cuts to
  ``alpha ~ 1e-3`` iteration after iteration (energy-time tasks crawled to ``max_iter``), and
  an ascent direction taken whole cycled.  On 30 random (22) tasks (``bench_random_tasks.py
  --seed 1``, 200 iterations at most) tasks at IPOPT's objective or lower went from 21 to 25,
  those not converged from 6 to 3; (20) stayed at 29 of 30.  A Newton step that the line
  search cuts short competes with the convexified step: the longer accepted step wins.  Both
  rules are for free time only: on fixed-time solves that switched to the exact Hessian, 21
  of 200 (12) tasks then ended ``line_search_failed`` at IPOPT's objective, none with the
  earlier rule.  A line search that stalls (five steps in a row cut to ``alpha <= 1/16``)
  gets a watchdog: full steps, undone unless the merit function falls within five
  iterations (:meth:`Globalisation._watchdog`).
  An iteration whose QP is infeasible (or failed, or whose unconverged step gives no
  descent) takes the step of the elastic QP instead (:mod:`arm_sqp.sqp.elastic`); the solve ends
  ``infeasible`` only where no step reduces the linearised constraint violation.
* **First QP's active set.**  The QP polish guesses its active set from the warm start: the
  bounds the primal point sits on, or whose multipliers push on them.  At iteration 0 without
  given multipliers (``y_box0``) that would be the bounds the guess touches (the rollout's
  clipped inputs), which say nothing about the QP solution: on (16) the Riccati polish then
  needs 18 one-bound corrections, from the empty set 4.  So the first QP's warm start is
  moved ``1e-6`` of the box width off every bound it touches, its active set guessed empty.
* **Per-solve state.**  Penalty, Hessian choice and the QP backend's setup are made afresh by
  every :meth:`SQPSolver.solve`, so repeated solves equal a fresh solver's.
* **Termination** on the KKT residuals at the iterate, with the QP multipliers: primal
  ``max |c|``; stationarity ``||grad f + J' y + y_box||_inf / max(1, ||grad f||_inf)``;
  complementarity ``max_j |y_box_j| * (distance of z_j to the bound y_box_j pushes on)``.
  A bound multiplier whose bound is farther than ``active_tol`` (scaled) is dropped first:
  stray duals and wrong signs show up as stationarity error, not in a complementarity product.
* **Scaling.**  QP variables are ``z / D``, ``D`` half the input range for inputs (torques
  O(1)) and 1 otherwise; this is what lets OSQP converge on problem (16).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import scipy.sparse as sp

from ..errors import InputError
from ..ocp.guess import guess_kind, initial_guesses
from ..ocp.problem import OCP
from ..ocp.transcription import MultipleShooting
from ..qp.backends import QPBackend, make_backend
from .elastic import ElasticStep
from .globalisation import Globalisation
from .min_time import is_min_time, solve_min_time
from .multistart import solve_starts
from .options import SQPOptions
from .result import SQP_STATUSES, IterationLog, SQPResult
from .steps import SQPSteps
from .subproblem import Subproblem

__all__ = ["SQP_STATUSES", "IterationLog", "SQPOptions", "SQPResult", "SQPSolver", "solve_ocp"]


def dynamics_label(kernel) -> str:
    """``kernel.path``, followed by the reason of a fallback when there was one."""
    return f"{kernel.path} ({kernel.note})" if kernel.note else kernel.path


class SQPSolver(SQPSteps, Globalisation):
    """Solve an :class:`~arm_sqp.ocp.OCP` by SQP; owns the transcription and the QP backend.

    Parameters
    ----------
    ocp : OCP
    options : SQPOptions, optional
    backend : QPBackend, optional
        An existing backend to use instead of ``options.qp_solver``.
    """

    def __init__(
        self, ocp: OCP, options: SQPOptions | None = None, backend: QPBackend | None = None
    ) -> None:
        if not isinstance(ocp, OCP):
            raise InputError(
                f"SQPSolver needs an OCP (arm_sqp.ocp.make_ocp or OCP(...)), got {ocp!r:.80}"
            )
        if options is not None and not isinstance(options, SQPOptions):
            raise InputError(f"options must be SQPOptions or None, got {options!r:.80}")
        self.ocp = ocp
        self.options = options or SQPOptions()
        self.ms = MultipleShooting(ocp)
        # A' as CSR on A's own index arrays (CSC of A = CSR of A'): A' y for the residuals
        # with A's values swapped in, no transpose per call
        A = self.ms.A
        self._At = sp.csr_matrix((A.data.copy(), A.indices, A.indptr), shape=A.shape[::-1])
        opts = self.options
        ms = self.ms
        self._exact0 = opts.hessian == "exact" or (opts.hessian == "auto" and ocp.free_time)
        self.exact = self._exact0
        self.backend = backend or make_backend(opts.qp_solver, **opts.qp_settings)
        self.subproblem = Subproblem(ms, self.backend, opts.scale_inputs)
        self.D = self.subproblem.D
        self._lb_s, self._ub_s = self.subproblem.lb, self.subproblem.ub
        self._reset()

    def _reset(self) -> None:
        """Per-solve state: nothing of a previous solve may change this one's path."""
        self.exact = self._exact0 or self.options.hessian == "exact"
        self._nu = 0.0
        self._nu_prev = 0.0  # last iteration's penalty (free time: it may decrease)
        self._pending = None  # a Newton step's rejected full step, to backtrack (_line_search)
        self._short, self._watch = 0, None  # the watchdog's count and kept point
        self.subproblem.restart()  # the backend set up afresh: no stale P, no ADMM state
        self._elastic = None
        self._elastic_time = 0.0  # [s] in elastic and restoration QPs
        self._elastic_iters = 0

    def solve(
        self,
        z0: np.ndarray | None = None,
        y_eq0=None,
        y_box0=None,
        *,
        callback: Callable[[IterationLog, float], None] | None = None,
    ) -> SQPResult:
        """Run SQP from ``z0`` (default: the guess ``options.initial_guess``, see
        :mod:`arm_sqp.ocp.guess`).

        ``callback(entry, elapsed_s)`` is called once per iteration with its log entry and
        the seconds since the solve started (progress displays use it).

        From the default guess, a problem whose terminal weight exceeds
        ``options.terminal_continuation`` is first solved (at most ``continuation_iterations``
        iterations, exact Hessian) with the terminal weight scaled down to that value; the full
        problem then starts from there.  Iterations and timings include both stages.  A
        minimum-time problem is polished and, for a long move, solved from the swings too
        (:func:`arm_sqp.sqp.min_time.solve_min_time`).

        Every solve starts from the same state (penalty, Hessian choice, QP backend set up
        afresh), so repeated calls with the same arguments return the same result.
        """
        t_start = time.perf_counter()
        if z0 is None:
            kind = guess_kind(self.ocp, self.options.initial_guess)
            if kind in ("swing", "multistart"):
                starts = initial_guesses(self.ms, self.options.initial_guess)
                if len(starts) > 1:
                    return solve_starts(self, starts, y_eq0, y_box0, callback, t_start)
                z0 = starts[0][1]  # (one start: solved as if given, like every start)
            elif is_min_time(self.ocp) and y_eq0 is None and y_box0 is None:
                return solve_min_time(self, callback, t_start)
        return self._solve(z0, y_eq0, y_box0, callback, t_start)

    def _solve(self, z0, y_eq0, y_box0, callback, t_start: float) -> SQPResult:
        """One SQP run from ``z0`` (``None``: the default guess; see :meth:`solve`)."""
        opts, ms = self.options, self.ms
        timings = dict(linearize=0.0, hessian=0.0, qp_update=0.0, qp_solve=0.0, line_search=0.0)
        self._reset()
        pre = None
        p_max = float(np.max(np.abs(self.ocp.P)))
        if z0 is None and opts.terminal_continuation and p_max > opts.terminal_continuation:
            pre = self._continuation_stage(p_max)
            z0, y_box0 = pre.z, pre.y_box
            for key in timings:
                timings[key] += pre.timings[key]
        z = initial_guesses(ms, opts.initial_guess)[0][1] if z0 is None else np.array(z0, float)
        if z.shape != (ms.nz,) or not np.all(np.isfinite(z)):
            raise InputError(f"initial guess must be a finite vector of length {ms.nz}")
        z = np.clip(z, ms.lb, ms.ub)
        y_eq = np.zeros(ms.neq) if y_eq0 is None else np.array(y_eq0, float)
        y_box = np.zeros(ms.nz) if y_box0 is None else np.array(y_box0, float)
        log: list[IterationLog] = []
        status, message, qp_iters = "max_iter", "", 0
        extra: dict = {}
        t0 = time.perf_counter()
        lin = ms.linearize(z)
        timings["linearize"] += time.perf_counter() - t0
        it = 0
        settled = False  # whether the last QP's warm-start active set was its solution's
        for it in range(opts.max_iter + 1):
            primal, stat, comp = self._residuals(z, lin, y_eq, y_box)
            entry = IterationLog(it, lin.objective, primal, stat, comp)
            log.append(entry)
            elapsed = time.perf_counter() - t_start
            if callback is not None:
                callback(entry, elapsed)
            if (
                primal <= opts.tol_primal
                and stat <= opts.tol_stationarity
                and comp <= opts.tol_complementarity
            ):
                status = "converged"
                break
            if opts.time_limit is not None and elapsed > opts.time_limit:
                status = "time_limit"
                message = (
                    f"stopped at iteration {it} after {elapsed:.1f} s (time limit "
                    f"{opts.time_limit:g} s), not converged"
                )
                break
            if it == opts.max_iter:
                message = f"no convergence in {opts.max_iter} iterations"
                if pre is not None:
                    message += f" (after {pre.iterations} of the softened first stage)"
                break
            if opts.hessian == "auto" and not self.exact and it == opts.auto_switch:
                # Gauss-Newton has not converged in auto_switch iterations: its neglected
                # constraint curvature matters here (large multipliers), so go exact
                self.exact = True
            t0 = time.perf_counter()
            (Hs, Hf), H_exact = self._hessian(z, lin, y_eq)
            timings["hessian"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            if settled and not self.exact and self.subproblem.gauss_newton_hot_path:
                # the fixed-time Gauss-Newton subproblem on the stage-wise path: only its
                # dynamics rows change (P and q are constant, see
                # Subproblem.prepare_gauss_newton); one compiled call writes them from this
                # linearisation's sensitivities and factorises for the warm start's active
                # set.  Only once the active set has settled (the last QP's warm start was
                # right): the prepared solve has a short correction budget, and a failed one
                # is paid again by the general path
                self.subproblem.prepare_gauss_newton(z, y_box, lin)
                Px = q = Ax = None
                b_eq = self.backend.b_eq.copy()
            else:
                # (the constant Gauss-Newton Hessian, once loaded, is not assembled again)
                hessian = self.exact or not self.subproblem.gauss_newton_loaded
                Px, q, Ax, b_eq = self.subproblem.values(z, lin, (Hs, Hf), hessian=hessian)
                self._load_qp(Px, q, Ax, b_eq)
            timings["qp_update"] += time.perf_counter() - t0
            x_warm = z / self.D
            if it == 0 and y_box0 is None:
                x_warm = self._off_the_bounds(x_warm)
            qp = self.backend.solve(x_warm, y_eq, y_box * self.D)
            timings["qp_solve"] += qp.solve_time_s
            qp_iters += qp.iterations
            entry.qp_iterations, entry.qp_status = qp.iterations, qp.status
            settled = qp.ok and qp.path == "riccati" and qp.info.get("active_set_steps") == 1
            elastic = None
            if not qp.ok:
                # infeasible, failed, or max_iter / inaccurate (an x of unknown accuracy, never
                # stepped on): the elastic QP of this iteration gives the step instead
                why = (
                    f"the QP of iteration {it} was not solved by {self.backend.name} "
                    f"({qp.describe()})"
                )
                if not opts.elastic:
                    status = "qp_infeasible" if qp.status == "infeasible" else "qp_failed"
                    message = f"{why}; the elastic mode is off (SQPOptions.elastic)"
                    break
                if q is None:  # (loaded by the compiled preparation: assemble it here)
                    Px, q, Ax, b_eq = self._qp_values(z, lin, Hs, Hf)
                elif Px is None:
                    Px = self._qp_values(z, lin, Hs, Hf)[0]
                elastic = self._elastic_or_stop(it, z, lin, (Px, q, Ax, b_eq), y_eq, entry)
                if not isinstance(elastic, ElasticStep):
                    status, message, extra = elastic
                    message = message.replace("{why}", why)
                    break
                x_qp, y_eq_qp, y_box_qp = self._elastic_point(elastic, y_eq, y_box)
            else:
                x_qp, y_eq_qp, y_box_qp = qp.x, qp.y_eq, qp.y_box / self.D
            d = x_qp * self.D - z
            # the QP's multipliers are the better estimate at z itself when the step is small;
            # test them before stepping (interpolated multipliers of a short step can hold
            # stationarity far above tolerance while the merit function is at rounding level)
            if (
                elastic is None
                and primal <= opts.tol_primal
                and (res_qp := self._residuals(z, lin, y_eq_qp, y_box_qp))[1]
                <= opts.tol_stationarity
                and res_qp[2] <= opts.tol_complementarity
            ):
                y_eq, y_box = y_eq_qp, y_box_qp
                entry.stationarity, entry.complementarity = res_qp[1], res_qp[2]
                status = "converged"
                break
            t0 = time.perf_counter()
            ms.merit_linearize_s = 0.0
            alpha, cut_short = 0.0, None
            if ms.free_time:
                # the merit penalty may come down again (Powell's rule, see _line_search)
                self._nu_prev, self._nu = self._nu, 0.0
            if H_exact is not None and elastic is None:
                # Newton step of the true (indefinite) Lagrangian Hessian on the active set the
                # convexified QP found; block convexification alone converges only linearly
                newton = self._newton_on_active_set(z, lin, H_exact, qp)
                if newton is not None:
                    free = ms.free_time  # (fixed time keeps the earlier rule: module doc)
                    self._pending = None
                    alpha, d_n = self._search(
                        z, newton[0], lin, newton[1], b_eq, y_box_qp=newton[2], newton=free,
                        full_only=free,
                    )  # fmt: skip
                    if alpha == 1.0 or (alpha > 0 and not free):
                        d, (y_eq_qp, y_box_qp) = d_n, newton[1:]
                    else:
                        # a Newton step the merit function cuts short competes with the
                        # convexified QP step: the longer accepted step wins (module doc);
                        # it is backtracked after that step's search, only down to its length
                        cut_short = (d_n, newton[1:])
                        alpha = 0.0
            if alpha == 0.0:
                nu_min = 0.0 if elastic is None else self._elastic_penalty(elastic, lin, d)
                alpha, d = self._search(z, d, lin, y_eq_qp, b_eq, nu_min, y_box_qp)
                if cut_short is not None:
                    alpha_n = self._backtrack_newton(alpha)
                    if alpha_n > alpha:
                        alpha, d, (y_eq_qp, y_box_qp) = alpha_n, *cut_short
            # (the linearisation at the full step, kept for the next iterate, is linearisation)
            timings["line_search"] += time.perf_counter() - t0 - ms.merit_linearize_s
            timings["linearize"] += ms.merit_linearize_s
            if alpha > 0 and (
                w := self._watchdog(it, (z, y_eq, y_box, lin), alpha, d, (y_eq_qp, y_box_qp))
            ):
                (z, y_eq, y_box, lin), alpha, d, (y_eq_qp, y_box_qp) = w  # (a stalled search)
            entry.step, entry.alpha = float(np.max(np.abs(d))), alpha
            if opts.verbose:
                print(entry.line())
            if alpha == 0.0:
                status = "line_search_failed"
                message = f"no sufficient decrease along the QP step at iteration {it}"
                break
            if alpha == 1.0:  # (the full step: the QP's multipliers themselves)
                z = np.clip(z + d, ms.lb, ms.ub)
                y_eq, y_box = y_eq_qp, y_box_qp
            else:
                z = np.clip(z + alpha * d, ms.lb, ms.ub)
                y_eq = y_eq + alpha * (y_eq_qp - y_eq)
                y_box = y_box + alpha * (y_box_qp - y_box)
            t0 = time.perf_counter()
            lin = ms.linearize(z)
            timings["linearize"] += time.perf_counter() - t0
        if opts.verbose and log:
            print(log[-1].line())
        self._elastic = None  # the elastic backend lives for one solve
        timings["qp_solve"] += self._elastic_time
        qp_iters += self._elastic_iters
        timings["total"] = time.perf_counter() - t_start
        X, U, tf = ms.unpack(z)
        # where the inputs really take the arm (equals X[-1] when the constraints hold)
        x_sim = ms.kernel.rollout(ms.x0, U, ms.interval_lengths(z))[-1]
        bound_viol = float(max(np.max(ms.lb - z), np.max(z - ms.ub), 0.0))
        primal, stat, comp = log[-1].primal, log[-1].stationarity, log[-1].complementarity
        if pre is not None:  # one log: the softened stage's steps, then this stage's
            for entry in log:
                entry.iteration += pre.iterations
            log = pre.log[:-1] + log
            it += pre.iterations
            qp_iters += pre.qp_iterations
        if status == "converged":
            message = f"converged in {it} iterations"
        return SQPResult(
            status=status,
            iterations=it,
            objective=lin.objective,
            t_final=tf,
            X=X,
            U=U,
            z=z,
            y_eq=y_eq,
            y_box=y_box,
            residuals=dict(primal=primal, stationarity=stat, complementarity=comp, **extra),
            max_constraint_violation=max(primal, bound_viol),
            timings=timings,
            log=log,
            qp_iterations=qp_iters,
            message=message,
            x_final_simulated=x_sim,
            dynamics=dynamics_label(ms.kernel),
        )


def solve_ocp(ocp: OCP, options: SQPOptions | None = None, **kw) -> SQPResult:
    """Convenience: ``SQPSolver(ocp, options).solve(**kw)``."""
    return SQPSolver(ocp, options).solve(**kw)
