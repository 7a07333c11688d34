"""The compiler flags of the compiled kernels: native code by default, its cache key, the switch
``ARM_SQP_NATIVE=0``, a compiler that refuses ``-march=native``, and native against plain
builds of the same kernel."""

from __future__ import annotations

import ctypes
import shutil
import stat
from pathlib import Path

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.dynamics import codegen
from arm_sqp.dynamics.compiled import CompiledKernel, check_states, generate_source, model_key
from arm_sqp.dynamics.integrators import Integrator
from arm_sqp.dynamics.kernels import InterpretedKernel
from compiler_check import needs_cc

SOURCE = "double twice(double x) { return 2.0*x; }\n"


def test_native_flags_are_the_default_and_can_be_switched_off(monkeypatch):
    monkeypatch.delenv("ARM_SQP_NATIVE", raising=False)
    assert codegen.flags() == codegen.CFLAGS + codegen.NATIVE_FLAGS
    monkeypatch.setenv("ARM_SQP_NATIVE", "0")
    assert codegen.flags() == codegen.CFLAGS


@needs_cc
def test_the_key_holds_the_flags_and_the_processor_of_native_code(monkeypatch):
    monkeypatch.delenv("ARM_SQP_NATIVE", raising=False)
    monkeypatch.setattr(codegen, "processor_identity", lambda: "cpu A")
    native_a = codegen.source_key(SOURCE)
    monkeypatch.setattr(codegen, "processor_identity", lambda: "cpu B")
    native_b = codegen.source_key(SOURCE)
    assert native_a != native_b  # another processor: another library
    monkeypatch.setenv("ARM_SQP_NATIVE", "0")
    plain_b = codegen.source_key(SOURCE)
    monkeypatch.setattr(codegen, "processor_identity", lambda: "cpu A")
    assert codegen.source_key(SOURCE) == plain_b  # plain code runs on either
    assert plain_b not in (native_a, native_b)


def test_processor_identity_names_the_instruction_sets():
    ident = codegen.processor_identity()
    assert ident and ident == codegen.processor_identity()
    try:
        cpuinfo = Path("/proc/cpuinfo").read_text().lower()
    except OSError:
        return
    if "flags" in cpuinfo:  # x86 Linux: the feature list -march=native reads
        assert "flags" in ident.lower() and "sse2" in ident


@needs_cc
def test_a_compiler_refusing_native_flags_builds_without_them(monkeypatch, tmp_path):
    real = shutil.which(codegen.compiler()[0])
    fake = tmp_path / "cc"
    fake.write_text(
        "#!/bin/sh\n"
        'for a in "$@"; do case "$a" in -march=*) '
        "echo \"error: unsupported option '$a'\" >&2; exit 1;; esac; done\n"
        f'exec {real} "$@"\n'
    )
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("CC", str(fake))
    monkeypatch.setenv("ARM_SQP_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("ARM_SQP_NATIVE", raising=False)
    lib, info = codegen.build_library("twice", SOURCE)
    lib.twice.restype, lib.twice.argtypes = ctypes.c_double, [ctypes.c_double]
    assert not info.cached and lib.twice(1.25) == 2.5
    # a real error is still one (and said so)
    with pytest.raises(codegen.CompilerUnavailableError, match="failed"):
        codegen.build_library("broken", "int f( {")


@needs_cc
def test_native_and_plain_kernels_agree(monkeypatch, tmp_path):
    """The generated step of the two-link arm built both ways: two libraries (four lanes
    with AVX, two without), both at Pinocchio's sensitivities to 1e-12, and bit for bit the
    same (no FMA contraction: native code does plain code's roundings)."""
    monkeypatch.setenv("ARM_SQP_CACHE", str(tmp_path))
    arm, integ = Arm.from_urdf(), Integrator("rk4", 2)
    key = model_key(arm, integ)
    X, U, h = check_states(arm, 30, np.random.default_rng(7))
    ref = InterpretedKernel(arm, integ).sensitivities(X, U, h)
    results, files = [], set()
    for native in ("1", "0"):
        monkeypatch.setenv("ARM_SQP_NATIVE", native)
        lib, info = codegen.build_library("flags_two_link", generate_source(arm, integ), key)
        files.add(info.path)
        kernel = CompiledKernel(lib, info, arm.nx, arm.nu)
        got = kernel.sensitivities(X, U, h)
        for a, b in zip(got, ref, strict=True):
            assert np.max(np.abs(a - b)) / max(1.0, np.max(np.abs(b))) < 1e-12
        results.append(got)
    assert len(files) == 2
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)
