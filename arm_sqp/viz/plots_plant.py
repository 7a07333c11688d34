"""One figure of two plants on the same run: the same closed loop against the own plant and
against MuJoCo, overlaid, and the MuJoCo loop's inputs replayed through the own plant
(:mod:`arm_sqp.mpc.plant_replay`)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..errors import InputError
from .plot_base import _COLORS, _new_figure, _stairs, _style, _units


def _label(res) -> str:
    return "own plant" if res.config.plant.kind == "own" else "MuJoCo"


def plot_plants(first, second, replayed, model) -> Figure:
    """The closed loops ``first`` and ``second`` (the same configuration on two plants) and
    ``replayed`` (:func:`~arm_sqp.mpc.plant_replay.replay` of ``second``'s inputs through
    ``first``'s plant): joint positions, distance to the goal, inputs, and the replay's
    difference open loop and per controller interval."""
    for res in (first, second):
        if res.samples_run < 1:
            raise InputError(
                f"the {_label(res)} run has no samples ({res.status}): nothing to draw"
            )
    nq = model.nq
    units = _units(model, nq)
    fig = _new_figure((12.0, 7.5))
    axes = fig.subplots(2, 2)
    (ax_q, ax_err), (ax_u, ax_rep) = axes
    for res, style in ((first, "-"), (second, "--")):
        t_path = np.arange(len(res.X_path)) * res.config.h
        for i in range(nq):
            label = f"q{i + 1}, u{i + 1}" if res is first else None
            ax_q.plot(t_path, res.X_path[:, i], style, color=_COLORS[i % 10], lw=1.3, label=label)
            t, u = _stairs(t_path[:-1], res.U[:, i])
            ax_u.step(np.append(t, t_path[-1]), u, style, where="post", color=_COLORS[i % 10],
                      lw=1.1)  # fmt: skip
        outcome = f"converged at {res.convergence_time_s:.1f} s" if res.converged else res.status
        ax_err.semilogy(res.times, res.errors, style, lw=1.5, label=f"{_label(res)} ({outcome})")
        ax_u.plot([], [], style, color="0.2", label=_label(res))
    ax_err.axhline(first.config.tol, color="0.35", ls=":", lw=1.0, label="tol")
    n = min(len(first.X_path), len(second.X_path))
    both = np.linalg.norm(first.X_path[:n] - second.X_path[:n], axis=1)
    curves = (
        (replayed.times[1:n], both[1:], _COLORS[0], "the two closed loops"),
        (replayed.times[1:], replayed.open_loop_difference[1:], _COLORS[3],
         f"{_label(second)} inputs through the {_label(first)}, open loop"),
        (replayed.times[1:], replayed.interval_difference, _COLORS[4],
         f"the same, one interval from each {_label(second)} state"),
    )  # fmt: skip
    for t, diff, color, label in curves:
        ax_rep.semilogy(t, np.maximum(diff, 1e-16), color=color, lw=1.3, label=label)
    ax_q.set(title="joint positions", xlabel="time [s]", ylabel=f"q [{units[0][0]}]")
    ax_err.set(title="distance to the goal (true state)", xlabel="time [s]",
               ylabel="||x - x_goal||")  # fmt: skip
    ax_u.set(title="inputs", xlabel="time [s]", ylabel=f"u [{units[0][2]}]")
    ax_rep.set(
        title="difference of the plants' states", xlabel="time [s]", ylabel="||x_own - x_MuJoCo||"
    )
    for ax in axes.flat:
        _style(ax)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(
        f"{model.name}, {first.config.scenario}: {first.config.plant.describe()} (solid) "
        f"against {second.config.plant.describe()} (dashed)",
        fontsize=11,
    )
    return fig
