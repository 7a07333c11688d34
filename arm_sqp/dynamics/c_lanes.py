"""The C of the step's sensitivities, evaluated for ``LANES`` intervals at once (SIMD lanes).

The sensitivities of the shooting intervals are independent, so the kernel runs four of them
side by side: every real of the sensitivity code -- CasADi's generated ``M``, ``b`` and
``d tau / d[q, v]`` included -- is a GCC/Clang vector of four doubles (``vd``), lane ``l``
holding interval ``k + l``.  Each lane performs exactly the operations of one interval (the
forward-mode recursion of :mod:`arm_sqp.dynamics.integrators`, as :mod:`arm_sqp.dynamics.c_step`
describes it), so the results are those of a one-interval kernel; ``sin``, ``cos`` and
``sqrt`` are called lane by lane.  With AVX2 (``-march=native``) one vector instruction does
four intervals' work.  Measured on the UR5 (RK4, 40 intervals, C harness, same-run minima):
158 us one interval at a time, 91 us on lanes.  A remainder of fewer than four intervals
fills the spare lanes with copies of its last interval (an interval gives the same bits in
any lane).

:func:`lane_functions` rewrites the bodies CasADi generated for ``casadi_real = double`` into
the vector type (literal constants broadcast, ``arg[i] ? arg[i][j] : 0`` read directly: the
kernel passes every argument); :func:`lane_source` writes the rest.
"""

from __future__ import annotations

import re

from .c_step import chol_fn, f_chol_fn, solve_fn, terms
from .integrators import _TABLEAUS, Integrator

LANES = 4
"""Intervals per vector with AVX (four doubles: one 256-bit register); two without."""

_LITERAL = re.compile(r"^(\s*a\d+)=([-+]?[0-9][0-9.]*(?:e[-+]?[0-9]+)?);$", re.M)
_ARGUMENT = re.compile(r"arg\[(\d+)\]\? (arg\[\d+\]\[\d+\]) : 0")
_FUNCTIONS = (("casadi_f0", "lane_dyn"), ("casadi_f1", "lane_dyn_jac"))
_HEADER = f"""
#include <stddef.h>
#if defined(__AVX__)
#define LANES {LANES}  /* one 256-bit register */
#else
#define LANES 2  /* SSE2, NEON: 128-bit registers (four lanes in two halves measured slower) */
#endif
typedef double vd __attribute__((vector_size(8*LANES)));
#define VB(v) ((vd){{0}} + (v))  /* a scalar in every lane */
static vd vsin(vd x) {{ vd r; int l; for (l = 0; l < LANES; l++) r[l] = sin(x[l]); return r; }}
static vd vcos(vd x) {{ vd r; int l; for (l = 0; l < LANES; l++) r[l] = cos(x[l]); return r; }}
static vd vsqrt(vd x) {{ vd r; int l; for (l = 0; l < LANES; l++) r[l] = sqrt(x[l]); return r; }}
"""


def lane_functions(dump: str) -> str:
    """CasADi's ``casadi_f0`` (``M``, ``b``) and ``casadi_f1`` (``J'``) of ``dump`` as
    ``lane_dyn`` and ``lane_dyn_jac`` on vectors ``vd`` (see the module docstring), after the
    definition of ``vd`` and its lane-by-lane ``sin``, ``cos``, ``sqrt``."""
    out = [_HEADER]
    for name, new in _FUNCTIONS:
        start = dump.index(f"static int {name}(")
        end = dump.index("\n}\n", start) + 3
        body = dump[start:end].replace(f"static int {name}(", f"static int {new}(", 1)
        body = _ARGUMENT.sub(r"\2", body.replace("casadi_real", "vd"))
        body = _LITERAL.sub(r"\1=VB(\2);", body)
        body = body.replace("=sin(", "=vsin(").replace("=cos(", "=vcos(")
        unknown = set(re.findall(r"\b([A-Za-z_]\w*)\(", body)) - {new, "vsin", "vcos", "VB"}
        if unknown:  # a construct the rewrite does not know (a CasADi version's change)
            raise ValueError(f"generated {name} calls {sorted(unknown)}: no lane version")
        out.append(body)
    return "\n".join(out)


def lane_source(integrator: Integrator) -> str:
    """The C of ``arm_step_sens`` and ``arm_linearize`` on lanes (after :mod:`c_step`'s
    definitions and :func:`lane_functions`' output)."""
    a_rows, b, _ = _TABLEAUS[integrator.name]
    bs = list(enumerate(b))
    stages = []
    for i, row in enumerate(a_rows, start=1):
        t = [(j, a) for j, a in enumerate(row) if a != 0.0]
        ts = " + ".join(f"{float(a)!r}*(ks[{j}][r] + dt*K[{j}][r*NG + NXU])" for j, a in t)
        stages.append(
            f"  for (r = 0; r < NX; r++) xi[r] = x[r] + dt*({terms(t, 'ks', 'r')});\n"
            f"  for (r = 0; r < NX*NG; r++) G[r] = dt*({terms(t, 'K', 'r')});\n"
            "  for (r = 0; r < NX; r++) G[r*NG + r] += 1.0;\n"
            f"  for (r = 0; r < NX; r++) G[r*NG + NXU] = {ts};\n"
            f"  ljac_eval(xi, u, ks[{i}], J);\n"
            f"  lmul_A(J, G, K[{i}]);\n"
        )
    incr = terms(bs, "ks", "r")
    return f"""

/* chol and the solves of c_step, lane by lane */
{chol_fn("lchol", "vd", "vsqrt")}
{solve_fn("lsolve1", "1", "vd")}
{solve_fn("lsolve_j", "NJ", "vd")}
{f_chol_fn("lf_chol", "vd", "lane_dyn", "lchol", "lsolve1")}
/* f and the acceleration Jacobian J (NQ x NJ: d ddq / d [x, u]) of every lane */
static void ljac_eval(const vd* x, const vd* u, vd* f, vd* J) {{
  const vd* arg[SZ_ARG]; vd* res[SZ_RES];
  casadi_int iw[SZ_IW]; vd w[SZ_W];
  vd L[NQ*NQ], di[NQ], Jt[NQ*NX]; int r, c;
  lf_chol(x, u, f, L, di);
  arg[0] = x; arg[1] = f + NQ; res[0] = Jt;
  lane_dyn_jac(arg, res, iw, w, 0);
  for (r = 0; r < NQ; r++) {{
    for (c = 0; c < NX; c++) J[r*NJ + c] = -Jt[r*NX + c];
    for (c = 0; c < NU; c++) J[r*NJ + NX + c] = VB(r == c ? 1.0 : 0.0);
  }}
  lsolve_j(L, di, J);
}}

/* K = A G + [0, B, 0] as mul_A of c_step */
static void lmul_A(const vd* J, const vd* G, vd* out) {{
  int i, j, c;
  for (i = 0; i < NQ; i++) for (c = 0; c < NG; c++) out[i*NG + c] = G[(NQ + i)*NG + c];
  for (i = 0; i < NQ; i++) {{
    vd* o = out + (NQ + i)*NG;
    for (c = 0; c < NG; c++) o[c] = VB(0.0);
    for (j = 0; j < NX; j++) {{
      vd a = J[i*NJ + j];
      const vd* g = G + j*NG;
      for (c = 0; c < NG; c++) o[c] += a*g[c];
    }}
    for (c = 0; c < NU; c++) o[NX + c] += J[i*NJ + NX + c];
  }}
}}

/* out = P S, P NX x NX, S NX x m */
static void lmul(const vd* P, const vd* S, int m, vd* out) {{
  int i, j, c;
  for (i = 0; i < NX; i++) {{
    vd* o = out + i*m;
    for (c = 0; c < m; c++) o[c] = VB(0.0);
    for (j = 0; j < NX; j++) {{
      vd a = P[i*NX + j];
      for (c = 0; c < m; c++) o[c] += a*S[j*m + c];
    }}
  }}
}}

static void lsubstep_sens(vd* x, const vd* u, vd dt, int first, vd* Sx, vd* Su, vd* Sh) {{
  vd ks[NS][NX], K[NS][NX*NG];
  vd xi[NX], G[NX*NG], J[NQ*NJ];
  vd Px[NX*NX], Pu[NX*NU], Pt[NX], tmp[NX*NX];
  int r, c;
  (void)xi; (void)G;
  ljac_eval(x, u, ks[0], J);
  for (r = 0; r < NX*NG; r++) K[0][r] = VB(0.0);
  for (r = 0; r < NQ; r++) K[0][r*NG + NQ + r] = VB(1.0);
  for (r = 0; r < NQ; r++) for (c = 0; c < NXU; c++) K[0][(NQ+r)*NG + c] = J[r*NJ + c];
{"".join(stages)}  for (r = 0; r < NX; r++) {{
    for (c = 0; c < NX; c++) Px[r*NX + c] = dt*({terms(bs, "K", "r*NG + c")});
    Px[r*NX + r] += 1.0;
    for (c = 0; c < NU; c++) Pu[r*NU + c] = dt*({terms(bs, "K", "r*NG + NX + c")});
    Pt[r] = ({incr}) + dt*({terms(bs, "K", "r*NG + NXU")});
  }}
  if (first) {{
    for (r = 0; r < NX*NX; r++) Sx[r] = Px[r];
    for (r = 0; r < NX*NU; r++) Su[r] = Pu[r];
    for (r = 0; r < NX; r++) Sh[r] = Pt[r]/SUB;
  }} else {{
    lmul(Px, Sh, 1, tmp);
    for (r = 0; r < NX; r++) Sh[r] = tmp[r] + Pt[r]/SUB;
    lmul(Px, Su, NU, tmp);
    for (r = 0; r < NX*NU; r++) Su[r] = tmp[r] + Pu[r];
    lmul(Px, Sx, NX, tmp);
    for (r = 0; r < NX*NX; r++) Sx[r] = tmp[r];
  }}
  for (r = 0; r < NX; r++) x[r] = x[r] + dt*({incr});
}}

/* intervals k0 .. k0 + nl - 1 (nl <= LANES; spare lanes repeat the last one) from their start
 * states X[k*sx ..] and inputs U[k*su ..] */
static void lane_block(int k0, int nl, const double* X, int sx, const double* U, int su,
                       const double* H, double* F, double* FX, double* FU, double* FH) {{
  vd x[NX], u[NU], dt, Sx[NX*NX], Su[NX*NU], Sh[NX];
  int l, r, s;
  for (l = 0; l < LANES; l++) {{
    int k = k0 + (l < nl ? l : nl - 1);
    for (r = 0; r < NX; r++) x[r][l] = X[(size_t)k*sx + r];
    for (r = 0; r < NU; r++) u[r][l] = U[(size_t)k*su + r];
    dt[l] = H[k]/SUB;
  }}
  for (s = 0; s < SUB; s++) lsubstep_sens(x, u, dt, s == 0, Sx, Su, Sh);
  for (l = 0; l < nl; l++) {{
    int k = k0 + l;
    for (r = 0; r < NX; r++) F[k*NX + r] = x[r][l];
    for (r = 0; r < NX*NX; r++) FX[(size_t)k*NX*NX + r] = Sx[r][l];
    for (r = 0; r < NX*NU; r++) FU[(size_t)k*NX*NU + r] = Su[r][l];
    for (r = 0; r < NX; r++) FH[k*NX + r] = Sh[r][l];
  }}
}}

static void lanes(int n, const double* X, int sx, const double* U, int su, const double* H,
                  double* F, double* FX, double* FU, double* FH) {{
  int k;
  for (k = 0; k < n; k += LANES)
    lane_block(k, n - k < LANES ? n - k : LANES, X, sx, U, su, H, F, FX, FU, FH);
}}

int arm_step_sens(int n, const double* X, const double* U, const double* H,
                  double* F, double* FX, double* FU, double* FH) {{
  lanes(n, X, NX, U, NU, H, F, FX, FU, FH);
  return 0;
}}

/* The linearisation rows of a fixed-time multiple-shooting transcription (stage size nb =
 * NX + NU, z = [x_0, u_0, ..., x_n]): the sensitivities of every interval read from z, the
 * Jacobian values -Fx_k, -Fu_k scattered into jac at pos[k*(NX*NX + NX*NU) + ...] (row by
 * row, Fx before Fu: the transcription's order of its variable entries) and the equality
 * residuals c = [x_0 - x0, x_(k+1) - F_k, (x_n - xg if terminal)]. */
int arm_linearize(int n, const double* z, const double* H, const double* x0, const double* xg,
                  int terminal, const int* pos, double* F, double* FX, double* FU, double* FH,
                  double* jac, double* c) {{
  const int nb = NX + NU, per = NX*NX + NX*NU;
  int k, r;
  lanes(n, z, nb, z + NX, nb, H, F, FX, FU, FH);
  for (k = 0; k < n; k++) {{
    const int* pk = pos + k*per;
    for (r = 0; r < NX*NX; r++) jac[pk[r]] = -FX[k*NX*NX + r];
    for (r = 0; r < NX*NU; r++) jac[pk[NX*NX + r]] = -FU[k*NX*NU + r];
    for (r = 0; r < NX; r++) c[NX + k*NX + r] = z[(k + 1)*nb + r] - F[k*NX + r];
  }}
  for (r = 0; r < NX; r++) c[r] = z[r] - x0[r];
  if (terminal) for (r = 0; r < NX; r++) c[NX + n*NX + r] = z[n*nb + r] - xg[r];
  return 0;
}}
"""
