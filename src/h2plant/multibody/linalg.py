"""Small dense linear algebra unrolled into CasADi SX expressions.

The mass matrix of the car is 7x7 (poster) or 10x10 (road). An unrolled Cholesky factorisation
keeps the whole equation of motion in one flat SX graph: no linear-solver object, no pivoting, a
few hundred multiply-adds in the generated C (paper eq. 31: ``M(u) udd = -F`` solved by Cholesky).
"""

from __future__ import annotations

import casadi as ca


def cholesky(M):
    """Lower-triangular ``L`` with ``M = L L^T`` for a symmetric positive definite ``M`` (SX).

    Only the lower triangle of ``M`` is read. A non-SPD matrix yields NaN (sqrt of a negative
    number), which the caller's NaN checks report.
    """
    n = M.shape[0]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s = s - L[j][k] * L[j][k]
        L[j][j] = ca.sqrt(s)
        inv = 1.0 / L[j][j]
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s = s - L[i][k] * L[j][k]
            L[i][j] = s * inv
    out = ca.SX.zeros(n, n)
    for i in range(n):
        for j in range(i + 1):
            out[i, j] = L[i][j]
    return out


def cholesky_solve(M, b):
    """Solve ``M x = b`` for SPD ``M`` (n x n) and ``b`` (n x m) by unrolled Cholesky."""
    n = M.shape[0]
    L = cholesky(M)
    m = b.shape[1]
    cols = []
    for c in range(m):
        y = [None] * n
        for i in range(n):
            s = b[i, c]
            for k in range(i):
                s = s - L[i, k] * y[k]
            y[i] = s / L[i, i]
        x = [None] * n
        for i in reversed(range(n)):
            s = y[i]
            for k in range(i + 1, n):
                s = s - L[k, i] * x[k]
            x[i] = s / L[i, i]
        cols.append(ca.vertcat(*x))
    return ca.horzcat(*cols)


def lu_unpivoted(A):
    """LU factors of ``A`` (SX, n x n) by unrolled Gaussian elimination *without* pivoting.

    Only for matrices known to have safely non-zero pivots in their natural order, e.g. a
    Jacobian preconditioned by the inverse of its value at a nearby reference point
    (``A ~ I``): the loop-closure Jacobians of the suspension stay close to their design value
    over the whole travel. Returns ``(a, inv)``: ``a`` holds the multipliers of ``L`` below the
    diagonal and ``U`` on and above it (nested lists of SX), ``inv`` the reciprocal pivots.
    ``n^3/3`` multiply-adds, once; each :func:`lu_solve` is then ``n^2``.
    """
    n = A.shape[0]
    a = [[A[i, j] for j in range(n)] for i in range(n)]
    inv = [None] * n
    for k in range(n):
        inv[k] = 1.0 / a[k][k]
        for i in range(k + 1, n):
            a[i][k] = a[i][k] * inv[k]
            for j in range(k + 1, n):
                a[i][j] = a[i][j] - a[i][k] * a[k][j]
    return a, inv


def lu_solve(lu, B):
    """Solve ``A X = B`` (``B``: n x m SX) with the factors of :func:`lu_unpivoted`."""
    a, inv = lu
    n = len(a)
    cols = []
    for c in range(B.shape[1]):
        y = [B[i, c] for i in range(n)]
        for i in range(n):
            for k in range(i):
                y[i] = y[i] - a[i][k] * y[k]
        x = [None] * n
        for i in reversed(range(n)):
            s = y[i]
            for k in range(i + 1, n):
                s = s - a[i][k] * x[k]
            x[i] = s * inv[i]
        cols.append(ca.vertcat(*x))
    return ca.horzcat(*cols)


def gauss_solve(A, B):
    """Solve ``A X = B`` by unrolled Gaussian elimination *without* pivoting (SX); see
    :func:`lu_unpivoted` for when that is safe."""
    return lu_solve(lu_unpivoted(A), B)
