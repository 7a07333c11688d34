"""One line instead of a traceback, and nothing silently ignored (issue 23, section 4): inputs
that used to end in a traceback, options that were dropped without a word, a compiler or a
cache that does not work, and messages that named the wrong thing."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from arm_sqp import Arm, LagrangianArm
from arm_sqp.errors import InputError, ProblemError
from cli_helpers import run_main
from compiler_check import needs_cc

ROOT = Path(__file__).resolve().parent.parent


def _one_line(capsys, *argv: str, code: int = 2) -> str:
    got, _, err = run_main(capsys, *argv)
    assert got == code, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


# -- tracebacks ----------------------------------------------------------------------------------
def test_an_end_effector_goal_far_out_of_reach_is_one_line(capsys):
    err = _one_line(capsys, "solve", "--ee-goal", "1e300,0,0")
    assert "cannot reach target [1e+300, 0.0, 0.0]" in err and "1e+300 m away" in err
    from arm_sqp.ocp.presets import ee_goal_ocp

    with pytest.raises(ProblemError, match="cannot reach target"):
        ee_goal_ocp(Arm.from_urdf(), (1e300, 0.0, 0.0), x0=np.zeros(4))


def test_inverse_kinematics_reports_the_closest_point_of_an_unreachable_target():
    from arm_sqp.model.kinematics import inverse_kinematics

    arm = Arm.from_urdf()  # links of 1 m: the end effector stays within 2 m of the base
    with pytest.raises(ProblemError) as info:
        inverse_kinematics(arm, (3.0, 0.0, 0.0), restarts=2)
    away = float(re.search(r"closest point found is ([0-9.e+-]+) m away", str(info.value))[1])
    assert away == pytest.approx(1.0, abs=1e-6)  # 3 m target, 2 m reach
    with pytest.raises(ProblemError, match=r"is 1e\+300 m away"):
        inverse_kinematics(arm, (0.0, -1e300, 0.0), restarts=2)


@pytest.mark.parametrize(
    "argv",
    [
        ("terminal", "--Q", "0", "--samples", "200"),
        ("terminal", "--Q", "1e-12", "--samples", "200"),
        ("solve", "--ocp", "terminal-penalty", "--terminal", "lqr", "--Q", "0"),
    ],
)
def test_a_state_weight_that_weighs_nothing_is_one_line_for_terminal_ingredients(capsys, argv):
    err = _one_line(capsys, *argv)
    assert "the terminal weight P is not positive definite" in err
    assert "state weight Q" in err


@pytest.mark.slow
def test_a_semidefinite_state_weight_still_gets_a_region(capsys):
    code, out, err = run_main(capsys, "terminal", "--Q", "10,10,0,0", "--samples", "200")
    assert code == 0, err
    assert "certificate:" in out


def test_a_single_term_need_not_be_in_a_list():
    from arm_sqp.ocp import OCP
    from arm_sqp.ocp.presets import ee_goal_ocp
    from arm_sqp.ocp.terms import FramePositionCost, KeepOutSphere

    arm = Arm.from_urdf()
    x0, xg = np.array([-5.0, -4.0, 0.0, 0.0]), np.array([np.pi / 2, 0.0, 0.0, 0.0])
    cost = FramePositionCost((0.0, 0.0, 2.0), 10.0)
    assert OCP(arm, x0=x0, x_goal=xg, costs=cost).costs == (cost,)
    sphere = KeepOutSphere((1.0, 0.0, 1.5), 0.2)
    one = ee_goal_ocp(arm, (0.0, 0.0, 2.0), x0=x0, q_goal=(np.pi / 2, 0.0), obstacles=sphere)
    listed = ee_goal_ocp(arm, (0.0, 0.0, 2.0), x0=x0, q_goal=(np.pi / 2, 0.0), obstacles=[sphere])
    assert one.constraints == listed.constraints and len(one.constraints) == 1
    one = ee_goal_ocp(
        arm, (0.0, 0.0, 2.0), x0=x0, q_goal=(np.pi / 2, 0.0), obstacles=(1, 0, 1, 0.2)
    )
    assert len(one.constraints) == 1  # one (x, y, z, r) tuple is one sphere
    with pytest.raises(InputError, match="obstacle"):
        ee_goal_ocp(arm, (0.0, 0.0, 2.0), x0=x0, q_goal=(np.pi / 2, 0.0), obstacles="sphere")


_BUILD = """
import sys
from arm_sqp.dynamics import codegen
for name, body in (("probe_a", "int which_a(void) { return 1; }"),
                   ("probe_b", "int which_b(void) { return 2; }")):
    print(codegen.build_library(name, body + "\\n")[1].path)
"""


@needs_cc
def test_a_cached_kernel_replaced_by_another_valid_library_is_rebuilt(monkeypatch, tmp_path):
    """Both built in another process (a process keeps what it loaded, by name); then B, with
    its own valid stamp, is copied under A's name, as a user or a tool might."""
    from arm_sqp.dynamics import codegen

    env = _env(tmp_path, ARM_SQP_CACHE=str(tmp_path))
    proc = subprocess.run([sys.executable, "-c", _BUILD], capture_output=True, text=True,
                          env=env, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    path_a, path_b = (Path(p) for p in proc.stdout.split())
    for suffix in (".so", ".sha256"):
        shutil.copy(path_b.with_suffix(suffix), path_a.with_suffix(suffix))
    monkeypatch.setenv("ARM_SQP_CACHE", str(tmp_path))
    lib, info = codegen.build_library("probe_a", "int which_a(void) { return 1; }\n")
    assert info.path == path_a and not info.cached  # detected and rebuilt, as a corrupt one
    assert lib.which_a() == 1
    assert codegen.build_library("probe_a", "int which_a(void) { return 1; }\n")[1].cached


# -- ignored options -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("argv", "what"),
    [
        (("solve", "--ocp", "terminal-penalty", "--kappa", "5"), "--kappa"),
        (("closed-loop", "--kappa", "5", "--max-samples", "2"), "--kappa"),
        (("terminal", "--method", "lqr", "--kappa", "5", "--samples", "100"), "--method lqr"),
    ],
)
def test_kappa_where_nothing_uses_it_is_refused(capsys, argv, what):
    err = _one_line(capsys, *argv)
    assert "--kappa" in err and what in err


@pytest.mark.slow
def test_kappa_with_the_lyapunov_method_is_used(capsys):
    from cli_helpers import last_json

    code, out, err = run_main(capsys, "terminal", "--kappa", "2", "--samples", "100", "--json")
    assert code == 0, err
    assert last_json(out)["kappa"] == 2.0


def test_a_closed_form_mismatch_on_a_urdf_arm_is_refused():
    from arm_sqp.mpc.closed_loop import ClosedLoopConfig, run_closed_loop

    with pytest.raises(InputError, match=r"unknown mismatch parameter 'zz'.*b1"):
        ClosedLoopConfig(mismatch={"zz": 5})
    with pytest.raises(InputError, match="mismatch b1 must be a finite number"):
        ClosedLoopConfig(mismatch={"b1": float("nan")})
    urdf = ClosedLoopConfig(scenario="mismatch", mismatch={"b1": 150.0}, max_samples=2)
    with pytest.raises(InputError, match="mismatch_scale"):
        run_closed_loop(urdf, Arm.from_urdf())
    closed = ClosedLoopConfig(scenario="mismatch", mismatch_scale=0.5, max_samples=2)
    with pytest.raises(InputError, match="mismatch_scale .* URDF arm"):
        run_closed_loop(closed, LagrangianArm.exact())
    # the defaults are each model's own rule: both run
    assert run_closed_loop(ClosedLoopConfig(scenario="mismatch", max_samples=2),
                           LagrangianArm.exact()).samples_run == 2  # fmt: skip


_HANG = """#!/bin/sh
echo $$ >> "$HANG_PIDS"
sleep 1000 &
echo $! >> "$HANG_PIDS"
wait
"""


def _env(tmp_path, **extra) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT), **extra)
    env.pop("PYTHONWARNINGS", None)  # conftest silences the note without a compiler
    return env


def _solve(env, timeout: float):
    cmd = [sys.executable, "-m", "arm_sqp.cli", "solve", "--ocp", "terminal-penalty",
           "--N", "20", "--dt", "0.15", "--json"]  # fmt: skip
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)


@pytest.mark.slow
def test_a_compiler_that_never_returns_is_given_up_and_the_solve_falls_back(tmp_path):
    cc = tmp_path / "hang-cc"
    cc.write_text(_HANG)
    cc.chmod(0o755)
    pids = tmp_path / "pids"
    env = _env(tmp_path, CC=str(cc), ARM_SQP_CACHE=str(tmp_path / "cache"),
               ARM_SQP_CC_TIMEOUT="2", HANG_PIDS=str(pids))  # fmt: skip
    t0 = time.monotonic()
    proc = _solve(env, timeout=120)
    assert time.monotonic() - t0 < 90
    assert proc.returncode == 0, proc.stderr
    warned = [ln for ln in proc.stderr.splitlines() if "warning" in ln]
    assert warned and all("did not answer within 2 s" in ln for ln in warned), proc.stderr
    assert len([ln for ln in warned if "compiled dynamics" in ln]) == 1
    assert '"status": "converged"' in proc.stdout and '"dynamics": "pinocchio (' in proc.stdout
    started = [int(p) for p in pids.read_text().split()]
    assert len(started) == 2  # the compiler script and its child
    deadline = time.monotonic() + 10
    while any(map(_alive, started)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(map(_alive, started))  # killed with its process group


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie does not)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.parametrize("cache", ["file", "unwritable"])
def test_an_unusable_cache_falls_back_with_one_warning(tmp_path, cache):
    if cache == "file":
        where = tmp_path / "a-file"
        where.write_text("not a folder")
        where = where / "cache"
    else:
        if os.geteuid() == 0:
            where = Path("/proc/arm_sqp_cache")  # not even root can create a folder there
        else:
            where = tmp_path / "ro"
            where.mkdir()
            where.chmod(0o500)
    proc = _solve(_env(tmp_path, ARM_SQP_CACHE=str(where)), timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "compiled dynamics" in ln]
    assert len(lines) == 1, proc.stderr
    assert "ARM_SQP_CACHE" in lines[0] and str(where) in lines[0]
    assert "Traceback" not in proc.stderr
    assert '"dynamics": "pinocchio (' in proc.stdout


def test_the_model_help_says_what_the_compiled_path_needs(capsys):
    code, out, _ = run_main(capsys, "solve", "--help")
    assert code == 0
    text = " ".join(out.split())
    assert "needs a C compiler and a writable kernel cache" in text


# -- messages ------------------------------------------------------------------------------------
def test_iterations_line_counts_the_qps_solved(capsys):
    code, out, err = run_main(capsys, "solve", "--ocp", "terminal-penalty", "--N", "30",
                              "--dt", "0.1", "--verbose")  # fmt: skip
    assert code == 0, err
    solved = sum(1 for ln in out.splitlines() if re.search(r"qp=solved/\d+$", ln))
    (line,) = [ln for ln in out.splitlines() if ln.startswith("iterations")]
    m = re.search(r"(\d+) SQP iterations, (\d+) QPs solved \((\d+) osqp ADMM iterations", line)
    assert m, line
    assert int(m[2]) == solved > 0
    if int(m[3]) == 0:
        assert "answered by the warm-started active-set polish" in line


def test_a_failed_qp_names_the_solvers_in_the_order_they_ran(capsys):
    code, _, err = run_main(capsys, "closed-loop", "--scenario", "noise", "--noise-std", "10")
    assert code == 1
    assert "not solved by osqp" in err
    assert "piqp found no solution (after" not in err  # piqp ran no ADMM iterations
    osqp = re.search(r"no solution after \d+ ADMM iterations of osqp", err)
    piqp = err.find("then piqp found no solution")
    assert osqp and piqp > osqp.start(), err
