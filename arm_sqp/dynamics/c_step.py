"""The C that turns the generated dynamics into the integrator step (one interval at a time).

:func:`rk_source` writes, for ``nq`` joints and one :class:`~arm_sqp.Integrator`, the C that
sits after CasADi's generated ``arm_dyn`` (``M``, ``b``) in one translation unit:

* ``f = [v, M^-1 (tau - b)]`` by a Cholesky factorisation of ``M`` (``1 / L_ii`` kept, the
  solves multiply);
* one substep of the Runge-Kutta tableau (its non-zero coefficients written out as literals);
* the exported ``arm_step(n, X, U, H, F)`` looping over ``n`` intervals of row-major arrays,
  and ``arm_rollout(n, U, H, X)``, the steps in sequence from ``X[0]``;
* for the initial guess (:mod:`arm_sqp.ocp.guess`): the inverse dynamics
  ``tau = M(q) a + b(q, v)`` from the same ``M`` and ``b``, ``arm_gravity(n, Q, G)``
  (``G = b(q, 0)``) and ``arm_track``, the whole tracking rollout of
  :func:`arm_sqp.ocp.guess.tracking_rollout` in one call.

The sensitivities (``arm_step_sens``, ``arm_linearize``) are :mod:`arm_sqp.dynamics.c_lanes`'
(four intervals per vector), which also uses :func:`terms`, :func:`chol_fn`,
:func:`solve_fn` and :func:`f_chol_fn`.
"""

from __future__ import annotations

from .integrators import _TABLEAUS, Integrator


def terms(coefs, name: str, idx: str) -> str:
    """``c0*name[0][idx] + ...`` over the non-zero coefficients."""
    return " + ".join(f"{float(c)!r}*{name}[{j}][{idx}]" for j, c in coefs)


def solve_fn(name: str, m: str, real: str = "double") -> str:
    """C of ``B = (L L')^-1 B`` in place for ``B`` row-major ``NQ x m`` (``m`` a compile-time
    constant) of type ``real``: the column loop innermost, so it vectorises; ``di`` holds
    ``1 / L_ii``."""
    return f"""
static void {name}(const {real}* L, const {real}* di, {real}* B) {{
  int i, k, c;
  for (i = 0; i < NQ; i++) {{
    {real}* bi = B + i*{m};
    for (k = 0; k < i; k++) {{
      {real} l = L[i*NQ + k]; const {real}* bk = B + k*{m};
      for (c = 0; c < {m}; c++) bi[c] -= l*bk[c];
    }}
    for (c = 0; c < {m}; c++) bi[c] *= di[i];
  }}
  for (i = NQ - 1; i >= 0; i--) {{
    {real}* bi = B + i*{m};
    for (k = i + 1; k < NQ; k++) {{
      {real} l = L[k*NQ + i]; const {real}* bk = B + k*{m};
      for (c = 0; c < {m}; c++) bi[c] -= l*bk[c];
    }}
    for (c = 0; c < {m}; c++) bi[c] *= di[i];
  }}
}}
"""


def chol_fn(name: str, real: str = "double", root: str = "sqrt") -> str:
    """C of ``M = L L'`` in place (``NQ x NQ`` row-major of type ``real``, lower triangle used
    and overwritten, ``root`` its square root), ``di = 1 / diag(L)``."""
    return f"""
static void {name}({real}* M, {real}* di) {{
  int i, j, k;
  for (j = 0; j < NQ; j++) {{
    {real} d = M[j*NQ + j];
    for (k = 0; k < j; k++) d -= M[j*NQ + k]*M[j*NQ + k];
    d = {root}(d);
    M[j*NQ + j] = d;
    di[j] = 1.0/d;
    for (i = j + 1; i < NQ; i++) {{
      {real} s = M[i*NQ + j];
      for (k = 0; k < j; k++) s -= M[i*NQ + k]*M[j*NQ + k];
      M[i*NQ + j] = s*di[j];
    }}
  }}
}}
"""


def f_chol_fn(name: str, real: str, dyn: str, chol: str, solve: str) -> str:
    """C of the state derivative ``f = [v, M^-1 (tau - b)]`` of type ``real`` from the
    generated ``dyn`` (``M``, ``b``); ``L``, ``di`` receive the Cholesky factor of ``M``."""
    return f"""
static void {name}(const {real}* x, const {real}* u, {real}* f, {real}* L, {real}* di) {{
  const {real}* arg[SZ_ARG]; {real}* res[SZ_RES];
  casadi_int iw[SZ_IW]; {real} w[SZ_W]; {real} b[NQ]; int r;
  for (r = 0; r < NQ; r++) f[r] = x[NQ + r];
  arg[0] = x; arg[1] = x + NQ; res[0] = L; res[1] = b;
  {dyn}(arg, res, iw, w, 0);
  {chol}(L, di);
  for (r = 0; r < NQ; r++) f[NQ + r] = u[r] - b[r];
  {solve}(L, di, f + NQ);
}}
"""


def rk_source(nq: int, integrator: Integrator, sizes: dict[str, int]) -> str:
    """The C that runs the RK scheme with substeps over n intervals (see the module docs)."""
    a_rows, b, _ = _TABLEAUS[integrator.name]
    ns = len(b)
    bs = list(enumerate(b))
    stages_val = []
    for i, row in enumerate(a_rows, start=1):
        t = [(j, a) for j, a in enumerate(row) if a != 0.0]
        stages_val.append(
            f"  for (r = 0; r < NX; r++) xi[r] = x[r] + dt*({terms(t, 'ks', 'r')});\n"
            f"  f_eval(xi, u, ks[{i}]);\n"
        )
    incr = terms(bs, "ks", "r")
    return f"""
#define NQ {nq}
#define NX (2*NQ)
#define NU NQ
#define NJ (NX + NU)
#define NXU (NX + NU)
/* columns of a stage's sensitivity block: d/dx, d/du, d/d(dt), then zero columns up to a
 * multiple of 4, so that its rows split evenly into 2- and 4-wide vectors (measured with
 * -march=native, 40 UR5 intervals: 19 columns 170 us, 20 columns 156-164 us) */
#define NG ((NXU + 4) / 4 * 4)
#define NS {ns}
#define SUB {integrator.substeps}
#define SZ_ARG {max(1, sizes["arg"])}
#define SZ_RES {max(1, sizes["res"])}
#define SZ_IW {max(1, sizes["iw"])}
#define SZ_W {max(1, sizes["w"])}

{chol_fn("chol")}{solve_fn("chol_solve1", "1")}
{f_chol_fn("f_chol", "double", "arm_dyn", "chol", "chol_solve1")}
static void f_eval(const double* x, const double* u, double* f) {{
  double L[NQ*NQ], di[NQ];
  f_chol(x, u, f, L, di);
}}

static void substep(double* x, const double* u, double dt) {{
  double ks[NS][NX], xi[NX]; int r;
  (void)xi;
  f_eval(x, u, ks[0]);
{"".join(stages_val)}  for (r = 0; r < NX; r++) x[r] = x[r] + dt*({incr});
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

/* the states X (n + 1) rows from X[0] under U: arm_step applied in sequence */
int arm_rollout(int n, const double* U, const double* H, double* X) {{
  int k, s, r;
  for (k = 0; k < n; k++) {{
    double* x = X + (k + 1)*NX; double dt = H[k]/SUB;
    for (r = 0; r < NX; r++) x[r] = X[k*NX + r];
    for (s = 0; s < SUB; s++) substep(x, U + k*NU, dt);
  }}
  return 0;
}}

/* tau = M(q) a + b(q, v), the inverse dynamics with the armature (on M's diagonal) */
static void inv_dyn(const double* q, const double* v, const double* a, double* tau) {{
  const casadi_real* arg[SZ_ARG]; casadi_real* res[SZ_RES];
  casadi_int iw[SZ_IW]; casadi_real w[SZ_W]; double M[NQ*NQ]; int i, j;
  arg[0] = q; arg[1] = v; res[0] = M; res[1] = tau;
  arm_dyn(arg, res, iw, w, 0);
  for (i = 0; i < NQ; i++) for (j = 0; j < NQ; j++) tau[i] += M[i*NQ + j]*a[j];
}}

/* G(q) = b(q, 0) for n rows of Q (n, NQ) */
int arm_gravity(int n, const double* Q, double* G) {{
  double zero[NQ]; int k, r;
  for (r = 0; r < NQ; r++) zero[r] = 0.0;
  for (k = 0; k < n; k++) inv_dyn(Q + k*NQ, zero, zero, G + k*NQ);
  return 0;
}}

/* np.clip's result, NaN kept (fmin / fmax would drop it) */
static double clip(double v, double lo, double hi) {{
  return v < lo ? lo : (v > hi ? hi : v);
}}

/* The tracking rollout of arm_sqp.ocp.guess.tracking_rollout: from X[0], per interval k
 * u_k = clip(tau(q, v, kp (Qref[k+1] - q) - kd v), ulo, uhi), then one step and the state
 * clipped into [xlo, xhi] (lims = [ulo, uhi, xlo, xhi]).  X (n + 1, NX) and U (n, NU) are
 * consecutive in XU.  Returns 0, or k + 1 when the state after interval k is not finite or
 * strays farther than `bound` from Qref[k+1] (the caller then keeps the reference). */
int arm_track(int n, const double* Qref, const double* H, double kp, double kd,
              const double* lims, double bound, double* XU) {{
  const double *ulo = lims, *uhi = lims + NU, *xlo = lims + 2*NU, *xhi = lims + 2*NU + NX;
  double *X = XU, *U = XU + (n + 1)*NX;
  int k, s, r;
  for (k = 0; k < n; k++) {{
    const double* x = X + k*NX; double* xn = X + (k + 1)*NX; double* u = U + k*NU;
    const double* qr = Qref + (k + 1)*NQ;
    double acc[NQ], dt = H[k]/SUB;
    for (r = 0; r < NQ; r++) acc[r] = kp*(qr[r] - x[r]) - kd*x[NQ + r];
    inv_dyn(x, x + NQ, acc, u);
    for (r = 0; r < NU; r++) u[r] = clip(u[r], ulo[r], uhi[r]);
    for (r = 0; r < NX; r++) xn[r] = x[r];
    for (s = 0; s < SUB; s++) substep(xn, u, dt);
    for (r = 0; r < NX; r++) {{
      xn[r] = clip(xn[r], xlo[r], xhi[r]);
      if (!isfinite(xn[r])) return k + 1;
    }}
    for (r = 0; r < NQ; r++) if (fabs(xn[r] - qr[r]) > bound) return k + 1;
  }}
  return 0;
}}

"""
