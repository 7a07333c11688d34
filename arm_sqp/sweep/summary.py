"""Summary of a sweep table: success rate with a Wilson interval, convergence-time quantiles,
the worst runs with their inputs and the command that reruns each alone.

Success is ``converged`` (the loop's own criterion, on the error its ``stop_on`` names); the
same rule on the true and on the measured error is reported beside it.  The interval is
Wilson's score interval (95 % by default): unlike the normal approximation it stays inside
[0, 1] and is honest for rates near 0 or 1 and for small sweeps.  Worst runs, in this order:
runs that raised, diverged, failed, did not converge (largest final true error first), then
the slowest converged runs.
"""

from __future__ import annotations

import math
import shlex
from pathlib import Path

import numpy as np

from .runner import METRIC_COLUMNS

WORST_SHOWN = 5
"""Worst runs a summary lists (with the command that reruns each) unless told."""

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


_RANK = {"error": 0, "diverged": 1, "initial_solve_failed": 2, "controller_failed": 3}
_CONVERGED_RANK = 9


def _order(row) -> tuple:
    if row["status"] == "converged":
        return (_CONVERGED_RANK, -row["convergence_time_s"])
    err = row["final_error_true"]
    return (_RANK.get(row["status"], 5), -(err if np.isfinite(err) else np.inf))


def _rate(df, column: str) -> dict:
    n, k = len(df), int(df[column].sum()) if len(df) else 0
    lo, hi = wilson_interval(k, n)
    return {"converged": k, "rate": k / n if n else None, "ci95": [lo, hi]}


def _quantiles(df, ok: str, time: str) -> dict:
    t = df.loc[df[ok].astype(bool), time].to_numpy(float)
    return {f"q{int(q * 100)}": float(np.quantile(t, q)) for q in QUANTILES} if t.size else {}


def _median(df, column: str) -> float | None:
    v = df[column].to_numpy(float)
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else None


def summarize(df, sweep_file: str | Path, worst: int = WORST_SHOWN) -> dict:
    """JSON-ready summary of a sweep table (``df`` as :func:`run_sweep` returns it).

    ``success`` counts ``converged`` (the config's ``stop_on`` rule); ``success_true`` and
    ``success_measured`` the same rule on the true and on the measured error.
    """
    n = len(df)
    inputs = [c for c in df.columns if c != "run" and c not in METRIC_COLUMNS]
    rows = sorted(df.to_dict("records"), key=_order)[:worst]
    worst_rows = [
        {
            "run": int(r["run"]),
            "status": r["status"],
            "convergence_time_s": _clean(r["convergence_time_s"]),
            "final_error_true": _clean(r["final_error_true"]),
            "final_error_measured": _clean(r["final_error_measured"]),
            "inputs": {c: _clean(r[c]) for c in inputs},
            "error": r["error"],
            "command": rerun_command(sweep_file, int(r["run"])),
        }
        for r in rows
    ]
    return {
        "runs": n,
        "success": _rate(df, "converged"),
        "success_true": _rate(df, "converged_true"),
        "success_measured": _rate(df, "converged_measured"),
        "status_counts": {str(k): int(v) for k, v in df["status"].value_counts().items()},
        "convergence_time_quantiles_s": _quantiles(df, "converged", "convergence_time_s"),
        "convergence_time_true_quantiles_s": _quantiles(
            df, "converged_true", "convergence_time_true_s"
        ),
        "convergence_time_measured_quantiles_s": _quantiles(
            df, "converged_measured", "convergence_time_measured_s"
        ),
        "final_error_true_median": _median(df, "final_error_true"),
        "final_error_measured_median": _median(df, "final_error_measured"),
        "max_violation": _clean(df["max_violation"].max()) if n else None,
        "rti_p99_ms_max": _clean(df["rti_p99_ms"].max()) if n else None,
        "fallbacks": int(df["fallbacks"].sum()) if n else 0,
        "deadline_misses": int(df["deadline_misses"].sum()) if n else 0,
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

    def num(v) -> str:
        return "-" if v is None else f"{v:.3g}"

    def rate(label: str, r: dict) -> str:
        if r["rate"] is None:
            return f"{label}no runs"
        lo, hi = r["ci95"]
        return (
            f"{label}{r['converged']}/{s['runs']} = {100 * r['rate']:.1f} % "
            f"(95 % Wilson interval {100 * lo:.1f} - {100 * hi:.1f} %)"
        )

    lines = [
        rate("success (stop rule)   ", s["success"]),
        rate("  on the true state   ", s["success_true"]),
        rate("  on the measurement  ", s["success_measured"]),
        "status    " + ", ".join(f"{k} {v}" for k, v in sorted(s["status_counts"].items())),
    ]
    for label, key in (
        ("time to converge [s]            ", "convergence_time_quantiles_s"),
        ("  true state [s]                ", "convergence_time_true_quantiles_s"),
        ("  measurement [s]               ", "convergence_time_measured_quantiles_s"),
    ):
        if s[key]:
            lines.append(label + ", ".join(f"{k} {v:.2f}" for k, v in s[key].items()))
    lines.append(
        f"final error median: true {num(s['final_error_true_median'])}, measured "
        f"{num(s['final_error_measured_median'])}"
    )
    lines.append(
        f"worst constraint violation {num(s['max_violation'])}, RTI p99 max "
        f"{num(s['rti_p99_ms_max'])} ms, fallback samples {s['fallbacks']}, deadline misses "
        f"{s['deadline_misses']}"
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
        err = w["final_error_true"]
        err_text = f", final error {err:.3e}" if err is not None else ""
        lines.append(f"  run {w['run']}: {how}{err_text}; {inputs}")
        lines.append(f"    {w['command']}")
    return "\n".join(lines)
