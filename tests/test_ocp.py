"""OCP data: the report's table, the input reference, goals that cannot be held, x_0 bounds."""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import LagrangianArm
from arm_sqp.errors import InputError, ProblemError
from arm_sqp.ocp import OCP_NAMES, REPORT_PROBLEMS, make_ocp, terminal_penalty_ocp
from arm_sqp.ocp.transcription import MultipleShooting

ARM = LagrangianArm.exact()


def test_every_report_problem_builds_with_its_numbers() -> None:
    assert set(REPORT_PROBLEMS) == set(OCP_NAMES)
    ocp = make_ocp("terminal-penalty", ARM)
    assert ocp.name == "terminal-penalty" and ocp.N == 60 and ocp.h == 0.05
    assert np.allclose(ocp.P, 1e8 * np.eye(4)) and not ocp.terminal_constraint
    assert make_ocp("energy-time", ARM).w_T == 1e6
    assert terminal_penalty_ocp(ARM, name="mine").name == "mine"
    with pytest.raises(InputError, match="unknown OCP 'nope'"):
        make_ocp("nope", ARM)


def test_tracking_problems_reference_the_holding_torque() -> None:
    goal = np.array([0.3, 0.4, 0.0, 0.0])
    ocp = make_ocp("terminal-penalty", ARM, x_goal=goal)
    assert np.allclose(ocp.u_ref, ARM.gravity(goal[:2]))
    # the report's upright goal needs no torque, so its objective is the report's
    assert np.abs(make_ocp("terminal-penalty", ARM).u_ref).max() < 1e-12
    # the energy problem keeps a zero reference: its u'Ru is the effort
    assert np.all(make_ocp("energy-time", ARM, x_goal=goal).u_ref == 0)
    ms = MultipleShooting(ocp)
    z = ms.initial_guess()
    z[ms.iu] = ocp.u_ref  # holding torque everywhere: the input term vanishes
    E = z[ms.ix] - ocp.x_goal
    expected = np.einsum("ki,ij,kj->", E[:-1], ocp.Q, E[:-1]) + E[-1] @ ocp.P @ E[-1]
    assert ms.objective(z) == pytest.approx(expected, rel=1e-12)


def test_a_rest_goal_that_gravity_defeats_is_refused() -> None:
    # the arm held horizontal needs g1 + g2 = 1030 Nm at the shoulder, above 1000 Nm
    with pytest.raises(ProblemError, match="cannot be held at rest: joint 0 needs 1030"):
        make_ocp("terminal-penalty", ARM, x_goal=np.zeros(4))
    make_ocp("terminal-penalty", ARM, x_goal=np.zeros(4), u_lower=[-1100, -1100],
             u_upper=[1100, 1100])  # fmt: skip


def test_the_initial_node_has_no_box_but_the_others_do() -> None:
    ocp = make_ocp("terminal-penalty", ARM, N=5, h=0.1)
    ms = MultipleShooting(ocp)
    assert np.all(np.isinf(ms.lb[ms.ix[0]])) and np.all(np.isinf(ms.ub[ms.ix[0]]))
    assert np.all(ms.ub[ms.ix[1:, 2:]] == ocp.x_upper[2:])
    assert np.all(ms.ub[ms.iu] == ocp.u_upper)
