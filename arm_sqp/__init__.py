"""arm_sqp: nonlinear MPC for fixed-base robot arms (Pinocchio, hand-written SQP, RTI)."""

from .arm import PACKAGED_URDF, Arm
from .closed_loop import SCENARIOS, ClosedLoopConfig, ClosedLoopResult, run_closed_loop
from .errors import ArmSQPError, InputError, ModelError, ProblemError, SolverError
from .integrators import INTEGRATORS, Integrator, get_integrator
from .lagrangian import LagrangianArm
from .model import ArmModel
from .ocp import OCP, OCP_NAMES, EEGoalWeights, ee_goal_ocp, make_ocp
from .plant import Plant
from .qp import available_backends, make_backend
from .robots import load_robot, robot_names
from .rti import RTIController, RTIOptions
from .sqp import SQPOptions, SQPResult, SQPSolver
from .subproblem import Subproblem
from .terms import (
    FinalTimeCost,
    FramePositionCost,
    FrameVelocityCost,
    HalfSpace,
    InputCost,
    KeepOutSphere,
    StateCost,
    TerminalStateCost,
)

__version__ = "0.1.0"

__all__ = [
    "INTEGRATORS",
    "OCP",
    "OCP_NAMES",
    "PACKAGED_URDF",
    "SCENARIOS",
    "Arm",
    "ArmModel",
    "ArmSQPError",
    "ClosedLoopConfig",
    "ClosedLoopResult",
    "EEGoalWeights",
    "FinalTimeCost",
    "FramePositionCost",
    "FrameVelocityCost",
    "HalfSpace",
    "InputCost",
    "KeepOutSphere",
    "InputError",
    "Integrator",
    "LagrangianArm",
    "ModelError",
    "Plant",
    "ProblemError",
    "RTIController",
    "RTIOptions",
    "SQPOptions",
    "SQPResult",
    "SQPSolver",
    "SolverError",
    "StateCost",
    "Subproblem",
    "TerminalStateCost",
    "__version__",
    "available_backends",
    "ee_goal_ocp",
    "get_integrator",
    "load_robot",
    "make_backend",
    "make_ocp",
    "robot_names",
    "run_closed_loop",
]
