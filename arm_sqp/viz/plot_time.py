"""States and inputs over time: joint positions, velocities and torques, one row per joint."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..errors import InputError
from .plot_base import (
    Runs,
    _bound_pair,
    _colors,
    _draw_bounds,
    _goal_q,
    _line_styles,
    _new_figure,
    _nq,
    _prediction_label,
    _runs,
    _stairs,
    _style,
    _units,
)

_GOAL_LINE = dict(color="#b8860b", linestyle=":", linewidth=1.6, zorder=1)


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


__all__ = ["plot_states_inputs"]
