"""Each parameter relation is written once and every checker evaluates that same expression.

A relation (:class:`h2plant.variables.Relation`: rod thinner than the bore, precharge below
the static pressure, ...) is checked by the model-file loader (``load_netlist``), by
:meth:`Circuit.check_params`, by the plant's ``checks`` function and by the FMU before
initialisation. For every relation of H2Poster and RefRoad (between them every kind of relation
the model has), this finds its boundary in one parameter to the last bit (two adjacent doubles,
by bisection of the Python expression) and demands that all checkers refuse the value on the
wrong side naming the relation, and accept the value on the right side -- so they agree on the
expression, its strictness included.
"""

from __future__ import annotations

import math
import re
import shutil

import numpy as np
import pytest

from h2plant import units
from h2plant.fmu.sim import FmuError, FmuInstance
from h2plant.hydraulics.netlist import load_netlist
from h2plant.modeldata import ModelDataError, model_dir
from h2plant.plant import SUSPENSIONS, variant

VARIANTS = ("H2Poster", "RefRoad")


def _local(text):
    """A relation's text with the cylinder/damper component written ``C`` (same rule)."""
    return re.sub(r"\b(cylinder|damper)\b", "C", text)


#: Relations that no single parameter moved from the defaults can break alone: the values set
#: first (``"=name"``: that parameter's default) and the parameter then moved to the boundary.
SETUP = {
    "(C.l_comp0 - C.stroke) * pi * C.bore^2 / 4 + C.dead_volume_comp > 0":
        ({"C.l_comp0": "=C.stroke"}, "C.dead_volume_comp"),
    "C.l_reb0 * pi * (C.bore^2 - C.rod_diameter^2) / 4 + C.dead_volume_reb > 0":
        ({"C.l_reb0": 0.0}, "C.dead_volume_reb"),
    "oil.vapour_pressure < ambient.p_atm": ({"oil.vapour_pressure": 5e4}, "ambient.p_atm"),
    "accumulator.p0 > oil.vapour_pressure": ({"oil.vapour_pressure": 5e4}, None),
    "reservoir.p0 > oil.vapour_pressure": ({"oil.vapour_pressure": 5e4}, None),
    # implied by the precharge relations (p_vap < p0 < p_static): it never fails alone
    "circuit.p_static > oil.vapour_pressure": ({"oil.vapour_pressure": 5e4}, "circuit.p_static"),
}
IMPLIED = {"circuit.p_static > oil.vapour_pressure"}


def _cases(name):
    """The relations of variant ``name`` not already covered by an earlier one in VARIANTS
    (the same rule on the cylinder or the damper counts once)."""
    seen = set()
    for earlier in VARIANTS[: VARIANTS.index(name)]:
        seen |= {_local(r.text) for r in variant(earlier).relations}
    return [r for r in variant(name).relations if _local(r.text) not in seen]


def _violated(relations, vals):
    return [r.text for r in relations if r.violated(vals)]


def _boundary(plant, rel):
    """``(base, name, good, bad)``: from the defaults (with the :data:`SETUP` values), one
    parameter moved to the last double where ``rel`` holds (``good``) and the next one
    (``bad``); without a setup, the parameter whose move breaks the fewest other relations."""
    spec = plant.spec
    p0 = {v.name: v.start for v in spec.params}
    rng = {v.name: (v.min, v.max) for v in spec.params}
    comp = plant.circuit.netlist.cylinders[0].component.name
    setup, moved = SETUP.get(_local(rel.text), ({}, None))

    def full(n):
        return n.replace("C.", f"{comp}.")

    base = dict(p0)
    for k, v in setup.items():
        base[full(k)] = p0[full(v[1:])] if isinstance(v, str) else v
    best = None
    for n in [full(moved)] if moved else rel.names:
        lo, hi = rng[n]
        grid = [lo, hi, *np.linspace(lo, hi, 41)]
        if lo > 0:
            grid += list(np.geomspace(lo, hi, 81))
        grid += [f * base[m] for m in rel.names for f in (0.5, 1.0, 2.0)]
        for c in grid:
            c = float(c)
            if not lo <= c <= hi or c == base[n] or not rel.violated({**base, n: c}):
                continue
            bad = _violated(plant.relations, {**base, n: c})
            score = (len(bad), n != rel.names[0], abs(c - base[n]) / max(abs(base[n]), 1e-300))
            if best is None or score < best[0]:
                best = (score, n, c)
    assert best is not None, f"{rel.text}: no value within the ranges violates it"
    _, n, bad = best
    good = base[n]
    assert not rel.violated(base)
    while True:  # bisection to adjacent doubles
        mid = 0.5 * (good + bad)
        if mid in (good, bad):
            break
        if rel.violated({**base, n: mid}):
            bad = mid
        else:
            good = mid
    assert math.nextafter(good, bad) == bad
    changed = {k: v for k, v in base.items() if v != p0[k]}
    return changed, n, good, bad


def _loader(plant, changes, tmp_path):
    """The loader's message for the model files with ``changes`` (SI values), or None."""
    net = plant.circuit.netlist
    folder = tmp_path / "hydraulics"
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(model_dir() / "hydraulics", folder)
    for name, value in changes.items():
        prefix, key = name.split(".", 1)
        if prefix == "circuit":
            file, table, dim = net.file, "circuit", "pressure"
        elif key == "stroke_design":  # the car's design stroke: the cylinder's design_static_stroke
            comp = net.cylinders[0].component
            file, table, key, dim = comp.file, comp.path, "design_static_stroke", "length"
        else:
            comp = net.components[prefix]
            file, table = comp.file, comp.path
            dim = next(s.dimension for s in comp.PARAMS if s.key == key)
        target = folder / file.resolve().relative_to((model_dir() / "hydraulics").resolve())
        text = target.read_text()
        m = re.compile(rf"^{key} = .*$", re.M).search(text, text.index(f"[{table}]\n"))
        line = (f'{key} = {{ value = {value!r}, unit = "{units.SI_UNIT[dim]}", '
                'assumed = "because test" }')
        target.write_text(text[: m.start()] + line + text[m.end():])
    try:
        load_netlist(folder / f"{SUSPENSIONS[plant.suspension]}.toml")
    except ModelDataError as err:
        return str(err)
    return None


def _check_params(plant, vals):
    c = plant.circuit
    try:
        c.check_params([vals[n] for n in c.param_names])
    except ValueError as err:
        return str(err)
    return None


def _plant_checks(plant, vals):
    spec = plant.spec
    g = np.asarray(spec.checks([vals[v.name] for v in spec.params])).ravel()
    bad = [t for t, gi in zip(spec.check_texts, g, strict=True) if not gi > 0]
    return bad[0] if bad else None


@pytest.fixture(scope="module")
def unzipped(built_fmus, tmp_path_factory):
    from fmpy import extract

    root = tmp_path_factory.mktemp("relations_fmus")
    return {n: extract(str(built_fmus[n]), str(root / n)) for n in VARIANTS}


def _fmu(unzipped, name, changes):
    inst = FmuInstance(unzipped[name], unzip_dir=unzipped[name])
    try:
        inst.initialize(values=changes)
    except FmuError as err:
        return str(err)
    finally:
        inst.free()
    return None


def _agree(plant, unzipped, changes, tmp_path):
    """Every checker on the defaults with ``changes``: all accept, or all refuse naming the
    first violated relation (in the order the plant checks them). Returns the violated ones."""
    p = {**{v.name: v.start for v in plant.spec.params}, **changes}
    violated = _violated(plant.relations, p)
    first = violated[0] if violated else None
    assert _plant_checks(plant, p) == first
    if all(n in plant.circuit.param_names for n in changes):
        msg = _check_params(plant, p)
        assert (msg is None) if first is None else f"expected {first} (" in msg, msg
    if all(n in plant.circuit.param_names or n.endswith(".stroke_design") for n in changes):
        msg = _loader(plant, changes, tmp_path)
        on_file = first and re.sub(r"\b(front|rear)\.stroke_design\b", "design_static_stroke",
                                   first)
        assert (msg is None) if first is None else f"expected {on_file} (" in msg, msg
    msg = _fmu(unzipped, plant.spec.identifier, changes)
    assert (msg is None) if first is None else f"violate the relation '{first}'" in msg, msg
    return violated


@pytest.mark.parametrize("name", VARIANTS)
def test_the_loader_the_plant_checks_and_the_fmu_agree(name, unzipped, tmp_path):
    plant = variant(name)
    cases = _cases(name)
    assert len(cases) >= 7
    failures = []
    for rel in cases:
        try:
            changes, n, good, bad = _boundary(plant, rel)
            # the right side, one double from the boundary
            ok = _agree(plant, unzipped, {**changes, n: good}, tmp_path)
            # the wrong side, the next double: refused, naming this relation
            refused = _agree(plant, unzipped, {**changes, n: bad}, tmp_path)
            if rel.text in IMPLIED:
                assert rel.text in refused and len(refused) > 1
            else:
                assert ok == [] and refused == [rel.text]
        except AssertionError as err:
            failures.append(f"{rel.text}: {err}")
    assert not failures, "\n".join(failures)
