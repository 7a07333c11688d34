"""``arm-sqp closed-loop``: JSON result and exit code, figures, the Meshcat page rendered by
headless Chromium, the live viewer without a terminal, and refused inputs.

Runs use ``--model closed-form`` (about a second each) except where the Pinocchio default is
the point.
"""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp.cli import app as cli
from arm_sqp.cli import args as cli_args
from arm_sqp.ocp import REPORT_GOAL, REPORT_X0
from cli_helpers import last_json, run_main
from test_viewer import link_pixels, meshcat_servers, needs_chromium, screenshot

CF = ["closed-loop", "--model", "closed-form"]
SUMMARY_KEYS = {
    "converged", "samples_run", "max_samples", "convergence_time_s", "final_error",
    "final_measured_error", "first_below_tol_s", "status", "rti_ms", "feedback_ms", "prepare_ms",
    "deadline_misses", "qp_backend_iterations", "max_input_violation", "fallback_samples",
    "scenario", "model", "N", "h", "sample_time", "apply", "stop_on", "converge",
}  # fmt: skip


def test_json_fields_and_exit_code_of_a_converged_run(capsys):
    code, out, err = run_main(capsys, *CF, "--scenario", "mismatch", "--json")
    assert code == 0, err
    res = last_json(out)
    assert set(res) >= SUMMARY_KEYS
    assert res["scenario"] == "mismatch" and res["model"] == "closed-form"
    # the report's Table III by default
    assert res["N"] == 60 and res["h"] == 0.05 and res["sample_time"] == 0.1
    assert res["substeps"] == 1 and res["apply"] == "plan"
    assert res["stop_on"] == "true" and res["converge"] == "stay" and res["stay_time_s"] == 1.0
    assert res["converged"] is True and res["status"] == "converged"
    assert res["final_error"] < 1e-3 and res["final_measured_error"] == res["final_error"]
    assert 7.9 <= res["convergence_time_s"] <= 8.5  # the report's 8.1 s
    # it stayed within the tolerance for 1 s (10 samples) after converging
    assert res["samples_run"] == round(res["convergence_time_s"] / 0.1) + 10
    # (deadline misses depend on the machine's load: counted in tests/test_sample_time.py)
    assert isinstance(res["deadline_misses"], int) and res["deadline_misses"] >= 0
    assert res["x0"] == REPORT_X0.tolist() and res["x_goal"] == REPORT_GOAL.tolist()
    assert np.linalg.norm(np.array(res["x_final"]) - REPORT_GOAL) == pytest.approx(
        res["final_error"]
    )
    for key in ("rti_ms", "feedback_ms", "prepare_ms"):
        assert 0 < res[key]["median"] <= res[key]["p99"] <= res[key]["max"]
    assert res["feedback_ms"]["median"] < res["rti_ms"]["median"]
    assert res["max_input_violation"] == 0.0 and res["fallback_samples"] == 0
    assert res["files"] == [] and err == ""


def test_not_converged_exits_1_with_one_line(capsys):
    code, out, err = run_main(capsys, *CF, "--max-samples", "5", "--json")
    assert code == cli_args.EXIT_FAILED
    res = last_json(out)
    assert res["converged"] is False and res["status"] == "max_samples"
    assert res["samples_run"] == 5 == res["max_samples"]
    assert res["convergence_time_s"] is None
    assert len(err.strip().splitlines()) == 1 and "did not converge" in err


def test_options_reach_the_controller(capsys):
    code, out, err = run_main(
        capsys, *CF, "--scenario", "noise", "--noise-std", "2e-3", "--seed", "4", "--N", "40",
        "--dt", "0.1", "--substeps", "1", "--sqp-iterations", "2", "--qp-solver", "piqp",
        "--max-samples", "20", "--tol", "1e-2", "--q0", "-pi/2,0", "--qgoal", "pi/2,0", "--json",
        "--sample-time", "0.3", "--apply", "hold", "--stop-on", "measured", "--converge",
        "first",
    )  # fmt: skip
    res = last_json(out)
    assert res["N"] == 40 and res["substeps"] == 1 and res["sqp_iterations"] == 2
    assert res["qp_solver"] == "piqp" and res["noise_std"] == 2e-3 and res["seed"] == 4
    assert res["max_samples"] == 20 and res["tol"] == 1e-2
    assert res["h"] == 0.1 and res["sample_time"] == 0.3 and res["apply"] == "hold"
    assert res["stop_on"] == "measured" and res["converge"] == "first"
    np.testing.assert_allclose(res["x0"], [-np.pi / 2, 0, 0, 0])
    np.testing.assert_allclose(res["x_goal"], [np.pi / 2, 0, 0, 0])
    assert code == (0 if res["converged"] else 1), err


def test_text_output_is_a_short_table(capsys):
    code, out, _ = run_main(capsys, *CF, "--scenario", "nominal")
    assert code == 0
    lines = out.splitlines()
    for key in ("scenario", "plant", "controller", "status", "final error", "RTI step",
                "fallbacks", "deadline misses", "QP (ADMM) iterations"):  # fmt: skip
        assert any(line.startswith(key) for line in lines), key
    assert len(lines) < 25
    assert "h = 0.05 s (3 s horizon), sample 0.1 s (first 2 inputs, 0.05 s each)" in out
    assert "converged at 8." in out and "measured" in out


def test_plot_writes_the_figures(capsys, tmp_path):
    code, out, err = run_main(capsys, *CF, "--scenario", "mismatch+noise", "--plot",
                              str(tmp_path / "figs"), "--json")  # fmt: skip
    assert code == 1, err  # the noisy run does not stay within the tolerance
    files = last_json(out)["files"]
    names = ["closed_loop.png", "states_inputs.png", "approach.png", "convergence.png"]
    assert [p.split("/")[-1] for p in files] == names
    for name in names:
        data = (tmp_path / "figs" / name).read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 50_000


@needs_chromium
@pytest.mark.slow
def test_html_page_shows_the_arm_at_the_goal(capsys, tmp_path):
    """The default Pinocchio model; the page plays the closed loop and ends upright."""
    page = tmp_path / "loop.html"
    code, out, err = run_main(capsys, "closed-loop", "--html", str(page), "--json")
    assert code == 0, err
    assert last_json(out)["model"] == "pinocchio" and last_json(out)["files"] == [str(page)]
    assert meshcat_servers() == []
    html = page.read_text(encoding="utf-8")
    assert len(html) > 500_000 and '<script src="http' not in html
    drawn = link_pixels(screenshot(page, tmp_path))
    counts = {name: int(mask.sum()) for name, mask in drawn.items()}
    assert min(counts.values()) > 500, counts
    # the closed loop ends at the goal q = (pi/2, 0): link 2 (blue) straight above link 1
    rows = {name: np.nonzero(mask)[0].mean() for name, mask in drawn.items()}
    cols = {name: np.nonzero(mask)[1].mean() for name, mask in drawn.items()}
    assert rows["blue"] < rows["orange"]
    assert abs(cols["blue"] - cols["orange"]) < 0.05 * drawn["blue"].shape[1]


def test_meshcat_without_a_terminal_plays_and_closes(capsys):
    code, out, err = run_main(capsys, *CF, "--max-samples", "3", "--meshcat", "--json")
    assert code == cli_args.EXIT_FAILED  # 3 samples do not converge; the viewer part still runs
    res = last_json(out)
    assert res["meshcat_url"].startswith("http://") and "/static/" in res["meshcat_url"]
    assert "meshcat viewer at http://" in err  # with --json the URL goes to stderr
    assert meshcat_servers() == []


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--scenario", "nope"], "invalid choice: 'nope'"),
        (["--scenario", "nominal", "--noise-std", "1e-3"], "noise scenarios only"),
        (["--scenario", "noise", "--noise-std", "-1"], "--noise-std must be >= 0"),
        (["--max-samples", "0"], "--max-samples must be a positive integer"),
        (["--sample-time", "0.12"], "whole multiple of --dt 0.05"),
        (["--stay-time=-1"], "--stay-time"),
        (["--apply", "all"], "invalid choice"),
        (["--N", "0"], "--N"),
        (["--dt", "0"], "--dt"),
        (["--substeps", "-2"], "--substeps"),
        (["--sqp-iterations", "0"], "--sqp-iterations"),
        (["--tol=-1e-3"], "--tol must be positive"),
        (["--seed", "1.5"], "not an integer"),
        (["--qp-solver", "nope"], "unknown QP solver 'nope'"),
        (["--robot", "ur5"], "closed-form"),
        (["--q0", "1,2,3"], "--q0 has 3 values"),
        (["--goal", "1,2"], "--goal has 2 values"),
        (["--q0", "1,2", "--x0", "1,2,0,0"], "not allowed with argument"),
        (["--x0", "nan,0,0,0"], "not a finite number"),
    ],
)
def test_bad_inputs_one_line_no_traceback(capsys, extra, message):
    code, out, err = run_main(capsys, *CF, *extra)
    assert code == cli.EXIT_USAGE
    assert len(err.strip().splitlines()) == 1, err
    assert err.startswith("arm-sqp: error:") and message in err, err
    assert "Traceback" not in err and out == ""


def test_start_at_the_goal_converges_at_once_and_draws_nothing(capsys, tmp_path):
    code, out, err = run_main(capsys, *CF, "--x0", "pi/2,0,0,0", "--plot", str(tmp_path),
                              "--converge", "first", "--json")  # fmt: skip
    assert code == 0
    res = last_json(out)
    assert res["converged"] and res["samples_run"] == 0 and res["files"] == []
    assert res["rti_ms"]["median"] is None
    assert "no figure" in err and list(tmp_path.iterdir()) == []
