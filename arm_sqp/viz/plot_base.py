"""What every figure of :mod:`arm_sqp.viz.plots` shares: runs (anything with ``times``, ``X``,
``U``; :class:`Trajectory` for plain arrays) and their checks, colours and line styles, bound
and goal lines, a figure on its own Agg canvas, and :func:`save`."""

from __future__ import annotations

import sys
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
_BOUND_STYLE = dict(color="0.35", linestyle="--", linewidth=1.0, zorder=1)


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


__all__ = ["DPI", "Runs", "Trajectory", "TrajectoryLike", "format_error", "save"]
