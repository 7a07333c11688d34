"""``arm-sqp terminal`` and ``--terminal lqr`` (issue 13) from the command line."""

from __future__ import annotations

import numpy as np

from cli_helpers import last_json, run_main


def test_terminal_json(capsys, tmp_path):
    png = tmp_path / "xf.png"
    code, out, _ = run_main(capsys, "terminal", "--json", "--samples", "500", "--plot", str(png))
    assert code == 0 and png.stat().st_size > 10_000
    d = last_json(out)
    P, K = np.array(d["P"]), np.array(d["K"])
    assert P.shape == (4, 4) and np.allclose(P, P.T) and K.shape == (2, 4)
    assert np.all(np.linalg.eigvalsh(P) > 0) and d["alpha"] > 0
    assert d["riccati_residual"] < 1e-9 and d["spectral_radius_A_plus_BK"] < 1
    cert = d["certificate"]
    assert cert["holds"] and cert["samples"] == 500 and cert["worst_margin"] >= 0


def test_terminal_without_margin_finds_no_region(capsys):
    code, out, err = run_main(capsys, "terminal", "--method", "lqr", "--samples", "200")
    assert code == 1 and "no terminal region found" in out


def test_terminal_bad_inputs(capsys):
    for argv, what in (
        (("terminal", "--kappa", "-1"), "kappa"),
        (("terminal", "--samples", "0"), "--samples"),
        (("terminal", "--plot", "x.txt"), ".png"),
        (("solve", "--ocp", "min-time", "--terminal", "lqr"), "free final time"),
        (("closed-loop", "--terminal", "lqr", "--ee-goal", "1,0,1"), "--ee-goal"),
    ):
        code, _, err = run_main(capsys, *argv)
        assert code == 2 and what in err and len(err.strip().splitlines()) == 1, (argv, err)


def test_solve_with_terminal_lqr(capsys):
    code, out, _ = run_main(
        capsys, "solve", "--ocp", "terminal-penalty", "--terminal", "lqr", "--N", "50", "--json"
    )
    d = last_json(out)
    assert code == 0 and d["status"] == "converged"
    ti = d["terminal_ingredients"]
    assert ti["terminal"] == "lqr" and ti["alpha"] > 0
