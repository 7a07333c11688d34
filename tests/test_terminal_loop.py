"""Closed loops with certified terminal ingredients (issue 13) on the report's arm.

Quick (CI): the loop from the report's x0 at N = 48 (N_min + 5, N_min = 43 measured by
``benchmarks/bench_terminal.py``) converges, every sample's QP (with its linearised terminal
row) is solved and applied, the plans end inside X_f once the loop settles, and the decrease
and invariance hold at every sample whose state lies in X_f (checked with the interpreted
step, not the compiled kernel the certificate used).  ``ARM_SQP_FULL_ACCEPTANCE=1`` also runs
the horizon search: N_min's OCP is solved with x_N in X_f, N_min - 1's is not.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from arm_sqp import Arm, InputError, load_robot, make_ocp
from arm_sqp.mpc import ClosedLoopConfig
from arm_sqp.mpc.stability import run_terminal_loop, shortest_horizon
from arm_sqp.ocp.terminal import check_decrease, terminal_ingredients

FULL = os.environ.get("ARM_SQP_FULL_ACCEPTANCE", "0") not in ("", "0")


@pytest.fixture(scope="module")
def arm_ing():
    arm = Arm.from_urdf()
    return arm, terminal_ingredients(make_ocp("terminal-penalty", arm))


def test_closed_loop_with_terminal_region(arm_ing):
    arm, ing = arm_ing
    out = run_terminal_loop(ClosedLoopConfig(scenario="nominal", N=48), arm, ing, "lqr")
    res = out["result"]
    assert res.converged and out["qp_feasible"]
    first = out["first_terminal_feasible"]
    assert first is not None and first < res.samples_run
    rc = out["region_check"]
    assert rc["samples_inside"] > 0 and rc["min_margin"] >= 0
    assert rc["max_successor_level"] < 1 and rc["law_in_bounds"]
    # the same check, independently: the interpreted step at the loop's states inside X_f
    X = res.X[ing.inside(res.X)]
    again = check_decrease(ing, arm, X, dynamics="interpreted")
    assert np.all(again["margin"] >= 0) and np.all(again["successor_level"] < 1)
    # the loop's own cost bookkeeping is the stage cost along the applied path
    assert np.isfinite(out["closed_loop_cost"]) and out["closed_loop_cost"] > 0
    assert len(out["plan_cost"]) == res.samples_run


def test_penalty_loop_for_comparison(arm_ing):
    arm, ing = arm_ing
    out = run_terminal_loop(ClosedLoopConfig(scenario="nominal", N=48), arm, ing, "penalty")
    assert out["result"].converged and out["qp_feasible"]
    with pytest.raises(InputError, match="terminal must be one of"):
        run_terminal_loop(ClosedLoopConfig(), arm, ing, "zero")


@pytest.mark.skipif(
    not FULL, reason="the horizon search takes a minute (ARM_SQP_FULL_ACCEPTANCE=1)"
)
def test_shortest_horizon(arm_ing):
    arm, ing = arm_ing
    hs = shortest_horizon(arm, ing, make_ocp("terminal-penalty", arm).x0, N_max=60)
    assert hs.N_min is not None
    status, level = hs.tried[hs.N_min]
    assert status == "converged" and level <= 1 + 1e-6
    below = hs.tried.get(hs.N_min - 1)
    assert below is not None and not (below[0] == "converged" and below[1] <= 1 + 1e-6)


def test_ur5_closed_loop_with_terminal_region():
    """The same on the UR5: rest goal (0, -pi/2, 0, -pi/2, 0, 0), start 0.1-0.2 rad away, N =
    N_min + 5 = 7 (N_min = 2 measured by ``bench_terminal.py --ur5``)."""
    ur5 = load_robot("ur5")
    xg = np.concatenate([[0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0], np.zeros(6)])
    x0 = xg.copy()
    x0[:6] += [0.2, 0.1, -0.1, 0.1, 0.2, -0.2]
    ing = terminal_ingredients(make_ocp("terminal-penalty", ur5, x0=xg, x_goal=xg), samples=2000)
    cfg = ClosedLoopConfig(scenario="nominal", N=7, x0=tuple(x0), x_goal=tuple(xg), max_samples=100)
    out = run_terminal_loop(cfg, ur5, ing, "lqr")
    assert out["result"].converged and out["qp_feasible"] and out["terminal_feasible"]
    rc = out["region_check"]
    assert rc["samples_inside"] > 0 and rc["min_margin"] >= 0 and rc["max_successor_level"] < 1
