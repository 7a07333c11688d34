"""Every user error raises a specific arm_sqp exception whose message names the problem, and
the command line turns it into one line on stderr, never a traceback."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from arm_sqp import PACKAGED_URDF, Arm, ArmSQPError, InputError, LagrangianArm, ModelError
from arm_sqp.cli import app as cli
from arm_sqp.cli import args as cli_args

URDF = PACKAGED_URDF.read_text()

_LINKS = '<link name="base"/><link name="l1"><inertial><mass value="1"/>' + (
    '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
)


def _robot(joint: str) -> str:
    return f'<?xml version="1.0"?><robot name="r">{_LINKS}{joint}</robot>'


def _write(tmp_path, text: str, name: str = "robot.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


# -- URDF problems ---------------------------------------------------------------------------
def test_missing_file(tmp_path):
    path = tmp_path / "nowhere" / "missing.urdf"
    with pytest.raises(ModelError, match="URDF file not found") as info:
        Arm.from_urdf(path)
    assert str(path) in str(info.value)


def test_bad_xml(tmp_path):
    path = _write(tmp_path, '<robot name="r"><link name="a">')
    with pytest.raises(ModelError, match=r"malformed URDF .*robot\.urdf: .*line 1"):
        Arm.from_urdf(path)


def test_xml_that_is_not_a_urdf(tmp_path):
    path = _write(tmp_path, "<scene><object/></scene>")
    with pytest.raises(ModelError, match="root element is <scene>, not <robot>"):
        Arm.from_urdf(path)


def test_joint_referencing_a_missing_link(tmp_path):
    path = _write(tmp_path, URDF.replace('<child link="link2"/>', '<child link="no_such_link"/>'))
    with pytest.raises(ModelError, match=r"malformed URDF .*no_such_link.*joint2"):
        Arm.from_urdf(path)


def test_revolute_joint_without_limits(tmp_path):
    joint = '<joint name="j1" type="revolute"><parent link="base"/><child link="l1"/></joint>'
    with pytest.raises(ModelError, match=r"Joint \[j1\].*does not specify limits"):
        Arm.from_urdf(_write(tmp_path, _robot(joint)))


@pytest.mark.parametrize("jtype", ["floating", "planar"])
def test_floating_or_planar_joint(tmp_path, jtype):
    joint = f'<joint name="root" type="{jtype}"><parent link="base"/><child link="l1"/></joint>'
    with pytest.raises(ModelError, match=f"has a {jtype} joint 'root'.*fixed-base"):
        Arm.from_urdf(_write(tmp_path, _robot(joint)))


def test_mimic_joint(tmp_path):
    text = URDF.replace(
        '<armature value="99.0"/>', '<armature value="99.0"/><mimic joint="joint1"/>'
    )
    path = _write(tmp_path, text)
    with pytest.raises(ModelError, match=r"joint 'joint2' is a mimic joint; lock it"):
        Arm.from_urdf(path)
    locked = Arm.from_urdf(path, locked_joints=["joint2"])  # the advertised way out
    assert locked.joint_names == ("joint1",)


def test_bad_armature_in_urdf(tmp_path):
    path = _write(tmp_path, URDF.replace('value="99.0"', 'value="-1"'))
    with pytest.raises(ModelError, match="joint 'joint2' has armature value='-1'"):
        Arm.from_urdf(path)


def test_no_moving_joint(tmp_path):
    with pytest.raises(ModelError, match="Two root links found"):
        Arm.from_urdf(_write(tmp_path, _robot("")))
    fixed = '<joint name="weld" type="fixed"><parent link="base"/><child link="l1"/></joint>'
    with pytest.raises(ModelError, match="has no moving joint"):
        Arm.from_urdf(_write(tmp_path, _robot(fixed)))


def test_unknown_locked_joint_and_frame():
    with pytest.raises(ModelError, match=r"cannot lock \['elbow'\]: joints of .* are"):
        Arm.from_urdf(locked_joints=["elbow"])
    with pytest.raises(ModelError, match="no frame named 'tip'"):
        Arm.from_urdf(end_effector="tip")


def test_bad_armature_override():
    with pytest.raises(InputError, match=r"armature must have shape \(2,\), got shape \(3,\)"):
        Arm.from_urdf(armature=[1.0, 2.0, 3.0])
    with pytest.raises(InputError, match="armature must be finite and non-negative"):
        Arm.from_urdf(armature=[1.0, -2.0])
    with pytest.raises(ModelError, match="armature names unknown joint 'joint9'"):
        Arm.from_urdf(armature={"joint9": 1.0})


# -- array problems --------------------------------------------------------------------------
MODELS = {"pinocchio": Arm.from_urdf(), "closed_form": LagrangianArm()}


@pytest.mark.parametrize("which", sorted(MODELS))
def test_wrong_shapes(which):
    model = MODELS[which]
    with pytest.raises(InputError, match=r"x must have shape \(4,\) or \(N, 4\), got shape \(3,\)"):
        model.dynamics(np.zeros(3), np.zeros(2))
    with pytest.raises(
        InputError, match=r"u must have shape \(2,\) or \(N, 2\), got shape \(2, 3\)"
    ):
        model.dynamics_jacobians(np.zeros((2, 4)), np.zeros((2, 3)))
    with pytest.raises(InputError, match=r"x must have shape .*got shape \(2, 2, 4\)"):
        model.dynamics(np.zeros((2, 2, 4)), np.zeros(2))
    with pytest.raises(InputError, match="x and u must have the same number of rows, got 3 and 2"):
        model.dynamics(np.zeros((3, 4)), np.zeros((2, 2)))
    with pytest.raises(InputError, match=r"q must have shape \(2,\)"):
        model.mass_matrix(np.zeros(5))


@pytest.mark.parametrize("which", sorted(MODELS))
def test_non_finite_values(which):
    model = MODELS[which]
    x = np.zeros((3, 4))
    x[1, 2] = np.nan
    with pytest.raises(InputError, match=r"x has a non-finite entry at index \(1, 2\)"):
        model.dynamics(x, np.zeros(2))
    with pytest.raises(InputError, match=r"u has a non-finite entry at index \(0, 1\)"):
        model.dynamics_jacobians(np.zeros(4), [0.0, np.inf])
    with pytest.raises(InputError, match="q"):
        model.gravity([np.nan, 0.0])


def test_bad_closed_form_parameters():
    with pytest.raises(InputError, match="parameter c1 must be finite"):
        LagrangianArm(c1=np.nan)
    with pytest.raises(InputError, match="not positive definite"):
        LagrangianArm(b1=10.0)
    with pytest.raises(InputError, match="velocity_limit must be two positive numbers"):
        LagrangianArm(velocity_limit=[1.0, -1.0])


def test_errors_form_one_hierarchy():
    assert issubclass(ModelError, ArmSQPError) and issubclass(InputError, ArmSQPError)
    assert issubclass(InputError, ValueError)


# -- the command line ------------------------------------------------------------------------
CLI_CASES = {
    "missing_urdf": (["--urdf", "missing.urdf"], "URDF file not found: missing.urdf"),
    "unknown_robot": (["--robot", "nope"], "unknown robot 'nope'; available robots: "),
    "wrong_length": (["--q", "1,2,3"], "--q has 3 values but the arm has 2 joints"),
    "nan": (["--q", "nan,0"], "argument --q: 'nan' is not a finite number"),
    "bad_expression": (["--v", "0,2pi"], "argument --v: malformed number '2pi'"),
    "both_sources": (["--urdf", "a.urdf", "--robot", "ur5"], "not allowed with argument"),
    "unknown_option": (["--bogus"], "unrecognized arguments: --bogus"),
}


@pytest.mark.parametrize("case", sorted(CLI_CASES))
def test_cli_user_errors_in_a_subprocess(case):
    argv, message = CLI_CASES[case]
    proc = subprocess.run(
        [sys.executable, "-m", "arm_sqp.cli", "model", *argv],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("arm-sqp: error: ")
    assert message in lines[0]
    assert "Traceback" not in proc.stderr + proc.stdout


def test_cli_error_through_main(capsys):
    assert cli.main(["model", "--q", "1,2,3"]) == 2
    err = capsys.readouterr().err
    assert err == "arm-sqp: error: --q has 3 values but the arm has 2 joints (joint1, joint2)\n"


def test_cli_keyboard_interrupt(monkeypatch, capsys):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_cmd_model", interrupted)
    assert cli.main(["model"]) == 130
    assert capsys.readouterr().err.count("\n") == 1


def test_cli_does_not_swallow_bugs(monkeypatch):
    """Programming errors are not user errors: they must not be hidden behind exit code 2."""

    def broken(args):
        raise ZeroDivisionError("bug")

    monkeypatch.setattr(cli, "_cmd_model", broken)
    with pytest.raises(ZeroDivisionError):
        cli.main(["model"])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("nan", "is not a finite number"),
        ("inf", "is not a finite number"),
        ("1e400", "is not finite"),
        ("1/0", "division by zero"),
        ("(1", "missing ')'"),
        ("pi pi", "malformed number"),
        ("__import__('os')", "unknown name '__import__'"),
        ("2**3", "malformed number"),
        ("", "empty value"),
    ],
)
def test_number_parser_rejects(text, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        cli_args.parse_number(text)
