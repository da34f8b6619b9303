"""Algebraic solves of the assembly: junction pressures (eq. 26) and branch flows without inertance.

Both are plain SX (no rootfinder plugin), so they expand and generate C; :mod:`.circuit`
explains the formulation and calls them while assembling the ODE.
"""

from __future__ import annotations

import casadi as ca

from .fluid import FLUID_NAMES
from .smooth import solve_increasing

__all__ = ["junction_pressures", "algebraic_flow_function", "spd_solve_function",
           "ALG_NEWTON_ITER"]

ALG_NEWTON_ITER = 6  # Safeguarded Newton steps, algebraic series branch (round-off after 4).


def junction_pressures(junctions, inertial, P, drops, L, fn) -> dict:
    """Junction pressures from ``N_J Lambda N_J^T p_J = -N_J Lambda (N_V^T p_V + dp)``.

    Solved for the deviation from a reference pressure ``p_ref`` (a volume next to the
    junction cluster): since every branch column of ``N`` sums to zero the system is the same
    with all pressures shifted, and the shifted form is exact at rest (uniform pressure gives
    ``p_J = p_ref`` bit for bit) and free of the cancellation of 1e6 Pa magnitudes.

    ``junctions``: names; ``inertial``: the branches with a flow state; ``P``: pressures of
    the volume nodes; ``drops``, ``L``: folded drop and inertance of each inertial branch, by
    name; ``fn(key, build)``: the circuit's cache of shared CasADi functions.
    """
    J = list(junctions)
    if not J:
        return {}
    jidx = {j: i for i, j in enumerate(J)}
    nJ = len(J)
    # Cluster of each junction (junctions linked directly) and its reference pressure.
    cluster = list(range(nJ))

    def root(i):
        while cluster[i] != i:
            i = cluster[i]
        return i

    for b in inertial:
        if b.a in jidx and b.c in jidx:
            cluster[root(jidx[b.a])] = root(jidx[b.c])
    p_ref: dict[int, ca.MX] = {}
    for b in inertial:
        for n, other in ((b.a, b.c), (b.c, b.a)):
            if n in jidx and other not in jidx:
                p_ref.setdefault(root(jidx[n]), P[other])
    ref = [p_ref[root(i)] for i in range(nJ)]

    M = [[0] * nJ for _ in range(nJ)]
    rhs = [0] * nJ
    for b in inertial:
        ends = [(b.a, -1), (b.c, +1)]  # incidence N[n, b]
        inv_L = 1 / L[b.name]
        jends = [(jidx[n], N) for n, N in ends if n in jidx]
        if not jends:
            continue
        shift = ref[jends[0][0]]  # one cluster per branch
        known = 0  # sum of N[n, b] (p_n - p_ref) over the branch's volume ends
        for n, N in ends:
            if n not in jidx:
                known = known + N * (P[n] - shift)
        for j, N in jends:
            rhs[j] = rhs[j] - N * inv_L * (known + drops[b.name])
            for m, Nm in jends:
                M[j][m] = M[j][m] + N * Nm * inv_L
    diagonal = all(isinstance(M[i][k], int) and M[i][k] == 0
                   for i in range(nJ) for k in range(nJ) if i != k)
    if diagonal:
        # eq. (26) for N lines: p_n = [sum (p_i + dp_i)/L_i] / [sum 1/L_i]
        return {j: ref[i] + rhs[i] / M[i][i] for i, j in enumerate(J)}
    Mmx = ca.vertcat(*[ca.horzcat(*[ca.MX(v) if isinstance(v, int) else v for v in row])
                       for row in M])
    solve = fn(f"junction_solve_{nJ}", lambda: spd_solve_function(nJ))
    dpJ = solve(Mmx, ca.vertcat(*rhs))
    return {j: ref[i] + dpJ[i] for i, j in enumerate(J)}


def algebraic_flow_function(key: str, elements) -> ca.Function:
    """``(dp, I, theta_0, ..., fluid) -> Q``: the flow of a branch without inertance whose
    series ``elements`` see the drop ``dp``, the exact inverse of its folded characteristic
    (explicit for one atom, else the safeguarded Newton iteration of :mod:`.circuit`)."""
    dps = ca.SX.sym("dp")
    Is = ca.SX.sym("I", len(elements))
    ths = [e.component.theta_sym() for e in elements]
    fl = ca.SX.sym("fluid", len(FLUID_NAMES))
    atoms = []
    for k, e in enumerate(elements):
        atoms += e.component.atoms(Is[k], ths[k], fl)
    if len(atoms) == 1:
        Qsol = atoms[0].flow(dps)
    else:
        q = ca.SX.sym("q")
        r = sum((a.drop(q) for a in atoms), ca.SX(0)) - dps
        inputs = [q, dps, Is, *ths, fl]
        frdr = ca.Function("residual", inputs, [r, ca.jacobian(r, q)])

        def rdr(Qk):
            return frdr(Qk, dps, Is, *ths, fl)

        n = len(atoms)
        near = [a.flow(dps / n) for a in atoms]
        far = [a.flow(dps) for a in atoms]

        def nearest_zero(vals):
            lo_ = hi_ = vals[0]
            for v in vals[1:]:
                lo_, hi_ = ca.fmin(lo_, v), ca.fmax(hi_, v)
            return ca.if_else(dps >= 0, lo_, hi_)

        e1, e2 = nearest_zero(near), nearest_zero(far)
        Qsol = solve_increasing(rdr, ca.fmin(e1, e2), ca.fmax(e1, e2), ALG_NEWTON_ITER)
    names = ["dp", "I"] + [f"theta_{k}" for k in range(len(elements))] + ["fluid"]
    return ca.Function(key, [dps, Is, *ths, fl], [Qsol], names, ["Q"])


def spd_solve_function(n: int) -> ca.Function:
    """``junction_solve(M, b) -> x`` solving ``M x = b`` for SPD ``M`` (n x n) by an unrolled
    Cholesky factorisation (plain SX: expands and generates C; no pivoting needed for SPD)."""
    M = ca.SX.sym("M", n, n)
    b = ca.SX.sym("b", n)
    Lc = [[None] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = M[i, j] - sum((Lc[i][k] * Lc[j][k] for k in range(j)), ca.SX(0))
            Lc[i][j] = ca.sqrt(s) if i == j else s / Lc[j][j]
    y = [None] * n
    for i in range(n):
        y[i] = (b[i] - sum((Lc[i][k] * y[k] for k in range(i)), ca.SX(0))) / Lc[i][i]
    xs = [None] * n
    for i in reversed(range(n)):
        xs[i] = (y[i] - sum((Lc[k][i] * xs[k] for k in range(i + 1, n)), ca.SX(0))) / Lc[i][i]
    return ca.Function(f"junction_solve_{n}", [M, b], [ca.vertcat(*xs)], ["M", "b"], ["p_J"])
