"""Every default and choice the command line documents is the library's own: the dataclass
field, the registry or the constant it stands for (a literal that drifts from it fails here).

Read from the parser itself: its ``default`` and ``choices``, and the ``(default X)`` of each
option's help text, as ``--help`` prints it.
"""

from __future__ import annotations

import inspect
import re

import numpy as np
import pytest

from arm_sqp.cli.app import build_parser
from arm_sqp.cli.closed_loop import APPLY_HELP, CONVERGE_HELP, STOP_ON_HELP
from arm_sqp.cli.solve_options import MODEL_PATHS
from arm_sqp.dynamics import DYNAMICS, INTEGRATORS
from arm_sqp.model import LagrangianArm
from arm_sqp.model.robots import robot_names
from arm_sqp.mpc.closed_loop import (
    APPLY_MODES,
    CONVERGE_RULES,
    SCENARIOS,
    STOP_ON,
    ClosedLoopConfig,
    controller_ocp,
)
from arm_sqp.mpc.rti import SHIFT_STRATEGIES, RTIOptions
from arm_sqp.ocp import OCP
from arm_sqp.ocp.presets import (
    FIXED_TIME_OCPS,
    FREE_TIME_OCPS,
    OCP_NAMES,
    REPORT_EQUATION,
    REPORT_TF,
    make_ocp,
    preset_value,
)
from arm_sqp.qp import DEFAULT_BACKEND, available_backends, registered_backends
from arm_sqp.sqp import HESSIANS, SQPOptions
from arm_sqp.sweep.spec import MODEL_KINDS, SweepSpec
from arm_sqp.sweep.summary import summarize

SQP = SQPOptions()
LOOP = ClosedLoopConfig()
RTI = RTIOptions()
SWEEP = SweepSpec()
PRESETS = {name: make_ocp(name, LagrangianArm.exact()) for name in OCP_NAMES}
"""The report's problems as the presets build them."""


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
    ("closed-loop", "--stop-on", LOOP.stop_on),
    ("closed-loop", "--converge", LOOP.converge),
    ("closed-loop", "--apply", LOOP.apply),
    ("solve", "--dt", PRESETS[FIXED_TIME_OCPS[0]].h),
    ("solve", "--substeps", PRESETS[OCP_NAMES[0]].substeps),
    ("solve", "--tf-min", PRESETS[FREE_TIME_OCPS[0]].tf_bounds[0]),
    ("solve", "--tf-max", PRESETS[FREE_TIME_OCPS[0]].tf_bounds[1]),
    ("solve", "--tf-guess", PRESETS[FREE_TIME_OCPS[0]].tf_guess),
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


# --- the report's problems: per-problem defaults of ``solve`` and the presets' helpers -------
def _per_problem(text: str, problems) -> dict[str, str]:
    """``"60 for (12)/(16), 100 for (20)/(22)"`` (or one value for all ``problems``) as
    {problem: "60", ...}."""
    by_eq = {eq: name for name, eq in REPORT_EQUATION.items()}
    if " for (" not in text:
        return dict.fromkeys(problems, text)
    out = {}
    for value, eqs in re.findall(r"(\S+) for ((?:\(\d+\)/?)+)", text):
        for eq in re.findall(r"\(\d+\)", eqs):
            out[by_eq[eq]] = value
    return out


def _as_scalar(value):
    """A weight as the OCP stores it (a matrix times I) back to the scalar of the preset."""
    value = np.asarray(value, dtype=float)
    if value.ndim == 2:
        assert np.allclose(value, value[0, 0] * np.eye(len(value)))
        return value[0, 0]
    return value


@pytest.mark.parametrize(
    ("flag", "field"),
    [("--integrator", "integrator"), ("--N", "N"), ("--Q", "Q"), ("--R", "R"), ("--P", "P"),
     ("--wT", "w_T")],
)  # fmt: skip
def test_solve_per_problem_defaults_are_the_presets(commands, flag, field) -> None:
    help_text = " ".join(_action(commands, "solve", flag).help.split())
    documented = _per_problem(re.search(r"\(default (.+)\)$", help_text)[1], OCP_NAMES)
    assert set(documented) == set(OCP_NAMES), (flag, help_text)
    for name in OCP_NAMES:
        value = getattr(PRESETS[name], field)  # the OCP the preset builds
        if isinstance(value, str):
            assert documented[name] == value, (flag, name)
        else:
            assert float(documented[name]) == pytest.approx(_as_scalar(value)), (flag, name)


def test_presets_helpers_agree_with_the_ocps_they_build() -> None:
    built = PRESETS
    assert tuple(n for n in OCP_NAMES if built[n].free_time) == FREE_TIME_OCPS
    assert tuple(n for n in OCP_NAMES if not built[n].free_time) == FIXED_TIME_OCPS
    for name in FIXED_TIME_OCPS:
        assert built[name].N * built[name].h == REPORT_TF
    for name, ocp in built.items():
        for field in ("N", "h", "integrator", "substeps", "tf_bounds", "tf_guess", "w_T"):
            assert preset_value(name, field) == getattr(ocp, field), (name, field)
    assert set(REPORT_EQUATION) == set(OCP_NAMES)


def test_solve_description_names_the_presets(commands) -> None:
    text = " ".join(commands["solve"].description.split())
    for name, eq in REPORT_EQUATION.items():
        assert f"{name} {eq}" in text
    fixed = "/".join(REPORT_EQUATION[n] for n in FIXED_TIME_OCPS)
    assert f"Time grid of {fixed}:" in text
    assert f"N = round({REPORT_TF:g} / H)" in text and f"h = {REPORT_TF:g} s / N" in text
    free = re.search(r"free-time problems (\S+) use --N \(default (\d+)\)", text)
    assert free[1] == "/".join(REPORT_EQUATION[n] for n in FREE_TIME_OCPS)
    assert {preset_value(n, "N") for n in FREE_TIME_OCPS} == {int(free[2])}


OCP_DYNAMICS = OCP.__dataclass_fields__["dynamics"].default


def test_model_choices_are_the_library_kinds_and_dynamics(commands) -> None:
    assert {kind for kind, _ in MODEL_PATHS.values()} == set(MODEL_KINDS)
    assert {dyn for _, dyn in MODEL_PATHS.values()} == set(DYNAMICS)
    for command in ("solve", "closed-loop", "compare", "demo"):
        action = _action(commands, command, "--model")
        assert tuple(action.choices) == tuple(MODEL_PATHS)
        assert MODEL_PATHS[action.default] == (
            "pinocchio",
            OCP.__dataclass_fields__["dynamics"].default,
        )
        assert _help_default(action) == action.default


def test_closed_loop_choice_texts_cover_the_library_choices() -> None:
    assert tuple(STOP_ON_HELP) == STOP_ON
    assert tuple(CONVERGE_HELP) == CONVERGE_RULES
    assert tuple(APPLY_HELP) == APPLY_MODES


def test_closed_loop_description_is_the_default_config(commands) -> None:
    text = " ".join(commands["closed-loop"].description.split())
    ocp = controller_ocp(LOOP, LagrangianArm.exact())  # the controller the loop builds
    found = re.search(
        r"OCP \(16\) with (\w+), N = (\d+) intervals of h = (\S+) s \(a (\S+) s", text
    )
    assert found[1].lower() == ocp.integrator
    assert int(found[2]) == ocp.N and float(found[3]) == ocp.h
    assert float(found[4]) == pytest.approx(ocp.N * ocp.h)
    weights = re.search(r"Q = (\S+) I, R = (\S+) I, P = (\S+) I", text)
    for value, matrix in zip(weights.groups(), (ocp.Q, ocp.R, ocp.P), strict=True):
        assert float(value) == _as_scalar(matrix)
    sample = re.search(
        r"sampling time (\S+) s \(--apply (\w+): the plan's first (\d+) inputs", text
    )
    assert float(sample[1]) == LOOP.sample_time and sample[2] == LOOP.apply
    assert int(sample[3]) * LOOP.h == pytest.approx(LOOP.sample_time)
    plant = re.search(r"\((\d+) (\w+) steps per interval\)", text)
    assert int(plant[1]) == LOOP.plant_substeps and plant[2].lower() == LOOP.plant_method
    assert CONVERGE_HELP[LOOP.converge] in text and STOP_ON_HELP[LOOP.stop_on] in text
