"""Eigenvalue clipping of the exact Hessian's stage blocks, compiled (``csrc/convexify.c``).

:func:`clip_eigenvalues` gives each symmetric block ``H[k]`` (lower triangle read) the
eigenvalues of its scaled form ``diag(d_k) H_k diag(d_k)`` clipped from below at ``reg``,
``diag(d_k)^-1 V max(w, reg) V' diag(d_k)^-1``: the convexification of
:meth:`arm_sqp.sqp.steps.SQPSteps._convexify`.  numpy's batched ``eigh`` does it for the 101
blocks of 7 x 7 of a free-time two-link problem (Heun, N = 100) in about 0.4 ms, almost all of
it per-block overhead of LAPACK's driver; the compiled kernel does the same arithmetic
(Householder tridiagonalisation and implicit QL, the EISPACK ``tred2`` / ``tql2``) in one call.
A block whose scaled form minus ``reg`` (plus a rounding margin) has a Cholesky factor has
nothing to clip and is returned as it is (its lower triangle mirrored).  The results equal
numpy's to rounding (``tests/test_convexify.py`` holds them to 1e-12 relative on random,
indefinite, singular, positive-definite and recorded blocks).

The kernel is built per block size by :func:`arm_sqp.dynamics.codegen.build_library`.  Without
a C compiler, and for a batch the kernel declines (a non-finite entry, a zero scale, an entry
above 1e100, a QL iteration that does not converge), numpy's ``eigh`` runs: the result, or the
error, is then numpy's own.
"""

from __future__ import annotations

import ctypes
from importlib import resources

import numpy as np

from ..dynamics.codegen import CompilerUnavailableError, build_library

__all__ = ["clip_eigenvalues", "clip_eigenvalues_numpy", "load_library"]

_LOADED: dict[int, tuple[ctypes.CDLL | None, str]] = {}
"""Per block size: the loaded kernel and ``""``, or ``None`` and why (one build attempt per
size and process)."""


def load_library(n: int) -> tuple[ctypes.CDLL | None, str]:
    """The compiled kernel for blocks of ``n x n`` (built once per machine and size), or
    ``None`` and the reason."""
    n = int(n)
    if n not in _LOADED:
        source = resources.files("arm_sqp").joinpath("csrc/convexify.c").read_text()
        try:
            lib, _ = build_library(f"convexify_{n}", f"#define FIXED_N {n}\n" + source)
        except CompilerUnavailableError as exc:
            _LOADED[n] = None, f"no compiled convexification: {exc}"
        else:
            p = ctypes.c_void_p
            lib.cvx_clip.argtypes = [ctypes.c_int, p, p, ctypes.c_double, p]
            lib.cvx_clip.restype = ctypes.c_int
            _LOADED[n] = lib, ""
    return _LOADED[n]


def clip_eigenvalues_numpy(H: np.ndarray, d: np.ndarray, reg: float) -> np.ndarray:
    """The numpy path of :func:`clip_eigenvalues` (batched ``eigh``)."""
    dd = d[:, :, None] * d[:, None, :]
    w, V = np.linalg.eigh(H * dd)
    w = np.maximum(w, reg)
    return ((V * w[:, None, :]) @ V.transpose(0, 2, 1)) / dd


def clip_eigenvalues(H: np.ndarray, d: np.ndarray, reg: float) -> np.ndarray:
    """Clip the eigenvalues of the scaled blocks at ``reg`` (see the module docstring).

    Parameters
    ----------
    H : (M, n, n) symmetric blocks (units of the objective per unit of the variables squared;
        only the lower triangles are read).
    d : (M, n) the scales of each block's variables (nonzero), the scaled block being
        ``d_i H_ij d_j``.
    reg : the smallest eigenvalue kept in a scaled block (> 0).

    Returns
    -------
    (M, n, n) the convexified blocks, symmetric.
    """
    M, n = H.shape[0], H.shape[-1]
    lib = load_library(n)[0] if H.shape == (M, n, n) and d.shape == (M, n) else None
    if lib is not None:
        Hc = np.ascontiguousarray(H, dtype=np.float64)
        dc = np.ascontiguousarray(d, dtype=np.float64)
        out = np.empty_like(Hc)
        rc = lib.cvx_clip(M, Hc.ctypes.data, dc.ctypes.data, float(reg), out.ctypes.data)
        if rc == 0:
            return out
    return clip_eigenvalues_numpy(H, d, reg)
