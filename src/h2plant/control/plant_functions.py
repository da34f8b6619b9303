"""The plant spec's CasADi functions and the checked input and parameter vectors that the
linearisation (:mod:`h2plant.control.linear`) and the operating points
(:mod:`h2plant.control.operating_point`) share: names, values and ranges checked with
messages that name the variable, the value and what was expected; the spec's ODE, outputs and
their Jacobians built once per spec; the Jacobians at an operating point.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np


# -- names and values ----------------------------------------------------------------
def _spec(variant):
    if isinstance(variant, str):
        from ..plant import VARIANTS

        if variant not in VARIANTS:
            raise ValueError(f"variant = {variant!r}: expected one of {', '.join(VARIANTS)}")
        return VARIANTS[variant]()
    return getattr(variant, "spec", variant)


def _few(names, n=8):
    names = list(names)
    more = f", ... ({len(names)} in all)" if len(names) > n else ""
    return ", ".join(names[:n]) + more


def _select(names_all, wanted, what):
    if wanted is None:
        return list(range(len(names_all)))
    if isinstance(wanted, str):
        wanted = [wanted]
    idx = []
    for n in wanted:
        if n not in names_all:
            raise ValueError(f"{what} {n!r}: expected one of {', '.join(names_all)}")
        idx.append(names_all.index(n))
    return idx


def _set_values(vec, vars_, values, what, ident):
    """Write ``{name: value}`` into ``vec`` after checking names, finiteness and ranges."""
    names = [v.name for v in vars_]
    for name, value in values.items():
        if name not in names:
            raise ValueError(f"{what} {name!r}: not a {what} of {ident}; expected one of "
                             f"{_few(names)}")
        v = vars_[names.index(name)]
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{what} {name} = {value!r}: expected a number in "
                             f"[{v.min:g}, {v.max:g}] {v.unit}") from None
        if not (math.isfinite(value) and v.min <= value <= v.max):
            raise ValueError(f"{what} {name} = {value!r}: expected a finite value in "
                             f"[{v.min:g}, {v.max:g}] {v.unit}")
        vec[names.index(name)] = value


def _vector(given, vars_, what, ident):
    start = np.array([v.start for v in vars_], float)
    if given is None:
        return start
    vec = np.asarray(given, float).ravel()
    if vec.size != len(vars_):
        raise ValueError(f"{what} vector of {ident}: {vec.size} values, expected {len(vars_)} "
                         f"({_few([v.name for v in vars_], 4)})")
    _set_values(vec.copy(), vars_, dict(zip([v.name for v in vars_], vec)), what, ident)
    return vec.copy()


def _current_names(spec):
    return [v.name for v in spec.inputs if v.name.startswith("I_valve")]


def _inputs_and_params(spec, currents, inputs_at, params, u, p):
    ident = spec.identifier
    u = _vector(u, spec.inputs, "input", ident)
    p = _vector(p, spec.params, "parameter", ident)
    cur = _current_names(spec)
    if currents is not None:
        if not cur:
            raise ValueError(f"currents = {currents!r}: {ident} has no valve-current inputs "
                             "(I_valve_*); expected None")
        if isinstance(currents, dict):
            bad = [k for k in currents if k not in cur]
            if bad:
                raise ValueError(f"currents: {bad[0]!r} is not a valve current of {ident}; "
                                 f"expected one of {_few(cur)}")
            cvals = dict(currents)
        else:
            try:
                c = float(currents)
            except (TypeError, ValueError):
                raise ValueError(f"currents = {currents!r}: expected a number (all valves) or a "
                                 f"dict {{name: value}} of {_few(cur, 3)}") from None
            cvals = {k: c for k in cur}
        _set_values(u, spec.inputs, cvals, "input", ident)
    if inputs_at is not None:
        _set_values(u, spec.inputs, dict(inputs_at), "input", ident)
    if params is not None:
        _set_values(p, spec.params, dict(params), "parameter", ident)
    return u, p


# -- CasADi functions, built once per spec ---------------------------------------------
_FUNS: dict[int, tuple] = {}


def _funs(spec):
    """``{name: ca.Function}`` of the spec (cached): the Jacobians in one function."""
    hit = _FUNS.get(id(spec))
    if hit is not None and hit[0] is spec:
        return hit[1]
    xs, us = ca.MX.sym("x", spec.nx), ca.MX.sym("u", spec.nu)
    ps, rs = ca.MX.sym("p", spec.np), ca.MX.sym("ref", spec.nref)
    f = spec.ode(xs, us, ps)
    y = spec.out(xs, us, ps, rs)
    funs = {
        "jac": ca.Function("lin_jac", [xs, us, ps, rs],
                           [ca.jacobian(f, xs), ca.jacobian(f, us), ca.jacobian(y, xs),
                            ca.jacobian(y, us)]),
        "f": ca.Function("lin_f", [xs, us, ps], [f]),
        "y": ca.Function("lin_y", [xs, us, ps, rs], [y]),
        "sym": (xs, us, ps, rs, f, y),
    }
    _FUNS[id(spec)] = (spec, funs)
    return funs



def _linear_from_point(spec, op):
    """``{"A", "B", "C", "D"}``: the Jacobians at the operating point ``op``; for a steady turn
    in the co-rotating frame (``A - r S``, see :mod:`h2plant.control.operating_point`)."""
    A, B, C, D = (np.array(M) for M in _funs(spec)["jac"](op.x, op.u, op.p, op.ref))
    if op.yaw_rate:
        ix = [v.name for v in spec.states]
        for a, b in (("chassis_x", "chassis_y"), ("der_chassis_x", "der_chassis_y")):
            i, j = ix.index(a), ix.index(b)
            A[i, j] += op.yaw_rate  # A - r S, S = [[0, -1], [1, 0]]
            A[j, i] -= op.yaw_rate
    return {"A": A, "B": B, "C": C, "D": D}
