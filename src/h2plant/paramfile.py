"""``--params FILE``: FMU parameter values from a TOML file, for ``scenario``, ``paper``,
``sweep`` and ``control`` (and what ``h2plant identify`` writes as ``fitted.toml``).

The file holds top-level keys = FMU parameter names (quoted when dotted), values = numbers in
SI units, as in the FMUs' modelDescription::

    # fitted on the 4-poster rig, 2026-12-20
    "accumulator.V0" = 6.1e-4        # m3
    "circuit.p_static" = 2.1e6       # Pa
    "front.spring_rate" = 31500.0    # N/m
    rtol = 1e-5                      # solver parameters too

(an unquoted dotted key, ``accumulator.V0 = 6.1e-4``, is a TOML table; it is read as the same
name.) The values are start values set before ``fmi2ExitInitializationMode``, so the car
starts in equilibrium with them. They are checked against the variants that will run, before
anything runs: a name that no variant in use has as a parameter, a value that is not a finite
number, an Integer parameter given a fraction, or a value outside the parameter's range in the
modelDescription is refused in one line naming the file, the key, the value and what was
expected; so is a name given twice (a quoted ``"accumulator.V0"`` beside a table's ``V0``). A
name that only some variants have (the Kinetic H2 circuit's parameters are not in the reference
cars) applies where it exists. ``scenario`` and ``paper`` then initialise each variant once
with every set of start values its runs will use
(:func:`h2plant.scenarios.runner.check_runs`): values the FMU refuses together
(``accumulator.p0`` above ``circuit.p_static``) are a usage error before any run.

What a run sets itself wins over the file: a case's currents or bar rates (``Ref_noARB`` sets
``front.arb_rate`` = 0), an experiment's road, a sweep's design point. :meth:`ParamSet.merged`
says which file values a run overrides, once each.

For a command: :func:`add_argument` adds ``--params FILE``; :func:`from_args` loads and checks
it against the variants the command runs (FMUs that are up to date in the FMU folder, or the
variants' variable tables when they are still to be built) and returns a :class:`ParamSet`
(empty without ``--params``); :meth:`ParamSet.for_variant` gives each variant's start values,
:meth:`ParamSet.merged` those under a run's own, :func:`note_overrides` the stderr lines naming
the file values runs replace, and :meth:`ParamSet.header` the line a summary opens with (with
the same notes).
"""

from __future__ import annotations

import difflib
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["ParamInfo", "ParamSet", "add_argument", "check_params", "from_args",
           "load_params", "note_overrides", "parameter_tables", "replacements", "show"]


@dataclass(frozen=True)
class ParamInfo:
    """One FMU parameter as the modelDescription declares it."""

    name: str
    type: str  # "Real" or "Integer"
    unit: str
    min: float  # -inf when unbounded
    max: float  # inf when unbounded


#: Relative slack at the bounds of a declared range: the FMU's (``H2_RANGE_RTOL`` in
#: ``c_src/fmi2_functions.c``), so that nothing the FMU accepts is refused here.
RANGE_RTOL = 1e-12


def in_range(value: float, lo: float, hi: float) -> bool:
    """``value`` lies in ``[lo, hi]`` as the FMU's setters judge it."""
    return lo - RANGE_RTOL * abs(lo) <= value <= hi + RANGE_RTOL * abs(hi)


def show(x: float) -> str:
    """A number as it is typed: the shortest text that reads back to it, in plain or in
    exponent form, plain when both are as short (``0.7``, ``5``, ``12000``, ``6e-4``,
    ``2.5e6``, ``1e12``), never ``0.69999999999999996`` or ``1000000000000.0``."""
    x = float(x)
    if not math.isfinite(x):
        return repr(x)
    plain = repr(x)
    if "e" in plain or x.is_integer():
        plain = f"{x:f}" if abs(x) < 1e16 else plain  # 1e-05 -> 0.000010, 1e12 -> 1e12.0
        if "." in plain:
            plain = plain.rstrip("0").removesuffix(".")
        if float(plain) != x:  # more digits than %f shows
            plain = repr(x)
    expo = plain
    for digits in range(17):
        mant, _, e = f"{x:.{digits}e}".partition("e")
        if float(f"{mant}e{e}") == x:
            if "." in mant:
                mant = mant.rstrip("0").removesuffix(".")
            expo = f"{mant}e{int(e)}"
            break
    return expo if len(expo) < len(plain) else plain


def outside_range(name: str, value: float, lo: float, hi: float, unit: str = "") -> str:
    """``"road.bump_height = 0.7 m is outside its range: expected a value in [-0.5, 0.5] m"``
    (the FMU's own wording, the value as typed)."""
    u = f" {unit}" if unit and unit != "1" else ""
    return (f"{name} = {show(value)}{u} is outside its range: expected a value in "
            f"[{lo:g}, {hi:g}]{u}")


class _AsTyped(float):
    """A number that an error message shows as typed (:func:`show`)."""

    def __repr__(self) -> str:
        return show(self)


def _error(file, key: str, value, expected: str):
    from .modeldata import ModelDataError

    if isinstance(value, (int, float)) and not isinstance(value, bool):
        value = _AsTyped(value)
    return ModelDataError(file, key, value, expected)


def _flatten(data: dict, prefix: str = "") -> list[tuple[str, object]]:
    out = []
    for k, v in data.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _flatten(v, name + ".")
        else:
            out.append((name, v))
    return out


def named_sets() -> list[str]:
    """The named parameter sets shipped in ``model/parameter_sets/`` (``--params NAME``)."""
    from .modeldata import model_dir

    folder = model_dir() / "parameter_sets"
    return sorted(p.stem for p in folder.glob("*.toml")) if folder.is_dir() else []


def resolve(path: str | os.PathLike) -> Path:
    """``path``, or the shipped set ``model/parameter_sets/<path>.toml`` when ``path`` is a
    bare name (no folder, no suffix) that is not a file here: ``--params assumed_2026_12``."""
    from .modeldata import model_dir

    path = Path(path)
    if not path.exists() and path.suffix == "" and path.parent == Path("."):
        named = model_dir() / "parameter_sets" / f"{path.name}.toml"
        if named.is_file():
            return named
    return path


def load_params(path: str | os.PathLike) -> dict[str, float]:
    """The parameter values of a params file, by FMU parameter name.

    Parameters
    ----------
    path : str or PathLike
        A TOML file of ``"name" = value`` lines (module docstring).

    Returns
    -------
    dict of str to float
        In the file's order.

    Raises
    ------
    FileNotFoundError
        No such file.
    h2plant.modeldata.ModelDataError
        (a ``ValueError``) Not UTF-8, not TOML, no parameter, a parameter given twice (a
        quoted ``"accumulator.V0"`` and a table's ``V0``), a value that is not a finite
        number; the message names the file, the key, the value and what was expected.
    """
    from .modeldata import load_toml

    path = resolve(path)
    if path.is_dir():
        raise FileNotFoundError(f"--params {path}: is a folder; expected a TOML file of "
                                "FMU parameter values")
    if not path.is_file():
        sets = ", ".join(named_sets())
        raise FileNotFoundError(f"--params {path}: no such file; expected a TOML file of "
                                "FMU parameter values" + (f" or a shipped set ({sets})"
                                                          if sets else ""))
    try:
        doc = load_toml(path)  # a syntax error names the file and the line
    except UnicodeDecodeError as exc:
        raise _error(path, "<file>", f"byte 0x{exc.object[exc.start]:02x} at offset "
                     f"{exc.start}", "a UTF-8 text file (TOML)") from None
    items = _flatten(doc.data)
    if not items:
        raise _error(path, "<file>", {}, "at least one line \"<FMU parameter>\" = <value>")
    out: dict[str, float] = {}
    for name, v in items:
        if name in out:  # TOML allows "a.b" = 1 beside a.b = 2 (a table): two keys, one name
            raise _error(path, name, v, f"each parameter once: {name} is given twice, as a "
                         f"quoted key \"{name}\" and as a dotted key or a table")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _error(path, name, v, "a number in SI units (the FMU parameter's start "
                         "value)")
        if not math.isfinite(v):
            raise _error(path, name, v, "a finite number")
        out[name] = float(v)
    return out


def _md_tables(path) -> dict[str, ParamInfo]:
    from fmpy import read_model_description

    md = read_model_description(str(path))
    out = {}
    for x in md.modelVariables:
        if x.causality != "parameter":
            continue
        lo = float(x.min) if x.min is not None else -math.inf
        hi = float(x.max) if x.max is not None else math.inf
        out[x.name] = ParamInfo(x.name, x.type, getattr(x, "unit", None) or "", lo, hi)
    return out


def _spec_table(variant: str) -> dict[str, ParamInfo]:
    from .fmu.table import variable_table
    from .plant import VARIANTS

    return {r.name: ParamInfo(r.name, r.type, r.unit, r.min, r.max)
            for r in variable_table(VARIANTS[variant]()) if r.causality == "parameter"}


def parameter_tables(variants, folder=None) -> dict[str, dict[str, ParamInfo]]:
    """The parameters of each variant: from its FMU in ``folder`` (default
    :func:`h2plant.fmu.find.fmu_dir`) when that is up to date (milliseconds), else from the
    variant's variable table (the CasADi model, a few seconds, cached for the build that
    follows)."""
    from .fmu.find import fmu_dir, up_to_date

    folder = fmu_dir(folder)
    out = {}
    for v in variants:
        path = folder / f"{v}.fmu"
        out[v] = _md_tables(path) if up_to_date(v, path) else _spec_table(v)
    return out


@dataclass(frozen=True)
class ParamSet:
    """Checked parameter values of a params file (empty: no ``--params``).

    Attributes
    ----------
    file : Path or None
        The params file.
    values : dict
        name -> value [SI].
    where : dict
        name -> the variants in use that have it.
    variants : tuple
        The variants in use (that the file was checked against); empty: those of ``where``.
    """

    file: Path | None = None
    values: dict = field(default_factory=dict)
    where: dict = field(default_factory=dict)
    variants: tuple = ()

    def __bool__(self) -> bool:
        return bool(self.values)

    def for_variant(self, variant: str) -> dict[str, float]:
        """The values that apply to ``variant`` (its parameters among the file's)."""
        return {k: v for k, v in self.values.items() if variant in self.where.get(k, ())}

    def merged(self, variant: str, start: dict, by: str = "the run",
               notes: dict | None = None) -> dict[str, float]:
        """``{**file values for variant, **start}``: what the run sets itself wins. A file
        value that ``start`` overrides is recorded in ``notes`` (``{(name, by): value}``)."""
        own = self.for_variant(variant)
        if notes is not None:
            for k in own.keys() & start.keys():
                if start[k] != own[k]:
                    notes.setdefault((k, by), start[k])
        return {**own, **start}

    def in_use(self) -> tuple:
        """The variants the runs use (:attr:`variants`, else every variant of :attr:`where`)."""
        return self.variants or tuple(sorted({v for w in self.where.values() for v in w}))

    def header(self, notes: dict | None = None) -> str:
        """One line for a summary: which file, which values (empty without a file); beside a
        value that runs replace with their own (``notes``, :meth:`merged`), by what; and the
        names that only some of the variants in use have, with those variants."""
        if not self:
            return ""
        replaced = replacements(notes or {})
        vals = ", ".join(f"`{k}` = {show(v)}"
                         + (f" (not used: replaced by {replaced[k]})" if k in replaced else "")
                         for k, v in self.values.items())
        use = self.in_use()
        partial: dict[tuple, list[str]] = {}
        for k, w in self.where.items():
            have = tuple(v for v in use if v in w)
            if len(have) < len(use):
                partial.setdefault(have, []).append(k)
        tail = "".join(
            f"; {', '.join(f'`{k}`' for k in names)} "
            f"{'is' if len(names) == 1 else 'are'} set only in {', '.join(have)} (the other "
            f"variants in use lack {'it' if len(names) == 1 else 'them'})"
            for have, names in partial.items())
        return (f"FMU parameters from `{self.file}` (start values set before initialisation; "
                f"the model's defaults otherwise): {vals}{tail}.")


def replacements(notes: dict) -> dict[str, str]:
    """``{name: "the value of experiment bump (0.1), ..."}`` from the notes of
    :meth:`ParamSet.merged` (``{(name, by): value}``; a value None: ``by`` replaces it with
    values of its own, e.g. a sweep's design points)."""
    out: dict[str, list[str]] = {}
    for (name, by), value in notes.items():
        out.setdefault(name, []).append(by if value is None else
                                        f"the value of {by} ({show(value)})")
    return {k: ", ".join(v) for k, v in out.items()}


def check_params(path, values: dict[str, float], tables: dict[str, dict[str, ParamInfo]]
                 ) -> ParamSet:
    """Check ``values`` (of the file ``path``) against the parameters of the variants in use.

    Parameters
    ----------
    path : str or Path
        The params file (for the messages).
    values : dict
        :func:`load_params`'s result.
    tables : dict
        variant -> {name: :class:`ParamInfo`} (:func:`parameter_tables`).

    Returns
    -------
    ParamSet

    Raises
    ------
    h2plant.modeldata.ModelDataError
        A name no variant in use has as a parameter (with the closest names), an Integer
        parameter given a fraction, a value outside the declared range (the first variant's
        range that refuses it is named).
    """
    path = Path(path)
    where: dict[str, tuple[str, ...]] = {}
    for name, value in values.items():
        have = [v for v, t in tables.items() if name in t]
        if not have:
            every = sorted({n for t in tables.values() for n in t})
            close = difflib.get_close_matches(name, every, n=4, cutoff=0.6)
            hint = f" (similar: {', '.join(close)})" if close else ""
            first = next(iter(tables), "H2Poster")
            raise _error(path, name, value,
                         f"a parameter of {', '.join(tables)}{hint}; `h2plant sweep "
                         f"--list-parameters {first}` lists them")
        for v in have:
            p = tables[v][name]
            if p.type == "Integer" and not float(value).is_integer():
                raise _error(path, name, value, f"an integer: {name} is an Integer parameter "
                             f"of {v}")
            if not in_range(value, p.min, p.max):
                unit = f" {p.unit}" if p.unit and p.unit != "1" else ""
                raise _error(path, name, value, f"a value in the range of {name} in {v}: "
                             f"[{p.min:g}, {p.max:g}]{unit}")
        where[name] = tuple(have)
    return ParamSet(path, dict(values), where, tuple(tables))


# -- the option of the commands --------------------------------------------------------------

HELP = ("FMU parameter values from a TOML file: top-level \"<parameter>\" = <value> lines in "
        "SI units (quoted when dotted, e.g. \"accumulator.V0\" = 6e-4), set as start values "
        "before initialisation, where the variant has the parameter; what a case, an "
        "experiment or a design point sets itself wins. Checked before anything runs "
        "(`h2plant sweep --list-parameters VARIANT` lists the names and ranges). FILE may "
        "also name a set shipped in model/parameter_sets/, e.g. assumed_2026_12 (the data "
        "before the calibration)")


def add_argument(parser) -> None:
    """Add ``--params FILE`` to an argparse parser (``args.params``: a Path or None)."""
    parser.add_argument("--params", type=Path, default=None, metavar="FILE", help=HELP)


def from_args(args, variants, folder=None) -> ParamSet:
    """Load and check ``args.params`` (if given) against ``variants``, whose FMUs are (or will
    be built) in ``folder``; an empty :class:`ParamSet` without ``--params``. Errors are
    ``ValueError`` / ``FileNotFoundError``: the commands' exit code 2."""
    path = getattr(args, "params", None)
    if path is None:
        return ParamSet()
    path = resolve(path)
    values = load_params(path)
    return check_params(path, values, parameter_tables(list(variants), folder))


def note_overrides(params: ParamSet, notes: dict, stream=None) -> None:
    """One stderr line per file value that runs replace with their own (``notes`` from
    :meth:`ParamSet.merged`; the summary's :meth:`ParamSet.header` says the same)."""
    from .progress import status

    for name, who in replacements(notes).items():
        status(f"--params {params.file}: {name} = {show(params.values[name])} is replaced "
               f"by {who}", stream)
