"""The UR5 peer of the random-task benchmark: its dynamics (adam-robotics, CasADi) against
Pinocchio's.  (Building and solving its NLP takes over a minute here: the solves themselves
are compared in ``benchmarks/bench_random_tasks.py --arm ur5``.)"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("casadi")
pytest.importorskip("adam")

from arm_sqp.model.robots import load_robot, robot_urdf  # noqa: E402
from casadi_urdf_peer import urdf_dynamics  # noqa: E402


@pytest.fixture(scope="module")
def ur5():
    return load_robot("ur5")


def test_adam_dynamics_match_pinocchio(ur5) -> None:
    f, G = urdf_dynamics(robot_urdf("ur5"), list(ur5.model.names[1:]))
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = rng.uniform(-1.5, 1.5, ur5.nx)
        u = rng.uniform(-20, 20, ur5.nu)
        xdot = np.asarray(f(x, u)).ravel()
        np.testing.assert_allclose(xdot, ur5.dynamics(x, u), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.asarray(G(x[:6])).ravel(), ur5.gravity(x[:6]), atol=1e-9)
