"""Compiled frame kinematics: positions, Jacobians and velocity Jacobians of a list of frames.

What is generated
    CasADi SX writes the forward kinematics of the *reduced* ``pin.Model`` an
    :class:`~arm_sqp.Arm` integrates, from the joint placements, axes and frame placements
    :mod:`arm_sqp.dynamics.symbolic` reads for the dynamics (so locked joints are exactly as
    Pinocchio merged them).  For a list of F frames it generates three functions of one node, each
    looped over K nodes in C and called once through ctypes:

    * ``frames_pos(q) -> P``: world positions of the frames' origins [m], ``(K, F, 3)``;
    * ``frames_jac(q) -> P, J``: and their translation Jacobians ``dp/dq`` in world axes,
      ``(K, F, 3, nq)`` (Pinocchio's ``LOCAL_WORLD_ALIGNED`` rows);
    * ``frames_vel(q, v) -> pdot, dpdot_dq, J``: the world velocity ``J(q) v`` [m/s] of the
      origins and its derivatives (``dpdot_dv = J``).

    Jacobians are CasADi's symbolic derivatives of the SX positions, written out transposed
    so that their column-major storage is row-major ``(F, 3, nq)``.

Cache key
    The joint tree, axes, joint placements, the frames' parent joints and placements, the
    CasADi version and the source of this module and of :mod:`arm_sqp.dynamics.symbolic`
    (:func:`frames_key`).  One library per model and list of frames, built once through
    :func:`arm_sqp.dynamics.codegen.build_library`.

Check
    Every kernel, built or loaded, is held against Pinocchio
    (:func:`arm_sqp.model.kinematics.pinocchio_frame_terms`) on 8 random states before use; a
    relative difference above :data:`TOLERANCE` refuses it (:class:`CompiledPathError`).

Use
    :func:`frame_kernel` returns the kernel and registers it on the arm: from then on the
    arm's ``frame_position``, ``frame_jacobian`` and ``frame_velocity_jacobian``
    (:class:`~arm_sqp.model.ArmModel`) for that list of frames run on it (same results to
    1e-12; other lists still go through Pinocchio).
    :func:`make_frame_kernel` is the choice with the fallback, as
    :func:`~arm_sqp.dynamics.kernels.make_step_kernel`: the compiled kernel where it can be built,
    else the interpreted path with a :class:`~arm_sqp.dynamics.kernels.FallbackWarning`.
"""

from __future__ import annotations

import ctypes
import hashlib
from pathlib import Path

import numpy as np

from ..errors import InputError, ModelError
from ..model.kinematics import pinocchio_frame_terms
from . import codegen, symbolic
from .compiled import CompiledPathError
from .kernels import DYNAMICS, _say_once, model_path

TOLERANCE = 1e-12
"""Largest relative difference to Pinocchio a compiled frame kernel may show on the check."""

_GENERATOR = hashlib.sha256(
    b"".join(Path(m).read_bytes() for m in (__file__, symbolic.__file__))
).hexdigest()
_LOADED: dict[str, FrameKernel] = {}
_DP = ctypes.c_void_p


def frames_key(model, fids) -> str:
    """Hash of everything the generated library of Pinocchio frames ``fids`` depends on."""
    import casadi as ca

    h = hashlib.sha256(f"{_GENERATOR}|{ca.__version__}|frames".encode())
    parts = [np.asarray(model.parents, dtype=float)]
    parts.append(np.array([j.idx_v for j in model.joints[1:]], dtype=float))
    for kind, axis in symbolic.joint_axes(model):
        parts.append(np.r_[1.0 if kind == "prismatic" else 0.0, axis])
    parts += [np.asarray(model.jointPlacements[i].homogeneous) for i in range(1, model.njoints)]
    for fid in fids:
        frame = model.frames[fid]
        parts.append(np.r_[frame.parentJoint, np.asarray(frame.placement.homogeneous).ravel()])
    for part in parts:
        h.update(np.ascontiguousarray(part, dtype="<f8").tobytes())
        h.update(b"|")
    return h.hexdigest()


def frame_positions_sx(model, fids, q):
    """World positions (SX, ``3 F``) of the origins of Pinocchio frames ``fids`` at ``q``.

    Joint ``i`` sits at ``oMi[parent] * jointPlacements[i] * M_J(q_i)``, a frame at
    ``oMi[parentJoint] * placement``; constants go through :func:`symbolic._snap` as in the
    dynamics.
    """
    import casadi as ca

    axes = symbolic.joint_axes(model)
    R = [ca.DM.eye(3)] + [None] * (model.njoints - 1)
    p = [ca.DM.zeros(3)] + [None] * (model.njoints - 1)
    for i in range(1, model.njoints):
        kind, axis = axes[i - 1]
        qi = q[model.joints[i].idx_q]
        M0 = model.jointPlacements[i]
        R0, p0 = symbolic._snap(M0.rotation), symbolic._snap(M0.translation)
        par = int(model.parents[i])
        if kind == "prismatic":
            R[i] = R[par] @ R0
            p[i] = p[par] + R[par] @ (p0 + R0 @ (ca.DM(axis) * qi))
        else:
            R[i] = R[par] @ (R0 @ symbolic._joint_rotation(axis, qi))
            p[i] = p[par] + R[par] @ p0
    out = []
    for fid in fids:
        frame = model.frames[fid]
        j = int(frame.parentJoint)
        out.append(p[j] + R[j] @ symbolic._snap(frame.placement.translation))
    return ca.vertcat(*out)


def generate_source(model, fids) -> str:
    """The C source of the frame kernel of Pinocchio frames ``fids`` of ``model``."""
    import casadi as ca

    n, F = model.nq, len(fids)
    q, v = ca.SX.sym("q", n), ca.SX.sym("v", n)
    P = ca.densify(frame_positions_sx(model, fids, q))
    J = ca.densify(ca.jacobian(P, q))
    H = ca.densify(ca.jacobian(J @ v, q))
    funs = [
        ca.Function("frames_pos", [q], [P]),
        ca.Function("frames_jac", [q], [P, J.T]),
        ca.Function("frames_vel", [q, v], [J @ v, H.T, J.T]),
    ]
    gen = ca.CodeGenerator("arm_frames.c", {"with_header": False})
    for fun in funs:
        gen.add(fun)
    sz = {k: max(1, max(getattr(f, f"sz_{k}")() for f in funs)) for k in ("arg", "res", "iw", "w")}
    m = 3 * F
    return (
        gen.dump()
        + f"""
#define NQ {n}
#define NP {m}
#define FRAMES_WORK \\
  const casadi_real* arg[{sz["arg"]}]; casadi_real* res[{sz["res"]}]; \\
  casadi_int iw[{sz["iw"]}]; casadi_real w[{sz["w"]}]; int k;

void frames_pos_batch(int K, const double* Q, double* P) {{
  FRAMES_WORK
  for (k = 0; k < K; k++) {{
    arg[0] = Q + k*NQ; res[0] = P + k*NP;
    frames_pos(arg, res, iw, w, 0);
  }}
}}

void frames_jac_batch(int K, const double* Q, double* P, double* J) {{
  FRAMES_WORK
  for (k = 0; k < K; k++) {{
    arg[0] = Q + k*NQ; res[0] = P + k*NP; res[1] = J + k*NP*NQ;
    frames_jac(arg, res, iw, w, 0);
  }}
}}

void frames_vel_batch(int K, const double* Q, const double* V, double* PD, double* H,
                      double* J) {{
  FRAMES_WORK
  for (k = 0; k < K; k++) {{
    arg[0] = Q + k*NQ; arg[1] = V + k*NQ;
    res[0] = PD + k*NP; res[1] = H + k*NP*NQ; res[2] = J + k*NP*NQ;
    frames_vel(arg, res, iw, w, 0);
  }}
}}
"""
    )


class FrameTerms:
    """What both frame kernels offer: :meth:`evaluate` and three named shortcuts.

    Attributes: ``frames`` (tuple of str, the order of the results' frame axis), ``nq``,
    ``path`` (``"compiled"`` or ``"interpreted"``) and ``note`` (why not compiled, or "").
    """

    frames: tuple[str, ...]
    nq: int
    path = ""
    note = ""

    def evaluate(self, Q, order: int, V=None) -> tuple:
        """The frame terms at the rows of ``Q (K, nq)`` (and ``V (K, nq)``): ``(P,)`` for
        ``order`` 0, ``(P, J)`` for 1, ``(pdot, dpdot_dq, J)`` for 2; ``P (K, F, 3)`` [m],
        ``J (K, F, 3, nq)``, in world axes.  No finiteness check (the model's public methods
        make it)."""
        raise NotImplementedError

    def position(self, Q) -> np.ndarray:
        """World positions ``(K, F, 3)`` [m] at joint positions ``Q (K, nq)``."""
        return self.evaluate(Q, 0)[0]

    def jacobian(self, Q) -> tuple[np.ndarray, np.ndarray]:
        """``(P (K, F, 3), J (K, F, 3, nq))``."""
        return self.evaluate(Q, 1)

    def velocity_jacobian(self, Q, V) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(pdot (K, F, 3), dpdot_dq (K, F, 3, nq), dpdot_dv = J (K, F, 3, nq))``."""
        return self.evaluate(Q, 2, V)


class FrameKernel(FrameTerms):
    """Compiled kinematics of a fixed list of frames of an :class:`~arm_sqp.Arm` (attributes
    besides :class:`FrameTerms`' below).

    Attributes
    ----------
    build : codegen.BuildInfo
        Where the library is and whether it was compiled or loaded from the cache.
    check_error : float
        Largest relative difference to Pinocchio found by the check.
    """

    path = "compiled"

    def __init__(self, lib, build, nq: int, frames: tuple[str, ...]) -> None:
        self._lib, self.build, self.nq, self.frames = lib, build, nq, frames
        self._pos, self._jac = lib.frames_pos_batch, lib.frames_jac_batch
        self._vel = lib.frames_vel_batch
        self._pos.argtypes = [ctypes.c_int, _DP, _DP]
        self._jac.argtypes = [ctypes.c_int, _DP, _DP, _DP]
        self._vel.argtypes = [ctypes.c_int, *([_DP] * 5)]
        self.check_error = float("nan")

    def evaluate(self, Q, order: int, V=None) -> tuple:
        Q = np.ascontiguousarray(Q, dtype=float)
        n = self.nq
        if Q.ndim != 2 or Q.shape[1] != n:
            raise InputError(f"Q must have shape (K, {n}), got {Q.shape}")
        K, F = Q.shape[0], len(self.frames)
        # the results are views of one buffer: one data address to read (1 us each)
        m = K * F * 3
        if order == 0:
            P = np.empty((K, F, 3))
            self._pos(K, Q.ctypes.data, P.ctypes.data)
            return (P,)
        if order == 1:
            buf = np.empty(m * (1 + n))
            base = buf.ctypes.data
            self._jac(K, Q.ctypes.data, base, base + 8 * m)
            return buf[:m].reshape(K, F, 3), buf[m:].reshape(K, F, 3, n)
        V = np.ascontiguousarray(V, dtype=float)
        if V.shape != Q.shape:
            raise InputError(f"V must have the shape of Q {Q.shape}, got {V.shape}")
        buf = np.empty(m * (1 + 2 * n))
        base, i2 = buf.ctypes.data, m * (1 + n)
        self._vel(K, Q.ctypes.data, V.ctypes.data, base, base + 8 * m, base + 8 * i2)
        return (buf[:m].reshape(K, F, 3), buf[m:i2].reshape(K, F, 3, n),
                buf[i2:].reshape(K, F, 3, n))  # fmt: skip

    def __reduce__(self):
        raise TypeError("a compiled FrameKernel does not pickle: build it in each process")

    def __repr__(self) -> str:
        how = "cached" if self.build.cached else "built"
        return f"FrameKernel({list(self.frames)}, {self.build.path.name}, {how})"


class InterpretedFrames(FrameTerms):
    """:class:`FrameTerms` on the model's own path (``path`` ``"pinocchio"`` or
    ``"closed-form"``, as :class:`~arm_sqp.dynamics.kernels.InterpretedKernel`)."""

    def __init__(self, model, frames, note: str = "") -> None:
        self.model, self.nq, self.note = model, model.nq, note
        self.path = model_path(model)
        self._ids = model.frame_ids(frames)[0]
        self.frames = tuple(model.frame_names[i] for i in self._ids)

    def evaluate(self, Q, order: int, V=None) -> tuple:
        Q = np.ascontiguousarray(Q, dtype=float)
        V = None if V is None else np.ascontiguousarray(V, dtype=float)
        # an Arm's Pinocchio path even when a compiled kernel is registered on it
        terms = getattr(self.model, "_pinocchio_frame_terms", self.model._frame_terms)
        return terms(Q, self._ids, order, V)

    def __repr__(self) -> str:
        return f"InterpretedFrames({list(self.frames)}, {self.model.name!r})"


def check_states(model, n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random ``(Q, V)``: positions within the limits (at most 3), velocities in +-1."""
    lo = np.maximum(model.position_lower, -3.0)
    hi = np.minimum(model.position_upper, 3.0)
    return rng.uniform(lo, hi, (n, model.nq)), rng.uniform(-1.0, 1.0, (n, model.nq))


def verify(kernel: FrameKernel, arm, fids, *, seed: int = 0) -> float:
    """Hold ``kernel`` against Pinocchio on 8 random states; set and return ``check_error``.

    Raises :class:`CompiledPathError` above :data:`TOLERANCE` (relative: ``max|a - b| /
    max(1, max|b|)`` over every output).
    """
    Q, V = check_states(arm, 8, np.random.default_rng(seed))
    data = arm.model.createData()
    got = (*kernel.evaluate(Q, 1), *kernel.evaluate(Q, 2, V), *kernel.evaluate(Q, 0))
    ref = pinocchio_frame_terms(arm.model, data, fids, Q, 1)
    ref = (*ref, *pinocchio_frame_terms(arm.model, data, fids, Q, 2, V), ref[0])
    err = max(
        float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))
        for a, b in zip(got, ref, strict=True)
    )
    kernel.check_error = err
    if not err <= TOLERANCE:
        raise CompiledPathError(
            f"the compiled frame kinematics of {arm.name!r} differ from Pinocchio by {err:.3g} "
            f"(relative, above {TOLERANCE:g}) on random states; refusing them "
            f"({kernel.build.path})"
        )
    return err


def frame_kernel(arm, frames=None, *, seed: int = 0) -> FrameKernel:
    """Build (or load) and check the compiled kernel of ``frames`` of ``arm`` (an
    :class:`~arm_sqp.Arm`; ``frames`` a name, a list of names or None for the end effector),
    and register it on the arm (see the module docstring).

    Raises
    ------
    InputError: an unknown frame.  CompiledPathError: no compiler, the build failed, or the
    check found a difference to Pinocchio above :data:`TOLERANCE`.
    """
    ids, _ = arm.frame_ids(frames)
    names = tuple(arm.frame_names[i] for i in ids)
    fids = [arm._frame_pin_ids[i] for i in ids]
    try:
        key = frames_key(arm.model, fids)
        kernel = _LOADED.get(key)
        if kernel is None:
            lib, build = codegen.build_library(
                f"arm_frames{len(fids)}_{arm.nq}dof",
                lambda: generate_source(arm.model, fids),
                key,
            )
            kernel = FrameKernel(lib, build, arm.nq, names)
            verify(kernel, arm, fids, seed=seed)
            _LOADED[key] = kernel
    except (codegen.CompilerUnavailableError, ModelError) as exc:
        raise CompiledPathError(str(exc)) from None
    arm._frame_kernels[ids] = kernel
    return kernel


def make_frame_kernel(model, frames=None, dynamics: str = "compiled") -> FrameTerms:
    """The frame kernel of ``frames`` (a name, a list, or None for the end effector) of
    ``model``: compiled (:func:`frame_kernel`) where possible, with ``dynamics="compiled"``, an
    :class:`~arm_sqp.Arm` and a working compiler; else :class:`InterpretedFrames` (with a
    :class:`~arm_sqp.dynamics.kernels.FallbackWarning` once per reason when the compiled one
    failed; a closed-form model has no compiled path and warns not).  The result's frame axis
    is there even for one name."""
    if dynamics not in DYNAMICS:
        raise InputError(f"unknown dynamics {dynamics!r}; choose one of {DYNAMICS}")
    names = [model.ee_frame if frames is None else frames] if _one(frames) else list(frames)
    if dynamics == "interpreted" or not hasattr(model, "_frame_kernels"):
        return InterpretedFrames(model, names)
    try:
        return frame_kernel(model, names)
    except CompiledPathError as exc:
        note = f"compiled frame kinematics unavailable, using Pinocchio (slower): {exc}"
        _say_once(note)
        return InterpretedFrames(model, names, note)


def _one(frames) -> bool:
    return frames is None or isinstance(frames, str)
