"""Figures of a closed loop's estimator: the estimate against the true state, and the estimated
disturbance against the true model error.

* :func:`plot_estimate` -- positions and velocities over time: the true state (lines), the
  filter's estimate (dashed) and the measured components (dots); below, the estimation error
  ``|x_hat - x|`` of the positions and of the velocities against the measurement's
  ``|y - x|`` on a log scale.
* :func:`plot_disturbance` -- per joint the estimated torque offset ``d_hat`` (solid) and the
  true model error ``d`` (dashed; the offset with which the controller's model reproduces the
  plant's acceleration, :func:`arm_sqp.estimation.model_error.input_model_error`), and their
  difference on a log scale.

Both take a :class:`~arm_sqp.mpc.result.ClosedLoopResult` of a run with an estimator
(``res.estimates`` set) and return a figure on its own Agg canvas.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from ..errors import InputError
from ..estimation.options import measured_indices
from .plot_base import _COLORS, _new_figure, _style


def _check(res, field: str, what: str) -> np.ndarray:
    value = getattr(res, field, None)
    if value is None or len(value) == 0:
        raise InputError(f"this run has no {what} (run it with an estimator: --estimator ekf)")
    return np.asarray(value, dtype=float)


def _title(res, what: str) -> str:
    est = res.config.estimator
    extra = f", delay {est.delay}" + ("" if est.delay == "measured" else " s") if est.delay else ""
    return (
        f"{what}: {res.config.scenario}, estimator {est.kind}, disturbance {est.disturbance}, "
        f"measure {est.measure}{extra}"
    )


def plot_estimate(res) -> Figure:
    """The estimate against the true state (see the module docstring)."""
    E = _check(res, "estimates", "state estimates")
    K = E.shape[0]
    nq = E.shape[1] // 2
    t, X, Y = res.times[:K], res.X[:K], res.Y[:K]
    measured = set(measured_indices(res.config.estimator.measure, nq).tolist())
    fig = _new_figure((10.0, 8.0))
    axes = fig.subplots(3, 1, sharex=True, height_ratios=(1.0, 1.0, 1.0))
    for ax, part, unit in ((axes[0], 0, "rad"), (axes[1], 1, "rad/s")):
        for j in range(nq):
            i, c = part * nq + j, _COLORS[j % len(_COLORS)]
            name = f"{'dq' if part else 'q'}{j + 1}"
            ax.plot(t, X[:, i], color=c, lw=1.4, label=f"{name} true")
            ax.plot(t, E[:, i], color=c, lw=1.2, ls="--", label=f"{name} estimate")
            if i in measured:
                ax.plot(t, Y[:, i], ".", color=c, ms=2.5, alpha=0.5)
        ax.set_ylabel(f"{'velocities' if part else 'positions'} [{unit}]")
        ax.legend(fontsize=7, ncol=min(2 * nq, 6), loc="best")
        _style(ax)
    ax = axes[2]
    for part, name in ((0, "positions"), (1, "velocities")):
        sl = slice(part * nq, (part + 1) * nq)
        err = np.linalg.norm(E[:, sl] - X[:, sl], axis=1)
        ax.semilogy(t, np.maximum(err, 1e-16), color=_COLORS[part], lw=1.4,
                    label=f"|estimate - true|, {name}")  # fmt: skip
        meas = np.linalg.norm(Y[:, sl] - X[:, sl], axis=1)
        if set(range(sl.start, sl.stop)) <= measured and np.any(meas > 0):  # (not: exact)
            ax.semilogy(t, np.maximum(meas, 1e-16), ".", color=_COLORS[part], ms=3, alpha=0.6,
                        label=f"|measurement - true|, {name}")  # fmt: skip
    ax.set_ylabel("error norm")
    ax.set_xlabel("time [s]")
    ax.legend(fontsize=8, loc="best")
    _style(ax)
    fig.suptitle(_title(res, "State estimate against the true state"), fontsize=10)
    return fig


def plot_disturbance(res) -> Figure:
    """The estimated disturbance against the true model error (see the module docstring)."""
    D = _check(res, "disturbance_estimates", "disturbance estimate")
    M = _check(res, "model_errors", "model error")
    t = res.times[: D.shape[0]]
    fig = _new_figure((10.0, 6.5))
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(1.6, 1.0))
    for j in range(D.shape[1]):
        c = _COLORS[j % len(_COLORS)]
        top.plot(t, D[:, j], color=c, lw=1.4, label=f"d{j + 1} estimate")
        top.plot(t, M[:, j], color=c, lw=1.0, ls="--", label=f"d{j + 1} true model error")
        bottom.semilogy(t, np.maximum(np.abs(D[:, j] - M[:, j]), 1e-16), color=c, lw=1.2,
                        label=f"joint {j + 1}")  # fmt: skip
    top.set_ylabel("torque offset [Nm]")
    top.legend(fontsize=7, ncol=min(2 * D.shape[1], 6), loc="best")
    bottom.set_ylabel("|estimate - true| [Nm]")
    bottom.set_xlabel("time [s]")
    bottom.legend(fontsize=7, ncol=min(D.shape[1], 7), loc="best")
    for ax in (top, bottom):
        _style(ax)
    fig.suptitle(
        _title(res, "Input disturbance estimate against the true model error")
        + "\ntrue error: ID_model(q, dq, ddq_plant) - u at each sample (the offset with which the "
        "controller's model accelerates as the plant does)",
        fontsize=9,
    )
    return fig
