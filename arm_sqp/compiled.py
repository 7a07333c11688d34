"""The compiled model path: the integrator step of an :class:`~arm_sqp.Arm` as generated C.

What is generated
    CasADi writes C for the joint accelerations ``ddq(x, u)`` of :mod:`arm_sqp.symbolic` and
    for ``ddq`` with its Jacobian ``d ddq / d [x, u]`` (per state, a few thousand to a few tens
    of thousands of instructions).  A small hand-written C wrapper applies the explicit
    Runge-Kutta scheme with substeps to them, with the same forward-mode sensitivity recursion
    as :mod:`arm_sqp.integrators` (so the sensitivities are the exact derivatives of the
    discrete map), and loops over the ``n`` intervals given at run time.  Generating one state
    derivative rather than ``N`` unrolled steps keeps gcc at about a second.

Cache key
    The numbers the generated code is made of -- the reduced Pinocchio model's joint tree,
    axes, placements, inertias, armature and gravity, i.e. everything the URDF text, the
    armature, the locked joints and their reference configuration determine -- plus the
    integrator, its substeps, the CasADi version and the source of this module and of
    :mod:`arm_sqp.symbolic`.  ``N`` is not part of it: the library takes the number of
    intervals at run time, so one build serves every horizon.  A cache hit skips the symbolic
    construction and the code generation as well as the compiler (:mod:`arm_sqp.codegen`).

Check
    Every kernel, built or loaded from the cache, is held against the interpreted path
    (Pinocchio) on random states before it is used; a relative difference above
    :data:`TOLERANCE` refuses it (:class:`CompiledPathError`, so :func:`make_step_kernel
    <arm_sqp.kernels.make_step_kernel>` falls back and says why).  Loaded kernels are kept per
    process, so the check runs once per model and integrator.
"""

from __future__ import annotations

import ctypes
import hashlib
from pathlib import Path

import numpy as np

from . import codegen, symbolic
from .errors import ArmSQPError, ModelError
from .integrators import _TABLEAUS, Integrator
from .kernels import InterpretedKernel, check_batch, output_arrays, output_state

TOLERANCE = 1e-10
"""Largest relative difference to Pinocchio a compiled kernel may show on the check."""

_GENERATOR = hashlib.sha256(
    Path(__file__).read_bytes() + Path(symbolic.__file__).read_bytes()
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


def _terms(coefs, name: str, idx: str) -> str:
    """``c0*name[0][idx] + ...`` over the non-zero coefficients."""
    return " + ".join(f"{float(c)!r}*{name}[{j}][{idx}]" for j, c in coefs)


def _wrapper(nq: int, integrator: Integrator, sizes: dict[str, int]) -> str:
    """The C that runs the RK scheme with substeps over n intervals (see the module docs)."""
    a_rows, b, _ = _TABLEAUS[integrator.name]
    ns = len(b)
    bs = list(enumerate(b))
    stages_val, stages_sens = [], []
    for i, row in enumerate(a_rows, start=1):
        t = [(j, a) for j, a in enumerate(row) if a != 0.0]
        stages_val.append(
            f"  for (r = 0; r < NX; r++) xi[r] = x[r] + dt*({_terms(t, 'ks', 'r')});\n"
            f"  f_eval(xi, u, ks[{i}]);\n"
        )
        ts = " + ".join(f"{float(a)!r}*(ks[{j}][r] + dt*kt[{j}][r])" for j, a in t)
        stages_sens.append(
            f"  for (r = 0; r < NX; r++) xi[r] = x[r] + dt*({_terms(t, 'ks', 'r')});\n"
            f"  for (r = 0; r < NX*NX; r++) gx[r] = dt*({_terms(t, 'kx', 'r')});\n"
            "  for (r = 0; r < NX; r++) gx[r*NX + r] += 1.0;\n"
            f"  for (r = 0; r < NX*NU; r++) gu[r] = dt*({_terms(t, 'ku', 'r')});\n"
            f"  for (r = 0; r < NX; r++) gt[r] = {ts};\n"
            f"  jac_eval(xi, u, ks[{i}], J);\n"
            f"  mul_A(J, gx, NX, kx[{i}]);\n"
            f"  mul_A(J, gu, NU, ku[{i}]);\n"
            f"  for (r = 0; r < NQ; r++) for (c = 0; c < NU; c++) ku[{i}][(NQ+r)*NU + c] += "
            "J[r*NJ + NX + c];\n"
            f"  mul_A(J, gt, 1, kt[{i}]);\n"
        )
    incr = _terms(bs, "ks", "r")
    return f"""
#define NQ {nq}
#define NX (2*NQ)
#define NU NQ
#define NJ (NX + NU)
#define NS {ns}
#define SUB {integrator.substeps}
#define SZ_ARG {max(1, sizes["arg"])}
#define SZ_RES {max(1, sizes["res"])}
#define SZ_IW {max(1, sizes["iw"])}
#define SZ_W {max(1, sizes["w"])}

/* M = L L' in place (row-major, lower triangle used and overwritten) */
static void chol(double* M) {{
  int i, j, k;
  for (j = 0; j < NQ; j++) {{
    double d = M[j*NQ + j];
    for (k = 0; k < j; k++) d -= M[j*NQ + k]*M[j*NQ + k];
    d = sqrt(d);
    M[j*NQ + j] = d;
    for (i = j + 1; i < NQ; i++) {{
      double s = M[i*NQ + j];
      for (k = 0; k < j; k++) s -= M[i*NQ + k]*M[j*NQ + k];
      M[i*NQ + j] = s/d;
    }}
  }}
}}

/* B = (L L')^-1 B in place, B row-major NQ x m */
static void chol_solve(const double* L, double* B, int m) {{
  int i, k, c;
  for (i = 0; i < NQ; i++) for (c = 0; c < m; c++) {{
    double s = B[i*m + c];
    for (k = 0; k < i; k++) s -= L[i*NQ + k]*B[k*m + c];
    B[i*m + c] = s/L[i*NQ + i];
  }}
  for (i = NQ - 1; i >= 0; i--) for (c = 0; c < m; c++) {{
    double s = B[i*m + c];
    for (k = i + 1; k < NQ; k++) s -= L[k*NQ + i]*B[k*m + c];
    B[i*m + c] = s/L[i*NQ + i];
  }}
}}

/* state derivative f = [v, M^-1 (tau - b)]; L receives the Cholesky factor of M */
static void f_chol(const double* x, const double* u, double* f, double* L) {{
  const casadi_real* arg[SZ_ARG]; casadi_real* res[SZ_RES];
  casadi_int iw[SZ_IW]; casadi_real w[SZ_W]; double b[NQ]; int r;
  for (r = 0; r < NQ; r++) f[r] = x[NQ + r];
  arg[0] = x; arg[1] = x + NQ; res[0] = L; res[1] = b;
  arm_dyn(arg, res, iw, w, 0);
  chol(L);
  for (r = 0; r < NQ; r++) f[NQ + r] = u[r] - b[r];
  chol_solve(L, f + NQ, 1);
}}

static void f_eval(const double* x, const double* u, double* f) {{
  double L[NQ*NQ];
  f_chol(x, u, f, L);
}}

/* f and the acceleration Jacobian J (NQ x NJ, row-major: d ddq / d [x, u]) */
static void jac_eval(const double* x, const double* u, double* f, double* J) {{
  const casadi_real* arg[SZ_ARG]; casadi_real* res[SZ_RES];
  casadi_int iw[SZ_IW]; casadi_real w[SZ_W];
  double L[NQ*NQ], Jt[NQ*NX]; int r, c;
  f_chol(x, u, f, L);
  arg[0] = x; arg[1] = f + NQ; res[0] = Jt;
  arm_dyn_jac(arg, res, iw, w, 0);
  for (r = 0; r < NQ; r++) {{
    for (c = 0; c < NX; c++) J[r*NJ + c] = -Jt[r*NX + c];
    for (c = 0; c < NU; c++) J[r*NJ + NX + c] = r == c ? 1.0 : 0.0;
  }}
  chol_solve(L, J, NJ);
}}

/* out = A G with A = [[0, I], [J_x]] (NX x NX), G row-major NX x m */
static void mul_A(const double* J, const double* G, int m, double* out) {{
  int i, j, c;
  for (i = 0; i < NQ; i++) for (c = 0; c < m; c++) out[i*m + c] = G[(NQ + i)*m + c];
  for (i = 0; i < NQ; i++) {{
    double* o = out + (NQ + i)*m;
    for (c = 0; c < m; c++) o[c] = 0.0;
    for (j = 0; j < NX; j++) {{
      double a = J[i*NJ + j];
      for (c = 0; c < m; c++) o[c] += a*G[j*m + c];
    }}
  }}
}}

/* out = P S, P NX x NX, S NX x m, all row-major */
static void mul(const double* P, const double* S, int m, double* out) {{
  int i, j, c;
  for (i = 0; i < NX; i++) {{
    double* o = out + i*m;
    for (c = 0; c < m; c++) o[c] = 0.0;
    for (j = 0; j < NX; j++) {{
      double a = P[i*NX + j];
      for (c = 0; c < m; c++) o[c] += a*S[j*m + c];
    }}
  }}
}}

static void substep(double* x, const double* u, double dt) {{
  double ks[NS][NX], xi[NX]; int r;
  (void)xi;
  f_eval(x, u, ks[0]);
{"".join(stages_val)}  for (r = 0; r < NX; r++) x[r] = x[r] + dt*({incr});
}}

static void substep_sens(double* x, const double* u, double dt, int first,
                         double* Sx, double* Su, double* Sh) {{
  double ks[NS][NX], kx[NS][NX*NX], ku[NS][NX*NU], kt[NS][NX];
  double xi[NX], gx[NX*NX], gu[NX*NU], gt[NX], J[NQ*NJ];
  double Px[NX*NX], Pu[NX*NU], Pt[NX], tmp[NX*NX];
  int r, c;
  (void)xi; (void)gx; (void)gu; (void)gt;
  jac_eval(x, u, ks[0], J);
  for (r = 0; r < NX*NX; r++) kx[0][r] = 0.0;
  for (r = 0; r < NQ; r++) kx[0][r*NX + NQ + r] = 1.0;
  for (r = 0; r < NQ; r++) for (c = 0; c < NX; c++) kx[0][(NQ+r)*NX + c] = J[r*NJ + c];
  for (r = 0; r < NX*NU; r++) ku[0][r] = 0.0;
  for (r = 0; r < NQ; r++) for (c = 0; c < NU; c++) ku[0][(NQ+r)*NU + c] = J[r*NJ + NX + c];
  for (r = 0; r < NX; r++) kt[0][r] = 0.0;
{"".join(stages_sens)}  for (r = 0; r < NX*NX; r++) Px[r] = dt*({_terms(bs, "kx", "r")});
  for (r = 0; r < NX; r++) Px[r*NX + r] += 1.0;
  for (r = 0; r < NX*NU; r++) Pu[r] = dt*({_terms(bs, "ku", "r")});
  for (r = 0; r < NX; r++) Pt[r] = ({incr}) + dt*({_terms(bs, "kt", "r")});
  if (first) {{
    for (r = 0; r < NX*NX; r++) Sx[r] = Px[r];
    for (r = 0; r < NX*NU; r++) Su[r] = Pu[r];
    for (r = 0; r < NX; r++) Sh[r] = Pt[r]/SUB;
  }} else {{
    mul(Px, Sh, 1, tmp);
    for (r = 0; r < NX; r++) Sh[r] = tmp[r] + Pt[r]/SUB;
    mul(Px, Su, NU, tmp);
    for (r = 0; r < NX*NU; r++) Su[r] = tmp[r] + Pu[r];
    mul(Px, Sx, NX, tmp);
    for (r = 0; r < NX*NX; r++) Sx[r] = tmp[r];
  }}
  for (r = 0; r < NX; r++) x[r] = x[r] + dt*({incr});
}}

int arm_step(int n, const double* X, const double* U, const double* H, double* F) {{
  int k, s, r;
  for (k = 0; k < n; k++) {{
    double* x = F + k*NX; double dt = H[k]/SUB;
    for (r = 0; r < NX; r++) x[r] = X[k*NX + r];
    for (s = 0; s < SUB; s++) substep(x, U + k*NU, dt);
  }}
  return 0;
}}

int arm_step_sens(int n, const double* X, const double* U, const double* H,
                  double* F, double* FX, double* FU, double* FH) {{
  int k, s, r;
  for (k = 0; k < n; k++) {{
    double* x = F + k*NX; double dt = H[k]/SUB;
    for (r = 0; r < NX; r++) x[r] = X[k*NX + r];
    for (s = 0; s < SUB; s++)
      substep_sens(x, U + k*NU, dt, s == 0, FX + k*NX*NX, FU + k*NX*NU, FH + k*NX);
  }}
  return 0;
}}
"""


def generate_source(model, integrator: Integrator) -> str:
    """The complete C source of the kernel of ``model`` (an :class:`~arm_sqp.Arm`)."""
    import casadi as ca

    funs = symbolic.dynamics_functions(model.model)
    gen = ca.CodeGenerator("arm_kernel.c", {"with_header": False})
    for fun in funs:
        gen.add(fun)
    sizes = {
        "arg": max(f.sz_arg() for f in funs),
        "res": max(f.sz_res() for f in funs),
        "iw": max(f.sz_iw() for f in funs),
        "w": max(f.sz_w() for f in funs),
    }
    return gen.dump() + _wrapper(model.nq, integrator, sizes)


class CompiledKernel:
    """:class:`~arm_sqp.kernels.StepKernel` on a compiled library (see the module docstring).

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
        self.check_error = float("nan")

    def step(self, X, U, h, out=None) -> np.ndarray:
        X, U, h = check_batch(X, U, h, self.nx, self.nu)
        F = output_state(X.shape[0], self.nx, out)
        self._step(X.shape[0], X.ctypes.data, U.ctypes.data, h.ctypes.data, F.ctypes.data)
        return F

    def sensitivities(self, X, U, h, out=None):
        X, U, h = check_batch(X, U, h, self.nx, self.nu)
        F, Fx, Fu, Fh = output_arrays(X.shape[0], self.nx, self.nu, out)
        self._sens(
            X.shape[0], X.ctypes.data, U.ctypes.data, h.ctypes.data,
            F.ctypes.data, Fx.ctypes.data, Fu.ctypes.data, Fh.ctypes.data,
        )  # fmt: skip
        return F, Fx, Fu, Fh

    def __reduce__(self):
        # ctypes handles do not pickle: another process loads (or builds) its own copy
        return compiled_kernel, (self._model, self._integrator)

    def __repr__(self) -> str:
        how = "cached" if self.build.cached else "built"
        return f"CompiledKernel({self.build.path.name}, {how} in {self.build.seconds:.2f} s)"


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
