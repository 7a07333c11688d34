"""QP backends (persistent OSQP, any qpsolvers solver), the active-set polish and the
stage-wise (Riccati) path."""

from .backends import OSQPBackend, QpsolversBackend, available_backends, make_backend
from .base import QP_STATUSES, QPBackend, QPResult
from .riccati import RiccatiSolver
from .stage_layout import StageLayout, stage_layout

__all__ = [
    "QP_STATUSES",
    "OSQPBackend",
    "QPBackend",
    "QPResult",
    "QpsolversBackend",
    "RiccatiSolver",
    "StageLayout",
    "available_backends",
    "make_backend",
    "stage_layout",
]
