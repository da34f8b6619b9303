"""The car's parameter catalogue: reads the parameter entries of ``model/vehicle/*.toml``.

A parameter entry is a TOML table with a ``parameter`` key; every number of it is model data::

    [front.spring_rate]
    parameter = "front.spring_rate"          # FMU parameter name
    description = "front coil spring rate (along the coilover)"
    value = 50000.0                          # or: computed = "what sets it when the car is built"
    unit = "N/m"                             # value, range and nominal are in this unit
    assumed = "because ..."                  # or source = "..."; may be given by the table above
    range = { min = 0.0, max = 1e7, assumed = "because ..." }   # refused outside; own reason
    nominal = 3e4                            # typical magnitude (> 0)
    rigs = ["road"]                          # optional: only on these rigs (default: all)
    per_grid_point = true                    # optional: one parameter per road-table point

The FMU unit is the SI unit of the entry unit's dimension (:mod:`h2plant.units`); a spelling
that belongs to several dimensions needs ``dimension = "..."``. The order of the FMU parameter
vector is :data:`SECTIONS` (file, table), and within a table the order of its entries. A bad
entry (missing unit, unknown key, value outside its range, ...) raises
:class:`~h2plant.modeldata.ModelDataError` naming file, key, value and what was expected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from .. import units
from ..modeldata import Document, ModelDataError, Section, load_toml
from ..variables import Var

__all__ = ["Entry", "Catalogue", "SECTIONS", "RIGS", "load_catalogue"]

RIGS = ("poster", "road")

#: Where the parameter entries live, in the order of the car's parameter vector.
SECTIONS = (
    ("audi_a6.toml", "environment"),
    ("audi_a6.toml", "chassis"),
    ("audi_a6.toml", "front"),
    ("audi_a6.toml", "rear"),
    ("tyre_205_60R15.toml", "structure"),
    ("tyre_205_60R15.toml", "magic_formula"),
    ("audi_a6.toml", "aero"),
    ("audi_a6.toml", "steering"),
    ("road.toml", "rig"),
    ("road.toml", "bump"),
    ("road.toml", "table"),
)

_KEYS = (
    "parameter",
    "description",
    "value",
    "computed",
    "unit",
    "dimension",
    "source",
    "assumed",
    "range",
    "nominal",
    "rigs",
    "per_grid_point",
)


@dataclass(frozen=True)
class Entry:
    """One catalogue entry, in SI units.

    ``value`` is None for a ``computed`` entry (its default is set when the car is built).
    """

    name: str
    description: str
    unit: str  # SI unit (the FMU's)
    value: float | None
    computed: str | None
    min: float
    max: float
    nominal: float
    source: str | None
    range_source: str
    rigs: tuple[str, ...]
    per_grid_point: bool
    file: Path
    field: str

    def var(self, value: float | None = None, *, name: str | None = None, x: float | None = None):
        """The parameter as a :class:`Var`; ``value`` replaces the default (computed entries
        must be given one); ``name``/``x`` for one point of a per-grid-point entry."""
        start = self.value if value is None else float(value)
        if start is None:
            raise ValueError(f"parameter {self.name} is computed ({self.computed}): give its value")
        if not self.min <= start <= self.max:
            raise ValueError(
                f"parameter {self.name} = {start:g} {self.unit}: expected a value in "
                f"[{self.min:g}, {self.max:g}] {self.unit} (its range in {self.file.name})"
            )
        text = self.description if x is None else self.description.format(x=f"{x:g}")
        return Var(name or self.name, self.unit, text, start, self.min, self.max, self.nominal)


class Catalogue:
    """The catalogue entries by parameter name, in parameter-vector order."""

    def __init__(self, entries: list[Entry]):
        self.entries = {e.name: e for e in entries}

    def __getitem__(self, name: str) -> Entry:
        try:
            return self.entries[name]
        except KeyError:
            raise KeyError(
                f"no parameter {name!r} in the vehicle catalogue; known: {', '.join(self.entries)}"
            ) from None

    def value(self, name: str) -> float:
        """Default SI value of a non-computed entry."""
        return self[name].value

    def params(self, rig: str, values: dict[str, float], grid=()) -> list[Var]:
        """The parameter vector of ``rig``. ``values`` sets computed entries and overrides
        others (by name); ``grid`` holds the x of every road-table point."""
        unknown = set(values) - set(self.entries)
        if unknown:
            raise KeyError(f"values for unknown parameters {sorted(unknown)}")
        out = []
        for e in self.entries.values():
            if rig not in e.rigs:
                continue
            if e.per_grid_point:
                out += [e.var(name=f"{e.name}[{k}]", x=x) for k, x in enumerate(grid)]
            else:
                out.append(e.var(values.get(e.name)))
        return out


def load_catalogue(folder: Path, documents: dict[str, Document] | None = None) -> Catalogue:
    """Read every parameter entry of the :data:`SECTIONS` of ``folder``.

    ``documents`` (file name -> loaded :class:`Document`) lets the caller read the build-time
    data of the same files and then refuse the fields nobody read.
    """
    documents = documents if documents is not None else {}
    entries: list[Entry] = []
    seen: dict[str, str] = {}
    for fname, table in SECTIONS:
        if fname not in documents:
            documents[fname] = load_toml(folder / fname)
        sec = documents[fname].section(table)
        for key in sec.keys():
            raw = sec.data[key]
            if not (isinstance(raw, dict) and "parameter" in raw):
                continue
            entry = read_entry(sec, key)
            if entry.name in seen:
                raise sec.error(
                    f"{key}.parameter", entry.name, f"a name not already used by {seen[entry.name]}"
                )
            seen[entry.name] = entry.field
            entries.append(entry)
    return Catalogue(entries)


def parameter_keys(sec: Section) -> list[str]:
    """Keys of the parameter entries of a table (its other keys are build-time data)."""
    return [k for k in sec.keys() if isinstance(sec.data[k], dict) and "parameter" in sec.data[k]]


def _number(e: Section, key: str, raw) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not math.isfinite(raw):
        raise e.error(key, raw, "a finite number (in the entry's unit)")
    return float(raw)


def _dimension(e: Section) -> str:
    unit = e.string("unit")
    if e.has("dimension"):
        dim = e.string("dimension", choices=units.dimensions())
        if unit not in units.accepted_units(dim):
            raise e.error("unit", unit, f"a unit of {dim}: one of {units.accepted_units(dim)}")
        return dim
    dims = [d for d in units.dimensions() if unit in units.accepted_units(d)]
    if not dims:
        raise e.error("unit", unit, "a known unit (see h2plant.units), e.g. 'm', 'N/m', 'kg m2'")
    if len(dims) > 1:
        raise e.error("unit", unit, f"a 'dimension' key too: {unit!r} is a unit of {dims}")
    return dims[0]


def read_entry(sec: Section, key: str) -> Entry:
    """One parameter entry ``sec.<key>`` (see the module docstring for its form)."""
    e = sec.section(key)
    for k in e.data:
        if k not in _KEYS:
            raise e.error(k, e.data[k], "no such key in a parameter entry; known: " + ", ".join(_KEYS))
    name = e.string("parameter")
    if not name or any(c.isspace() for c in name):
        raise e.error("parameter", name, "a parameter name without spaces")
    description = e.string("description")
    dim = _dimension(e)
    factor = units.to_si(1.0, e.data["unit"], dim)
    si = units.SI_UNIT[dim]

    computed = None
    value = None
    if e.has("computed"):
        computed = e.string("computed")
        if e.has("value"):
            raise e.error("value", e.data["value"], "no value in a computed entry")
    elif e.has("value"):
        value = _number(e, "value", e.data["value"]) * factor
        if e.source is None:
            raise e.error(
                "value",
                e.data["value"],
                "a 'source' (or 'assumed = \"because ...\"') on the entry or its table",
            )
    else:
        raise e.error("value", "<missing>", "a 'value' (or 'computed = \"...\"')")

    rng = e.section("range")
    for k in ("min", "max"):
        if not rng.has(k):
            raise rng.error(k, "<missing>", "a number (in the entry's unit)")
    lo = _number(rng, "min", rng.data["min"]) * factor
    hi = _number(rng, "max", rng.data["max"]) * factor
    range_source = rng.data.get("source") or rng.data.get("assumed")
    if not isinstance(range_source, str) or not range_source.strip():
        raise e.error("range", rng.data, "a 'source' or 'assumed = \"because ...\"' for the range")
    rng.finish(allowed_extra=("min", "max"))
    if not lo <= hi:
        raise rng.error("max", rng.data["max"], f"a maximum >= the minimum {rng.data['min']!r}")
    if value is not None and not lo <= value <= hi:
        raise e.error(
            "value",
            e.data["value"],
            f"a value in the entry's range [{rng.data['min']:g}, {rng.data['max']:g}] "
            f"{e.data['unit']}",
        )
    if not e.has("nominal"):
        raise e.error("nominal", "<missing>", "a positive typical magnitude (in the entry's unit)")
    nominal = _number(e, "nominal", e.data["nominal"]) * factor
    if not nominal > 0:
        raise e.error("nominal", e.data["nominal"], "a positive typical magnitude")
    rigs = tuple(e.strings("rigs", default=list(RIGS)))
    for r in rigs:
        if r not in RIGS:
            raise e.error("rigs", list(rigs), f"a list of rigs among {list(RIGS)}")
    per_point = e.boolean("per_grid_point", default=False)
    e.finish(allowed_extra=("value", "nominal"))
    return Entry(
        name=name,
        description=description,
        unit=si,
        value=value,
        computed=computed,
        min=lo,
        max=hi,
        nominal=nominal,
        source=e.source,
        range_source=range_source,
        rigs=rigs,
        per_grid_point=per_point,
        file=e.file,
        field=e.path,
    )
