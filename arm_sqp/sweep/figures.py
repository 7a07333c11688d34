"""Figures of a sweep table: convergence-time histogram, mismatch against convergence time,
success over the start-state box.  Matplotlib without pyplot (as :mod:`arm_sqp.viz.plots`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ..viz.plots import save

FIGURE_FILES = ("convergence_times.png", "mismatch_vs_time.png", "success_over_start_box.png")


def _varying(df, prefix: str) -> list[str]:
    cols = [c for c in df.columns if c.startswith(prefix)]
    return [c for c in cols if df[c].nunique() > 1 and np.issubdtype(df[c].dtype, np.number)]


def convergence_histogram(df) -> Figure:
    """Histogram of the convergence times of the converged runs."""
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    t = df.loc[df["converged"], "convergence_time_s"].to_numpy(float)
    values = np.unique(t)
    if values.size:  # times are whole samples: bins of whole samples, at most ~30 of them
        step = float(np.min(np.diff(values))) if values.size > 1 else 0.1
        width = step * max(1, int(np.ceil((values[-1] - values[0]) / step / 30)))
        edges = np.arange(values[0] - width / 2, values[-1] + width, width)
        ax.hist(t, bins=edges, color="tab:blue", edgecolor="white")
    else:  # say so rather than draw an empty axis
        ax.text(0.5, 0.5, f"no run converged ({len(df)} runs):\nno convergence times to show",
                ha="center", va="center", transform=ax.transAxes, fontsize="large")  # fmt: skip
        ax.set_xticks([])
        ax.set_yticks([])
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    failed = int((~df["converged"]).sum())
    ax.set_xlabel("time to converge [s]")
    ax.set_ylabel("runs")
    ax.set_title(f"{t.size} of {len(df)} runs converged; {failed} did not")
    fig.tight_layout()
    return fig


def mismatch_scatter(df) -> Figure | None:
    """Each swept mismatch input against convergence time; the runs that did not converge,
    which have no such time, as red crosses on a strip of their own above the axes.  When no
    run converged, the final true error against the input instead, titled so.  None when no
    mismatch input varies."""
    cols = _varying(df, "mismatch.")[:4]
    if not cols:
        return None
    fig = Figure(figsize=(6.4 if len(cols) == 1 else 11, 4.0 if len(cols) <= 2 else 7.5))
    ok = df["converged"].to_numpy(bool)
    t = df["convergence_time_s"].to_numpy(float)
    err = df["final_error_true"].to_numpy(float)
    ncol = 1 if len(cols) == 1 else 2
    for i, c in enumerate(cols):
        ax = fig.add_subplot((len(cols) + 1) // ncol if ncol > 1 else 1, ncol, i + 1)
        x = df[c].to_numpy(float)
        ax.set_xlabel(c)
        if not ok.any():
            ax.scatter(x, err, s=14, marker="x", color="tab:red", label="not converged")
            if np.all(err[np.isfinite(err)] > 0) and np.isfinite(err).any():
                ax.set_yscale("log")
            ax.set_ylabel("final true error")
            ax.set_title(f"none of the {len(df)} runs converged", fontsize="medium")
            ax.legend(loc="best", fontsize="small")
            continue
        ax.scatter(x[ok], t[ok], s=14, color="tab:blue", label="converged")
        if (~ok).any():  # no time to draw them at: a strip of their own above the axes
            strip = ax.inset_axes((0.0, 1.02, 1.0, 0.09), sharex=ax)
            strip.scatter(
                x[~ok], np.zeros((~ok).sum()), marker="x", color="tab:red",
                label=f"not converged ({int((~ok).sum())})",
            )  # fmt: skip
            strip.set_yticks([])
            strip.tick_params(labelbottom=False)
            n = int((~ok).sum())
            strip.set_title(f"not converged ({n} run{'s' if n > 1 else ''})", fontsize="small",
                            color="tab:red", loc="left")  # fmt: skip
        ax.set_ylabel("time to converge [s]")
        ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    return fig


def start_box_scatter(df) -> Figure | None:
    """Success over the start-state box: the first two varying ``x0[i]`` (one against the run
    number if only one varies); None when the start does not vary."""
    cols = _varying(df, "x0[")
    if not cols:
        return None
    fig = Figure(figsize=(6.4, 5.0))
    ax = fig.add_subplot()
    ok = df["converged"].to_numpy(bool)
    x = df[cols[0]].to_numpy(float)
    y = df[cols[1]].to_numpy(float) if len(cols) > 1 else df["run"].to_numpy(float)
    ax.scatter(x[ok], y[ok], s=18, color="tab:green", label="converged")
    ax.scatter(x[~ok], y[~ok], s=24, marker="x", color="tab:red", label="not converged")
    ax.set_xlabel(cols[0])
    ax.set_ylabel(cols[1] if len(cols) > 1 else "run")
    ax.set_title(f"success over the start box ({int(ok.sum())}/{len(df)} converged)")
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    return fig


def write_figures(df, directory: str | Path) -> tuple[list[Path], list[str]]:
    """Write the figures that apply; returns ``(paths, notes on figures left out)``."""
    directory = Path(directory)
    paths, notes = [save(convergence_histogram(df), directory / FIGURE_FILES[0])], []
    for fig, name, why in (
        (mismatch_scatter(df), FIGURE_FILES[1], "no mismatch input varies"),
        (start_box_scatter(df), FIGURE_FILES[2], "the start state does not vary"),
    ):
        if fig is None:
            notes.append(f"{name} not drawn: {why}")
        else:
            paths.append(save(fig, directory / name))
    return paths, notes
