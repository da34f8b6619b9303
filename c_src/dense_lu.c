/*
 * dense_lu.c - LU with partial pivoting (Golub & Van Loan, Matrix Computations, 4th ed.,
 * algorithm 3.4.1), column-major storage, right-looking, no allocation.
 */
#include "dense_lu.h"

#include <math.h>

int lu_factor(int n, double *A, int *piv)
{
    int j, i, k, p;
    for (k = 0; k < n; ++k) {
        double *colk = A + (long)k * n;
        double amax = fabs(colk[k]), inv;
        p = k;
        for (i = k + 1; i < n; ++i) {
            if (fabs(colk[i]) > amax) {
                amax = fabs(colk[i]);
                p = i;
            }
        }
        piv[k] = p;
        if (!(amax > 0.0) || !isfinite(amax)) return k + 1;
        if (p != k) {
            for (j = 0; j < n; ++j) {
                double *cj = A + (long)j * n, tmp = cj[k];
                cj[k] = cj[p];
                cj[p] = tmp;
            }
        }
        inv = 1.0 / colk[k];
        for (i = k + 1; i < n; ++i) colk[i] *= inv;
        for (j = k + 1; j < n; ++j) {
            double *cj = A + (long)j * n, akj = cj[k];
            if (akj == 0.0) continue;
            for (i = k + 1; i < n; ++i) cj[i] -= colk[i] * akj;
        }
    }
    return 0;
}

static void apply_pivots(int n, const int *piv, double *b)
{
    int k;
    for (k = 0; k < n; ++k) {
        if (piv[k] != k) {
            double tmp = b[k];
            b[k] = b[piv[k]];
            b[piv[k]] = tmp;
        }
    }
}

void lu_solve(int n, const double *LU, const int *piv, double *b)
{
    int i, k;
    /* lu_factor swapped whole rows (including the L columns already computed), so the
       interchanges are applied to b all first, as LAPACK's getrs does, then L and U */
    apply_pivots(n, piv, b);
    for (k = 0; k < n; ++k) { /* forward substitution with L (unit diagonal) */
        const double *colk = LU + (long)k * n;
        const double bk = b[k];
        if (bk != 0.0)
            for (i = k + 1; i < n; ++i) b[i] -= colk[i] * bk;
    }
    for (k = n - 1; k >= 0; --k) { /* back substitution with U */
        const double *colk = LU + (long)k * n;
        const double bk = (b[k] /= colk[k]);
        if (bk != 0.0)
            for (i = 0; i < k; ++i) b[i] -= colk[i] * bk;
    }
}

void lu_pattern(int n, const double *LU, int *ptr, int *idx)
{
    int i, k, q = 0;
    for (k = 0; k < n; ++k) { /* L: strictly below the diagonal */
        const double *colk = LU + (long)k * n;
        ptr[k] = q;
        for (i = k + 1; i < n; ++i)
            if (colk[i] != 0.0) idx[q++] = i;
    }
    ptr[n] = q;
    for (k = 0; k < n; ++k) { /* U: strictly above the diagonal */
        const double *colk = LU + (long)k * n;
        ptr[n + 1 + k] = q;
        for (i = 0; i < k; ++i)
            if (colk[i] != 0.0) idx[q++] = i;
    }
    ptr[2 * n + 1] = q;
}

void lu_solve_pattern(int n, const double *LU, const int *piv, const int *ptr, const int *idx,
                      double *b)
{
    const int *up = ptr + n + 1;
    int k, q;
    apply_pivots(n, piv, b); /* the interchanges first, as in lu_solve */
    for (k = 0; k < n; ++k) { /* forward substitution with L (unit diagonal) */
        const double *colk = LU + (long)k * n;
        const double bk = b[k];
        if (bk != 0.0)
            for (q = ptr[k]; q < ptr[k + 1]; ++q) b[idx[q]] -= colk[idx[q]] * bk;
    }
    for (k = n - 1; k >= 0; --k) { /* back substitution with U */
        const double *colk = LU + (long)k * n;
        const double bk = (b[k] /= colk[k]);
        if (bk != 0.0)
            for (q = up[k]; q < up[k + 1]; ++q) b[idx[q]] -= colk[idx[q]] * bk;
    }
}
