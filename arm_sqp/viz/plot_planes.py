"""Planes of a run: two joint positions against each other, and the end-effector path in a
world plane with the arm drawn at the start and the goal, and a task's target, obstacles and
floor (:class:`~arm_sqp.viz.task_geometry.TaskGeometry`)."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..errors import InputError
from .plot_base import (
    Runs,
    _colors,
    _goal_q,
    _line_styles,
    _new_figure,
    _nq,
    _prediction_label,
    _runs,
    _style,
    _units,
)
from .task_geometry import TaskGeometry, plane_section

_PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


_START_STYLE = dict(marker="o", markersize=8, markerfacecolor="white", markeredgecolor="black",
                    markeredgewidth=1.8, linestyle="none", zorder=6)  # fmt: skip


_GOAL_STYLE = dict(marker="*", markersize=15, markerfacecolor="gold", markeredgecolor="black",
                   markeredgewidth=1.0, linestyle="none", zorder=6)  # fmt: skip


_TARGET_STYLE = dict(marker="P", markersize=13, markerfacecolor="#cc33cc", markeredgecolor="black",
                     markeredgewidth=1.0, linestyle="none", zorder=7)  # fmt: skip


_OBSTACLE_STYLE = dict(facecolor="#d62728", edgecolor="#8b0000", alpha=0.28, hatch="//",
                       linewidth=1.5, zorder=1)  # fmt: skip


_FLOOR_STYLE = dict(color="#8b5a2b", linewidth=2.5, zorder=1)


# -- planes -----------------------------------------------------------------------------------
def _draw_joint_plane(ax: Axes, runs, preds, model, goal, joints: tuple[int, int]) -> None:
    nq = _nq(runs, model)
    i, j = joints
    if not (0 <= i < nq and 0 <= j < nq and i != j):
        raise InputError(f"joints must be two different indices below nq = {nq}, got {joints}")
    units = _units(model, nq)
    names = list(getattr(model, "joint_names", [])) if model is not None else []
    run_colors, pred_colors = _colors(runs, preds)
    labels = {label for label, _ in runs}
    styles = _line_styles(len(runs))
    for (label, run), color, (ls, w) in zip(runs, run_colors, styles, strict=True):
        X = np.asarray(run.X)
        ax.plot(X[:, i], X[:, j], color=color, ls=ls, lw=w, label=label, zorder=3)
    for (label, run), color in zip(preds, pred_colors, strict=True):
        X = np.asarray(run.X)
        ax.plot(X[:, i], X[:, j], color=color, lw=1.4, ls="--",
                label=_prediction_label(label, labels), zorder=2)  # fmt: skip
    starts = np.unique(np.array([np.asarray(r.X)[0, [i, j]] for _, r in runs]), axis=0)
    ax.plot(starts[:, 0], starts[:, 1], label="start", **_START_STYLE)
    qg = _goal_q(goal, nq)
    if qg is not None:
        ax.plot(qg[i], qg[j], label="goal", **_GOAL_STYLE)

    def axis_label(k: int) -> str:
        text = rf"$q_{{{k + 1}}}$ [{units[k][0]}]"
        if nq > 2:
            name = f"{names[k]}, " if k < len(names) else ""
            text += f" ({name}joint {k + 1} of {nq})"
        return text

    ax.set_xlabel(axis_label(i))
    ax.set_ylabel(axis_label(j))
    heading = f"Joint plane $q_{{{i + 1}}}$-$q_{{{j + 1}}}$"
    if nq > 2:
        heading += f" (joints {i + 1}, {j + 1} of {nq})"
    ax.set_title(heading, fontsize=11)
    _style(ax)


def plot_joint_plane(
    results: Runs,
    model=None,
    *,
    goal=None,
    prediction: Runs | None = None,
    joints: tuple[int, int] = (0, 1),
    title: str | None = None,
) -> Figure:
    """Trajectories in the plane of two joint positions (default ``q1``-``q2``).

    Parameters
    ----------
    results : {label: run} or run(s)
    model : ArmModel, optional
        Joint names and units; without it ``nq = nx / 2`` and units are rad.
    goal : array (nq,) or (nx,), optional
        Goal configuration, marked with a star; each run's start is marked with a circle.
    prediction : {label: run} or run(s), optional
        Drawn dashed.
    joints : (int, int)
        Zero-based indices of the joints on the horizontal and vertical axes; for arms with
        more than two joints the axis labels say which joints of how many are shown.
    title : str, optional
    """
    runs, preds = _runs(results), _runs(prediction)
    if not runs:
        raise InputError("plot_joint_plane needs at least one run")
    fig = _new_figure((6.8, 5.6))
    ax = fig.add_subplot()
    _draw_joint_plane(ax, runs, preds, model, goal, joints)
    ax.legend(fontsize=9, loc="best")
    if title:
        fig.suptitle(title, fontsize=12)
    return fig


def _auto_plane(runs, model) -> str:
    """The world plane in which the end-effector paths spread most."""
    nq = model.nq
    P = np.vstack([np.asarray(model.end_effector(np.asarray(r.X)[:, :nq])) for _, r in runs])
    pts = np.vstack([P, model.skeleton_points(np.asarray(runs[0][1].X)[0, :nq])])
    a, b = sorted(np.argsort(np.ptp(pts, axis=0))[-2:])
    return "xyz"[a] + "xyz"[b]


def _draw_task(ax: Axes, geometry: TaskGeometry | None, plane: str) -> None:
    """The end-effector target (magenta cross), keep-out spheres (red hatched discs: their
    outline seen along the third axis) and half-spaces whose normal lies in ``plane`` (their
    boundary, brown, hatched on the forbidden side) on an end-effector plane; the view keeps
    what was drawn before, the spheres, the target and the nearest stretch of each boundary."""
    if geometry is None or geometry.empty:
        return
    from matplotlib.patches import Circle

    section = plane_section(geometry, plane)
    for k, (center, radius) in enumerate(section["circles"]):
        ax.add_patch(Circle(tuple(center), radius, label="obstacle" if k == 0 else None,
                            **_OBSTACLE_STYLE))  # fmt: skip
    if section["target"] is not None:
        tx, ty = section["target"]
        ax.plot(tx, ty, label="end-effector target", **_TARGET_STYLE)
    if not section["lines"]:
        return
    ax.autoscale_view()
    span = max(np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim())) or 1.0
    band = 0.04 * span  # depth of the hatched band on the forbidden side [m]
    hatch = dict(facecolor="none", edgecolor=_FLOOR_STYLE["color"], hatch="//", linewidth=0)
    for k, (n, off) in enumerate(section["lines"]):
        unit = n / float(np.linalg.norm(n))
        level = off / float(np.linalg.norm(n))  # unit' p = level on the boundary
        foot = level * unit
        name = "floor" if plane[1] == "z" and np.allclose(unit, (0.0, 1.0)) else "half-space"
        ax.axline(tuple(foot), tuple(foot + np.array([-unit[1], unit[0]])),
                  label=name if k == 0 else None, **_FLOOR_STYLE)  # fmt: skip
        if abs(unit[0]) < 1e-12:  # horizontal boundary: the forbidden side below or above
            side = np.sign(unit[1])
            ax.axhspan(foot[1] - side * band, foot[1], zorder=1, **hatch)
        elif abs(unit[1]) < 1e-12:
            side = np.sign(unit[0])
            ax.axvspan(foot[0] - side * band, foot[0], zorder=1, **hatch)
        else:  # tilted: keep the boundary's nearest point in view
            centre = np.array([np.mean(ax.get_xlim()), np.mean(ax.get_ylim())])
            ax.update_datalim([centre + (level - unit @ centre) * unit])
    ax.autoscale_view()


def _draw_ee_plane(
    ax: Axes, runs, preds, model, plane: str, goal, draw_arm: bool, geometry=None
) -> None:
    if plane == "auto":
        plane = _auto_plane(runs, model)
    if plane not in _PLANES:
        raise InputError(f"plane must be auto or one of {', '.join(_PLANES)}, got {plane!r}")
    a, b = _PLANES[plane]
    nq = model.nq
    run_colors, pred_colors = _colors(runs, preds)
    labels = {label for label, _ in runs}
    q_start = np.asarray(runs[0][1].X)[0, :nq]
    qg = _goal_q(goal, nq)
    q_end = qg if qg is not None else np.asarray(runs[0][1].X)[-1, :nq]
    if draw_arm:
        for q, shade, lab in ((q_start, "0.6", "arm at start"), (q_end, "0.2", "arm at goal")):
            pts = model.skeleton_points(q)
            ax.plot(pts[:, a], pts[:, b], color=shade, lw=4.0, solid_capstyle="round",
                    marker="o", markersize=6, markerfacecolor="white", markeredgecolor=shade,
                    alpha=0.85, label=lab, zorder=2)  # fmt: skip
        base = model.skeleton_points(q_start)[0]
        ax.plot(base[a], base[b], marker="s", markersize=9, color="0.1", linestyle="none",
                zorder=5)  # fmt: skip
    styles = _line_styles(len(runs))
    for (label, run), color, (ls, w) in zip(runs, run_colors, styles, strict=True):
        P = np.asarray(model.end_effector(np.asarray(run.X)[:, :nq]))
        ax.plot(P[:, a], P[:, b], color=color, ls=ls, lw=w, label=label, zorder=3)
    for (label, run), color in zip(preds, pred_colors, strict=True):
        P = np.asarray(model.end_effector(np.asarray(run.X)[:, :nq]))
        ax.plot(P[:, a], P[:, b], color=color, lw=1.4, ls="--",
                label=_prediction_label(label, labels), zorder=3)  # fmt: skip
    starts = np.array([np.asarray(r.X)[0, :nq] for _, r in runs])
    tips = np.unique(np.asarray(model.end_effector(starts)).reshape(-1, 3)[:, [a, b]], axis=0)
    ax.plot(tips[:, 0], tips[:, 1], label="start", **_START_STYLE)
    if qg is not None:
        tip = np.asarray(model.end_effector(qg)).reshape(3)
        ax.plot(tip[a], tip[b], label="goal", **_GOAL_STYLE)
    _draw_task(ax, geometry, plane)
    ax.set_xlabel(f"world {plane[0]} [m]")
    ax.set_ylabel(f"world {plane[1]} [m]")
    ax.set_title(f"End-effector path (world {plane[0]}-{plane[1]} plane)", fontsize=11)
    ax.set_aspect("equal", adjustable="datalim")
    _style(ax)


def plot_ee_plane(
    results: Runs,
    model,
    plane: str = "xz",
    *,
    goal=None,
    prediction: Runs | None = None,
    draw_arm: bool = True,
    title: str | None = None,
    geometry: TaskGeometry | None = None,
) -> Figure:
    """End-effector paths in a world plane, with the arm drawn at the start and at the goal.

    Parameters
    ----------
    results : {label: run} or run(s)
    model : ArmModel
        Gives the end-effector position and the joint positions
        (:meth:`~arm_sqp.ArmModel.skeleton_points`).
    plane : {"xz", "xy", "yz", "auto"}
        World plane; the two-link arm moves in ``xz`` (the report's "x-y plane").  ``auto``
        picks the two world axes along which the paths and the start pose spread most.
    goal : array (nq,) or (nx,), optional
        Goal configuration: its tip is starred and the arm is drawn there (default: the
        first run's final configuration).
    prediction : {label: run} or run(s), optional
        Drawn dashed.
    draw_arm : bool
        Draw the arm (a line through its joints) at the first run's start and at the goal.
    title : str, optional
    geometry : TaskGeometry, optional
        End-effector target, obstacles and floor to draw (e.g.
        :meth:`TaskGeometry.from_ocp`): the target as a magenta cross, each keep-out sphere
        as a red hatched disc (its outline seen along the third world axis), a floor or other
        half-space whose normal lies in the plane as a brown line hatched on the forbidden
        side.
    """
    runs, preds = _runs(results), _runs(prediction)
    if not runs:
        raise InputError("plot_ee_plane needs at least one run")
    fig = _new_figure((6.8, 6.0))
    ax = fig.add_subplot()
    _draw_ee_plane(ax, runs, preds, model, plane, goal, draw_arm, geometry)
    ax.legend(fontsize=9, loc="best")
    if title:
        fig.suptitle(title, fontsize=12)
    return fig


__all__ = ["plot_ee_plane", "plot_joint_plane"]
