"""The per-variant C glue: the constant ``h2fmu_model`` that the generic layer in ``c_src`` reads.

Written from the variable table (:mod:`h2plant.fmu.table`) only, like ``modelDescription.xml``,
so value references, kinds, ranges and start values agree by construction. Solver parameters
and log categories are referred to by their C enumerators, and their counts are checked when
the glue compiles, so a parameter added on one side only is a compile error.
"""

from __future__ import annotations

import math

from .. import __version__
from ..plant_spec import PlantSpec
from .model_description import spec_nz
from .table import LOG_CATEGORIES, PRESET_NAMES, SOLVER_PARAMS, FmuVar, solver_presets

__all__ = ["model_c", "spec_ninv", "spec_ninv_w"]


def _method_count() -> int:
    """Number of values of the ``solver`` parameter (0 ... max), for the check against
    ``ROS_METHOD_COUNT`` in ``c_src/rosenbrock.h``."""
    row = next(sp for sp in SOLVER_PARAMS if sp.c_enum == "H2_SP_METHOD")
    return int(row.max) + 1


def spec_npd(spec: PlantSpec) -> int:
    """Size of the right-hand side's parameter part ``pd`` (h2plant.fmu.codegen.par)."""
    from .codegen import plant_functions

    return int(plant_functions(spec)["par"].sparsity_out(0).numel())


def spec_ninv(spec: PlantSpec) -> int:
    """Number of invariants (``spec.extra["invariants"]``) of a variant; 0 without."""
    f = spec.extra.get("invariants") if isinstance(spec.extra, dict) else None
    return 0 if f is None else int(f.sparsity_out(0).numel())


def spec_ninv_w(spec: PlantSpec) -> int:
    """Size of ``spec.extra["invariant_geometry"]``'s result; 0 without invariants."""
    f = spec.extra.get("invariant_geometry") if isinstance(spec.extra, dict) else None
    if f is None or spec_ninv(spec) == 0:
        return 0
    return int(f.sparsity_out(0).numel())

_KIND = {
    "time": "H2_KIND_TIME",
    "param": "H2_KIND_PARAM",
    "solver": "H2_KIND_SOLVER",
    "input": "H2_KIND_INPUT",
    "output": "H2_KIND_OUTPUT",
    "state": "H2_KIND_STATE",
    "derivative": "H2_KIND_DERIVATIVE",
}


def _c_double(v: float | None) -> str:
    if v is None:
        return "0.0"
    if math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    if math.isnan(v):
        raise ValueError("NaN in the variable table")
    text = repr(float(v))
    return text if any(c in text for c in ".e") else text + ".0"


def _c_string(s: str) -> str:
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def model_c(
    spec: PlantSpec,
    table: list[FmuVar],
    guid: str,
    casadi_header,
    names: dict[str, str],
    default_step: float,
    npd: int | None = None,
) -> str:
    """C source of ``<identifier>_model.c``.

    Parameters
    ----------
    spec : PlantSpec
        The variant.
    table : list of FmuVar
        Its variable table (:func:`h2plant.fmu.table.variable_table`).
    guid : str
        The FMU's GUID, checked by ``fmi2Instantiate``.
    casadi_header : str or list of str
        File name(s) of the CasADi-generated header(s).
    names : dict
        Generated C function names by ``h2plant.fmu.codegen.FUNCTION_KEYS`` (``"ode_pd"``,
        ``"par"``, ``"jac"``, ``"out"``, ``"init"``, ``"dirder"``, ``"checks"``, ``"events"``,
        ``"inv_w"``, ``"inv"``).
    default_step : float
        DefaultExperiment stepSize [s].
    npd : int, optional
        Size of the right-hand side's parameter part (``GeneratedCode.npd``); default: built
        from the spec (:func:`spec_npd`).

    Returns
    -------
    str
    """
    headers = [casadi_header] if isinstance(casadi_header, str) else list(casadi_header)
    includes = "\n".join(f'#include "{h}"' for h in headers)
    npd = int(spec_npd(spec) if npd is None else npd)
    rows = []
    for r in table:
        enforced = r.kind in ("param", "solver", "input")
        lo = r.min if enforced else -math.inf
        hi = r.max if enforced else math.inf
        rows.append(
            f"    /* {r.vr:4d} */ {{{_c_string(r.name)}, {_c_string(r.unit)}, {_KIND[r.kind]}, "
            f"H2_TYPE_{r.type.upper()}, {r.c_index}, {_c_double(r.start)}, {_c_double(lo)}, "
            f"{_c_double(hi)}}},"
        )
    nominals = ", ".join(_c_double(v.nominal) for v in spec.states)
    minima = ", ".join(_c_double(v.min) for v in spec.states)
    p_index = {v.name: i for i, v in enumerate(spec.params)}
    floor_param, floor_offset = [], []
    for v in spec.states:
        if v.solver_floor is None:
            floor_param.append("-1")
            floor_offset.append("0.0")
            continue
        name, offset = v.solver_floor
        if name not in p_index:
            raise ValueError(f"{spec.identifier}: state {v.name}: solver_floor names parameter "
                             f"{name!r}, which the plant does not have")
        floor_param.append(str(p_index[name]))
        floor_offset.append(_c_double(offset))
    cats = "\n".join(f"    [{c}] = {_c_string(n)}," for n, c, _ in LOG_CATEGORIES)
    presets = solver_presets(spec)
    preset_rows = []
    for k, pre in enumerate(presets):
        vals = pre.get("values", {}) if pre else {}
        cells = [_c_double(vals[sp.name]) if sp.name in vals else "NAN" for sp in SOLVER_PARAMS]
        preset_rows.append(f"    /* {k} {PRESET_NAMES[k]} */ {', '.join(cells)},")
    texts = ",\n".join(f"    {_c_string(t)}" for t in spec.check_texts) or "    0"

    def fn(key: str) -> str:
        n = names[key]
        return (
            f"    {{{_c_string(n)}, {n}, {n}_work, {n}_sparsity_in, {n}_sparsity_out, {n}_n_in, "
            f"{n}_n_out, {n}_checkout, {n}_release, {n}_incref, {n}_decref}},"
        )

    return f"""/*
 * {spec.identifier}_model.c - constant model data of variant {spec.identifier}.
 * Generated by h2plant {__version__} (h2plant.fmu.glue) from the variable table; do not edit.
 * {spec.description}
 */
#include <math.h>

#include "h2fmu_model.h"
#include "rosenbrock.h"
{includes}

/* The generic layer and this table must agree on the solver parameters, the range of the
   integration method and the log categories. */
typedef char h2fmu_check_solver_params[(H2_SP_COUNT == {len(SOLVER_PARAMS)}) ? 1 : -1];
typedef char h2fmu_check_solver_methods[(ROS_METHOD_COUNT == {_method_count()}) ? 1 : -1];
typedef char h2fmu_check_log_categories[(H2_LOG_COUNT == {len(LOG_CATEGORIES)}) ? 1 : -1];

/* value reference = row; name, unit, kind, type, index, start, min, max */
static const H2VarInfo vars[{len(table)}] = {{
{chr(10).join(rows)}
}};

/* nominal value of each state (nx = {spec.nx}) */
static const double x_nominal[{max(spec.nx, 1)}] = {{{nominals or "1.0"}}};

/* physical lower bound of each state (-INFINITY: unbounded); the Co-Simulation solver rejects
   a step that ends below one */
static const double x_min[{max(spec.nx, 1)}] = {{{minima or "-INFINITY"}}};

/* parameter-dependent lower bounds: x_i >= p[x_floor_param[i]] + x_floor_offset[i] as well
   (-1: none) */
static const int x_floor_param[{max(spec.nx, 1)}] = {{{", ".join(floor_param) or "-1"}}};
static const double x_floor_offset[{max(spec.nx, 1)}] = {{{", ".join(floor_offset) or "0.0"}}};

/* solver presets (solver_preset = row): the value of each solver parameter (H2SolverParam
   order), NAN where the preset keeps the parameter's own value */
static const double presets[{len(presets)} * H2_SP_COUNT] = {{
{chr(10).join(preset_rows)}
}};

static const char *const log_categories[H2_LOG_COUNT] = {{
{cats}
}};

/* what each result g_i of the checks function states (g_i > 0 must hold) */
static const char *const check_texts[{max(len(spec.check_texts), 1)}] = {{
{texts}
}};

const H2Model h2fmu_model = {{
    {_c_string(spec.identifier)},
    {_c_string(guid)},
    {spec.nx}, /* nx */
    {spec.nu}, /* nu */
    {spec.np}, /* np */
    {spec.ny}, /* ny */
    {spec.nref}, /* nref */
    {len(table)}, /* nvars */
    vars,
    x_nominal,
    x_min,
    x_floor_param,
    x_floor_offset,
    log_categories,
    {len(presets)}, /* npresets */
    presets,
    {_c_double(spec.init_tol)}, /* init_tol */
    {_c_double(default_step)}, /* default_step [s] */
{fn("ode_pd")}
    {npd}, /* npd: size of the right-hand side's parameter part */
{fn("par")}
{fn("jac")}
{fn("out")}
{fn("init")}
{fn("dirder")}
    {len(spec.check_texts)}, /* nchecks */
    check_texts,
{fn("checks")}
    {spec_nz(spec)}, /* nz: event indicators */
{fn("events")}
    {spec_ninv(spec)}, /* ninv: invariants projected by the Co-Simulation solver */
    {spec_ninv_w(spec)}, /* ninv_w: size of what they take from the other states */
{fn("inv_w")}
{fn("inv")}
{fn("inv_g")}
}};
"""
