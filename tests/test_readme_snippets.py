"""The README's Python blocks run as a newcomer runs them: saved as a script, in a fresh
interpreter, from an unrelated folder (the sweep block with fewer and shorter runs)."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", README, re.S)

pytestmark = pytest.mark.slow


def run_script(source: str, tmp_path: Path) -> str:
    script = tmp_path / "snippet.py"
    script.write_text(source)
    proc = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert proc.returncode == 0, f"{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def block_with(text: str) -> str:
    (block,) = [b for b in BLOCKS if text in b]
    return block


def test_tour_block_runs_and_prints_a_converged_solve(tmp_path):
    out = run_script(block_with("SQPSolver(ocp"), tmp_path).splitlines()
    status, iterations, objective, total = out[0].split()
    assert status == "converged" and int(iterations) > 0
    assert float(objective) > 0 and float(total) > 0
    assert out[1] in ("compiled", "interpreted")


def test_closed_loop_block_runs_on_the_ur5(tmp_path):
    """Python defaults: the UR5's start and goal are its own; the nominal loop converges, the
    mismatched one ends off target and says by how much."""
    out = run_script(block_with("run_closed_loop(config, arm)"), tmp_path).splitlines()
    nominal, mismatch = (line.split(maxsplit=4) for line in out)
    assert nominal[:2] == ["nominal", "converged"] and 5 < float(nominal[2]) < 15
    assert nominal[3] == "False"
    assert mismatch[:4] == ["mismatch", "max_samples", "None", "True"]
    offset = [float(v) for v in mismatch[4].strip("[]").split()]
    assert len(offset) == 6 and max(map(abs, offset)) > 0.01


def test_sweep_block_runs_as_a_script(tmp_path):
    pytest.importorskip("distributed")
    source = block_with("run_sweep(")
    small = source.replace("runs=200", "runs=2").replace(
        '"scenario": "mismatch+noise"}', '"scenario": "mismatch+noise", "max_samples": 5}'
    )
    assert small.count("runs=2,") == 1 and '"max_samples": 5' in small
    out = run_script(small.replace("workers=2", "workers=1"), tmp_path)
    assert (tmp_path / "sweep_report" / "runs.csv").read_text().count("\n") == 3  # header + 2
    assert "success" in out.lower()


def test_terms_block_runs_and_keeps_out_of_the_sphere(tmp_path):
    out = run_script(block_with("ee_goal_ocp("), tmp_path).splitlines()
    assert out[0].startswith("converged")
    assert float(out[1]) >= -1e-6
    assert out[2] == "converged"
