"""Issue 11 acceptance: UR5 and Panda reach an end-effector target in closed loop (RTI,
compiled path) around a sphere on the way or above the floor ``z >= 0``.

For each case of :data:`terms_cases.CASES`: the plan without the constraint violates it (so
the case tests something); the RTI loop's plant ends with the end effector within 1e-3 m of
the target; every plan (the initial solve's and the one after each sample's QP) keeps the
signed distance >= -1e-6 m at nodes 1..N; the plant trajectory, re-simulated densely between
its samples, keeps it >= -1e-3 m.  Distances and positions come from Pinocchio's own model of
the URDF (:class:`terms_cases.PinArm`), not from arm_sqp's kinematics or terms.

Both modes: intervals of h = 0.05 s, a sample of 0.1 s (the plan's first two inputs applied).
Quick mode (default, CI): N = 40 (a 2 s horizon, the benchmark's controller), 30 samples.
Full mode, ``ARM_SQP_FULL_ACCEPTANCE=1``: N = 60 (the report's 3 s horizon), 80 samples.
(With N = 20 the UR5 floor case has one plan node at -2e-6 m: an RTI plan satisfies the
linearised constraint, and the second sample's step is large on that short horizon.)
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from arm_sqp.dynamics.codegen import CompilerUnavailableError, compiler
from arm_sqp.model.robots import load_robot
from arm_sqp.sqp import SQPOptions, SQPSolver
from terms_cases import CASES, PinArm, case_ocp, run_case

FULL = os.environ.get("ARM_SQP_FULL_ACCEPTANCE", "0") not in ("", "0")
N, H, SAMPLES = (60, 0.05, 80) if FULL else (40, 0.05, 30)
SAMPLE_TIME = 0.1


def _have_cc() -> bool:
    try:
        compiler()
    except CompilerUnavailableError:
        return False
    return True


pytestmark = pytest.mark.skipif(not _have_cc(), reason="needs a C compiler (compiled path)")


@pytest.fixture(scope="module")
def robots():
    cache = {}

    def get(name):
        if name not in cache:
            cache[name] = (load_robot(name), PinArm.of(name))
        return cache[name]

    return get


@pytest.mark.parametrize("name", list(CASES))
def test_closed_loop_reaches_target_and_respects_constraint(robots, name):
    case = CASES[name]
    arm, pa = robots(case.robot)
    assert pa.joint_names == arm.joint_names
    free = SQPSolver(case_ocp(case, arm, N, H, constrained=False), SQPOptions()).solve()
    assert free.status == "converged", free.message
    assert pa.distances(case, free.X).min() < -0.01, "the case's constraint is not in the way"

    res, plans = run_case(case_ocp(case, arm, N, H), arm, SAMPLES, SAMPLE_TIME)
    assert res.init_status == "converged", res.init_message
    assert res.dynamics.startswith("compiled"), res.dynamics
    assert res.status in ("converged", "max_samples"), res.status
    err = np.linalg.norm(pa.positions(res.X[-1])[0] - np.asarray(case.target))
    assert err < 1e-3, f"end effector {err:.2e} m from the target after {res.samples_run} samples"
    worst_plan = min(pa.distances(case, X[1:]).min() for X in plans)
    assert worst_plan >= -1e-6, worst_plan
    dense, gap = pa.dense_path(res.X_path, res.U, H)
    assert gap < 1e-5, f"re-simulated plant leaves the recorded one by {gap:.1e}"
    assert pa.distances(case, dense).min() >= -1e-3
