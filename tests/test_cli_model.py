"""``arm-sqp model``: its JSON output against the closed form, and the top-level options."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from arm_sqp import LagrangianArm, __version__
from arm_sqp.cli import app as cli
from arm_sqp.cli import args as cli_args
from cli_helpers import last_json


def run_cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "arm_sqp.cli", *argv], capture_output=True, text=True, timeout=60
    )


def test_model_json_matches_closed_form():
    proc = run_cli("model", "--json", "--q", "0.3,0.7", "--v", "0.1,0.2")
    assert proc.returncode == 0, proc.stderr
    out = last_json(proc.stdout)
    q, v = np.array([0.3, 0.7]), np.array([0.1, 0.2])
    exact = LagrangianArm.exact()
    c2 = np.cos(0.7)
    B = [[200.01 + 50 * c2, 23.5 + 25 * c2], [23.5 + 25 * c2, 122.5]]  # eq. 8 written out
    np.testing.assert_allclose(out["B"], B, rtol=1e-12)
    np.testing.assert_allclose(out["B"], exact.mass_matrix(q), rtol=1e-12)
    np.testing.assert_allclose(out["C"], exact.coriolis_matrix(q, v), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(out["G"], exact.gravity(q), rtol=1e-12)
    np.testing.assert_allclose(out["ddq"], exact.forward_dynamics(q, v, [0, 0]), rtol=1e-9)
    np.testing.assert_allclose(out["end_effector"], exact.end_effector(q), atol=1e-12)
    assert out["q"] == [0.3, 0.7] and out["v"] == [0.1, 0.2] and out["tau"] == [0.0, 0.0]
    assert out["joint_names"] == ["joint1", "joint2"]
    assert out["armature"] == [100.0, 99.0]
    assert out["end_effector_frame"] == "ee"
    np.testing.assert_allclose(out["velocity_limit"], [1.5 * np.pi] * 2)
    assert out["effort_limit"] == [1000.0, 1000.0]


def test_model_defaults_pi_expressions_and_negative_values(capsys):
    assert cli.main(["model", "--json"]) == 0
    zero = last_json(capsys.readouterr().out)
    assert zero["q"] == [0.0, 0.0] and zero["v"] == [0.0, 0.0]
    np.testing.assert_allclose(zero["G"], [784.8 + 245.25, 245.25])
    # values starting with '-' are values, not options; pi expressions are evaluated
    assert cli.main(["model", "--json", "--q", "-pi/2,pi", "--v", "-1,-2", "--tau", "-3,4"]) == 0
    out = last_json(capsys.readouterr().out)
    assert out["q"] == [-np.pi / 2, np.pi] and out["v"] == [-1.0, -2.0]
    assert out["tau"] == [-3.0, 4.0]
    np.testing.assert_allclose(out["end_effector"], [0.0, 0.0, 0.0], atol=1e-12)


def test_model_text_output(capsys):
    assert cli.main(["model", "--q", "pi/2,0"]) == 0
    text = capsys.readouterr().out
    for label in ("B(q)", "C(q, dq)", "G(q)", "armature", "joint1, joint2", "end effector 'ee'"):
        assert label in text
    assert "[0. 0. 2.]" in text  # straight up: the end effector is 2 m above the base


def test_model_robot(capsys):
    assert cli.main(["model", "--robot", "panda", "--json", "--lock", "panda_joint7"]) == 0
    out = last_json(capsys.readouterr().out)
    assert len(out["joint_names"]) == 6 and "panda_joint7" not in out["joint_names"]
    assert out["locked_joints"] == ["panda_finger_joint1", "panda_finger_joint2", "panda_joint7"]
    assert out["end_effector_frame"] == "panda_hand_tcp"
    B = np.array(out["B"])
    assert B.shape == (6, 6) and np.linalg.eigvalsh(B).min() > 0
    assert cli.main(["model", "--robot", "ur5", "--json", "--ee", "ee_link"]) == 0
    assert last_json(capsys.readouterr().out)["end_effector_frame"] == "ee_link"


def test_model_urdf_option(capsys):
    from arm_sqp import PACKAGED_URDF

    assert cli.main(["model", "--urdf", str(PACKAGED_URDF), "--json", "--lock", "joint2"]) == 0
    out = last_json(capsys.readouterr().out)
    assert out["joint_names"] == ["joint1"] and out["locked_joints"] == ["joint2"]


def test_version_and_help(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip().startswith(f"arm-sqp {__version__}")
    assert cli.main(["--help"]) == 0
    text = capsys.readouterr().out
    for command in ("model", "solve", "compare", "closed-loop", "demo"):
        assert command in text
    assert cli.main(["model", "--help"]) == 0
    assert "--robot" in capsys.readouterr().out


def test_python_m_arm_sqp_is_the_command() -> None:
    """``python -m arm_sqp`` runs the same command line, exit codes included."""
    run = [sys.executable, "-m", "arm_sqp"]
    done = subprocess.run([*run, "--version"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip().startswith(f"arm-sqp {__version__}")
    bad = subprocess.run([*run, "solve", "--ocp", "bogus"], capture_output=True, text=True)
    assert bad.returncode == 2 and "invalid choice: 'bogus'" in bad.stderr
    assert "Traceback" not in bad.stderr and len(bad.stderr.strip().splitlines()) <= 2


@pytest.mark.parametrize(
    ("text", "value"),
    [("pi/2", np.pi / 2), ("-pi", -np.pi), ("2*pi/3", 2 * np.pi / 3), ("-(1+2)*3", -9.0),
     ("1e-3", 1e-3), (".5", 0.5), (" 3 ", 3.0), ("--1", 1.0)],
)  # fmt: skip
def test_number_parser(text, value):
    assert cli_args.parse_number(text) == pytest.approx(value, rel=1e-15)


def test_vector_parser():
    np.testing.assert_array_equal(cli_args.parse_vector("0.3, -pi/2,1"), [0.3, -np.pi / 2, 1.0])
    with pytest.raises(ValueError, match="empty"):
        cli_args.parse_vector("1,,2")


def test_console_script_declared():
    from importlib.metadata import entry_points

    scripts = {e.name: e.value for e in entry_points(group="console_scripts")}
    assert scripts.get("arm-sqp") == "arm_sqp.cli:main"
