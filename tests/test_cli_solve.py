"""``arm-sqp solve`` and ``arm-sqp compare``: JSON results, figures, and refused inputs.

Fast settings: OCP (16) with Heun and N = 30 solves in a few tens of milliseconds with OSQP.
Runs that need OCP (12), (20) or (22) use ``--qp-solver piqp`` (an interior-point QP is much
faster than OSQP on those problems today).
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from arm_sqp.cli import app as cli
from arm_sqp.cli import ocp_options, solve_options
from arm_sqp.cli import solve as solve_cmd
from arm_sqp.ocp import REPORT_GOAL
from cli_helpers import last_json, run_main

FAST = ["solve", "--ocp", "terminal-penalty", "--integrator", "heun", "--dt", "0.1"]


def test_solve_json_terminal_penalty_heun(capsys):
    code, out, err = run_main(capsys, *FAST, "--json")
    assert code == 0, err
    res = last_json(out)
    assert res["status"] == "converged"
    assert res["t_final"] == 3.0 and res["N"] == 30 and res["h"] == pytest.approx(0.1)
    assert res["ocp"] == "terminal-penalty" and res["integrator"] == "heun"
    assert res["qp_solver"] == "osqp"
    # OCP (16) only penalises the terminal error: about 4e-3 at 3 s with Heun, N = 30
    x_final = np.array(res["x_final"])
    assert np.linalg.norm(x_final - REPORT_GOAL) < 1e-2
    assert res["terminal_error"] == pytest.approx(np.linalg.norm(x_final - REPORT_GOAL))
    assert res["terminal_error"] > 1e-4  # a penalty, not a constraint
    assert res["x0"] == [-5.0, -4.0, 0.0, 0.0]
    assert res["max_constraint_violation"] < 1e-8
    assert 0 < res["solve_time_s"] == res["timings_s"]["total"]
    assert res["iterations"] >= 1 and res["plots"] == []
    assert err == ""


def test_solve_text_output_and_verbose_log(capsys):
    code, out, _ = run_main(capsys, *FAST, "--verbose")
    assert code == 0
    lines = out.splitlines()
    assert any(line.startswith("status") and "converged" in line for line in lines)
    for key in ("iterations", "objective", "t_f", "solve time", "x_final", "max constraint"):
        assert any(line.startswith(key) for line in lines), key
    log = [line for line in lines if "f=" in line and "pr=" in line]
    assert len(log) >= 2  # one line per SQP iteration, the final iterate included


def test_solve_subprocess_entry_point():
    proc = subprocess.run(
        [sys.executable, "-m", "arm_sqp.cli", *FAST, "--q0", "-5,-4", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert last_json(proc.stdout)["status"] == "converged"


def test_solve_plot_writes_three_pngs(capsys, tmp_path):
    out_dir = tmp_path / "new" / "plots"
    code, out, _ = run_main(capsys, *FAST, "--plot", str(out_dir), "--json")
    assert code == 0
    res = last_json(out)
    assert sorted(res["plots"]) == sorted(str(out_dir / f) for f in solve_cmd.PLOT_FILES)
    for name in ("states_inputs.png", "joint_plane.png", "ee_plane.png"):
        data = (out_dir / name).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 20_000, name


def test_solve_grid_options(capsys):
    # --dt and --N together: t_f = N dt
    code, out, _ = run_main(capsys, *FAST, "--N", "20", "--json")
    assert code == 0
    res = last_json(out)
    assert res["N"] == 20 and res["t_final"] == pytest.approx(2.0)
    # only --N keeps the report's 3 s
    code, out, _ = run_main(
        capsys, "solve", "--ocp", "terminal-penalty", "--integrator", "heun", "--N", "25", "--json"
    )
    res = last_json(out)
    assert code == 0 and res["N"] == 25 and res["h"] == pytest.approx(0.12)
    assert res["t_final"] == pytest.approx(3.0)


def test_solve_rest_to_rest_options_and_bounds():
    parser = cli.build_parser()
    args = parser.parse_args(
        cli._glue_vector_values(
            [*FAST, "--q0", "-pi/2,0.5", "--qgoal", "pi/2,0", "--umax", "800,700", "--vmax", "3"]
        )
    )
    model, report = solve_options.load_model(args)
    ocp = ocp_options.build_ocp(args, model, report)
    np.testing.assert_allclose(ocp.x0, [-np.pi / 2, 0.5, 0, 0])
    np.testing.assert_allclose(ocp.x_goal, [np.pi / 2, 0, 0, 0])
    np.testing.assert_allclose(ocp.u_upper, [800, 700])
    np.testing.assert_allclose(ocp.u_lower, [-800, -700])
    np.testing.assert_allclose(ocp.x_upper[2:], [3, 3])
    assert np.all(np.isinf(ocp.x_upper[:2])) or np.all(ocp.x_upper[:2] > 30)
    assert (ocp.N, ocp.h, ocp.integrator) == (30, 0.1, "heun")


def test_solve_weights_and_closed_form_model(capsys):
    code, out, err = run_main(capsys, *FAST, "--model", "closed-form", "--json")
    assert code == 0, err
    closed = last_json(out)
    code, out, _ = run_main(capsys, *FAST, "--json")
    pin_res = last_json(out)
    assert closed["model"] == "two_link_closed_form" and pin_res["model"] == "two_link_arm"
    # the packaged URDF is the closed form with unrounded parameters: same optimum
    assert closed["objective"] == pytest.approx(pin_res["objective"], rel=1e-7)
    np.testing.assert_allclose(closed["x_final"], pin_res["x_final"], atol=1e-6)
    # a larger input weight gives a larger objective at the same settings
    code, out, _ = run_main(capsys, *FAST, "--R", "1", "--json")
    assert code == 0 and last_json(out)["objective"] > pin_res["objective"]


def test_solve_free_time_with_piqp(capsys):
    code, out, err = run_main(capsys, "solve", "--ocp", "min-time", "--qp-solver", "piqp", "--json")
    assert code == 0, err
    res = last_json(out)
    assert res["status"] == "converged" and res["free_time"] is True and res["N"] == 100
    assert 0.1 < res["t_final"] < 3.0  # faster than the fixed-time problems
    assert res["objective"] == pytest.approx(res["t_final"])
    assert res["terminal_error"] < 1e-8  # a hard terminal constraint


def test_solve_not_converged_exits_1_with_one_line(capsys):
    code, out, err = run_main(capsys, *FAST, "--max-iter", "1", "--json")
    assert code == 1
    assert last_json(out)["status"] == "max_iter"
    assert len(err.strip().splitlines()) == 1 and "did not converge" in err


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--dt", "0"], "--dt"),
        (["--N", "-3"], "--N"),
        (["--N", "abc"], "--N"),
        (["--q0", "1,2,3"], "--q0 has 3 values"),
        (["--x0", "1,2"], "--x0 has 2 values"),
        (["--umax", "nan"], "--umax"),
        (["--umax", "-5"], "--umax must be positive"),
        (["--qp-solver", "nope"], "unknown QP solver 'nope'"),
        (["--tf-max", "2"], "--tf-max"),
        (["--dt", "10"], "longer than"),
        (["--tol", "0"], "--tol"),
        (["--model", "closed-form", "--robot", "ur5"], "closed-form"),
        (["--robot", "nope"], "unknown robot"),
    ],
)
def test_solve_bad_inputs_one_line_no_traceback(capsys, extra, message):
    code, out, err = run_main(capsys, *FAST, *extra)
    assert code == cli.EXIT_USAGE
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("arm-sqp: error:") and message in err
    assert "Traceback" not in err and out == ""


@pytest.mark.parametrize(
    "argv, message",
    [
        (["solve", "--ocp", "nope"], "invalid choice: 'nope'"),
        (["solve"], "--ocp"),
        (["solve", "--ocp", "min-time", "--dt", "0.1"], "free final time"),
        (["compare", "--what", "nothing"], "invalid choice"),
    ],
)
def test_bad_commands_one_line(capsys, argv, message):
    code, _, err = run_main(capsys, *argv)
    assert code == cli.EXIT_USAGE
    assert len(err.strip().splitlines()) == 1 and message in err and "Traceback" not in err


def test_default_start_goal_of_other_arms():
    class Fake:
        nq = 3
        model = None
        position_lower = np.array([-1.0, -np.inf, 0.0])
        position_upper = np.array([1.0, np.inf, 0.2])

    x0, xg = ocp_options.default_start_goal(Fake(), report_arm=False)
    np.testing.assert_allclose(x0, np.zeros(6))
    # toward the middle of the range, at most 0.5 and at most a quarter of the range
    np.testing.assert_allclose(xg, [0.5, 0.5, 0.05, 0, 0, 0])


def test_compare_integrators_json_and_figures(capsys, tmp_path):
    code, out, err = run_main(
        capsys, "compare", "--what", "integrators", "--qp-solver", "piqp", "--out",
        str(tmp_path), "--json",
    )  # fmt: skip
    assert code == 0, err
    res = last_json(out)
    assert len(res["runs"]) == 8
    combos = {(r["ocp"], r["integrator"], r["N"]) for r in res["runs"]}
    assert combos == {
        (o, i, n)
        for o in ("terminal-constraint", "terminal-penalty")
        for i in ("heun", "rk4")
        for n in (60, 30)
    }
    assert all(r["status"] == "converged" and r["t_final"] == 3.0 for r in res["runs"])
    for r in res["runs"]:
        if r["ocp"] == "terminal-constraint":
            assert r["terminal_error"] < 1e-8
        else:
            assert 1e-4 < r["terminal_error"] < 2e-2
    assert len(res["figures"]) == 2
    for path in res["figures"]:
        assert (tmp_path / path.split("/")[-1]).stat().st_size > 50_000
