"""The compiled kernel of the stage-wise QP path: ``csrc/riccati.c``, built per size.

The C source (the Riccati factorisation and its partial refactorisation, the solve with its
KKT check, the active-set guess, the RTI preparation, the interior point) is compiled once per
``(nx, nu)`` by :func:`arm_sqp.dynamics.codegen.build_library` and called through ctypes on
the arrays whose addresses :class:`Workspace` holds; :class:`arm_sqp.qp.riccati.RiccatiSolver`
drives it.
"""

from __future__ import annotations

import ctypes
import warnings
from importlib import resources

import numpy as np

from ..dynamics.codegen import CompilerUnavailableError, build_library

__all__ = ["Workspace", "load_library", "warn_once", "workspace_arrays"]

_FIELDS = (
    [(n, ctypes.c_int) for n in ("N", "nx", "nu", "nz", "m", "nterm", "nP", "nA", "nsmax", "n0")]
    + [(n, ctypes.c_void_p) for n in ("Pd", "Ad", "q", "b", "lb", "ub", "pmap1", "pmap2")]
    + [(n, ctypes.c_void_p) for n in ("amap", "H", "AB", "Pk", "K", "L", "fix", "free_idx")]
    + [(n, ctypes.c_void_p) for n in ("nfree", "sidx", "sterm", "S", "spiv")]
    + [("ns", ctypes.c_int)]
    + [(n, ctypes.c_void_p) for n in ("vq", "vc", "vx0", "vfix", "sval", "p", "kff", "w")]
    + [(n, ctypes.c_void_p) for n in ("lam", "mu", "tmp", "x", "y", "ybox", "grad", "dy")]
    + [("mu0", ctypes.c_void_p), ("L0", ctypes.c_void_p)]
    + [("lpiv", ctypes.c_void_p), ("lkind", ctypes.c_void_p), ("indefinite", ctypes.c_int)]
    + [("tie", ctypes.c_int), ("tol", ctypes.c_double)]
    + [("refine", ctypes.c_int), ("n_bad", ctypes.c_int), ("n_refined", ctypes.c_int)]
    + [("W", ctypes.c_void_p), ("changed", ctypes.c_int), ("schur_ok", ctypes.c_int)]
    + [("ng", ctypes.c_int), ("nzs", ctypes.c_int), ("G", ctypes.c_void_p)]
    + [("apos", ctypes.c_void_p), ("gpos", ctypes.c_void_p)]
)


class Workspace(ctypes.Structure):
    """The C struct ``rc_ws`` of ``csrc/riccati.c``: sizes, flags and array addresses."""

    _fields_ = _FIELDS


def workspace_arrays(layout, maps: tuple) -> dict[str, np.ndarray]:
    """The arrays :class:`Workspace` points at, for ``layout`` (a
    :class:`~arm_sqp.qp.stage_layout.StageLayout`) and its pattern ``maps`` (from
    :func:`arm_sqp.qp.stage_layout._maps`, kept by reference): values and work arrays zero,
    sized for at most ``nsmax = N nx + n_terminal + N ng`` stage-crossing (Schur) rows."""
    N, nx, nu, nt, ng = layout.N, layout.nx, layout.nu, layout.n_terminal, layout.ng
    nb, m, nzs = nx + nu, layout.m, layout.nz
    nz = N * nb + nx  # the stage variables (nzs: with the slacks)
    pmap1, pmap2, amap, _, apos, gpos = maps
    nsmax = N * nx + nt + N * ng
    f64 = lambda n: np.zeros(max(n, 1))  # noqa: E731
    i32 = lambda n: np.zeros(n, np.int32)  # noqa: E731
    return {
        "Pd": f64(len(pmap1)), "Ad": f64(len(amap)), "q": f64(nzs), "b": f64(m),
        "lb": f64(nzs), "ub": f64(nzs), "pmap1": pmap1, "pmap2": pmap2, "amap": amap,
        "H": f64(N * nb * nb + nx * nx), "AB": f64(N * nx * nb), "Pk": f64((N + 1) * nx * nx),
        "K": f64(N * nu * nx), "L": f64(N * nu * nu), "fix": i32(nzs),
        "free_idx": i32(N * nu), "nfree": i32(N), "sidx": i32(nsmax), "sterm": i32(nsmax),
        "S": f64(nsmax * nsmax), "spiv": i32(nsmax), "vq": f64(nz),
        "vc": f64(N * nx), "vx0": f64(nx), "vfix": f64(nzs), "sval": f64(nsmax),
        "p": f64((N + 1) * nx), "kff": f64(N * nu), "w": f64(nz), "lam": f64((N + 1) * nx),
        "mu": f64(nsmax), "tmp": f64(2 * nb * nb + 4 * nb), "x": f64(nzs), "y": f64(m),
        "ybox": f64(nzs), "grad": f64(nz), "dy": f64(m), "mu0": f64(nsmax),
        "L0": f64(nx * nx), "lpiv": i32(N * nu + nx), "lkind": i32(N + 1),
        "W": f64(nsmax * N * nx), "G": f64(N * ng * nx), "apos": apos, "gpos": gpos,
    }  # fmt: skip


_LIBS: dict[tuple[int, int], ctypes.CDLL] = {}
_LIB_ERROR: str = ""
_WARNED: set[str] = set()


def load_library(nx: int, nu: int) -> tuple[ctypes.CDLL | None, str]:
    """The compiled kernel for ``nx`` states and ``nu`` inputs (the sizes are compile-time
    constants, so the stage loops unroll), built once per machine and cached; or ``None`` and
    the reason.  Without a C compiler the reason is also issued once per process as a
    ``RuntimeWarning``."""
    global _LIB_ERROR
    key = (int(nx), int(nu))
    if key not in _LIBS and not _LIB_ERROR:
        source = resources.files("arm_sqp").joinpath("csrc/riccati.c").read_text()
        source = f"#define FIXED_NX {key[0]}\n#define FIXED_NU {key[1]}\n" + source
        try:
            lib, _ = build_library(f"riccati_{key[0]}x{key[1]}", source)
        except CompilerUnavailableError as exc:
            _LIB_ERROR = f"no compiled stage-wise QP path: {exc}"
        else:
            for fn in (lib.rc_factor, lib.rc_refactor, lib.rc_solve):
                fn.argtypes, fn.restype = [ctypes.c_void_p], ctypes.c_int
            lib.rc_guess.argtypes = [ctypes.c_void_p] * 3
            lib.rc_guess.restype = None
            lib.rc_prepare_dynamics.argtypes = [ctypes.c_void_p] * 7
            lib.rc_prepare_dynamics.restype = ctypes.c_int
            lib.rc_ipm.argtypes = [ctypes.c_void_p] * 5 + [ctypes.c_int, ctypes.c_double]
            lib.rc_ipm.restype = ctypes.c_int
            _LIBS[key] = lib
    if key not in _LIBS:
        warn_once(_LIB_ERROR + "; the band-LU polish and the general QP path are used")
        return None, _LIB_ERROR
    return _LIBS[key], ""


def warn_once(message: str) -> None:
    """Issue ``message`` as a RuntimeWarning the first time only (per process)."""
    if message not in _WARNED:
        _WARNED.add(message)
        warnings.warn(message, RuntimeWarning, stacklevel=3)
