"""Matplotlib figures of closed-loop runs (the report's Figs. 10-19), made readable.

* :func:`plot_closed_loop` -- one scenario against its open-loop prediction (Figs. 10-17): the
  ``q1``-``q2`` plane and the end-effector plane, then a zoom on the approach to the goal in the
  ``q1``-``q2`` plane (true state as a line through the samples, the measurements as dots) and
  both errors over time on a log scale.
* :func:`plot_scenarios` -- states and inputs over time of all scenarios together (Figs. 18-19).
* :func:`plot_approach` -- the same, as deviations from the goal after the approach starts,
  with the measured states as dots: where the scenarios differ.
* :func:`plot_convergence` -- true (lines) and measured (dots) error, and the RTI time per
  sample.

Every function takes :class:`~arm_sqp.mpc.result.ClosedLoopResult` objects and returns a
:class:`matplotlib.figure.Figure` on its own Agg canvas (see :mod:`arm_sqp.viz.plots`).  The runs
are drawn at the controller's interval (``res.trajectory()``): with a 0.1 s sample of two
0.05 s intervals the plant state is drawn every 0.05 s.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..errors import InputError
from ..mpc.goal_error import goal_errors
from .plot_base import (
    _BOUND_STYLE,
    _COLORS,
    _line_styles,
    _new_figure,
    _runs,
    _style,
    format_error,
)
from .plot_planes import _auto_plane, _draw_ee_plane, _draw_joint_plane
from .plot_time import plot_states_inputs
from .plots_approach import (
    PREDICTION_LABEL,
    _check,
    _draw_zoom,
    _scenario_title,
    approach_time,
    closed_loop_prediction,
    outcome_text,
    plot_approach,
)


def _label(res) -> str:
    return f"closed loop ({res.config.scenario})"


def errors_text(res) -> str:
    """``true e, measured e`` of the final sample (for titles; never rounded across tol)."""
    tol = res.config.tol
    true, measured = (format_error(e, tol) for e in (res.final_error, res.final_measured_error))
    return f"final error true {true}, measured {measured}"


def _title(res) -> str:
    cfg = res.config
    noise = f", noise std {cfg.noise_std:g}" if cfg.has_noise else ""
    return (
        f"Closed-loop NMPC (RTI), {cfg.scenario}{noise}: {outcome_text(res)}; {errors_text(res)}"
        f"\nh = {cfg.h:g} s, N = {cfg.N}, sample {cfg.sample_time:g} s, apply {cfg.apply}"
    )


def error_label(results) -> str:
    """y label of the error panels: what ``goal_error`` the runs measure."""
    kinds = {r.config.goal_error for r in results.values()}
    if kinds == {"end-effector"}:
        return r"$\sqrt{|p - p_g|^2 + |\dot p|^2}$ [m, m/s]"
    return r"$\|x - x_g\|$"


def _draw_errors(ax: Axes, results: Mapping[str, object], dots: bool = True) -> None:
    styles = _line_styles(len(results))
    for n, ((name, res), (ls, lw)) in enumerate(zip(results.items(), styles, strict=True)):
        color = _COLORS[n % len(_COLORS)]
        ax.semilogy(res.times, np.maximum(res.errors, 1e-16), color=color, ls=ls,
                    lw=min(lw, 2.2), label=f"{name}: true")  # fmt: skip
        if dots and res.config.has_noise:
            ax.semilogy(res.times, np.maximum(res.measured_errors, 1e-16), color=color,
                        ls="none", marker=".", ms=3.5, alpha=0.6,
                        label=f"{name}: measured")  # fmt: skip
        if res.converged:
            ax.axvline(res.convergence_time_s, color=color, lw=0.8, ls=":", alpha=0.8)
    tols = sorted({float(res.config.tol) for res in results.values()})
    for k, tol in enumerate(tols):
        ax.axhline(tol, label="tolerance" if k == 0 else None, **_BOUND_STYLE)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(error_label(results))
    _style(ax)


def plot_closed_loop(
    res,
    model,
    title: str | None = None,
    *,
    plane: str = "auto",
    joints: tuple[int, int] = (0, 1),
    geometry=None,
) -> Figure:
    """One closed-loop run against its open-loop prediction (the report's Figs. 10-17).

    Parameters
    ----------
    res : ClosedLoopResult
    model : ArmModel
        Kinematics for the end-effector panel (the plant's model).
    title : str, optional
        Default: scenario, how the run ended, final true and measured error, controller.
    plane : {"auto", "xz", "xy", "yz"}
        World plane of the end-effector panel (see :func:`arm_sqp.viz.plots.plot_ee_plane`).
    joints : (int, int)
        Joints of the joint-plane panels.
    geometry : TaskGeometry, optional
        End-effector target, obstacles and floor drawn on the end-effector panel (see
        :func:`arm_sqp.plots.plot_ee_plane`).

    Returns
    -------
    Figure
        Four axes: joint plane, end-effector plane (arm at start and goal), the approach in
        the joint plane (deviation from the goal, true state through the samples, measurements
        as dots, the tolerance circle) and the true and measured error over time (log).
    """
    _check(res, "plot_closed_loop")
    runs = _runs({_label(res): res.trajectory()})
    preds = _runs({PREDICTION_LABEL: closed_loop_prediction(res)})
    fig = _new_figure((13.0, 11.0))
    (ax_q, ax_ee), (ax_z, ax_e) = fig.subplots(2, 2)
    _draw_joint_plane(ax_q, runs, preds, model, res.x_goal, joints)
    _draw_ee_plane(ax_ee, runs, preds, model, plane, res.x_goal, True, geometry)
    ax_q.legend(fontsize=8, loc="best")
    ax_ee.legend(fontsize=8, loc="best")
    ee_plane = _auto_plane(runs, model) if plane == "auto" else plane
    t_from = approach_time({res.config.scenario: res})
    _draw_zoom(ax_z, res, joints, t_from, model, ee_plane)
    _draw_errors(ax_e, {res.config.scenario: res})
    t_pred = closed_loop_prediction(res)
    pred_errors = goal_errors(res.config, model, res.x_goal)(t_pred.X)
    ax_e.semilogy(t_pred.times, pred_errors, color="black", ls="--", lw=1.2,
                  label=PREDICTION_LABEL)  # fmt: skip
    ax_e.set_title("Distance to the goal (log scale)", fontsize=11)
    ax_e.legend(fontsize=8, loc="upper right")
    fig.suptitle(title or _title(res), fontsize=12)
    return fig


def plot_scenarios(
    results: Mapping[str, object],
    model,
    title: str | None = None,
    *,
    prediction: bool = True,
) -> Figure:
    """States and inputs over time of several closed-loop runs (the report's Figs. 18-19).

    Parameters
    ----------
    results : {name: ClosedLoopResult}
        Runs to overlay, labelled by ``name`` (usually the scenario).
    model : ArmModel
        Joint names, units and velocity limits [rad/s] (drawn dashed).
    title : str, optional
    prediction : bool
        Also draw the first run's open-loop prediction (black, dashed).

    The goal state is drawn dotted in every position and velocity panel (when the runs share
    it), so that an offset at the end shows.
    """
    if not results:
        raise InputError("plot_scenarios needs at least one closed-loop run")
    for res in results.values():
        _check(res, "plot_scenarios")
    first = next(iter(results.values()))
    preds = None
    if prediction:
        preds = {f"{PREDICTION_LABEL} ({next(iter(results))})": closed_loop_prediction(first)}
    vmax = np.asarray(model.velocity_limit, dtype=float)
    runs = {name: res.trajectory() for name, res in results.items()}
    goals = [np.asarray(res.x_goal, dtype=float) for res in results.values()]
    goal = goals[0] if all(np.array_equal(g, goals[0]) for g in goals) else None
    return plot_states_inputs(
        runs, model, title or _scenario_title(results, "states and inputs"), prediction=preds,
        u_bounds=(first.u_lower, first.u_upper), dq_bounds=(-vmax, vmax), goal=goal,
    )  # fmt: skip


def plot_convergence(results: Mapping[str, object], title: str | None = None) -> Figure:
    """True and measured distance to the goal, and the RTI time per sample, of several runs.

    Parameters
    ----------
    results : {name: ClosedLoopResult}
    title : str, optional

    Returns
    -------
    Figure
        Left: ``||x - x_goal||`` of the true state (lines) and of the measurement (dots, noisy
        runs) over time, log scale, the tolerance dashed, convergence times dotted.  Right:
        preparation + feedback time of each sample [ms] (log, solid), the feedback phase alone
        (dotted) and the sampling time (the deadline, dashed).
    """
    if not results:
        raise InputError("plot_convergence needs at least one closed-loop run")
    fig = _new_figure((13.0, 5.0))
    ax_e, ax_t = fig.subplots(1, 2)
    _draw_errors(ax_e, results)
    ax_e.set_title("Distance to the goal: true (lines), measured (dots)", fontsize=11)
    ax_e.legend(fontsize=8, loc="upper right", ncols=2)
    for n, res in enumerate(results.values()):
        color = _COLORS[n % len(_COLORS)]
        if res.samples_run:
            k = np.arange(res.samples_run) * res.config.sample_time
            ax_t.semilogy(k, 1e3 * res.step_s, color=color, lw=1.1, alpha=0.9)
            ax_t.semilogy(k, 1e3 * res.feedback_s, color=color, lw=1.0, ls=":", alpha=0.9)
    deadlines = sorted({float(r.config.sample_time) for r in results.values()})
    for k, dt in enumerate(deadlines):
        ax_t.axhline(1e3 * dt, label="sampling time (deadline)" if k == 0 else None,
                     **_BOUND_STYLE)  # fmt: skip
    ax_t.set_xlabel("time [s]")
    ax_t.set_ylabel("computation time per sample [ms]")
    ax_t.set_title("RTI time per sample (colours as on the left)", fontsize=11)
    phase = [
        ax_t.plot([], [], color="0.2", lw=1.1, label="preparation + feedback")[0],
        ax_t.plot([], [], color="0.2", lw=1.0, ls=":", label="feedback (measurement to input)")[0],
        *[h for h in ax_t.get_lines() if h.get_label().startswith("sampling")],
    ]
    ax_t.set_ylim(top=4e3 * max(deadlines))
    ax_t.legend(handles=phase, fontsize=9, loc="upper right")
    _style(ax_t)
    if title:
        fig.suptitle(title, fontsize=12)
    return fig


__all__ = [
    "PREDICTION_LABEL",
    "approach_time",
    "closed_loop_prediction",
    "plot_approach",
    "plot_closed_loop",
    "plot_convergence",
    "plot_scenarios",
]
