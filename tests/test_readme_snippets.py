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
