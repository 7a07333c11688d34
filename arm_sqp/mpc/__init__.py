"""Model predictive control: the real-time-iteration controller (and behind a state
estimator), the separately simulated plant, the closed loop and its result."""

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
from .result import ClosedLoopResult
from .rti import FeedbackResult, RTIController, RTIOptions, sample_multiple

__all__ = [
    "APPLY_MODES",
    "CONVERGE_RULES",
    "GOAL_ERRORS",
    "SCENARIOS",
    "STOP_ON",
    "ClosedLoopConfig",
    "ClosedLoopResult",
    "EstimatingController",
    "FeedbackResult",
    "Plant",
    "RTIController",
    "RTIOptions",
    "build_controller",
    "goal_errors",
    "run_closed_loop",
    "sample_multiple",
]
