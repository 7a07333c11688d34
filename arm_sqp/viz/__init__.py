"""Figures (matplotlib) and the Meshcat viewer.

The names below are loaded on first use, so that importing one module of this package (or
``arm_sqp``) does not import matplotlib or Meshcat with it.
"""

from __future__ import annotations

import importlib

_LAZY = {
    **dict.fromkeys(
        ("DPI", "Trajectory", "TrajectoryLike", "plot_comparison",
         "plot_ee_plane", "plot_joint_plane", "plot_states_inputs", "save"),
        "plots",
    ),
    **dict.fromkeys(
        ("PREDICTION_LABEL", "approach_time", "closed_loop_prediction", "plot_approach",
         "plot_closed_loop", "plot_convergence", "plot_scenarios"),
        "plots_closed_loop",
    ),
    **dict.fromkeys(("ArmViewer", "visual_models", "write_html"), "viewer"),
    **dict.fromkeys(("TaskGeometry", "plane_section"), "task_geometry"),
}  # fmt: skip

__all__ = sorted(_LAZY)


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
