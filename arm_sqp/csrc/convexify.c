/* Eigenvalue clipping of a batch of small symmetric blocks (arm_sqp.sqp.convexify).
 *
 * For each block k of H (M blocks of n x n, row-major; only the lower triangle is read, as
 * numpy.linalg.eigh reads it) with the variable scales d_k (n,):
 *   A = diag(d_k) H_k diag(d_k),   A = V diag(w) V',   out_k = diag(d_k)^-1 V diag(max(w, reg))
 *   V' diag(d_k)^-1,
 * which is what arm_sqp.sqp.steps.SQPSteps._convexify computes with numpy.  A block whose
 * A - s I (s = reg plus a rounding margin) has a Cholesky factor has every eigenvalue above
 * reg: nothing is clipped and out_k is H_k itself (symmetrised from its lower triangle).
 * Every other block is decomposed by Householder tridiagonalisation and the implicit QL
 * method (tred2 / tql2 of EISPACK, in the form of the public-domain JAMA library) and rebuilt
 * from its clipped eigenvalues.
 *
 * FIXED_N (the block size) is a compile-time constant, so the loops unroll.  out must not
 * overlap H.
 * Returns 0, or 1 + k for the first block k that is not finite, has an entry above 1e100 in
 * magnitude (the tridiagonal steps square entries), or whose QL iteration does not converge
 * in 30 sweeps per eigenvalue; blocks before k are written, the caller then takes the numpy
 * path for the whole batch.
 * Hand-written for arm_sqp; no dependencies beyond libm. */
#include <float.h>
#include <math.h>

#ifndef FIXED_N
#error "FIXED_N (the block size) must be defined"
#endif
#define NB FIXED_N

/* A (symmetric, both triangles) -> eigenvectors in V (columns), eigenvalues in d. */
static int eig_sym(double V[NB][NB], double d[NB]) {
    double e[NB];
    int n = NB;
    /* tred2: Householder reduction to tridiagonal form, transformations accumulated in V */
    for (int j = 0; j < n; j++) d[j] = V[n - 1][j];
    for (int i = n - 1; i > 0; i--) {
        double scale = 0.0, h = 0.0;
        for (int k = 0; k < i; k++) scale += fabs(d[k]);
        if (scale == 0.0) {
            e[i] = d[i - 1];
            for (int j = 0; j < i; j++) {
                d[j] = V[i - 1][j];
                V[i][j] = 0.0;
                V[j][i] = 0.0;
            }
        } else {
            for (int k = 0; k < i; k++) {
                d[k] /= scale;
                h += d[k] * d[k];
            }
            double f = d[i - 1];
            double g = sqrt(h);
            if (f > 0) g = -g;
            e[i] = scale * g;
            h = h - f * g;
            d[i - 1] = f - g;
            for (int j = 0; j < i; j++) e[j] = 0.0;
            for (int j = 0; j < i; j++) {
                f = d[j];
                V[j][i] = f;
                g = e[j] + V[j][j] * f;
                for (int k = j + 1; k <= i - 1; k++) {
                    g += V[k][j] * d[k];
                    e[k] += V[k][j] * f;
                }
                e[j] = g;
            }
            f = 0.0;
            for (int j = 0; j < i; j++) {
                e[j] /= h;
                f += e[j] * d[j];
            }
            double hh = f / (h + h);
            for (int j = 0; j < i; j++) e[j] -= hh * d[j];
            for (int j = 0; j < i; j++) {
                f = d[j];
                g = e[j];
                for (int k = j; k <= i - 1; k++) V[k][j] -= (f * e[k] + g * d[k]);
                d[j] = V[i - 1][j];
                V[i][j] = 0.0;
            }
        }
        d[i] = h;
    }
    for (int i = 0; i < n - 1; i++) {
        V[n - 1][i] = V[i][i];
        V[i][i] = 1.0;
        double h = d[i + 1];
        if (h != 0.0) {
            for (int k = 0; k <= i; k++) d[k] = V[k][i + 1] / h;
            for (int j = 0; j <= i; j++) {
                double g = 0.0;
                for (int k = 0; k <= i; k++) g += V[k][i + 1] * V[k][j];
                for (int k = 0; k <= i; k++) V[k][j] -= g * d[k];
            }
        }
        for (int k = 0; k <= i; k++) V[k][i + 1] = 0.0;
    }
    for (int j = 0; j < n; j++) {
        d[j] = V[n - 1][j];
        V[n - 1][j] = 0.0;
    }
    V[n - 1][n - 1] = 1.0;
    e[0] = 0.0;
    /* tql2: the implicit QL method on the tridiagonal matrix (d, e) */
    for (int i = 1; i < n; i++) e[i - 1] = e[i];
    e[n - 1] = 0.0;
    double f = 0.0, tst1 = 0.0;
    const double eps = DBL_EPSILON;
    for (int l = 0; l < n; l++) {
        tst1 = fmax(tst1, fabs(d[l]) + fabs(e[l]));
        int m = l;
        while (m < n - 1 && fabs(e[m]) > eps * tst1) m++;
        if (m > l) {
            int iter = 0;
            do {
                if (++iter > 30) return -1;
                double g = d[l];
                double p = (d[l + 1] - g) / (2.0 * e[l]);
                double r = sqrt(p * p + 1.0);
                if (p < 0) r = -r;
                d[l] = e[l] / (p + r);
                d[l + 1] = e[l] * (p + r);
                double dl1 = d[l + 1];
                double h = g - d[l];
                for (int i = l + 2; i < n; i++) d[i] -= h;
                f += h;
                p = d[m];
                double c = 1.0, c2 = 1.0, c3 = 1.0, el1 = e[l + 1], s = 0.0, s2 = 0.0;
                for (int i = m - 1; i >= l; i--) {
                    c3 = c2;
                    c2 = c;
                    s2 = s;
                    g = c * e[i];
                    h = c * p;
                    r = sqrt(p * p + e[i] * e[i]);
                    e[i + 1] = s * r;
                    s = e[i] / r;
                    c = p / r;
                    p = c * d[i] - s * g;
                    d[i + 1] = h + s * (c * g + s * d[i]);
                    for (int k = 0; k < n; k++) {
                        h = V[k][i + 1];
                        V[k][i + 1] = s * V[k][i] + c * h;
                        V[k][i] = c * V[k][i] - s * h;
                    }
                }
                p = -s * s2 * c3 * el1 * e[l] / dl1;
                e[l] = s * p;
                d[l] = c * p;
            } while (fabs(e[l]) > eps * tst1);
        }
        d[l] = d[l] + f;
        e[l] = 0.0;
    }
    return 0;
}

/* Whether A - s I has a Cholesky factor (A symmetric, lower triangle read). */
static int cholesky_ok(const double A[NB][NB], double s) {
    double L[NB][NB];
    for (int j = 0; j < NB; j++) {
        double v = A[j][j] - s;
        for (int k = 0; k < j; k++) v -= L[j][k] * L[j][k];
        if (!(v > 0.0)) return 0;
        double ljj = sqrt(v);
        L[j][j] = ljj;
        for (int i = j + 1; i < NB; i++) {
            double t = A[i][j];
            for (int k = 0; k < j; k++) t -= L[i][k] * L[j][k];
            L[i][j] = t / ljj;
        }
    }
    return 1;
}

int cvx_clip(int M, const double *H, const double *dscale, double reg, double *out) {
    for (int b = 0; b < M; b++) {
        const double *Hb = H + (long)b * NB * NB;
        const double *db = dscale + (long)b * NB;
        double A[NB][NB], V[NB][NB], w[NB];
        double big = 0.0, diag = 0.0;
        for (int i = 0; i < NB; i++) {
            for (int j = 0; j <= i; j++) {
                double a = Hb[i * NB + j] * (db[i] * db[j]);
                if (!isfinite(a) || !isfinite(Hb[i * NB + j])) return 1 + b;
                A[i][j] = A[j][i] = a;
                big = fmax(big, fabs(a));
            }
            diag = fmax(diag, fabs(A[i][i]));
            if (!(db[i] != 0.0) || !isfinite(db[i])) return 1 + b;
        }
        if (big > 1e100) return 1 + b;
        double *ob = out + (long)b * NB * NB;
        /* rounding margin of the Cholesky test: its backward error is below
           (n + 1) eps max|A_ii| per entry (Higham, Thm 10.3) */
        if (cholesky_ok((const double(*)[NB])A, reg + 4.0 * (NB + 1) * DBL_EPSILON * diag)) {
            for (int i = 0; i < NB; i++)
                for (int j = 0; j <= i; j++) ob[i * NB + j] = ob[j * NB + i] = Hb[i * NB + j];
            continue;
        }
        for (int i = 0; i < NB; i++)
            for (int j = 0; j < NB; j++) V[i][j] = A[i][j];
        if (eig_sym(V, w) != 0) return 1 + b;
        for (int k = 0; k < NB; k++) w[k] = fmax(w[k], reg);
        for (int i = 0; i < NB; i++) {
            for (int j = 0; j <= i; j++) {
                double s = 0.0;
                for (int k = 0; k < NB; k++) s += V[i][k] * w[k] * V[j][k];
                ob[i * NB + j] = ob[j * NB + i] = s / (db[i] * db[j]);
            }
        }
    }
    return 0;
}
