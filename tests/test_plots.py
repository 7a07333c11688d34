"""Figures of :mod:`arm_sqp.viz.plots`: what each one draws, from synthetic trajectories (no
solve)."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.figure import Figure

from arm_sqp import Arm, InputError
from arm_sqp.ocp import REPORT_GOAL, REPORT_X0
from arm_sqp.viz import plots

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def arm() -> Arm:
    return Arm.from_urdf()


def rest_to_rest(x0, xg, N: int = 30, tf: float = 3.0, label: str = "", wobble: float = 0.0):
    """A smooth rest-to-rest trajectory (cubic blend) with made-up torques."""
    x0, xg = np.asarray(x0, float), np.asarray(xg, float)
    nq = x0.size // 2
    t = np.linspace(0.0, tf, N + 1)
    s = t / tf
    blend, dblend = 3 * s**2 - 2 * s**3, (6 * s - 6 * s**2) / tf
    q = x0[:nq] + np.outer(blend, xg[:nq] - x0[:nq]) + wobble * np.sin(np.pi * s)[:, None]
    dq = np.outer(dblend, xg[:nq] - x0[:nq])
    U = 500.0 * np.cos(np.outer(t[:-1], np.arange(1, nq + 1)))
    return plots.Trajectory(t, np.hstack([q, dq]), U, label=label)


@pytest.fixture(scope="module")
def runs() -> dict:
    return {
        "run A": rest_to_rest(REPORT_X0, REPORT_GOAL, N=30),
        "run B": rest_to_rest(REPORT_X0, REPORT_GOAL, N=60, wobble=0.3),
    }


def visible_axes(fig: Figure) -> list:
    return [ax for ax in fig.axes if ax.get_visible()]


def test_states_inputs_layout_lines_and_bounds(runs, arm):
    fig = plots.plot_states_inputs(runs, arm, "title", u_bounds=1000.0, dq_bounds=1.5 * np.pi)
    assert isinstance(fig, Figure)
    axes = np.array(fig.axes).reshape(2, 3)
    for i in range(2):
        assert len(axes[i, 0].lines) == 2  # one per run
        assert len(axes[i, 1].lines) == 2 + 2  # runs + two velocity bounds
        assert len(axes[i, 2].lines) == 2 + 2  # runs + two torque bounds
    # bounds are horizontal lines at +-bound, inputs are stairs with N + 1 points
    bounds = sorted(line.get_ydata()[0] for line in axes[0, 2].lines[2:])
    assert bounds == [-1000.0, 1000.0]
    stairs = axes[1, 2].lines[0]
    assert stairs.get_drawstyle() == "steps-post"
    np.testing.assert_array_equal(stairs.get_xdata(), runs["run A"].times)
    np.testing.assert_array_equal(stairs.get_ydata()[:-1], runs["run A"].U[:, 1])
    np.testing.assert_array_equal(axes[0, 1].lines[1].get_ydata(), runs["run B"].X[:, 2])
    assert axes[0, 0].get_ylabel() == "$q_{1}$ [rad]"
    assert axes[1, 1].get_ylabel() == r"$\dot q_{2}$ [rad/s]"
    assert axes[0, 2].get_ylabel() == r"$\tau_{1}$ [Nm]"
    assert axes[1, 0].get_xlabel() == "time [s]"
    legend_texts = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend_texts == ["run A", "run B", "bound"]
    assert fig.get_suptitle() == "title"


def test_states_inputs_skips_infinite_bounds_and_draws_predictions_dashed(runs):
    pred = {"run A": rest_to_rest(REPORT_X0, REPORT_GOAL, N=30, wobble=0.1)}
    fig = plots.plot_states_inputs(
        runs, None, prediction=pred, u_bounds=([-np.inf, -5], [np.inf, 5]), dq_bounds=None
    )
    axes = np.array(fig.axes).reshape(2, 3)
    assert len(axes[0, 1].lines) == 3  # no velocity bounds
    assert len(axes[0, 2].lines) == 3  # joint 1 torque bound is infinite
    assert len(axes[1, 2].lines) == 3 + 2
    dashed = axes[0, 0].lines[2]
    assert dashed.get_linestyle() == "--"
    assert dashed.get_color() == axes[0, 0].lines[0].get_color()  # same label, same colour
    assert dashed.get_label() == "run A (prediction)"


def test_joint_plane_marks_start_and_goal(runs, arm):
    fig = plots.plot_joint_plane(runs, arm, goal=REPORT_GOAL)
    (ax,) = fig.axes
    labels = [line.get_label() for line in ax.lines]
    assert labels == ["run A", "run B", "start", "goal"]
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), runs["run A"].X[:, 0])
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), runs["run A"].X[:, 1])
    start, goal = ax.lines[2], ax.lines[3]
    assert (start.get_xdata()[0], start.get_ydata()[0]) == (-5.0, -4.0)  # one shared start
    assert (goal.get_xdata()[0], goal.get_ydata()[0]) == (np.pi / 2, 0.0)
    assert ax.get_xlabel() == "$q_{1}$ [rad]" and ax.get_ylabel() == "$q_{2}$ [rad]"
    assert ax.get_legend() is not None


def test_joint_plane_of_a_larger_arm_says_which_joints():
    x0, xg = np.zeros(6), np.r_[0.5, -0.5, 0.2, 0, 0, 0]
    run = rest_to_rest(x0, xg, label="3 dof")
    fig = plots.plot_joint_plane([run], joints=(0, 2))
    (ax,) = fig.axes
    assert "joint 1 of 3" in ax.get_xlabel() and "joint 3 of 3" in ax.get_ylabel()
    assert "of 3" in ax.get_title()
    assert ax.lines[0].get_label() == "3 dof"
    np.testing.assert_array_equal(ax.lines[0].get_ydata(), run.X[:, 2])
    with pytest.raises(InputError, match="joints"):
        plots.plot_joint_plane([rest_to_rest(x0, xg)], joints=(0, 3))


def test_ee_plane_draws_paths_and_the_arm_in_the_xz_plane(runs, arm):
    pred = rest_to_rest(REPORT_X0, REPORT_GOAL, N=20, wobble=-0.2, label="prediction")
    fig = plots.plot_ee_plane(runs, arm, goal=REPORT_GOAL, prediction=pred)
    (ax,) = fig.axes
    by_label = {line.get_label(): line for line in ax.lines}
    assert {"arm at start", "arm at goal", "run A", "run B", "prediction", "start", "goal"} <= set(
        by_label
    )
    tips = arm.end_effector(runs["run B"].X[:, :2])
    np.testing.assert_allclose(by_label["run B"].get_xdata(), tips[:, 0])
    np.testing.assert_allclose(by_label["run B"].get_ydata(), tips[:, 2])  # world z upward
    goal_arm = by_label["arm at goal"]
    np.testing.assert_allclose(goal_arm.get_xdata(), [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(goal_arm.get_ydata(), [0, 1, 2], atol=1e-12)
    start_arm = arm.skeleton_points(REPORT_X0[:2])
    np.testing.assert_allclose(by_label["arm at start"].get_xdata(), start_arm[:, 0])
    assert by_label["prediction"].get_linestyle() == "--"
    assert ax.get_xlabel() == "world x [m]" and ax.get_ylabel() == "world z [m]"
    assert ax.get_aspect() == 1.0
    # "auto" finds the same plane for this arm; a wrong name is refused
    auto = plots.plot_ee_plane(runs, arm, "auto").axes[0]
    assert auto.get_ylabel() == "world z [m]"
    with pytest.raises(InputError, match="plane"):
        plots.plot_ee_plane(runs, arm, "xw")


def test_comparison_has_planes_inputs_and_a_table(runs, arm):
    fig = plots.plot_comparison(runs, arm, "compare", goal=REPORT_GOAL)
    # joint plane, EE plane, one input axis per joint, the summary
    assert len(fig.axes) == 2 + 2 + 1
    ax_q, ax_ee, ax_u1, ax_u2, ax_t = fig.axes
    assert ax_q.get_xlabel() == "$q_{1}$ [rad]" and ax_ee.get_ylabel() == "world z [m]"
    # one stair line per run, then the model's torque bounds (+-1000 Nm, dashed)
    assert len(ax_u1.lines) == 2 + 2 and len(ax_u2.lines) == 2 + 2
    (table,) = ax_t.tables
    cells = table.get_celld()
    assert cells[(0, 0)].get_text().get_text() == "run"
    assert cells[(1, 0)].get_text().get_text() == "run A"
    assert cells[(2, 4)].get_text().get_text() == "3.0000"  # t_f from the node times
    assert cells[(1, 1)].get_text().get_text() == "-"  # a Trajectory has no status
    legend = [t.get_text() for t in ax_t.get_legend().get_texts()]
    assert legend[:2] == ["run A", "run B"] and "goal" in legend and "arm at start" in legend


def test_save_writes_a_png_and_creates_folders(runs, arm, tmp_path):
    path = plots.save(plots.plot_comparison(runs, arm, "x"), tmp_path / "a" / "b" / "cmp.png")
    data = path.read_bytes()
    assert data.startswith(PNG_MAGIC)
    assert len(data) > 30_000
    # the PNG has the figure's size at 120 dpi
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert (width, height) == (round(13.5 * 120), round(9.5 * 120))


def test_trajectory_checks_shapes():
    t = np.linspace(0, 1, 11)
    with pytest.raises(InputError, match="U of shape"):
        plots.Trajectory(t, np.zeros((11, 4)), np.zeros((11, 2)))
    with pytest.raises(InputError, match="X"):
        plots.Trajectory(t, np.zeros((10, 4)), np.zeros((10, 2)))
    with pytest.raises(InputError, match="at least one run"):
        plots.plot_joint_plane({})


def test_sqp_result_is_accepted_as_a_run(arm):
    from arm_sqp.ocp import make_ocp
    from arm_sqp.sqp import SQPOptions, SQPSolver

    ocp = make_ocp("terminal-penalty", arm, integrator="heun", N=30, h=0.1)
    res = SQPSolver(ocp, SQPOptions()).solve()
    fig = plots.plot_comparison({"heun": res}, arm, "one")
    cells = fig.axes[-1].tables[0].get_celld()
    assert cells[(1, 1)].get_text().get_text() == res.status
    assert cells[(1, 2)].get_text().get_text() == str(res.iterations)
