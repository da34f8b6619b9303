"""Finding the FMUs the way the commands do: in ``build/fmu`` of the checkout (or ``--fmu-dir``),
reused when up to date, built when missing or stale.

An FMU is up to date when its GUID is :func:`h2plant.fmu.build.expected_guid` of its variant: a
hash of the model data, the model code, ``c_src/`` and ``fmu_build/``, so that any change to
them makes the FMU stale. Scripts and examples use :func:`ensure_fmus` to get FMUs that match
the installed h2plant::

    from h2plant.fmu.find import ensure_fmus
    fmu = ensure_fmus(["H2Poster"])["H2Poster"]      # build/fmu/H2Poster.fmu, built if needed

Light at import (the standard library); the build machinery is imported only to build or to
compute a GUID. Not part of any FMU's GUID (``h2plant.fmu.build._NOT_MODEL``).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

__all__ = ["ensure_fmus", "fmu_dir", "fmu_guid", "up_to_date"]


def fmu_dir(root: str | Path | None = None) -> Path:
    """Where ``h2plant build-fmu`` puts the FMUs and the commands look for them: ``root`` if
    given, else ``build/fmu`` of the source checkout, else ``build/fmu`` of the current folder
    (an installed package)."""
    from ..resources import checkout_root

    if root is not None:
        return Path(root)
    return (checkout_root() or Path.cwd()) / "build" / "fmu"


def fmu_guid(path: str | Path) -> str | None:
    """The GUID in an ``.fmu``'s modelDescription.xml (None if it cannot be read)."""
    import re

    try:
        with zipfile.ZipFile(path) as zf:
            head = zf.read("modelDescription.xml")[:4096].decode("utf-8", "replace")
    except (OSError, KeyError, zipfile.BadZipFile):
        return None
    m = re.search(r'\bguid="([^"]+)"', head)
    return m.group(1) if m else None


def up_to_date(variant: str, path: str | Path) -> bool:
    """``path`` is an FMU of ``variant`` built from the current inputs (its GUID is
    :func:`expected_guid`)."""
    from .build import expected_guid

    return Path(path).is_file() and fmu_guid(path) == expected_guid(variant)


def ensure_fmus(variants, folder: str | Path | None = None, *, rebuild: bool = False,
                jobs: int | None = None, log=None, hint: str = "") -> dict[str, Path]:
    """Paths of the variants' FMUs in ``folder`` (default :func:`fmu_dir`), as the commands
    find them: an FMU that is up to date (:func:`up_to_date`) is reused, one that is missing
    or stale (built from other model data, code or recipe) is built; ``rebuild`` builds all.

    Parameters
    ----------
    variants : iterable of str
        Names of ``h2plant.plant.VARIANTS``.
    folder : str or Path, optional
        Where the ``.fmu`` files are (created if a build is needed).
    rebuild : bool
        Build every variant even if up to date.
    jobs : int, optional
        Parallel compiler processes.
    log : callable, optional
        ``print``-like; default :func:`h2plant.progress.status` (stderr).
    hint : str
        Appended to the line naming the FMUs reused (the commands: how to rebuild them).

    Returns
    -------
    dict
        variant -> ``Path`` of its ``.fmu``.
    """
    from ..progress import status
    from .build import build_variants, expected_guid

    say = log or status
    folder = fmu_dir(folder)
    paths = {v: folder / f"{v}.fmu" for v in variants}
    todo, reused = [], []
    for v, p in paths.items():
        if rebuild or not p.is_file():
            todo.append(v)
        elif fmu_guid(p) != expected_guid(v):
            say(f"{p} is stale (built from other model data or code): rebuilding it")
            todo.append(v)
        else:
            reused.append(v)
    if reused:
        say(f"reusing the up-to-date FMUs {', '.join(reused)} in {folder}{hint}")
    if todo:
        build_variants(todo, folder, jobs=jobs, log=say)
    return paths
