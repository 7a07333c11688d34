"""Whether a C compiler is here (the compiled-path tests skip without one), and a switch-off."""

from __future__ import annotations

import pytest

from arm_sqp.dynamics import kernels
from arm_sqp.dynamics.codegen import CompilerUnavailableError, compiler

try:
    compiler()
    HAVE_CC = True
except CompilerUnavailableError:
    HAVE_CC = False
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="no C compiler: the compiled path is off")


def without_compiler(monkeypatch, tmp_path, *modules) -> None:
    """A missing ``CC``, an empty cache, and the in-process caches of ``modules`` (each with a
    ``_LOADED`` dict) and of the fallback notes emptied, for the rest of one test."""
    monkeypatch.setenv("CC", "/nonexistent/cc")
    monkeypatch.setenv("ARM_SQP_CACHE", str(tmp_path))
    for module in modules:
        monkeypatch.setattr(module, "_LOADED", {})
    monkeypatch.setattr(kernels, "_WARNED", set())
