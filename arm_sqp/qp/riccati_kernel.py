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

from ..dynamics.codegen import CompilerUnavailableError, build_library

__all__ = ["Workspace", "load_library", "warn_once"]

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
