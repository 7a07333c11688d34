"""``arm-sqp demo``: the whole report from one command (about 20-40 s)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from arm_sqp.cli import app as cli
from arm_sqp.cli import demo
from arm_sqp.mpc.closed_loop import SCENARIOS

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
EXPECTED_PNGS = [
    "compare_integrators_terminal-constraint.png",
    "compare_integrators_terminal-penalty.png",
    "compare_ocps.png",
    *(
        f"ocp_{ocp}/{name}"
        for ocp in ("terminal-constraint", "terminal-penalty", "min-time", "energy-time")
        for name in ("states_inputs.png", "joint_plane.png", "ee_plane.png")
    ),
    *(f"closed_loop_{s.replace('+', '_')}.png" for s in SCENARIOS),
    "closed_loop_scenarios.png",
    "closed_loop_approach.png",
    "closed_loop_convergence.png",
]


@pytest.mark.slow
def test_demo_writes_every_figure_and_the_page_and_passes(capsys, tmp_path):
    out_dir = tmp_path / "out"
    code = cli.main(["demo", "--out", str(out_dir), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    res = json.loads(out.strip().splitlines()[-1])
    assert res["ok"] is True and res["failures"] == []
    assert res["model"] == "pinocchio" and res["qp_solver"] == "osqp"
    written = sorted(p.relative_to(out_dir).as_posix() for p in out_dir.rglob("*") if p.is_file())
    assert written == sorted([*EXPECTED_PNGS, demo.HTML_FILE])
    assert sorted(res["files"]) == sorted(str(out_dir / f) for f in written)
    for name in EXPECTED_PNGS:
        data = (out_dir / name).read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 30_000, name
    html = (out_dir / demo.HTML_FILE).read_text(encoding="utf-8")
    assert len(html) > 500_000 and '<script src="http' not in html
    assert len(res["open_loop"]) == 11
    assert all(r["status"] == "converged" for r in res["open_loop"])
    loops = {r["scenario"]: r for r in res["closed_loop"]}
    assert list(loops) == list(SCENARIOS)
    for name in ("nominal", "mismatch"):
        assert loops[name]["converged"] and loops[name]["final_error"] < 1e-3
    for r in loops.values():
        assert r["max_input_violation"] == 0.0
        assert r["final_error"] < demo.NOISE_BAND * 1e-3 * 2


@pytest.mark.slow
def test_demo_text_output_lists_the_tables_and_files(capsys, tmp_path):
    code = cli.main(["demo", "--out", str(tmp_path), "--model", "closed-form",
                     "--qp-solver", "piqp"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    for scenario in SCENARIOS:
        assert any(line.startswith(scenario + " ") for line in out.splitlines()), scenario
    assert "time to converge [s]" in out and "feedback median [ms]" in out
    assert "model path closed-form, QP solver piqp" in out.splitlines()[0]
    assert (
        "open loop (SQP from its default guess: the rollout; (20) polished, long moves "
        "also from the swings; (22) the best start)"
    ) in out
    assert f"files in {tmp_path.resolve()}/" in out
    assert "closed_loop_nominal.html" in out and out.strip().splitlines()[-1].startswith("done")


def test_noise_band_rule():
    """Noise runs pass without converging only within the band; exact-state runs never."""

    class Cfg:
        def __init__(self, noise: bool):
            self.noise_std, self.has_noise = 1e-3, noise

    class Res:
        def __init__(self, noise: bool, err: float, conv: bool = False, viol: float = 0.0):
            self.config, self.final_error, self.converged = Cfg(noise), err, conv
            self.max_input_violation, self.X = viol, np.zeros((3, 4))

    assert demo.scenario_problems(Res(True, 5e-3)) == []
    assert demo.scenario_problems(Res(True, 5e-2)) != []
    assert demo.scenario_problems(Res(False, 2e-3)) != []
    assert demo.scenario_problems(Res(False, 5e-4, conv=True)) == []
    assert demo.scenario_problems(Res(True, 5e-4, conv=True, viol=1.0)) != []
