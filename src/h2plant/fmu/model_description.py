"""``modelDescription.xml`` (FMI 2.0) from the variable table and the CasADi functions' sparsity.

ModelStructure dependencies are structural: derived from the Jacobian sparsity of the generated
CasADi functions (outputs and derivatives on states and inputs; initial unknowns on inputs and
parameters, through the initialisation solve), so they are exact and never hand-written.
"""

from __future__ import annotations

import hashlib
import math
import re
import xml.etree.ElementTree as ET

import casadi as ca

from .. import __version__
from ..plant_spec import PlantSpec
from .table import LOG_CATEGORIES, FmuVar

__all__ = ["unit_base", "dependencies", "model_description_xml", "make_guid", "spec_nz"]

# exponents over (kg, m, s, A, K, mol, cd, rad) of the SI symbols a Var unit may use
_BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
_SYMBOLS: dict[str, tuple[int, ...]] = {
    "kg": (1, 0, 0, 0, 0, 0, 0, 0),
    "m": (0, 1, 0, 0, 0, 0, 0, 0),
    "s": (0, 0, 1, 0, 0, 0, 0, 0),
    "A": (0, 0, 0, 1, 0, 0, 0, 0),
    "K": (0, 0, 0, 0, 1, 0, 0, 0),
    "mol": (0, 0, 0, 0, 0, 1, 0, 0),
    "cd": (0, 0, 0, 0, 0, 0, 1, 0),
    "rad": (0, 0, 0, 0, 0, 0, 0, 1),
    "N": (1, 1, -2, 0, 0, 0, 0, 0),
    "Pa": (1, -1, -2, 0, 0, 0, 0, 0),
    "J": (1, 2, -2, 0, 0, 0, 0, 0),
    "W": (1, 2, -3, 0, 0, 0, 0, 0),
    "Hz": (0, 0, -1, 0, 0, 0, 0, 0),
    "V": (1, 2, -3, -1, 0, 0, 0, 0),
    "1": (0,) * 8,
}
_FACTOR = re.compile(r"^([A-Za-z]+|1)(-?\d+)?$")


def unit_base(unit: str) -> dict[str, int] | None:
    """SI base-unit exponents of a unit string, or ``None`` if it is not plain SI.

    Accepts products separated by spaces, one ``/`` and parentheses in the denominator, and
    integer exponents: ``"m/s2"``, ``"N s/m"``, ``"m3/(s Pa)"``, ``"kg m2"``, ``"1"``.

    Returns
    -------
    dict or None
        ``{"kg": 1, "m": -1, "s": -2}`` for ``"Pa"``; an empty dict for ``"1"``.
    """
    text = unit.strip()
    if not text:
        return None
    num, _, den = text.partition("/")
    total = [0] * len(_BASE)
    for part, sign in ((num, 1), (den, -1)):
        part = part.strip().strip("()").strip()
        if not part:
            continue
        for tok in part.split():
            m = _FACTOR.match(tok)
            if not m or m.group(1) not in _SYMBOLS:
                return None
            power = int(m.group(2) or 1)
            for i, e in enumerate(_SYMBOLS[m.group(1)]):
                total[i] += sign * power * e
    return {b: e for b, e in zip(_BASE, total) if e}


def _rows_to_cols(sp: ca.Sparsity) -> list[list[int]]:
    """For each row of a sparsity pattern, the sorted column indices of its nonzeros."""
    rows, cols = sp.get_triplet()
    out: list[list[int]] = [[] for _ in range(sp.size1())]
    for r, c in zip(rows, cols):
        out[r].append(c)
    return [sorted(c) for c in out]


def dependencies(spec: PlantSpec) -> dict[str, list[list[int]]]:
    """Structural dependencies of outputs, derivatives and initial unknowns.

    Returns
    -------
    dict
        ``"out_x"``, ``"out_u"`` (ny lists), ``"der_x"``, ``"der_u"`` (nx lists): indices of
        the states/inputs each output/derivative depends on; ``"init_<z>_<k>"`` with
        ``z`` in ``x, y, d`` (states, outputs, derivatives at initialisation) and ``k`` in
        ``u, p``: indices of the inputs/parameters they depend on.
    """
    x = ca.MX.sym("x", spec.nx)
    u = ca.MX.sym("u", spec.nu)
    p = ca.MX.sym("p", spec.np)
    ref = ca.MX.sym("ref", spec.nref)
    xdot = ca.densify(spec.ode(x, u, p))
    y = ca.densify(spec.out(x, u, p, ref))
    x0, ref0, _ = spec.init(u, p)
    x0 = ca.densify(x0)
    y0 = ca.densify(spec.out(x0, u, p, ref0))
    d0 = ca.densify(spec.ode(x0, u, p))

    def deps(expr: ca.MX, arg: ca.MX) -> list[list[int]]:
        n = expr.numel()
        if arg.numel() == 0:
            return [[] for _ in range(n)]
        return _rows_to_cols(ca.jacobian_sparsity(expr, arg))

    out = {
        "out_x": deps(y, x),
        "out_u": deps(y, u),
        "der_x": deps(xdot, x),
        "der_u": deps(xdot, u),
    }
    for z, expr in (("x", x0), ("y", y0), ("d", d0)):
        out[f"init_{z}_u"] = deps(expr, u)
        out[f"init_{z}_p"] = deps(expr, p)
    return out


def _fmt(v: float) -> str:
    return repr(float(v))


def spec_nz(spec: PlantSpec) -> int:
    """Number of event indicators of the variant (``spec.extra["events"]``, ``(x, p) -> z``)."""
    ev = spec.extra.get("events") if isinstance(spec.extra, dict) else None
    return int(ev.size1_out(0)) if ev is not None else 0


def make_guid(*parts: str | bytes) -> str:
    """Deterministic GUID: SHA-256 of the given content, formatted ``{8-4-4-4-12}``."""
    h = hashlib.sha256()
    for part in parts:
        h.update(part.encode() if isinstance(part, str) else part)
        h.update(b"\0")
    d = h.hexdigest()
    return "{" + f"{d[0:8]}-{d[8:12]}-{d[12:16]}-{d[16:20]}-{d[20:32]}" + "}"


def model_description_xml(
    spec: PlantSpec,
    table: list[FmuVar],
    source_files: list[str],
    guid: str,
    deps: dict[str, list[list[int]]],
) -> str:
    """The text of ``modelDescription.xml``.

    Parameters
    ----------
    spec : PlantSpec
        The variant (identifier, description, default experiment in ``spec.extra``:
        ``stop_time`` [s], ``step_size`` [s]).
    table : list of FmuVar
        Its variable table.
    source_files : list of str
        C files in ``sources/`` to compile (``<SourceFiles>``).
    guid : str
        The GUID.
    deps : dict
        :func:`dependencies` of the spec.

    Returns
    -------
    str
    """
    extra = spec.extra if isinstance(spec.extra, dict) else {}
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "2.0",
        "modelName": spec.identifier,
        "guid": guid,
        "description": spec.description,
        "generationTool": f"h2plant {__version__} (CasADi {ca.__version__})",
        "variableNamingConvention": "structured",
        "numberOfEventIndicators": str(spec_nz(spec)),
    })
    common = {
        "modelIdentifier": spec.identifier,
        "needsExecutionTool": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canNotUseMemoryManagementFunctions": "true",
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
        "providesDirectionalDerivative": "true",
    }
    me = ET.SubElement(root, "ModelExchange", {**common,
                                               "completedIntegratorStepNotNeeded": "true"})
    cs = ET.SubElement(root, "CoSimulation", {
        **common,
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "true",
        "maxOutputDerivativeOrder": "0",
        "canRunAsynchronuously": "false",
    })
    for iface in (me, cs):
        sf = ET.SubElement(iface, "SourceFiles")
        for name in source_files:
            ET.SubElement(sf, "File", {"name": name})

    units = sorted({r.unit for r in table})
    ud = ET.SubElement(root, "UnitDefinitions")
    for unit in units:
        el = ET.SubElement(ud, "Unit", {"name": unit})
        base = unit_base(unit)
        if base is not None:
            ET.SubElement(el, "BaseUnit", {k: str(v) for k, v in base.items()})

    lc = ET.SubElement(root, "LogCategories")
    for name, _, desc in LOG_CATEGORIES:
        ET.SubElement(lc, "Category", {"name": name, "description": desc})

    ET.SubElement(root, "DefaultExperiment", {
        "startTime": "0.0",
        "stopTime": _fmt(extra.get("stop_time", 1.0)),
        "tolerance": _fmt(spec.rtol),
        "stepSize": _fmt(extra.get("step_size", 1e-3)),
    })

    mv = ET.SubElement(root, "ModelVariables")
    for r in table:
        attrs = {"name": r.name, "valueReference": str(r.vr), "description": r.description,
                 "causality": r.causality, "variability": r.variability}
        if r.initial:
            attrs["initial"] = r.initial
        sv = ET.SubElement(mv, "ScalarVariable", attrs)
        tattrs: dict[str, str] = {}
        if r.type == "Real":
            tattrs["unit"] = r.unit
            if r.derivative_of is not None:
                tattrs["derivative"] = str(r.derivative_of + 1)
        if r.start is not None:
            tattrs["start"] = str(int(r.start)) if r.type == "Integer" else _fmt(r.start)
        if r.kind in ("param", "solver", "input"):
            if math.isfinite(r.min):
                tattrs["min"] = str(int(r.min)) if r.type == "Integer" else _fmt(r.min)
            if math.isfinite(r.max):
                tattrs["max"] = str(int(r.max)) if r.type == "Integer" else _fmt(r.max)
        if r.nominal is not None and r.type == "Real":
            tattrs["nominal"] = _fmt(r.nominal)
        ET.SubElement(sv, r.type, tattrs)

    by_kind: dict[str, list[FmuVar]] = {}
    for r in table:
        by_kind.setdefault(r.kind, []).append(r)
    states = by_kind.get("state", [])
    inputs = by_kind.get("input", [])
    params = by_kind.get("param", [])

    def dep_list(xs: list[int], us: list[int], ps: list[int] | None = None) -> str:
        idx = [states[i].sv_index for i in xs] + [inputs[i].sv_index for i in us]
        if ps is not None:
            idx = [inputs[i].sv_index for i in us] + [params[i].sv_index for i in ps]
        return " ".join(str(i) for i in sorted(idx))

    ms = ET.SubElement(root, "ModelStructure")
    outs = ET.SubElement(ms, "Outputs")
    for r in by_kind.get("output", []):
        ET.SubElement(outs, "Unknown", {
            "index": str(r.sv_index),
            "dependencies": dep_list(deps["out_x"][r.index], deps["out_u"][r.index])})
    ders = ET.SubElement(ms, "Derivatives")
    for r in by_kind.get("derivative", []):
        ET.SubElement(ders, "Unknown", {
            "index": str(r.sv_index),
            "dependencies": dep_list(deps["der_x"][r.index], deps["der_u"][r.index])})
    inits = ET.SubElement(ms, "InitialUnknowns")
    for r in table:  # ascending index, as FMI 2.0 requires
        key = {"output": "y", "state": "x", "derivative": "d"}.get(r.kind)
        if key is None:
            continue
        ET.SubElement(inits, "Unknown", {
            "index": str(r.sv_index),
            "dependencies": dep_list([], deps[f"init_{key}_u"][r.index],
                                     deps[f"init_{key}_p"][r.index])})

    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"
