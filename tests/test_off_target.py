"""A closed loop that ends off target says so, with the offset per joint: in the result object,
the JSON and the text of ``arm-sqp closed-loop`` (and its one stderr line).

The case: the 3-link arm of ``examples/three_link.urdf`` in the mismatch scenario (its
controller's masses and inertias x0.9, so its gravity model is 10 % light): the loop settles
short of the goal.  The offset is checked against the saved trajectory and a re-simulation of
the plant on an independently loaded arm."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from arm_sqp import Arm, trajectories
from arm_sqp.dynamics.integrators import Integrator
from arm_sqp.mpc import ClosedLoopConfig, run_closed_loop
from cli_helpers import last_json, run_main

THREE_LINK = Path(__file__).resolve().parents[1] / "examples" / "three_link.urdf"
LOOP = ["closed-loop", "--urdf", str(THREE_LINK), "--model", "pinocchio", "--max-samples", "60"]


@pytest.fixture(scope="module")
def arm():
    return Arm.from_urdf(THREE_LINK)


@pytest.fixture(scope="module")
def mismatch(arm):
    cfg = ClosedLoopConfig.for_model(
        arm, scenario="mismatch", max_samples=60, dynamics="interpreted"
    )
    return run_closed_loop(cfg, arm)


def test_the_result_says_it_ended_off_target(arm, mismatch):
    res = mismatch
    assert res.status == "max_samples" and res.off_target
    np.testing.assert_array_equal(res.final_offset, res.X[-1] - res.x_goal)
    assert np.max(np.abs(res.final_offset[: arm.nq])) > 10 * res.config.tol  # a real offset
    s = json.loads(json.dumps(res.summary()))
    assert s["off_target"] is True
    off = s["final_offset"]
    assert off["joints"] == list(arm.joint_names) == ["j1", "j2", "j3"]
    np.testing.assert_array_equal(off["q"], res.final_offset[:3])
    np.testing.assert_array_equal(off["dq"], res.final_offset[3:])
    assert off["last_sample_change"] == pytest.approx(np.linalg.norm(res.X[-1] - res.X[-2]))


def test_the_offset_is_steady_on_an_independent_plant(arm, mismatch):
    """The last sample's inputs, applied to a freshly loaded arm from the state one sample
    earlier, arrive where the loop ended: the offset is where the loop rests, not a state it
    passes through."""
    res = mismatch
    plant = Arm.from_urdf(THREE_LINK)
    x = res.X_path[-3]
    for u in res.U[-2:]:
        x = Integrator("rk4", substeps=10).step(plant, x, u, res.config.h)
    np.testing.assert_allclose(x, res.X[-1], rtol=0, atol=1e-9)
    assert res.last_sample_change < 1e-4  # the text calls it steady below 0.1 tol


def test_cli_text_json_and_stderr_name_the_offset_of_each_joint(capsys, tmp_path):
    save = tmp_path / "loop.npz"
    code, out, err = run_main(capsys, *LOOP, "--scenario", "mismatch", "--save", str(save))
    assert code == 1
    row = next(line for line in out.splitlines() if line.startswith("off target"))
    traj = trajectories.load(save)
    goal = np.asarray(traj.meta["x_goal"])
    offset = traj["X"].values[-1] - goal  # the saved run's last true state
    for name, value in zip(("j1", "j2", "j3"), offset[:3], strict=True):
        assert f"{name} {value:+.3g} rad" in row, row
    assert "steady: the state changed by" in row and "tol 0.001" in row
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("arm-sqp: closed-loop did not converge")
    worst = int(np.argmax(np.abs(offset[:3])))
    assert f"off target by q - q_goal = {offset[worst]:+.3g} rad at j{worst + 1}" in lines[0]

    code, out, err = run_main(capsys, *LOOP, "--scenario", "mismatch", "--json")
    s = last_json(out)
    assert code == 1 and s["off_target"] is True
    assert s["final_offset"]["joints"] == ["j1", "j2", "j3"]
    np.testing.assert_allclose(s["final_offset"]["q"], offset[:3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        np.asarray(s["x_final"]) - np.asarray(s["x_goal"]),
        [*s["final_offset"]["q"], *s["final_offset"]["dq"]],
        rtol=0,
        atol=1e-15,
    )


def test_a_converged_loop_is_not_off_target(capsys):
    code, out, _ = run_main(capsys, *LOOP[:-2], "--scenario", "nominal")
    assert code == 0 and "converged at" in out
    assert not re.search(r"^off target", out, re.M)
    code, out, _ = run_main(capsys, *LOOP[:-2], "--scenario", "nominal", "--json")
    s = last_json(out)
    assert s["status"] == "converged" and s["off_target"] is False
    assert max(map(abs, s["final_offset"]["q"])) < s["tol"]


def test_the_state_figure_draws_the_goal_so_the_offset_shows(arm, mismatch, tmp_path):
    from arm_sqp.viz import plots
    from arm_sqp.viz.plots_closed_loop import plot_scenarios

    fig = plot_scenarios({"mismatch": mismatch}, arm)
    axes = np.asarray(fig.axes).reshape(arm.nq, 3)
    for i in range(arm.nq):
        for col, value in ((0, mismatch.x_goal[i]), (1, mismatch.x_goal[arm.nq + i])):
            flat = [ln for ln in axes[i, col].get_lines() if np.ptp(ln.get_ydata()) == 0]
            goal = [ln for ln in flat if ln.get_ydata()[0] == value and ln.get_linestyle() == ":"]
            assert len(goal) == 1, (i, col)
        (run,) = [ln for ln in axes[i, 0].get_lines() if ln.get_label() == "mismatch"]
        gap = run.get_ydata()[-1] - mismatch.x_goal[i]  # what the figure shows at the end
        assert gap == pytest.approx(mismatch.final_offset[i], abs=1e-12)
    assert "goal" in [t.get_text() for t in fig.legends[0].get_texts()]
    assert plots.save(fig, tmp_path / "states.png").stat().st_size > 0
