"""arm_sqp: nonlinear MPC for fixed-base robot arms (Pinocchio, hand-written SQP, RTI)."""

from .dynamics import INTEGRATORS, Integrator, get_integrator
from .errors import ArmSQPError, InputError, ModelError, ProblemError, SolverError
from .estimation import EstimatorOptions
from .model import PACKAGED_URDF, Arm, ArmModel, LagrangianArm, load_robot, robot_names
from .mpc import (
    SCENARIOS,
    ClosedLoopConfig,
    ClosedLoopResult,
    Plant,
    RTIController,
    RTIOptions,
    run_closed_loop,
)
from .ocp import (
    OCP,
    OCP_NAMES,
    EEGoalWeights,
    FinalTimeCost,
    FramePositionCost,
    FrameVelocityCost,
    HalfSpace,
    InputCost,
    KeepOutSphere,
    StateCost,
    TerminalStateCost,
    ee_goal_ocp,
    make_ocp,
)
from .qp import available_backends, make_backend
from .sqp import SQPOptions, SQPResult, SQPSolver, Subproblem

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
    "EstimatorOptions",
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
