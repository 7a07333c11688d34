"""The hand-written SQP: solver, options, result, globalisation, elastic mode and the QP
subproblem it shares with the RTI controller."""

from .options import HESSIANS, SQPOptions
from .result import SQP_STATUSES, IterationLog, SQPResult
from .solver import SQPSolver, solve_ocp
from .subproblem import Subproblem

__all__ = [
    "HESSIANS",
    "SQP_STATUSES",
    "IterationLog",
    "SQPOptions",
    "SQPResult",
    "SQPSolver",
    "Subproblem",
    "solve_ocp",
]
