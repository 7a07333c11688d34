"""EstimatorOptions: the state estimator, the disturbance model, the measurement model and the
computation delay of a closed loop, as plain frozen data (``ClosedLoopConfig.estimator``).

The defaults are the report's setting: no estimator (the controller sees the measured state),
no disturbance model, the full state measured, no delay.  The covariances are per sample
(discrete time, the sampling time ``T``) and diagonal unless given as matrices.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..model.base import as_float_array, as_scalar

ESTIMATORS = ("none", "ekf")
"""``none``: the measurement is the state; ``ekf``: the extended Kalman filter."""
DISTURBANCES = ("none", "input")
"""``none``: no disturbance model; ``input``: a constant torque offset per joint (``d+ = d``)."""
MEASUREMENTS = ("state", "position", "velocity")
"""Named measurement models; a comma list of state components (``q1,q2,dq1``) is one too."""
DELAY_MEASURED = "measured"
D_STD_DEFAULTS = (1e-4, 1e-3)
"""``d_std`` when it is None: with every velocity measured, and without."""
"""``delay="measured"``: the input arrives after the measured feedback time of the sample."""


def _choice(value, choices: tuple, name: str) -> None:
    if not isinstance(value, str) or value not in choices:
        raise InputError(f"unknown {name} {value!r}; choose one of {', '.join(choices)}")


def _matrix(value, name: str) -> tuple | None:
    """``value`` (None, a vector of variances or a square matrix) as nested tuples, after a
    finiteness and shape check (its size is checked against the model when the filter is
    built)."""
    if value is None:
        return None
    arr = as_float_array(value, name)
    if arr.ndim not in (1, 2) or arr.size == 0 or (arr.ndim == 2 and arr.shape[0] != arr.shape[1]):
        raise InputError(
            f"{name} must be a vector of variances or a square matrix, got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name} must be finite, got {arr.tolist()}")
    positive_definite(np.diag(arr) if arr.ndim == 1 else arr, name)
    return tuple(arr.tolist()) if arr.ndim == 1 else tuple(tuple(r) for r in arr.tolist())


def positive_definite(S: np.ndarray, name: str) -> np.ndarray:
    """``S`` after checking that it is symmetric (to 1e-12 relative) and positive definite
    (a Cholesky factor exists); an :class:`InputError` naming ``name`` and the smallest
    eigenvalue otherwise."""
    S = np.asarray(S, dtype=float)
    scale = max(1.0, float(np.max(np.abs(S)))) if S.size else 1.0
    if not np.allclose(S, S.T, rtol=0.0, atol=1e-12 * scale):
        raise InputError(f"{name} must be symmetric, got {S.tolist()}")
    try:
        np.linalg.cholesky(S)
    except np.linalg.LinAlgError:
        low = float(np.linalg.eigvalsh(0.5 * (S + S.T)).min())
        raise InputError(
            f"{name} must be positive definite (a covariance the filter can invert); its "
            f"smallest eigenvalue is {low:.3g}"
        ) from None
    return S


@dataclass(frozen=True)
class EstimatorOptions:
    """The estimator of a closed loop and what it assumes (``ClosedLoopConfig.estimator``).

    Attributes
    ----------
    kind : {"none", "ekf"}
        ``none`` (default): the controller gets the measured state itself; ``ekf``: the
        extended Kalman filter on the controller's discretised model
        (:class:`~arm_sqp.estimation.ekf.ExtendedKalmanFilter`).
    disturbance : {"none", "input"}
        ``input``: the model is augmented by a constant torque offset ``d`` [Nm] per joint,
        ``B ddq + C dq + G = u + d``, ``d+ = d``, estimated by the filter and used by the
        controller (offset-free MPC, ``docs/estimation.md``).  Needs ``kind="ekf"``.
    measure : str
        What the sensor gives: ``state`` (default, ``[q, dq]``), ``position`` (joint encoders:
        ``q``; the velocities are estimated), ``velocity``, or a comma list of state
        components ``q1,...,qn,dq1,...,dqn`` (1-based, e.g. ``"q1,q2"``).  Anything but
        ``state`` needs ``kind="ekf"``; a model from which the state or the disturbance is not
        detectable is refused when the loop is built.
    delay : float or "measured"
        Computation delay [s]: the input computed from the measurement at ``t_k`` reaches the
        plant at ``t_k + delay`` (until then the previous input is held), and the controller
        starts its plan from the state predicted over the delay.  ``0`` (default): no delay;
        ``"measured"``: the measured feedback time of the sample (the prediction uses the
        previous sample's).  At most less than the sampling time.
    q_std : float
        Process noise of the positions: standard deviation per sample [rad or m] (1e-5).
    dq_std : float
        Process noise of the velocities per sample [rad/s or m/s] (1e-4).
    d_std : float or None
        Random walk of the disturbance per sample, as a fraction of each joint's effort limit
        (1 Nm where unlimited).  ``None`` (default): 1e-4 (0.1 Nm on the report's 1000 Nm
        joints) when every velocity is measured, 1e-3 when not: then the velocities come from
        the model, and its error while the arm moves (an inertia error times the
        acceleration) must pass into ``d`` faster (:data:`D_STD_DEFAULTS`, measured in
        ``docs/estimation.md``).
    r_std : float or None
        Measurement noise standard deviation [rad, rad/s]; ``None`` (default): the loop's
        ``noise_std`` (1e-3), also in the noise-free scenarios.
    x0_std : float
        Initial state uncertainty [rad, rad/s] around the configured start ``x0`` (1e-3).
    d0_std : float
        Initial disturbance uncertainty around 0, as a fraction of the effort limit (0.1).
    process_cov : vector or matrix, optional
        The process noise covariance per sample, ``(nx + nd)`` variances or a full
        ``(nx + nd, nx + nd)`` matrix; replaces ``q_std``, ``dq_std`` and ``d_std``.
    measurement_cov : vector or matrix, optional
        The measurement noise covariance, ``ny`` variances or a ``(ny, ny)`` matrix; replaces
        ``r_std``.

    Every standard deviation must be positive and every covariance symmetric positive
    definite (an :class:`~arm_sqp.errors.InputError` otherwise).
    """

    kind: str = "none"
    disturbance: str = "none"
    measure: str = "state"
    delay: float | str = 0.0
    q_std: float = 1e-5
    dq_std: float = 1e-4
    d_std: float | None = None
    r_std: float | None = None
    x0_std: float = 1e-3
    d0_std: float = 0.1
    process_cov: tuple | None = None
    measurement_cov: tuple | None = None

    def __post_init__(self) -> None:
        setv = object.__setattr__
        _choice(self.kind, ESTIMATORS, "estimator")
        _choice(self.disturbance, DISTURBANCES, "disturbance model")
        if not isinstance(self.measure, str) or not self.measure.strip():
            raise InputError(f"measure must be a text, got {self.measure!r:.80}")
        setv(self, "measure", self.measure.replace(" ", ""))
        if self.measure not in MEASUREMENTS:
            parse_components(self.measure, None)  # the names' form; their range at build
        if self.delay != DELAY_MEASURED:
            if isinstance(self.delay, str):
                raise InputError(
                    f"delay must be a time [s] >= 0 or {DELAY_MEASURED!r}, got {self.delay!r}"
                )
            setv(self, "delay", as_scalar(self.delay, "delay [s]", finite=False))
            if not (np.isfinite(self.delay) and self.delay >= 0):
                raise InputError(f"delay must be a time [s] >= 0, got {self.delay:g}")
        stds = ["q_std", "dq_std", "x0_std", "d0_std"]
        stds += [k for k in ("d_std", "r_std") if getattr(self, k) is not None]
        for key in stds:
            value = as_scalar(getattr(self, key), key, finite=False)
            if not (np.isfinite(value) and value > 0):
                raise InputError(
                    f"estimator {key} must be a positive standard deviation (a zero one makes "
                    f"a covariance singular), got {value:g}"
                )
            setv(self, key, value)
        setv(self, "process_cov", _matrix(self.process_cov, "process_cov"))
        setv(self, "measurement_cov", _matrix(self.measurement_cov, "measurement_cov"))
        if self.kind == "none":
            needs = [
                f"{key}={getattr(self, key)!r}"
                for key, default in (("disturbance", "none"), ("measure", "state"))
                if getattr(self, key) != default
            ]
            if needs:
                raise InputError(
                    f"{' and '.join(needs)} {'need' if len(needs) > 1 else 'needs'} an "
                    "estimator (kind='ekf', --estimator ekf): without one the controller "
                    "takes the measurement as the whole state"
                )

    @property
    def active(self) -> bool:
        """Whether the loop needs the estimating controller (an estimator or a delay)."""
        return self.kind != "none" or self.delay != 0.0

    def disturbance_size(self, nq: int) -> int:
        """Disturbance states of an arm with ``nq`` joints (``nq`` for ``input``, else 0)."""
        return nq if self.disturbance == "input" else 0


def component_names(nq: int) -> tuple[str, ...]:
    """The state components' names ``q1 .. qn, dq1 .. dqn`` (1-based, as the report's)."""
    return tuple(f"q{i + 1}" for i in range(nq)) + tuple(f"dq{i + 1}" for i in range(nq))


def parse_components(text: str, nq: int | None) -> np.ndarray:
    """The state indices of a comma list of components (``"q1,dq2"``), sorted and unique;
    with ``nq`` None only the form is checked."""
    parts = [p for p in text.split(",") if p]
    out = []
    for p in parts:
        head = "dq" if p.startswith("dq") else "q" if p.startswith("q") else ""
        tail = p[len(head) :]
        if not head or not tail.isdigit() or int(tail) < 1:
            raise InputError(
                f"unknown measurement {text!r}; choose one of {', '.join(MEASUREMENTS)} or "
                "list state components like q1,q2,dq1 (1-based)"
            )
        i = int(tail) - 1
        if nq is not None and i >= nq:
            raise InputError(
                f"measurement {text!r} names {p}, but the arm has {nq} joints (q1..q{nq})"
            )
        out.append(i + (nq if head == "dq" and nq is not None else 0))
    if len(set(parts)) != len(parts):
        raise InputError(f"measurement {text!r} names a component twice")
    return np.array(sorted(out), dtype=np.intp)


def measured_indices(measure: str, nq: int) -> np.ndarray:
    """The state indices the sensor returns under ``measure`` (see
    :attr:`EstimatorOptions.measure`)."""
    if measure == "state":
        return np.arange(2 * nq)
    if measure == "position":
        return np.arange(nq)
    if measure == "velocity":
        return np.arange(nq, 2 * nq)
    return parse_components(measure, nq)


def covariances(
    opts: EstimatorOptions, nq: int, ny: int, effort: np.ndarray, noise_std: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(W, V, P0)``: the process noise covariance per sample, the measurement noise
    covariance and the initial covariance of ``[q, dq, d]``, checked positive definite.

    ``effort`` (nq,) [Nm] scales the disturbance's standard deviations (1 where not finite);
    ``noise_std`` is the loop's, the measurement's default standard deviation.
    """
    nd = opts.disturbance_size(nq)
    n = 2 * nq + nd
    scale = np.where(np.isfinite(effort) & (effort > 0), effort, 1.0)[:nd]
    if opts.process_cov is None:
        d_std = opts.d_std
        if d_std is None:
            velocities = set(range(nq, 2 * nq)) <= set(measured_indices(opts.measure, nq).tolist())
            d_std = D_STD_DEFAULTS[0] if velocities else D_STD_DEFAULTS[1]
        std = np.concatenate([np.full(nq, opts.q_std), np.full(nq, opts.dq_std),
                              d_std * scale])  # fmt: skip
        W = np.diag(std**2)
    else:
        W = _sized(opts.process_cov, n, "process_cov", "nx + nd")
    if opts.measurement_cov is None:
        r = noise_std if opts.r_std is None else opts.r_std
        if not r > 0:
            raise InputError(
                f"the measurement noise std is {r:g}: set r_std (--measurement-std) to a "
                "positive value (a zero one makes the measurement covariance singular)"
            )
        V = np.eye(ny) * r**2
    else:
        V = _sized(opts.measurement_cov, ny, "measurement_cov", "measured components")
    p0 = np.concatenate([np.full(2 * nq, opts.x0_std), opts.d0_std * scale])
    return (positive_definite(W, "process_cov"), positive_definite(V, "measurement_cov"),
            np.diag(p0**2))  # fmt: skip


def _sized(value: tuple, n: int, name: str, what: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    S = np.diag(arr) if arr.ndim == 1 else arr
    if S.shape != (n, n):
        raise InputError(f"{name} has size {S.shape[0]}, but this loop's filter has {n} ({what})")
    return S
