"""Figures of the terminal ingredients (issue 13): the region ``X_f`` and the loop's values.

* :func:`plot_terminal_region` -- the slice of ``X_f = {(x - x_g)' P (x - x_g) <= alpha}`` in a
  joint plane (the other state components at the goal, velocities zero) with closed-loop
  trajectories entering it; the right panel zooms on the region, the samples whose *full*
  state lies in ``X_f`` drawn filled.
* :func:`plot_terminal_values` -- ``V_f(x(t))`` and the optimal cost of each sample's plan along
  closed loops, on a log scale, with the level ``alpha``.

Both return a :class:`matplotlib.figure.Figure` on its own Agg canvas (see :mod:`.plots`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import InputError
from .plot_base import _COLORS, _new_figure, _style
from .plot_planes import _GOAL_STYLE


def _slice_ellipse(P: np.ndarray, alpha: float, joints: tuple[int, int], n: int = 400):
    """Boundary of ``{d : d' P_jj d <= alpha}`` in the plane of ``joints`` (other components 0)."""
    i, j = joints
    S = P[np.ix_([i, j], [i, j])]
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    t = np.linspace(0, 2 * np.pi, n)
    circle = np.stack([np.cos(t), np.sin(t)])
    return (V @ (np.sqrt(alpha / w)[:, None] * circle)).T


def _check_loops(loops: Mapping[str, np.ndarray], nx: int) -> dict[str, np.ndarray]:
    out = {}
    for label, X in loops.items():
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.ndim != 2 or X.shape[1] != nx or not np.all(np.isfinite(X)):
            raise InputError(f"loop {label!r} must be finite states of shape (n, {nx})")
        out[str(label)] = X
    return out


def plot_terminal_region(
    ingredients,
    loops: Mapping[str, np.ndarray] | None = None,
    joints: tuple[int, int] = (0, 1),
    title: str | None = None,
):
    """The slice of ``X_f`` in the ``q_i``-``q_j`` plane with closed-loop states (n, nx)."""
    ing = ingredients
    nx = len(ing.x_goal)
    loops = _check_loops(loops or {}, nx)
    i, j = joints
    if not (0 <= i < nx // 2 and 0 <= j < nx // 2 and i != j):
        raise InputError(f"joints must be two different joint indices below {nx // 2}")
    fig = _new_figure((11.0, 4.8))
    axes = fig.subplots(1, 2)
    g = ing.x_goal[[i, j]]
    edge = g + _slice_ellipse(ing.P, ing.alpha, joints) if ing.alpha > 0 else None
    for ax, zoom in zip(axes, (False, True), strict=True):
        if edge is not None:
            ax.fill(edge[:, 0], edge[:, 1], color="#2ca02c", alpha=0.25, lw=0,
                    label=r"$X_f$ slice ($\dot q = 0$)")  # fmt: skip
            ax.plot(edge[:, 0], edge[:, 1], color="#2ca02c", lw=1.2)
        for c, (label, X) in enumerate(loops.items()):
            color = _COLORS[c % len(_COLORS)]
            ax.plot(X[:, i], X[:, j], "-", color=color, lw=1.3, label=label)
            inside = ing.inside(X)
            ax.plot(X[~inside, i], X[~inside, j], "o", ms=3, mfc="white", mec=color, mew=0.8)
            ax.plot(X[inside, i], X[inside, j], "o", ms=3.5, color=color,
                    label=f"{label}: x in $X_f$ ({int(inside.sum())} samples)")  # fmt: skip
        ax.plot(*g, **_GOAL_STYLE, label="goal")
        ax.set_xlabel(f"$q_{i + 1}$ [rad]")
        ax.set_ylabel(f"$q_{j + 1}$ [rad]")
        _style(ax)
        if zoom and edge is not None:
            span = np.ptp(edge, axis=0).max()
            lo, hi = edge.min(axis=0), edge.max(axis=0)
            pad = 0.35 * span
            ax.set_xlim(lo[0] - pad, hi[0] + pad)
            ax.set_ylim(lo[1] - pad, hi[1] + pad)
            ax.set_title("zoom on the terminal region", fontsize=10)
        else:
            ax.set_title("joint plane", fontsize=10)
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(
        title or f"terminal region ({ing.method}, kappa = {ing.kappa:g}, alpha = {ing.alpha:.4g})",
        fontsize=11,
    )
    return fig


def plot_terminal_values(
    runs: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]],
    alpha: float,
    title: str | None = None,
):
    """``V_f`` of the state and the plan's optimal cost along closed loops.

    Parameters
    ----------
    runs : {label: (t, V_f, J)}
        Sample times [s], ``V_f(x(t_k))`` and the optimal cost of the plan solved at ``t_k``.
    alpha : float
        Level of ``X_f``, drawn as a line on the ``V_f`` panel.
    """
    fig = _new_figure((11.0, 4.2))
    ax_v, ax_j = fig.subplots(1, 2)
    for c, (label, (t, V, J)) in enumerate(runs.items()):
        t, V, J = (np.asarray(a, dtype=float).reshape(-1) for a in (t, V, J))
        if not (t.shape == V.shape == J.shape):
            raise InputError(f"run {label!r}: t, V_f and J must have the same length")
        color = _COLORS[c % len(_COLORS)]
        ax_v.semilogy(t, np.maximum(V, 1e-300), color=color, lw=1.3, label=label)
        ax_j.semilogy(t, np.maximum(J, 1e-300), color=color, lw=1.3, label=label)
    if alpha > 0:
        ax_v.axhline(alpha, color="#2ca02c", ls="--", lw=1.2, label=r"$\alpha$ (edge of $X_f$)")
    ax_v.set_ylabel(r"$V_f(x) = (x - x_g)' P (x - x_g)$")
    ax_j.set_ylabel("optimal cost of the sample's plan")
    for ax in (ax_v, ax_j):
        ax.set_xlabel("t [s]")
        _style(ax)
        ax.legend(fontsize=8)
    fig.suptitle(title or "terminal cost and optimal cost along the closed loop", fontsize=11)
    return fig


__all__ = ["plot_terminal_region", "plot_terminal_values"]
