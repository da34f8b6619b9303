"""``fitted.toml``: the parameter values a fit found, in the form every command reads with
``--params FILE``.

A TOML file whose top-level keys are FMU parameter names (quoted when they contain a dot) and
whose values are floats in SI units, under a comment header that says which fit wrote it::

    # written by h2plant identify on 2026-12-22T10:31:05
    # spec: /path/to/rig.toml; variant H2Poster (GUID ...)
    # chi2/dof = 1.0012 (160100 residuals, 4 parameters); converged
    "accumulator.V0" = 8.9245e-04        # +- 0.05 % (95 %: 8.916e-04 .. 8.933e-04)
    ...
    # held during the fit (not estimated)
    "ces.time_constant" = 0.012

Values are written with 17 significant digits, so reading the file back gives the same
floats.
"""

from __future__ import annotations

import math
from pathlib import Path

from ..modeldata import ModelDataError


def _key(name: str) -> str:
    bare = all(c.isalnum() or c in "_-" for c in name)
    return name if bare and name else '"' + name.replace("\\", "\\\\").replace('"', '\\"') + '"'


def write_fitted(path, values: dict, *, header=(), comments: dict | None = None,
                 held: dict | None = None) -> Path:
    """Write ``values`` (name -> float) and, in their own block, ``held`` (name -> float);
    ``header`` lines and per-value ``comments`` become TOML comments."""
    path = Path(path)
    lines = [f"# {h}" for h in header]
    comments = comments or {}
    for k, v in values.items():
        c = comments.get(k)
        lines.append(f"{_key(k)} = {float(v)!r}" + (f"  # {c}" if c else ""))
    if held:
        lines.append("# held during the fit (not estimated)")
        lines += [f"{_key(k)} = {float(v)!r}" for k, v in held.items()]
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)
    return path


def read_params(path) -> dict:
    """The name -> value table of a ``fitted.toml`` (ModelDataError naming the file and key
    for anything that is not a finite number)."""
    try:
        import tomllib
    except ModuleNotFoundError:  # pragma: no cover - Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--params {path}: no such file")
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ModelDataError(path, "<file>", str(exc), "valid TOML") from None
    out = {}
    for k, v in data.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ModelDataError(path, k, v, "a finite number (an FMU parameter value, SI)")
        out[k] = float(v)
    return out
