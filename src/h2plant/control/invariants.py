"""Conserved quantities of a linear model ``dx = A x + B u`` (oil mass per sub-circuit, junction
flow constraints) and the exact restriction that removes them.

A closed hydraulic sub-circuit keeps its oil mass, and junction flow constraints tie flows
together: there are vectors ``w`` with ``w^T A = 0`` and ``w^T B = 0`` (exact zero eigenvalues
that no input reaches; numerically they appear as +-3e-6). With ``remove_invariants=True`` they
are found as the left null space of ``[A B]`` scaled by the state and input nominals
(``As = Dx^-1 A Dx``, ``Bs = Dx^-1 B Du``): the left singular vectors whose singular value is
below ``INVARIANT_RTOL`` times the largest (the gap is wide: 1e-5 against 1e-17 for all four
variants). The model is then restricted exactly to the invariant hyperplane ``W^T x = 0``:
with ``Vs`` the remaining left singular vectors (orthonormal, orthogonal to ``Ws``),
``x = T z``, ``T = Dx Vs`` (``sys.state_basis``) and ``z = P x``, ``P = Vs^T Dx^-1``
(``sys.state_projection``, ``P T = I``); ``A_r = P A T``, ``B_r = P B``, ``C_r = C T``, ``D``
unchanged. The basis is orthonormal in nominal-scaled coordinates (an orthonormal basis in SI
units would mix Pa with m). This is exact: ``W^T (A T z + B u) = 0``, so the flow stays in the
hyperplane, and every transfer function is unchanged. States are named ``z1 .. zn``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Relative singular-value threshold of the invariant (left null space) detection.
INVARIANT_RTOL = 1e-10


@dataclass
class Invariants:
    """Left null space of ``[A B]``: ``W`` (nx, k) with ``W^T A = 0``, ``W^T B = 0``.

    ``names[j]`` names invariant ``j`` after its pivot state; ``weights[j]`` lists the states it
    weights (``|w_i| nominal_i`` above 1e-6 of the largest); ``stage[j]`` is 1 for an invariant
    of ``[A B]`` itself, 2 for one of the first restriction, ... Columns are normalised so that
    the pivot state has weight 1 (nominal-scaled) and the other pivots of its stage weight 0.
    """

    W: np.ndarray
    names: list
    weights: list
    stage: list
    singular_values: np.ndarray


def invariant_basis(A, B, x_nominal=None, u_nominal=None, rtol=INVARIANT_RTOL, state_names=None):
    """Invariants and the reduction basis of ``dx = A x + B u``.

    Left null space of the nominal-scaled ``[A B]`` (singular values below ``rtol`` times the
    largest), repeated on the restriction until none is left: an oil mass is conserved only
    where the junction flow constraints hold (its rate is the junctions' flow sum), so it shows
    up as an invariant of the first restriction. Returns a dict: ``W`` (nx, k) physical
    invariants (``W^T x``), ``T`` (nx, nx-k) with ``x = T z``, ``P`` (nx-k, nx) with ``z = P x``
    and ``P T = I``, ``names``/``weights``/``stage`` per invariant (see :class:`Invariants`),
    ``sv`` the scaled singular values of ``[A B]`` (descending).
    """
    import scipy.linalg

    A, B = np.asarray(A, float), np.asarray(B, float)
    nx = A.shape[0]
    dx = np.ones(nx) if x_nominal is None else np.asarray(x_nominal, float)
    du = np.ones(B.shape[1]) if u_nominal is None else np.asarray(u_nominal, float)
    As = A * dx[None, :] / dx[:, None]
    Bs = B * du[None, :] / dx[:, None]
    sn = list(state_names) if state_names is not None else [f"x{i}" for i in range(nx)]
    Vs = np.eye(nx)
    blocks, names, weights, stage, sv0, scale = [], [], [], [], None, None
    for level in range(1, nx + 1):
        M = np.hstack([Vs.T @ As @ Vs, Vs.T @ Bs])
        U, sv, _ = np.linalg.svd(M)
        svf = np.zeros(Vs.shape[1])
        svf[: sv.size] = sv
        if sv0 is None:
            sv0, scale = svf, svf[0]
        null = svf <= rtol * scale
        if not null.any():
            break
        Wl = Vs @ U[:, null]  # scaled x coordinates, orthonormal
        _, _, piv = scipy.linalg.qr(Wl.T, pivoting=True)
        piv = piv[: Wl.shape[1]]
        Wl = Wl @ np.linalg.inv(Wl[piv, :])  # weight 1 on its own pivot, 0 on the others
        for j, i in enumerate(piv):
            col = np.abs(Wl[:, j])
            names.append(f"inv_{sn[i]}")
            weights.append([sn[k] for k in np.flatnonzero(col > 1e-6 * col.max())])
            stage.append(level)
        blocks.append(Wl)
        Vs = Vs @ U[:, ~null]
    Ws = np.hstack(blocks) if blocks else np.zeros((nx, 0))
    return {"W": Ws / dx[:, None], "T": Vs * dx[:, None], "P": Vs.T / dx[None, :],
            "names": names, "weights": weights, "stage": stage, "sv": sv0}
