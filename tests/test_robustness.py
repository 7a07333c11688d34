"""Bad input and faults: every one raises a specific error (Python API) or ends the command line
with one line on stderr and a non-zero exit (CLI), never a traceback, never a wrong answer
reported as success.

The CLI matrix takes every case to every command that has the options the case needs (read
from the parser itself): ``model``, ``solve``, ``closed-loop`` (URDF swap-in, vectors, grid)
and ``compare``/``demo`` (the report's arm only: solver options, output folder).  Most cases
run in-process through :func:`arm_sqp.cli.main` (with ``capfd``, so output of C++ code on file
descriptor 2 would be seen too); a few run ``python -m arm_sqp.cli`` in a subprocess to prove
that nothing leaks past ``main``.

Closed-loop faults (a failed QP, a NaN measurement) are tested with the closed loop itself.
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from arm_sqp import PACKAGED_URDF, Arm, InputError, LagrangianArm, ProblemError
from arm_sqp.cli import app as cli
from arm_sqp.cli import args as cli_args
from arm_sqp.ocp import REPORT_GOAL, make_ocp
from arm_sqp.sqp import SQPOptions, SQPSolver

NAN, INF = float("nan"), float("inf")
# qp_failed: the QP of an unreachable goal may end max_iter (OSQP does not always certify
# infeasibility), and an unfinished QP is never stepped on
NOT_CONVERGED = {"infeasible", "max_iter", "line_search_failed", "qp_failed"}


# == OCP construction (Python API) ==============================================================
OCP_CASES = {
    # name: (keyword arguments, exception, message pattern naming the field and its value)
    "x0_nan": (dict(x0=[NAN, 0, 0, 0]), InputError, r"x0 must be finite, got \[nan, 0\.0"),
    "x0_inf": (dict(x0=[0, INF, 0, 0]), InputError, r"x0 must be finite, got \[0\.0, inf"),
    "x0_short": (dict(x0=[0, 0, 0]), InputError, r"x0 must have shape \(4,\), got shape \(3,\)"),
    "goal_nan": (dict(x_goal=[0, 0, NAN, 0]), InputError, r"x_goal must be finite, .*nan"),
    "goal_long": (dict(x_goal=np.zeros(6)), InputError, r"x_goal must have shape \(4,\).*\(6,\)"),
    "Q_nan": (dict(Q=NAN), InputError, r"weight Q must be a finite .*got nan"),
    "R_inf": (dict(R=INF), InputError, r"weight R must be a finite .*got inf"),
    "Q_vector_nan": (dict(Q=[1, NAN, 1, 1]), InputError, r"Q must be finite, got \[1\.0, nan"),
    "P_matrix_inf": (dict(P=np.full((4, 4), INF)), InputError, r"weight P .*got \[\[inf"),
    "Q_wrong_length": (dict(Q=[1, 1, 1]), InputError, r"Q must have shape \(4,\), got .*\(3,\)"),
    "R_wrong_matrix": (dict(R=np.eye(3)), InputError, r"weight R .*\(2, 2\), got \[\[1\.0"),
    "R_negative": (dict(R=-1.0), InputError, r"weight R must be positive semi-definite.* -1"),
    "Q_not_symmetric": (dict(Q=np.triu(np.ones((4, 4)))), InputError, r"Q must be symmetric"),
    "w_T_nan": (dict(w_T=NAN), InputError, r"w_T must be a non-negative number, got nan"),
    "w_T_negative": (dict(w_T=-1.0), InputError, r"w_T must be a non-negative number, got -1"),
    "x_lower_nan": (dict(x_lower=[NAN] * 4), InputError, r"x_lower must have shape .*nan"),
    "x_upper_short": (dict(x_upper=[1.0] * 3), InputError, r"x_upper must have shape \(4,\)"),
    "u_lower_long": (dict(u_lower=[-1.0] * 3), InputError, r"u_lower must have shape \(2,\)"),
    "u_upper_nan": (dict(u_upper=[NAN, 1.0]), InputError, r"u_upper must have shape .*nan"),
    "N_zero": (dict(N=0), ProblemError, r"N \(number of intervals\) .* got 0$"),
    "N_negative": (dict(N=-3), ProblemError, r"N .*positive integer, got -3"),
    "N_fraction": (dict(N=2.5), ProblemError, r"N .*positive integer, got 2\.5"),
    "N_nan": (dict(N=NAN), ProblemError, r"N .*positive integer, got nan"),
    "N_inf": (dict(N=INF), ProblemError, r"N .*positive integer, got inf"),
    "h_zero": (dict(h=0.0), ProblemError, r"interval length h .* got 0\.0"),
    "h_negative": (dict(h=-0.05), ProblemError, r"interval length h .* got -0\.05"),
    "h_nan": (dict(h=NAN), ProblemError, r"interval length h .* got nan"),
    "h_inf": (dict(h=INF), ProblemError, r"interval length h .* got inf"),
    "substeps_zero": (dict(substeps=0), InputError, r"substeps must be a positive integer, got 0"),
    "integrator": (dict(integrator="rk5"), InputError, r"unknown integrator 'rk5'"),
    "x_bounds_crossed": (
        dict(x_lower=[-1, -1, -5, -5], x_upper=[1, -2, 5, 5]),
        ProblemError,
        r"x_lower > x_upper at index 1: -1\.0 > -2\.0",
    ),
    "u_bounds_crossed": (
        dict(u_lower=[-5, 5], u_upper=[5, 1]),
        ProblemError,
        r"u_lower > u_upper at index 1: 5\.0 > 1\.0",
    ),
    "u_upper_minus_inf": (
        dict(u_upper=[-INF, 1000.0]),
        ProblemError,
        r"u_lower > u_upper at index 0: -1000\.0 > -inf",
    ),
    "x0_above_velocity_bound": (
        dict(x0=[0, 0, 5.0, 0]),
        ProblemError,
        r"start x0 is outside the state bounds at index 2: 5\.0 not in \[-4\.71",
    ),
    "x0_outside_given_bounds": (
        dict(x0=[-5, -4, 0, 0], x_lower=[-3, -10, -4, -4], x_upper=[3, 10, 4, 4]),
        ProblemError,
        r"start x0 .* index 0: -5\.0 not in \[-3\.0, 3\.0\]",
    ),
    "goal_outside_bounds": (
        dict(x_goal=[0, 0, 0, -9.0]),
        ProblemError,
        r"goal x_goal is outside the state bounds at index 3: -9\.0",
    ),
    "tf_bounds_inverted": (
        dict(free_time=True, tf_bounds=(5.0, 1.0)),
        ProblemError,
        r"tf_bounds must satisfy 0 < tf_min <= tf_max, got \(5\.0, 1\.0\)",
    ),
    "tf_bounds_nan": (dict(free_time=True, tf_bounds=(NAN, 4.0)), ProblemError, r"\(nan, 4\.0\)"),
    "tf_bounds_zero": (dict(free_time=True, tf_bounds=(0.0, 4.0)), ProblemError, r"\(0\.0, 4\.0\)"),
    "tf_bounds_one_number": (
        dict(free_time=True, tf_bounds=(3.0,)),
        ProblemError,
        r"tf_bounds must be two numbers .*\(3\.0,\)",
    ),
    "tf_guess_outside": (
        dict(free_time=True, tf_bounds=(1.0, 2.0), tf_guess=3.0),
        ProblemError,
        r"tf_guess 3\.0 lies outside tf_bounds \(1\.0, 2\.0\)",
    ),
}


@pytest.mark.parametrize("case", sorted(OCP_CASES))
@pytest.mark.parametrize("model", ["closed_form", "pinocchio"])
def test_ocp_construction_refuses(case, model):
    kwargs, error, pattern = OCP_CASES[case]
    arm = LagrangianArm.exact() if model == "closed_form" else _PACKAGED
    with pytest.raises(error, match=pattern):
        make_ocp("terminal-penalty", arm, **kwargs)


def test_ocp_errors_are_value_errors_and_arm_sqp_errors():
    """Callers may catch ValueError or ArmSQPError; plain Python errors would escape both."""
    for kwargs, _error, _ in OCP_CASES.values():
        try:
            make_ocp("terminal-penalty", _PACKAGED, **kwargs)
        except (InputError, ProblemError) as exc:
            assert isinstance(exc, ValueError)
        else:  # pragma: no cover - the parametrised test says which
            pytest.fail(f"no error for {kwargs}")


_PACKAGED = Arm.from_urdf()


# == a goal that cannot be reached under the bounds ===============================================
@pytest.mark.parametrize(
    "bounds",
    [
        dict(u_lower=[-10.0, -10.0], u_upper=[10.0, 10.0]),  # cannot even hold the arm up
        dict(x_lower=[-np.inf, -np.inf, -0.5, -0.5], x_upper=[np.inf, np.inf, 0.5, 0.5]),
    ],
    ids=["torque_10Nm", "velocity_0.5"],
)
def test_unreachable_goal_is_reported_not_raised(bounds):
    ocp = make_ocp("terminal-constraint", _PACKAGED, **bounds)  # RK4, N = 60, h = 0.05 s
    res = SQPSolver(ocp, SQPOptions(max_iter=40)).solve()
    assert res.status in NOT_CONVERGED and not res.converged, res.status
    assert res.message  # says why, e.g. "the QP at iteration 0 is infeasible: ..."
    keys = {"primal", "stationarity", "complementarity"}
    # "infeasible" (stationary for the violation) also reports the violation it cannot reduce
    assert set(res.residuals) == keys | ({"violation_l1"} if res.status == "infeasible" else set())
    assert all(np.isfinite(v) for v in res.residuals.values())
    assert res.residuals["primal"] > 1e-3  # the terminal constraint is visibly violated
    assert res.max_constraint_violation >= res.residuals["primal"]
    summary = json.loads(json.dumps(res.summary(), allow_nan=False))
    assert summary["status"] == res.status and summary["residuals"]["primal"] > 1e-3


# == the command line ===========================================================================
def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


SUBPARSERS = _subparsers()
OPTIONS = {
    name: {s for a in p._actions for s in a.option_strings} for name, p in SUBPARSERS.items()
}
BASE = {
    # arguments that make each command valid; the case's arguments come after them
    "model": ["model"],
    "solve": ["solve", "--ocp", "terminal-penalty", "--integrator", "heun", "--max-iter", "5"],
    "closed-loop": ["closed-loop", "--max-samples", "2"],
    "compare": ["compare", "--what", "ocps", "--max-iter", "1"],
    "demo": ["demo"],
    "reproduce": ["reproduce", "--quick"],
}
STATE_VECTORS = ("--q", "--v", "--tau", "--q0", "--x0", "--qgoal", "--goal")
OTHER_VECTORS = ("--umax", "--vmax", "--Q", "--R", "--P")
NUMBERS = (
    "--dt", "--tol", "--wT", "--tf-min", "--tf-max", "--tf-guess", "--noise-std",
    "--sample-time", "--stay-time",
)  # fmt: skip
INTEGERS = ("--N", "--max-samples", "--substeps", "--max-iter", "--sqp-iterations")
WRONG_LENGTH = {
    "--q": "1,2,3",
    "--v": "0",
    "--tau": "1,2,3,4",
    "--q0": "1,2,3",
    "--x0": "1,2",
    "--qgoal": "1",
    "--goal": "1,2,3,4,5",
    "--umax": "100,200,300",
    "--vmax": "1,2,3",
    "--Q": "1,2,3",
    "--R": "1,2,3",
    "--P": "1,2,3",
}
_MODEL_ARGS = {"--q": 2, "--v": 2, "--tau": 2, "--q0": 2, "--qgoal": 2}


@dataclass(frozen=True)
class Case:
    """One bad input: ``argv`` after the command's base arguments, the options it needs, and a
    pattern the error message must match.  ``{dir}`` in argv is the folder of test files."""

    argv: tuple[str, ...]
    expect: str
    needs: tuple[str, ...] = ()
    base: tuple[str, ...] | None = None  # replaces BASE[command] (e.g. another --ocp)

    def applies_to(self, command: str) -> bool:
        return all(opt in OPTIONS[command] for opt in self.needs)


def _vector_value(option: str, bad: str) -> str:
    n = _MODEL_ARGS.get(option, 4)
    return ",".join([bad] + ["0"] * (n - 1))


def _cases() -> dict[str, Case]:
    cases = {
        "missing_urdf": Case(("--urdf", "{dir}/nowhere.urdf"), r"URDF file not found: .*nowhere"),
        "urdf_is_a_folder": Case(("--urdf", "{dir}"), r"URDF file not found"),
        "malformed_urdf": Case(("--urdf", "{dir}/broken.urdf"), r"malformed URDF .*broken\.urdf"),
        "not_a_robot": Case(("--urdf", "{dir}/scene.urdf"), r"root element is <scene>"),
        "dangling_link": Case(("--urdf", "{dir}/dangling.urdf"), r"malformed URDF .*no_such_link"),
        "floating_base": Case(("--urdf", "{dir}/floating.urdf"), r"floating joint 'root'"),
        "planar_joint": Case(("--urdf", "{dir}/planar.urdf"), r"planar joint 'root'"),
        "mimic_joint": Case(("--urdf", "{dir}/mimic.urdf"), r"'joint2' is a mimic joint; .*--lock"),
        "unknown_robot": Case(("--robot", "nope"), r"unknown robot 'nope'; available robots"),
        "unknown_lock": Case(("--lock", "elbow"), r"cannot lock \['elbow'\]"),
        "unknown_ee": Case(("--ee", "tip"), r"no frame named 'tip'"),
        "urdf_and_robot": Case(("--urdf", "a.urdf", "--robot", "ur5"), r"not allowed with"),
        "unknown_option": Case(("--bogus",), r"unrecognized arguments: --bogus"),
        "unknown_qp_solver": Case(("--qp-solver", "nope"), r"unknown QP solver 'nope'"),
        "closed_form_with_robot": Case(("--model", "closed-form", "--robot", "ur5"), "closed-form"),
        # start or goal outside the bounds (velocity bound from --vmax, position from the URDF)
        "x0_above_vmax": Case(
            ("--vmax", "1", "--x0", "0,0,2,0"), r"start x0 .*index 2: 2\.0 not in \[-1\.0, 1\.0\]"
        ),
        "goal_above_vmax": Case(
            ("--vmax", "1", "--goal", "pi/2,0,0,-3"), r"goal x_goal .*index 3: -3\.0 not in"
        ),
        "q0_outside_urdf_limits": Case(
            ("--robot", "ur5", "--q0", "7,0,0,0,0,0"), r"start x0 .*index 0: 7\.0 not in"
        ),
        "qgoal_outside_urdf_limits": Case(
            ("--robot", "panda", "--qgoal", "0,0,0,0.5,0,1,0"), r"goal x_goal .*index 3: 0\.5"
        ),
        "x0_above_urdf_velocity": Case(
            ("--x0", "-5,-4,5,0"), r"start x0 .*index 2: 5\.0 not in \[-4\.71"
        ),
        # bounds with lower > upper: the only lower/upper pair of the CLI is --tf-min/--tf-max
        "tf_min_above_tf_max": Case(
            ("--tf-min", "2", "--tf-max", "1"),
            r"need 0 < --tf-min <= --tf-max",
            needs=("--tf-min",),
            base=("solve", "--ocp", "min-time"),
        ),
        "tf_guess_outside": Case(
            ("--tf-min", "1", "--tf-max", "2", "--tf-guess", "3"),
            r"--tf-guess 3 s lies outside \[1, 2\] s",
            needs=("--tf-min",),
            base=("solve", "--ocp", "min-time"),
        ),
        "umax_negative": Case(("--umax", "-5"), r"--umax must be positive"),
        "vmax_zero": Case(("--vmax", "0,1"), r"--vmax must be positive"),
        "out_is_a_file": Case(("--out", "{dir}/broken.urdf"), r"exists|not a directory"),
    }
    for opt in (*STATE_VECTORS, *OTHER_VECTORS):
        cases[f"wrong_length{opt}"] = Case((opt, WRONG_LENGTH[opt]), re.escape(opt.lstrip("-")))
        for bad in ("nan", "inf", "-inf", "1e400"):
            cases[f"{bad}{opt}"] = Case(
                (opt, _vector_value(opt, bad)), rf"argument {re.escape(opt)}: .*not( a)? finite"
            )
    for opt in NUMBERS:
        for bad in ("nan", "inf"):
            cases[f"{bad}{opt}"] = Case((opt, bad), rf"argument {re.escape(opt)}: .*not a finite")
    for opt in ("--dt",):
        for bad in ("0", "-0.1"):
            cases[f"non_positive{opt}={bad}"] = Case((opt, bad), rf"{re.escape(opt)} .*positive")
    for opt in INTEGERS:
        for bad in ("0", "-2"):
            cases[f"non_positive{opt}={bad}"] = Case((opt, bad), rf"{re.escape(opt)} .*positive")
        cases[f"not_integer{opt}"] = Case((opt, "2.5"), rf"argument {re.escape(opt)}: .*integer")
    cases["tol_zero"] = Case(("--tol", "0"), r"--tol must be positive")
    cases["tol_negative"] = Case(("--tol", "-0.001"), r"--tol must be positive")
    cases["noise_std_negative"] = Case(
        ("--noise-std", "-1", "--scenario", "noise"), r"--noise-std must be >= 0"
    )
    out = {}
    for name, case in cases.items():  # a case needs every option it passes
        needs = {a for a in case.argv if a.startswith("--") and a != "--bogus"}
        out[name] = Case(case.argv, case.expect, tuple(sorted(needs | set(case.needs))), case.base)
    return out


CASES = _cases()
MATRIX = [
    (command, name)
    for command in sorted(BASE)
    if command in OPTIONS
    for name in sorted(CASES)
    if CASES[name].applies_to(command)
]


_LINKS = (
    '<link name="base"/><link name="l1"><inertial><mass value="1"/>'
    '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
)


def _joint_robot(jtype: str) -> str:
    joint = f'<joint name="root" type="{jtype}"><parent link="base"/><child link="l1"/></joint>'
    return f'<?xml version="1.0"?><robot name="r">{_LINKS}{joint}</robot>'


@pytest.fixture(scope="module")
def urdf_dir(tmp_path_factory) -> Path:
    """Broken, floating-base, planar, mimic and dangling URDFs."""
    d = tmp_path_factory.mktemp("bad_urdf")
    text = PACKAGED_URDF.read_text()
    files = {
        "broken.urdf": '<robot name="r"><link name="a">',
        "scene.urdf": "<scene><object/></scene>",
        "floating.urdf": _joint_robot("floating"),
        "planar.urdf": _joint_robot("planar"),
        "mimic.urdf": text.replace(
            '<armature value="99.0"/>', '<armature value="99.0"/><mimic joint="joint1"/>'
        ),
        "dangling.urdf": text.replace('<child link="link2"/>', '<child link="no_such_link"/>'),
    }
    for name, content in files.items():
        (d / name).write_text(content)
    assert "mimic" in files["mimic.urdf"] and "no_such_link" in files["dangling.urdf"]
    return d


def _argv(command: str, name: str, urdf_dir: Path) -> list[str]:
    case = CASES[name]
    base = list(case.base) if case.base is not None else list(BASE[command])
    return base + [a.replace("{dir}", str(urdf_dir)) for a in case.argv]


def assert_one_error_line(code: int, out: str, err: str, expect: str) -> str:
    assert code == cli.EXIT_USAGE, (code, out, err)
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("arm-sqp: error: "), err
    assert "Traceback" not in err + out
    assert re.search(expect, lines[0]), (expect, lines[0])
    assert out == "", out  # nothing was computed, so nothing was reported
    return lines[0]


def test_matrix_covers_every_command_and_kind_of_bad_input():
    commands = {c for c, _ in MATRIX}
    assert {"model", "solve", "compare"} <= commands
    if "closed-loop" in OPTIONS:
        assert "closed-loop" in commands
    urdf_kinds = {"missing_urdf", "malformed_urdf", "unknown_robot", "floating_base", "mimic_joint"}
    for command in ("model", "solve", "closed-loop"):
        if command not in OPTIONS:
            continue
        names = {n for c, n in MATRIX if c == command}
        assert urdf_kinds <= names, (command, urdf_kinds - names)
        assert any(n.startswith("wrong_length") for n in names)
        assert any(n.startswith(("nan", "inf")) for n in names)
        if command != "model":  # model has no start state
            assert "q0_outside_urdf_limits" in names and "x0_above_urdf_velocity" in names
    solve_names = {n for c, n in MATRIX if c == "solve"}
    assert {"non_positive--dt=0", "non_positive--N=0", "tf_min_above_tf_max", "x0_above_vmax"} <= (
        solve_names
    )
    if "closed-loop" in OPTIONS:
        cl_names = {n for c, n in MATRIX if c == "closed-loop"}
        assert {"non_positive--dt=0", "non_positive--N=0", "nan--x0", "wrong_length--x0"} <= (
            cl_names
        )


@pytest.mark.parametrize(("command", "name"), MATRIX, ids=[f"{c}:{n}" for c, n in MATRIX])
def test_cli_bad_input_one_line_no_traceback(command, name, urdf_dir, capfd):
    argv = _argv(command, name, urdf_dir)
    code = cli.main(argv)
    out, err = capfd.readouterr()
    assert_one_error_line(code, out, err, CASES[name].expect)


def test_closed_loop_command_is_in_the_matrix():
    if "closed-loop" not in OPTIONS:
        pytest.skip("arm-sqp closed-loop has not landed: its bad-input cases are not collected")
    assert sum(1 for c, _ in MATRIX if c == "closed-loop") >= 40


# -- a few in a real subprocess: nothing leaks past main -----------------------------------------
SUBPROCESS = [
    ("model", "malformed_urdf"),
    ("model", "nan--q"),
    ("solve", "floating_base"),
    ("solve", "dangling_link"),
    ("solve", "x0_above_vmax"),
    ("solve", "non_positive--N=0"),
    ("closed-loop", "unknown_robot"),
    ("closed-loop", "mimic_joint"),
    ("compare", "unknown_qp_solver"),
]


@pytest.mark.parametrize(("command", "name"), SUBPROCESS, ids=[f"{c}:{n}" for c, n in SUBPROCESS])
def test_cli_bad_input_in_a_subprocess(command, name, urdf_dir):
    if command not in OPTIONS:
        pytest.skip(f"arm-sqp {command} has not landed")
    proc = subprocess.run(
        [sys.executable, "-m", "arm_sqp.cli", *_argv(command, name, urdf_dir)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert_one_error_line(proc.returncode, proc.stdout, proc.stderr, CASES[name].expect)


def test_cli_unreachable_goal_is_a_reported_failure():
    """Solved but not converged: exit 1, one line saying so, the JSON says how it ended."""
    proc = subprocess.run(
        [sys.executable, "-m", "arm_sqp.cli", "solve", "--ocp", "terminal-constraint",
         "--umax", "10", "--integrator", "heun", "--dt", "0.1", "--max-iter", "30", "--json"],
        capture_output=True,
        text=True,
        timeout=120,
    )  # fmt: skip
    assert proc.returncode == cli_args.EXIT_FAILED, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["status"] in NOT_CONVERGED
    assert lines[0].startswith(f"arm-sqp: solve did not converge: {res['status']}")
    assert res["residuals"]["primal"] > 1e-3
    assert res["max_constraint_violation"] > 1e-3
    np.testing.assert_array_equal(res["x_goal"], REPORT_GOAL)


def test_cli_mimic_joint_the_advertised_way_out_works(urdf_dir, capfd):
    """The mimic-joint error says ``--lock joint2``; doing so loads the arm."""
    code = cli.main(["model", "--urdf", str(urdf_dir / "mimic.urdf"), "--lock", "joint2", "--json"])
    out, err = capfd.readouterr()
    assert code == 0 and err == "", err
    res = json.loads(out)
    assert res["joint_names"] == ["joint1"] and res["locked_joints"] == ["joint2"]
