"""The QP backends' public names in one place (the modules that define them: the persistent
OSQP backend :mod:`arm_sqp.qp.osqp_backend`, the qpsolvers one
:mod:`arm_sqp.qp.qpsolvers_backend`, the registry :mod:`arm_sqp.qp.registry`, the result
:mod:`arm_sqp.qp.result`).  See :mod:`arm_sqp.qp` for the form of every QP and the two paths."""

from .base import QPBackend
from .osqp_backend import OSQPBackend
from .qpsolvers_backend import QpsolversBackend
from .registry import EXTRA_QP_SOLVERS, available_backends, make_backend
from .result import QP_STATUSES, QPResult

__all__ = [
    "EXTRA_QP_SOLVERS",
    "QP_STATUSES",
    "OSQPBackend",
    "QPBackend",
    "QPResult",
    "QpsolversBackend",
    "available_backends",
    "make_backend",
]
