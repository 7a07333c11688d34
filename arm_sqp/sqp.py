"""A sequential-QP solver for the multiple-shooting transcription of an OCP.

Mathematical choices (the report leaves them open):

* **Hessian.**  ``gauss-newton`` uses the objective's own Hessian (``2Q``, ``2R``, ``2P``): for
  the least-squares problems (12) and (16) this is the Gauss-Newton matrix, positive
  semi-definite and constant, so the QP's ``P`` never changes.  The free-time problems (20) and
  (22) have no curvature in ``t_f`` or the states from the objective, so ``exact`` adds the
  constraint curvature ``sum_k y_k' d^2 c_k`` (forward differences of the exact sensitivities)
  and convexifies each stage block by clipping its eigenvalues at ``regularization``; the
  Newton step of the unconvexified Hessian is then taken on the active set the convex QP
  found.  Blocks stay small (``nx + 1 + nu``) because every node carries its own copy of
  ``t_f``.  ``auto`` picks Gauss-Newton for fixed time and the Lagrangian Hessian for free
  time, and switches a fixed-time solve to the Lagrangian Hessian when Gauss-Newton has not
  converged after ``auto_switch`` iterations (large terminal multipliers make the curvature
  it neglects matter, e.g. long moves with P = 1e8).
* **Globalisation.**  Backtracking line search on the l1 merit function
  ``phi = f + nu ||c||_1`` with the Armijo condition; ``nu`` grows to stay above
  ``1.1 ||y||_inf`` so the QP step is a descent direction.  This keeps the default straight-line
  guess from being thrown to a poor local minimum by a full first step.
* **Termination** on the KKT residuals at the iterate, with the QP multipliers: primal
  ``max |c|``; stationarity ``||grad f + J' y + y_box||_inf / max(1, ||grad f||_inf)``;
  complementarity ``max_j |y_box_j| * (distance of z_j to the bound y_box_j pushes on)``.
  Bound multipliers are projected first: one whose bound is farther than ``active_tol`` (in
  the scaled variables) is dropped, so stray duals of interior-point backends and wrong signs
  show up as stationarity error instead of being hidden in a complementarity product.
* **Scaling.**  QP variables are ``z / D`` with ``D`` = half the input range for inputs (so
  torques are O(1)) and 1 otherwise; this is what lets OSQP converge on problem (16).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from .elastic import ElasticStep, ElasticSubproblem
from .errors import InputError
from .guess import initial_guess
from .ocp import OCP
from .qp import QPBackend, make_backend
from .sqp_options import SQPOptions
from .sqp_result import SQP_STATUSES, IterationLog, SQPResult
from .transcription import Linearization, MultipleShooting

__all__ = ["SQP_STATUSES", "IterationLog", "SQPOptions", "SQPResult", "SQPSolver", "solve_ocp"]


class SQPSolver:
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
        self.ocp = ocp
        self.options = options or SQPOptions()
        self.ms = MultipleShooting(ocp)
        opts = self.options
        ms = self.ms
        self._exact0 = opts.hessian == "exact" or (opts.hessian == "auto" and ocp.free_time)
        self.exact = self._exact0
        self.D = np.ones(ms.nz)
        if opts.scale_inputs:
            half = 0.5 * (ocp.u_upper - ocp.u_lower)
            scale = np.where(np.isfinite(half) & (half > 0), half, 1.0)
            self.D[ms.iu] = scale
        self.H_obj = ms.objective_hessian_blocks()
        self.backend = backend or make_backend(opts.qp_solver, **opts.qp_settings)
        self._P_scale = self.D[ms.P_rows] * self.D[ms.P_cols]
        self._A_scale = self.D[ms.A_cols]
        self._lb_s, self._ub_s = ms.lb / self.D, ms.ub / self.D
        self._reset()

    # -- QP assembly ------------------------------------------------------------------------
    def _hessian(self, z, lin: Linearization, y_eq):
        """``(H_stage, H_final)`` for the QP and, with the exact Hessian, the unconvexified
        Lagrangian Hessian as a second pair (``None`` otherwise)."""
        Hs, Hf = self.H_obj
        if not self.exact:
            return (Hs, Hf), None
        ms = self.ms
        Hs = Hs + ms.constraint_hessian_blocks(z, ms.continuity_multipliers(y_eq), lin)
        d_stage = self.D[: ms.N * ms.nb].reshape(ms.N, ms.nb)
        d_final = self.D[ms.N * ms.nb :][None]
        convex = (self._convexify(Hs, d_stage), self._convexify(Hf[None], d_final)[0])
        return convex, (Hs, Hf)

    def _convexify(self, H: np.ndarray, d: np.ndarray) -> np.ndarray:
        """Clip the eigenvalues of each block ``H[k]`` in the scaled variables (``d[k]`` the
        scale of its variables) at ``regularization``."""
        dd = d[:, :, None] * d[:, None, :]
        w, V = np.linalg.eigh(H * dd)
        w = np.maximum(w, self.options.regularization)
        return np.einsum("kij,kj,klj->kil", V, w, V) / dd

    def _qp_values(self, z, lin: Linearization, Hs, Hf):
        ms, D = self.ms, self.D
        Px = ms.hessian_values(Hs, Hf) * self._P_scale
        q = (lin.gradient - ms.hessian_matvec(Hs, Hf, z)) * D
        Ax = lin.jac_values * self._A_scale
        A = ms.A
        A.data = lin.jac_values
        b_eq = A @ z - lin.constraints
        return Px, q, Ax, b_eq

    def _load_qp(self, Px, q, Ax, b_eq) -> None:
        ms = self.ms
        if not self._setup_done:
            P = ms.P.copy()
            P.data = Px
            A = ms.A.copy()
            A.data = Ax
            self.backend.setup(P, q, A, b_eq, self._lb_s, self._ub_s)
            self._setup_done = True
        else:
            self.backend.update(Px=Px if self.exact else None, q=q, Ax=Ax, b_eq=b_eq)

    def _continuation_stage(self, p_max: float) -> SQPResult:
        """Solve with the terminal weight scaled to ``terminal_continuation`` (a warm start).

        With ``P = 1e8`` the first QP steps from the straight-line guess chase the terminal
        state with extreme torques and land in poor local minima (objective 483934 instead of
        IPOPT's 28403.9 on the mismatched closed-loop problem); a softer terminal weight first
        keeps the iterates in the basin that IPOPT's interior-point path finds.
        """
        opts = self.options
        scale = opts.terminal_continuation / p_max
        soft = self.ocp.with_options(P=self.ocp.P * scale)
        stage = replace(
            opts,
            terminal_continuation=None,
            hessian="exact",
            max_iter=opts.continuation_iterations,
            verbose=False,
        )
        return SQPSolver(soft, stage).solve()

    def _newton_on_active_set(self, z, lin: Linearization, H_exact, qp):
        """``(d, y_eq, y_box)`` of the exact-Hessian KKT system on ``qp``'s active set."""
        Hs, Hf = H_exact
        Px, q, _, _ = self._qp_values(z, lin, Hs, Hf)
        out = self.backend.polish_with(Px, q, qp.x, qp.y_box)
        if out is None:
            return None
        x, y_eq, y_box, _ = out
        return x * self.D - z, y_eq, y_box / self.D

    # -- residuals --------------------------------------------------------------------------
    def _residuals(self, z, lin: Linearization, y_eq, y_box) -> tuple[float, float, float]:
        """KKT residuals at ``z``; bound multipliers are first projected (see module doc)."""
        ms, D = self.ms, self.D
        A = ms.A
        A.data = lin.jac_values
        primal = float(np.max(np.abs(lin.constraints))) if lin.constraints.size else 0.0
        # distance (scaled) to the bound each multiplier pushes on; keep a multiplier only where
        # that bound is active, so a wrong-signed or stray dual shows up in stationarity
        dist = np.where(y_box > 0, ms.ub - z, z - ms.lb) / D
        kept = np.where(dist <= self.options.active_tol, y_box, 0.0)
        r = lin.gradient + A.T @ y_eq + kept
        scale = max(1.0, float(np.max(np.abs(lin.gradient))))
        stat = float(np.max(np.abs(r))) / scale
        comp = float(np.max(np.abs(kept) * np.where(kept != 0, dist * D, 0.0), initial=0.0))
        comp /= scale
        return primal, stat, comp

    # -- infeasible subproblems ------------------------------------------------------------
    def _elastic_step(self, z, lin: Linearization, Px, q, Ax, b_eq, y_eq) -> ElasticStep | None:
        """The step of the elastic QP of this iteration (see :mod:`arm_sqp.elastic`)."""
        if self._elastic is None:
            rows = np.arange(self.ms.nx, self.ms.neq)  # x_0 = x0 can always be met
            backend = make_backend(self.options.qp_solver, **self.options.qp_settings)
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
        if elastic.best_solved and stuck and c_l1 > 0:
            primal = float(np.max(np.abs(lin.constraints)))
            message = (
                f"infeasible: {{why}}, and no step within the bounds reduces the linearised "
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

    # -- main loop --------------------------------------------------------------------------
    def _reset(self) -> None:
        """Per-solve state: nothing of a previous solve may change this one's path."""
        self.exact = self._exact0 or self.options.hessian == "exact"
        self._nu = 0.0
        self._setup_done = False  # the backend is set up afresh: no stale P, no ADMM state
        self._elastic = None
        self._elastic_time = 0.0  # [s] in elastic and restoration QPs
        self._elastic_iters = 0

    def solve(self, z0: np.ndarray | None = None, y_eq0=None, y_box0=None) -> SQPResult:
        """Run SQP from ``z0`` (default: the guess ``options.initial_guess``, see
        :mod:`arm_sqp.guess`).

        From the default guess, a problem whose terminal weight exceeds
        ``options.terminal_continuation`` is first solved (at most ``continuation_iterations``
        iterations, exact Hessian) with the terminal weight scaled down to that value; the full
        problem then starts from there.  Iterations and timings include both stages.

        Every solve starts from the same state (penalty, Hessian choice, QP backend set up
        afresh), so repeated calls with the same arguments return the same result.
        """
        opts, ms = self.options, self.ms
        t_start = time.perf_counter()
        timings = dict(linearize=0.0, hessian=0.0, qp_update=0.0, qp_solve=0.0, line_search=0.0)
        self._reset()
        pre = None
        p_max = float(np.max(np.abs(self.ocp.P)))
        if z0 is None and opts.terminal_continuation and p_max > opts.terminal_continuation:
            pre = self._continuation_stage(p_max)
            z0, y_box0 = pre.z, pre.y_box
            for key in timings:
                timings[key] += pre.timings[key]
        z = initial_guess(ms, opts.initial_guess) if z0 is None else np.array(z0, dtype=float)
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
        for it in range(opts.max_iter + 1):
            primal, stat, comp = self._residuals(z, lin, y_eq, y_box)
            entry = IterationLog(it, lin.objective, primal, stat, comp)
            log.append(entry)
            if (
                primal <= opts.tol_primal
                and stat <= opts.tol_stationarity
                and comp <= opts.tol_complementarity
            ):
                status = "converged"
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
            Px, q, Ax, b_eq = self._qp_values(z, lin, Hs, Hf)
            self._load_qp(Px, q, Ax, b_eq)
            timings["qp_update"] += time.perf_counter() - t0
            qp = self.backend.solve(z / self.D, y_eq, y_box * self.D)
            timings["qp_solve"] += qp.solve_time_s
            qp_iters += qp.iterations
            entry.qp_iterations, entry.qp_status = qp.iterations, qp.status
            elastic = None
            if qp.x is None or not np.all(np.isfinite(qp.x)):
                why = f"the QP at iteration {it} is {qp.status} ({self.backend.name})"
                if not opts.elastic:
                    status = "qp_infeasible" if qp.status == "infeasible" else "qp_failed"
                    message = f"{why}; the elastic mode is off (SQPOptions.elastic)"
                    break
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
            res_qp = self._residuals(z, lin, y_eq_qp, y_box_qp)
            if (
                elastic is None
                and primal <= opts.tol_primal
                and res_qp[1] <= opts.tol_stationarity
                and res_qp[2] <= opts.tol_complementarity
            ):
                y_eq, y_box = y_eq_qp, y_box_qp
                entry.stationarity, entry.complementarity = res_qp[1], res_qp[2]
                status = "converged"
                break
            t0 = time.perf_counter()
            alpha = 0.0
            if H_exact is not None and elastic is None:
                # Newton step of the true (indefinite) Lagrangian Hessian on the active set the
                # convexified QP found; block convexification alone converges only linearly
                newton = self._newton_on_active_set(z, lin, H_exact, qp)
                if newton is not None:
                    alpha, d_n = self._line_search(z, newton[0], lin, newton[1], b_eq)
                    if alpha > 0:
                        d, (y_eq_qp, y_box_qp) = d_n, newton[1:]
            if alpha == 0.0:
                nu_min = 0.0 if elastic is None else self._elastic_penalty(elastic, lin, d)
                alpha, d = self._line_search(z, d, lin, y_eq_qp, b_eq, nu_min)
            if alpha == 0.0 and elastic is None and qp.status != "solved" and opts.elastic:
                # the step of an unreliable QP result (max_iter, inaccurate) is no descent
                # direction: take the elastic QP's step instead
                elastic = self._elastic_or_stop(it, z, lin, (Px, q, Ax, b_eq), y_eq, entry)
                if not isinstance(elastic, ElasticStep):
                    status, message, extra = elastic
                    why = f"the QP at iteration {it} is {qp.status} ({self.backend.name})"
                    message = message.replace("{why}", why)
                    break
                x_qp, y_eq_qp, y_box_qp = self._elastic_point(elastic, y_eq, y_box)
                d = x_qp * self.D - z
                nu_min = self._elastic_penalty(elastic, lin, d)
                alpha, d = self._line_search(z, d, lin, y_eq_qp, b_eq, nu_min)
            timings["line_search"] += time.perf_counter() - t0
            entry.step, entry.alpha = float(np.max(np.abs(d))), alpha
            if opts.verbose:
                print(entry.line())
            if alpha == 0.0:
                status = "line_search_failed"
                message = f"no sufficient decrease along the QP step at iteration {it}"
                break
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
        x_sim = ms.integrator.simulate(ms.model, ms.x0, U, ms.interval_lengths(z))[-1]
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
        )

    def _line_search(
        self, z, d, lin: Linearization, y_eq_qp, b_eq, nu_min: float = 0.0
    ) -> tuple[float, np.ndarray]:
        """Step length along ``d`` (and possibly a corrected ``d``) by l1-merit backtracking.

        The predicted decrease is that of the merit function's model,
        ``g' d - nu (||c||_1 - ||c + J d||_1)``: ``c + J d = 0`` for a solved QP, and the
        linearised violation an elastic step leaves (``nu_min > 0``: its penalty) counts.
        When the full step is rejected, one second-order correction is tried first (not for an
        elastic step, whose QP is infeasible): the same QP re-solved with its constraint
        right-hand side moved by the constraint curvature seen at ``z + d``
        (``b_eq = J (z + d) - c(z + d)``), which avoids the Maratos effect that otherwise
        stalls the last iterations at tiny step lengths.
        """
        opts, ms = self.options, self.ms
        if not opts.line_search:
            return 1.0, d
        self._nu = max(self._nu, nu_min, 1.1 * float(np.max(np.abs(y_eq_qp), initial=0.0)))
        nu = self._nu
        c_norm = float(np.sum(np.abs(lin.constraints)))
        phi0 = lin.objective + nu * c_norm
        if nu_min > 0:
            A = ms.A
            A.data = lin.jac_values
            c_norm -= float(np.sum(np.abs(lin.constraints + A @ d)))
        slope = float(lin.gradient @ d) - nu * c_norm
        if slope >= -64 * np.finfo(float).eps * max(1.0, abs(phi0)):
            # the predicted decrease is below rounding of phi: the iterate is as good as the
            # merit function can tell; take the full step, which only refines the KKT point
            return 1.0, d

        def merit(step):
            f, c = ms.merit_terms(np.clip(z + step, ms.lb, ms.ub))
            return f + nu * float(np.sum(np.abs(c))), c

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
            qp = self.backend.solve(z / self.D + d / self.D)
            self.backend.update(b_eq=b_eq)
            if qp.x is not None and np.all(np.isfinite(qp.x)):
                d_soc = qp.x * self.D - z
                phi_soc, _ = merit(d_soc)
                if np.isfinite(phi_soc) and phi_soc <= phi0 + opts.armijo * slope:
                    return 1.0, d_soc
        alpha = opts.backtrack
        while alpha >= opts.min_step:
            phi, _ = merit(alpha * d)
            if np.isfinite(phi) and phi <= phi0 + opts.armijo * alpha * slope:
                return alpha, d
            alpha *= opts.backtrack
        return 0.0, d


def solve_ocp(ocp: OCP, options: SQPOptions | None = None, **kw) -> SQPResult:
    """Convenience: ``SQPSolver(ocp, options).solve(**kw)``."""
    return SQPSolver(ocp, options).solve(**kw)
