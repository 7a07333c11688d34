"""One figure comparing runs: joint plane, end-effector plane, inputs and a summary table
(each OCP against the others, integrators and step sizes against each other)."""

from __future__ import annotations

import textwrap
from collections.abc import Mapping

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..errors import InputError
from .plot_base import (
    Runs,
    _bound_pair,
    _colors,
    _draw_bounds,
    _line_styles,
    _new_figure,
    _runs,
    _stairs,
    _style,
    _units,
)
from .plot_planes import _draw_ee_plane, _draw_joint_plane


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


__all__ = ["plot_comparison"]
