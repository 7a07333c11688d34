"""arm_sqp: nonlinear MPC for fixed-base robot arms (Pinocchio, hand-written SQP, RTI)."""

from .arm import PACKAGED_URDF, Arm
from .errors import ArmSQPError, InputError, ModelError, ProblemError, SolverError
from .lagrangian import LagrangianArm
from .model import ArmModel

__version__ = "0.1.0"

__all__ = [
    "PACKAGED_URDF",
    "Arm",
    "ArmModel",
    "ArmSQPError",
    "InputError",
    "LagrangianArm",
    "ModelError",
    "ProblemError",
    "SolverError",
    "__version__",
]
