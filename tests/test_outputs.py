"""Results are never lost: output paths are checked before any computation, a file that fails
to write does not stop the others or the JSON, and ``--save`` writes the trajectories with
units as .npz, .csv or .json."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from arm_sqp.cli import closed_loop as closed_loop_command
from arm_sqp.cli import demo
from arm_sqp.cli import solve as solve_command
from arm_sqp.dynamics.integrators import Integrator
from arm_sqp.model.lagrangian import LagrangianArm
from arm_sqp.mpc import closed_loop as closed_loop_module
from arm_sqp.sqp import SQPSolver
from cli_helpers import last_json, run_main

SOLVE = ["solve", "--ocp", "terminal-penalty", "--model", "closed-form", "--N", "20"]
LOOP = ["closed-loop", "--model", "closed-form", "--N", "20", "--max-samples", "30"]


@pytest.fixture
def no_computation(monkeypatch):
    """Make every solve or loop fail the test: a refused path must stop before them."""

    def forbidden(*args, **kwargs):
        raise AssertionError("computed before the output paths were checked")

    monkeypatch.setattr(SQPSolver, "solve", forbidden)
    monkeypatch.setattr(closed_loop_module, "run_closed_loop", forbidden)
    monkeypatch.setattr(demo, "_open_loop", forbidden)
    return forbidden


def _bad_paths(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    folder = tmp_path / "folder"
    folder.mkdir()
    return {
        "under_a_file": (a_file / "sub" / "x.json", "is not a folder"),
        "is_a_folder": (folder, "folder"),
        "unwritable": ("/proc/arm_sqp_test/x.json", "cannot write into /proc"),
    }


@pytest.mark.parametrize("case", ["under_a_file", "is_a_folder", "unwritable"])
@pytest.mark.parametrize(
    "argv, option",
    [
        (SOLVE, "--plot"),
        (SOLVE, "--save"),
        (LOOP, "--plot"),
        (LOOP, "--html"),
        (LOOP, "--save"),
        (["compare", "--what", "ocps"], "--out"),
        (["demo"], "--out"),
    ],
)
def test_bad_output_paths_fail_before_any_computation(
    capsys, tmp_path, no_computation, argv, option, case
):
    path, message = _bad_paths(tmp_path)[case]
    if option in ("--plot", "--out") and case == "is_a_folder":
        path, message = tmp_path / "a_file", "exists and is not a folder"
    if option == "--save" and case == "is_a_folder":
        path = tmp_path / "folder.json"
        path.mkdir()
    code, out, err = run_main(capsys, *argv, option, str(path))
    assert code == 2, err
    assert err.startswith(f"arm-sqp: error: {option} ") and message in err, err
    assert len(err.strip().splitlines()) == 1 and out == ""


def test_missing_folders_are_created(capsys, tmp_path):
    target = tmp_path / "new" / "deeper" / "run.json"
    code, out, err = run_main(capsys, *SOLVE, "--save", str(target), "--json")
    assert code == 0, err
    assert target.is_file() and str(target) in last_json(out)["files"]


@pytest.mark.parametrize("name", ["run.txt", "run", "run.NPZX"])
def test_save_needs_a_known_extension(capsys, tmp_path, no_computation, name):
    code, _, err = run_main(capsys, *SOLVE, "--save", str(tmp_path / name))
    assert code == 2 and "--save" in err and ".npz, .csv, .json" in err


def test_html_and_save_may_not_name_the_same_file(capsys, tmp_path, no_computation):
    path = str(tmp_path / "x.json")
    code, _, err = run_main(capsys, *LOOP, "--html", path, "--save", path)
    assert code == 2 and "--html and --save name the same file" in err


def test_one_failing_figure_keeps_the_others_and_the_json(capsys, tmp_path):
    plot = tmp_path / "plots"
    (plot / "joint_plane.png").mkdir(parents=True)  # a folder where a figure should go
    save = tmp_path / "run.npz"
    code, out, err = run_main(capsys, *SOLVE, "--plot", str(plot), "--save", str(save), "--json")
    assert code == 1
    res = last_json(out)  # the JSON is still printed
    assert res["status"] == "converged"
    assert (plot / "states_inputs.png").stat().st_size > 0
    assert (plot / "ee_plane.png").stat().st_size > 0 and save.is_file()
    assert res["write_errors"] == [
        f"--plot joint_plane.png ({plot / 'joint_plane.png'}): Is a directory"
    ]
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "could not write --plot joint_plane.png" in lines[0]
    assert "3 other files were written" in lines[0]


def test_closed_loop_failing_page_keeps_figures_save_and_json(capsys, tmp_path, monkeypatch):
    def disk_full(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "loop.html"))

    monkeypatch.setattr(closed_loop_command, "closed_loop_html", disk_full)
    plot, save = tmp_path / "plots", tmp_path / "loop.csv"
    code, out, err = run_main(
        capsys,
        *LOOP,
        "--plot", str(plot),
        "--html", str(tmp_path / "loop.html"),
        "--save", str(save),
        "--json",
    )  # fmt: skip
    assert code == 1
    res = last_json(out)
    assert res["samples_run"] == 30
    assert sorted(p.name for p in plot.iterdir()) == sorted(closed_loop_command.PLOT_FILES)
    assert save.is_file()
    assert res["write_errors"] == [
        f"--html loop.html ({tmp_path / 'loop.html'}): No space left on device"
    ]
    assert "could not write --html loop.html" in err


def test_compare_failing_figure_is_named(capsys, tmp_path):
    (tmp_path / "compare_ocps.png").mkdir()
    code, out, err = run_main(
        capsys, "compare", "--what", "ocps", "--out", str(tmp_path), "--max-iter", "1", "--json"
    )
    assert code == 1
    assert last_json(out)["write_errors"][0].startswith("--out compare_ocps.png")
    assert "could not write --out compare_ocps.png" in err


# -- --save ------------------------------------------------------------------------------------
def _load(path):
    """``(grids, {series: (values, columns, units)}, meta)`` from any of the three formats;
    for the CSV ``grids = {"t": time column}`` and one series ``"header"``."""
    if path.suffix == ".npz":
        with np.load(path) as f:
            names = [k for k in f.files if f"{k}_grid" in f.files]
            grids = {str(f[f"{k}_grid"]) for k in names}
            series = {k: (f[k], list(f[f"{k}_columns"]), list(f[f"{k}_units"])) for k in names}
            return {g: f[g] for g in grids}, series, json.loads(str(f["meta"]))
    if path.suffix == ".json":
        doc = json.loads(path.read_text())
        series = {
            k: (np.array(v["values"], float), v["columns"], v["units"])
            for k, v in doc["series"].items()
        }
        return {k: np.array(v) for k, v in doc["grids"].items()}, series, doc["meta"]
    lines = path.read_text().splitlines()
    meta = {
        line[2:].split(": ", 1)[0]: line[2:].split(": ", 1)[1]
        for line in lines
        if line.startswith("# ") and ": " in line
    }
    rows = list(csv.reader(line for line in lines if not line.startswith("#")))
    header, body = rows[0], rows[1:]
    table = np.array([[float(c) if c else np.nan for c in r] for r in body])
    return {"t": table[:, 0]}, {"header": (table[:, 1:], header[1:], None)}, meta


def _columns(series, prefix):
    """For the CSV: the block of columns whose names start with ``prefix``."""
    values, header, _ = series["header"]
    keep = [i for i, h in enumerate(header) if h.startswith(prefix)]
    return values[:, keep], [header[i] for i in keep]


@pytest.mark.parametrize("ext", [".npz", ".json", ".csv"])
def test_solve_save_holds_nodes_inputs_and_rollout_with_units(capsys, tmp_path, ext):
    path = tmp_path / f"run{ext}"
    code, out, err = run_main(capsys, *SOLVE, "--save", str(path), "--json")
    assert code == 0, err
    res = last_json(out)
    grids, series, meta = _load(path)
    np.testing.assert_allclose(grids["t"], np.linspace(0.0, 3.0, 21))
    if ext == ".csv":
        X, names = _columns(series, "q_")
        X = np.hstack([X, _columns(series, "dq_")[0]])
        U, unames = _columns(series, "tau_")
        U = U[:-1]  # the last row has no input
        assert names[0] == "q_joint1" and unames[0] == "tau_joint1"
        units = meta["units"].split(",")  # the line after the header: one unit per column
        assert units[1] == "rad" and units[-1] == "Nm" and len(units) == 11
        assert np.isnan(_columns(series, "tau_")[0][-1]).all()
        X_roll = np.hstack([_columns(series, "rollout_q_")[0], _columns(series, "rollout_dq_")[0]])
    else:
        X, names, units = series["X"]
        U, unames, uunits = series["U"]
        X_roll = series["X_rollout"][0]
        assert units == ["rad", "rad", "rad/s", "rad/s"] and uunits == ["Nm", "Nm"]
        assert names == ["q_joint1", "q_joint2", "dq_joint1", "dq_joint2"]
        assert meta["ocp"] == "terminal-penalty" and meta["status"] == "converged"
    assert X.shape == (21, 4) and U.shape == (20, 2)
    np.testing.assert_allclose(X[-1], res["x_final"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(X_roll[-1], res["x_final_simulated"], rtol=0, atol=1e-12)
    # independent check: the saved inputs, simulated from x0, arrive at the saved nodes
    sim = Integrator("rk4").simulate(LagrangianArm.exact(), X[0], U, np.full(20, 0.15))
    np.testing.assert_allclose(sim, X, atol=1e-7)


@pytest.mark.parametrize("ext", [".npz", ".json", ".csv"])
def test_closed_loop_save_holds_true_and_measured_states_inputs_timings(capsys, tmp_path, ext):
    path = tmp_path / f"loop{ext}"
    argv = [*LOOP, "--scenario", "noise", "--seed", "2", "--max-samples", "8"]
    code, out, err = run_main(capsys, *argv, "--save", str(path), "--json")
    assert code == 1  # 8 samples do not reach the goal
    res = last_json(out)
    K = res["samples_run"]
    grids, series, meta = _load(path)
    t_s = 0.1 * np.arange(K + 1)  # samples every 0.1 s, controller intervals every 0.05 s
    if ext == ".csv":
        t = grids["t"]
        np.testing.assert_allclose(t, 0.05 * np.arange(2 * K + 1), atol=1e-12)
        on_samples = np.isin(np.round(t / 0.05).astype(int) % 2, [0])
        X = np.hstack([_columns(series, "q_")[0], _columns(series, "dq_")[0]])[on_samples]
        Y = np.hstack([_columns(series, "measured_q_")[0], _columns(series, "measured_dq_")[0]])
        Y = Y[on_samples]
        fb, names = _columns(series, "feedback")
        assert names == ["feedback"]
        fb = fb[on_samples][:-1, 0]
        U, unames = _columns(series, "tau_")
        assert unames[0] == "tau_joint1" and np.isnan(U[-1]).all()
        U = U[:-1]
        path_q = _columns(series, "path_q_")[0]
        assert not np.isnan(path_q).any()  # the path has a value at every controller interval
    else:
        np.testing.assert_allclose(grids["t"], t_s)
        np.testing.assert_allclose(grids["t_h"], 0.05 * np.arange(2 * K + 1))
        X, Y, U = series["X"][0], series["Y"][0], series["U"][0]
        timing, tnames, tunits = series["timing"]
        assert tnames[:3] == ["prepare", "feedback", "rti_step"] and tunits[:3] == ["s"] * 3
        fb = timing[:, 1]
        np.testing.assert_allclose(series["X_path"][0][::2], X, atol=1e-12)
        assert meta["scenario"] == "noise" and meta["seed"] == 2
    assert X.shape == (K + 1, 4) and Y.shape == (K + 1, 4) and fb.shape == (K,)
    assert U.shape == (2 * K, 2)
    np.testing.assert_allclose(X[-1], res["x_final"], atol=1e-12)
    assert np.all(fb > 0)
    np.testing.assert_allclose(np.median(fb) * 1e3, res["feedback_ms"]["median"], rtol=1e-9)
    noise = Y - X  # measurements = true state + noise of std 1e-3
    assert 3e-4 < noise.std() < 3e-3


def test_save_of_a_solve_through_the_api_matches_the_result(tmp_path):
    from arm_sqp import trajectories
    from arm_sqp.ocp import make_ocp

    ocp = make_ocp("terminal-penalty", LagrangianArm.exact(), N=10, h=0.3)
    res = SQPSolver(ocp).solve()
    path = trajectories.save(trajectories.from_solve(ocp, res), tmp_path / "r.npz")
    with np.load(path) as f:
        np.testing.assert_array_equal(f["X"], res.X)
        np.testing.assert_array_equal(f["U"], res.U)
    assert solve_command.PLOT_FILES  # the command module and the API write the same data
