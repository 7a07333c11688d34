"""The RTI preparation's frame targets and path rows in one compiled call (``csrc/terms.c``).

What the numpy hot path does per linearisation -- the frame kinematics of every node
(:meth:`~arm_sqp.ocp.evaluation.TermObjective.node_kinematics`), the targets' ``P`` and ``q``
(:class:`~arm_sqp.sqp.hot_costs.HotCosts`) and the path rows' ``g_r`` and ``b_r``
(:meth:`Subproblem._load_path_rows <arm_sqp.sqp.subproblem.Subproblem._load_path_rows>`) --
:class:`TermKernel` does in one ctypes call: the C gathers the joint positions of ``z``, calls
the compiled frame kernel (:mod:`arm_sqp.dynamics.frames`) through a function pointer, and
writes the targets' ``2 J' W J`` and ``2 J' W (r - J q_k)`` into copies of the linear terms'
``P`` and ``q``, and the rows of keep-out spheres and half-spaces into the backend's ``A``
values and ``b_eq``; the same arithmetic as the numpy path, so equal to rounding
(``tests/test_term_kernel.py`` holds them to 1e-10 on random iterates).  On a model whose frames
are not compiled (the interpreted path, the closed-form arm) the kinematics come from the model
and the C does the rest.

It applies at fixed final time when every nonlinear cost term is a
:class:`~arm_sqp.ocp.terms.FramePositionCost` and every path term a
:class:`~arm_sqp.ocp.terms.KeepOutSphere` or :class:`~arm_sqp.ocp.terms.HalfSpace`
(:meth:`TermKernel.applies`); otherwise, and without a C compiler, the numpy path runs.
The C source is generic in the sizes (one library per machine, built by
:func:`arm_sqp.dynamics.codegen.build_library`).
"""

from __future__ import annotations

import ctypes
from importlib import resources

import numpy as np

from ..dynamics.codegen import CompilerUnavailableError, build_library
from ..ocp.terms import HalfSpace, KeepOutSphere
from .hot_costs import HotCosts

_I, _D, _P = ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p


class _Workspace(ctypes.Structure):
    """The C struct ``ht_ws`` of ``csrc/terms.c``: sizes and array addresses."""

    _fields_ = (
        [(n, _I) for n in ("K", "nq", "nx", "F", "nP", "nz")]
        + [("jac", _P), ("qoff", _P), ("Q", _P), ("P", _P), ("J", _P)]
        + [("nt", _I)]
        + [(n, _P) for n in ("t_col", "t_k0", "t_k1", "t_W2", "t_ref")]
        + [("ntri", _I)]
        + [(n, _P) for n in ("iq", "jq", "pos", "pscale", "qscale", "P0", "q0", "Px", "q")]
        + [("ng", _I)]
        + [(n, _P) for n in ("g_kind", "g_col", "g_par", "apos", "ascale", "Ad", "b")]
    )


_LOADED: dict[str, object] = {}
"""``{"lib": CDLL}`` once built, or ``{"error": why}`` (one attempt per process)."""


def load_library() -> tuple[ctypes.CDLL | None, str]:
    """The compiled ``csrc/terms.c`` (built once per machine, cached), or ``None`` and why."""
    if not _LOADED:
        source = resources.files("arm_sqp").joinpath("csrc/terms.c").read_text()
        try:
            lib, _ = build_library("hot_terms", source)
        except CompilerUnavailableError as exc:
            _LOADED["error"] = f"no compiled term kernel: {exc}"
        else:
            lib.ht_eval.argtypes, lib.ht_eval.restype = [_D, _D], ctypes.c_int
            _LOADED["lib"] = lib
    return _LOADED.get("lib"), _LOADED.get("error", "")


def _ints(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.intc)


def _floats(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=float)


class TermKernel:
    """The compiled term values of ``sub`` (a :class:`~arm_sqp.sqp.subproblem.Subproblem`
    for which :meth:`applies`); build it with :meth:`make`.

    After :meth:`evaluate` at ``z``: :attr:`Px` and :attr:`q` hold the scaled subproblem's
    Hessian values and gradient (when the costs have frame targets: :attr:`has_targets`), and
    the backend's ``A`` values and ``b_eq`` hold the path rows at ``z``.
    """

    def __init__(self, sub, lib) -> None:
        ms, costs = sub.ms, sub.ms.costs
        self.ms, self.sub, self._lib = ms, sub, lib
        model, N, nq, nx = ms.model, ms.N, ms.model.nq, ms.nx
        K = N + 1
        frames = list(costs.frames)
        F = len(frames)
        keep = []  # (every array the C reads or writes: alive as long as the kernel)
        ws = _Workspace(K=K, nq=nq, nx=nx, F=F, nz=ms.nz)

        def addr(arr):
            keep.append(arr)
            return arr.ctypes.data

        ws.qoff = addr(_ints(ms.ix[:, 0]))
        self.Q, self.P, self.J = np.empty((K, nq)), np.empty((K, F, 3)), np.empty((K, F, 3, nq))
        ws.Q, ws.P, ws.J = addr(self.Q), addr(self.P), addr(self.J)
        self._frames = frames
        self._frame_kernel = self._compiled_frames(model, frames)  # (kept: its library's code)
        self.compiled_frames = self._frame_kernel is not None
        if self.compiled_frames:
            ws.jac = ctypes.cast(self._frame_kernel._jac, ctypes.c_void_p).value
        # frame targets: the linear terms' values and the position blocks' places (HotCosts)
        self.has_targets = not ms.constant_hessian
        if self.has_targets:
            hot = HotCosts(sub)
            self.Px, self.q = hot.P0.copy(), hot.q0.copy()
            ts = hot.targets
            ws.nt = len(ts)
            ws.t_col = addr(_ints(hot.cols))
            ws.t_k0 = addr(_ints([0 if t.stage == "running" else N for t in ts]))
            ws.t_k1 = addr(_ints([N if t.stage == "running" else K for t in ts]))
            ws.t_W2 = addr(_floats([2.0 * t.weight for t in ts]))
            ws.t_ref = addr(_floats([t.target for t in ts]))
            ws.ntri, ws.nP = len(hot.iq), len(hot.P0)
            ws.iq, ws.jq, ws.pos = addr(_ints(hot.iq)), addr(_ints(hot.jq)), addr(_ints(hot.pos))
            ws.pscale, ws.qscale = addr(_floats(hot.scale)), addr(_floats(hot.Dq))
            ws.P0, ws.q0 = addr(_floats(hot.P0)), addr(_floats(hot.q0))
            ws.Px, ws.q = addr(self.Px), addr(self.q)
        # path rows: one frame per row, in PathRows' order (term by term, frame by frame)
        ws.ng = ms.ng
        if ms.ng:
            kinds, cols, pars = [], [], []
            for t in ms.path.terms:
                for f in t.frames:
                    sphere = type(t) is KeepOutSphere
                    kinds.append(0 if sphere else 1)
                    cols.append(frames.index(f))
                    pars.append([*t.center, t.radius] if sphere else [*t.normal, t.offset])
            ws.g_kind, ws.g_col = addr(_ints(kinds)), addr(_ints(cols))
            ws.g_par = addr(_floats(pars))
            ws.apos, ws.ascale = addr(_ints(sub._path_pos)), addr(_floats(sub._path_scale))
        self._keep, self._ws = keep, ws
        self._ws_addr = ctypes.addressof(ws)
        self._Ad = self._b = None  # (the backend's arrays the rows are written into)
        self._rows0 = ms.path_row0

    @staticmethod
    def applies(ms) -> bool:
        """Fixed final time; the costs linear or frame targets besides linear terms
        (:meth:`HotCosts.applies`); every path term a keep-out sphere or a half-space; and at
        least one of frame targets and path rows."""
        if ms.free_time or ms.nt:
            return False
        costs_ok = ms.constant_hessian or HotCosts.applies(ms)
        path_ok = not ms.ng or all(type(t) in (KeepOutSphere, HalfSpace) for t in ms.path.terms)
        return costs_ok and path_ok and (bool(ms.ng) or not ms.constant_hessian)

    @classmethod
    def make(cls, sub) -> TermKernel | None:
        """The kernel of ``sub``, or None when it does not apply or there is no compiler (the
        numpy path then runs; no warning: the results are the same)."""
        if not cls.applies(sub.ms):
            return None
        lib, _ = load_library()
        return None if lib is None else cls(sub, lib)

    @staticmethod
    def _compiled_frames(model, frames):
        """The compiled :class:`~arm_sqp.dynamics.frames.FrameKernel` of ``frames`` that
        ``model`` uses, or None (frames not compiled: the model's path then gives ``P``,
        ``J``)."""
        from ..dynamics.frames import FrameKernel

        kernels = getattr(model, "_frame_kernels", None)
        if kernels is None:
            return None
        ids = model.frame_ids(frames)[0]
        if ids not in kernels:  # (the model's first Jacobian call builds it, if it compiles)
            model.frame_jacobian(np.zeros((1, model.nq)), frames)
        kernel = kernels.get(ids)
        return kernel if isinstance(kernel, FrameKernel) else None

    def evaluate(self, z: np.ndarray) -> bool:
        """Write the terms' values at ``z`` (unscaled); False (nothing written) when a joint
        position of ``z`` is not finite: the numpy path then says why."""
        if z.dtype != np.float64 or not z.flags.c_contiguous:  # (the C reads z's memory)
            z = np.ascontiguousarray(z, dtype=float)
        ws, be = self._ws, self.sub.backend
        if self.ms.ng:  # the backend's arrays (the same ones unless it was set up again)
            Ad, b = be.A_eq.data, be.b_eq
            if Ad is not self._Ad or b is not self._b:
                self._Ad, self._b = Ad, b
                ws.Ad, ws.b = Ad.ctypes.data, b[self._rows0 :].ctypes.data
        if not ws.jac:  # the model's kinematics (interpreted or closed form)
            Q = z[self.ms.ix][:, : self.ms.model.nq]
            if not np.isfinite(Q).all():
                return False
            P, J = self.ms.model.frame_jacobian(Q, self._frames)
            self.P[...], self.J[...] = P, J
        return self._lib.ht_eval(self._ws_addr, z.ctypes.data) == 0
