"""Problems are sized before they are built; beyond a documented limit they are refused with
how large they would be, and the limits can be raised.

The cases of issue 9: a 50 MB URDF with 147k fixed links (456 s and 871 MB in ``model``), a
20-joint chain (no solve in 300 s), ``--dt 1e-6`` (N = 3,000,000: memory grew until a
MemoryError).  Here the same shapes at a size that is cheap to write.
"""

from __future__ import annotations

import time

import pytest

from arm_sqp import PACKAGED_URDF, Arm, InputError, LagrangianArm, ModelError, ProblemError
from arm_sqp.cli import app as cli
from arm_sqp.limits import DEFAULT_LIMITS, current_limits, size_limits, transcription_size
from arm_sqp.ocp import make_ocp

URDF = PACKAGED_URDF.read_text()


def _many_fixed_links(n: int) -> str:
    extra = "".join(
        f'<link name="f{i}"/><joint name="fj{i}" type="fixed"><parent link="link2"/>'
        f'<child link="f{i}"/><origin xyz="0 0 {i * 1e-3}"/></joint>'
        for i in range(n)
    )
    return URDF.replace("</robot>", extra + "</robot>")


def chain_urdf(n: int) -> str:
    """A hanging chain of ``n`` revolute joints, 1 kg per link."""
    body = '<link name="l0"/>'
    for i in range(1, n + 1):
        body += (
            f'<link name="l{i}"><inertial><origin xyz="0 0 -0.05"/><mass value="1"/>'
            '<inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="5e-4"/></inertial>'
            f'</link><joint name="j{i}" type="revolute"><parent link="l{i - 1}"/>'
            f'<child link="l{i}"/><origin xyz="0 0 -0.1"/><axis xyz="0 1 0"/>'
            '<limit lower="-3" upper="3" velocity="5" effort="100"/></joint>'
        )
    return f'<robot name="chain{n}">{body}</robot>'


def test_many_links_are_refused_before_pinocchio_sees_them(tmp_path):
    n = DEFAULT_LIMITS.links + 500
    path = tmp_path / "many.urdf"
    path.write_text(_many_fixed_links(n))
    t0 = time.perf_counter()
    with pytest.raises(ModelError, match=rf"{n + 5:,} links.*limit is {DEFAULT_LIMITS.links:,}"):
        Arm.from_urdf(path)
    assert time.perf_counter() - t0 < 5.0  # refused after the XML parse, not after the build
    with size_limits(links=n + 10):
        assert Arm.from_urdf(path).nq == 2


def test_a_large_file_is_refused_before_it_is_parsed(tmp_path):
    path = tmp_path / "padded.urdf"
    path.write_text(URDF.replace("</robot>", "<!--" + "x" * 2_000_000 + "--></robot>"))
    size = path.stat().st_size
    refused = pytest.raises(ModelError, match=rf"{size / 1e6:.1f} MB.*limit is 1.0 MB")
    with size_limits(urdf_bytes=1_000_000), refused:
        Arm.from_urdf(path)
    assert Arm.from_urdf(path).nq == 2  # the default limit (10 MB) lets it through


def test_too_many_joints_are_refused_and_the_limit_can_be_raised(tmp_path, monkeypatch):
    path = tmp_path / "chain20.urdf"
    path.write_text(chain_urdf(20))
    with pytest.raises(ModelError, match=r"20 moving joints.*limit is 12.*ARM_SQP_MAX_DOF"):
        Arm.from_urdf(path)
    with size_limits(dof=20):
        assert Arm.from_urdf(path).nq == 20
    monkeypatch.setenv("ARM_SQP_MAX_DOF", "25")  # what a command-line user does
    assert current_limits().dof == 25 and Arm.from_urdf(path).nq == 20
    # locked joints do not count
    locked = [f"j{i}" for i in range(13, 21)]
    monkeypatch.delenv("ARM_SQP_MAX_DOF")
    assert Arm.from_urdf(path, locked_joints=locked).nq == 12


def test_bad_limit_in_the_environment_is_named(monkeypatch):
    monkeypatch.setenv("ARM_SQP_MAX_VARIABLES", "lots")
    with pytest.raises(InputError, match="ARM_SQP_MAX_VARIABLES='lots'"):
        current_limits()


def test_a_huge_horizon_is_refused_with_its_size():
    """--dt 1e-6 on the report's 3 s problem: N = 3,000,000 intervals."""
    arm = LagrangianArm.exact()
    size = transcription_size(4, 2, 3_000_000, free_time=False, terminal_constraint=False)
    assert size["variables"] == 3_000_000 * 6 + 4
    with pytest.raises(ProblemError, match=r"18,000,004 variables.*GB.*limit is 200,000"):
        make_ocp("terminal-penalty", arm, N=3_000_000, h=1e-6)
    with size_limits(variables=20_000_000):
        assert make_ocp("terminal-penalty", arm, N=3_000_000, h=1e-6).N == 3_000_000


def test_cli_refuses_a_huge_horizon_in_one_line(capfd):
    t0 = time.perf_counter()
    argv = ["solve", "--ocp", "terminal-penalty", "--model", "closed-form", "--dt", "1e-6"]
    code = cli.main([*argv, "--json"])
    out, err = capfd.readouterr()
    assert code == cli.EXIT_USAGE and out == ""
    assert len(err.splitlines()) == 1 and "3,000,000 intervals" in err, err
    assert time.perf_counter() - t0 < 10.0
