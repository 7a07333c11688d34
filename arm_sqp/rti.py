"""Real-time iteration (RTI) NMPC controller with explicit preparation and feedback phases.

Per sample (Diehl, Bock, Schloeder 2005; the scheme acados implements):

* :meth:`RTIController.prepare` -- before the measurement arrives: shift the previous solution
  one interval (warm start), linearise the dynamics at it and load the QP's values (Hessian,
  gradient, constraint Jacobian, right-hand sides), everything but the initial state.
* :meth:`RTIController.feedback` -- when ``x`` is measured: put it into the initial-state
  constraint ``x_0 = x``, solve the one prepared QP (warm-started), take the full step and
  return ``u_0``.  This is the only work between measurement and actuation.

With ``sqp_iterations > 1`` the feedback phase goes on with further SQP iterations (merit line
search) on the same measurement, up to a converged NMPC.

Faults do not crash the loop: a non-finite measurement or a failed QP makes the controller fall
back to the next input of the previous plan (clipped into the bounds), flag the sample and carry
on; :attr:`FeedbackResult.fallback` says why.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import InputError, ProblemError
from .ocp import OCP
from .sqp import SQPOptions, SQPResult, SQPSolver

SHIFT_STRATEGIES = ("shift", "none")


@dataclass(frozen=True)
class RTIOptions:
    """Settings of :class:`RTIController`.

    Attributes
    ----------
    sqp_iterations : int
        QPs per sample: 1 is pure RTI; more iterate on the same measurement toward the
        converged NMPC (with line search).
    shift : {"shift", "none"}
        Warm start: move the previous solution one interval forward (last interval repeated)
        or reuse it as it is.
    qp_solver : str
        QP backend name (``osqp`` default).
    qp_settings : dict
        Passed to the backend.
    init_iterations : int
        SQP iterations of the initial solve from the first measurement (done once, before the
        loop, as acados does with its first call).
    """

    sqp_iterations: int = 1
    shift: str = "shift"
    qp_solver: str = "osqp"
    qp_settings: dict = field(default_factory=dict)
    init_iterations: int = 200

    def __post_init__(self) -> None:
        if int(self.sqp_iterations) != self.sqp_iterations or self.sqp_iterations < 1:
            raise InputError(
                f"sqp_iterations must be a positive integer, got {self.sqp_iterations}"
            )
        if self.shift not in SHIFT_STRATEGIES:
            raise InputError(f"shift must be one of {SHIFT_STRATEGIES}, got {self.shift!r}")


@dataclass
class FeedbackResult:
    """What one feedback phase produced.

    Attributes
    ----------
    u : array (nu,)
        Input to apply [Nm].
    qp_status : str
        Status of the (last) QP.
    qp_iterations : int
        Backend iterations in this feedback.
    feedback_s : float
        Wall time of the feedback phase [s].
    fallback : str
        ``""`` normally; ``"nan_measurement"`` or ``"qp_failed"`` when the previous plan was
        used.  ``"qp_failed"`` covers every QP result that is not ``solved``: a ``max_iter`` or
        ``inaccurate`` QP still carries an ``x``, but of unknown accuracy, so it is not applied.
    message : str
        Why the QP was not used (the backend's reason, see :attr:`arm_sqp.qp.QPResult.message`).
    """

    u: np.ndarray
    qp_status: str
    qp_iterations: int
    feedback_s: float
    fallback: str = ""
    message: str = ""


class RTIController:
    """RTI NMPC for an :class:`~arm_sqp.ocp.OCP` (fixed final time; receding horizon).

    Parameters
    ----------
    ocp : OCP
        The controller's problem (its model may differ from the plant's).
    options : RTIOptions, optional
    """

    def __init__(self, ocp: OCP, options: RTIOptions | None = None) -> None:
        if ocp.free_time:
            raise InputError("the RTI controller needs a fixed-time OCP (free_time=False)")
        self.ocp = ocp
        self.options = options or RTIOptions()
        o = self.options
        # the initial solve uses the exact Lagrangian Hessian and a continuation on the
        # terminal weight: from the straight-line guess a Gauss-Newton SQP crawls on this
        # problem (the P = 1e8 terminal multipliers make the neglected curvature large) and a
        # direct exact-Hessian solve can land in a poor local minimum (483934 instead of
        # IPOPT's 28403.9 with the mismatched model).  The RTI steps use Gauss-Newton.
        self.solver = SQPSolver(
            ocp,
            SQPOptions(
                qp_solver=o.qp_solver,
                qp_settings=o.qp_settings,
                hessian="exact",
                max_iter=o.init_iterations,
                terminal_continuation=1e4,
            ),
        )
        self.ms = self.solver.ms
        self._x0_rows = np.arange(self.ms.nx)
        self._clear()

    # -- set-up -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the state right after construction, so that a controller reused for another
        run behaves as a new one (the sweep engine reuses controllers per worker)."""
        self.solver.reset()
        self.ms.set_initial_state(self.ocp.x0)
        self._clear()

    def _clear(self) -> None:
        """Plan and multipliers from the default guess; no prepared QP, no initial solve."""
        ms = self.ms
        self.z = ms.initial_guess()
        self.y_eq = np.zeros(ms.neq)
        self.y_box = np.zeros(ms.nz)
        self._lin = None
        self._b_eq = None
        self.prepare_s = 0.0
        self.initial_result: SQPResult | None = None

    def initialize(self, x0: np.ndarray) -> SQPResult:
        """Solve the OCP from ``x0`` to convergence and use it as the first plan.

        The first plan is the OCP with ``x0`` as its start (``self.solver.ocp.x0 == x0``; the
        caller's :attr:`ocp` is left as it is), solved from its default guess so that the
        terminal-weight continuation runs.  A new solver is made for it: calling
        ``initialize`` again gives what a fresh controller gives.  A measurement outside the
        state bounds is no valid OCP start; the transcription has no box on ``x_0`` (it is
        pinned by ``x_0 = x``), so the caller's OCP is then solved with ``x_0 = x0``, as every
        feedback does.
        """
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.ms.nx,) or not np.all(np.isfinite(x0)):
            raise InputError(f"x0 must be a finite vector of length {self.ms.nx}, got {x0}")
        try:
            problem = self.ocp.with_options(x0=x0)
        except ProblemError:  # only x0 changed: it lies outside the state bounds
            problem = self.ocp
        self.solver = SQPSolver(problem, self.solver.options)
        self.ms = self.solver.ms
        self.ms.set_initial_state(x0)
        res = self.solver.solve()  # no z0: the default guess, with the continuation
        self.z, self.y_eq, self.y_box = res.z.copy(), res.y_eq.copy(), res.y_box.copy()
        self.initial_result = res
        self.prepare()
        return res

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray]:
        """Current predicted ``(X (N+1, nx), U (N, nu))``."""
        X, U, _ = self.ms.unpack(self.z)
        return X, U

    # -- the two phases ---------------------------------------------------------------------
    def prepare(self) -> float:
        """Linearise at the current (shifted) guess and load the QP; returns its time [s]."""
        t0 = time.perf_counter()
        s, ms = self.solver, self.ms
        lin = ms.linearize(self.z)
        Hs, Hf = s.H_obj
        Px, q, Ax, b_eq = s._qp_values(self.z, lin, Hs, Hf)
        s._load_qp(Px, q, Ax, b_eq)
        # factorise for the active set of the shifted plan: the feedback then usually needs
        # one back-substitution (the QP only changes in the initial-state rows)
        s.backend.prepare_active_set(self.z / s.D, self.y_box * s.D)
        self._lin, self._b_eq = lin, b_eq
        self.prepare_s = time.perf_counter() - t0
        return self.prepare_s

    def feedback(self, x_measured) -> FeedbackResult:
        """Embed the measured state, solve the prepared QP, return the input to apply."""
        t0 = time.perf_counter()
        s, ms = self.solver, self.ms
        x = np.asarray(x_measured, dtype=float)
        if x.shape != (ms.nx,):
            raise InputError(f"measured state must have shape ({ms.nx},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            return self._fallback("nan_measurement", t0)
        ms.set_initial_state(x)
        b = self._b_eq
        b[self._x0_rows] = x  # the initial-state rows: x_0 = x (linear, so the RHS is x)
        s.backend.update(b_eq=b)
        qp = s.backend.solve(self.z / s.D, self.y_eq, self.y_box * s.D)
        iters = qp.iterations
        if not qp.ok:  # no x, or one of unknown accuracy (max_iter, inaccurate)
            return self._fallback("qp_failed", t0, qp.status, iters, qp.describe())
        self.z = np.clip(qp.x * s.D, ms.lb, ms.ub)
        self.y_eq, self.y_box = qp.y_eq, qp.y_box / s.D
        if self.options.sqp_iterations > 1:
            iters += self._more_iterations()
        u = np.clip(self.z[ms.iu[0]], self.ocp.u_lower, self.ocp.u_upper)
        return FeedbackResult(u, qp.status, iters, time.perf_counter() - t0)

    def _more_iterations(self) -> int:
        """Further SQP iterations on the current measurement (converged-NMPC mode)."""
        s = self.solver
        opts = s.options
        s.options = replace(opts, max_iter=self.options.sqp_iterations - 1)
        try:
            res = s.solve(self.z, self.y_eq, self.y_box)
        finally:
            s.options = opts
        self.z, self.y_eq, self.y_box = res.z.copy(), res.y_eq.copy(), res.y_box.copy()
        return res.qp_iterations

    def _fallback(self, why: str, t0: float, status: str = "", iters: int = 0, message=""):
        # the warm start already holds the previous plan shifted by one interval
        u = np.clip(self.z[self.ms.iu[0]], self.ocp.u_lower, self.ocp.u_upper)
        dt = time.perf_counter() - t0
        return FeedbackResult(u, status or why, iters, dt, fallback=why, message=message)

    def shift(self) -> None:
        """Warm start for the next sample: move the plan (and multipliers) one interval."""
        if self.options.shift == "none":
            return
        ms = self.ms
        N, nb, na, nx = ms.N, ms.nb, ms.na, ms.nx
        z = self.z
        z[: (N - 1) * nb] = z[nb : N * nb].copy()
        z[(N - 1) * nb : (N - 1) * nb + na] = z[N * nb : N * nb + na]  # x_{N-1} <- x_N
        # u_{N-1} keeps its value (repeat the last input); x_N stays: a resting goal is a
        # fixed point, and the next linearisation corrects the rest
        yb = self.y_box
        yb[: (N - 1) * nb] = yb[nb : N * nb].copy()
        cont = self.y_eq[nx : nx + ms.n_cont].reshape(N, na)
        cont[:-1] = cont[1:].copy()
