"""``--ee-goal``, ``--obstacle``, ``--floor`` on the command line: refused inputs, and solves
whose JSON (end-effector error, smallest signed distances) is held against Pinocchio's own
forward kinematics of the saved trajectories."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from matplotlib.patches import Circle

from arm_sqp.model.arm import PACKAGED_URDF
from arm_sqp.viz import plots
from cli_helpers import last_json, run_main
from test_task_geometry import scene, translation

TARGET = np.array([1.2, 0.0, 1.2])
SPHERE = np.array([0.5, 0.0, 1.5, 0.2])  # in the way of the unconstrained path's arc
TASK = ["--ee-goal", "1.2,0,1.2", "--obstacle", "0.5,0,1.5,0.2", "--floor", "0"]
START_EE = np.array([np.cos(-5) + np.cos(-9), 0.0, np.sin(-5) + np.sin(-9)])  # x0 = (-5, -4)


def pinocchio_ee(Q: np.ndarray) -> np.ndarray:
    """The packaged arm's "ee" frame along ``Q (K, 2)`` by Pinocchio directly [m]."""
    model = pin.buildModelFromUrdf(str(PACKAGED_URDF))
    data, fid = model.createData(), model.getFrameId("ee")
    out = []
    for q in Q:
        pin.framesForwardKinematics(model, data, q)
        out.append(data.oMf[fid].translation.copy())
    return np.array(out)


def by_name(summary: dict) -> dict:
    return {c["name"]: c for c in summary["constraints"]}


def test_solve_ee_goal_with_obstacle_and_floor_matches_pinocchio(capsys, tmp_path):
    save, page = tmp_path / "traj.npz", tmp_path / "solve.html"
    code, out, err = run_main(
        capsys, "solve", *TASK, "--json", "--save", str(save), "--html", str(page)
    )
    assert code == 0, err
    res = last_json(out)
    assert res["status"] == "converged" and res["ocp"] == "ee-goal"
    assert res["ee_target"] == TARGET.tolist() and res["ee_frame"] == "ee"
    X = np.load(save)["X"]
    np.testing.assert_allclose(X[-1], res["x_final"], rtol=0, atol=0)
    P = pinocchio_ee(X[:, :2])
    assert res["ee_error"] == pytest.approx(np.linalg.norm(P[-1] - TARGET), abs=1e-12)
    assert res["ee_error"] < 2e-2  # a soft terminal target (EEGoalWeights.position)
    sphere = np.min(np.linalg.norm(P - SPHERE[:3], axis=1)) - SPHERE[3]
    obstacle, floor = by_name(res)["--obstacle 1"], by_name(res)["--floor"]
    assert obstacle["min_distance"] == pytest.approx(sphere, abs=1e-12)
    assert floor["min_distance"] == pytest.approx(P[:, 2].min(), abs=1e-12)
    # the obstacle is active (the path runs along it) and respected at every node
    assert -1e-6 <= obstacle["min_distance"] < 1e-4
    assert floor["min_distance"] > 0
    assert obstacle["type"] == "sphere" and obstacle["radius"] == SPHERE[3]
    assert floor["type"] == "half_space" and floor["offset"] == 0.0
    # the page shows the sphere, the target and the floor, and the end-effector path
    commands = scene(page.read_text())
    np.testing.assert_allclose(translation(commands["/meshcat/obstacles/sphere_1"]), SPHERE[:3])
    np.testing.assert_allclose(translation(commands["/meshcat/target"]), TARGET)
    assert "/meshcat/obstacles/half_space_1" in commands
    (line,) = [c for c in commands["/meshcat/ee_path"] if c["type"] == "set_object"]
    assert str(page) in res["files"]


def test_obstacle_without_ee_goal_constrains_the_report_ocp(capsys, tmp_path):
    fast = ["solve", "--ocp", "terminal-penalty", "--integrator", "heun", "--dt", "0.1"]
    code, _, err = run_main(capsys, *fast, "--save", str(tmp_path / "free.npz"))
    assert code == 0, err
    P_free = pinocchio_ee(np.load(tmp_path / "free.npz")["X"][:, :2])
    center = P_free[len(P_free) // 2]  # a sphere on the free path: it must go round it
    obstacle = ",".join(f"{v:.6f}" for v in center) + ",0.15"
    save = tmp_path / "constrained.npz"
    code, out, err = run_main(capsys, *fast, "--obstacle", obstacle, "--json", "--save", str(save))
    assert code == 0, err
    res = last_json(out)
    assert res["ocp"] == "terminal-penalty" and res["ee_target"] is None
    (sphere,) = res["constraints"]
    P = pinocchio_ee(np.load(save)["X"][:, :2])
    expected = np.min(np.linalg.norm(P - np.round(center, 6), axis=1)) - 0.15
    assert sphere["name"] == "--obstacle 1"
    assert sphere["min_distance"] == pytest.approx(expected, abs=1e-12)
    assert -1e-6 <= sphere["min_distance"] < 1e-4


def test_closed_loop_ee_goal_reaches_the_target_around_the_obstacle(capsys, tmp_path, monkeypatch):
    save = tmp_path / "loop.npz"
    obstacle = ["--obstacle", "0.4,0,1.45,0.2", "--floor", "-1.5"]
    figures = {}
    real_save = plots.save

    def keep(fig, path, **kw):
        figures[Path(path).name] = fig
        return real_save(fig, path, **kw)

    monkeypatch.setattr(plots, "save", keep)
    code, out, err = run_main(
        capsys, "closed-loop", "--ee-goal", "1.2,0,1.2", *obstacle, "--max-samples", "60",
        "--json", "--save", str(save), "--plot", str(tmp_path / "figs"),
    )  # fmt: skip
    assert code == 0, err
    # the closed-loop figure's end-effector panel shows the obstacle, the target and the floor
    ee_panel = figures["closed_loop.png"].axes[1]
    (circle,) = [p for p in ee_panel.patches if isinstance(p, Circle)]
    assert circle.center == (0.4, 1.45) and circle.radius == 0.2
    assert {"end-effector target", "floor"} <= {line.get_label() for line in ee_panel.lines}
    res = last_json(out)
    assert res["status"] == "converged"
    data = np.load(save)
    P = pinocchio_ee(data["X_path"][:, :2])
    assert res["ee_error"] == pytest.approx(np.linalg.norm(P[-1] - TARGET), abs=1e-12)
    assert res["ee_error"] < 1e-3
    sphere = by_name(res)["--obstacle 1"]
    plant = np.min(np.linalg.norm(P - [0.4, 0.0, 1.45], axis=1)) - 0.2
    assert sphere["min_distance_plant"] == pytest.approx(plant, abs=1e-12)
    assert sphere["min_distance_plant"] >= -1e-3 and sphere["min_distance_plan"] >= -1e-6
    assert sphere["min_distance_plan"] < 1e-3  # the first plan runs along it
    assert by_name(res)["--floor"]["min_distance_plant"] == pytest.approx(P[:, 2].min() + 1.5)
    # the loop's goal state is the inverse-kinematics rest pose at the target
    np.testing.assert_allclose(pinocchio_ee(np.array([res["x_goal"][:2]]))[0], TARGET, atol=1e-6)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["solve"], "solve needs --ocp NAME"),
        (["solve", "--ee-goal", "1,2"], "--ee-goal takes X,Y,Z [m] (3 values), got 2"),
        (["solve", "--ee-goal", "1,nan,2"], "is not a finite number"),
        (["solve", "--ee-goal", "1,0,1", "--obstacle", "1,2,3"], "--obstacle 1 takes X,Y,Z,R"),
        (["solve", "--ee-goal", "1,0,1", "--obstacle", "0,0,0,-0.1"], "radius must be positive"),
        (["solve", "--ee-goal", "1,0,1", "--floor", "1,2"], "--floor takes one height"),
        (["solve", "--ee-goal", "1,0,1", "--floor", "inf"], "is not a finite number"),
        (["solve", "--ee-goal", "1,0,1", "--ocp", "terminal-penalty"], "--ocp cannot be combined"),
        (["solve", "--ee-goal", "1,0,1", "--Q", "1", "--wT", "2"], "--Q, --wT cannot be combined"),
        (["solve", "--ee-goal", "1,0,1", "--qgoal", "0,0"], "--qgoal cannot be combined"),
        (["solve", "--ee-goal", "5,0,0"], "cannot reach target [5.0, 0.0, 0.0]"),
        (
            ["solve", "--ee-goal", "1,0,1", "--obstacle", f"{START_EE[0]},0,{START_EE[2]},0.1"],
            "'--obstacle 1': frame 'ee' at the start x0 is inside it",
        ),
        (
            ["solve", "--ee-goal", "1.2,0,1.2", "--obstacle", "1.25,0,1.2,0.1"],
            "'--obstacle 1': frame 'ee' at the goal x_goal is inside it",
        ),
        (
            ["solve", "--ee-goal", "1,0,1", "--floor", "0.6"],
            "'--floor': frame 'ee' at the start x0 is inside it (signed distance -0.053",
        ),
        (
            ["solve", "--ee-goal", "1,0,-1", "--floor", "-0.5"],
            "'--floor': frame 'ee' at the goal x_goal is inside it (signed distance -0.5 m)",
        ),
        (
            ["solve", "--ocp", "terminal-penalty", "--obstacle", "0,0,2,0.1"],
            "'--obstacle 1': frame 'ee' at the goal x_goal is inside it",
        ),
        (["closed-loop", "--ee-goal", "1,0,1", "--goal", "0,0,0,0"], "--goal cannot be combined"),
        (["closed-loop", "--floor", "0.6"], "'--floor': frame 'ee' at the start x0 is inside it"),
    ],
)
def test_refused_task_options_are_one_line(capsys, argv, message):
    code, out, err = run_main(capsys, *argv)
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and err.startswith("arm-sqp: error:"), err
    assert message in err, err


def test_help_states_the_defaults(capsys):
    from arm_sqp.ocp import EEGoalWeights

    code, out, _ = run_main(capsys, "solve", "--help")
    assert code == 0
    text = " ".join(out.split())
    weights = EEGoalWeights()
    assert f"position {weights.position:g}" in text and f"input {weights.input:g}" in text
    assert "N = 40, h = 0.05 s" in text  # ee_goal_ocp's own defaults
    assert "default none" in text
    # the README's CLI section states the same default weights
    readme = " ".join((Path(__file__).resolve().parents[1] / "README.md").read_text().split())
    for name, value in vars(weights).items():
        assert f"`{name}` = {value:g}" in readme, name


def test_closed_loop_on_a_redundant_arm_stops_on_the_end_effector(capsys, tmp_path):
    """UR5 (6 joints, a 3-D target): the loop ends at a rest pose with the frame on the
    target, not at the inverse-kinematics pose, so the stopping rule watches the frame."""
    from arm_sqp.model.robots import load_robot

    save = tmp_path / "ur5.npz"
    code, out, err = run_main(
        capsys, "closed-loop", "--robot", "ur5", "--ee-goal", "0.4,0.4,0.4",
        "--obstacle", "0.65,0.3,0.2,0.08", "--floor", "-0.1", "--N", "40", "--json",
        "--save", str(save),
    )  # fmt: skip
    assert code == 0, err
    res = last_json(out)
    assert res["status"] == "converged" and res["goal_error"] == "end-effector"
    assert res["ee_error"] < 1e-3
    assert min(c["min_distance_plant"] for c in res["constraints"]) >= -1e-3
    assert min(c["min_distance_plan"] for c in res["constraints"]) >= -1e-6
    # the final error is the frame's distance to the target with its speed, by Pinocchio
    arm = load_robot("ur5")
    x = np.load(save)["X"][-1]
    data, fid = arm.model.createData(), arm.model.getFrameId("tool0")
    pin.forwardKinematics(arm.model, data, x[:6], x[6:])
    pin.updateFramePlacements(arm.model, data)
    p = data.oMf[fid].translation
    v = pin.getFrameVelocity(arm.model, data, fid, pin.LOCAL_WORLD_ALIGNED).linear
    expected = np.sqrt(np.sum((p - [0.4, 0.4, 0.4]) ** 2) + np.sum(v**2))
    assert res["final_error"] == pytest.approx(expected, rel=1e-6, abs=1e-10)
    assert res["final_error"] < 1e-3
    # ... while the joints rest elsewhere than the inverse-kinematics pose
    assert np.linalg.norm(x[:6] - np.array(res["x_goal"][:6])) > 1e-2
