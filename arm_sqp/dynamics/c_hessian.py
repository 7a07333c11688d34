"""The compiled stage Hessian ``d^2 (y' F(x, u, h)) / d[x, h, u]^2`` of the integrator step.

What is generated
    CasADi builds one interval of the scheme in SX -- the forward dynamics ``ddq = M^-1 (u - b)``
    of :mod:`arm_sqp.dynamics.symbolic` (``M`` by an unrolled Cholesky factorisation), the
    explicit Runge-Kutta stages and substeps exactly as :mod:`arm_sqp.dynamics.integrators` --
    and writes C for the Hessian of ``y' F`` with respect to ``w = [x, h, u]`` (dense,
    ``(nx + 1 + nu)^2``).  A C loop applies it to the ``n`` intervals given at run time, so
    one call returns every stage block of the exact dynamics curvature
    (:func:`arm_sqp.ocp.curvature.dynamics_curvature`).  CasADi only differentiates and writes
    C here; nothing is solved by it.

Why
    The finite-difference blocks need ``nb`` extra sensitivity batches per SQP iteration and
    carry ~1e-6 relative error; the generated Hessian is exact (to rounding) and costs about
    one sensitivity batch.

When
    Only where the generated function is small (:data:`MAX_INSTRUCTIONS`): its cost grows
    with the model's second derivatives, while the finite differences cost ``nb`` batches of
    the (cheaper) sensitivity kernel.  Measured here, per interval: two-link Heun 3.0k
    instructions, 1.0 us against 7 sensitivity batches of 0.35 us (and a gcc run of 0.5 s);
    two-link RK4 with 2 substeps 20.7k, 6.5 us against 6 x 0.9 us; UR5 Heun 127k, 40 us
    against 13 x 2.1 us and 3 minutes of gcc.  Above the limit the caller keeps the finite
    differences.

Cache and check
    Keyed as the step kernel (:func:`arm_sqp.dynamics.compiled.model_key`) plus the source of
    this module.  Before use it is held against central differences of the compiled step
    kernel's exact gradient ``[Fx, Fh, Fu]' y`` on random states (:data:`TOLERANCE`,
    relative); a larger difference refuses it and the caller keeps the finite differences.
"""

from __future__ import annotations

import ctypes
import hashlib
from pathlib import Path

import casadi as ca
import numpy as np

from ..errors import ModelError
from . import codegen, compiled, symbolic
from .integrators import _TABLEAUS, Integrator

TOLERANCE = 1e-5
"""Largest relative difference to central differences of the exact gradient on the check."""

MAX_INSTRUCTIONS = 8000
"""Largest generated Hessian (CasADi instructions) used by default (see "When" above)."""

_SOURCE = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()
_LOADED: dict[str, StageHessian | None] = {}
_SIZES: dict[str, int] = {}
_DP = ctypes.c_void_p


def _forward_dynamics(model, q, v, tau):
    """``ddq = M(q)^-1 (tau - b(q, v))`` as SX (unrolled Cholesky of the mass matrix)."""
    M, b = symbolic.dynamics_functions(model)[0](q, v)
    n = q.shape[0]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        d = M[j, j] - sum(L[j][k] ** 2 for k in range(j))
        L[j][j] = ca.sqrt(d)
        for i in range(j + 1, n):
            L[i][j] = (M[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    r = tau - b
    w = [None] * n
    for i in range(n):
        w[i] = (r[i] - sum(L[i][k] * w[k] for k in range(i))) / L[i][i]
    a = [None] * n
    for i in reversed(range(n)):
        a[i] = (w[i] - sum(L[k][i] * a[k] for k in range(i + 1, n))) / L[i][i]
    return ca.vertcat(*a)


def hessian_function(model, integrator: Integrator):
    """CasADi ``arm_hess: (x, u, h, y) -> H``, ``H = d^2 (y' F) / d[x, h, u]^2``."""

    pm = model.model
    nq = pm.nv
    x, u = ca.SX.sym("x", 2 * nq), ca.SX.sym("u", nq)
    h, y = ca.SX.sym("h"), ca.SX.sym("y", 2 * nq)
    qs, vs, taus = ca.SX.sym("q", nq), ca.SX.sym("v", nq), ca.SX.sym("tau", nq)
    ddq = ca.Function("ddq", [qs, vs, taus], [_forward_dynamics(pm, qs, vs, taus)])

    def f(xi):
        return ca.vertcat(xi[nq:], ddq(xi[:nq], xi[nq:], u))

    a_rows, b, _ = _TABLEAUS[integrator.name]
    dt = h / integrator.substeps
    xk = x
    for _ in range(integrator.substeps):
        ks = [f(xk)]
        for row in a_rows:
            ks.append(f(xk + dt * sum(a * ks[j] for j, a in enumerate(row) if a != 0.0)))
        xk = xk + dt * sum(bi * k for bi, k in zip(b, ks, strict=True))
    w = ca.vertcat(x, h, u)
    H = ca.densify(ca.hessian(ca.dot(y, xk), w)[0])
    return ca.Function("arm_hess", [x, u, h, y], [H])


def generate_source(model, integrator: Integrator) -> str:
    """C of :func:`hessian_function` and the loop ``arm_stage_hess`` over intervals."""

    fun = hessian_function(model, integrator)
    gen = ca.CodeGenerator("arm_hess.c", {"with_header": False})
    gen.add(fun)
    nx, nu = model.nx, model.nu
    nb = nx + 1 + nu
    return gen.dump() + (
        f"\nint arm_stage_hess(int n, const double* X, const double* U, const double* h,\n"
        f"                   const double* Y, double* H) {{\n"
        f"  casadi_real w[{max(fun.sz_w(), 1)}];  /* per call: reentrant across threads */\n"
        f"  casadi_int iw[{max(fun.sz_iw(), 1)}];\n"
        f"  const casadi_real* arg[{max(fun.sz_arg(), 4)}];\n"
        f"  casadi_real* res[{max(fun.sz_res(), 1)}];\n"
        f"  for (int k = 0; k < n; ++k) {{\n"
        f"    arg[0] = X + k * {nx}; arg[1] = U + k * {nu}; arg[2] = h + k;\n"
        f"    arg[3] = Y + k * {nx}; res[0] = H + k * {nb * nb};\n"
        f"    if (arm_hess(arg, res, iw, w, 0)) return 1;\n"
        f"  }}\n"
        f"  return 0;\n"
        f"}}\n"
    )


class StageHessian:
    """The compiled stage Hessians of one model and integrator (see the module docstring).

    Attributes
    ----------
    build : codegen.BuildInfo
    check_error : float
        Largest relative difference to the central differences found by the check.
    """

    def __init__(self, lib: ctypes.CDLL, build: codegen.BuildInfo, nx: int, nu: int) -> None:
        self._fn = lib.arm_stage_hess
        self._fn.argtypes = [ctypes.c_int, *([_DP] * 5)]
        self._fn.restype = ctypes.c_int
        self.build, self.nx, self.nu = build, nx, nu
        self.check_error = float("nan")

    def __call__(self, X, U, h, Y) -> np.ndarray:
        """``d^2 (y_k' F_k) / d[x, h, u]^2`` for every interval, shape ``(n, nb, nb)``,
        ``nb = nx + 1 + nu``; ``X, Y (n, nx)``, ``U (n, nu)``, ``h (n,)`` [s]."""
        X, U, Y = (np.ascontiguousarray(a, dtype=float) for a in (X, U, Y))
        h = np.ascontiguousarray(h, dtype=float)
        n, nb = X.shape[0], self.nx + 1 + self.nu
        H = np.empty((n, nb, nb))
        args = (X, U, h, Y, H)
        if self._fn(n, *(a.ctypes.data for a in args)):
            raise ModelError("the compiled stage Hessian failed")
        return H


def central_gradient_hessian(kernel, X, U, h, Y, rel_step: float = 1e-5) -> np.ndarray:
    """Central differences of the exact gradient ``[Fx, Fh, Fu]' y`` along ``[x, h, u]``."""
    n, nx = X.shape
    nb = nx + 1 + U.shape[1]
    W = np.concatenate([X, h[:, None], U], axis=1)
    H = np.empty((n, nb, nb))
    for j in range(nb):
        step = rel_step * np.maximum(1.0, np.abs(W[:, j]))
        if j == nx:
            step = rel_step * h
        grads = []
        for s in (1.0, -1.0):
            Wp = W.copy()
            Wp[:, j] += s * step
            _, Fx, Fu, Fh = kernel.sensitivities(Wp[:, :nx], Wp[:, nx + 1 :], Wp[:, nx])
            g = np.concatenate(
                [np.einsum("nij,ni->nj", Fx, Y), np.einsum("ni,ni->n", Fh, Y)[:, None],
                 np.einsum("nij,ni->nj", Fu, Y)], axis=1)  # fmt: skip
            grads.append(g)
        H[:, :, j] = (grads[0] - grads[1]) / (2 * step[:, None])
    return H


def stage_hessian(kernel, max_instructions: int | None = MAX_INSTRUCTIONS) -> StageHessian | None:
    """The checked compiled stage Hessian for a :class:`~arm_sqp.dynamics.compiled.CompiledKernel`,
    or ``None``: any other kernel, a generated function above ``max_instructions`` (``None``:
    no limit), no compiler, or a failed check; then the caller keeps the finite differences.
    Built or loaded once per model, integrator and process."""
    found = getattr(kernel, "_stage_hessian", {})
    if max_instructions in found:  # looked up before (hashing the model costs ~100 us)
        return found[max_instructions]
    model = getattr(kernel, "_model", None)
    integrator = getattr(kernel, "_integrator", None)
    if not isinstance(kernel, compiled.CompiledKernel) or model is None:
        return None
    key = compiled.model_key(model, integrator) + _SOURCE
    if key not in _SIZES:  # building the SX costs 0.01 s (two-link) to 0.2 s (UR5)
        _SIZES[key] = hessian_function(model, integrator).n_instructions()
    hess = None
    if max_instructions is None or _SIZES[key] <= max_instructions:
        if key not in _LOADED:
            _LOADED[key] = _build(kernel, model, integrator, key)
        hess = _LOADED[key]
    kernel._stage_hessian = {**found, max_instructions: hess}
    return hess


def _build(kernel, model, integrator: Integrator, key: str) -> StageHessian | None:
    try:
        lib, build = codegen.build_library(
            f"arm_hess_{integrator.name}{integrator.substeps}_{model.nq}dof",
            lambda: generate_source(model, integrator),
            key,
        )
    except (codegen.CompilerUnavailableError, ModelError):
        return None
    hess = StageHessian(lib, build, model.nx, model.nu)
    rng = np.random.default_rng(0)
    X, U, h = compiled.check_states(model, 4, rng)
    Y = rng.standard_normal(X.shape)
    ref = central_gradient_hessian(kernel, X, U, h, Y)
    got = hess(X, U, h, Y)
    hess.check_error = float(np.max(np.abs(got - ref)) / max(1.0, float(np.max(np.abs(ref)))))
    return hess if hess.check_error <= TOLERANCE else None
