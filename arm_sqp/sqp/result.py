"""What an SQP solve returns: :class:`SQPResult`, with one :class:`IterationLog` per iteration."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SQP_STATUSES = (
    "converged",
    "max_iter",
    "time_limit",
    "qp_failed",
    "infeasible",
    "qp_infeasible",
    "line_search_failed",
)


@dataclass
class IterationLog:
    """One SQP iteration: residuals at the iterate, then the step taken from it.

    ``qp_status`` is the status of the iteration's QP as the backend gave it (``infeasible``
    stays in the log); when it was not solved, ``elastic_penalty`` is the l1 penalty of the
    elastic QP whose step was taken and ``elastic_violation`` the linearised violation
    ``||c + J d||_1`` that step leaves.
    """

    iteration: int
    objective: float
    primal: float
    stationarity: float
    complementarity: float
    step: float = 0.0
    alpha: float = 0.0
    qp_iterations: int = 0
    qp_status: str = ""
    elastic_penalty: float = 0.0
    elastic_violation: float = 0.0

    @property
    def elastic(self) -> bool:
        """Whether the step came from the elastic QP (this iteration's QP was infeasible)."""
        return self.elastic_penalty > 0

    def line(self) -> str:
        return (
            f"{self.iteration:4d}  f={self.objective:14.8e}  pr={self.primal:8.2e}  "
            f"st={self.stationarity:8.2e}  co={self.complementarity:8.2e}  "
            f"|d|={self.step:8.2e}  a={self.alpha:6.4f}  qp={self.qp_status}/{self.qp_iterations}"
            + (f"  elastic nu={self.elastic_penalty:.1e}" if self.elastic else "")
        )


@dataclass
class SQPResult:
    """How an SQP solve ended, with the trajectories and timings.

    Attributes
    ----------
    status : str
        One of :data:`SQP_STATUSES`: ``converged``; ``max_iter``; ``time_limit``;
        ``qp_failed`` (the backend failed on a QP and on its elastic version);
        ``infeasible`` (the iterate is stationary for the constraint violation while the
        violation is nonzero: the problem is locally infeasible, see
        ``residuals["violation_l1"]``); ``qp_infeasible`` (a QP was infeasible and
        ``SQPOptions.elastic`` is off: says nothing about the problem); or
        ``line_search_failed``.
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
        ``primal``, ``stationarity``, ``complementarity`` at the returned iterate; with status
        ``infeasible`` also ``violation_l1`` (``||c||_1``, the violation that cannot be
        reduced).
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
    starts : list of dict or None
        With several initial guesses (``SQPOptions.initial_guess`` ``"swing"`` or
        ``"multistart"``): one entry per start, ``guess``, ``status``, ``objective``,
        ``iterations``, ``time_s`` and ``chosen`` (this result is the chosen one's);
        ``None`` for a single start.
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
    starts: list | None = None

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
            "starts": None if self.starts is None else [dict(s) for s in self.starts],
        }
