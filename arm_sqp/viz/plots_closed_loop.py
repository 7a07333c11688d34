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
from .plots import (
    _BOUND_STYLE,
    _COLORS,
    _GOAL_STYLE,
    Trajectory,
    _draw_ee_plane,
    _draw_joint_plane,
    _line_styles,
    _new_figure,
    _runs,
    _style,
    _units,
    format_error,
    plot_states_inputs,
)

PREDICTION_LABEL = "open-loop prediction"
"""Legend label of the open-loop prediction in the closed-loop figures."""
APPROACH_ERROR = 0.1
"""The approach starts when the true error first falls below this [state norm]."""
ZOOM_ERROR = 1e-2
"""The zoomed joint plane frames the states after the true error falls below this."""


def closed_loop_prediction(res) -> Trajectory:
    """The open-loop prediction of a closed-loop run's first solve as a :class:`Trajectory`.

    Its nodes are the controller's interval ``res.config.h`` [s] apart, starting at 0 s.
    """
    X, U = (np.asarray(a, dtype=float) for a in res.prediction)
    return Trajectory(np.arange(X.shape[0]) * float(res.config.h), X, U, PREDICTION_LABEL)


def _label(res) -> str:
    return f"closed loop ({res.config.scenario})"


def errors_text(res) -> str:
    """``true e, measured e`` of the final sample (for titles; never rounded across tol)."""
    tol = res.config.tol
    true, measured = (format_error(e, tol) for e in (res.final_error, res.final_measured_error))
    return f"final error true {true}, measured {measured}"


def outcome_text(res) -> str:
    """How the run ended, short (for titles)."""
    if res.converged:
        return f"converged at {res.convergence_time_s:.1f} s"
    if res.status == "max_samples":
        return f"not converged in {res.samples_run} samples"
    return res.status.replace("_", " ")


def _title(res) -> str:
    cfg = res.config
    noise = f", noise std {cfg.noise_std:g}" if cfg.has_noise else ""
    return (
        f"Closed-loop NMPC (RTI), {cfg.scenario}{noise}: {outcome_text(res)}; {errors_text(res)}"
        f"\nh = {cfg.h:g} s, N = {cfg.N}, sample {cfg.sample_time:g} s, apply {cfg.apply}"
    )


def _check(res, what: str) -> None:
    if res.samples_run < 1:
        raise InputError(
            f"{what}: the {res.config.scenario} run has no samples ({res.status}), so there is "
            "no trajectory to draw"
        )


def approach_time(results: Mapping[str, object]) -> float:
    """Start of the zoomed window [s]: one sample before the first time any run's true error
    falls below :data:`APPROACH_ERROR` (or 60 % of the longest run)."""
    times = []
    for res in results.values():
        idx = np.flatnonzero(res.errors < APPROACH_ERROR)
        if idx.size:
            times.append(max(0.0, (idx[0] - 1) * res.config.sample_time))
    if times:
        return float(min(times))
    return 0.6 * max(float(r.times[-1]) for r in results.values())


def _draw_zoom(ax: Axes, res, joints: tuple[int, int], t_from: float) -> None:
    i, j = joints
    goal = res.x_goal
    traj, pred = res.trajectory(), closed_loop_prediction(res)
    keep = traj.times >= t_from - 1e-12
    P = traj.X[keep][:, [i, j]] - goal[[i, j]]
    samples = res.times >= t_from - 1e-12
    Ys = res.Y[samples][:, [i, j]] - goal[[i, j]]
    Pp = pred.X[:, [i, j]] - goal[[i, j]]
    ax.plot(Pp[:, 0], Pp[:, 1], color="black", ls="--", lw=1.2, label=PREDICTION_LABEL)
    ax.plot(P[:, 0], P[:, 1], color=_COLORS[0], lw=1.6, label="true state")
    Xs = res.X[samples][:, [i, j]] - goal[[i, j]]
    ax.plot(Xs[:, 0], Xs[:, 1], color=_COLORS[0], ls="none", marker="o", ms=2.5)
    if res.config.has_noise:
        ax.plot(Ys[:, 0], Ys[:, 1], color=_COLORS[1], ls="none", marker=".", ms=4, alpha=0.7,
                label="measured state")  # fmt: skip
    tol = res.config.tol
    phi = np.linspace(0, 2 * np.pi, 200)
    ax.plot(tol * np.cos(phi), tol * np.sin(phi), **{**_BOUND_STYLE, "label": "tolerance"})
    ax.plot(0.0, 0.0, label="goal", **{**_GOAL_STYLE, "markersize": 10, "alpha": 0.8})
    near = np.flatnonzero(res.errors < ZOOM_ERROR)
    box = np.vstack([Xs, Ys]) if near.size == 0 else (res.Y[near[0] :] - goal)[:, [i, j]]
    half = max(3 * tol, float(np.max(np.abs(box))) * 1.15)
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ax.set_xlabel(rf"$q_{{{i + 1}}} - q_{{{i + 1},g}}$ [rad]")
    ax.set_ylabel(rf"$q_{{{j + 1}}} - q_{{{j + 1},g}}$ [rad]")
    ax.set_title(f"Approach to the goal, zoomed (from t = {t_from:.1f} s)", fontsize=11)
    ax.legend(fontsize=8, loc="upper right")
    _style(ax)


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
    ax.set_ylabel(r"$\|x - x_g\|$")
    _style(ax)


def plot_closed_loop(
    res,
    model,
    title: str | None = None,
    *,
    plane: str = "auto",
    joints: tuple[int, int] = (0, 1),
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
    _draw_ee_plane(ax_ee, runs, preds, model, plane, res.x_goal, True)
    ax_q.legend(fontsize=8, loc="best")
    ax_ee.legend(fontsize=8, loc="best")
    _draw_zoom(ax_z, res, joints, approach_time({res.config.scenario: res}))
    _draw_errors(ax_e, {res.config.scenario: res})
    t_pred = closed_loop_prediction(res)
    ax_e.semilogy(t_pred.times, np.linalg.norm(t_pred.X - res.x_goal, axis=1), color="black",
                  ls="--", lw=1.2, label=PREDICTION_LABEL)  # fmt: skip
    ax_e.set_title("Distance to the goal (log scale)", fontsize=11)
    ax_e.legend(fontsize=8, loc="upper right")
    fig.suptitle(title or _title(res), fontsize=12)
    return fig


def _scenario_title(results: Mapping[str, object], what: str) -> str:
    parts = [f"{name}: {outcome_text(r)}" for name, r in results.items()]
    return f"Closed-loop NMPC (RTI), {what}\n" + "; ".join(parts)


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
    return plot_states_inputs(
        runs, model, title or _scenario_title(results, "states and inputs"), prediction=preds,
        u_bounds=(first.u_lower, first.u_upper), dq_bounds=(-vmax, vmax),
    )  # fmt: skip


def plot_approach(
    results: Mapping[str, object], model, title: str | None = None, t_from: float | None = None
) -> Figure:
    """Deviation from the goal of every state and the inputs, from the approach on.

    Parameters
    ----------
    results : {name: ClosedLoopResult}
    model : ArmModel
        Joint units.
    title : str, optional
    t_from : float, optional
        Start of the window [s] (default :func:`approach_time`).

    Returns
    -------
    Figure
        ``nq x 3`` axes: ``q - q_g``, ``dq - dq_g`` (true state as lines, measurements as dots
        for the noisy runs) and the applied torques, each fitted to the window.
    """
    if not results:
        raise InputError("plot_approach needs at least one closed-loop run")
    for res in results.values():
        _check(res, "plot_approach")
    t0 = approach_time(results) if t_from is None else float(t_from)
    first = next(iter(results.values()))
    nq, nu = first.X.shape[1] // 2, first.U.shape[1]
    units = _units(model, nq)
    rows = max(nq, nu)
    fig = _new_figure((13.0, 1.2 + 2.4 * rows))
    axes = fig.subplots(rows, 3, sharex=True, squeeze=False)
    for col, head in enumerate(("Joint positions - goal", "Joint velocities - goal", "Torques")):
        axes[0, col].set_title(head, fontsize=11)
    styles = _line_styles(len(results))
    for n, ((name, res), (ls, lw)) in enumerate(zip(results.items(), styles, strict=True)):
        color = _COLORS[n % len(_COLORS)]
        traj = res.trajectory()
        keep = traj.times >= t0 - 1e-12
        t, D = traj.times[keep], traj.X[keep] - res.x_goal
        ks = res.times >= t0 - 1e-12
        Dy = res.Y[ks] - res.x_goal
        for i in range(nq):
            for c, col in ((i, 0), (nq + i, 1)):
                axes[i, col].plot(t, D[:, c], color=color, ls=ls, lw=min(lw, 2.0), label=name)
                if res.config.has_noise:
                    axes[i, col].plot(res.times[ks], Dy[:, c], color=color, ls="none",
                                      marker=".", ms=3.5, alpha=0.6)  # fmt: skip
        ku = traj.times[:-1] >= t0 - 1e-12
        tu = traj.times[:-1][ku]
        for i in range(nu):
            if tu.size:
                axes[i, 2].step(np.append(tu, tu[-1] + res.config.h),
                                np.append(res.U[ku, i], res.U[ku, i][-1]), where="post",
                                color=color, ls=ls, lw=min(lw, 2.0), label=name)  # fmt: skip
    for i in range(rows):
        pos_u, vel_u, eff_u = units[min(i, nq - 1)]
        if i < nq:
            axes[i, 0].set_ylabel(rf"$q_{{{i + 1}}} - q_{{{i + 1},g}}$ [{pos_u}]")
            axes[i, 1].set_ylabel(rf"$\dot q_{{{i + 1}}}$ [{vel_u}]")
        if i < nu:
            axes[i, 2].set_ylabel(rf"$\tau_{{{i + 1}}}$ [{eff_u}]")
        for ax in axes[i]:
            ax.axhline(0.0, color="0.3", lw=0.8)
            _style(ax)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    dot = axes[0, 0].plot([], [], color="0.3", ls="none", marker=".", ms=5)[0]
    if any(r.config.has_noise for r in results.values()):
        handles, labels = [*handles, dot], [*labels, "measured state (dots)"]
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 5),
               fontsize=9, frameon=False)  # fmt: skip
    fig.suptitle(title or _scenario_title(results, f"the approach from t = {t0:.1f} s"),
                 fontsize=12)  # fmt: skip
    return fig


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
