"""State estimation for the closed loop: the options, the extended Kalman filter on the
controller's discretised model (with an input disturbance for offset-free MPC), the
detectability check of a measurement model, the true model error."""

from .detectability import check_detectable, undetectable_modes
from .ekf import ExtendedKalmanFilter, MeasurementPassThrough
from .model_error import input_model_error
from .options import (
    DELAY_MEASURED,
    DISTURBANCES,
    ESTIMATORS,
    MEASUREMENTS,
    EstimatorOptions,
    component_names,
    covariances,
    measured_indices,
)
from .propagation import pieces, propagate

__all__ = [
    "DELAY_MEASURED",
    "DISTURBANCES",
    "ESTIMATORS",
    "MEASUREMENTS",
    "EstimatorOptions",
    "ExtendedKalmanFilter",
    "MeasurementPassThrough",
    "check_detectable",
    "component_names",
    "covariances",
    "input_model_error",
    "measured_indices",
    "pieces",
    "propagate",
    "undetectable_modes",
]
