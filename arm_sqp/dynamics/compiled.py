"""The compiled model path: the integrator step of an :class:`~arm_sqp.Arm` as generated C.

What is generated
    CasADi writes C for ``M(q)``, ``b(q, v)`` and ``d tau / d[q, v]`` of
    :mod:`arm_sqp.dynamics.symbolic` (about 200 instructions for the two-link arm, 5k for the
    UR5, 10k for the Panda).  The C of :mod:`arm_sqp.dynamics.c_step` turns them into ``ddq``
    (Cholesky of ``M``) and applies the explicit Runge-Kutta scheme with substeps; that of
    :mod:`arm_sqp.dynamics.c_lanes` adds the Jacobians and the same forward-mode sensitivity
    recursion as :mod:`arm_sqp.dynamics.integrators` (so the sensitivities are the exact
    derivatives of the discrete map), four intervals per SIMD vector, looping over the ``n``
    intervals given at run time.
    Generating one state derivative rather than ``N`` unrolled steps keeps gcc at 0.3-1 s for
    the two-link arm and a few seconds for 6-7 joints (more on a loaded machine).

Cache key
    The numbers the generated code is made of -- the reduced Pinocchio model's joint tree,
    axes, placements, inertias, armature and gravity, i.e. everything the URDF text, the
    armature, the locked joints and their reference configuration determine -- plus the
    integrator, its substeps, the CasADi version and the source of this module, of
    :mod:`arm_sqp.dynamics.symbolic`, :mod:`arm_sqp.dynamics.c_step` and
    :mod:`arm_sqp.dynamics.c_lanes`.  ``N`` is not part
    of it: the
    library takes the number of intervals at run time, so one build serves every horizon.
    A cache hit skips the symbolic construction and the code generation as well as the
    compiler (:mod:`arm_sqp.dynamics.codegen`).

Check
    Every kernel, built or loaded from the cache, is held against the interpreted path
    (Pinocchio) on random states before it is used; a relative difference above
    :data:`TOLERANCE` refuses it (:class:`CompiledPathError`, so :func:`make_step_kernel
    <arm_sqp.dynamics.kernels.make_step_kernel>` falls back and says why).  Loaded kernels are
    kept per
    process, so the check runs once per model and integrator.
"""

from __future__ import annotations

import ctypes
import hashlib
from pathlib import Path

import numpy as np

from ..errors import ArmSQPError, InputError, ModelError
from . import c_lanes, c_step, codegen, symbolic
from .integrators import Integrator
from .kernels import InterpretedKernel, check_batch, output_arrays, output_state

TOLERANCE = 1e-10
"""Largest relative difference to Pinocchio a compiled kernel may show on the check."""

_GENERATOR = hashlib.sha256(
    b"".join(
        Path(m).read_bytes()
        for m in (__file__, symbolic.__file__, c_step.__file__, c_lanes.__file__)
    )
).hexdigest()
_LOADED: dict[str, CompiledKernel] = {}
_DP = ctypes.c_void_p


class CompiledPathError(ArmSQPError):
    """The compiled path cannot be used here (no compiler, build failed, check failed)."""


def model_key(model, integrator: Integrator) -> str:
    """Hash of everything the generated library depends on (see the module docstring)."""
    import casadi as ca

    h = hashlib.sha256()
    h.update(f"{_GENERATOR}|{ca.__version__}|{integrator.name}|{integrator.substeps}".encode())
    pm = model.model
    parts = [
        np.asarray(pm.parents, dtype=float),
        np.array([j.idx_v for j in pm.joints[1:]], dtype=float),
        np.asarray(pm.armature, dtype=float),
        np.asarray(pm.gravity.linear, dtype=float),
    ]
    for kind, axis in symbolic.joint_axes(pm):
        parts.append(np.r_[1.0 if kind == "prismatic" else 0.0, axis])
    for i in range(1, pm.njoints):
        parts.append(np.asarray(pm.jointPlacements[i].homogeneous).ravel())
        inertia = pm.inertias[i]
        parts.append(np.r_[inertia.mass, inertia.lever, np.asarray(inertia.inertia).ravel()])
    for part in parts:
        h.update(np.ascontiguousarray(part, dtype="<f8").tobytes())
        h.update(b"|")
    return h.hexdigest()


def generate_source(model, integrator: Integrator) -> str:
    """The complete C source of the kernel of ``model`` (an :class:`~arm_sqp.Arm`)."""
    import casadi as ca

    funs = symbolic.dynamics_functions(model.model)
    # the scalar code needs M and b (the step, the rollout, the inverse dynamics); the
    # sensitivities run on lanes (c_lanes) with both functions rewritten for vectors
    scalar, both = (ca.CodeGenerator(f"arm_kernel{i}.c", {"with_header": False}) for i in (0, 1))
    scalar.add(funs[0])
    for fun in funs:
        both.add(fun)
    sizes = {
        "arg": max(f.sz_arg() for f in funs),
        "res": max(f.sz_res() for f in funs),
        "iw": max(f.sz_iw() for f in funs),
        "w": max(f.sz_w() for f in funs),
    }
    return (
        scalar.dump()
        + c_step.rk_source(model.nq, integrator, sizes)
        + c_lanes.lane_functions(both.dump())
        + c_lanes.lane_source(integrator)
    )


class CompiledKernel:
    """:class:`~arm_sqp.dynamics.kernels.StepKernel` on a compiled library (see the module
    docstring).

    Attributes
    ----------
    build : codegen.BuildInfo
        Where the library is and whether this process compiled it or loaded it from the cache.
    check_error : float
        Largest relative difference to the interpreted path found by the check.
    """

    path = "compiled"
    note = ""

    def __init__(self, lib: ctypes.CDLL, build: codegen.BuildInfo, nx: int, nu: int) -> None:
        self._lib, self.build, self.nx, self.nu = lib, build, nx, nu
        self._step = lib.arm_step
        self._step.argtypes = [ctypes.c_int, _DP, _DP, _DP, _DP]
        self._sens = lib.arm_step_sens
        self._sens.argtypes = [ctypes.c_int, *([_DP] * 7)]
        self._rollout = lib.arm_rollout
        self._rollout.argtypes = [ctypes.c_int, _DP, _DP, _DP]
        self._gravity = lib.arm_gravity
        self._gravity.argtypes = [ctypes.c_int, _DP, _DP]
        self._lin = lib.arm_linearize
        self._lin.argtypes = [ctypes.c_int, *([_DP] * 4), ctypes.c_int, *([_DP] * 7)]
        self._track = lib.arm_track
        _DB = ctypes.c_double
        self._track.argtypes = [ctypes.c_int, _DP, _DP, _DB, _DB, _DP, _DB, _DP]
        self.check_error = float("nan")
        # the last call's arguments and their data addresses, for a caller that passes the
        # same preallocated arrays again (the RTI preparation): checking them and reading
        # seven ``.ctypes.data`` costs more than 10 us, against 35 us for the kernel itself
        self._hot_step: tuple | None = None
        self._hot_sens: tuple | None = None

    def step(self, X, U, h, out=None) -> np.ndarray:
        hot = self._hot_step
        if hot is not None and out is not None and _same(hot[0], (X, U, h, out)):
            self._step(*hot[1])
            return out
        X_c, U_c, h_c = check_batch(X, U, h, self.nx, self.nu)
        F = output_state(X_c.shape[0], self.nx, out)
        args = (X_c.shape[0], X_c.ctypes.data, U_c.ctypes.data, h_c.ctypes.data, F.ctypes.data)
        self._step(*args)
        if out is not None and X_c is X and U_c is U and h_c is h:
            self._hot_step = ((X, U, h, out), args)
        return F

    def sensitivities(self, X, U, h, out=None):
        hot = self._hot_sens
        if hot is not None and out is not None and _same(hot[0], (X, U, h, out)):
            self._sens(*hot[1])
            return out
        X_c, U_c, h_c = check_batch(X, U, h, self.nx, self.nu)
        n, nx, nu = X_c.shape[0], self.nx, self.nu
        if out is None:
            # one buffer for the four results (one data address to read, not four)
            m = n * nx
            i1, i2, i3, i4 = m, m * (1 + nx), m * (1 + nx + nu), m * (2 + nx + nu)
            buf = np.empty(i4)
            outs = (buf[:i1].reshape(n, nx), buf[i1:i2].reshape(n, nx, nx),
                    buf[i2:i3].reshape(n, nx, nu), buf[i3:].reshape(n, nx))  # fmt: skip
            base = buf.ctypes.data
            pointers = (base, base + 8 * i1, base + 8 * i2, base + 8 * i3)
        else:
            outs = output_arrays(n, nx, nu, out)
            pointers = (a.ctypes.data for a in outs)
        args = (n, X_c.ctypes.data, U_c.ctypes.data, h_c.ctypes.data, *pointers)
        self._sens(*args)
        if out is not None and X_c is X and U_c is U and h_c is h:
            self._hot_sens = ((X, U, h, out), args)
        return outs

    def rollout(self, x0, U, h) -> np.ndarray:
        """States ``(n + 1, nx)`` from ``x0`` under inputs ``U (n, nu)``, the compiled step
        applied in sequence in one call (as :meth:`arm_sqp.Integrator.simulate`)."""
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.nx,):
            raise InputError(f"x0 must have shape ({self.nx},), got {x0.shape}")
        n = np.shape(U)[0] if np.ndim(U) == 2 else 0
        X = np.empty((n + 1, self.nx))
        X[0] = x0
        _, U, h = check_batch(X[:-1], U, h, self.nx, self.nu)
        self._rollout(n, U.ctypes.data, h.ctypes.data, X.ctypes.data)
        return X

    def linearize_plan(self, h, x0, x_goal, terminal: bool, pos, jac_template) -> tuple:
        """What :meth:`linearize_rows` needs besides ``z``, with its data addresses read once.

        Parameters
        ----------
        h : (n,) interval lengths [s];  x0, x_goal : (nx,) start and goal states (``x0`` is
        read at every call: change it in place);  terminal : rows ``x_n = x_goal`` present;
        pos : int32 (n (nx^2 + nx nu),), where each entry of ``-Fx_k``, ``-Fu_k`` (row by row)
        goes in the Jacobian's values;  jac_template : those values with the constant entries.
        """
        arrays = [np.ascontiguousarray(h, dtype=float), x0, np.array(x_goal, dtype=float),
                  np.ascontiguousarray(pos, dtype=np.int32)]  # fmt: skip
        if not (x0.dtype == np.float64 and x0.flags.c_contiguous and x0.shape == (self.nx,)):
            raise InputError(f"x0 must be a C-contiguous float64 array of shape ({self.nx},)")
        n, nx, nu = arrays[0].shape[0], self.nx, self.nu
        m = n * nx
        cuts = (m, m * (1 + nx), m * (1 + nx + nu), m * (2 + nx + nu))
        n_c = nx * (n + 1 + (1 if terminal else 0))
        pointers = tuple(a.ctypes.data for a in arrays)
        return (n, terminal, cuts, n_c, np.asarray(jac_template, dtype=float), arrays, pointers)

    def linearize_rows(self, z, plan: tuple):
        """The linearisation rows of a fixed-time transcription at ``z`` (its decision vector,
        stage-major, C-contiguous float64) in one call (``arm_linearize``): returns
        ``(F, Fx, Fu, Fh, jac_values, constraints)``, views of one fresh buffer.  No checks:
        the transcription's own arrays and :meth:`linearize_plan` only."""
        n, terminal, (i1, i2, i3, i4), n_c, template, _, (ph, px0, pxg, ppos) = plan
        nx, nu, n_jac = self.nx, self.nu, template.shape[0]
        buf = np.empty(i4 + n_jac + n_c)
        buf[i4 : i4 + n_jac] = template
        base = buf.ctypes.data
        self._lin(
            n, z.ctypes.data, ph, px0, pxg, int(terminal), ppos,
            base, base + 8 * i1, base + 8 * i2, base + 8 * i3, base + 8 * i4,
            base + 8 * (i4 + n_jac),
        )  # fmt: skip
        return (buf[:i1].reshape(n, nx), buf[i1:i2].reshape(n, nx, nx),
                buf[i2:i3].reshape(n, nx, nu), buf[i3:i4].reshape(n, nx),
                buf[i4 : i4 + n_jac], buf[i4 + n_jac :])  # fmt: skip

    def gravity(self, Q) -> np.ndarray:
        """Generalised gravity ``G(q)`` [Nm] of the rows of ``Q (n, nq)``, shape ``(n, nq)``
        (``b(q, 0)`` of the generated dynamics; equals ``Arm.gravity`` row by row)."""
        nq = self.nx // 2
        Q = np.ascontiguousarray(Q, dtype=float)
        if Q.ndim != 2 or Q.shape[1] != nq:
            raise InputError(f"Q must have shape (n, {nq}), got {Q.shape}")
        G = np.empty_like(Q)
        self._gravity(Q.shape[0], Q.ctypes.data, G.ctypes.data)
        return G

    def tracking_rollout(self, x0, Q_ref, h, kp: float, kd: float, u_bounds, x_bounds,
                         bound: float):  # fmt: skip
        """The tracking rollout of :func:`arm_sqp.ocp.guess.tracking_rollout` in one compiled call.

        Parameters
        ----------
        x0 : (nx,) start state;  Q_ref : (n + 1, nq) positions tracked [rad or m];
        h : (n,) interval lengths [s];  kp [1/s^2], kd [1/s] : gains of the law;
        u_bounds, x_bounds : ``(lower, upper)`` pairs the inputs and states are clipped into;
        bound : largest distance [rad or m] of a position from ``Q_ref`` before giving up.

        Returns
        -------
        ``(X (n + 1, nx), U (n, nu))``, or ``None`` where the rollout was abandoned.
        """
        nq, nx, nu = self.nx // 2, self.nx, self.nu
        Q_ref = np.ascontiguousarray(Q_ref, dtype=float)
        n = Q_ref.shape[0] - 1
        if Q_ref.shape != (n + 1, nq):
            raise InputError(f"Q_ref must have shape (n + 1, {nq}), got {Q_ref.shape}")
        h = np.ascontiguousarray(np.broadcast_to(np.asarray(h, dtype=float), (n,)))
        lims = np.empty(2 * (nu + nx))  # [u_lower, u_upper, x_lower, x_upper]
        lims[: 2 * nu].reshape(2, nu)[:] = u_bounds
        lims[2 * nu :].reshape(2, nx)[:] = x_bounds
        XU = np.empty((n + 1) * nx + n * nu)
        X, U = XU[: (n + 1) * nx].reshape(n + 1, nx), XU[(n + 1) * nx :].reshape(n, nu)
        X[0] = x0
        rc = self._track(
            n, Q_ref.ctypes.data, h.ctypes.data, float(kp), float(kd), lims.ctypes.data,
            float(bound), XU.ctypes.data,
        )  # fmt: skip
        return None if rc else (X, U)

    def __reduce__(self):
        # ctypes handles do not pickle: another process loads (or builds) its own copy
        return compiled_kernel, (self._model, self._integrator)

    def __repr__(self) -> str:
        how = "cached" if self.build.cached else "built"
        return f"CompiledKernel({self.build.path.name}, {how} in {self.build.seconds:.2f} s)"


def _same(cached: tuple, args: tuple) -> bool:
    """Whether ``args`` are the very objects of ``cached`` (then their shapes, dtypes and data
    addresses are those checked when they were cached: an array keeps its buffer)."""
    return all(a is b for a, b in zip(cached, args, strict=True))


def check_states(model, n: int, rng: np.random.Generator):
    """``n`` random ``(X, U, h)``: positions within the limits (at most 3 rad), velocities up to
    1 rad/s, torques within 1 Nm of gravity compensation, h in [2, 10] ms.

    Gentle on purpose: a light arm (the Z1's smallest mass-matrix eigenvalue is 7e-4) driven
    hard over 0.1 s leaves every state at 1e20 or beyond, where two correct evaluations differ
    in the leading digits.
    """
    nq = model.nq
    q = rng.uniform(np.maximum(model.position_lower, -3.0), np.minimum(model.position_upper, 3.0),
                    (n, nq))  # fmt: skip
    v = rng.uniform(-1.0, 1.0, (n, nq)) * np.minimum(model.velocity_limit, 1.0)
    u = np.array([model.gravity(qk) for qk in q])
    u += rng.uniform(-1.0, 1.0, (n, nq)) * np.minimum(model.effort_limit, 1.0)
    return np.hstack([q, v]), u, rng.uniform(0.002, 0.01, n)


def compare(kernel, reference, X, U, h) -> float:
    """Largest relative difference ``max|a - b| / max(1, max|b|)`` over F, Fx, Fu, Fh, step."""
    got = (*kernel.sensitivities(X, U, h), kernel.step(X, U, h))
    ref = reference.sensitivities(X, U, h)
    ref = (*ref, ref[0])
    return max(
        float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))
        for a, b in zip(got, ref, strict=True)
    )


def verify(kernel: CompiledKernel, model, integrator: Integrator, *, seed: int = 0) -> float:
    """Hold ``kernel`` against the interpreted path of ``model`` (Pinocchio) on 8 random states.

    Sets ``kernel.check_error`` and returns it; raises :class:`CompiledPathError` when it is
    above :data:`TOLERANCE` (or not finite).
    """
    X, U, h = check_states(model, 8, np.random.default_rng(seed))
    err = compare(kernel, InterpretedKernel(model, integrator), X, U, h)
    kernel.check_error = err
    if not err <= TOLERANCE:
        raise CompiledPathError(
            f"the compiled model of {model.name!r} differs from Pinocchio by {err:.3g} "
            f"(relative, above {TOLERANCE:g}) on random states; refusing it "
            f"({kernel.build.path})"
        )
    return err


def compiled_kernel(model, integrator: Integrator, *, seed: int = 0) -> CompiledKernel:
    """Build (or load from the cache) and check the compiled kernel of ``model``.

    Raises
    ------
    CompiledPathError: no C compiler, the build failed, or the check found a difference to
        Pinocchio above :data:`TOLERANCE` (the message gives it).
    """
    try:
        key = model_key(model, integrator)
        if key in _LOADED:
            return _LOADED[key]
        lib, build = codegen.build_library(
            f"arm_{integrator.name}{integrator.substeps}_{model.nq}dof",
            lambda: generate_source(model, integrator),
            key,
        )
    except (codegen.CompilerUnavailableError, ModelError) as exc:
        raise CompiledPathError(str(exc)) from None
    kernel = CompiledKernel(lib, build, model.nx, model.nu)
    kernel._model, kernel._integrator = model, integrator
    verify(kernel, model, integrator, seed=seed)
    _LOADED[key] = kernel
    return kernel
