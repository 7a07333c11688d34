"""The simulated plant against its own adaptive reference (issue 23, section 6).

The plant stands in for the real arm: its integration error must be negligible beside
everything the controller sees.  Every interval of the report's nominal closed loop, started
from the state the plant reached, is integrated again by scipy's DOP853 (rtol 1e-10, the
plant's ``method="adaptive"``); the fixed-step plant of the loop must agree to 1e-9 (relative,
per interval).  Its RK4 with 10 steps per interval is 2e-11 away; 5 steps 3e-10; 2 steps
1e-8, and a single step 2e-7, which this test refuses.
"""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
from arm_sqp.mpc.plant import Plant

TOL = 1e-9
"""Largest relative difference per interval, ``|x - x_ref| / (1 + |x_ref|)`` per component."""


@pytest.fixture(scope="module")
def loop():
    arm = Arm.from_urdf()
    config = ClosedLoopConfig()  # the report's nominal loop, as the CLI runs it
    res = run_closed_loop(config, arm)
    assert res.converged and len(res.U) > 100
    return arm, config, res


def _reference_step(arm, x, u, dt: float) -> np.ndarray:
    ref = Plant(arm, x, dt=dt, method="adaptive")
    ref.step(u)
    return ref.x


def _error(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(x - ref) / (1.0 + np.abs(ref))))


def test_the_closed_loops_plant_matches_the_adaptive_reference(loop):
    arm, config, res = loop
    X, U = res.X_path, res.U  # the state after each interval, the input held on it
    worst = max(_error(X[k + 1], _reference_step(arm, X[k], U[k], config.h)) for k in range(len(U)))
    assert worst < TOL, f"plant integration error {worst:.2e} per interval"


def test_the_plants_default_matches_the_adaptive_reference(loop):
    arm, config, res = loop
    worst = 0.0
    for k in range(0, len(res.U), 4):
        plant = Plant(arm, res.X_path[k], dt=config.h)  # its own default substeps
        plant.step(res.U[k])
        worst = max(worst, _error(plant.x, _reference_step(arm, res.X_path[k], res.U[k], config.h)))
    assert worst < TOL, f"plant integration error {worst:.2e} per interval"


def test_the_tolerance_separates_coarse_integration(loop):
    """The check can fail: one RK4 step per interval is far outside it."""
    arm, config, res = loop
    k = int(np.argmax(np.abs(res.U).sum(axis=1)))  # a hard interval: largest inputs
    coarse = Plant(arm, res.X_path[k], dt=config.h, substeps=1)
    coarse.step(res.U[k])
    ref = _reference_step(arm, res.X_path[k], res.U[k], config.h)
    assert _error(coarse.x, ref) > 10 * TOL
