"""What a closed-loop run produced: trajectories, both errors, timings, and how it ended."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .closed_loop import ClosedLoopConfig

STATUSES = ("converged", "max_samples", "initial_solve_failed", "controller_failed")
"""How a closed loop ends (see :func:`arm_sqp.mpc.closed_loop.run_closed_loop`)."""


def _stats(a: np.ndarray) -> dict:
    if a.size == 0:
        return {"median": None, "p99": None, "max": None}
    return {
        "median": float(np.median(a)),
        "p99": float(np.percentile(a, 99)),
        "max": float(np.max(a)),
    }


@dataclass
class ClosedLoopResult:
    """Trajectories and statistics of one closed-loop run of ``K = samples_run`` samples.

    Attributes
    ----------
    config : ClosedLoopConfig
    times : (K+1,) sample times [s]
    X : (K+1, nx) true plant states at the samples
    Y : (K+1, nx) measurements at the samples (``Y[k]`` of ``X[k]``; the controller saw
        ``Y[:K]``, the last one only served the stopping rule)
    U : (K m, nu) inputs applied to the plant, each held for ``config.h``
    X_path : (K m + 1, nx) true plant states at every controller interval
    prepare_s, feedback_s : (K,) phase times [s]; ``prepare_s[k]`` is the preparation done
        before sample k's measurement
    qp_iterations : (K,) QP backend (ADMM) iterations per sample; 0 means the feedback finished
        with one back-substitution on the active set predicted at the preparation
    fallback : list of str, one per sample (``""`` when the QP solution was used)
    status : one of :data:`STATUSES`
    converged_at : int or None, first sample of the final stretch within ``tol``
    prediction : (X, U) open-loop prediction of the first solve (for figures)
    u_lower, u_upper : (nu,) input bounds [Nm]
    x_goal : (nx,)
    init_status : status of the initial SQP solve
    init_iterations : its SQP iterations
    init_message : its message (why it ended so)
    dynamics : what evaluated the controller's integrator steps (see ``SQPResult.dynamics``)
    errors_true, errors_measured : (K+1,), optional
        The loop's distance to the goal of the true state and of the measurement at each
        sample, as ``config.goal_error`` measures it (:func:`~arm_sqp.mpc.goal_errors`);
        None: ``||x - x_goal||``.
    joint_names : tuple of str
        The plant's joints (names of :attr:`final_offset`'s entries in :meth:`summary`).
    estimates : (K, nx), optional
        With an estimator or a delay (``config.estimator``): the filter's posterior state at
        samples 0..K-1 (the measurement itself without a filter).
    disturbance_estimates, model_errors : (K, nq), optional
        With an input disturbance: the filter's estimate ``d`` [Nm] at each sample and the
        true model error there (:func:`arm_sqp.estimation.model_error.input_model_error`).
    delays : (K,), optional
        The computation delay of each sample [s] (with an estimator or a delay): sample k's
        inputs ``U[k m : (k + 1) m]`` reached the plant that long after ``times[k]`` (the
        previous ones went on meanwhile); ``X_path`` stays on the grid ``times[k] + i h``.
    """

    config: ClosedLoopConfig
    times: np.ndarray
    X: np.ndarray
    Y: np.ndarray
    U: np.ndarray
    X_path: np.ndarray
    prepare_s: np.ndarray
    feedback_s: np.ndarray
    qp_iterations: np.ndarray
    fallback: list
    status: str
    converged_at: int | None
    prediction: tuple
    u_lower: np.ndarray
    u_upper: np.ndarray
    x_goal: np.ndarray
    init_status: str
    init_iterations: int = 0
    init_message: str = ""
    dynamics: str = ""
    errors_true: np.ndarray | None = None
    errors_measured: np.ndarray | None = None
    joint_names: tuple = ()
    estimates: np.ndarray | None = None
    disturbance_estimates: np.ndarray | None = None
    model_errors: np.ndarray | None = None
    delays: np.ndarray | None = None

    @property
    def samples_run(self) -> int:
        """Samples the controller ran (inputs applied: ``samples_run * m``)."""
        return int(self.prepare_s.shape[0])

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def convergence_time_s(self) -> float | None:
        """Time of the first sample of the final stretch within ``tol`` [s]."""
        if self.converged_at is None:
            return None
        return float(self.converged_at * self.config.sample_time)

    @property
    def errors(self) -> np.ndarray:
        """Distance to the goal of the true plant state at each sample, ``(K+1,)``:
        ``||x - x_goal||``, or what ``config.goal_error`` measures."""
        if self.errors_true is not None:
            return np.asarray(self.errors_true)
        return np.linalg.norm(self.X - self.x_goal, axis=1)

    @property
    def measured_errors(self) -> np.ndarray:
        """Distance to the goal of the measurement at each sample, ``(K+1,)`` (as
        :attr:`errors`)."""
        if self.errors_measured is not None:
            return np.asarray(self.errors_measured)
        return np.linalg.norm(self.Y - self.x_goal, axis=1)

    @property
    def final_error(self) -> float:
        return float(self.errors[-1])

    @property
    def final_measured_error(self) -> float:
        return float(self.measured_errors[-1])

    @property
    def off_target(self) -> bool:
        """Whether the loop ended with the true state's error (:attr:`errors`) at or above
        ``config.tol``: it did not converge, or it stopped on the measurement while the true
        state stayed away.  :attr:`final_offset` says by how much, per joint."""
        return bool(self.final_error >= self.config.tol)

    @property
    def final_offset(self) -> np.ndarray:
        """``x - x_goal`` of the last true state, ``(nx,)``: the offset of each joint's
        position [rad or m] and velocity [rad/s or m/s] from the goal."""
        return np.asarray(self.X[-1], float) - np.asarray(self.x_goal, float)

    @property
    def last_sample_change(self) -> float:
        """``||x_K - x_{K-1}||`` of the true state over the last sample (0 without one): near
        zero when the loop has settled (a steady offset), large while it still moves."""
        if self.X.shape[0] < 2:
            return 0.0
        return float(np.linalg.norm(self.X[-1] - self.X[-2]))

    @property
    def step_s(self) -> np.ndarray:
        """RTI step per sample (preparation + feedback) [s]."""
        return self.prepare_s + self.feedback_s

    @property
    def deadline_misses(self) -> int:
        """Samples whose RTI step took longer than the sampling time."""
        return int(np.count_nonzero(self.step_s > self.config.sample_time))

    @property
    def fallback_samples(self) -> int:
        return int(sum(1 for f in self.fallback if f))

    @property
    def max_input_violation(self) -> float:
        if self.U.size == 0:
            return 0.0
        return float(max(np.max(self.U - self.u_upper), np.max(self.u_lower - self.U), 0.0))

    def trajectory(self):
        """The run at the controller's interval resolution, for the figures.

        Returns
        -------
        arm_sqp.viz.plots.Trajectory
            ``times`` every ``h`` [s], ``X_path`` and the applied ``U``.
        """
        from ..viz.plots import Trajectory

        times = np.arange(self.X_path.shape[0]) * float(self.config.h)
        return Trajectory(times, self.X_path, self.U, f"closed loop ({self.config.scenario})")

    def _offset_summary(self) -> dict:
        """:attr:`final_offset` per joint, for :meth:`summary`."""
        off = self.final_offset
        nq = off.size // 2
        names = list(self.joint_names) or [f"joint{i + 1}" for i in range(nq)]
        return {
            "joints": names,
            "q": off[:nq].tolist(),
            "dq": off[nq:].tolist(),
            "last_sample_change": self.last_sample_change,
        }

    def summary(self) -> dict:
        """JSON-ready summary (what ``arm-sqp closed-loop --json`` prints)."""
        cfg, n = self.config, self.samples_run
        e_true, e_meas = self.errors, self.measured_errors
        qp = self.qp_iterations
        return {
            "scenario": cfg.scenario,
            "status": self.status,
            "converged": self.converged,
            "samples_run": n,
            "max_samples": cfg.max_samples,
            "convergence_time_s": self.convergence_time_s,
            "stop_on": cfg.stop_on,
            "converge": cfg.converge,
            "stay_time_s": cfg.stay_time if cfg.converge == "stay" else 0.0,
            "final_error": self.final_error,
            "final_measured_error": self.final_measured_error,
            "off_target": self.off_target,
            "final_offset": self._offset_summary(),
            "first_below_tol_s": {
                "true": _first_below(e_true, cfg.tol, cfg.sample_time),
                "measured": _first_below(e_meas, cfg.tol, cfg.sample_time),
            },
            "tail_median_error": {
                "true": float(np.median(e_true[-30:])),
                "measured": float(np.median(e_meas[-30:])),
            },
            "rti_ms": _stats(self.step_s * 1e3),
            "feedback_ms": _stats(self.feedback_s * 1e3),
            "prepare_ms": _stats(self.prepare_s * 1e3),
            "deadline_misses": self.deadline_misses,
            "qp_backend_iterations": {
                "median": float(np.median(qp)) if n else None,
                "max": int(np.max(qp)) if n else None,
                "back_substitution_only_samples": int(np.count_nonzero(qp == 0)),
            },
            "max_input_violation": self.max_input_violation,
            "fallback_samples": self.fallback_samples,
            "noise_std": cfg.noise_std if cfg.has_noise else 0.0,
            "seed": cfg.seed,
            "initial_solve": {
                "status": self.init_status,
                "sqp_iterations": self.init_iterations,
                "message": self.init_message,
            },
            "dynamics": self.dynamics,
        }


def _first_below(errors: np.ndarray, tol: float, sample_time: float) -> float | None:
    """Time of the first sample with ``errors < tol`` [s], or None."""
    idx = np.flatnonzero(errors < tol)
    return float(idx[0] * sample_time) if idx.size else None
