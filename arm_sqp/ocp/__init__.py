"""Optimal control problems: the :class:`OCP` data, its cost and constraint terms, the
report's presets and the end-effector goal problem, the multiple-shooting transcription (with
the terms' evaluation) and initial guesses."""

from .guess import GUESSES, initial_guess
from .presets import (
    OCP_NAMES,
    REPORT_PROBLEMS,
    EEGoalWeights,
    ee_goal_ocp,
    energy_time_ocp,
    make_ocp,
    min_time_ocp,
    terminal_constraint_ocp,
    terminal_penalty_ocp,
)
from .problem import OCP, REPORT_GOAL, REPORT_X0
from .terms import (
    ConstraintTerm,
    CostTerm,
    FinalTimeCost,
    FramePositionCost,
    FrameVelocityCost,
    HalfSpace,
    InputCost,
    JointBounds,
    KeepOutSphere,
    PathConstraint,
    StateCost,
    TermContext,
    TerminalConstraint,
    TerminalInequality,
    TerminalRegion,
    TerminalStateCost,
)
from .transcription import Linearization, MultipleShooting

__all__ = [
    "GUESSES",
    "OCP",
    "OCP_NAMES",
    "REPORT_GOAL",
    "REPORT_PROBLEMS",
    "REPORT_X0",
    "ConstraintTerm",
    "CostTerm",
    "EEGoalWeights",
    "FinalTimeCost",
    "FramePositionCost",
    "FrameVelocityCost",
    "HalfSpace",
    "InputCost",
    "JointBounds",
    "KeepOutSphere",
    "Linearization",
    "MultipleShooting",
    "PathConstraint",
    "StateCost",
    "TermContext",
    "TerminalConstraint",
    "TerminalInequality",
    "TerminalRegion",
    "TerminalStateCost",
    "ee_goal_ocp",
    "energy_time_ocp",
    "initial_guess",
    "make_ocp",
    "min_time_ocp",
    "terminal_constraint_ocp",
    "terminal_penalty_ocp",
]
