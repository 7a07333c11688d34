"""Shared pytest configuration: ``tests/`` on ``sys.path`` and the ``slow`` marker."""

from __future__ import annotations

import sys
from pathlib import Path

_TESTS = str(Path(__file__).resolve().parent)
if _TESTS not in sys.path:  # for ``import casadi_peer`` (the independent CasADi + IPOPT peer)
    sys.path.insert(0, _TESTS)


def pytest_configure(config) -> None:
    config.addinivalue_line(
        "markers",
        "slow: takes more than about 5 s; runs by default, deselect with -m 'not slow'",
    )
