"""Small sweeps for the sweep tests (tiny horizon, few samples: ~0.2 s per run)."""

from __future__ import annotations

import pandas as pd

from arm_sqp.sweep import SweepSpec, prepare_sweep
from arm_sqp.sweep.runner import TIMING_COLUMNS, WorkerCache, execute

QUICK_BASE = {
    "scenario": "mismatch+noise",
    "N": 10,
    "h": 0.2,
    "sample_time": 0.2,
    "max_samples": 15,
}


def quick_spec(runs: int = 4, **params) -> SweepSpec:
    """Closed-form arm; by default two mismatch values x noise seeds (controllers reused)."""
    params = params or {"mismatch.scale": "grid(0.9, 1.1)", "seed": "integers(0, 1000)"}
    return SweepSpec(params=params, base=dict(QUICK_BASE), runs=runs, model="closed-form")


def reference_frame(prepared) -> pd.DataFrame:
    """The same runs by a plain loop in this process, each on a fresh cache."""
    rows = [execute(prepared.task(r.run), WorkerCache()) for r in prepared.plan]
    return pd.DataFrame(rows)


def comparable(df: pd.DataFrame) -> pd.DataFrame:
    """``df`` without the measured times, sorted by run, with plain column dtypes."""
    out = df.drop(columns=list(TIMING_COLUMNS)).sort_values("run").reset_index(drop=True)
    out = out.astype({"converged": bool, "fallbacks": "int64", "samples_run": "int64"})
    for c in out.columns:
        if not pd.api.types.is_numeric_dtype(out[c]) and not pd.api.types.is_bool_dtype(out[c]):
            out[c] = out[c].astype(object)
    return out


def assert_same_runs(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(comparable(a), comparable(b), check_exact=True)


__all__ = ["QUICK_BASE", "assert_same_runs", "prepare_sweep", "quick_spec", "reference_frame"]
