"""The compiled eigenvalue clipping (:mod:`arm_sqp.sqp.convexify`, ``csrc/convexify.c``) against
numpy's ``eigh`` (LAPACK, an independent computation): random symmetric, indefinite, singular,
zero and positive-definite blocks (with and without eigenvalues below the clip), blocks
recorded from SQP solves of (20) and (22), other block sizes; and the numpy fallback."""

from __future__ import annotations

import numpy as np
import pytest

from arm_sqp import Arm
from arm_sqp.ocp import make_ocp
from arm_sqp.sqp import SQPOptions, SQPSolver, convexify
from arm_sqp.sqp.convexify import clip_eigenvalues, clip_eigenvalues_numpy
from compiler_check import needs_cc, without_compiler

REG = 1e-6


def numpy_reference(H, d, reg):
    """numpy's eigh of the scaled blocks, eigenvalues clipped, rebuilt (written out here)."""
    dd = d[:, :, None] * d[:, None, :]
    w, V = np.linalg.eigh(H * dd)
    return np.einsum("kij,kj,klj->kil", V, np.maximum(w, reg), V) / dd


def assert_close(H, d, reg, rtol=1e-12):
    """The compiled result equals numpy's to ``rtol`` relative to each scaled block's norm."""
    got = clip_eigenvalues(H, d, reg)
    ref = numpy_reference(H, d, reg)
    dd = d[:, :, None] * d[:, None, :]
    scale = np.maximum(np.linalg.norm(H * dd, axis=(1, 2)), reg)
    err = np.linalg.norm((got - ref) * dd, axis=(1, 2)) / scale
    assert err.max() <= rtol, err.max()
    assert np.array_equal(got, got.transpose(0, 2, 1))  # exactly symmetric
    return got


def with_spectrum(rng, w, n):
    """Symmetric blocks ``Q diag(w_k) Q'`` with random orthogonal ``Q``."""
    Q = np.linalg.qr(rng.standard_normal((len(w), n, n)))[0]
    return np.einsum("kij,kj,klj->kil", Q, w, Q)


@pytest.fixture
def rng():
    return np.random.default_rng(7)


@needs_cc
def test_compiled_kernel_is_used():
    lib, why = convexify.load_library(7)
    assert lib is not None, why


@needs_cc
@pytest.mark.parametrize("n", [1, 3, 7, 9])
def test_random_symmetric_blocks(rng, n):
    M = 200
    A = rng.standard_normal((M, n, n)) * 10.0 ** rng.uniform(-3, 6, (M, 1, 1))
    H = A + A.transpose(0, 2, 1)
    d = np.where(rng.random((M, n)) < 0.3, 10.0 ** rng.uniform(-1, 3, (M, n)), 1.0)
    assert_close(H, d, REG)


@needs_cc
def test_indefinite_singular_and_zero_blocks(rng):
    n, M = 7, 120
    w = rng.standard_normal((M, n)) * 1e3
    w[:40, :3] = 0.0  # singular
    w[40:80, :] = -np.abs(w[40:80, :])  # negative definite
    H = with_spectrum(rng, w, n)
    H[80:90] = 0.0
    d = np.ones((M, n))
    got = assert_close(H, d, REG)
    # the clipped blocks' smallest eigenvalue is reg, the zero blocks are reg I
    assert np.allclose(np.linalg.eigvalsh(got)[:80, 0], REG, rtol=1e-6, atol=1e-9)
    assert np.allclose(got[80:90], REG * np.eye(n), rtol=0, atol=1e-20)


@needs_cc
def test_positive_definite_blocks(rng):
    """Blocks safely above the clip come back unchanged; positive-definite blocks with some
    eigenvalues below ``reg`` (or just around it) are still clipped, as numpy clips them."""
    n, M = 7, 90
    w = 10.0 ** rng.uniform(-2, 4, (M, n))
    w[30:60, :2] = [3e-7, 8e-7]  # PD but below the clip
    w[60:, 0] = REG * (1 + rng.uniform(-1e-9, 1e-9, 30))  # at the clip, to rounding
    H = with_spectrum(rng, w, n)
    d = np.ones((M, n))
    d[:, 5:] = 50.0
    H = H / (d[:, :, None] * d[:, None, :])
    got = assert_close(H, d, REG)
    assert np.allclose(got[:30], H[:30], rtol=1e-13, atol=0)
    dd = d[:, :, None] * d[:, None, :]
    w_got = np.linalg.eigvalsh(got[30:60] * dd[30:60])
    assert np.allclose(w_got[:, :2], REG, rtol=1e-6)  # raised to the clip, not kept


@needs_cc
def test_only_the_lower_triangle_is_read(rng):
    n, M = 7, 30
    A = rng.standard_normal((M, n, n))  # not symmetric: numpy's eigh reads the lower part
    got = clip_eigenvalues(A, np.ones((M, n)), REG)
    lower = np.tril(A) + np.tril(A, -1).transpose(0, 2, 1)
    assert np.allclose(got, numpy_reference(lower, np.ones((M, n)), REG), rtol=0, atol=1e-12)


@needs_cc
@pytest.mark.parametrize("problem", ["min-time", "energy-time"])
def test_blocks_recorded_from_solves(monkeypatch, problem):
    """The exact-Hessian blocks of real iterates (the SQP's own calls), scaled as it scales."""
    seen = []

    def spy(H, d, reg):
        seen.append((H.copy(), d.copy(), reg))
        return clip_eigenvalues_numpy(H, d, reg)

    from arm_sqp.sqp import steps

    monkeypatch.setattr(steps, "clip_eigenvalues", spy)
    ocp = make_ocp(problem, Arm.from_urdf(), integrator="heun", N=100)
    SQPSolver(ocp, SQPOptions(max_iter=8)).solve()
    assert len(seen) >= 5
    for H, d, reg in seen:
        assert_close(H, d, reg)


def test_non_finite_blocks_take_numpy(rng):
    """A block numpy's eigh would refuse or return NaN for gets numpy's answer, not another."""
    H = with_spectrum(rng, rng.standard_normal((5, 7)), 7)
    H[2, 3, 1] = np.nan
    d = np.ones((5, 7))
    with np.errstate(invalid="ignore"):
        try:
            ref = clip_eigenvalues_numpy(H, d, REG)
        except np.linalg.LinAlgError:
            with pytest.raises(np.linalg.LinAlgError):
                clip_eigenvalues(H, d, REG)
        else:
            got = clip_eigenvalues(H, d, REG)
            assert np.array_equal(np.isnan(got), np.isnan(ref))


def test_without_compiler_numpy_path(monkeypatch, tmp_path, rng):
    without_compiler(monkeypatch, tmp_path, convexify)
    assert convexify.load_library(7)[0] is None
    assert "no compiled convexification" in convexify.load_library(7)[1]
    H = with_spectrum(rng, rng.standard_normal((20, 7)), 7)
    d = np.ones((20, 7))
    assert np.array_equal(clip_eigenvalues(H, d, REG), clip_eigenvalues_numpy(H, d, REG))
