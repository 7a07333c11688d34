"""Settings of the SQP solver (:class:`SQPOptions`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from ..ocp.guess import GUESSES
from ..qp.registry import DEFAULT_BACKEND

HESSIANS = ("auto", "gauss-newton", "exact")
"""The SQP's Hessian choices (see :mod:`arm_sqp.sqp.solver`)."""


@dataclass(frozen=True)
class SQPOptions:
    """Settings of :class:`SQPSolver` (defaults reproduce the report to 1e-6).

    Attributes
    ----------
    max_iter : int
        SQP iterations at most.  400: energy-time (22) tasks whose last iterations converge
        linearly on the convexified Hessian needed up to 322 (30 random two-link tasks,
        ``benchmarks/bench_random_tasks.py --seed 1``: 2 of them ended ``max_iter`` at 200 and
        converged by 322, one to IPOPT's objective, one below it); converging fixed-time solves
        take 6-30.
    time_limit : float or None
        Wall-clock budget of one :meth:`SQPSolver.solve` [s]; when an iteration starts past
        it, the solve stops with status ``time_limit`` (the iterate so far is returned).  A
        minimum-time solve's polish and swings (:mod:`arm_sqp.sqp.min_time`) start no solve
        after it; with several starts (``"swing"``, ``"multistart"``) it applies to each.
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
        Distance (scaled) within which a bound counts as active for the KKT residuals; the
        complementarity residual ``|y| * distance`` measures the rest.  1e-6: at 1e-7 two
        (20) tasks of ``bench_random_tasks.py --seed 1`` (105, 116) never converged: their
        QPs, solved by the interior point (a degenerate active set that the polish could not
        settle), leave the inputs 1e-7 to 4e-7 inside their bounds, so the bounds'
        multipliers were dropped and stationarity stayed at 3e-6 to 3e-3.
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
    initial_guess : {"auto", "rollout", "line", "swing", "multistart"}
        Guess used when :meth:`SQPSolver.solve` is given none (see :mod:`arm_sqp.ocp.guess`).
        ``"auto"`` (default): ``"multistart"`` for a free-time problem with an input cost
        (the energy-time problem (22)), ``"rollout"`` otherwise
        (:func:`arm_sqp.ocp.guess.guess_kind`).  ``"swing"`` (several swings) and
        ``"multistart"`` screen every start and solve the best one to the end
        (:func:`arm_sqp.sqp.multistart.solve_starts`), ``result.starts`` listing them all;
        each start is solved as if given as ``z0`` (no terminal continuation).
    multistart_screen : int
        With several starts (``initial_guess`` ``"swing"`` or ``"multistart"``), the SQP
        iterations every start runs before the best-ranked one is solved to the end (see
        :func:`arm_sqp.sqp.multistart.solve_starts`); 0 solves every start to the end.
    min_time_smoothing : float
        ``eps`` of the smoothing polish of a minimum-time solve from the default guess (the
        OCP solved again with the input cost ``R_jj = eps w_T / (N u_half_j^2)``, then
        without it; the lower ``t_f`` is kept: :mod:`arm_sqp.sqp.min_time`).  0.1 (default):
        on 200 random two-link (20) tasks, IPOPT's ``t_f`` or a lower one on 193 against the
        rollout's 189; 0 switches the polish off.
    min_time_swings : float
        A minimum-time solve whose ``t_f`` is at least this fraction of the arm's slowest
        pendulum period is also solved from the swings (:mod:`arm_sqp.sqp.min_time`);
        0.4 (default), 0 switches it off.
    elastic : bool
        When the QP of an iteration is infeasible (or its backend fails), take the step of the
        elastic QP (:mod:`arm_sqp.sqp.elastic`) instead of stopping; ``False`` stops with status
        ``qp_infeasible``.
    infeasibility_tol : float
        The iterate counts as stationary for the constraint violation, and the solve ends
        ``infeasible``, when the restoration QP reduces the linearised violation
        ``||c||_1`` by less than this fraction of it.
    verbose : bool
        Print one line per iteration.
    """

    max_iter: int = 400
    time_limit: float | None = None
    tol_primal: float = 1e-9
    tol_stationarity: float = 1e-6
    tol_complementarity: float = 1e-6
    hessian: str = "auto"
    auto_switch: int = 20
    regularization: float = 1e-6
    active_tol: float = 1e-6
    line_search: bool = True
    second_order_correction: bool = True
    armijo: float = 1e-4
    backtrack: float = 0.5
    min_step: float = 1e-10
    terminal_continuation: float | None = None
    continuation_iterations: int = 2
    qp_solver: str = DEFAULT_BACKEND
    qp_settings: dict = field(default_factory=dict)
    scale_inputs: bool = True
    initial_guess: str = "auto"
    multistart_screen: int = 5
    min_time_smoothing: float = 0.1
    min_time_swings: float = 0.4
    elastic: bool = True
    infeasibility_tol: float = 1e-6
    verbose: bool = False

    def __post_init__(self) -> None:
        if self.hessian not in HESSIANS:
            raise InputError(f"hessian must be one of {', '.join(HESSIANS)}, got {self.hessian!r}")
        if self.initial_guess not in GUESSES:
            raise InputError(
                f"initial_guess must be one of {', '.join(GUESSES)}, got {self.initial_guess!r}"
            )
        ms = self.multistart_screen
        if not isinstance(ms, (int, np.integer)) or isinstance(ms, bool) or ms < 0:
            raise InputError(f"multistart_screen must be an integer >= 0, got {ms!r}")
        if int(self.max_iter) != self.max_iter or self.max_iter < 1:
            raise InputError(f"max_iter must be a positive integer, got {self.max_iter}")
        if self.time_limit is not None and not (
            isinstance(self.time_limit, (int, float)) and self.time_limit > 0
        ):
            raise InputError(f"time_limit must be a positive number [s], got {self.time_limit}")
        for key in (
            "tol_primal",
            "tol_stationarity",
            "tol_complementarity",
            "regularization",
            "infeasibility_tol",
        ):
            v = getattr(self, key)
            if not (np.isfinite(v) and v > 0):
                raise InputError(f"{key} must be a positive number, got {v}")
        if not (0 < self.backtrack < 1 and 0 < self.armijo < 0.5):
            raise InputError("need 0 < backtrack < 1 and 0 < armijo < 0.5")
