"""The extended Kalman filter on the controller's discretised model, split like the RTI into
a preparation (before the measurement) and an update (when it arrives).

State ``xi = [x, d]`` (``d``: the input disturbance, absent without one), model between two
measurements the controller's integrator step over the inputs that acted
(:func:`~arm_sqp.estimation.propagation.propagate`), ``d+ = d``, and the measurement
``y = xi[idx] + v`` (a selection of the state: all of it, the positions, ...).  With
``A = d xi+ / d xi`` over the stretch, ``W`` the process and ``V`` the measurement noise
covariance::

    prior       xi- = f(xi),  P- = A P A' + W
    gain        K = P- C' (C P- C' + V)^-1                     (known before y arrives)
    posterior   xi = xi- + K (y - C xi-),
                P = (I - K C) P- (I - K C)' + K V K'           (Joseph form: stays PSD)

Everything but the posterior mean depends on the inputs only, so
:meth:`ExtendedKalmanFilter.predict` computes it before the measurement, and
:meth:`ExtendedKalmanFilter.update` is one product: ``a + M (y - C xi-)``.  What it returns is
the controller's start: with a computation delay ``tau`` the state predicted over it,
linearised at the prior (``x(t + tau) = g(xi) ~ g(xi-) + G K e``: ``a = g(xi-)``, ``M = G K``;
the error is second order in the correction ``K e``).  Without a delay ``a`` is the prior and
``M = K``.  ``predict`` first *commits* the pending update (the posterior at the measurement
time), then propagates it.

:class:`MeasurementPassThrough` is the same interface without a filter (the report's loop:
the measurement is the state), for a delay without an estimator.
"""

from __future__ import annotations

import numpy as np

from ..dynamics.kernels import StepKernel
from .propagation import propagate


class ExtendedKalmanFilter:
    """The EKF of the module docstring.

    Parameters
    ----------
    kernel : StepKernel
        The controller's step kernel (the OCP's integrator and model).
    idx : int array (ny,)
        Measured components of the state ``x`` (the sensor returns the whole state; the filter
        reads these).
    W : (n, n)
        Process noise covariance per ``sample_time`` (``n = nx + nd``), scaled with the length
        of each predicted stretch.
    V : (ny, ny)
        Measurement noise covariance.
    P0 : (n, n)
        Covariance of the prior at the first measurement.
    x_prior : (nx,)
        Mean of the prior state at the first measurement (the disturbance's is 0).
    nd : int
        Disturbance size (0 or ``nu``).
    sample_time : float
        [s], the length ``W`` belongs to.
    """

    def __init__(self, kernel: StepKernel, idx, W, V, P0, x_prior, nd: int, sample_time: float):
        self.kernel, self.nx, self.nd = kernel, kernel.nx, int(nd)
        self.n = self.nx + self.nd
        self.idx = np.asarray(idx, dtype=np.intp)
        self._all = self.idx.size == self.nx and np.array_equal(self.idx, np.arange(self.nx))
        self.C = np.eye(self.n)[self.idx]
        self.W, self.V, self.T = np.asarray(W, float), np.asarray(V, float), float(sample_time)
        self._P0 = np.asarray(P0, float)
        self._x0 = np.asarray(x_prior, float).copy()
        self.reset()

    def reset(self) -> None:
        """Back to the prior of the first measurement."""
        self.xi_prior = np.concatenate([self._x0, np.zeros(self.nd)])
        self.P_prior = self._P0.copy()
        self.xi, self.P = self.xi_prior.copy(), self.P_prior.copy()
        self._e: np.ndarray | None = None
        self._gain()
        self._a, self._M = self.xi_prior.copy(), self.K.copy()

    # -- the two phases ---------------------------------------------------------------------
    def update(self, y: np.ndarray) -> np.ndarray:
        """The controller's start ``[x, d]`` from the measurement ``y`` (the sensor's whole
        state; the filter reads its measured components).  Hot path: one product.  Not
        finite: the result is not either (the controller falls back), and the pending update
        is skipped."""
        e = (y if self._all else y[self.idx]) - self._y_prior
        self._e = e
        out = self._M @ e
        out += self._a
        return out

    def predict(self, U, durations, U_delay=None, durations_delay=None) -> None:
        """Commit the pending update, then prepare the next one: the prior after the pieces
        ``(U, durations)`` (the inputs sent, without ``d``), its covariance, the gain, the
        posterior covariance, and the start map over the delay pieces ``(U_delay,
        durations_delay)`` (none: no delay)."""
        self.commit()
        x, d = self.xi[: self.nx], (self.xi[self.nx :] if self.nd else None)
        x_new, A_x, A_d = propagate(self.kernel, x, d, U, durations)
        A = self._augmented(A_x, A_d)
        self.xi_prior = np.concatenate([x_new, self.xi[self.nx :]])
        self.P_prior = A @ self.P @ A.T + self.W * (float(np.sum(durations)) / self.T)
        self._gain()
        self._delay_map(U_delay, durations_delay)

    def commit(self) -> None:
        """The posterior at the last measurement (mean and covariance); nothing pending after
        it.  A non-finite measurement is skipped (the posterior is the prior)."""
        e = self._e
        self._e = None
        if e is None:
            return
        if np.all(np.isfinite(e)):
            self.xi = self.xi_prior + self.K @ e
            self.P = self.P_post
        else:
            self.xi, self.P = self.xi_prior.copy(), self.P_prior.copy()

    # -- pieces -----------------------------------------------------------------------------
    def _augmented(self, A_x: np.ndarray, A_d: np.ndarray) -> np.ndarray:
        if not self.nd:
            return A_x
        A = np.eye(self.n)
        A[: self.nx, : self.nx] = A_x
        A[: self.nx, self.nx :] = A_d
        return A

    def _gain(self) -> None:
        P, C, V = self.P_prior, self.C, self.V
        PC = P[:, self.idx]  # P C'
        S = PC[self.idx] + V  # C P C' + V
        S = 0.5 * (S + S.T)
        self.K = np.linalg.solve(S, PC.T).T
        IKC = np.eye(self.n) - self.K @ C
        P_post = IKC @ P @ IKC.T + self.K @ V @ self.K.T
        self.P_post = 0.5 * (P_post + P_post.T)
        self._y_prior = self.xi_prior[self.idx].copy()

    def _delay_map(self, U_delay, durations_delay) -> None:
        if durations_delay is None or np.size(durations_delay) == 0:
            self._a, self._M = self.xi_prior.copy(), self.K.copy()
            return
        x, d = self.xi_prior[: self.nx], (self.xi_prior[self.nx :] if self.nd else None)
        x_tau, G_x, G_d = propagate(self.kernel, x, d, U_delay, durations_delay)
        G = self._augmented(G_x, G_d)
        self._a = np.concatenate([x_tau, self.xi_prior[self.nx :]])
        self._M = G @ self.K

    @property
    def estimate(self) -> np.ndarray:
        """The state part of the last committed posterior."""
        return self.xi[: self.nx]

    @property
    def disturbance(self) -> np.ndarray:
        """The disturbance part of the last committed posterior (empty without one)."""
        return self.xi[self.nx :]


class MeasurementPassThrough:
    """No filter: the measurement is the state (the report's loop), with the same interface as
    :class:`ExtendedKalmanFilter` for a computation delay: :meth:`update` returns the state
    predicted over the delay, linearised at the previous measurement propagated."""

    nd = 0

    def __init__(self, kernel: StepKernel, x_prior) -> None:
        self.kernel, self.nx = kernel, kernel.nx
        self._x0 = np.asarray(x_prior, float).copy()
        self.reset()

    def reset(self) -> None:
        self.xi_prior = self._x0.copy()
        self.xi = self.xi_prior.copy()
        self._e = None
        self._a, self._M = self.xi_prior.copy(), np.eye(self.nx)

    def update(self, y: np.ndarray) -> np.ndarray:
        e = y - self.xi_prior
        self._e = e
        return self._a + self._M @ e

    def predict(self, U, durations, U_delay=None, durations_delay=None) -> None:
        self.commit()
        self.xi_prior = propagate(self.kernel, self.xi, None, U, durations)[0]
        if durations_delay is None or np.size(durations_delay) == 0:
            self._a, self._M = self.xi_prior.copy(), np.eye(self.nx)
            return
        x_tau, G_x, _ = propagate(self.kernel, self.xi_prior, None, U_delay, durations_delay)
        self._a, self._M = x_tau, G_x

    def commit(self) -> None:
        e, self._e = self._e, None
        if e is not None and np.all(np.isfinite(e)):
            self.xi = self.xi_prior + e
        elif e is not None:
            self.xi = self.xi_prior.copy()

    @property
    def estimate(self) -> np.ndarray:
        return self.xi

    @property
    def disturbance(self) -> np.ndarray:
        return self.xi[:0]
