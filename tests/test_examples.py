"""Every script in ``examples/`` runs in its quick mode and prints what it computed.

Each runs as a user would run it -- a fresh interpreter in an unrelated folder -- and the test
reads its printed results back: table rows, statuses, errors and times must be there and make
sense, and every figure or page it announces must exist.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
NUMBER = r"[-+]?\d+(?:\.\d*)?(?:e[-+]?\d+)?"

pytestmark = pytest.mark.slow


def run_example(name: str, tmp_path: Path, *args: str, quick: bool = True) -> str:
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *(["--quick"] * quick), "--out", str(out), *args],
        cwd=tmp_path, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, f"{name} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc.stdout


def written_files(stdout: str, tmp_path: Path, count: int) -> list[Path]:
    """The PNG figures (and HTML pages) the script says it wrote, all under ``tmp_path``."""
    files = sorted((tmp_path / "out").glob("*"))
    assert len(files) == count, files
    for f in files:
        assert f.stat().st_size > 10_000, f
        assert f.suffix in (".png", ".html")
        if f.suffix == ".png":
            assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return files


def test_every_example_is_tested():
    scripts = {p.name for p in EXAMPLES.glob("*.py")}
    tested = {"library_calls.py", "urdf_swap_in.py", "rti_closed_loop.py",
              "compare_closed_form.py", "offset_free.py"}  # fmt: skip
    assert scripts == tested


def test_readme_lists_every_example():
    readme = (EXAMPLES.parent / "README.md").read_text()
    for script in EXAMPLES.glob("*.py"):
        assert f"examples/{script.name}" in readme, script.name


def table_rows(stdout: str, arm: str) -> dict[str, list[str]]:
    block = stdout.split(f"\n{arm}:", 1)[1].split("figure:", 1)[0]
    rows = {}
    for line in block.splitlines():
        parts = line.split()
        if parts and parts[0] in ("terminal-constraint", "terminal-penalty", "min-time",
                                  "energy-time"):  # fmt: skip
            rows[parts[0]] = parts[1:]
    return rows


def test_library_calls(tmp_path):
    out = run_example("library_calls.py", tmp_path)  # then ur5
    report = table_rows(out, "two_link_arm")
    assert set(report) == {"terminal-constraint", "terminal-penalty", "min-time", "energy-time"}
    for name, (status, iters, objective, t_f, ms) in report.items():
        assert status == "converged", name
        assert 1 <= int(iters) < 60 and float(objective) > 0 and float(ms) > 0
        if name.startswith("terminal"):
            assert float(t_f) == pytest.approx(3.0)  # the report's fixed 3 s horizon
        else:
            assert 0.5 < float(t_f) < 10.0
    # the penalty problem relaxes the terminal constraint: never a higher optimum
    assert float(report["terminal-penalty"][2]) <= float(report["terminal-constraint"][2])
    other = table_rows(out, "ur5")
    assert set(other) == {"terminal-constraint", "terminal-penalty"}
    assert all(row[0] == "converged" for row in other.values())
    written_files(out, tmp_path, 2)


def test_urdf_swap_in_panda_with_locked_fingers(tmp_path):
    out = run_example("urdf_swap_in.py", tmp_path)
    assert "whole panda URDF refused" in out and "mimic joint" in out
    assert "panda: 7 joints" in out
    assert "locked joints: ['panda_finger_joint1', 'panda_finger_joint2']" in out
    eig = float(re.search(rf"smallest eigenvalue ({NUMBER})", out).group(1))
    assert eig > 0  # B is positive definite
    solve = re.search(rf"solve: (\w+), (\d+) SQP iterations.*\| = ({NUMBER})", out)
    assert solve.group(1) == "converged" and float(solve.group(3)) < 1e-4
    loop = re.search(rf"closed loop: (\w+) after (\d+) samples, final error ({NUMBER})", out)
    assert loop.group(1) == "converged" and float(loop.group(3)) < 1e-3
    written_files(out, tmp_path, 1)


def test_urdf_swap_in_by_path(tmp_path):
    from arm_sqp import PACKAGED_URDF

    out = run_example("urdf_swap_in.py", tmp_path, str(PACKAGED_URDF))
    assert "two_link_arm: 2 joints ['joint1', 'joint2'], end effector 'ee'" in out
    assert "locked joints: none" in out
    assert re.search(r"closed loop: converged after \d+ samples", out)


def test_rti_closed_loop(tmp_path):
    out = run_example(
        "rti_closed_loop.py", tmp_path, "--scenario", "mismatch+noise", "--max-samples", "30"
    )
    assert "initial solve: converged" in out
    m = re.search(rf"mismatch\+noise: not converged; (\d+) samples .* final error ({NUMBER})", out)
    assert int(m.group(1)) == 30  # --max-samples 30 (quick mode: at most 40), not at the goal
    assert float(m.group(2)) < 7.0  # closer than the start (|x0 - x_goal| = 7.6)
    assert "fallback samples (QP not used, previous plan applied): 0" in out
    for phase in ("prepare", "feedback", "plant step"):
        median, p99, worst = map(float, re.search(rf"{phase}\s+({NUMBER})\s+({NUMBER})\s+"
                                                  rf"({NUMBER})", out).groups())  # fmt: skip
        assert 0 < median <= p99 <= worst
    files = written_files(out, tmp_path, 3)
    page = next(f for f in files if f.suffix == ".html")
    assert page.stat().st_size > 500_000 and "<script" in page.read_text()  # self-contained


def test_rti_closed_loop_stops_as_the_command_line_does(tmp_path):
    """The stay rule of ``arm-sqp closed-loop`` (within 1e-3 for 1 s), not the first crossing:
    the nominal loop ends where the library's does (the report's arm, the same controller),
    and the noisy loop, whose error dips below 1e-3 without staying, runs all its samples."""
    from arm_sqp.mpc import ClosedLoopConfig, run_closed_loop

    out = run_example("rti_closed_loop.py", tmp_path, "--scenario", "nominal", quick=False)
    m = re.search(
        rf"nominal: converged at ({NUMBER}) s \(within 0.001 for 1 s\); (\d+) samples", out
    )
    assert m, out
    ref = run_closed_loop(ClosedLoopConfig())  # what arm-sqp closed-loop runs
    assert ref.converged and float(m.group(1)) == round(ref.convergence_time_s, 1)
    assert int(m.group(2)) == ref.samples_run
    out = run_example(
        "rti_closed_loop.py", tmp_path, "--scenario", "mismatch+noise", "--max-samples", "100",
        quick=False,
    )  # fmt: skip
    m = re.search(r"mismatch\+noise: not converged \(below 0.001 first at .*\); (\d+) samples", out)
    assert m and int(m.group(1)) == 100, out


def test_compare_closed_form(tmp_path):
    out = run_example("compare_closed_form.py", tmp_path)
    rows = dict(re.findall(rf"^\s*(B|C|G|ddq)\s+({NUMBER})\s+{NUMBER}$", out, re.M))
    assert set(rows) == {"B", "C", "G", "ddq"}
    assert all(float(err) < 1e-10 for err in rows.values()), rows
    table_c = float(re.search(rf"^\s*C\s+{NUMBER}\s+({NUMBER})$", out, re.M).group(1))
    assert table_c > 1.0  # Table I's sign flips C
    drifts = dict(re.findall(rf"^\s+(Pinocchio|closed form, c1 = \+25|Table I, c1 = -25)\s+"
                             rf"({NUMBER})$", out, re.M))  # fmt: skip
    assert float(drifts["Pinocchio"]) < 1e-8
    assert float(drifts["closed form, c1 = +25"]) < 1e-8
    assert float(drifts["Table I, c1 = -25"]) > 1e-3
    assert "sign of c1 that conserves energy: c1 = +25" in out
    written_files(out, tmp_path, 1)


def test_offset_free(tmp_path):
    """The 3-link arm with its inertias x0.9: no estimator stays off the goal, the EKF with the
    input disturbance converges (positions only too) with the offset at the true model error."""
    out = run_example("offset_free.py", tmp_path)
    rows = {}
    for line in out.splitlines():
        m = re.match(r"\s*(.+?)\s+(converged|max_samples)\s+(\S+)\s+(" + NUMBER + ")", line)
        if m:
            rows[m[1].strip()] = (m[2], float(m[4]))
    assert rows["no estimator"][0] == "max_samples" and rows["no estimator"][1] > 0.05
    for label in ("ekf + input disturbance", "positions measured only"):
        assert rows[label][0] == "converged" and rows[label][1] < 1e-3, rows
    d_hat = re.search(r"d_hat = \[(.*?)\]", out)[1].split()
    truth = re.search(r"true model error\s+= \[(.*?)\]", out)[1].split()
    assert np.allclose([float(v) for v in d_hat], [float(v) for v in truth], atol=1e-3)
    written_files(out, tmp_path, 2)
