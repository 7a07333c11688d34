"""A closed loop that keeps running does not grow in memory and never falls back.

Noise scenario around the goal (the report's arm in closed form, RTI with N = 60, noise std
1e-3): the loop starts 1e-2 rad from the goal and ``tol = 1e-12`` keeps it from ever stopping,
so every one of the 2,000 samples runs the full RTI step.  Memory is traced with tracemalloc
from sample 450 on (tracing costs about 6x in speed, so the first samples run untraced) and
compared at samples 500 and 2,000: the 50 samples in between replace every per-sample
workspace (plan, multipliers, factorisations) by traced copies, so the baseline holds them.
Timings (does the RTI step slow down?) belong in ``benchmarks/bench_long_run.py``, which runs
the full 10,000 samples.
"""

from __future__ import annotations

import gc
import tracemalloc

import numpy as np
import pytest

from arm_sqp import LagrangianArm
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
from arm_sqp.mpc.plant import Plant
from arm_sqp.ocp import REPORT_GOAL

SAMPLES = 2000
START_TRACE = 450
BASELINE = 500
SLACK_BYTES = 200_000  # ~130 B per sample: far less than one retained array per sample


@pytest.mark.slow
def test_long_closed_loop_memory_does_not_grow(monkeypatch):
    marks: dict[int, int] = {}
    step = Plant.step
    count = 0

    def counted_step(self, u):
        nonlocal count
        x = step(self, u)
        count += 1
        if count == START_TRACE:
            tracemalloc.start()
        elif count in (BASELINE, SAMPLES):
            gc.collect()
            marks[count] = tracemalloc.get_traced_memory()[0]
        return x

    monkeypatch.setattr(Plant, "step", counted_step)
    config = ClosedLoopConfig(
        scenario="noise",
        x0=tuple(REPORT_GOAL + [1e-2, -1e-2, 0.0, 0.0]),
        x_goal=tuple(REPORT_GOAL),
        max_samples=SAMPLES,
        tol=1e-12,
    )
    try:
        res = run_closed_loop(config, LagrangianArm.exact())
    finally:
        tracemalloc.stop()
    assert res.samples_run == SAMPLES and not res.converged and count == SAMPLES
    assert sorted(marks) == [BASELINE, SAMPLES]
    growth = marks[SAMPLES] - marks[BASELINE]
    assert growth < SLACK_BYTES, f"traced memory grew by {growth} B over 1500 samples"
    # the controller kept working: no fallback, bounded error, inputs within the bounds
    assert not any(res.fallback), sorted(set(res.fallback))
    assert res.summary()["fallback_samples"] == 0
    assert res.init_status == "converged"
    assert np.all(np.isfinite(res.X)) and np.all(np.isfinite(res.U))
    assert res.errors[100:].max() < 0.02, res.errors.max()  # noise std 1e-3 keeps it ~1e-3
    assert np.median(res.errors[100:]) < 5e-3
    assert res.max_input_violation <= 1e-9
