"""Exact linearisation (CasADi AD, or an FMU's directional derivatives) of a plant variant at a
named operating point, as a python-control ``StateSpace`` with named inputs and outputs.

The work is split by job: :mod:`~h2plant.control.operating_point` (rest and steady turn),
:mod:`~h2plant.control.invariants` (conserved quantities and the exact reduction),
:mod:`~h2plant.control.modal` (heave, pitch, roll, warp), :mod:`~h2plant.control.assemble`
(Jacobians to a named python-control ``StateSpace``), :mod:`~h2plant.control.linear_fmu` (from
an FMU's directional derivatives) and :mod:`~h2plant.control.plant_functions` (the spec's
CasADi functions and checked vectors). This module assembles the linear models; every name that
it held before the split is still importable from it.

Why the valve-current columns of ``B`` are exactly zero at rest
--------------------------------------------------------------
A valve's pressure drop is ``c(I) * (flow law)``: the current only scales a resistance. At rest
(poster equilibrium, straight line) every flow is zero, so ``d(drop)/dI = c'(I) * 0 = 0`` and
the ``I_valve_*`` columns of ``B`` vanish identically; the currents act only through the
product with the flows, i.e. bilinearly. Use the bilinear terms ``N_k = d2f/(dx dI_k)``
(:func:`bilinear_terms`, LPV or bilinear designs: ``dx = A x + B u + sum_k N_k x dI_k``) or a
virtual force input in parallel with the cylinders (``F_act_*``, where the variant has it).
Where the variant models valve lags (states ``I_ces_*``, unit A) the commanded current reaches
the lag state, but the lag state's column of ``A`` is zero at rest for the same reason, so the
transfer from ``I_valve_*`` to every other state and output is still zero;
:func:`bilinear_terms` then differentiates with respect to the lag states.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .assemble import _assemble
from .invariants import INVARIANT_RTOL, Invariants, invariant_basis
from .linear_fmu import _FmuVar, linearize_fmu
from .modal import CORNERS, MODAL_NAMES, _modal_rows, modal_transform
from .operating_point import (
    _IGNORABLE,
    _TURNS,
    TRIM_TOL,
    TURN_NEWTON_STEPS,
    TURN_RAMP,
    TURN_RUN,
    OperatingPoint,
    _oil_mass,
    _operating_point,
    _turn_pi_run,
    _turn_solve,
    _turn_trim,
    operating_point,
)
from .plant_functions import (
    _FUNS,
    _current_names,
    _few,
    _funs,
    _inputs_and_params,
    _linear_from_point,
    _select,
    _set_values,
    _spec,
    _vector,
)

__all__ = ["linearize", "bilinear_terms", "linearize_fmu", "operating_point", "OperatingPoint",
           "Invariants", "invariant_basis", "modal_transform", "INVARIANT_RTOL", "TRIM_TOL",
           "CORNERS", "MODAL_NAMES"]
# kept importable from here (the module before its split by job)
_REEXPORTED = (_modal_rows, _FmuVar, _IGNORABLE, _TURNS, TURN_NEWTON_STEPS, TURN_RAMP, TURN_RUN,
               _oil_mass, _turn_pi_run, _turn_solve, _turn_trim, _FUNS, _current_names, _few,
               _inputs_and_params, _select, _set_values, _spec, _vector)


def linearize(variant, inputs=None, outputs=None, *, currents=None, inputs_at=None, params=None,
              x=None, operating_point="rest", ay=None, remove_invariants=True,
              return_invariants=False, modal=False, u=None, p=None):
    """Linear model ``dx = A x + B u, y = C x + D u`` in deviation variables.

    Parameters
    ----------
    variant : variant name (``"H2Poster"``, ...), :class:`h2plant.plant.Plant` or PlantSpec.
    inputs, outputs : names to keep (default all; modal outputs may be named when ``modal``).
    currents : float (every ``I_valve_*``) or ``{name: A}``.
    inputs_at : ``{input name: value}``, e.g. static post heights ``z_road_fl``.
    params : ``{parameter name: value}``.
    x : operating state (rest/straight only); default the equilibrium.
    operating_point : ``"rest"``, road also ``"straight"`` (same) or ``"turn"`` (needs ``ay``
        [m/s2]; steer and drive force trimmed, vx = v0), see the module docstring.
    remove_invariants : restrict to the invariant hyperplane (states ``z1..zn``; ``x = T z``
        with ``sys.state_basis``, ``z = P x`` with ``sys.state_projection``).
    return_invariants : also return the :class:`Invariants` (``(sys, inv)``).
    modal : True appends ``heave, pitch_m, roll_m, warp`` of the strokes (:func:`modal_transform`)
        as output rows; a prefix such as ``"F_susp"`` uses those corner outputs instead.
    u, p : full input / parameter vectors (legacy; dicts above override them).

    Returns
    -------
    control.StateSpace named after the variables (SI units), with attributes ``state_basis``,
    ``state_projection``, ``full_state_names``, ``invariants`` and ``operating_point``.
    """
    spec = _spec(variant)
    op = _operating_point(spec, currents=currents, inputs_at=inputs_at,
                                      params=params, x=x, operating_point=operating_point,
                                      ay=ay, u=u, p=p)
    return _assemble(_linear_from_point(spec, op), spec.states, spec.inputs,
                     [v.name for v in spec.outputs], inputs, outputs, modal, remove_invariants,
                     return_invariants, spec.identifier, op)


def bilinear_terms(variant, wrt=None, *, currents=None, inputs_at=None, params=None, x=None,
                   operating_point="rest", ay=None, reduce=False):
    """``{name: N_k}`` with ``N_k = d2f/(dx du_k)`` (nx, nx) at the operating point (CasADi AD).

    ``wrt``: input or state names; with a state name ``N = dA/dx_k``. Default: the valve
    currents the circuit sees, i.e. the valve-lag states (unit A, e.g. ``I_ces_*``) where the
    variant models the lag (the commanded ``I_valve_*`` then act linearly on those states and
    have zero ``N``), else the ``I_valve_*`` inputs. Bilinear model ``dx = A x + B u + sum_k
    N_k x du_k``. ``reduce=True`` returns ``P N_k T`` in the coordinates of ``linearize(...,
    remove_invariants=True)`` (exact: the invariants do not depend on the inputs, so ``W^T N_k
    = 0``).
    """
    spec = _spec(variant)
    op = _operating_point(spec, currents=currents, inputs_at=inputs_at,
                                      params=params, x=x, operating_point=operating_point, ay=ay)
    su, sx = [v.name for v in spec.inputs], [v.name for v in spec.states]
    if wrt is None:
        wrt = [v.name for v in spec.states if v.unit == "A"] or _current_names(spec)
        if not wrt:
            raise ValueError(f"wrt = None: {spec.identifier} has no valve currents; expected "
                             f"input or state names such as {_few(su, 4)}")
    if isinstance(wrt, str):
        wrt = [wrt]
    for n in wrt:
        if n not in su and n not in sx:
            raise ValueError(f"wrt {n!r}: expected input or state names of {spec.identifier}: "
                             f"{_few(su + sx)}")
    xs, us, ps, rs, f, _ = _funs(spec)["sym"]
    Jx = ca.jacobian(f, xs)
    by_u = any(n in su for n in wrt)
    by_x = any(n not in su for n in wrt)
    H = ca.Function("bilin", [xs, us, ps],
                    [ca.jacobian(ca.vec(Jx), us) if by_u else ca.DM(0, 0),
                     ca.jacobian(ca.vec(Jx), xs) if by_x else ca.DM(0, 0)])
    Hu, Hx = (np.array(M) for M in H(op.x, op.u, op.p))
    out = {}
    for n in wrt:
        col = Hu[:, su.index(n)] if n in su else Hx[:, sx.index(n)]
        out[n] = col.reshape(spec.nx, spec.nx, order="F")
    if reduce:
        L = _linear_from_point(spec, op)
        b = invariant_basis(L["A"], L["B"], [v.nominal for v in spec.states],
                            [v.nominal for v in spec.inputs])
        out = {n: b["P"] @ N @ b["T"] for n, N in out.items()}
    return out

