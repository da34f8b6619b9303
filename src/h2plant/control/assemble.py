"""Jacobians ``A, B, C, D`` to a python-control ``StateSpace`` named after the plant's variables:
the selected inputs and outputs, modal output rows (:mod:`h2plant.control.modal`) and the exact
removal of the invariants (:mod:`h2plant.control.invariants`). Shared by
:func:`h2plant.control.linear.linearize` and :func:`h2plant.control.linear_fmu.linearize_fmu`.
"""

from __future__ import annotations

import numpy as np

from .invariants import Invariants, invariant_basis
from .modal import _modal_rows, modal_transform
from .plant_functions import _select


def _assemble(ABCD, state_vars, input_vars, output_names, inputs, outputs, modal,
              remove_invariants, return_invariants, name, op=None):
    import control

    A, B, C, D = ABCD["A"], ABCD["B"], ABCD["C"], ABCD["D"]
    in_names = [v.name for v in input_vars]
    out_names = list(output_names)
    if modal:
        prefix = "stroke" if modal is True else str(modal)
        idx, mnames = _modal_rows(out_names, prefix)
        Mt = modal_transform()[0]
        C = np.vstack([C, Mt @ C[idx]])
        D = np.vstack([D, Mt @ D[idx]])
        out_names += mnames
    iu = _select(in_names, inputs, "input")
    iy = _select(out_names, outputs, "output")
    if outputs is None:
        iy = list(range(len(out_names)))
    xs = [v.name for v in state_vars]
    xnom = np.array([float(v.nominal or 1.0) for v in state_vars])
    unom = np.array([float(v.nominal or 1.0) for v in input_vars])
    inv = None
    if remove_invariants or return_invariants:
        basis = invariant_basis(A, B, xnom, unom, state_names=xs)
        inv = Invariants(basis["W"], basis["names"], basis["weights"], basis["stage"], basis["sv"])
    if remove_invariants:
        T, P = basis["T"], basis["P"]
        A, B, C = P @ A @ T, P @ B, C @ T
        xs = [f"z{i + 1}" for i in range(T.shape[1])]
    sys = control.ss(A, B[:, iu], C[iy, :], D[np.ix_(iy, iu)], states=xs,
                     inputs=[in_names[i] for i in iu], outputs=[out_names[i] for i in iy],
                     name=name)
    nx = len(state_vars)
    sys.state_basis = basis["T"] if remove_invariants else np.eye(nx)
    sys.state_projection = basis["P"] if remove_invariants else np.eye(nx)
    sys.full_state_names = [v.name for v in state_vars]
    sys.invariants = inv
    sys.operating_point = op
    return (sys, inv) if return_invariants else sys
