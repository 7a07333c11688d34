"""Model predictive control: the real-time-iteration controller (behind a state estimator
when asked), the separately simulated plant (arm_sqp's own or MuJoCo) with its disturbances,
the closed loop and its result."""

from .closed_loop import (
    APPLY_MODES,
    CONVERGE_RULES,
    SCENARIOS,
    STOP_ON,
    ClosedLoopConfig,
    build_controller,
    run_closed_loop,
)
from .goal_error import GOAL_ERRORS, goal_errors
from .offset_free import EstimatingController
from .plant import Plant
from .plant_mujoco import MuJoCoPlant
from .plant_options import PLANT_KINDS, PlantOptions, make_plant
from .result import ClosedLoopResult
from .rti import FeedbackResult, RTIController, RTIOptions, sample_multiple

__all__ = [
    "APPLY_MODES",
    "CONVERGE_RULES",
    "GOAL_ERRORS",
    "PLANT_KINDS",
    "SCENARIOS",
    "STOP_ON",
    "ClosedLoopConfig",
    "ClosedLoopResult",
    "EstimatingController",
    "FeedbackResult",
    "MuJoCoPlant",
    "Plant",
    "PlantOptions",
    "RTIController",
    "RTIOptions",
    "build_controller",
    "goal_errors",
    "make_plant",
    "run_closed_loop",
    "sample_multiple",
]
