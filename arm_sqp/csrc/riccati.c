/* Riccati recursion for the multiple-shooting QP of arm_sqp, with fixed (active) bounds.
 *
 * The QP, in arm_sqp's sparse layout (see arm_sqp/riccati.py):
 *   min 0.5 w'P w + q'w   s.t.  A w = b,  lb <= w <= ub,
 *   w = [x_0, u_0, x_1, u_1, ..., x_{N-1}, u_{N-1}, x_N],
 *   rows of A: x_0[:n0] = xbar;  x_{k+1} - A_k x_k - B_k u_k = c_k;  (x_N[:nterm] = t).
 * P is block diagonal (stage blocks H_k over (x_k, u_k), final block H_N over x_N).
 * "x" is the node vector: for a free-time problem it is (state, T_k) and A_k carries the
 * T-row of T_{k+1} = T_k (entries not in the pattern stay zero); only its first n0
 * components have initial rows, the others (T_0) minimise the stage-0 value function.
 *
 * Bounds believed active are fixed: a fixed input is eliminated from its stage (the recursion
 * runs over the free inputs only); fixed states and the terminal rows are stage-crossing
 * equality constraints E w = e, handled by a Schur complement S = E K^-1 E' on top of the
 * recursion (one vector pass per constraint in the factorisation, two per solve).
 * Multipliers follow arm_sqp's convention P w + q + A'y + y_box = 0.
 *
 * Path rows (ng per node k = 1..N): g_r' x_k + s_r = b_r with the slacks s after x_N,
 * w = [..., x_N, s_1, ..., s_N] (ws->nzs variables in all), no curvature on s.  A slack off
 * its bound just defines s_r = b_r - g_r' x_k (its row's multiplier is -q_s, its row leaves
 * the recursion); a slack fixed at a bound makes its row the equality g_r' x_k = b_r - s_r
 * on node k, a stage-crossing constraint of the Schur complement with the row vector g_r
 * where a fixed state has a unit row.  With ng = 0 nothing of this runs.
 *
 * factor(): matrix recursion for the current fixed set (and S);  solve(): vector passes for the
 * current data, one step of iterative refinement, then the KKT check of the active set with a
 * one-bound correction, exactly as arm_sqp.active_set.ActiveSetRefiner._step does it;
 * refactor(): factor() after that correction, redoing only what the corrected bound changes.
 * Hand-written for arm_sqp; no dependencies beyond libm. */
#include <math.h>
#include <string.h>

/* The sizes may be fixed at compile time (arm_sqp builds one library per (nx, nu)), which
 * lets the compiler unroll the small stage loops; the struct fields must then agree. */
#ifdef FIXED_NX
#define WS_NX FIXED_NX
#define WS_NU FIXED_NU
#else
#define WS_NX ws->nx
#define WS_NU ws->nu
#endif

typedef struct {
    int N, nx, nu, nz, m, nterm, nP, nA, nsmax, n0;
    /* QP data in the sparse layout (owned by the caller) */
    double *Pd, *Ad, *q, *b, *lb, *ub;
    const int *pmap1, *pmap2, *amap;
    /* stage data */
    double *H, *AB;
    /* factorisation */
    double *Pk, *K, *L;
    int *fix, *free_idx, *nfree;
    int *sidx, *sterm;
    double *S;
    int *spiv;
    int ns;
    /* vector pass */
    double *vq, *vc, *vx0, *vfix, *sval;
    double *p, *kff, *w, *lam, *mu;
    double *tmp;
    /* outputs */
    double *x, *y, *ybox, *grad, *dy, *mu0;
    double *L0;
    int *lpiv, *lkind; /* pivots (N nu + nx) and kind (N + 1: 0 Cholesky, 1 LU) of L, L0 */
    int indefinite;    /* 1: a reduced Hessian that is not positive definite is LU-factorised */
    int tie;           /* rc_guess fixes only the first tied copy at a bound (see rc_guess) */
    double tol;
    int refine;
    int n_bad, n_refined;
    /* Schur columns kept for rc_refactor: W[key * N nx + r] is the vector pass of constraint
     * `key` (fixed state (k, i): (k - 1) nx + i; terminal row i: N nx + i) at the state r of
     * nodes 1..N; `changed`: the bound rc_solve corrected (-1: none); schur_ok: W and the
     * recursion hold the last successful factorisation */
    double *W;
    int changed, schur_ok;
    /* path rows: ng per node, nzs = nz + N ng variables, G (N ng, nx) the rows' g_r' */
    int ng, nzs;
    double *G;
    /* where each entry of the stages' [A_k, B_k] (N nx nb) and of G (N ng nx) sits in Ad
     * (-1: not in A's pattern), the inverse of amap */
    const int *apos, *gpos;
} ws_t;

#define NB (WS_NX + WS_NU)

/* the stage Hessians H from the values Pd of P (both triangles) */
static void gather_hessian(ws_t *ws) {
    int nb = NB, nx = WS_NX, nP = ws->nP;
    double *H = ws->H;
    const double *Pd = ws->Pd;
    const int *m1 = ws->pmap1, *m2 = ws->pmap2;
    memset(H, 0, sizeof(double) * ((size_t)ws->N * nb * nb + (size_t)nx * nx));
    for (int i = 0; i < nP; i++) {
        double v = Pd[i];
        H[m1[i]] = v;
        if (m2[i] >= 0) H[m2[i]] = v;
    }
}

/* the values Ad of A into the stages' [A_k, B_k] (AB = -Ad) and the path rows G; with
 * `to_ad` the other way for the dynamics (Ad = -AB, AB already written).  Through the
 * inverse maps apos, gpos: sequential in AB and G, and the branch is nearly always taken */
static void scatter_dynamics(ws_t *ws, int to_ad) {
    int nAB = ws->N * WS_NX * NB, nG = ws->N * ws->ng * WS_NX;
    double *Ad = ws->Ad, *AB = ws->AB, *G = ws->G;
    const int *apos = ws->apos, *gpos = ws->gpos;
    if (to_ad) {
        for (int a = 0; a < nAB; a++)
            if (apos[a] >= 0) Ad[apos[a]] = -AB[a];
    } else {
        for (int a = 0; a < nAB; a++)
            if (apos[a] >= 0) AB[a] = -Ad[apos[a]];
    }
    for (int g = 0; g < nG; g++)
        if (gpos[g] >= 0) G[g] = Ad[gpos[g]];
}

static void gather(ws_t *ws) {
    gather_hessian(ws);
    scatter_dynamics(ws, 0);
}

/* path row r (slack z index nz + r): its node, its row g_r' (nx), its right-hand side index */
static int path_node(const ws_t *ws, int r) { return r / ws->ng + 1; }
static const double *path_g(const ws_t *ws, int r) { return ws->G + (size_t)r * WS_NX; }
static int path_b(const ws_t *ws, int r) { return ws->n0 + ws->N * WS_NX + ws->nterm + r; }

/* g_r' x_{k(r)} of the node vectors in v (stride `stride` per node k, offset `off` of node 1:
 * the z layout (stride nb, node k at k nb) or a Schur column (stride nx, node k at k - 1)) */
static double path_dot(const ws_t *ws, int r, const double *v, int stride, int first) {
    const double *g = path_g(ws, r);
    const double *vk = v + (size_t)(path_node(ws, r) - first) * stride;
    double s = 0.0;
    for (int i = 0; i < WS_NX; i++) s += g[i] * vk[i];
    return s;
}

/* v_k += a g_r on node k(r) of a z-layout vector */
static void path_add(const ws_t *ws, int r, double a, double *v) {
    const double *g = path_g(ws, r);
    double *vk = v + (size_t)path_node(ws, r) * NB;
    for (int i = 0; i < WS_NX; i++) vk[i] += a * g[i];
}

/* lower Cholesky of the n x n matrix in a (row-major, leading dim n) in place; 0 if PD.
 * The diagonal holds 1 / L_jj: the solves multiply by it instead of dividing (a division's
 * latency is three multiplications', and the vector passes' small solves are a chain of
 * them; measured on the UR5, N = 40: rc_solve 32 -> 30 us, the preparation with 7 Schur
 * columns 182 -> 170 us) */
static int chol(double *a, int n) {
    for (int j = 0; j < n; j++) {
        double d = a[j * n + j];
        for (int k = 0; k < j; k++) d -= a[j * n + k] * a[j * n + k];
        if (!(d > 0.0)) return 1;
        d = sqrt(d);
        for (int i = j + 1; i < n; i++) {
            double s = a[i * n + j];
            for (int k = 0; k < j; k++) s -= a[i * n + k] * a[j * n + k];
            a[i * n + j] = s / d;
        }
        a[j * n + j] = 1.0 / d;
        for (int i = 0; i < j; i++) a[i * n + j] = 0.0;
    }
    return 0;
}

/* solve L L' x = r in place (L lower n x n, leading dim n, 1 / L_ii on its diagonal) */
static void chol_solve(const double *l, int n, double *r) {
    for (int i = 0; i < n; i++) {
        double s = r[i];
        for (int k = 0; k < i; k++) s -= l[i * n + k] * r[k];
        r[i] = s * l[i * n + i];
    }
    for (int i = n - 1; i >= 0; i--) {
        double s = r[i];
        for (int k = i + 1; k < n; k++) s -= l[k * n + i] * r[k];
        r[i] = s * l[i * n + i];
    }
}

/* LU with partial pivoting of the ns x ns matrix S in place; 0 if regular */
static int lu(double *a, int n, int *piv) {
    double big = 0.0;
    for (int i = 0; i < n * n; i++) big = fmax(big, fabs(a[i]));
    for (int j = 0; j < n; j++) {
        int p = j;
        for (int i = j + 1; i < n; i++)
            if (fabs(a[i * n + j]) > fabs(a[p * n + j])) p = i;
        piv[j] = p;
        if (!(fabs(a[p * n + j]) > 1e-14 * big)) return 1;
        if (p != j)
            for (int c = 0; c < n; c++) {
                double t = a[j * n + c];
                a[j * n + c] = a[p * n + c];
                a[p * n + c] = t;
            }
        for (int i = j + 1; i < n; i++) {
            double f = a[i * n + j] / a[j * n + j];
            a[i * n + j] = f;
            for (int c = j + 1; c < n; c++) a[i * n + c] -= f * a[j * n + c];
        }
    }
    return 0;
}

static void lu_solve(const double *a, int n, const int *piv, double *r) {
    for (int j = 0; j < n; j++) {
        double t = r[j];
        r[j] = r[piv[j]];
        r[piv[j]] = t;
    }
    for (int i = 0; i < n; i++)
        for (int k = 0; k < i; k++) r[i] -= a[i * n + k] * r[k];
    for (int i = n - 1; i >= 0; i--) {
        for (int k = i + 1; k < n; k++) r[i] -= a[i * n + k] * r[k];
        r[i] /= a[i * n + i];
    }
}

/* factorise the n x n symmetric block a (its copy in l): Cholesky, or with ws->indefinite
 * and a block that is not positive definite, LU with partial pivoting (*kind = 1); 0 if done.
 * (The KKT system of an indefinite Hessian is solved so, as the band LU would: the Newton
 * step of the unconvexified Lagrangian Hessian on an active set.) */
static int factor_small(const ws_t *ws, const double *a, double *l, int n, int *piv, int *kind) {
    memcpy(l, a, sizeof(double) * n * n);
    *kind = 0;
    if (!chol(l, n)) return 0;
    if (!ws->indefinite) return 1;
    memcpy(l, a, sizeof(double) * n * n);
    *kind = 1;
    return lu(l, n, piv);
}

static void solve_small(const double *l, int n, const int *piv, int kind, double *r) {
    if (kind)
        lu_solve(l, n, piv, r);
    else
        chol_solve(l, n, r);
}

/* the node-0 components without an initial row (T_0 of a free-time problem) and not fixed by
 * a bound are chosen to minimise the stage-0 value function: Cholesky of P_0 over them */
static int initial_free(const ws_t *ws, int *fi) {
    int nf = 0;
    for (int j = ws->n0; j < WS_NX; j++)
        if (!ws->fix[j]) fi[nf++] = j;
    return nf;
}

static int factor_initial(ws_t *ws) {
    int nx = WS_NX, fi[WS_NX > 0 ? WS_NX : 1];
    int nf = initial_free(ws, fi);
    double a0[WS_NX * WS_NX > 0 ? WS_NX * WS_NX : 1];
    for (int a = 0; a < nf; a++)
        for (int c = 0; c < nf; c++) a0[a * nf + c] = ws->Pk[fi[a] * nx + fi[c]];
    return factor_small(ws, a0, ws->L0, nf, ws->lpiv + ws->N * WS_NU, ws->lkind + ws->N);
}

/* o[0..len) += c[l cs] R[l rs + 0..len) for l = 0..n-1 in this order: rows of R weighted by
 * the entries c[0], c[cs], ... (a matrix product with the column index innermost over
 * contiguous rows, so it vectorises; each o[j] is the same sum, in the same order, as the
 * dot product of the textbook loop) */
static inline void add_rows(double *o, int len, const double *c, int cs, const double *R,
                            int rs, int n) {
    for (int l = 0; l < n; l++) {
        double a = c[l * cs];
        const double *r = R + l * rs;
        for (int j = 0; j < len; j++) o[j] += a * r[j];
    }
}

/* K = -Quu^-1 Qux for the nf x nx block Qux (row-major), with the factor of Quu in l: the
 * Cholesky solve (see chol) runs row by row over all nx columns at once (each entry sees the
 * operations of a column-by-column solve in the same order); an LU factor goes column by
 * column */
static void gain(const double *l, int nf, const int *piv, int kind, const double *Qux, double *K) {
    int nx = WS_NX;
    if (kind) {
        double col[WS_NU > 0 ? WS_NU : 1];
        for (int j = 0; j < nx; j++) {
            for (int a = 0; a < nf; a++) col[a] = -Qux[a * nx + j];
            lu_solve(l, nf, piv, col);
            for (int a = 0; a < nf; a++) K[a * nx + j] = col[a];
        }
        return;
    }
    for (int i = 0; i < nf; i++) {
        double *ki = K + i * nx;
        for (int j = 0; j < nx; j++) ki[j] = -Qux[i * nx + j];
        for (int k = 0; k < i; k++) {
            double lik = l[i * nf + k];
            const double *kk = K + k * nx;
            for (int j = 0; j < nx; j++) ki[j] -= lik * kk[j];
        }
        double dinv = l[i * nf + i];
        for (int j = 0; j < nx; j++) ki[j] *= dinv;
    }
    for (int i = nf - 1; i >= 0; i--) {
        double *ki = K + i * nx;
        for (int k = i + 1; k < nf; k++) {
            double lki = l[k * nf + i];
            const double *kk = K + k * nx;
            for (int j = 0; j < nx; j++) ki[j] -= lki * kk[j];
        }
        double dinv = l[i * nf + i];
        for (int j = 0; j < nx; j++) ki[j] *= dinv;
    }
}

/* matrix recursion for the current fix[] over stages `last` down to 0 (the later stages'
 * matrices already hold it: N - 1 for all); returns 0, or 1 + k when the reduced input
 * Hessian of stage k is not positive definite.  The products run with the column index
 * innermost over contiguous rows (they vectorise); every entry is still the sum of the
 * same terms in the same order as the textbook loops (Qxx = Hxx + A'(Pn A), Qux = Hux +
 * B_f'(Pn A), Quu = Huu + B_f'(Pn B_f), K = -Quu^-1 Qux, P = Qxx + Qux' K). */
static int riccati_matrices(ws_t *ws, int last) {
    int N = ws->N, nx = WS_NX, nu = WS_NU, nb = NB;
    const double *HN = ws->H + (size_t)N * nb * nb;
    memcpy(ws->Pk + (size_t)N * nx * nx, HN, sizeof(double) * nx * nx);
    double *PAB = ws->tmp, *Qu = PAB + nx * nb, *Qux = Qu + nu * nb, *Quu = Qux + nu * nx;
    double *QK = Quu + nu * nu;
    for (int k = last; k >= 0; k--) {
        const double *Hk = ws->H + (size_t)k * nb * nb, *AB = ws->AB + (size_t)k * nx * nb;
        const double *Pn = ws->Pk + (size_t)(k + 1) * nx * nx;
        double *Pc = ws->Pk + (size_t)k * nx * nx;
        int *fi = ws->free_idx + k * nu, nf = 0;
        for (int i = 0; i < nu; i++)
            if (ws->fix[k * nb + nx + i] == 0) fi[nf++] = i;
        ws->nfree[k] = nf;
        /* PAB = Pn [A, B] */
        for (int i = 0; i < nx; i++) {
            double *o = PAB + i * nb;
            for (int j = 0; j < nb; j++) o[j] = 0.0;
            add_rows(o, nb, Pn + i * nx, 1, AB, nb, nx);
        }
        /* Qxx = Hxx + A'PA (into Pc; whole rows: loops of fixed length vectorise better than
         * the triangle's, and the upper triangle is mirrored into the lower one below) */
        for (int i = 0; i < nx; i++) {
            double *o = Pc + i * nx;
            for (int j = 0; j < nx; j++) o[j] = Hk[i * nb + j];
            add_rows(o, nx, AB + i, nb, PAB, nb, nx);
        }
        /* [Qux, Quu] of every input row = H_u + B'[PA, PB], then the free rows and columns */
        for (int i = 0; i < nu; i++) {
            double *o = Qu + i * nb;
            for (int j = 0; j < nb; j++) o[j] = Hk[(nx + i) * nb + j];
            add_rows(o, nb, AB + nx + i, nb, PAB, nb, nx);
        }
        for (int a = 0; a < nf; a++) {
            const double *r = Qu + fi[a] * nb;
            for (int j = 0; j < nx; j++) Qux[a * nx + j] = r[j];
            for (int c = 0; c < nf; c++) Quu[a * nf + c] = r[nx + fi[c]];
        }
        double *Lk = ws->L + (size_t)k * nu * nu, *Kk = ws->K + (size_t)k * nu * nx;
        int *pk = ws->lpiv + k * nu, kind;
        if (factor_small(ws, Quu, Lk, nf, pk, &kind)) return 1 + k;
        ws->lkind[k] = kind;
        gain(Lk, nf, pk, kind, Qux, Kk);
        /* P = Qxx + Qux' K (symmetric: whole rows, then the upper triangle mirrored) */
        for (int i = 0; i < nx; i++) {
            double *o = QK + i * nx;
            for (int j = 0; j < nx; j++) o[j] = 0.0;
            add_rows(o, nx, Qux + i, nx, Kk, nx, nf);
            for (int j = 0; j < nx; j++) Pc[i * nx + j] += o[j];
        }
        for (int i = 0; i < nx; i++)
            for (int j = 0; j < i; j++) Pc[i * nx + j] = Pc[j * nx + i];
    }
    return 0;
}

/* one backward and forward vector pass on (vq, vc, vx0, vfix): w, lam */
static void vpass(ws_t *ws) {
    int N = ws->N, nx = WS_NX, nu = WS_NU, nb = NB;
    double *ct = ws->tmp, *s = ct + nx, *qx = s + nx, *qu = qx + nb;
    memcpy(ws->p + (size_t)N * nx, ws->vq + (size_t)N * nb, sizeof(double) * nx);
    for (int k = N - 1; k >= 0; k--) {
        const double *Hk = ws->H + (size_t)k * nb * nb, *AB = ws->AB + (size_t)k * nx * nb;
        const double *Pn = ws->Pk + (size_t)(k + 1) * nx * nx, *pn = ws->p + (size_t)(k + 1) * nx;
        const int *fi = ws->free_idx + k * nu, nf = ws->nfree[k];
        const double *vqk = ws->vq + (size_t)k * nb, *vfk = ws->vfix + (size_t)k * nb;
        const int *fxk = ws->fix + k * nb;
        for (int i = 0; i < nx; i++) {
            double v = ws->vc[k * nx + i];
            for (int j = 0; j < nu; j++)
                if (fxk[nx + j]) v += AB[i * nb + nx + j] * vfk[nx + j];
            ct[i] = v;
        }
        /* s = pn + Pn ct, by rows of the symmetric Pn (Pn[l][i] = Pn[i][l], the same sums) */
        for (int i = 0; i < nx; i++) s[i] = pn[i];
        add_rows(s, nx, ct, 1, Pn, nx, nx);
        /* [qx, q_u] = vq_k + H_(., u fixed) u_fixed + [A, B]' s, every input row (the free
         * ones are qu); A' s row by row over AB (each entry: the same sum in the same order) */
        for (int i = 0; i < nb; i++) {
            double v = vqk[i];
            for (int j = 0; j < nu; j++)
                if (fxk[nx + j]) v += Hk[i * nb + nx + j] * vfk[nx + j];
            qx[i] = v;
        }
        add_rows(qx, nb, s, 1, AB, nb, nx);
        for (int a = 0; a < nf; a++) qu[a] = qx[nx + fi[a]];
        const double *Kk = ws->K + (size_t)k * nu * nx;
        double *pk = ws->p + (size_t)k * nx, *kf = ws->kff + k * nu;
        for (int i = 0; i < nx; i++) pk[i] = qx[i];
        add_rows(pk, nx, qu, 1, Kk, nx, nf);
        for (int a = 0; a < nf; a++) kf[a] = -qu[a];
        solve_small(ws->L + (size_t)k * nu * nu, nf, ws->lpiv + k * nu, ws->lkind[k], kf);
    }
    double *w = ws->w;
    {
        /* node 0: x_0 from its rows, a bound-fixed component at its bound, the rest (T_0)
         * minimising 0.5 w' P_0 w + p_0' w */
        int fi[WS_NX > 0 ? WS_NX : 1], nf = initial_free(ws, fi);
        memcpy(w, ws->vx0, sizeof(double) * ws->n0);
        for (int j = ws->n0; j < nx; j++) w[j] = ws->fix[j] ? ws->vfix[j] : 0.0;
        double r[WS_NX > 0 ? WS_NX : 1];
        for (int a = 0; a < nf; a++) {
            double v = -ws->p[fi[a]];
            for (int j = 0; j < nx; j++) v -= ws->Pk[fi[a] * nx + j] * w[j];
            r[a] = v;
        }
        solve_small(ws->L0, nf, ws->lpiv + ws->N * WS_NU, ws->lkind[ws->N], r);
        for (int a = 0; a < nf; a++) w[fi[a]] = r[a];
    }
    for (int k = 0; k < N; k++) {
        const double *AB = ws->AB + (size_t)k * nx * nb, *Kk = ws->K + (size_t)k * nu * nx;
        const int *fi = ws->free_idx + k * nu, nf = ws->nfree[k];
        double *wk = w + (size_t)k * nb;
        for (int j = 0; j < nu; j++)
            if (ws->fix[k * nb + nx + j]) wk[nx + j] = ws->vfix[k * nb + nx + j];
        for (int a = 0; a < nf; a++) {
            double v = ws->kff[k * nu + a];
            for (int j = 0; j < nx; j++) v += Kk[a * nx + j] * wk[j];
            wk[nx + fi[a]] = v;
        }
        for (int i = 0; i < nx; i++) {
            double v = ws->vc[k * nx + i];
            for (int j = 0; j < nb; j++) v += AB[i * nb + j] * wk[j];
            wk[nb + i] = v;
        }
    }
    for (int k = 0; k <= N; k++) { /* lam_k = p_k + P_k x_k (by rows, P_k symmetric) */
        const double *Pc = ws->Pk + (size_t)k * nx * nx, *xk = w + (size_t)k * nb;
        double *lk = ws->lam + (size_t)k * nx;
        for (int i = 0; i < nx; i++) lk[i] = ws->p[k * nx + i];
        add_rows(lk, nx, xk, 1, Pc, nx, nx);
    }
}

static int factor_loaded(ws_t *ws, int last);


/* the stage-crossing constraints of fix[] (fixed states of nodes 1..N, then the terminal rows)
 * into sidx, sterm; their number, or -2 when the workspace is too small */
static int schur_list(ws_t *ws) {
    int N = ws->N, nx = WS_NX, nb = NB, ns = 0;
    for (int k = 1; k <= N; k++)
        for (int i = 0; i < nx; i++) {
            int j = k * nb + i;
            if (ws->fix[j]) {
                if (ns >= ws->nsmax) return -2;
                ws->sidx[ns] = j;
                ws->sterm[ns++] = -1;
            }
        }
    for (int i = 0; i < ws->nterm; i++) {
        if (ns >= ws->nsmax) return -2;
        ws->sidx[ns] = N * nb + i;
        ws->sterm[ns++] = i;
    }
    for (int j = ws->nz; j < ws->nzs; j++)
        if (ws->fix[j]) { /* a path row with its slack at a bound */
            if (ns >= ws->nsmax) return -2;
            ws->sidx[ns] = j;
            ws->sterm[ns++] = -1;
        }
    return ws->ns = ns;
}

static int state_row(const ws_t *ws, int j) { return (j / NB - 1) * WS_NX + j % NB; }

/* where the Schur column of the constraint on z index j (terminal row `term` >= 0) is kept */
static int key_of(const ws_t *ws, int j, int term) {
    if (term >= 0) return ws->N * WS_NX + term;
    if (j >= ws->nz) return ws->N * WS_NX + ws->nterm + (j - ws->nz);
    return state_row(ws, j);
}

static int schur_key(const ws_t *ws, int l) { return key_of(ws, ws->sidx[l], ws->sterm[l]); }

/* the vector pass with a unit multiplier on the constraint at z index j (key `key`), kept
 * in W; the pass's other data (vq, vc, vx0, vfix) must be zero */
static void schur_column(ws_t *ws, int key, int j) {
    int N = ws->N, nx = WS_NX, nb = NB;
    if (j >= ws->nz) { /* a path row: the multiplier enters node k as g_r */
        int r = j - ws->nz;
        path_add(ws, r, 1.0, ws->vq);
        vpass(ws);
        memset(ws->vq + (size_t)path_node(ws, r) * nb, 0, sizeof(double) * nx);
    } else {
        ws->vq[j] = 1.0;
        vpass(ws);
        ws->vq[j] = 0.0;
    }
    double *col = ws->W + (size_t)key * N * nx;
    for (int k = 1; k <= N; k++)
        memcpy(col + (size_t)(k - 1) * nx, ws->w + (size_t)k * nb, sizeof(double) * nx);
}

static void zero_pass_data(ws_t *ws) {
    memset(ws->vq, 0, sizeof(double) * ws->nz);
    memset(ws->vc, 0, sizeof(double) * ws->N * WS_NX);
    memset(ws->vx0, 0, sizeof(double) * WS_NX);
    memset(ws->vfix, 0, sizeof(double) * ws->nz);
}

/* S = E K^-1 E' from the kept columns, and its LU (-1: singular) */
static int schur_assemble(ws_t *ws) {
    int ns = ws->ns, nr = ws->N * WS_NX;
    for (int l = 0; l < ns; l++) {
        const double *col = ws->W + (size_t)schur_key(ws, l) * nr;
        for (int j = 0; j < ns; j++) {
            int v = ws->sidx[j];
            ws->S[j * ns + l] = v >= ws->nz ? path_dot(ws, v - ws->nz, col, WS_NX, 1)
                                            : col[state_row(ws, v)];
        }
    }
    int rc = lu(ws->S, ns, ws->spiv) ? -1 : 0;
    ws->schur_ok = rc == 0;
    return rc;
}

/* 0 ok; 1 + k: stage k not positive definite; -1: Schur complement singular; -2: too many
 * stage-crossing constraints for the workspace; -3: a bound on x_0 is fixed; -4: the value
 * function of node 0 not positive definite in its free components */
int rc_factor(ws_t *ws) {
    gather(ws);
    return factor_loaded(ws, ws->N - 1);
}

/* the factorisation of the stage data already in H, AB, the recursion from stage `last`
 * down (same return codes as rc_factor) */
static int factor_loaded(ws_t *ws, int last) {
    ws->schur_ok = 0;
    ws->changed = -1;
    for (int i = 0; i < ws->n0; i++)
        if (ws->fix[i]) return -3; /* x_0 is pinned by its equality rows */
    int rc = riccati_matrices(ws, last);
    if (rc) return rc;
    if (factor_initial(ws)) return -4;
    int ns = schur_list(ws);
    if (ns < 0) return ns;
    if (ns == 0) return ws->schur_ok = 1, 0;
    zero_pass_data(ws);
    for (int l = 0; l < ns; l++) schur_column(ws, schur_key(ws, l), ws->sidx[l]);
    return schur_assemble(ws);
}

/* rc_factor after rc_solve's correction of one bound, for the same data (H, AB are kept),
 * bit for bit what rc_factor gives: a state bound of nodes 1..N is not seen by the recursion,
 * so only the Schur complement is rebuilt, from the kept columns and one new vector pass for
 * an added bound; an input bound of stage k changes the recursion of stages k..0 only, which
 * is redone with every Schur column (a bound on T_0: the recursion is kept).  Same return codes. */
int rc_refactor(ws_t *ws) {
    int j = ws->changed, nb = NB, N = ws->N;
    ws->changed = -1;
    if (j < 0 || !ws->schur_ok) return rc_factor(ws);
    if (j < ws->nz && j % nb >= WS_NX) return factor_loaded(ws, j / nb);
    if (j < nb) return factor_loaded(ws, -1);
    ws->schur_ok = 0;
    int ns = schur_list(ws);
    if (ns < 0) return ns;
    if (ns == 0) return ws->schur_ok = 1, 0;
    if (ws->fix[j]) {
        zero_pass_data(ws);
        schur_column(ws, key_of(ws, j, -1), j);
    }
    return schur_assemble(ws);
}

/* solve for the data in (vq, vc, vx0, vfix, sval): w, lam, mu */
static void solve_data(ws_t *ws) {
    int ns = ws->ns;
    vpass(ws);
    if (ns == 0) return;
    int nz = ws->nz;
    for (int j = 0; j < ns; j++) {
        int v = ws->sidx[j];
        ws->mu[j] = ws->sval[j] - (v >= nz ? path_dot(ws, v - nz, ws->w, NB, 0) : ws->w[v]);
    }
    lu_solve(ws->S, ns, ws->spiv, ws->mu);
    for (int j = 0; j < ns; j++) {
        int v = ws->sidx[j];
        if (v >= nz)
            path_add(ws, v - nz, ws->mu[j], ws->vq);
        else
            ws->vq[v] += ws->mu[j];
    }
    vpass(ws);
}

/* grad = P x + q + A'y (original data, all variables) */
static void gradient(ws_t *ws, const double *x, const double *y, double *g) {
    int N = ws->N, nx = WS_NX, nb = NB;
    for (int k = 0; k < N; k++) {
        const double *Hk = ws->H + (size_t)k * nb * nb, *AB = ws->AB + (size_t)k * nx * nb;
        const double *xk = x + (size_t)k * nb, *yk = y + ws->n0 + (size_t)k * nx;
        const double *yp = k == 0 ? y : y + ws->n0 + (size_t)(k - 1) * nx;
        int np = k == 0 ? ws->n0 : nx;
        /* q_k + H_k x_k - [A, B]' y_k (+ y_(k-1)), by rows of the symmetric H_k and of AB:
         * each entry the same sum in the same order as entry by entry */
        double *gk = g + (size_t)k * nb;
        for (int i = 0; i < nb; i++) gk[i] = ws->q[k * nb + i];
        add_rows(gk, nb, xk, 1, Hk, nb, nb);
        for (int l = 0; l < nx; l++) {
            double yl = yk[l];
            const double *r = AB + l * nb;
            for (int i = 0; i < nb; i++) gk[i] -= r[i] * yl;
        }
        for (int i = 0; i < np; i++) gk[i] += yp[i];
    }
    const double *HN = ws->H + (size_t)N * nb * nb, *xN = x + (size_t)N * nb;
    for (int i = 0; i < nx; i++) {
        double v = ws->q[N * nb + i] + y[ws->n0 + (N - 1) * nx + i];
        for (int j = 0; j < nx; j++) v += HN[i * nx + j] * xN[j];
        if (i < ws->nterm) v += y[ws->n0 + N * nx + i];
        g[N * nb + i] = v;
    }
    for (int r = 0; r < ws->nzs - ws->nz; r++) path_add(ws, r, y[path_b(ws, r)], g);
}

/* multipliers in the sparse layout from lam and mu */
static void multipliers(ws_t *ws, double *y) {
    int N = ws->N, nx = WS_NX;
    int n0 = ws->n0;
    for (int i = 0; i < n0; i++) y[i] = -ws->lam[i];
    for (int k = 0; k < N; k++)
        for (int i = 0; i < nx; i++) y[n0 + k * nx + i] = -ws->lam[(k + 1) * nx + i];
    for (int r = 0; r < ws->nzs - ws->nz; r++) y[path_b(ws, r)] = 0.0;
    for (int j = 0; j < ws->ns; j++) {
        if (ws->sterm[j] >= 0)
            y[n0 + N * nx + ws->sterm[j]] = ws->mu[j];
        else if (ws->sidx[j] >= ws->nz)
            y[path_b(ws, ws->sidx[j] - ws->nz)] = ws->mu[j];
    }
}

static void load_data(ws_t *ws) {
    int N = ws->N, nx = WS_NX, nb = NB, nz = ws->nz;
    memcpy(ws->vq, ws->q, sizeof(double) * nz);
    int n0 = ws->n0;
    memcpy(ws->vx0, ws->b, sizeof(double) * n0);
    memcpy(ws->vc, ws->b + n0, sizeof(double) * N * nx);
    for (int j = 0; j < ws->nzs; j++)
        ws->vfix[j] = ws->fix[j] > 0 ? ws->ub[j] : (ws->fix[j] < 0 ? ws->lb[j] : 0.0);
    for (int j = 0; j < ws->ns; j++) {
        int v = ws->sidx[j];
        ws->sval[j] = ws->sterm[j] >= 0 ? ws->b[n0 + N * nx + ws->sterm[j]]
                      : v >= nz         ? ws->b[path_b(ws, v - nz)] - ws->vfix[v]
                                        : ws->vfix[v];
    }
    /* a free slack's row has the multiplier -q_s: its g_r enters node k's gradient */
    for (int j = nz; j < ws->nzs; j++)
        if (!ws->fix[j] && ws->q[j] != 0.0) path_add(ws, j - nz, -ws->q[j], ws->vq);
    (void)nb;
}

/* one entry of P x + q + A'y */
static double grad_stage(const ws_t *ws, const double *x, const double *y, int j);

static double grad_at(const ws_t *ws, const double *x, const double *y, int j) {
    int nz = ws->nz, nb = NB, ng = ws->ng;
    if (j >= nz) return ws->q[j] + y[path_b(ws, j - nz)]; /* a slack */
    double v = grad_stage(ws, x, y, j);
    int k = j / nb, i = j % nb;
    if (ng && k >= 1 && i < WS_NX) /* the path rows of node k */
        for (int r = (k - 1) * ng; r < k * ng; r++) v += path_g(ws, r)[i] * y[path_b(ws, r)];
    return v;
}

static double grad_stage(const ws_t *ws, const double *x, const double *y, int j) {
    int N = ws->N, nx = WS_NX, nb = NB, k = j / nb, i = j % nb;
    if (k >= N) {
        const double *HN = ws->H + (size_t)N * nb * nb, *xN = x + (size_t)N * nb;
        i = j - N * nb;
        double v = ws->q[j] + y[ws->n0 + (N - 1) * nx + i];
        for (int l = 0; l < nx; l++) v += HN[i * nx + l] * xN[l];
        if (i < ws->nterm) v += y[ws->n0 + N * nx + i];
        return v;
    }
    const double *Hk = ws->H + (size_t)k * nb * nb, *AB = ws->AB + (size_t)k * nx * nb;
    const double *xk = x + (size_t)k * nb, *yk = y + ws->n0 + (size_t)k * nx;
    double v = ws->q[j];
    for (int l = 0; l < nb; l++) v += Hk[i * nb + l] * xk[l];
    for (int l = 0; l < nx; l++) v -= AB[l * nb + i] * yk[l];
    if (i < (k == 0 ? ws->n0 : nx)) v += (k == 0 ? y : y + ws->n0 + (size_t)(k - 1) * nx)[i];
    return v;
}

/* residuals of the reduced system at (x, y, mu) as the data of a correction solve; returns
 * whether they are above rounding level (refinement worth a pass) */
static int residuals(ws_t *ws, double rel) {
    int N = ws->N, nx = WS_NX, nb = NB, nz = ws->nz, ns = ws->ns;
    const double *x = ws->x;
    double *g = ws->grad;
    gradient(ws, x, ws->y, g);
    for (int j = 0; j < ns; j++) /* (a path row's multiplier is in y: gradient() has it) */
        if (ws->sterm[j] < 0 && ws->sidx[j] < nz) g[ws->sidx[j]] += ws->mu[j];
    double rmax = 0.0, qmax = 0.0, bmax = 0.0, cmax = 0.0;
    for (int k = 0; k <= N; k++)
        for (int i = 0; i < (k < N ? nb : nx); i++) {
            int j = k * nb + i;
            /* the stationarity of a fixed (eliminated) input or node-0 component is not an
             * equation */
            double r = ws->fix[j] && (i >= nx || k == 0) ? 0.0 : g[j];
            ws->vq[j] = r;
            rmax = fmax(rmax, fabs(r));
            qmax = fmax(qmax, fabs(ws->q[j]));
        }
    int n0 = ws->n0;
    for (int i = 0; i < n0; i++) {
        ws->vx0[i] = ws->b[i] - x[i];
        cmax = fmax(cmax, fabs(ws->vx0[i]));
    }
    for (int k = 0; k < N; k++) {
        const double *AB = ws->AB + (size_t)k * nx * nb, *xk = x + (size_t)k * nb;
        for (int i = 0; i < nx; i++) {
            double v = ws->b[n0 + k * nx + i] - xk[nb + i];
            for (int j = 0; j < nb; j++) v += AB[i * nb + j] * xk[j];
            ws->vc[k * nx + i] = v;
            cmax = fmax(cmax, fabs(v));
            bmax = fmax(bmax, fabs(ws->b[n0 + k * nx + i]));
        }
    }
    memset(ws->vfix, 0, sizeof(double) * nz);
    for (int j = 0; j < ns; j++) {
        int v = ws->sidx[j];
        double target = ws->sterm[j] >= 0 ? ws->b[n0 + N * nx + ws->sterm[j]]
                                          : (ws->fix[v] > 0 ? ws->ub[v] : ws->lb[v]);
        if (v >= nz) /* g_r' x_k = b_r - s_r */
            ws->sval[j] = ws->b[path_b(ws, v - nz)] - target - path_dot(ws, v - nz, x, nb, 0);
        else
            ws->sval[j] = target - x[v];
        cmax = fmax(cmax, fabs(ws->sval[j]));
    }
    return rmax > rel * (1.0 + qmax) || cmax > rel * (1.0 + bmax);
}

/* Solve with the current factorisation; returns the number of wrong-signed multipliers and
 * violated bounds (0: a KKT point), with fix[] corrected by one bound when it is > 0; -1 when
 * the solution is not finite. Outputs x, y, ybox. */
int rc_solve(ws_t *ws) {
    int nz = ws->nz, m = ws->m, ns = ws->ns;
    load_data(ws);
    solve_data(ws);
    double *x = ws->x, *y = ws->y;
    memcpy(x, ws->w, sizeof(double) * nz);
    multipliers(ws, y);
    for (int j = nz; j < ws->nzs; j++) /* a free slack's row: stationarity in s */
        if (!ws->fix[j]) y[path_b(ws, j - nz)] = -ws->q[j];
    if (ws->refine && residuals(ws, 1e-13)) {
        /* one step of iterative refinement: the correction (d, dy, dmu) solves the same
         * reduced system with the residuals as data */
        for (int j = 0; j < ns; j++) ws->mu0[j] = ws->mu[j];
        solve_data(ws);
        for (int j = 0; j < nz; j++) x[j] += ws->w[j];
        multipliers(ws, ws->dy);
        for (int i = 0; i < m; i++) y[i] += ws->dy[i];
        for (int j = 0; j < ns; j++) ws->mu[j] += ws->mu0[j];
        ws->n_refined++;
        /* an LU of an indefinite block may be ill-conditioned: demand an accurate solution
         * (else the caller's band LU takes over) */
        if (ws->indefinite && residuals(ws, 1e-8)) return -1;
    }
    for (int j = nz; j < ws->nzs; j++) { /* the slacks: at their bound, or from their row */
        int r = j - nz;
        x[j] = ws->fix[j] > 0   ? ws->ub[j]
               : ws->fix[j] < 0 ? ws->lb[j]
                                : ws->b[path_b(ws, r)] - path_dot(ws, r, x, NB, 0);
    }
    nz = ws->nzs; /* (from here on every variable, slacks too) */
    for (int j = 0; j < nz; j++)
        if (!isfinite(x[j])) return -1;
    for (int i = 0; i < m; i++)
        if (!isfinite(y[i])) return -1;
    /* KKT check of the active set, as ActiveSetRefiner._step */
    double scale = 0.0;
    for (int j = 0; j < nz; j++) {
        ws->ybox[j] = ws->fix[j] ? -grad_at(ws, x, y, j) : 0.0;
        scale = fmax(scale, fabs(ws->ybox[j]));
    }
    scale += 1.0;
    double tol = ws->tol, best_ws = -INFINITY, best_v = -INFINITY;
    int jw = -1, jv = -1, n_bad = 0;
    for (int j = 0; j < nz; j++) {
        double yb = ws->ybox[j];
        double wsgn = ws->fix[j] > 0 ? -yb : (ws->fix[j] < 0 ? yb : 0.0);
        double width = ws->ub[j] - ws->lb[j];
        width = isfinite(width) ? fmax(width, 1e-12) : 1.0;
        double viol = ws->fix[j] ? 0.0 : fmax(x[j] - ws->ub[j], ws->lb[j] - x[j]) / width;
        if (wsgn > tol * scale) n_bad++;
        if (viol > tol) n_bad++;
        if (wsgn > best_ws) best_ws = wsgn, jw = j;
        if (viol > best_v) best_v = viol, jv = j;
    }
    ws->n_bad = n_bad;
    if (n_bad == 0) return 0;
    if (best_ws > tol * scale)
        ws->fix[jw] = 0, ws->changed = jw;
    else
        ws->fix[jv] = x[jv] > ws->ub[jv] ? 1 : -1, ws->changed = jv;
    return n_bad;
}

/* the active set suggested by (x, yb): as ActiveSetRefiner._guess, except that of the node
 * components without initial rows (the copies T_k of t_f, tied by T_{k+1} = T_k) only the
 * first copy guessed at a bound is fixed: fixing two would make the system singular, and
 * the others sit at the bound through the dynamics rows (the KKT check still checks them) */
void rc_guess(ws_t *ws, const double *x, const double *yb) {
    double tol = ws->tol;
    int nx = WS_NX, nb = NB;
    for (int j = 0; j < ws->nzs; j++) {
        double v = x[j] + yb[j];
        int up = v > ws->ub[j] - tol && isfinite(ws->ub[j]);
        int lo = !up && v < ws->lb[j] + tol && isfinite(ws->lb[j]);
        ws->fix[j] = up ? 1 : (lo ? -1 : 0);
    }
    for (int i = ws->n0; i < nx && ws->tie; i++) {
        int seen = 0;
        for (int k = 0; k <= ws->N; k++) {
            int j = k * nb + i;
            if (ws->fix[j] && seen) ws->fix[j] = 0;
            seen = seen || ws->fix[j];
        }
    }
}

/* The RTI preparation in one call.  From the sensitivities at the (unscaled) iterate z --
 * F (N, nx) end states, Fx (N, nx, nx), Fu (N, nx, nu) -- write the dynamics rows of the loaded
 * QP in place (A values -Fx and -Fu D_u in the sparse layout, right-hand sides
 * c_k = F_k - Fx_k x_k - Fu_k u_k, exactly what arm_sqp.subproblem.Subproblem.values gives),
 * guess the active set from (z / D, yb * D) and factorise.  Same return codes as rc_factor. */
int rc_prepare_dynamics(ws_t *ws, const double *z, const double *F, const double *Fx,
                        const double *Fu, const double *D, const double *yb) {
    int N = ws->N, nx = WS_NX, nu = WS_NU, nb = NB;
    if (ws->n0 != nx) return -5; /* a fixed-time layout only (dense A_k, B_k, x_0 = xbar) */
    for (int k = 0; k < N; k++) {
        double *AB = ws->AB + (size_t)k * nx * nb;
        const double *zk = z + (size_t)k * nb, *fx = Fx + (size_t)k * nx * nx;
        const double *fu = Fu + (size_t)k * nx * nu, *Du = D + (size_t)k * nb + nx;
        double *bk = ws->b + nx + (size_t)k * nx;
        for (int i = 0; i < nx; i++) {
            double c = F[k * nx + i];
            for (int j = 0; j < nx; j++) {
                AB[i * nb + j] = fx[i * nx + j];
                c -= fx[i * nx + j] * zk[j];
            }
            for (int j = 0; j < nu; j++) {
                AB[i * nb + nx + j] = fu[i * nu + j] * Du[j];
                c -= fu[i * nu + j] * zk[nx + j];
            }
            bk[i] = c;
        }
    }
    scatter_dynamics(ws, 1); /* (a path row's g_r: its values loaded by the caller) */
    gather_hessian(ws); /* the stage Hessians (already loaded in Pd) */
    double tol = ws->tol;
    const double *lb = ws->lb, *ub = ws->ub;
    int *fix = ws->fix, nzs = ws->nzs;
    for (int j = 0; j < nzs; j++) {
        double v = z[j] / D[j] + yb[j] * D[j];
        int up = v > ub[j] - tol && isfinite(ub[j]);
        int lo = !up && v < lb[j] + tol && isfinite(lb[j]);
        fix[j] = up ? 1 : (lo ? -1 : 0);
    }
    return factor_loaded(ws, ws->N - 1);
}

/* ---- the interior-point cold start of arm_sqp/stage_ipm.py (its docstring has the method) */

/* Newton direction for the complementarity target `target` and corrector terms (cl, cu; NULL
 * in the predictor) with the barrier factorisation in place: the QP's gradient
 * g0 - (target - cl) / sl + (target - cu) / su, right-hand side rp; dx, its multiplier y_new
 * and dz_l, dz_u.  Returns 0, or 1 when not finite. */
static int ipm_direction(ws_t *ws, const double *g0, const double *rp, const double *sl,
                         const double *su, const double *zl, const double *zu, double target,
                         const double *cl, const double *cu, double *dx, double *dzl,
                         double *dzu, double *ynew) {
    int N = ws->N, nx = WS_NX, nz = ws->nz, n0 = ws->n0;
    for (int j = 0; j < nz; j++) {
        double g = g0[j];
        if (isfinite(ws->lb[j])) g -= (target - (cl ? cl[j] : 0.0)) / sl[j];
        if (isfinite(ws->ub[j])) g += (target - (cu ? cu[j] : 0.0)) / su[j];
        ws->vq[j] = g;
    }
    memcpy(ws->vx0, rp, sizeof(double) * n0);
    memcpy(ws->vc, rp + n0, sizeof(double) * N * nx);
    memset(ws->vfix, 0, sizeof(double) * nz);
    for (int j = 0; j < ws->ns; j++) ws->sval[j] = rp[n0 + N * nx + ws->sterm[j]];
    solve_data(ws);
    multipliers(ws, ynew);
    for (int j = 0; j < nz; j++) {
        double d = ws->w[j];
        dx[j] = d;
        if (!isfinite(d)) return 1;
        dzl[j] = isfinite(ws->lb[j]) ? ((target - (cl ? cl[j] : 0.0)) - zl[j] * d) / sl[j] - zl[j]
                                     : 0.0;
        dzu[j] = isfinite(ws->ub[j]) ? ((target - (cu ? cu[j] : 0.0)) + zu[j] * d) / su[j] - zu[j]
                                     : 0.0;
    }
    for (int i = 0; i < ws->m; i++)
        if (!isfinite(ynew[i])) return 1;
    return 0;
}

/* the largest step in (0, 1] keeping `frac` of every slack and bound multiplier */
static double ipm_step(const ws_t *ws, const double *sl, const double *su, const double *zl,
                       const double *zu, const double *dx, const double *dzl, const double *dzu,
                       double frac) {
    double a = 1.0;
    for (int j = 0; j < ws->nz; j++) {
        if (isfinite(ws->lb[j])) {
            if (dx[j] < 0) a = fmin(a, frac * sl[j] / -dx[j]);
            if (dzl[j] < 0) a = fmin(a, frac * zl[j] / -dzl[j]);
        }
        if (isfinite(ws->ub[j])) {
            if (dx[j] > 0) a = fmin(a, frac * su[j] / dx[j]);
            if (dzu[j] < 0) a = fmin(a, frac * zu[j] / -dzu[j]);
        }
    }
    return a;
}

/* Mehrotra's predictor-corrector on the loaded QP (Pd, Ad, q, b, lb, ub) from x (in/out,
 * moved strictly inside the box), no bound fixed; outputs x, y (m), ybox (nz).  work holds
 * N nb nb + nx nx + 13 nz + 2 m doubles.  Returns the iterations (>= 0) when converged,
 * -1 - k when it stopped unconverged after k iterations (k = max_iter, or a later iteration
 * failed: then ws->n_bad is nonzero), -1000000 on a failure at the first (ws->n_bad: the
 * factorisation's code, 0 for a non-finite step, -20 for a box with no interior). */
int rc_ipm(ws_t *ws, double *x, double *y, double *ybox, double *work, int max_iter,
           double tol) {
    int N = ws->N, nx = WS_NX, nb = NB, nz = ws->nz, m = ws->m, n0 = ws->n0;
    size_t nH = (size_t)N * nb * nb + (size_t)nx * nx;
    double *Hb = work, *zl = Hb + nH, *zu = zl + nz, *sl = zu + nz, *su = sl + nz;
    double *dxa = su + nz, *dzla = dxa + nz, *dzua = dzla + nz, *dx = dzua + nz;
    double *dzl = dx + nz, *dzu = dzl + nz, *g0 = dzu + nz, *rd = g0 + nz, *cl = rd + nz;
    double *rp = cl + nz, *zero = rp + m, *ynew = ws->dy, *cu = ws->grad;
    const double *lb = ws->lb, *ub = ws->ub;
    int nbox = 0;
    double scale_q = 0.0, scale_b = 0.0;
    for (int j = 0; j < nz; j++) {
        int lo = isfinite(lb[j]), up = isfinite(ub[j]);
        if (lo && up && !(lb[j] < ub[j])) {
            ws->n_bad = -20;
            return -1000000;
        }
        double margin = fmin(0.1 * (lo && up ? ub[j] - lb[j] : 10.0), 1.0);
        if (lo) x[j] = fmax(x[j], lb[j] + margin);
        if (up) x[j] = fmin(x[j], ub[j] - margin);
        zl[j] = lo ? 1.0 : 0.0;
        zu[j] = up ? 1.0 : 0.0;
        nbox += lo + up;
        ws->fix[j] = 0;
        scale_q = fmax(scale_q, fabs(ws->q[j]));
    }
    for (int i = 0; i < m; i++) {
        y[i] = 0.0;
        zero[i] = 0.0;
        scale_b = fmax(scale_b, fabs(ws->b[i]));
    }
    nbox = nbox > 0 ? nbox : 1;
    scale_q += 1.0;
    scale_b += 1.0;
    gather(ws);
    memcpy(Hb, ws->H, sizeof(double) * nH);
    for (int it = 1; it <= max_iter + 1; it++) {
        double mu = 0.0, zmax = 0.0, rdmax = 0.0, rpmax = 0.0;
        for (int j = 0; j < nz; j++) {
            sl[j] = isfinite(lb[j]) ? x[j] - lb[j] : 1.0;
            su[j] = isfinite(ub[j]) ? ub[j] - x[j] : 1.0;
            if (isfinite(lb[j])) mu += sl[j] * zl[j];
            if (isfinite(ub[j])) mu += su[j] * zu[j];
            ybox[j] = zu[j] - zl[j];
            zmax = fmax(zmax, fabs(ybox[j]));
        }
        mu /= nbox;
        double *Hs = ws->H;
        ws->H = Hb; /* P x + q (+ A'y) with the QP's own Hessian */
        gradient(ws, x, zero, g0);
        gradient(ws, x, y, rd);
        ws->H = Hs;
        for (int j = 0; j < nz; j++) rdmax = fmax(rdmax, fabs(rd[j] + ybox[j]));
        for (int i = 0; i < n0; i++) rp[i] = ws->b[i] - x[i];
        for (int k = 0; k < N; k++) {
            const double *AB = ws->AB + (size_t)k * nx * nb, *xk = x + (size_t)k * nb;
            for (int i = 0; i < nx; i++) {
                double v = ws->b[n0 + k * nx + i] - xk[nb + i];
                for (int j = 0; j < nb; j++) v += AB[i * nb + j] * xk[j];
                rp[n0 + k * nx + i] = v;
            }
        }
        for (int i = 0; i < ws->nterm; i++)
            rp[n0 + N * nx + i] = ws->b[n0 + N * nx + i] - x[N * nb + i];
        for (int i = 0; i < m; i++) rpmax = fmax(rpmax, fabs(rp[i]));
        zmax += 1.0;
        if (mu <= tol * zmax && rpmax <= tol * scale_b && rdmax <= tol * fmax(scale_q, zmax))
            return it - 1;
        if (it > max_iter) break;
        /* barrier system: H = P + diag(z_l / s_l + z_u / s_u) */
        memcpy(ws->H, Hb, sizeof(double) * nH);
        for (int j = 0; j < nz; j++) {
            double s = (isfinite(lb[j]) ? zl[j] / sl[j] : 0.0) + (isfinite(ub[j]) ? zu[j] / su[j] : 0.0);
            int k = j / nb, i = j % nb;
            if (k < N)
                ws->H[(size_t)k * nb * nb + i * nb + i] += s;
            else
                ws->H[(size_t)N * nb * nb + (j - N * nb) * (nx + 1)] += s;
        }
        int rc = factor_loaded(ws, ws->N - 1);
        ws->n_bad = rc;
        /* (a barrier system of a late iteration may be too ill-conditioned: its point is
         * returned unconverged, for the polish to try) */
        if (rc) return it > 1 ? -it : -1000000;
        if (ipm_direction(ws, g0, rp, sl, su, zl, zu, 0.0, NULL, NULL, dxa, dzla, dzua, ynew))
            return it > 1 ? -it : -1000000;
        double a = ipm_step(ws, sl, su, zl, zu, dxa, dzla, dzua, 1.0), mua = 0.0;
        for (int j = 0; j < nz; j++) {
            if (isfinite(lb[j])) mua += (sl[j] + a * dxa[j]) * (zl[j] + a * dzla[j]);
            if (isfinite(ub[j])) mua += (su[j] - a * dxa[j]) * (zu[j] + a * dzua[j]);
            cl[j] = dxa[j] * dzla[j];
            cu[j] = -dxa[j] * dzua[j];
        }
        double ratio = mu > 0 ? mua / nbox / mu : 0.0;
        double sigma = fmin(1.0, ratio * ratio * ratio);
        if (ipm_direction(ws, g0, rp, sl, su, zl, zu, sigma * mu, cl, cu, dx, dzl, dzu, ynew))
            return it > 1 ? -it : -1000000;
        a = ipm_step(ws, sl, su, zl, zu, dx, dzl, dzu, 0.995);
        for (int j = 0; j < nz; j++) {
            x[j] += a * dx[j];
            zl[j] += a * dzl[j];
            zu[j] += a * dzu[j];
        }
        for (int i = 0; i < m; i++) y[i] += a * (ynew[i] - y[i]);
    }
    return -1 - max_iter;
}
