"""Reading and validating the declarative model data in ``model/``.

Every number in ``model/`` is a *quantity*: an inline table with a value, a unit and where the
number comes from::

    bore = { value = 50.0, unit = "mm", source = "Tenneco Kinetic H2 brochure" }
    dead_length = { value = 12.0, unit = "mm", assumed = "because typical of a damper end cap" }

``value`` may be a number or a list of numbers (a vector, e.g. a hardpoint). The source may be
given once for a whole table with a ``source`` (or ``assumed``) key next to the quantities; a
quantity's own key overrides it. A quantity with neither is refused.

Tables of measured data live in CSV files next to the TOML file; their header names each column
with its unit in brackets: ``flow [L/min],pressure_drop [bar]``.

Whatever is wrong in a file (a missing field, an unknown field, a unit of the wrong dimension, a
negative volume, a non-monotonic table) raises :class:`ModelDataError` whose message names the
file, the field, the value found and what was expected.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:  # Python >= 3.11
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

from . import units as _units
from .resources import checkout_root, data_dir

__all__ = [
    "ModelDataError",
    "Document",
    "Section",
    "Table",
    "load_toml",
    "model_dir",
    "checkout_root",
    "resolve_model_file",
]

_MISSING = object()
_SOURCE_KEYS = ("source", "assumed")


class ModelDataError(ValueError):
    """Invalid model data. The message names file, field, value and what was expected."""

    def __init__(self, file: str | os.PathLike, field: str, value, expected: str):
        self.file = str(file)
        self.field = field
        self.value = value
        self.expected = expected
        shown = _show(value)
        super().__init__(f"{self.file}: field '{field}' = {shown}: expected {expected}")


def _show(value) -> str:
    if value is _MISSING:
        return "<missing>"
    text = repr(value)
    return text if len(text) <= 120 else text[:117] + "..."


def model_dir() -> Path:
    """The ``model/`` directory: ``$H2PLANT_MODEL_DIR`` if set, else the one of this checkout,
    else the copy installed with the package (:mod:`h2plant.resources`)."""
    env = os.environ.get("H2PLANT_MODEL_DIR")
    if env:
        return Path(env)
    d = data_dir("model")
    if d.is_dir():
        return d
    raise FileNotFoundError(
        f"cannot find the model/ directory of h2plant (looked in {d}); reinstall h2plant "
        "(pip install .) or set H2PLANT_MODEL_DIR"
    )


def resolve_model_file(name_or_path: str | os.PathLike, folder: str, suffix: str = ".toml") -> Path:
    """A model file given by name (looked up in ``model/<folder>/``) or by path."""
    text = str(name_or_path)
    path = Path(text)
    if path.suffix == suffix or os.sep in text or "/" in text:
        if not path.is_file():
            raise FileNotFoundError(f"no such model file: {path}")
        return path
    candidate = model_dir() / folder / f"{text}{suffix}"
    if not candidate.is_file():
        known = sorted(p.stem for p in (model_dir() / folder).glob(f"*{suffix}"))
        raise FileNotFoundError(
            f"no model file named {text!r} in {model_dir() / folder}; known: {', '.join(known)}"
        )
    return candidate


def load_toml(path: str | os.PathLike) -> Document:
    """Parse a TOML model file; a syntax error is reported as :class:`ModelDataError`."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ModelDataError(path, "<file>", str(exc), "valid TOML") from None
    return Document(path, data)


@dataclass(frozen=True)
class Table:
    """Columns of a CSV table in SI units, keyed by column name."""

    file: Path
    columns: dict[str, np.ndarray]
    source: str

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


class Section:
    """A TOML table, remembering its file and dotted path for error messages.

    Every accessor records the key it read; :meth:`finish` refuses the keys nobody read, so a
    misspelt field is an error rather than silently ignored.
    """

    def __init__(self, file: Path, path: str, data: dict, inherited_source: str | None = None):
        self.file = file
        self.path = path
        self.data = data
        own = _source_text(data)
        self.source = own if own is not None else inherited_source
        self._read: set[str] = set(k for k in _SOURCE_KEYS if k in data)

    # -- helpers ---------------------------------------------------------------------------
    def _field(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, value, expected: str) -> ModelDataError:
        """A :class:`ModelDataError` for field ``name`` of this section."""
        return ModelDataError(self.file, self._field(name), value, expected)

    def has(self, name: str) -> bool:
        return name in self.data

    def keys(self) -> list[str]:
        return [k for k in self.data if k not in _SOURCE_KEYS]

    def _get(self, name: str, default=_MISSING):
        self._read.add(name)
        if name not in self.data:
            if default is _MISSING:
                raise self.error(name, _MISSING, "this field to be present")
            return default
        return self.data[name]

    # -- accessors -------------------------------------------------------------------------
    def string(self, name: str, choices: Sequence[str] | None = None, default=_MISSING) -> str:
        """A string field, optionally one of ``choices``."""
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return value
        if not isinstance(value, str):
            raise self.error(name, value, "a string")
        if choices is not None and value not in choices:
            raise self.error(name, value, "one of " + ", ".join(repr(c) for c in choices))
        return value

    def strings(self, name: str, default=_MISSING) -> list[str]:
        """A list of strings."""
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return list(value)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.error(name, value, "a list of strings")
        return list(value)

    def boolean(self, name: str, default=_MISSING) -> bool:
        value = self._get(name, default)
        if not isinstance(value, bool):
            raise self.error(name, value, "true or false")
        return value

    def integer(self, name: str, minimum: int | None = None, default=_MISSING) -> int:
        value = self._get(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(name, value, "an integer")
        if minimum is not None and value < minimum:
            raise self.error(name, value, f"an integer >= {minimum}")
        return value

    def quantity(
        self,
        name: str,
        dimension: str,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        minimum: float | None = None,
        maximum: float | None = None,
        default=_MISSING,
    ) -> float:
        """A scalar quantity converted to SI.

        Parameters
        ----------
        name : field name in this section.
        dimension : one of :func:`h2plant.units.dimensions`.
        positive, nonnegative : sign constraints (checked in SI).
        minimum, maximum : inclusive bounds in SI units.
        default : SI value used when the field is absent (no default: the field is required).
        """
        raw = self._get(name, default)
        if raw is default and default is not _MISSING:
            return float(default)
        value = self._quantity_value(name, raw, dimension, scalar=True)
        _check_bounds(self, name, raw, value, dimension, positive, nonnegative, minimum, maximum)
        return value

    def vector(
        self,
        name: str,
        dimension: str,
        length: int | None = None,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        default=_MISSING,
    ) -> np.ndarray:
        """A vector quantity (``value`` is a list) converted to SI."""
        raw = self._get(name, default)
        if raw is default and default is not _MISSING:
            return np.asarray(default, dtype=float)
        value = self._quantity_value(name, raw, dimension, scalar=False)
        if length is not None and value.shape != (length,):
            raise self.error(name, raw, f"a list of {length} numbers in 'value'")
        for v in value:
            _check_bounds(self, name, raw, v, dimension, positive, nonnegative, None, None)
        return value

    def _quantity_value(self, name: str, raw, dimension: str, scalar: bool):
        unit_hint = _units.SI_UNIT[dimension]
        form = (
            f'an inline table {{ value = ..., unit = "{unit_hint}", source = "..." }} '
            f"(a {dimension.replace('_', ' ')})"
        )
        if not isinstance(raw, dict):
            raise self.error(name, raw, form)
        unknown = set(raw) - {"value", "unit", *_SOURCE_KEYS}
        if unknown:
            raise self.error(
                name, raw, f"only the keys value, unit, source/assumed (found {sorted(unknown)})"
            )
        if "value" not in raw:
            raise self.error(name, raw, "a 'value' key")
        if "unit" not in raw or not isinstance(raw["unit"], str):
            raise self.error(name, raw, f"a 'unit' string such as {unit_hint!r}")
        if _source_text(raw) is None and self.source is None:
            raise self.error(
                name,
                raw,
                "a 'source' (or 'assumed = \"because ...\"') on the quantity or its table",
            )
        number = raw["value"]
        try:
            factor = _units.to_si(1.0, raw["unit"], dimension)
        except _units.UnitError as exc:
            raise self.error(name, raw, str(exc)) from None
        if scalar:
            if isinstance(number, bool) or not isinstance(number, (int, float)):
                raise self.error(name, number, "a number in 'value'")
            if not math.isfinite(number):
                raise self.error(name, number, "a finite number")
            return float(number) * factor
        if not isinstance(number, list) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in number
        ):
            raise self.error(name, number, "a list of numbers in 'value'")
        arr = np.asarray(number, dtype=float) * factor
        if not np.all(np.isfinite(arr)):
            raise self.error(name, number, "finite numbers")
        return arr

    def section(self, name: str, default=_MISSING) -> Section:
        """A sub-table."""
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return Section(self.file, self._field(name), dict(value or {}), self.source)
        if not isinstance(value, dict):
            raise self.error(name, value, "a table")
        return Section(self.file, self._field(name), value, self.source)

    def sections(self, name: str, default=_MISSING) -> list[Section]:
        """An array of tables (``[[name]]``)."""
        value = self._get(name, default)
        if value is default and default is not _MISSING:
            return []
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise self.error(name, value, "an array of tables ([[" + name + "]])")
        return [
            Section(self.file, f"{self._field(name)}[{i}]", v, self.source)
            for i, v in enumerate(value)
        ]

    def csv_table(self, name: str, columns: dict[str, str]) -> Table:
        """A CSV table named by field ``name`` (a file name relative to this file).

        ``columns`` maps each required column name to its dimension. The header must read
        ``name [unit]`` for each column; values are converted to SI.
        """
        spec = self._get(name)
        if isinstance(spec, str):
            fname, source = spec, self.source
        elif isinstance(spec, dict) and isinstance(spec.get("file"), str):
            fname, source = spec["file"], _source_text(spec) or self.source
        else:
            raise self.error(name, spec, 'a CSV file name or { file = "...", source = "..." }')
        if source is None:
            raise self.error(name, spec, "a 'source' for the table")
        path = (self.file.parent / fname).resolve()
        if not path.is_file():
            raise self.error(name, fname, f"an existing CSV file next to {self.file.name}")
        return read_csv_table(path, columns, source)

    def finish(self, allowed_extra: Iterable[str] = ()) -> None:
        """Refuse fields that were not read (misspelt or unsupported)."""
        extra = set(self.keys()) - self._read - set(allowed_extra)
        if extra:
            key = sorted(extra)[0]
            known = sorted(self._read - set(_SOURCE_KEYS))
            raise self.error(
                key, self.data[key], "no such field here; known fields: " + ", ".join(known)
            )


class Document(Section):
    """A whole TOML model file."""

    def __init__(self, file: Path, data: dict):
        super().__init__(Path(file), "", data, None)


def _source_text(d: dict) -> str | None:
    for key in _SOURCE_KEYS:
        v = d.get(key)
        if isinstance(v, str) and v.strip():
            return v if key == "source" else f"assumed {v}"
    return None


def _check_bounds(sec, name, raw, value, dimension, positive, nonnegative, minimum, maximum):
    si = _units.SI_UNIT[dimension]
    if positive and not value > 0:
        raise sec.error(name, raw, f"a positive {dimension.replace('_', ' ')}")
    if nonnegative and not value >= 0:
        raise sec.error(name, raw, f"a non-negative {dimension.replace('_', ' ')}")
    if minimum is not None and value < minimum:
        raise sec.error(name, raw, f"a value >= {minimum:g} {si}")
    if maximum is not None and value > maximum:
        raise sec.error(name, raw, f"a value <= {maximum:g} {si}")


def read_csv_table(path: Path, columns: dict[str, str], source: str) -> Table:
    """Read a CSV table whose header is ``name [unit],...``; see :meth:`Section.csv_table`."""
    with open(path, newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise ModelDataError(path, "<header>", "", "a header line 'name [unit],...'")
    header = [h.strip() for h in rows[0]]
    parsed: dict[str, tuple[int, str]] = {}
    for i, h in enumerate(header):
        if "[" not in h or not h.endswith("]"):
            raise ModelDataError(path, f"<header column {i + 1}>", h, "'name [unit]'")
        cname, unit = h[:-1].split("[", 1)
        parsed[cname.strip()] = (i, unit.strip())
    out: dict[str, np.ndarray] = {}
    for cname, dim in columns.items():
        if cname not in parsed:
            raise ModelDataError(path, "<header>", header, f"a column named {cname!r}")
        i, unit = parsed[cname]
        try:
            factor = _units.to_si(1.0, unit, dim)
        except _units.UnitError as exc:
            raise ModelDataError(path, f"column {cname}", unit, str(exc)) from None
        values = []
        for lineno, r in enumerate(rows[1:], start=2):
            try:
                v = float(r[i])
            except (ValueError, IndexError):
                raise ModelDataError(
                    path,
                    f"column {cname}, data row {lineno - 1}",
                    r[i] if i < len(r) else "",
                    "a number",
                ) from None
            if not math.isfinite(v):
                raise ModelDataError(
                    path, f"column {cname}, data row {lineno - 1}", v, "a finite number"
                )
            values.append(v * factor)
        out[cname] = np.asarray(values)
    return Table(path, out, source)
