"""Optimal control problems: the :class:`OCP` data, the report's presets, the multiple-shooting
transcription and initial guesses."""

from .guess import GUESSES, initial_guess
from .presets import (
    OCP_NAMES,
    REPORT_PROBLEMS,
    energy_time_ocp,
    make_ocp,
    min_time_ocp,
    terminal_constraint_ocp,
    terminal_penalty_ocp,
)
from .problem import OCP, REPORT_GOAL, REPORT_X0
from .transcription import Linearization, MultipleShooting

__all__ = [
    "GUESSES",
    "OCP",
    "OCP_NAMES",
    "REPORT_GOAL",
    "REPORT_PROBLEMS",
    "REPORT_X0",
    "Linearization",
    "MultipleShooting",
    "energy_time_ocp",
    "initial_guess",
    "make_ocp",
    "min_time_ocp",
    "terminal_constraint_ocp",
    "terminal_penalty_ocp",
]
