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


def gauss_solve(A, B):
    """Solve ``A X = B`` by unrolled Gaussian elimination *without* pivoting (SX).

    Only for matrices known to have safely non-zero pivots in their natural order, e.g. a
    Jacobian preconditioned by the inverse of its value at a nearby reference point
    (``A ~ I``): the loop-closure Jacobians of the suspension stay close to their design value
    over the whole travel. Cheap and branch-free: ``n^3/3`` multiply-adds for ``n x n``.
    """
    n = A.shape[0]
    a = [[A[i, j] for j in range(n)] for i in range(n)]
    b = [[B[i, j] for j in range(B.shape[1])] for i in range(n)]
    for k in range(n):
        inv = 1.0 / a[k][k]
        for i in range(k + 1, n):
            f = a[i][k] * inv
            for j in range(k + 1, n):
                a[i][j] = a[i][j] - f * a[k][j]
            for j in range(len(b[i])):
                b[i][j] = b[i][j] - f * b[k][j]
    x = [[None] * len(b[0]) for _ in range(n)]
    for i in reversed(range(n)):
        for j in range(len(b[0])):
            s = b[i][j]
            for k in range(i + 1, n):
                s = s - a[i][k] * x[k][j]
            x[i][j] = s / a[i][i]
    return ca.vertcat(*[ca.horzcat(*row) for row in x])
