"""Exact linearisation (CasADi AD) of a plant variant at its equilibrium, as a python-control
``StateSpace`` with named states, inputs and outputs.

The H2 circuit has invariants (oil mass of each sub-circuit, the junction flow constraints), so
its ``A`` matrix has exact zero eigenvalues that no input reaches; ``control.minreal`` removes
them when a minimal model is wanted.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _spec(plant_or_spec):
    if isinstance(plant_or_spec, str):
        from ..plant import VARIANTS

        if plant_or_spec not in VARIANTS:
            raise ValueError(f"variant = {plant_or_spec!r}: expected one of {', '.join(VARIANTS)}")
        return VARIANTS[plant_or_spec]()
    return getattr(plant_or_spec, "spec", plant_or_spec)


def _select(names_all, wanted, what):
    if wanted is None:
        return list(range(len(names_all)))
    idx = []
    for n in wanted:
        if n not in names_all:
            raise ValueError(f"{what} {n!r}: expected one of {', '.join(names_all)}")
        idx.append(names_all.index(n))
    return idx


def linearize(plant_or_spec, inputs=None, outputs=None, u=None, p=None, x=None):
    """Linear model ``dx = A x + B u, y = C x + D u`` about an operating point.

    Parameters
    ----------
    plant_or_spec : variant name (``"H2Poster"``, ...), :class:`h2plant.plant.Plant` or PlantSpec.
    inputs, outputs : names to keep (default: all inputs / all outputs).
    u, p : input and parameter vectors (default: start values); set a valve current through
        ``u`` to linearise at that setting.
    x : operating state; default the variant's equilibrium ``init(u, p)``.

    Returns
    -------
    control.StateSpace with ``states``, ``inputs``, ``outputs`` named after the variables
    (SI units). Deviation variables: the output offsets at the operating point are dropped.
    """
    import control

    spec = _spec(plant_or_spec)
    u = np.array([v.start for v in spec.inputs]) if u is None else np.asarray(u, float)
    p = np.array([v.start for v in spec.params]) if p is None else np.asarray(p, float)
    x0, ref, res = spec.init(u, p)
    if not float(res) < spec.init_tol:
        raise RuntimeError(f"{spec.identifier}: equilibrium not found (residual {float(res):.2e})")
    x0 = np.array(x0).ravel() if x is None else np.asarray(x, float)
    xs, us = ca.MX.sym("x", spec.nx), ca.MX.sym("u", spec.nu)
    f = spec.ode(xs, us, p)
    y = spec.out(xs, us, p, ref)
    J = ca.Function("lin", [xs, us], [ca.jacobian(f, xs), ca.jacobian(f, us),
                                      ca.jacobian(y, xs), ca.jacobian(y, us)])
    A, B, C, D = (np.array(M) for M in J(x0, u))
    in_names = [v.name for v in spec.inputs]
    out_names = [v.name for v in spec.outputs]
    iu = _select(in_names, inputs, "input")
    iy = _select(out_names, outputs, "output")
    return control.ss(A, B[:, iu], C[iy, :], D[np.ix_(iy, iu)],
                      states=[v.name for v in spec.states],
                      inputs=[in_names[i] for i in iu], outputs=[out_names[i] for i in iy],
                      name=spec.identifier)
