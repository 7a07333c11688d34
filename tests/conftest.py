"""Shared pytest configuration: ``tests/`` on ``sys.path``, the ``slow`` marker and the
``bench`` fixture."""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

import pytest

_TESTS = str(Path(__file__).resolve().parent)
if _TESTS not in sys.path:  # for ``import casadi_peer`` (the independent CasADi + IPOPT peer)
    sys.path.insert(0, _TESTS)


def pytest_configure(config) -> None:
    config.addinivalue_line(
        "markers",
        "slow: takes more than about 5 s; runs by default, deselect with -m 'not slow'",
    )
    from arm_sqp.dynamics.codegen import CompilerUnavailableError, compiler

    try:
        compiler()
    except CompilerUnavailableError:
        # No C compiler: every test runs on the interpreted paths.  The fallback notes are
        # tested where they are made (test_compiled.py records the model path's explicitly);
        # elsewhere they are silenced, in this process and in the CLI subprocesses, so that
        # tests of exact stderr keep their meaning.
        notes = (
            "compiled dynamics unavailable",
            "no compiled stage-wise QP path",
            "compiled frame kinematics unavailable",
        )
        for note in notes:
            config.addinivalue_line("filterwarnings", f"ignore:{note}")
        os.environ["PYTHONWARNINGS"] = ",".join(f"ignore:{note}" for note in notes)


@pytest.fixture(scope="session")
def bench():
    """``benchmarks/bench_random_tasks.py`` as a module: its random tasks, IPOPT peer, rows."""
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_random_tasks.py"
    spec = importlib.util.spec_from_file_location("bench_random_tasks", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_random_tasks"] = module
    spec.loader.exec_module(module)
    return module
