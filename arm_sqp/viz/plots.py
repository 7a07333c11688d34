"""Matplotlib figures of arm trajectories: states and inputs, joint plane, end-effector plane.

Every function takes plain data and returns a :class:`matplotlib.figure.Figure` drawn on its
own Agg canvas: no pyplot state, no window, safe on a headless machine.  :func:`save` writes a
figure as PNG.

A *run* is anything with ``times (N+1,)`` [s], ``X (N+1, nx)`` and ``U (N, nu)``
(:class:`~arm_sqp.sqp.SQPResult` has them; :class:`Trajectory` wraps plain arrays).  Figures
take several labelled runs as a mapping ``{label: run}`` (a single run or a list of
:class:`Trajectory` is accepted too) and overlay them.  ``prediction`` draws further runs
dashed, e.g. a closed-loop run against its open-loop prediction: a prediction whose label is
also a run's label takes that run's colour.

Conventions: ``x = [q, dq]``, inputs are piecewise constant over each interval (drawn as
stairs).  The two-link arm moves in the world x-z plane, which the report calls the
end-effector "x-y plane": :func:`plot_ee_plane` uses ``plane="xz"`` by default.

The figures live in one module per concept, gathered here: :mod:`.plot_base` (runs, styles,
:func:`save`), :mod:`.plot_time` (states and inputs over time), :mod:`.plot_planes` (joint
plane, end-effector plane with a task's target and obstacles), :mod:`.plot_compare` (runs
against each other with a summary table).
"""

from __future__ import annotations

from .plot_base import DPI, Runs, Trajectory, TrajectoryLike, format_error, save
from .plot_compare import plot_comparison
from .plot_planes import plot_ee_plane, plot_joint_plane
from .plot_time import plot_states_inputs

__all__ = [
    "DPI",
    "Runs",
    "Trajectory",
    "TrajectoryLike",
    "format_error",
    "plot_comparison",
    "plot_ee_plane",
    "plot_joint_plane",
    "plot_states_inputs",
    "save",
]
