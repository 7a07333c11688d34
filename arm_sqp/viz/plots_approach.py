"""The approach to the goal of closed-loop runs, and what every closed-loop figure shares.

* :func:`approach_time` -- where the approach starts (the true error first below
  :data:`APPROACH_ERROR`);
* the zoomed approach panel of :func:`~arm_sqp.viz.plots_closed_loop.plot_closed_loop`: the
  joint-plane deviation from the goal state, or for ``goal_error="end-effector"`` the end
  effector's offset from its goal position in a world plane, with the tolerance circle;
* :func:`plot_approach` -- every state's deviation from the goal and the inputs, from the
  approach on;
* the open-loop prediction of a run (:func:`closed_loop_prediction`) and the titles' words.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ..errors import InputError
from .plot_base import _BOUND_STYLE, _COLORS, Trajectory, _line_styles, _new_figure, _style, _units
from .plot_planes import _GOAL_STYLE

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


def outcome_text(res) -> str:
    """How the run ended, short (for titles)."""
    if res.converged:
        return f"converged at {res.convergence_time_s:.1f} s"
    if res.status == "max_samples":
        return f"not converged in {res.samples_run} samples"
    return res.status.replace("_", " ")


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


def _ee_coordinates(res, model, plane: str):
    """``coords(X)``: the end effector's offset from its goal position in the world
    ``plane`` [m] for rows of ``X (K, nx)``, and the two axis labels."""
    a, b = "xyz".index(plane[0]), "xyz".index(plane[1])
    nq, frame = model.nq, model.ee_frame
    p_goal = np.asarray(model.frame_position(res.x_goal[:nq], frame)).reshape(3)

    def coords(X):
        P = np.asarray(model.frame_position(np.atleast_2d(X)[:, :nq], frame)).reshape(-1, 3)
        return (P - p_goal)[:, [a, b]]

    return coords, [rf"world ${c}$ - ${c}_g$ [m]" for c in plane]


def _draw_zoom(
    ax: Axes, res, joints: tuple[int, int], t_from: float, model=None, plane: str = "xz"
) -> None:
    """The approach, zoomed: in the joint plane ``joints`` (deviation from the goal state),
    or for ``goal_error="end-effector"`` the end effector's offset from its goal position in
    the world ``plane``; true state through the samples, measurements as dots, the tolerance
    circle."""
    i, j = joints
    goal = res.x_goal
    if res.config.goal_error == "end-effector":
        coords, labels = _ee_coordinates(res, model, plane)
        title, line, centre = "End effector's approach", "end effector (true)", "target"
    else:

        def coords(X):
            return np.atleast_2d(X)[:, [i, j]] - goal[[i, j]]

        labels = [rf"$q_{{{k + 1}}} - q_{{{k + 1},g}}$ [rad]" for k in (i, j)]
        title, line, centre = "Approach to the goal", "true state", "goal"
    traj, pred = res.trajectory(), closed_loop_prediction(res)
    P = coords(traj.X[traj.times >= t_from - 1e-12])
    samples = res.times >= t_from - 1e-12
    Xs, Ys, Pp = coords(res.X[samples]), coords(res.Y[samples]), coords(pred.X)
    ax.plot(Pp[:, 0], Pp[:, 1], color="black", ls="--", lw=1.2, label=PREDICTION_LABEL)
    ax.plot(P[:, 0], P[:, 1], color=_COLORS[0], lw=1.6, label=line)
    ax.plot(Xs[:, 0], Xs[:, 1], color=_COLORS[0], ls="none", marker="o", ms=2.5)
    if res.config.has_noise:
        ax.plot(Ys[:, 0], Ys[:, 1], color=_COLORS[1], ls="none", marker=".", ms=4, alpha=0.7,
                label="measured state")  # fmt: skip
    tol = res.config.tol
    phi = np.linspace(0, 2 * np.pi, 200)
    ax.plot(tol * np.cos(phi), tol * np.sin(phi), **{**_BOUND_STYLE, "label": "tolerance"})
    ax.plot(0.0, 0.0, label=centre, **{**_GOAL_STYLE, "markersize": 10, "alpha": 0.8})
    near = np.flatnonzero(res.errors < ZOOM_ERROR)
    box = np.vstack([Xs, Ys]) if near.size == 0 else coords(res.Y[near[0] :])
    half = max(3 * tol, float(np.max(np.abs(box))) * 1.15)
    ax.set_xlim(-half, half)
    ax.set_ylim(-half, half)
    ax.set_aspect("equal")
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(f"{title}, zoomed (from t = {t_from:.1f} s)", fontsize=11)
    ax.legend(fontsize=8, loc="upper right")
    _style(ax)


def _scenario_title(results: Mapping[str, object], what: str) -> str:
    parts = [f"{name}: {outcome_text(r)}" for name, r in results.items()]
    return f"Closed-loop NMPC (RTI), {what}\n" + "; ".join(parts)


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


__all__ = [
    "APPROACH_ERROR",
    "PREDICTION_LABEL",
    "ZOOM_ERROR",
    "approach_time",
    "closed_loop_prediction",
    "outcome_text",
    "plot_approach",
]
