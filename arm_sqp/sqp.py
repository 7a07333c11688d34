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
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import InputError, SolverError
from .ocp import OCP
from .qp import QPBackend, make_backend
from .subproblem import Subproblem
from .transcription import Linearization, MultipleShooting

SQP_STATUSES = (
    "converged",
    "max_iter",
    "time_limit",
    "qp_failed",
    "infeasible",
    "line_search_failed",
)


@dataclass(frozen=True)
class SQPOptions:
    """Settings of :class:`SQPSolver` (defaults reproduce the report to 1e-6).

    Attributes
    ----------
    max_iter : int
        SQP iterations at most.
    time_limit : float or None
        Wall-clock budget of one :meth:`SQPSolver.solve` [s]; when an iteration starts past
        it, the solve stops with status ``time_limit`` (the iterate so far is returned).
        ``None`` (default): no limit.
    tol_primal : float
        Bound on ``max |c(z)|`` (continuity, initial and terminal constraints).
    tol_stationarity : float
        Bound on the relative stationarity residual.
    tol_complementarity : float
        Bound on the complementarity residual of the variable bounds.
    hessian : {"auto", "gauss-newton", "exact"}
        See the module docstring.
    auto_switch : int
        With ``hessian="auto"``, switch from Gauss-Newton to the exact Hessian after this many
        iterations without convergence.
    regularization : float
        Smallest eigenvalue kept in each (scaled) stage block of the exact Hessian.
    active_tol : float
        Distance (scaled) within which a bound counts as active for the KKT residuals.
    line_search : bool
        Merit backtracking (``False``: full steps).
    second_order_correction : bool
        Try one second-order correction before backtracking a rejected full step.
    armijo, backtrack, min_step : float
        Sufficient-decrease constant, step reduction factor, smallest step tried.
    terminal_continuation : float or None
        Terminal weights above this are approached by continuation from this value (see
        :meth:`SQPSolver.solve`); ``None`` (default) disables it.  Off by default because the
        report's 3 s problems reach IPOPT's minimum directly; the RTI controller's initial
        solve (6 s horizon) turns it on with 1e4.
    continuation_iterations : int
        Iterations of the softened first stage.
    qp_solver : str
        ``osqp`` or a qpsolvers name (see :func:`arm_sqp.qp.available_backends`).
    qp_settings : dict
        Passed to the backend.
    scale_inputs : bool
        Scale inputs by half their range in the QP.
    verbose : bool
        Print one line per iteration.
    """

    max_iter: int = 200
    time_limit: float | None = None
    tol_primal: float = 1e-9
    tol_stationarity: float = 1e-6
    tol_complementarity: float = 1e-6
    hessian: str = "auto"
    auto_switch: int = 20
    regularization: float = 1e-6
    active_tol: float = 1e-7
    line_search: bool = True
    second_order_correction: bool = True
    armijo: float = 1e-4
    backtrack: float = 0.5
    min_step: float = 1e-10
    terminal_continuation: float | None = None
    continuation_iterations: int = 2
    qp_solver: str = "osqp"
    qp_settings: dict = field(default_factory=dict)
    scale_inputs: bool = True
    verbose: bool = False

    def __post_init__(self) -> None:
        if self.hessian not in ("auto", "gauss-newton", "exact"):
            raise InputError(f"hessian must be auto, gauss-newton or exact, got {self.hessian!r}")
        if int(self.max_iter) != self.max_iter or self.max_iter < 1:
            raise InputError(f"max_iter must be a positive integer, got {self.max_iter}")
        if self.time_limit is not None and not (
            isinstance(self.time_limit, (int, float)) and self.time_limit > 0
        ):
            raise InputError(f"time_limit must be a positive number [s], got {self.time_limit}")
        for key in ("tol_primal", "tol_stationarity", "tol_complementarity", "regularization"):
            v = getattr(self, key)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"{key} must be a positive number, got {v}")
        if not (0 < self.backtrack < 1 and 0 < self.armijo < 0.5):
            raise InputError("need 0 < backtrack < 1 and 0 < armijo < 0.5")


@dataclass
class IterationLog:
    """One SQP iteration: residuals at the iterate, then the step taken from it."""

    iteration: int
    objective: float
    primal: float
    stationarity: float
    complementarity: float
    step: float = 0.0
    alpha: float = 0.0
    qp_iterations: int = 0
    qp_status: str = ""

    def line(self) -> str:
        return (
            f"{self.iteration:4d}  f={self.objective:14.8e}  pr={self.primal:8.2e}  "
            f"st={self.stationarity:8.2e}  co={self.complementarity:8.2e}  "
            f"|d|={self.step:8.2e}  a={self.alpha:6.4f}  qp={self.qp_status}/{self.qp_iterations}"
        )


@dataclass
class SQPResult:
    """How an SQP solve ended, with the trajectories and timings.

    Attributes
    ----------
    status : str
        One of :data:`SQP_STATUSES`: ``converged``, ``max_iter``, ``time_limit``,
        ``qp_failed``, ``infeasible`` or ``line_search_failed``.
    iterations : int
        SQP iterations (QP solves).
    objective : float
    t_final : float
        Final time [s].
    X, U : arrays (N+1, nx), (N, nu)
        Shooting nodes and inputs.
    z, y_eq, y_box : arrays
        Decision vector and multipliers.
    residuals : dict
        ``primal``, ``stationarity``, ``complementarity`` at the returned iterate.
    max_constraint_violation : float
        Largest violation of any equality constraint or bound.
    timings : dict
        Seconds per phase: ``linearize``, ``hessian``, ``qp_update``, ``qp_solve``,
        ``line_search``, ``total``.
    log : list of IterationLog
    qp_iterations : int
        Sum of the backend's iterations.
    x_final_simulated : array (nx,)
        Final state of the inputs ``U`` simulated from ``x0`` (differs from ``X[-1]`` when the
        solve did not converge: an infeasible result's nodes need not follow the dynamics).
    message : str
    dynamics : str
        What evaluated the integrator steps (``compiled``, ``pinocchio`` or ``closed-form``)
        and, after a fallback from the compiled path, why.
    """

    status: str
    iterations: int
    objective: float
    t_final: float
    X: np.ndarray
    U: np.ndarray
    z: np.ndarray
    y_eq: np.ndarray
    y_box: np.ndarray
    residuals: dict
    max_constraint_violation: float
    timings: dict
    log: list
    qp_iterations: int
    message: str = ""
    x_final_simulated: np.ndarray | None = None
    dynamics: str = ""

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def times(self) -> np.ndarray:
        """Node times [s], shape (N+1,)."""
        return np.linspace(0.0, self.t_final, self.X.shape[0])

    def summary(self) -> dict:
        """JSON-ready summary (what ``arm-sqp solve --json`` prints)."""
        return {
            "status": self.status,
            "objective": self.objective,
            "t_final": self.t_final,
            "iterations": self.iterations,
            "solve_time_s": self.timings["total"],
            "x_final": self.X[-1].tolist(),
            "x_final_simulated": None
            if self.x_final_simulated is None
            else self.x_final_simulated.tolist(),
            "max_constraint_violation": self.max_constraint_violation,
            "residuals": dict(self.residuals),
            "qp_iterations": self.qp_iterations,
            "timings_s": dict(self.timings),
            "message": self.message,
            "dynamics": self.dynamics,
        }


def dynamics_label(kernel) -> str:
    """``kernel.path``, followed by the reason of a fallback when there was one."""
    return f"{kernel.path} ({kernel.note})" if kernel.note else kernel.path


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
        if not isinstance(ocp, OCP):
            raise InputError(
                f"SQPSolver needs an OCP (arm_sqp.ocp.make_ocp or OCP(...)), got {ocp!r:.80}"
            )
        if options is not None and not isinstance(options, SQPOptions):
            raise InputError(f"options must be SQPOptions or None, got {options!r:.80}")
        self.ocp = ocp
        self.options = options or SQPOptions()
        self.ms = MultipleShooting(ocp)
        opts = self.options
        ms = self.ms
        self._exact0 = opts.hessian == "exact" or (opts.hessian == "auto" and ocp.free_time)
        self.exact = self._exact0
        self._own_backend = backend is None
        self.backend = backend or make_backend(opts.qp_solver, **opts.qp_settings)
        self.subproblem = Subproblem(ms, self.backend, opts.scale_inputs)
        self.D = self.subproblem.D
        self.H_obj = self.subproblem.gauss_newton
        self._lb_s, self._ub_s = self.subproblem.lb, self.subproblem.ub
        self._nu = 0.0

    def reset(self) -> None:
        """Forget what earlier solves left behind: a new QP backend (OSQP keeps its warm start
        and adapted step size), the merit penalty and the Hessian choice back to their initial
        values.  The next solve then gives the same result as on a newly built solver."""
        if not self._own_backend:
            raise SolverError("a solver built on a caller's backend cannot be reset")
        opts = self.options
        self.backend = make_backend(opts.qp_solver, **opts.qp_settings)
        self.subproblem = Subproblem(self.ms, self.backend, opts.scale_inputs)
        self.exact = self._exact0
        self._nu = 0.0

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
        return self.subproblem.values(z, lin, (Hs, Hf))

    def _load_qp(self, Px, q, Ax, b_eq) -> None:
        # the Gauss-Newton Hessian is constant and pushed once (see Subproblem.push)
        self.subproblem.push(Px, q, Ax, b_eq, gauss_newton=not self.exact)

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
        softened = SQPSolver(soft, stage)
        softened.ms.set_initial_state(self.ms.x0)  # the start this solve has, not ocp.x0
        return softened.solve()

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

    # -- main loop --------------------------------------------------------------------------
    def solve(
        self,
        z0: np.ndarray | None = None,
        y_eq0=None,
        y_box0=None,
        *,
        callback: Callable[[IterationLog, float], None] | None = None,
    ) -> SQPResult:
        """Run SQP from ``z0`` (default: :meth:`MultipleShooting.initial_guess`).

        ``callback(entry, elapsed_s)`` is called once per iteration with its log entry and
        the seconds since the solve started (progress displays use it).

        From the default guess, a problem whose terminal weight exceeds
        ``options.terminal_continuation`` is first solved (at most ``continuation_iterations``
        iterations, exact Hessian) with the terminal weight scaled down to that value; the full
        problem then starts from there.  Iterations and timings include both stages.
        """
        opts, ms = self.options, self.ms
        t_start = time.perf_counter()
        timings = dict(linearize=0.0, hessian=0.0, qp_update=0.0, qp_solve=0.0, line_search=0.0)
        self.exact = self._exact0 or opts.hessian == "exact"
        pre = None
        p_max = float(np.max(np.abs(self.ocp.P)))
        if z0 is None and opts.terminal_continuation and p_max > opts.terminal_continuation:
            pre = self._continuation_stage(p_max)
            z0, y_box0 = pre.z, pre.y_box
            for key in timings:
                timings[key] += pre.timings[key]
        z = ms.initial_guess() if z0 is None else np.array(z0, dtype=float)
        if z.shape != (ms.nz,) or not np.all(np.isfinite(z)):
            raise InputError(f"initial guess must be a finite vector of length {ms.nz}")
        z = np.clip(z, ms.lb, ms.ub)
        y_eq = np.zeros(ms.neq) if y_eq0 is None else np.array(y_eq0, float)
        y_box = np.zeros(ms.nz) if y_box0 is None else np.array(y_box0, float)
        log: list[IterationLog] = []
        status, message, qp_iters = "max_iter", "", 0
        t0 = time.perf_counter()
        lin = ms.linearize(z)
        timings["linearize"] += time.perf_counter() - t0
        it = 0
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
            Px, q, Ax, b_eq = self._qp_values(z, lin, Hs, Hf)
            self._load_qp(Px, q, Ax, b_eq)
            timings["qp_update"] += time.perf_counter() - t0
            qp = self.backend.solve(z / self.D, y_eq, y_box * self.D)
            timings["qp_solve"] += qp.solve_time_s
            qp_iters += qp.iterations
            entry.qp_iterations, entry.qp_status = qp.iterations, qp.status
            if qp.status == "infeasible":
                status = "infeasible"
                message = (
                    f"the QP at iteration {it} is infeasible: the constraints cannot be "
                    f"met under the bounds (constraint residual {primal:.3e})"
                )
                break
            if not qp.ok:
                # max_iter / inaccurate results carry an x of unknown accuracy: never step on it
                status = "qp_failed"
                message = (
                    f"QP backend {self.backend.name} did not solve the subproblem of iteration "
                    f"{it}: {qp.describe()}"
                )
                break
            d = qp.x * self.D - z
            y_eq_qp, y_box_qp = qp.y_eq, qp.y_box / self.D
            # the QP's multipliers are the better estimate at z itself when the step is small;
            # test them before stepping (interpolated multipliers of a short step can hold
            # stationarity far above tolerance while the merit function is at rounding level)
            res_qp = self._residuals(z, lin, y_eq_qp, y_box_qp)
            if (
                primal <= opts.tol_primal
                and res_qp[1] <= opts.tol_stationarity
                and res_qp[2] <= opts.tol_complementarity
            ):
                y_eq, y_box = y_eq_qp, y_box_qp
                entry.stationarity, entry.complementarity = res_qp[1], res_qp[2]
                status = "converged"
                break
            t0 = time.perf_counter()
            alpha = 0.0
            if H_exact is not None:
                # Newton step of the true (indefinite) Lagrangian Hessian on the active set the
                # convexified QP found; block convexification alone converges only linearly
                newton = self._newton_on_active_set(z, lin, H_exact, qp)
                if newton is not None:
                    alpha, d_n = self._line_search(z, newton[0], lin, newton[1], b_eq)
                    if alpha > 0:
                        d, (y_eq_qp, y_box_qp) = d_n, newton[1:]
            if alpha == 0.0:
                alpha, d = self._line_search(z, d, lin, y_eq_qp, b_eq)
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
            residuals=dict(primal=primal, stationarity=stat, complementarity=comp),
            max_constraint_violation=max(primal, bound_viol),
            timings=timings,
            log=log,
            qp_iterations=qp_iters,
            message=message,
            x_final_simulated=x_sim,
            dynamics=dynamics_label(ms.kernel),
        )

    def _line_search(self, z, d, lin: Linearization, y_eq_qp, b_eq) -> tuple[float, np.ndarray]:
        """Step length along ``d`` (and possibly a corrected ``d``) by l1-merit backtracking.

        When the full step is rejected, one second-order correction is tried first: the same
        QP re-solved with its constraint right-hand side moved by the constraint curvature seen
        at ``z + d`` (``b_eq = J (z + d) - c(z + d)``), which avoids the Maratos effect that
        otherwise stalls the last iterations at tiny step lengths.
        """
        opts, ms = self.options, self.ms
        if not opts.line_search:
            return 1.0, d
        self._nu = max(self._nu, 1.1 * float(np.max(np.abs(y_eq_qp), initial=0.0)))
        nu = self._nu
        c_norm = float(np.sum(np.abs(lin.constraints)))
        phi0 = lin.objective + nu * c_norm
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
            and np.all(np.isfinite(c_full))
            and float(np.max(np.abs(c_full), initial=0.0)) < 1e6 * c_scale
        ):
            # (a trial point that blew up is no basis for a correction)
            A = ms.A
            A.data = lin.jac_values
            self.backend.update(b_eq=A @ (z + d) - c_full)
            qp = self.backend.solve(z / self.D + d / self.D)
            self.backend.update(b_eq=b_eq)
            if qp.ok:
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
