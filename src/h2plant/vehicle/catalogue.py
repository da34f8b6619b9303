"""The car's parameter catalogue: reads the parameter (and input) entries of model/vehicle/.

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

Input entries (``inputs.toml``) have the same form with ``input`` instead of ``parameter``; a
range may be ``{ computed = "what sets it" }`` (the steering command's: the rack's end stops).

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

__all__ = ["Entry", "Catalogue", "SECTIONS", "RIGS", "load_catalogue", "load_inputs"]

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
    dimension: str  # of h2plant.units
    written_unit: str  # as in the file
    written_value: float | None  # as in the file (None: computed)
    value: float | None
    computed: str | None
    min: float
    max: float
    nominal: float
    source: str | None
    range_source: str | None
    range_computed: str | None  # a computed range: what sets it (min, max are then -inf, inf)
    rigs: tuple[str, ...]
    per_grid_point: bool
    file: Path
    field: str

    def var(self, value=None, *, name=None, fmt=None, bounds=None) -> Var:
        """The entry as a :class:`Var`; ``value`` replaces the default (computed entries must be
        given one); ``name`` and ``fmt`` (fields of the description, e.g. ``{"x": "0.5"}``) for
        one instance of a templated entry; ``bounds`` = (min, max) for a computed range."""
        start = self.value if value is None else float(value)
        if start is None:
            raise ValueError(f"{self.name} is computed ({self.computed}): give its value")
        lo, hi = (self.min, self.max) if bounds is None else (float(b) for b in bounds)
        if self.range_computed and bounds is None:
            raise ValueError(f"the range of {self.name} is computed ({self.range_computed})")
        if not lo <= start <= hi:
            raise ValueError(
                f"{self.name} = {start:g} {self.unit}: expected a value in "
                f"[{lo:g}, {hi:g}] {self.unit} (its range in {self.file.name})"
            )
        text = self.description if fmt is None else self.description.format(**fmt)
        return Var(name or self.name, self.unit, text, start, lo, hi, self.nominal)


class Catalogue:
    """The catalogue entries by parameter name, in parameter-vector order."""

    def __init__(self, entries: list[Entry], folder: Path | None = None):
        self.entries = {e.name: e for e in entries}
        self.folder = folder
        self._used: set[str] = set()

    def __getitem__(self, name: str) -> Entry:
        try:
            return self.entries[name]
        except KeyError:
            raise KeyError(
                f"no parameter {name!r} in the vehicle catalogue; known: {', '.join(self.entries)}"
            ) from None

    def expect(self, name: str, dimension: str) -> Entry:
        """The entry ``name``, refused unless its unit is one of ``dimension`` (the quantity
        the model uses it as)."""
        if name not in self.entries:
            raise ModelDataError(
                self.folder,
                name,
                "<missing>",
                f"a parameter entry (a table with parameter = {name!r}) in one of "
                + ", ".join(sorted({f for f, _ in SECTIONS})),
            )
        e = self[name]
        self._used.add(name)
        if e.dimension != dimension:
            raise ModelDataError(
                e.file,
                f"{e.field}.unit",
                e.written_unit,
                f"a unit of {dimension.replace('_', ' ')} ({name} is used as one), e.g. "
                f"{units.SI_UNIT[dimension]!r}",
            )
        return e

    def value(self, name: str, dimension: str) -> float:
        """Default SI value of the non-computed entry ``name``, a ``dimension``."""
        e = self.expect(name, dimension)
        if e.value is None:
            raise ModelDataError(e.file, e.field, e.computed, "a 'value' (it is used as data)")
        return e.value

    def check_relations(self, relations) -> None:
        """Refuse default values that violate one of ``relations``
        (:class:`h2plant.variables.Relation`), blaming the relation's first parameter."""
        for rel in relations:
            values = {n: self[n].value for n in rel.names}
            if rel.violated(values):
                e = self[rel.names[0]]
                raise ModelDataError(
                    e.file, f"{e.field}.value", e.written_value, rel.expected(values)
                )

    def finish(self) -> None:
        """Refuse entries the model did not ask for (:meth:`expect`): a misspelt or unknown
        parameter name."""
        for name, e in self.entries.items():
            if name not in self._used:
                raise ModelDataError(
                    e.file,
                    f"{e.field}.parameter",
                    name,
                    "a parameter of the car model; known: " + ", ".join(sorted(self._used)),
                )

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
                out += [
                    e.var(name=f"{e.name}[{k}]", fmt={"x": f"{x:g}"}) for k, x in enumerate(grid)
                ]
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
    return Catalogue(entries, folder)


INPUTS_FILE = "inputs.toml"


def load_inputs(folder: Path) -> tuple[Document, list[Entry]]:
    """The input entries of ``inputs.toml``, in input-vector order (each top-level table one
    entry, named by its ``input`` key; ``{c}`` in the name stands for each corner)."""
    doc = load_toml(folder / INPUTS_FILE)
    entries = [read_entry(doc, key, kind="input") for key in doc.keys()]
    return doc, entries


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


def read_entry(sec: Section, key: str, kind: str = "parameter") -> Entry:
    """One ``kind`` entry (``"parameter"`` or ``"input"``, the key that names it) ``sec.<key>``
    (see the module docstring for its form)."""
    e = sec.section(key)
    known = (kind,) + _KEYS[1:]
    for k in e.data:
        if k not in known:
            raise e.error(
                k,
                e.data[k],
                f"no such key in a{'n' * (kind == 'input')} {kind} entry; "
                "known: " + ", ".join(known),
            )
    name = e.string(kind)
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
    range_source = range_computed = None
    if rng.has("computed"):
        range_computed = rng.string("computed")
        rng.finish()
        lo, hi = -math.inf, math.inf
    else:
        for k in ("min", "max"):
            if not rng.has(k):
                raise rng.error(k, "<missing>", "a number (in the entry's unit)")
        lo = _number(rng, "min", rng.data["min"]) * factor
        hi = _number(rng, "max", rng.data["max"]) * factor
        range_source = rng.data.get("source") or rng.data.get("assumed")
        if not isinstance(range_source, str) or not range_source.strip():
            raise e.error(
                "range", rng.data, "a 'source' or 'assumed = \"because ...\"' for the range"
            )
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
        dimension=dim,
        written_unit=e.data["unit"],
        written_value=e.data.get("value"),
        value=value,
        computed=computed,
        min=lo,
        max=hi,
        nominal=nominal,
        source=e.source,
        range_source=range_source,
        range_computed=range_computed,
        rigs=rigs,
        per_grid_point=per_point,
        file=e.file,
        field=e.path,
    )
