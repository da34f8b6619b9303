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

Values are written with 17 significant digits, so reading the file back
(:func:`h2plant.paramfile.load_params`, the one reader of such files) gives the same floats.
"""

from __future__ import annotations

from pathlib import Path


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
