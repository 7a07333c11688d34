"""``arm_sqp.trajectories.load`` reads what ``save`` (and ``--save``) writes, in each of the three
formats, back into the same structure; the CSV reads with numpy's ``genfromtxt`` and pandas."""

from __future__ import annotations

import json

import numpy as np
import pytest

from arm_sqp import trajectories
from arm_sqp.errors import InputError
from arm_sqp.model.lagrangian import LagrangianArm
from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop
from arm_sqp.ocp import make_ocp
from arm_sqp.sqp import SQPSolver
from arm_sqp.trajectories.files import _plain
from cli_helpers import last_json, run_main

FORMATS = (".npz", ".csv", ".json")


@pytest.fixture(scope="module")
def solve_traj():
    ocp = make_ocp("terminal-penalty", LagrangianArm.exact(), N=10, h=0.3)
    res = SQPSolver(ocp).solve()
    return trajectories.from_solve(ocp, res, {"qp_solver": "osqp"})


@pytest.fixture(scope="module")
def loop_traj():
    model = LagrangianArm.exact()
    cfg = ClosedLoopConfig.for_model(model, scenario="noise", N=20, max_samples=6, seed=3)
    res = run_closed_loop(cfg, model)
    traj = trajectories.from_closed_loop(res, model)
    # a measurement that was NaN (the controller falls back on it) must come back as NaN
    Y = traj["Y"]
    values = Y.values.copy()
    values[2, 1] = np.nan
    series = tuple(
        trajectories.Series("Y", values, Y.columns, Y.units, Y.grid) if s.name == "Y" else s
        for s in traj.series
    )
    return trajectories.Trajectories(traj.grids, series, traj.meta)


def assert_same(loaded: trajectories.Trajectories, traj: trajectories.Trajectories) -> None:
    assert list(loaded.grids) == list(traj.grids)
    for name, grid in traj.grids.items():
        np.testing.assert_array_equal(loaded.grids[name], grid)
    assert loaded.names == traj.names
    for s in traj.series:
        got = loaded[s.name]
        assert (got.columns, got.units, got.grid) == (s.columns, s.units, s.grid)
        assert got.values.shape == s.values.shape, s.name
        np.testing.assert_array_equal(got.values, s.values)  # NaN where NaN, exact elsewhere
        assert loaded.is_node(got) == traj.is_node(s)
        np.testing.assert_array_equal(loaded.times(s.name), traj.times(s.name))
    assert loaded.meta == json.loads(json.dumps(_plain(traj.meta)))


@pytest.mark.parametrize("ext", FORMATS)
@pytest.mark.parametrize("which", ["solve", "closed loop"])
def test_round_trip(tmp_path, solve_traj, loop_traj, which, ext):
    traj = solve_traj if which == "solve" else loop_traj
    path = trajectories.save(traj, tmp_path / f"run{ext}")
    assert_same(trajectories.load(path), traj)
    assert_same(trajectories.load(str(path)), traj)  # a str path too


def test_the_three_formats_load_alike(tmp_path, loop_traj):
    loaded = [trajectories.load(trajectories.save(loop_traj, tmp_path / f"r{e}")) for e in FORMATS]
    for other in loaded[1:]:
        assert_same(other, loaded[0])


def test_interval_series_have_one_row_less_than_their_grid(loop_traj):
    K = len(loop_traj.grids["t"]) - 1
    assert loop_traj["timing"].values.shape[0] == K and not loop_traj.is_node(loop_traj["timing"])
    assert loop_traj["U"].values.shape[0] == 2 * K  # every h = 0.05 s, two per 0.1 s sample
    np.testing.assert_allclose(loop_traj.times("U"), 0.05 * np.arange(2 * K))


@pytest.mark.parametrize("which", ["solve", "closed loop"])
def test_csv_reads_with_genfromtxt_and_pandas(tmp_path, solve_traj, loop_traj, which):
    traj = solve_traj if which == "solve" else loop_traj
    path = trajectories.save(traj, tmp_path / "run.csv")
    table = np.genfromtxt(path, delimiter=",", names=True, comments="#")
    pd = pytest.importorskip("pandas")
    frame = pd.read_csv(path, comment="#")
    columns = ["t", *(c for s in traj.series for c in s.columns)]
    assert list(table.dtype.names) == columns and list(frame.columns) == columns
    t = table["t"]
    np.testing.assert_array_equal(frame["t"].to_numpy(), t)
    for s in traj.series:
        rows = np.searchsorted(t, traj.times(s.name) - 1e-9)
        np.testing.assert_allclose(t[rows], traj.times(s.name), rtol=0, atol=1e-9)
        for j, c in enumerate(s.columns):
            np.testing.assert_array_equal(table[c][rows], s.values[:, j])
            np.testing.assert_array_equal(frame[c].to_numpy()[rows], s.values[:, j])
            others = np.setdiff1d(np.arange(t.size), rows)  # the times not on its rows
            assert np.isnan(table[c][others]).all() and frame[c].iloc[others].isna().all()


def test_csv_units_line_follows_the_header(tmp_path, solve_traj):
    lines = trajectories.save(solve_traj, tmp_path / "r.csv").read_text().splitlines()
    assert lines[0].split(",")[:3] == ["t", "q_joint1", "q_joint2"]
    units = lines[1].removeprefix("# units: ").split(",")
    assert units == ["s", "rad", "rad", "rad/s", "rad/s", "rad", "rad", "rad/s", "rad/s", "Nm",
                     "Nm"]  # fmt: skip
    assert any(line == '# ocp: "terminal-penalty"' for line in lines)  # metadata, one per line


def test_cli_save_loads_back(capsys, tmp_path):
    """What ``closed-loop --save`` writes loads into the run its JSON describes."""
    base = ["closed-loop", "--model", "closed-form", "--N", "20", "--max-samples", "5"]
    runs = {}
    for ext in FORMATS:
        code, out, err = run_main(capsys, *base, "--save", str(tmp_path / f"c{ext}"), "--json")
        assert code == 1, err  # 5 samples do not reach the goal
        runs[ext] = (trajectories.load(tmp_path / f"c{ext}"), last_json(out))
    for traj, summary in runs.values():
        np.testing.assert_allclose(traj["X"].values[-1], summary["x_final"], rtol=0, atol=1e-12)
        assert traj["X"].values.shape == (summary["samples_run"] + 1, 4)
        assert traj.meta["status"] == summary["status"] == "max_samples"
    np.testing.assert_array_equal(runs[".csv"][0]["U"].values, runs[".npz"][0]["U"].values)


def test_load_errors_name_the_problem(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        trajectories.load(tmp_path / "missing.npz")
    with pytest.raises(InputError, match="unknown file type '.txt'"):
        trajectories.load(tmp_path / "run.txt")
    bad = tmp_path / "other.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(InputError, match="not a trajectory file written by arm_sqp.*# units"):
        trajectories.load(bad)
    other = tmp_path / "other.json"
    other.write_text('{"x": 1}')
    with pytest.raises(InputError, match="not a trajectory file"):
        trajectories.load(other)


def test_a_csv_needs_distinct_column_names(tmp_path):
    s = trajectories.Series("A", np.zeros((2, 1)), ("x",), ("m",))
    traj = trajectories.Trajectories({"t": np.array([0.0, 1.0])}, (s, s))
    with pytest.raises(InputError, match="repeated: x"):
        trajectories.save(traj, tmp_path / "r.csv")
