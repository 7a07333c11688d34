/* The RTI preparation's cost and path-constraint values in one call (arm_sqp.sqp.term_kernel).
 *
 * At the iterate z (unscaled, arm_sqp's multiple-shooting layout) with K = N + 1 nodes:
 *   1. the joint positions q_k of every node are gathered and the frame kinematics p, J of the
 *      F frames at every node are evaluated: through the compiled frame kernel
 *      (arm_sqp.dynamics.frames, its frames_jac_batch, called through a function pointer) or,
 *      when that pointer is NULL, taken as the caller has written them into ws->P, ws->J;
 *   2. the frame-position targets r = p_f(q_k) - t (weights W, nodes k0 <= k < k1) give the
 *      QP's Hessian and gradient on the positions of their nodes:
 *        Px[pos(k, c)] = P0[pos] + (sum_t 2 J'W J)[iq(c), jq(c)] * pscale(k, c),
 *        q[qoff_k + i] = q0[qoff_k + i] + (sum_t 2 J'W (r - J q_k))_i * qscale(k, i),
 *      exactly the arithmetic of arm_sqp.sqp.hot_costs.HotCosts.values; only the entries of
 *      nodes with a target are written (Px and q are the caller's, made as copies of P0 and
 *      q0: the other entries keep those values);
 *   3. the path rows g_r' x_k + s_r = b_r of nodes k = 1..N (ng rows per node; a keep-out
 *      sphere g = radius - |p - c| or a half-space g = offset - n'p on one frame each):
 *        Ad[apos(k, r, i)] = (dg/dp J)_i * ascale(k, r, i) (zero on the velocities),
 *        b[(k - 1) ng + r] = (dg/dx) x_k - g,
 *      as arm_sqp.sqp.subproblem.Subproblem._load_path_rows writes them.
 * Returns 0, or -1 when a joint position is not finite (nothing is written then).
 * Hand-written for arm_sqp; no dependencies beyond libm. */
#include <math.h>
#include <string.h>

typedef void (*frames_jac_fn)(int K, const double *Q, double *P, double *J);

typedef struct {
    int K, nq, nx, F, nP, nz;
    frames_jac_fn jac;        /* NULL: P and J are filled by the caller */
    const int *qoff;          /* (K,) where node k's state starts in z */
    double *Q, *P, *J;        /* (K, nq), (K, F, 3), (K, F, 3, nq) */
    /* frame targets */
    int nt;
    const int *t_col, *t_k0, *t_k1; /* frame column, node range [k0, k1) */
    const double *t_W2, *t_ref;     /* (nt, 3, 3) twice the weight, (nt, 3) target [m] */
    int ntri;
    const int *iq, *jq, *pos;       /* upper triangle of the position block; (K, ntri) */
    const double *pscale, *qscale;  /* (K, ntri), (K, nq) */
    const double *P0, *q0;          /* the linear terms' values */
    double *Px, *q;                 /* outputs, (nP,), (nz,) */
    /* path rows */
    int ng;
    const int *g_kind, *g_col;      /* 0 sphere, 1 half-space; frame column */
    const double *g_par;            /* (ng, 4): centre and radius, or normal and offset */
    const int *apos;                /* (K - 1, ng, nx) positions in Ad */
    const double *ascale;           /* (K - 1, ng, nx) */
    double *Ad, *b;                 /* A's values, the path rows' right-hand sides */
} ht_ws;

static void targets(const ht_ws *w, const double *z) {
    int K = w->K, nq = w->nq, F = w->F;
    double H[nq * nq], g[nq], JW[nq * 3], e[3];
    for (int k = 0; k < K; k++) {
        int any = 0;
        for (int t = 0; t < w->nt; t++) {
            if (k < w->t_k0[t] || k >= w->t_k1[t]) continue;
            if (!any) {
                memset(H, 0, sizeof(H));
                memset(g, 0, sizeof(g));
                any = 1;
            }
            int c = w->t_col[t];
            const double *p = w->P + ((size_t)k * F + c) * 3;
            const double *J = w->J + ((size_t)k * F + c) * 3 * nq;
            const double *W2 = w->t_W2 + (size_t)t * 9, *ref = w->t_ref + (size_t)t * 3;
            const double *qk = z + w->qoff[k];
            for (int i = 0; i < nq; i++) /* JW = J' (2W) */
                for (int a = 0; a < 3; a++) {
                    double s = 0.0;
                    for (int b = 0; b < 3; b++) s += J[b * nq + i] * W2[b * 3 + a];
                    JW[i * 3 + a] = s;
                }
            for (int a = 0; a < 3; a++) { /* e = p - t - J q_k */
                double s = 0.0;
                for (int j = 0; j < nq; j++) s += J[a * nq + j] * qk[j];
                e[a] = (p[a] - ref[a]) - s;
            }
            for (int i = 0; i < nq; i++) {
                for (int j = 0; j < nq; j++) {
                    double s = 0.0;
                    for (int a = 0; a < 3; a++) s += JW[i * 3 + a] * J[a * nq + j];
                    H[i * nq + j] += s;
                }
                double s = 0.0;
                for (int a = 0; a < 3; a++) s += JW[i * 3 + a] * e[a];
                g[i] += s;
            }
        }
        if (!any) continue;
        const int *pos = w->pos + (size_t)k * w->ntri;
        const double *ps = w->pscale + (size_t)k * w->ntri;
        for (int c = 0; c < w->ntri; c++)
            w->Px[pos[c]] = w->P0[pos[c]] + H[w->iq[c] * nq + w->jq[c]] * ps[c];
        const double *qs = w->qscale + (size_t)k * nq;
        for (int i = 0; i < nq; i++) {
            int j = w->qoff[k] + i;
            w->q[j] = w->q0[j] + g[i] * qs[i];
        }
    }
}

static void path_rows(const ht_ws *w, const double *z) {
    int K = w->K, nq = w->nq, nx = w->nx, F = w->F, ng = w->ng;
    for (int k = 1; k < K; k++) {
        const double *xk = z + w->qoff[k];
        for (int r = 0; r < ng; r++) {
            int c = w->g_col[r];
            const double *p = w->P + ((size_t)k * F + c) * 3;
            const double *J = w->J + ((size_t)k * F + c) * 3 * nq;
            const double *par = w->g_par + (size_t)r * 4;
            double dg[3], g;
            if (w->g_kind[r] == 0) { /* keep-out sphere: g = radius - |p - c| */
                double d[3] = {p[0] - par[0], p[1] - par[1], p[2] - par[2]};
                double n = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                g = par[3] - n;
                if (n > 1e-12)
                    for (int a = 0; a < 3; a++) dg[a] = -(d[a] / n);
                else /* at the centre: the world z axis (KeepOutSphere's convention) */
                    dg[0] = -0.0, dg[1] = -0.0, dg[2] = -1.0;
            } else { /* half-space: g = offset - n'p */
                g = par[3] - (p[0] * par[0] + p[1] * par[1] + p[2] * par[2]);
                for (int a = 0; a < 3; a++) dg[a] = -par[a];
            }
            size_t row = (size_t)(k - 1) * ng + r;
            const int *ap = w->apos + row * nx;
            const double *as = w->ascale + row * nx;
            double bx = 0.0;
            for (int i = 0; i < nq; i++) {
                double s = dg[0] * J[i] + dg[1] * J[nq + i] + dg[2] * J[2 * nq + i];
                w->Ad[ap[i]] = s * as[i];
                bx += s * xk[i];
            }
            for (int i = nq; i < nx; i++) w->Ad[ap[i]] = 0.0;
            w->b[row] = bx - g;
        }
    }
}

int ht_eval(const ht_ws *w, const double *z) {
    int K = w->K, nq = w->nq;
    for (int k = 0; k < K; k++)
        for (int i = 0; i < nq; i++) {
            double v = z[w->qoff[k] + i];
            if (!isfinite(v)) return -1;
            w->Q[k * nq + i] = v;
        }
    if (w->jac) w->jac(K, w->Q, w->P, w->J);
    if (w->nt) targets(w, z);
    if (w->ng) path_rows(w, z);
    return 0;
}
