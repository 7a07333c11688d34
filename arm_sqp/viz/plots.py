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
"""

from __future__ import annotations

import sys
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ..errors import InputError
from ..trajectories import joint_units

DPI = 120
"""Resolution of :func:`save` [dots per inch]."""

_COLORS = (
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd",
    "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f",
)  # fmt: skip
_PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}
_BOUND_STYLE = dict(color="0.35", linestyle="--", linewidth=1.0, zorder=1)
_GOAL_LINE = dict(color="#b8860b", linestyle=":", linewidth=1.6, zorder=1)
_START_STYLE = dict(marker="o", markersize=8, markerfacecolor="white", markeredgecolor="black",
                    markeredgewidth=1.8, linestyle="none", zorder=6)  # fmt: skip
_GOAL_STYLE = dict(marker="*", markersize=15, markerfacecolor="gold", markeredgecolor="black",
                   markeredgewidth=1.0, linestyle="none", zorder=6)  # fmt: skip


@runtime_checkable
class TrajectoryLike(Protocol):
    """Anything with node times ``times (N+1,)`` [s], states ``X`` and inputs ``U``."""

    @property
    def times(self) -> np.ndarray: ...

    @property
    def X(self) -> np.ndarray: ...

    @property
    def U(self) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A state and input trajectory as plain arrays.

    Parameters
    ----------
    times : array (N+1,)
        Node times [s], increasing.
    X : array (N+1, nx)
        States ``[q, dq]`` at the nodes [rad, rad/s] (or [m, m/s] for prismatic joints).
    U : array (N, nu)
        Input held constant on ``[times[k], times[k+1])`` [Nm] (or [N]).
    label : str
        Name shown in legends.
    """

    times: np.ndarray
    X: np.ndarray
    U: np.ndarray
    label: str = ""

    def __post_init__(self) -> None:
        times = np.asarray(self.times, dtype=float).reshape(-1)
        X = np.atleast_2d(np.asarray(self.X, dtype=float))
        U = np.asarray(self.U, dtype=float)
        U = U.reshape(max(times.size - 1, 0), -1) if U.ndim < 2 else U
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "X", X)
        object.__setattr__(self, "U", U)
        _check_run(self, self.label or "trajectory")


Runs = Mapping[str, TrajectoryLike] | Sequence[TrajectoryLike] | TrajectoryLike
"""What the figures accept as runs: ``{label: run}``, a list of runs, or one run."""


# -- input handling ---------------------------------------------------------------------------
def _check_run(run: TrajectoryLike, label: str) -> None:
    t, X, U = np.asarray(run.times), np.asarray(run.X), np.asarray(run.U)
    n = t.shape[0] if t.ndim == 1 else -1
    if n < 2 or X.ndim != 2 or X.shape[0] != n or X.shape[1] % 2:
        raise InputError(
            f"run {label!r}: need times (N+1,) with N >= 1 and X (N+1, 2 nq); got times "
            f"{t.shape}, X {X.shape}"
        )
    if U.ndim != 2 or U.shape[0] != n - 1:
        raise InputError(f"run {label!r}: need U of shape ({n - 1}, nu), got {U.shape}")


def _runs(results: Runs | None) -> list[tuple[str, TrajectoryLike]]:
    """Normalise the accepted forms of runs to ``[(label, run), ...]`` (checked)."""
    if results is None:
        return []
    if isinstance(results, Mapping):
        items = [(str(k), v) for k, v in results.items()]
    elif isinstance(results, TrajectoryLike):
        items = [(getattr(results, "label", "") or "run", results)]
    else:
        items = [(getattr(r, "label", "") or f"run {i + 1}", r) for i, r in enumerate(results)]
    for label, run in items:
        _check_run(run, label)
    return items


def _nq(runs: list[tuple[str, TrajectoryLike]], model=None) -> int:
    if model is not None:
        return int(model.nq)
    return int(np.asarray(runs[0][1].X).shape[1] // 2)


def _colors(runs, predictions) -> tuple[list[str], list[str]]:
    run_colors = [_COLORS[i % len(_COLORS)] for i in range(len(runs))]
    by_label = {label: c for (label, _), c in zip(runs, run_colors, strict=True)}
    pred_colors, extra = [], 0
    for label, _ in predictions:
        if label in by_label:
            pred_colors.append(by_label[label])
        else:
            pred_colors.append("black" if extra == 0 else _COLORS[(len(runs) + extra) % 10])
            extra += 1
    return run_colors, pred_colors


_DASHES = ("-", (0, (5, 2.5)), (0, (1.5, 1.5)), (0, (6, 2, 1.5, 2)))


def _line_styles(n: int) -> list[tuple[object, float]]:
    """(linestyle, width) per run: the first solid and thickest, later ones dashed and thinner,
    so that runs lying on top of each other stay visible."""
    if n <= 1:
        return [("-", 1.8)] * n
    return [(_DASHES[i % len(_DASHES)], 3.2 - 1.6 * i / (n - 1)) for i in range(n)]


def _prediction_label(label: str, labels: set[str]) -> str:
    return f"{label} (prediction)" if label in labels else label


def _units(model, nq: int) -> list[tuple[str, str, str]]:
    """(position, velocity, effort) units per joint."""
    return joint_units(model, nq)


def _bound_pair(bounds, size: int, name: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``None``, a scalar or array ``b`` (meaning ``+-b``) or a pair ``(lower, upper)``."""
    if bounds is None:
        return None
    if isinstance(bounds, tuple) and len(bounds) == 2:
        lo, hi = bounds
    else:
        hi = np.abs(np.asarray(bounds, dtype=float))
        lo = -hi
    lo = np.broadcast_to(np.asarray(lo, dtype=float), (size,))
    hi = np.broadcast_to(np.asarray(hi, dtype=float), (size,))
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
        raise InputError(f"{name} must not contain NaN")
    return lo, hi


def _draw_bounds(ax: Axes, pair, i: int, label: str | None) -> None:
    if pair is None:
        return
    first = True
    for value in (pair[0][i], pair[1][i]):
        if np.isfinite(value):
            ax.axhline(value, label=label if first else None, **_BOUND_STYLE)
            first = False


def _new_figure(figsize: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _style(ax: Axes) -> None:
    ax.grid(True, alpha=0.3)
    ax.tick_params(labelsize=9)


def _goal_q(goal, nq: int) -> np.ndarray | None:
    if goal is None:
        return None
    arr = np.asarray(goal, dtype=float).reshape(-1)
    if arr.size not in (nq, 2 * nq) or not np.all(np.isfinite(arr)):
        raise InputError(f"goal must be q ({nq},) or x ({2 * nq},) and finite, got {arr}")
    return arr[:nq]


def _stairs(times: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arguments for ``ax.step(..., where="post")`` that also draw the last interval."""
    return np.asarray(times), np.append(values, values[-1])


# -- kinematics for drawing -------------------------------------------------------------------
def link_points(model, q) -> np.ndarray:
    """World positions [m] of the base, the joints and the end effector: shape ``(n, 3)``
    (:meth:`arm_sqp.ArmModel.skeleton_points`; consecutive coincident points merged, so the
    two-link arm gives ``[shoulder, elbow, tip]``).

    Parameters
    ----------
    model : ArmModel
    q : array (nq,)
        Joint positions [rad or m].
    """
    return model.skeleton_points(np.asarray(q, dtype=float).reshape(-1)[: model.nq])


# -- states and inputs ------------------------------------------------------------------------
def plot_states_inputs(
    results: Runs,
    model=None,
    title: str | None = None,
    *,
    prediction: Runs | None = None,
    u_bounds=None,
    dq_bounds=None,
    goal=None,
) -> Figure:
    """Joint positions, velocities and torques over time, one row per joint.

    Parameters
    ----------
    results : {label: run} or run(s)
        Runs to overlay (solid lines; inputs as stairs).
    model : ArmModel, optional
        Gives joint names and units (revolute: rad, rad/s, Nm; prismatic: m, m/s, N).
    title : str, optional
    prediction : {label: run} or run(s), optional
        Drawn dashed (e.g. the open-loop prediction of a closed-loop run).
    u_bounds, dq_bounds : scalar, array or (lower, upper), optional
        Input bounds [Nm] and velocity bounds [rad/s], drawn as grey dashed lines (infinite
        entries are skipped); a scalar or array ``b`` means ``-b <= . <= b``.
    goal : array (nq,) or (nx,), optional
        Goal positions [rad or m] (and velocities), drawn as dotted lines in the position
        (and velocity) panels.

    Returns
    -------
    Figure
        ``nq x 3`` axes: positions, velocities, inputs.
    """
    runs, preds = _runs(results), _runs(prediction)
    if not runs:
        raise InputError("plot_states_inputs needs at least one run")
    nq = _nq(runs, model)
    nu = np.asarray(runs[0][1].U).shape[1]
    units = _units(model, nq)
    names = list(getattr(model, "joint_names", [])) if model is not None else []
    ub, vb = _bound_pair(u_bounds, nu, "u_bounds"), _bound_pair(dq_bounds, nq, "dq_bounds")
    goal_x = None if goal is None else np.asarray(goal, dtype=float).reshape(-1)
    goal_q = _goal_q(goal, nq)
    run_colors, pred_colors = _colors(runs, preds)
    labels = {label for label, _ in runs}
    rows = max(nq, nu)
    fig = _new_figure((12.5, 1.0 + 2.25 * rows))
    axes = fig.subplots(rows, 3, sharex=True, squeeze=False)
    for col, heading in enumerate(
        ("Joint positions", "Joint velocities", "Joint torques (piecewise constant)")
    ):
        axes[0, col].set_title(heading, fontsize=11)
    line_styles = _line_styles(len(runs))
    styles = [
        (lab, r, c, ls, w)
        for (lab, r), c, (ls, w) in zip(runs, run_colors, line_styles, strict=True)
    ]
    styles += [
        (_prediction_label(lab, labels), r, c, "--", 1.4)
        for (lab, r), c in zip(preds, pred_colors, strict=True)
    ]
    for label, run, color, ls, lw in styles:
        t, X, U = np.asarray(run.times), np.asarray(run.X), np.asarray(run.U)
        for i in range(nq):
            axes[i, 0].plot(t, X[:, i], color=color, ls=ls, lw=lw, label=label)
            axes[i, 1].plot(t, X[:, nq + i], color=color, ls=ls, lw=lw, label=label)
        for i in range(U.shape[1]):
            axes[i, 2].step(*_stairs(t, U[:, i]), where="post", color=color, ls=ls, lw=lw,
                            label=label)  # fmt: skip
    for i in range(rows):
        pos_u, vel_u, eff_u = units[min(i, nq - 1)]
        if i < nq:
            axes[i, 0].set_ylabel(rf"$q_{{{i + 1}}}$ [{pos_u}]")
            axes[i, 1].set_ylabel(rf"$\dot q_{{{i + 1}}}$ [{vel_u}]")
            if goal_q is not None:
                axes[i, 0].axhline(goal_q[i], label="goal" if i == 0 else None, **_GOAL_LINE)
                if goal_x.size == 2 * nq:
                    axes[i, 1].axhline(goal_x[nq + i], **_GOAL_LINE)
            _draw_bounds(axes[i, 1], vb, i, "bound" if i == 0 else None)
            if nq > 2 and i < len(names):
                axes[i, 0].text(0.015, 0.95, names[i], transform=axes[i, 0].transAxes,
                                fontsize=8, va="top", color="0.25", zorder=7,
                                bbox=dict(facecolor="white", edgecolor="none", alpha=0.7,
                                          pad=1.5))  # fmt: skip
        else:
            axes[i, 0].set_visible(False)
            axes[i, 1].set_visible(False)
        if i < nu:
            axes[i, 2].set_ylabel(rf"$\tau_{{{i + 1}}}$ [{eff_u}]")
            _draw_bounds(axes[i, 2], ub, i, "bound" if i == 0 and vb is None else None)
        else:
            axes[i, 2].set_visible(False)
        for ax in axes[i]:
            _style(ax)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    handles, leg_labels = [], []
    for ax in (axes[0, 0], axes[0, 1], axes[0, 2]):
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in leg_labels:
                handles.append(h)
                leg_labels.append(lab)
    fig.legend(handles, leg_labels, loc="outside lower center",
               ncols=min(len(leg_labels), 4), fontsize=9, frameon=False)  # fmt: skip
    if title:
        fig.suptitle(title, fontsize=12)
    return fig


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
    pts = np.vstack([P, link_points(model, np.asarray(runs[0][1].X)[0, :nq])])
    a, b = sorted(np.argsort(np.ptp(pts, axis=0))[-2:])
    return "xyz"[a] + "xyz"[b]


def _draw_ee_plane(ax: Axes, runs, preds, model, plane: str, goal, draw_arm: bool) -> None:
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
            pts = link_points(model, q)
            ax.plot(pts[:, a], pts[:, b], color=shade, lw=4.0, solid_capstyle="round",
                    marker="o", markersize=6, markerfacecolor="white", markeredgecolor=shade,
                    alpha=0.85, label=lab, zorder=2)  # fmt: skip
        base = link_points(model, q_start)[0]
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
) -> Figure:
    """End-effector paths in a world plane, with the arm drawn at the start and at the goal.

    Parameters
    ----------
    results : {label: run} or run(s)
    model : ArmModel
        Gives the end-effector position and the joint positions (:func:`link_points`).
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
    """
    runs, preds = _runs(results), _runs(prediction)
    if not runs:
        raise InputError("plot_ee_plane needs at least one run")
    fig = _new_figure((6.8, 6.0))
    ax = fig.add_subplot()
    _draw_ee_plane(ax, runs, preds, model, plane, goal, draw_arm)
    ax.legend(fontsize=9, loc="best")
    if title:
        fig.suptitle(title, fontsize=12)
    return fig


# -- comparison -------------------------------------------------------------------------------
def format_error(value: float, tol: float | None = None, digits: int = 2) -> str:
    """``value`` in e-notation with ``digits`` significant digits, more where rounding would
    put it on the other side of ``tol`` (9.955e-4 against 1e-3 reads "9.955e-04", never
    "1.0e-03")."""
    value = float(value)
    if not np.isfinite(value):
        return str(value)
    for d in range(max(digits, 1), 17):
        text = f"{value:.{d - 1}e}"
        shown = float(text)
        if tol is None or (shown < tol) == (value < tol):
            return text
    return repr(value)


def _fmt(value, spec: str) -> str:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return "-"
    return format(value, spec) if np.isfinite(value) else "-"


def _summary_row(label: str, run) -> list[str]:
    t_f = getattr(run, "t_final", None)
    if t_f is None:
        t_f = np.asarray(run.times)[-1]
    timings = getattr(run, "timings", None) or {}
    solve = timings.get("total") if isinstance(timings, Mapping) else None
    return [
        label,
        str(getattr(run, "status", "-")),
        str(getattr(run, "iterations", "-")),
        _fmt(getattr(run, "objective", None), ".6g"),
        _fmt(t_f, ".4f"),
        _fmt(None if solve is None else 1e3 * solve, ".1f"),
    ]


def _wrap_label(text: str, width: int) -> str:
    """Break a label into lines of at most ``width`` characters, preferably after commas."""
    parts = text.split(", ")
    parts = [p + "," for p in parts[:-1]] + parts[-1:]
    lines: list[str] = []
    for part in parts:
        if lines and len(lines[-1]) + 1 + len(part) <= width:
            lines[-1] += " " + part
        else:
            lines.append(part)
    return "\n".join(line for chunk in lines for line in textwrap.wrap(chunk, width) or [""])


def _draw_summary(ax: Axes, runs, run_colors, wrap: int = 34) -> None:
    """Table of status, iterations, objective, t_f and solve time, labels in run colours."""
    ax.axis("off")
    columns = ["run", "status", "iter.", "objective", "$t_f$ [s]", "solve [ms]"]
    rows = [_summary_row(label, run) for label, run in runs]
    lines = []
    for row in rows:
        row[0] = _wrap_label(row[0], wrap)
        lines.append(row[0].count("\n") + 1)
    table = ax.table(cellText=rows, colLabels=columns, loc="upper center", cellLoc="center")
    table.auto_set_font_size(False)
    table.set_fontsize(9)
    table.auto_set_column_width(list(range(len(columns))))
    base = 0.085
    for (r, c), cell in table.get_celld().items():
        cell.set_edgecolor("0.75")
        cell.set_height(base * (1 if r == 0 else 0.6 + 0.45 * lines[r - 1]))
        if r == 0:
            cell.set_facecolor("0.92")
            cell.get_text().set_fontweight("bold")
        elif c == 0:
            cell.get_text().set_color(run_colors[r - 1])
            cell.get_text().set_fontweight("bold")
        if r > 0 and c == 1 and rows[r - 1][1] not in ("converged", "-"):
            cell.get_text().set_color("#d62728")


def plot_comparison(
    results: Runs,
    model,
    title: str | None = None,
    *,
    goal=None,
    plane: str = "xz",
    prediction: Runs | None = None,
    joints: tuple[int, int] = (0, 1),
    u_bounds="model",
) -> Figure:
    """One figure comparing runs: joint plane, end-effector plane, inputs and a summary table.

    Used for "each OCP against the others" and "integrators and step sizes against each
    other".  The table lists status, SQP iterations, objective, ``t_f`` [s] and solve time
    [ms] where a run has them (``-`` otherwise), the label in the run's colour.

    Parameters
    ----------
    results : {label: run} or run(s)
    model : ArmModel
    title : str, optional
    goal : array (nq,) or (nx,), optional
    plane : {"xz", "xy", "yz", "auto"}
        World plane of the end-effector panel (see :func:`plot_ee_plane`).
    prediction : {label: run} or run(s), optional
        Drawn dashed in the plane panels.
    joints : (int, int)
        Joints of the joint-plane panel.
    u_bounds : "model", scalar, array, (lower, upper) or None
        Input bounds [Nm] drawn in the input panels; ``"model"`` (default) takes the model's
        effort limits (the OCPs' default bounds), None draws none.
    """
    runs, preds = _runs(results), _runs(prediction)
    if not runs:
        raise InputError("plot_comparison needs at least one run")
    nu = np.asarray(runs[0][1].U).shape[1]
    if isinstance(u_bounds, str) and u_bounds == "model":
        u_bounds = getattr(model, "effort_limit", None)
    ub = _bound_pair(u_bounds, nu, "u_bounds")
    units = _units(model, model.nq)
    run_colors, _ = _colors(runs, preds)
    fig = _new_figure((13.5, 9.5 + 0.9 * max(0, nu - 2)))
    grid = fig.add_gridspec(2, 2, height_ratios=(1.15, 1.0))
    ax_q = fig.add_subplot(grid[0, 0])
    ax_ee = fig.add_subplot(grid[0, 1])
    _draw_joint_plane(ax_q, runs, preds, model, goal, joints)
    _draw_ee_plane(ax_ee, runs, preds, model, plane, goal, True)
    sub = grid[1, 0].subgridspec(nu, 1, hspace=0.08)
    ax_u = [fig.add_subplot(sub[i]) for i in range(nu)]
    for i, ax in enumerate(ax_u):
        styles = _line_styles(len(runs))
        for (label, run), color, (ls, w) in zip(runs, run_colors, styles, strict=True):
            t, U = np.asarray(run.times), np.asarray(run.U)
            ax.step(*_stairs(t, U[:, i]), where="post", color=color, ls=ls, lw=w, label=label)
        ax.set_ylabel(rf"$\tau_{{{i + 1}}}$ [{units[i][2]}]")
        _draw_bounds(ax, ub, i, "torque bound" if i == 0 else None)
        _style(ax)
        if i < nu - 1:
            ax.sharex(ax_u[-1])
            ax.tick_params(labelbottom=False)
    ax_u[0].set_title("Inputs (piecewise constant)", fontsize=11)
    ax_u[-1].set_xlabel("time [s]")
    ax_t = fig.add_subplot(grid[1, 1])
    _draw_summary(ax_t, runs, run_colors)
    # one legend for both plane panels, under the table
    handles, seen = [], set()
    for ax in (ax_q, ax_ee):
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in seen:
                seen.add(lab)
                handles.append(h)
    ax_t.legend(handles=handles, loc="lower center", ncols=2, fontsize=9, frameon=False)
    ax_t.set_title("Summary", fontsize=11)
    if title:
        fig.suptitle(title, fontsize=13)
    return fig


def save(fig: Figure, path: str | Path, dpi: int = DPI) -> Path:
    """Write ``fig`` as PNG at ``dpi`` [dots per inch] (parent folders created), then close it.

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, format="png")
    if "matplotlib.pyplot" in sys.modules:  # figures made through pyplot are released too
        import matplotlib.pyplot as plt

        plt.close(fig)
    return path


__all__ = [
    "DPI",
    "Trajectory",
    "TrajectoryLike",
    "link_points",
    "plot_comparison",
    "plot_ee_plane",
    "plot_joint_plane",
    "plot_states_inputs",
    "save",
]
