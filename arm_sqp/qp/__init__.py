"""QP backends with one interface and a fixed sparsity pattern; the Riccati path.

Every SQP subproblem (and every RTI step) has the form::

    min  0.5 x' P x + q' x     s.t.   A_eq x = b_eq,   lb <= x <= ub

with ``P`` given as its upper triangle.  The pattern of ``P`` and ``A_eq`` is fixed at
:meth:`QPBackend.setup`; later calls only :meth:`QPBackend.update` values.  Multipliers follow
one convention for every backend: ``P x + q + A_eq' y_eq + y_box = 0`` (``y_box > 0`` where an
upper bound is active, ``< 0`` at a lower bound).

Backends (:func:`make_backend`, by name from the registry :mod:`arm_sqp.qp.registry`; every
one answers with a :class:`QPResult`, whose ``status``, ``found`` and ``error`` mean the same
for each):

* ``"osqp"`` (default, :mod:`arm_sqp.qp.osqp_backend`) -- one persistent ``osqp.OSQP`` object,
  ADMM in growing chunks, each followed by an exact polish of the active set it suggests.
* any solver of ``qpsolvers`` by name (``piqp``, ``proxqp``, ``clarabel``, ``daqp``, ...;
  :mod:`arm_sqp.qp.qpsolvers_backend`) -- the whole problem handed over per solve, with tight
  default tolerances, then polished the same way.

Settings are dataclasses (:mod:`arm_sqp.qp.settings`), whose fields the backends also take as
keywords.

Two paths (``QPResult.path`` says which one solved each QP, ``fallback_reason`` why the
stage-wise path did not):

* **stage-wise** (``"riccati"``): when :meth:`QPBackend.setup` gets a
  :class:`~arm_sqp.qp.riccati.StageLayout` (multiple shooting, fixed or free final time; path
  rows with slacks at fixed final time) and a C
  compiler is there, the polish is the compiled Riccati recursion of :mod:`arm_sqp.qp.riccati`; a
  prepared factorisation or the warm start's active set then solves the QP without the
  backend at all.  For free time, when the warm start's active set does not solve it, the
  interior point of :mod:`arm_sqp.qp.stage_ipm` on the same Riccati finds the active set
  (``"ipm+riccati"``; ``"ipm"`` when a degenerate active set leaves the converged interior
  point unpolished) before ADMM would run (``stage_ipm`` setting).
* **general** (the backend's name, e.g. ``"osqp+riccati"`` when ADMM ran and the Riccati
  polished its active set, ``"osqp+band-lu"`` with the band-LU polish of
  :mod:`arm_sqp.qp.active_set`): any QP, and the fallback when the stage-wise path cannot be
  built (no compiler) or fails (reduced Hessian not positive definite,
  predicted active set wrong).  A numerical failure of the Riccati polish falls back to the
  band LU on the same active set.
"""

from .base import QPBackend
from .osqp_backend import OSQPBackend
from .qpsolvers_backend import QpsolversBackend
from .registry import (
    DEFAULT_BACKEND,
    EXTRA_QP_SOLVERS,
    BackendSpec,
    available_backends,
    backend_spec,
    make_backend,
    register_backend,
    registered_backends,
)
from .result import QP_STATUSES, QPResult
from .riccati import RiccatiSolver
from .settings import BackendSettings, OSQPSettings
from .stage_layout import StageLayout, stage_layout

__all__ = [
    "DEFAULT_BACKEND",
    "EXTRA_QP_SOLVERS",
    "QP_STATUSES",
    "BackendSettings",
    "BackendSpec",
    "OSQPBackend",
    "OSQPSettings",
    "QPBackend",
    "QPResult",
    "QpsolversBackend",
    "RiccatiSolver",
    "StageLayout",
    "available_backends",
    "backend_spec",
    "make_backend",
    "register_backend",
    "registered_backends",
    "stage_layout",
]
