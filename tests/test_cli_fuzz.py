"""Property test of the command-line contract: random strings and numbers for every option of
every command give exit code 0, 1 or 2, at most one error line and never a traceback.

The options are read from the parser itself, so a new option is fuzzed without touching this
file.  Examples stay small and fast: the options that set a problem's size (``--N``,
``--max-samples``, ``--dt``, ...) draw from a hostile but small set (negative, zero, fractional,
text, non-finite, tiny), each command starts from small fixed settings that a fuzzed option may
override, ``--meshcat`` (a live server that waits for the animation) is left to
``test_viewer.py``, and ``demo``'s minute of solving is replaced by nothing (its options are
what is fuzzed here; ``test_demo.py`` runs it whole).
"""

from __future__ import annotations

import argparse
import os

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arm_sqp.cli import app as cli
from arm_sqp.cli import demo

#: Options each command starts with (overridable by a fuzzed option given after them).
BASE = {
    "model": [],
    "solve": ["--ocp", "terminal-penalty", "--N", "4", "--max-iter", "3"],
    "compare": ["--what", "integrators", "--max-iter", "1"],
    "closed-loop": ["--model", "closed-form", "--N", "5", "--max-samples", "2"],
    "demo": [],
}
SKIPPED = {"--meshcat", "--help", "-h"}
SIZE_OPTIONS = {
    "--N", "--max-samples", "--dt", "--sample-time", "--stay-time", "--substeps", "--max-iter",
    "--sqp-iterations", "--tf-min", "--tf-max", "--tf-guess", "--time-limit",
}  # fmt: skip
SMALL = ["-1", "0", "1", "2", "3", "0.5", "1e-3", "abc", "nan", "-inf", "1e400", "", "2,3"]
HOSTILE = [
    "", " ", "-", "--", ",", ",,", "nan", "inf", "-inf", "1e400", "1/0", "pi/0", "((1", "1)",
    "(" * 300 + "1" + ")" * 300, "-" * 300 + "1", "1,2", "1,2,3", "1,2,3,4", "0,0,0,0", "pi",
    "-pi/2,0", "1e-300", "1e300", "0x10", "1_000", "\u00e9", "a b", "..", "/", ".", "/dev/null",
    "/nonexistent/dir/file.npz", "x.npz", "x.csv", "x.json", "x.txt",
]  # fmt: skip
TEXT = st.text(alphabet=st.characters(blacklist_categories=("Cs", "Cc")), min_size=0, max_size=12)
NUMBER = st.one_of(
    st.integers(min_value=-(10**12), max_value=10**12).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)
VALUE = st.one_of(st.sampled_from(HOSTILE), TEXT, NUMBER)


def _options(command: str) -> list[argparse.Action]:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [
        a
        for a in sub.choices[command]._actions
        if a.option_strings and not set(a.option_strings) & SKIPPED
    ]


def _argument(action: argparse.Action) -> st.SearchStrategy[list[str]]:
    flag = max(action.option_strings, key=len)
    if action.nargs == 0:
        return st.just([flag])
    if flag in SIZE_OPTIONS:
        values = st.sampled_from(SMALL)
    elif action.choices:
        values = st.one_of(st.sampled_from(list(action.choices)), VALUE)
    else:
        values = VALUE
    return values.map(lambda v: [flag, v])


def _argv(command: str) -> st.SearchStrategy[list[str]]:
    actions = _options(command)
    picks = st.lists(st.sampled_from(actions), max_size=4, unique_by=id)
    return picks.flatmap(
        lambda chosen: st.tuples(*(_argument(a) for a in chosen)).map(
            lambda parts: [command, *BASE[command], *(x for p in parts for x in p)]
        )
    )


def _check_contract(capsys, argv: list[str]) -> None:
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert code in (0, 1, 2), (argv, code, err)
    assert "Traceback" not in err and "Traceback" not in out, (argv, err)
    errors = [line for line in err.splitlines() if line.startswith("arm-sqp: error")]
    assert len(errors) <= 1, (argv, err)
    if code == 2:
        assert len(errors) == 1, (argv, err)
        assert errors[0] == err.strip().splitlines()[-1], (argv, err)
    if code == 1:
        assert err.strip(), (argv, "exit 1 must say why on stderr")


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    """Run in an empty folder (fuzzed paths are written there) with demo's solving stubbed."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(demo, "_open_loop", lambda *a, **k: ([], [], [], []))
    monkeypatch.setattr(demo, "_closed_loop", lambda *a, **k: ({}, [], []))
    os.environ.pop("ARM_SQP_PROGRESS", None)
    return tmp_path


FUZZ = settings(
    max_examples=int(os.environ.get("ARM_SQP_FUZZ_EXAMPLES", "25")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    derandomize=True,
)


@pytest.mark.parametrize("command", list(BASE))
def test_every_option_keeps_the_exit_code_contract(capsys, in_tmp, command):
    @FUZZ
    @given(argv=_argv(command))
    def check(argv):
        _check_contract(capsys, argv)

    check()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["model", "--q", "(" * 2000 + "1" + ")" * 2000 + ",0"], "deeper than 100 levels"),
        (["model", "--q=" + "-" * 5000 + "1,0"], "deeper than 100 levels"),
        (["closed-loop", "--scenario", "noise", "--seed", "-1"], "--seed must be >= 0"),
        (["closed-loop", "--seed", "5"], "scenario nominal measures the exact state"),
        (["solve", "--ocp", "terminal-penalty", "--N", "nan"], "is not an integer"),
        (["solve", "--ee-goal", "1,0,1", "--obstacle", "0,0,1,nan"], "is not a finite number"),
        (["closed-loop", "--obstacle", "1,2,3,0"], "--obstacle 1: radius must be positive"),
    ],
)
def test_known_hostile_inputs_are_one_line(capsys, argv, message):
    code = cli.main(argv)
    out, err = capsys.readouterr()
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and err.startswith("arm-sqp: error:"), err
    assert message in err
