"""The RTI controller with a state estimator in front: offset-free NMPC with an estimated input
disturbance, positions-only measurement and a computation delay (``docs/estimation.md``).

:class:`EstimatingController` wraps an :class:`~arm_sqp.mpc.rti.RTIController` with the same
phases (``initialize`` / ``prepare`` / ``feedback`` / ``shift``):

* **feedback** (measurement to input): the filter's update, one product
  (:meth:`~arm_sqp.estimation.ekf.ExtendedKalmanFilter.update`), gives the OCP's start (the
  estimate, predicted over the delay) and the disturbance estimate ``d``; the QP's input box
  moves by ``d`` (below); the RTI feedback solves the prepared QP.
* **prepare** (before the next measurement): the filter commits the update and predicts over
  the inputs sent (its gain and covariances included), then the RTI preparation.

**The OCP in v = u + d.**  With the disturbance entering as ``u + d``, the controller's OCP in
the model input ``v = u + d`` is the nominal one (dynamics ``F(x, v)``, input cost
``(v - G(q_g))' R (v - G(q_g))``) with the input bounds moved to ``[u_lower + d, u_upper + d]``:
``u_ref = G(q_g) - d`` holds the goal under the estimated offset, and ``u = v - d`` is sent.
So per sample only the QP's bound vectors change
(:meth:`~arm_sqp.sqp.subproblem.Subproblem.set_input_bounds`); its sparsity and the prepared
factorisation stay.

**Delay.**  The input computed from the measurement at ``t_k`` reaches the plant at
``t_k + tau``; until then the previous sequence goes on (its last input held past its end).
The plan starts at ``t_k + tau`` (so the plant's piecewise-constant grid moves by ``tau``) from
the filter's state predicted over ``tau``.  Before the first sample the first plan's inputs
run from ``t = 0``.  :meth:`EstimatingController.send` returns the pieces the plant gets
between two samples.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..dynamics.kernels import gravity_rows
from ..errors import InputError
from ..estimation.detectability import check_detectable
from ..estimation.ekf import ExtendedKalmanFilter, MeasurementPassThrough
from ..estimation.model_error import input_model_error
from ..estimation.options import (
    DELAY_MEASURED,
    component_names,
    covariances,
    measured_indices,
)
from ..estimation.propagation import MIN_PIECE, pieces, propagate
from .rti import FeedbackResult, RTIController


class EstimatingController:
    """An :class:`RTIController` behind a state estimator (see the module docstring).

    Parameters
    ----------
    inner : RTIController
        The controller on the scenario's model (the OCP's inputs are then ``v = u + d``).
    estimator : EstimatorOptions
        ``ClosedLoopConfig.estimator``.
    x0 : (nx,)
        The configured start: the mean of the filter's prior at the first measurement.
    noise_std : float
        The loop's measurement noise standard deviation (the filter's default ``r_std``).

    Raises
    ------
    InputError
        A delay not below the sampling time, a measurement of the wrong size, covariances that
        are not positive definite, or a measurement model from which the state or the
        disturbance is not detectable (linearised at the goal).
    """

    def __init__(self, inner: RTIController, estimator, x0, noise_std: float) -> None:
        self.inner, self.options = inner, estimator
        ocp = inner.ocp
        model, kernel = ocp.model, inner.ms.kernel
        self.nx, self.nu = model.nx, model.nu
        self.h, self.m, self.T = ocp.h, inner.m, inner.sample_time
        self.nd = estimator.disturbance_size(model.nq)
        delay = estimator.delay
        if delay != DELAY_MEASURED and not delay < self.T:
            raise InputError(
                f"delay {delay:g} s must be below the sampling time {self.T:g} s (the input of "
                "a sample must arrive before the next measurement)"
            )
        idx = measured_indices(estimator.measure, model.nq)
        if estimator.kind == "ekf":
            W, V, P0 = covariances(estimator, model.nq, idx.size, model.effort_limit, noise_std)
            A, C = self.goal_linearization(idx)
            check_detectable(A, C, self.nx, component_names(model.nq), estimator.measure)
            self.filter = ExtendedKalmanFilter(kernel, idx, W, V, P0, x0, self.nd, self.T)
        else:
            self.filter = MeasurementPassThrough(kernel, x0)
        self._lo, self._hi = ocp.u_lower.copy(), ocp.u_upper.copy()
        self._bounds = np.array([self._lo, self._hi])  # (2, nu), and the moved box in place
        self._box = np.empty_like(self._bounds)
        self._box_rows = (self._box[0], self._box[1])  # (views made once)
        self._clear()

    def goal_linearization(self, idx) -> tuple[np.ndarray, np.ndarray]:
        """``(A, C)``: the augmented model over one sample at the goal (at rest, held by the
        model's gravity) and the measurement matrix."""
        ocp = self.inner.ocp
        xg = ocp.x_goal
        g = gravity_rows(self.inner.ms.kernel, ocp.model, xg[None, : ocp.model.nq])[0]
        U = np.tile(g, (self.m, 1))
        _, A_x, A_d = propagate(self.inner.ms.kernel, xg, np.zeros(self.nu), U,
                                np.full(self.m, self.h))  # fmt: skip
        n = self.nx + self.nd
        A = np.eye(n)
        A[: self.nx, : self.nx] = A_x
        A[: self.nx, self.nx :] = A_d[:, : self.nd]
        return A, np.eye(n)[np.asarray(idx)]

    def _clear(self) -> None:
        self._d = np.zeros(self.nu)
        self._iu_first = self.inner.ms.iu[: self.m].copy()
        self._sent = np.zeros((self.m, self.nu))
        self._rel = 0.0  # the current sample's time after the start of the sequence in effect
        self._tau = 0.0  # this sample's delay
        self._feedback_s = 0.0
        self._window: tuple | None = None
        self._prepare_s = 0.0
        self._records: dict[str, list] = {"x": [], "d": [], "u_first": [], "delay": []}

    def reset(self) -> None:
        """Back to the state after construction (the inner controller reset too)."""
        self.inner.reset()
        self.filter.reset()
        self._clear()

    # -- what the loop reads ----------------------------------------------------------------
    @property
    def ocp(self):
        return self.inner.ocp

    @property
    def prepare_s(self) -> float:
        """The last preparation [s]: the filter's prediction and the RTI's."""
        return self._prepare_s

    @property
    def plan(self) -> tuple[np.ndarray, np.ndarray]:
        """Current predicted ``(X (N+1, nx), U (N, nu))``, inputs as sent (``v - d``)."""
        X, V = self.inner.plan
        return X, V - self._d

    # -- the phases -------------------------------------------------------------------------
    def initialize(self, y: np.ndarray):
        """The filter's first update from ``y``, the RTI's first plan from its estimate, and the
        first preparation (the plan's inputs run from ``t = 0``)."""
        xi = self.filter.update(np.asarray(y, dtype=float))
        res = self.inner.initialize(xi[: self.nx])  # (d is 0 here: the prior has no x-d link)
        self._iu_first = self.inner.ms.iu[: self.m].copy()
        self._sent = self._first_inputs(self.inner.z)
        t0 = time.perf_counter()
        self.filter.predict(*_empty(self.nu), *pieces(self._sent, self.h, 0.0, self._tau_next()))
        self._prepare_s = self.inner.prepare_s + time.perf_counter() - t0
        return res

    def feedback(self, y) -> FeedbackResult:
        """The estimate from the measurement ``y`` (the sensor's whole state), the box moved
        by the disturbance estimate, the RTI feedback; inputs returned as sent (``v - d``)."""
        t0 = time.perf_counter()
        xi = self.filter.update(y)
        if not self.nd:  # (then v = u: the RTI's own inputs)
            res = self.inner.feedback(xi)
            res.feedback_s = self._feedback_s = time.perf_counter() - t0
            return res
        if math.isfinite(xi[-1]):  # (a non-finite y makes every entry NaN)
            d = self._d = xi[self.nx :]
            np.add(self._bounds, d, out=self._box)
            self.inner.subproblem.set_input_bounds(*self._box_rows)
        res = self.inner.feedback(xi[: self.nx])
        res.u_plan = self._first_inputs(self.inner.z)
        res.u = res.u_plan[0]
        res.feedback_s = self._feedback_s = time.perf_counter() - t0
        return res

    def _first_inputs(self, z: np.ndarray) -> np.ndarray:
        u = np.subtract(z[self._iu_first], self._d)
        return np.minimum(np.maximum(u, self._lo, out=u), self._hi, out=u)

    def send(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Record the inputs ``u (m, nu)`` sent after this sample's feedback; the pieces the
        plant gets until the next sample, ``(inputs (s, nu), durations (s,), marks)`` with
        ``marks`` the pieces that end on the controller's grid ``t_k + i h`` (``i = 1..m``),
        or None without a delay (then each input for ``h``, as without an estimator)."""
        u = np.array(u, dtype=float).reshape(self.m, self.nu)
        tau = self._feedback_s if self.options.delay == DELAY_MEASURED else self.options.delay
        tau = min(float(tau), self.T)
        if tau <= MIN_PIECE:
            self._window = (u, np.full(self.m, self.h))
            out = None
        else:
            U_old, d_old = pieces(self._sent, self.h, self._rel, tau)
            U_new, d_new = pieces(u, self.h, 0.0, self.T - tau)
            U_all, d_all = np.vstack([U_old, U_new]), np.concatenate([d_old, d_new])
            self._window = (U_all, d_all)
            out = split_at_grid(U_all, d_all, self.h, self.m)
        self._records["u_first"].append(self._window[0][0].copy())
        self._records["delay"].append(tau)
        self._sent, self._tau, self._rel = u, tau, self.T - tau
        return out

    def shift(self) -> None:
        self.inner.shift()

    def prepare(self) -> float:
        """The filter's commit and prediction over this sample's pieces (and the start map over
        the next delay), then the RTI preparation; returns their time [s]."""
        t0 = time.perf_counter()
        if self._window is None:  # (no send after the feedback: the plan's inputs, no delay)
            self.send(self._first_inputs(self.inner.z))
        U, durations = self._window
        self._window = None
        delay = pieces(self._sent, self.h, self._rel, self._tau_next())
        self.filter.predict(U, durations, *delay)
        self._records["x"].append(self.filter.estimate.copy())
        self._records["d"].append(self.filter.disturbance.copy())
        t_filter = time.perf_counter() - t0
        self._prepare_s = t_filter + self.inner.prepare()
        return self._prepare_s

    def _tau_next(self) -> float:
        """The delay the next start is predicted over: the given one, or the last measured."""
        if self.options.delay == DELAY_MEASURED:
            return min(self._feedback_s, self.T)
        return float(self.options.delay)

    # -- the record -------------------------------------------------------------------------
    def result_fields(self, plant_model, X: np.ndarray) -> dict:
        """What :class:`~arm_sqp.mpc.result.ClosedLoopResult` keeps of the estimator for the
        samples ``X (K, nx)`` of the true state: the committed estimates ``(K, nx)``, the
        disturbance estimates ``(K, nd)`` and the true model error
        (:func:`~arm_sqp.estimation.model_error.input_model_error` at each sample with the
        input in effect right after it) when there is a disturbance, the delays ``(K,)``."""
        K = X.shape[0]
        rec = self._records
        est = np.array(rec["x"][:K]).reshape(-1, self.nx)
        out = {"estimates": est, "delays": np.array(rec["delay"][:K], dtype=float)}
        if self.nd:
            out["disturbance_estimates"] = np.array(rec["d"][:K]).reshape(-1, self.nd)
            U = np.array(rec["u_first"][:K]).reshape(-1, self.nu)
            out["model_errors"] = input_model_error(plant_model, self.ocp.model, X[:K], U)
        return out


def _empty(nu: int) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((0, nu)), np.zeros(0)


def split_at_grid(U: np.ndarray, durations: np.ndarray, h: float, m: int):
    """The pieces ``(U, durations)`` of one sample cut at the grid points ``i h`` (``i = 1..m``),
    and the indices of the pieces that end on one: ``(U', durations', marks)``."""
    rows, out, marks = [], [], []
    t = 0.0
    for i, dur in enumerate(durations):
        end = t + dur
        for g in h * np.arange(1, m + 1):
            if t + MIN_PIECE < g < end - MIN_PIECE:
                rows.append(i)
                out.append(g - t)
                marks.append(len(out) - 1)
                t = g
        rows.append(i)
        out.append(end - t)
        if np.min(np.abs(h * np.arange(1, m + 1) - end)) < 1e-9:
            marks.append(len(out) - 1)
        t = end
    return U[rows], np.array(out), np.array(marks, dtype=np.intp)


def estimator_summary(res) -> dict | None:
    """The estimator's part of a run's JSON (None without one): its settings, the last
    estimate's error against the true state, and with a disturbance the last estimate ``d``
    [Nm] beside the true model error there."""
    est = res.config.estimator
    if res.estimates is None:
        return None
    out = {"kind": est.kind, "disturbance": est.disturbance, "measure": est.measure,
           "delay_s": est.delay}  # fmt: skip
    K = len(res.estimates)
    out["final_estimate_error"] = (
        float(np.linalg.norm(res.estimates[-1] - res.X[K - 1])) if K else None
    )
    if res.disturbance_estimates is not None and K:
        out["final_disturbance"] = res.disturbance_estimates[-1].tolist()
        out["final_model_error"] = res.model_errors[-1].tolist()
    return out
