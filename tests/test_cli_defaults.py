"""Every default and choice the command line documents is the library's own: the dataclass
field, the registry or the constant it stands for (a literal that drifts from it fails here).

Read from the parser itself: its ``default`` and ``choices``, and the ``(default X)`` of each
option's help text, as ``--help`` prints it.
"""

from __future__ import annotations

import inspect
import re

import pytest

from arm_sqp.cli.app import build_parser
from arm_sqp.dynamics import INTEGRATORS
from arm_sqp.model.robots import robot_names
from arm_sqp.mpc.closed_loop import (
    APPLY_MODES,
    CONVERGE_RULES,
    SCENARIOS,
    STOP_ON,
    ClosedLoopConfig,
)
from arm_sqp.mpc.rti import SHIFT_STRATEGIES, RTIOptions
from arm_sqp.ocp.presets import OCP_NAMES
from arm_sqp.qp import DEFAULT_BACKEND, available_backends, registered_backends
from arm_sqp.sqp import HESSIANS, SQPOptions
from arm_sqp.sweep.spec import MODEL_KINDS, SweepSpec
from arm_sqp.sweep.summary import summarize

SQP = SQPOptions()
LOOP = ClosedLoopConfig()
RTI = RTIOptions()
SWEEP = SweepSpec()


@pytest.fixture(scope="module")
def commands() -> dict:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return sub.choices


def _action(commands, command: str, flag: str):
    parser = commands[command]
    hits = [a for a in parser._actions if flag in a.option_strings]
    assert hits, f"{command} has no option {flag}"
    return hits[0]


def _help_default(action) -> str:
    """The ``X`` of ``(default X)`` (or ``default X``) in the option's help."""
    found = re.search(r"default ([^\s;,)]+)", action.help or "")
    assert found, f"{action.option_strings} documents no default: {action.help!r}"
    return found.group(1)


def _same(text: str, value) -> bool:
    if isinstance(value, (bool, str)):
        return text == str(value)
    return float(text) == float(value)


# (command, option, documented value): the help's "(default X)" must equal the value
HELP_DEFAULTS = [
    ("solve", "--max-iter", SQP.max_iter),
    ("solve", "--tol", SQP.tol_stationarity),
    ("solve", "--hessian", SQP.hessian),
    ("solve", "--qp-solver", SQP.qp_solver),
    ("compare", "--qp-solver", SQP.qp_solver),
    ("demo", "--qp-solver", RTI.qp_solver),
    ("closed-loop", "--qp-solver", RTI.qp_solver),
    ("closed-loop", "--scenario", LOOP.scenario),
    ("closed-loop", "--max-samples", LOOP.max_samples),
    ("closed-loop", "--tol", LOOP.tol),
    ("closed-loop", "--stay-time", LOOP.stay_time),
    ("closed-loop", "--noise-std", LOOP.noise_std),
    ("closed-loop", "--seed", LOOP.seed),
    ("closed-loop", "--N", LOOP.N),
    ("closed-loop", "--dt", LOOP.h),
    ("closed-loop", "--sample-time", LOOP.sample_time),
    ("closed-loop", "--substeps", LOOP.substeps),
    ("closed-loop", "--sqp-iterations", RTI.sqp_iterations),
    ("closed-loop", "--shift", RTI.shift),
    ("sweep", "--seed", SWEEP.seed),
    ("sweep", "--model", SWEEP.model),
    ("sweep", "--worst", inspect.signature(summarize).parameters["worst"].default),
    # runs of a sweep with a random input, as the spec counts them
    ("sweep", "--runs", SweepSpec(params={"noise_std": "uniform(0, 1e-3)"}).n_runs),
]

# (command, option, parser default, choices or None)
PARSER_DEFAULTS = [
    ("solve", "--qp-solver", SQP.qp_solver, None),
    ("solve", "--hessian", SQP.hessian, HESSIANS),
    ("solve", "--integrator", None, INTEGRATORS),
    ("solve", "--ocp", None, OCP_NAMES),
    ("closed-loop", "--qp-solver", RTI.qp_solver, None),
    ("closed-loop", "--scenario", LOOP.scenario, SCENARIOS),
    ("closed-loop", "--stop-on", LOOP.stop_on, STOP_ON),
    ("closed-loop", "--converge", LOOP.converge, CONVERGE_RULES),
    ("closed-loop", "--apply", LOOP.apply, APPLY_MODES),
    ("closed-loop", "--shift", RTI.shift, SHIFT_STRATEGIES),
    ("sweep", "--model", None, MODEL_KINDS),
    ("sweep", "--worst", inspect.signature(summarize).parameters["worst"].default, None),
]


@pytest.mark.parametrize(("command", "flag", "value"), HELP_DEFAULTS)
def test_documented_default_is_the_library_default(commands, command, flag, value) -> None:
    action = _action(commands, command, flag)
    text = _help_default(action)
    assert _same(text, value), f"{command} {flag}: help says {text}, the library has {value}"


@pytest.mark.parametrize(("command", "flag", "default", "choices"), PARSER_DEFAULTS)
def test_parser_default_and_choices_are_the_library_ones(
    commands, command, flag, default, choices
) -> None:
    action = _action(commands, command, flag)
    assert action.default == default
    if choices is not None:
        assert tuple(action.choices) == tuple(choices)


def test_qp_solver_help_lists_the_registry(commands) -> None:
    assert DEFAULT_BACKEND == SQP.qp_solver == RTI.qp_solver
    for command in ("solve", "closed-loop"):
        text = " ".join(_action(commands, command, "--qp-solver").help.split())
        listed = text.split("available: ", 1)[1].split(";")[0]
        assert listed.split(", ") == available_backends()
        for spec in registered_backends():
            if not spec.available and spec.install_hint:
                assert spec.name in text and spec.install_hint in text


def test_robot_help_lists_the_robots(commands) -> None:
    for command in ("model", "solve", "closed-loop", "sweep"):
        text = _action(commands, command, "--robot").help
        assert text.endswith(", ".join(robot_names())), (command, text)
