"""Summary of a sweep table: success rate with a Wilson interval, convergence-time quantiles,
the worst runs with their inputs and the command that reruns each alone.

Success is ``converged`` (the loop's own criterion).  The interval is Wilson's score interval
(95 % by default): unlike the normal approximation it stays inside [0, 1] and is honest for
rates near 0 or 1 and for small sweeps.  Worst runs, in this order: runs that raised, diverged,
did not converge (largest final error first), then the slowest converged runs.
"""

from __future__ import annotations

import math
import shlex
from pathlib import Path

import numpy as np

from .runner import METRIC_COLUMNS

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
_Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = _Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (``z`` = 1.96 for 95 %)."""
    if n == 0:
        return (0.0, 1.0)
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exactly 0 / 1 at the ends
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return (lo, hi)


def rerun_command(sweep_file: str | Path, run: int) -> str:
    """The one-line command that reruns ``run`` alone (with its figures)."""
    directory = Path(sweep_file).parent
    return shlex.join(
        [
            "arm-sqp",
            "sweep",
            str(sweep_file),
            "--run",
            str(run),
            "--plot",
            str(directory / f"run-{run}"),
        ]
    )


def _order(row) -> tuple:
    rank = {"error": 0, "diverged": 1, "not_converged": 2, "converged": 3}[row["status"]]
    if rank == 3:
        return (rank, -row["convergence_time_s"])
    err = row["final_error"]
    return (rank, -(err if np.isfinite(err) else np.inf))


def summarize(df, sweep_file: str | Path, worst: int = 5) -> dict:
    """JSON-ready summary of a sweep table (``df`` as :func:`run_sweep` returns it)."""
    n = len(df)
    ok = int(df["converged"].sum()) if n else 0
    lo, hi = wilson_interval(ok, n)
    times = df.loc[df["converged"], "convergence_time_s"].to_numpy(float)
    inputs = [c for c in df.columns if c != "run" and c not in METRIC_COLUMNS]
    rows = sorted(df.to_dict("records"), key=_order)[:worst]
    worst_rows = [
        {
            "run": int(r["run"]),
            "status": r["status"],
            "convergence_time_s": _clean(r["convergence_time_s"]),
            "final_error": _clean(r["final_error"]),
            "inputs": {c: _clean(r[c]) for c in inputs},
            "error": r["error"],
            "command": rerun_command(sweep_file, int(r["run"])),
        }
        for r in rows
    ]
    finite = df["final_error"].to_numpy(float)
    finite = finite[np.isfinite(finite)]
    return {
        "runs": n,
        "converged": ok,
        "success_rate": ok / n if n else None,
        "success_ci95": [lo, hi],
        "status_counts": {k: int(v) for k, v in df["status"].value_counts().items()},
        "convergence_time_quantiles_s": {
            f"q{int(q * 100)}": float(np.quantile(times, q)) for q in QUANTILES
        }
        if times.size
        else {},
        "final_error_median": float(np.median(finite)) if finite.size else None,
        "max_violation": _clean(df["max_violation"].max()) if n else None,
        "rti_p99_ms_max": _clean(df["rti_p99_ms"].max()) if n else None,
        "fallbacks": int(df["fallbacks"].sum()) if n else 0,
        "worst": worst_rows,
    }


def _clean(value):
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def format_summary(s: dict) -> str:
    """The summary as text (what ``arm-sqp sweep`` prints)."""
    lines = []
    if s["runs"]:
        lo, hi = s["success_ci95"]
        lines.append(
            f"success   {s['converged']}/{s['runs']} = {100 * s['success_rate']:.1f} % "
            f"(95 % Wilson interval {100 * lo:.1f} - {100 * hi:.1f} %)"
        )
    else:
        lines.append("success   no runs")
    counts = ", ".join(f"{k} {v}" for k, v in sorted(s["status_counts"].items()))
    lines.append(f"status    {counts}")
    q = s["convergence_time_quantiles_s"]
    if q:
        lines.append("time to converge [s]  " + ", ".join(f"{k} {v:.2f}" for k, v in q.items()))
    if s["final_error_median"] is not None:
        lines.append(f"final error median {s['final_error_median']:.3e}")

    def num(v) -> str:
        return "-" if v is None else f"{v:.3g}"

    lines.append(
        f"worst constraint violation {num(s['max_violation'])}, RTI p99 max "
        f"{num(s['rti_p99_ms_max'])} ms, fallback samples {s['fallbacks']}"
    )
    if s["worst"]:
        lines.append("worst runs:")
    for w in s["worst"]:
        inputs = ", ".join(
            f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}"
            for k, v in w["inputs"].items()
        )
        how = (
            f"converged in {w['convergence_time_s']:.2f} s"
            if w["status"] == "converged"
            else w["status"] + (f" ({w['error']})" if w["error"] else "")
        )
        err = w["final_error"]
        err_text = f", final error {err:.3e}" if err is not None else ""
        lines.append(f"  run {w['run']}: {how}{err_text}; {inputs}")
        lines.append(f"    {w['command']}")
    return "\n".join(lines)
