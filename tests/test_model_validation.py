"""A broken robot description is refused with the file and the element, never solved.

Every case edits the packaged two-link arm (``link1`` has m = 50 kg, inertia diag(0.1, 9, 9)
about its centre of mass).  Before these checks each of them loaded: urdfdom printed its
complaint on stderr (thrown away) and Pinocchio dropped the inertial, or the impossible value
went straight into B (a negative mass gave B ~ -6e139 at q = (0.3, 0.5)).
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from arm_sqp import PACKAGED_URDF, Arm, ModelError
from arm_sqp.cli import app as cli
from arm_sqp.errors import ModelWarning
from arm_sqp.model.robots import ROBOTS, load_robot

URDF = PACKAGED_URDF.read_text()
LINK1_INERTIA = '<inertia ixx="0.1" ixy="0" ixz="0" iyy="9.0" iyz="0" izz="9.0"/>'
LINK2_INERTIAL = URDF[URDF.index("<inertial>", URDF.index('<link name="link2">')) :]
LINK2_INERTIAL = LINK2_INERTIAL[: LINK2_INERTIAL.index("</inertial>") + len("</inertial>")]


def _edit(old: str, new: str, text: str = URDF, count: int = 1) -> str:
    assert old in text, old
    return text.replace(old, new, count)


def _inertia(**values) -> str:
    attrs = dict(ixx="0.1", ixy="0", ixz="0", iyy="9.0", iyz="0", izz="9.0") | values
    return _edit(
        LINK1_INERTIA, "<inertia " + " ".join(f'{k}="{v}"' for k, v in attrs.items()) + "/>"
    )


CASES = {
    # urdfdom parse complaints (printed on stderr, the inertial silently dropped)
    "inertia_not_a_number": (_inertia(ixx="abc"), r"link 'link1'.*<inertia>.*ixx='abc'"),
    "mass_not_a_number": (
        _edit('<mass value="50.0"/>', '<mass value="heavy"/>'),
        r"link 'link1'.*<mass>.*value='heavy'",
    ),
    "mass_nan": (_edit('<mass value="50.0"/>', '<mass value="nan"/>'), r"link 'link1'.*<mass>"),
    # physically impossible values
    "negative_mass": (
        _edit('<mass value="50.0"/>', '<mass value="-50.0"/>'),
        r"link 'link1'.*mass -50.*negative",
    ),
    "inertia_indefinite_ixy": (_inertia(ixy="5"), r"link 'link1'.*not positive semi-definite"),
    "inertia_negative_ixx": (_inertia(ixx="-1"), r"link 'link1'.*not positive semi-definite"),
    "inertia_triangle": (_inertia(izz="20"), r"link 'link1'.*triangle inequality"),
    "massless_with_inertia": (
        _edit('<mass value="50.0"/>', '<mass value="0"/>'),
        r"link 'link1'.*mass 0 .*inertia",
    ),
    "axis_zero": (_edit('<axis xyz="0 -1 0"/>', '<axis xyz="0 0 0"/>'), r"joint 'joint1'.*axis"),
    "negative_effort": (
        _edit('effort="1000.0"', 'effort="-5"'),
        r"joint 'joint1'.*effort.*-5",
    ),
    "lower_above_upper": (
        _edit('lower="-31.41592653589793"', 'lower="40"'),
        r"joint 'joint1'.*lower 40.*upper",
    ),
    # a moving subtree without mass: B is singular
    "massless_subtree": (
        _edit('<armature value="99.0"/>', "", _edit(LINK2_INERTIAL, "")),
        r"joint 'joint2'.*singular.*link2",
    ),
    # any other urdfdom complaint (here: a visual's geometry) is refused too
    "parser_complaint": (
        _edit('<box size="1.0 0.06 0.06"/>', '<box size="1.0 x 0.06"/>'),
        r"urdfdom.*link2",
    ),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_broken_description_is_refused_naming_file_and_element(tmp_path, case):
    text, expect = CASES[case]
    path = tmp_path / f"{case}.urdf"
    path.write_text(text)
    with pytest.raises(ModelError, match=expect) as info:
        Arm.from_urdf(path)
    assert str(path) in str(info.value)


def test_armature_alone_keeps_a_massless_subtree_regular(tmp_path):
    """Rotor inertia on the joint is mass the joint moves: B stays positive definite."""
    path = tmp_path / "rotor_only.urdf"
    path.write_text(_edit(LINK2_INERTIAL, ""))
    arm = Arm.from_urdf(path)
    assert np.linalg.eigvalsh(arm.mass_matrix([0.3, 0.5])).min() > 1.0


def test_cli_model_refuses_a_dropped_inertial(tmp_path, capfd):
    """The issue's reproduction: ``model --json`` printed a B without link1's inertial."""
    path = tmp_path / "heavy.urdf"
    path.write_text(CASES["mass_not_a_number"][0])
    code = cli.main(["model", "--urdf", str(path), "--q", "0.3,0.5", "--json"])
    out, err = capfd.readouterr()
    assert code == cli.EXIT_USAGE and out == ""
    assert len(err.splitlines()) == 1 and "link1" in err and str(path) in err


@pytest.mark.parametrize("which", ["effort", "velocity"])
def test_zero_effort_or_velocity_means_no_limit_and_says_so(tmp_path, which):
    """URDF writes 0 when no limit is known: it means "no bound", with a warning that names
    the joint, and the arm records it in ``unlimited``."""
    path = tmp_path / "zero.urdf"
    attr = 'effort="1000.0"' if which == "effort" else 'velocity="4.71238898038469"'
    path.write_text(_edit(attr, f'{which}="0"'))
    with pytest.warns(ModelWarning, match=rf"joint1: {which}=0 .*no {which} bound"):
        arm = Arm.from_urdf(path)
    limit = arm.effort_limit if which == "effort" else arm.velocity_limit
    assert limit[0] == np.inf and np.isfinite(limit[1])
    assert arm.unlimited == {"joint1": (which,)}


def test_cli_prints_the_zero_limit_warning_as_one_line(tmp_path, capfd):
    path = tmp_path / "zero.urdf"
    path.write_text(_edit('effort="1000.0"', 'effort="0"'))
    code = cli.main(["model", "--urdf", str(path), "--q", "0.3,0.5", "--json"])
    out, err = capfd.readouterr()
    assert code == 0
    assert json.loads(out)["effort_limit"][0] is None
    assert err.splitlines() == [err.strip()] and err.startswith("arm-sqp: warning: ")
    assert "joint1: effort=0" in err


def test_every_supported_arm_passes_validation():
    """The packaged arm and all example-robot-data arms of ``robots.py`` load; only the
    double pendulums (effort = velocity = 0 everywhere) warn, about exactly that."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        Arm.from_urdf()
    for name in ROBOTS:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            arm = load_robot(name)
        assert arm.nq >= 2
        messages = [str(w.message) for w in caught]
        if name.startswith("double_pendulum"):
            assert len(messages) == 1 and "effort=0" in messages[0], messages
        else:
            assert messages == [], (name, messages)
        B = arm.mass_matrix(np.zeros(arm.nq))
        assert np.linalg.eigvalsh(B).min() > 0
