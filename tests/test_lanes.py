"""The sensitivities on SIMD lanes (``dynamics/c_lanes.py``): four intervals per vector, any
interval count, the same numbers whichever lane an interval lands in."""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp.dynamics.c_lanes import LANES, lane_functions
from arm_sqp.dynamics.compiled import check_states
from arm_sqp.dynamics.integrators import Integrator
from arm_sqp.dynamics.kernels import InterpretedKernel, make_step_kernel
from arm_sqp.model.robots import load_robot
from compiler_check import needs_cc


@needs_cc
@pytest.mark.parametrize("n", [1, LANES - 1, LANES, LANES + 1, 2 * LANES + 3])
def test_any_interval_count_matches_pinocchio_and_one_at_a_time(n):
    arm = load_robot("ur5")
    integ = Integrator("rk4", 2)
    kernel = make_step_kernel(arm, integ)
    assert kernel.path == "compiled", kernel.note
    X, U, h = check_states(arm, n, np.random.default_rng(n))
    got = kernel.sensitivities(X, U, h)
    ref = InterpretedKernel(arm, integ).sensitivities(X, U, h)
    for a, b in zip(got, ref, strict=True):
        assert np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))) < 1e-12
    # an interval gives the same bits in any lane, and with other intervals or copies beside it
    for k in range(n):
        alone = kernel.sensitivities(X[k : k + 1], U[k : k + 1], h[k : k + 1])
        for a, b in zip(alone, got, strict=True):
            np.testing.assert_array_equal(a[0], b[k])
    shifted = kernel.sensitivities(X[::-1], U[::-1], h[::-1])
    for a, b in zip(shifted, got, strict=True):
        np.testing.assert_array_equal(a[::-1], b)


def test_a_generated_construct_without_a_lane_version_is_refused():
    body = (
        "static int casadi_f0(const casadi_real** arg, casadi_real** res, casadi_int* iw, "
        "casadi_real* w, int mem) {\n  casadi_real a000;\n  a000=arg[0]? arg[0][0] : 0;\n"
        "  a000=fabs(a000);\n  return 0;\n}\n"
    )
    dump = body + body.replace("casadi_f0", "casadi_f1")
    with pytest.raises(ValueError, match="fabs"):
        lane_functions(dump)
    ok = lane_functions(dump.replace("fabs(", "sin("))
    assert "a000=vsin(a000);" in ok and "a000=arg[0][0];" in ok and "vd** res" in ok
