"""What a newcomer missed: the install hint for the optional QP solvers, progress and a time
limit for long runs, a terminal error that is the solution's (the input rollout apart), and
open-loop figures that show bounds, goals and the optimal final time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import qpsolvers

from arm_sqp import LagrangianArm, SolverError
from arm_sqp.cli import progress as progress_module
from arm_sqp.cli.solve import describe_ocp, plot_title
from arm_sqp.errors import InputError
from arm_sqp.ocp import REPORT_GOAL, make_ocp
from arm_sqp.qp import make_backend
from arm_sqp.sqp import SQPOptions, SQPSolver
from arm_sqp.viz import plots
from cli_helpers import last_json, run_main
from test_plots import rest_to_rest

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
SOLVE = ["solve", "--ocp", "terminal-penalty", "--model", "closed-form", "--N", "20"]
ARM = LagrangianArm.exact()


# -- optional QP solvers -------------------------------------------------------------------------
def test_missing_optional_qp_solver_says_how_to_install(monkeypatch, capsys):
    monkeypatch.setattr(qpsolvers, "available_solvers", ["osqp"])
    with pytest.raises(SolverError, match=r'pip install "arm-sqp\[qp\]"'):
        make_backend("piqp")
    code, out, err = run_main(capsys, *SOLVE, "--qp-solver", "piqp")
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and 'pip install "arm-sqp[qp]"' in err
    with pytest.raises(SolverError, match="unknown QP solver 'nosuch'"):
        make_backend("nosuch")  # a name that is no extra keeps the plain message


def test_readme_names_the_qp_extra():
    assert 'pip install "arm-sqp[qp]"' in README


# -- progress, --verbose, --time-limit -----------------------------------------------------------
def test_progress_line_only_on_a_terminal_or_when_forced(monkeypatch, capsys):
    monkeypatch.setattr(progress_module, "DELAY_S", 0.0)
    monkeypatch.delenv("ARM_SQP_PROGRESS", raising=False)
    code, _, err = run_main(capsys, *SOLVE)
    assert code == 0 and "\r" not in err  # stderr is not a terminal here
    monkeypatch.setenv("ARM_SQP_PROGRESS", "1")
    p = progress_module.Progress(delay=0.0)
    assert p.enabled
    code, out, err = run_main(capsys, *SOLVE, "--json")
    assert code == 0
    assert f"\rsolve: iteration 1/{SQPOptions().max_iter}, f = " in err
    assert err.endswith("\r")  # the line is erased at the end
    assert last_json(out)["status"] == "converged"  # stdout stays clean JSON


def test_time_limit_has_its_own_status(capsys):
    code, out, err = run_main(capsys, *SOLVE, "--time-limit", "1e-9", "--json")
    assert code == 1
    res = last_json(out)
    assert res["status"] == "time_limit" and res["iterations"] == 0
    assert "time_limit" in err and "time limit 1e-09 s" in err
    code, _, err = run_main(capsys, *SOLVE, "--time-limit", "-1")
    assert code == 2 and "--time-limit must be positive" in err
    with pytest.raises(InputError, match="time_limit"):
        SQPOptions(time_limit=0.0)
    ocp = make_ocp("terminal-penalty", ARM, N=20, h=0.15)
    assert SQPSolver(ocp, SQPOptions(time_limit=60.0)).solve().converged


def test_closed_loop_verbose_prints_one_line_per_sample(capsys):
    argv = ["closed-loop", "--model", "closed-form", "--N", "20", "--max-samples", "5"]
    code, out, err = run_main(capsys, *argv, "--verbose", "--json")
    assert code == 1
    res = last_json(out)
    lines = [line for line in err.splitlines() if line.startswith("sample ")]
    assert len(lines) == res["samples_run"] == 5
    assert lines[0].startswith("sample    1  t =   0.10 s  ||x - x_goal|| = ")
    last_error = float(lines[-1].split("= ")[2].split()[0])
    assert last_error == pytest.approx(res["final_error"], rel=1e-3)
    code, out, _ = run_main(capsys, *argv, "--verbose")
    assert sum(line.startswith("sample ") for line in out.splitlines()) == 5


# -- terminal error -------------------------------------------------------------------------------
def test_terminal_error_is_the_nodes_and_the_rollout_is_reported_apart(capsys):
    code, out, _ = run_main(capsys, *SOLVE, "--max-iter", "2", "--json")
    assert code == 1
    res = last_json(out)
    nodes = np.linalg.norm(np.array(res["x_final"]) - REPORT_GOAL)
    rollout = np.linalg.norm(np.array(res["x_final_simulated"]) - REPORT_GOAL)
    assert res["terminal_error"] == pytest.approx(nodes, rel=1e-12)
    assert res["rollout_terminal_error"] == pytest.approx(rollout, rel=1e-12)
    assert abs(nodes - rollout) > 1e-3  # an unconverged iterate: the two differ
    code, out, _ = run_main(capsys, *SOLVE)
    assert "|x_N - goal|" in out and "(last node of the solution)" in out
    assert "(inputs U simulated from x0)" in out


# -- open-loop figures ----------------------------------------------------------------------------
def test_position_panels_have_goal_lines():
    run = rest_to_rest([-5.0, -4.0, 0.0, 0.0], REPORT_GOAL)
    fig = plots.plot_states_inputs({"a": run}, ARM, goal=REPORT_GOAL)
    axes = np.array(fig.axes).reshape(2, 3)
    for i in range(2):
        levels = [line.get_ydata()[0] for line in axes[i, 0].lines[1:]]
        assert levels == [pytest.approx(REPORT_GOAL[i])]
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert "goal" in labels


def test_comparison_input_panels_have_the_torque_bounds():
    runs = {"a": rest_to_rest([-5.0, -4.0, 0.0, 0.0], REPORT_GOAL)}
    fig = plots.plot_comparison(runs, ARM, u_bounds=(np.array([-800.0, -900.0]), 1000.0))
    inputs = [ax for ax in fig.axes if ax.get_ylabel().startswith(r"$\tau")]
    assert len(inputs) == 2
    levels = [sorted(line.get_ydata()[0] for line in ax.lines[1:]) for ax in inputs]
    assert levels == [[-800.0, 1000.0], [-900.0, 1000.0]]
    default = plots.plot_comparison(runs, ARM)  # the model's effort limits
    ax = [a for a in default.axes if a.get_ylabel().startswith(r"$\tau")][0]
    assert sorted(line.get_ydata()[0] for line in ax.lines[1:]) == [-1000.0, 1000.0]


def test_free_time_title_has_the_optimal_final_time_and_one_integrator_spelling():
    ocp = make_ocp("min-time", ARM, N=20)
    res = SQPSolver(ocp).solve()
    title = plot_title(ocp, res)
    assert f"optimal t_f = {res.t_final:.4g} s" in title
    assert "Heun, N = 20" in title and "heun" not in title
    fixed = make_ocp("terminal-penalty", ARM, N=20, h=0.15)
    assert describe_ocp(fixed).startswith("RK4, N = 20")
    assert "optimal" not in plot_title(fixed, SQPSolver(fixed).solve())


@pytest.mark.parametrize(
    "value, tol, shown",
    [(9.955e-4, 1e-3, "9.96e-04"), (1.04e-3, 1e-3, "1.0e-03"), (9.99996e-4, 1e-3, "9.99996e-04")],
)
def test_errors_are_never_rounded_across_the_tolerance(value, tol, shown):
    text = plots.format_error(value, tol)
    assert text == shown
    assert (float(text) < tol) == (value < tol)


def test_closed_loop_titles_use_the_tolerance_safe_format():
    from arm_sqp.viz import plots_closed_loop

    class Cfg:
        tol = 1e-3

    class Res:
        config, final_error, final_measured_error = Cfg, 9.955e-4, 1.2e-3

    text = plots_closed_loop.errors_text(Res)
    assert "true 9.96e-04" in text and "1.0e-03" not in text and "measured 1.2e-03" in text
