"""Finding the FMUs the way the commands do: in ``build/fmu`` of the checkout (or ``--fmu-dir``),
reused when up to date, built when missing or stale.

An FMU is up to date when its GUID is :func:`h2plant.fmu.build.expected_guid` of its variant: a
hash of the model data, the model code, ``c_src/`` and ``fmu_build/``, so that any change to
them makes the FMU stale. Scripts and examples use :func:`ensure_fmus` to get FMUs that match
the installed h2plant::

    from h2plant.fmu.find import ensure_fmus, fmu_for
    fmu = ensure_fmus(["H2Poster"])["H2Poster"]      # build/fmu/H2Poster.fmu, built if needed
    # a script's optional argument (a .fmu, or the folder holding it), else as above:
    fmu = fmu_for("H2Poster", sys.argv[1] if len(sys.argv) > 1 else None)

Light at import (the standard library); the build machinery is imported only to build or to
compute a GUID. Not part of any FMU's GUID (``h2plant.fmu.build._NOT_MODEL``).
"""

from __future__ import annotations

import zipfile
from pathlib import Path

__all__ = ["check_build", "ensure_fmus", "fmu_dir", "fmu_for", "fmu_guid", "to_build",
           "up_to_date"]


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
    :func:`h2plant.fmu.build.expected_guid`)."""
    from .build import expected_guid

    return Path(path).is_file() and fmu_guid(path) == expected_guid(variant)


def to_build(variants, folder: str | Path | None = None, *, rebuild: bool = False
             ) -> list[str]:
    """The variants whose FMU in ``folder`` (default :func:`fmu_dir`) has to be built: missing
    or stale (not :func:`up_to_date`), or all of them with ``rebuild``."""
    folder = fmu_dir(folder)
    return [v for v in variants if rebuild or not up_to_date(v, folder / f"{v}.fmu")]


def check_build(variants, folder: str | Path | None = None, *, rebuild: bool = False,
                option: str = "--fmu-dir") -> list[str]:
    """Before any work: the variants :func:`ensure_fmus` will build (:func:`to_build`) and,
    when there are any, that ``folder`` can be written (:class:`h2plant.cli.UserError`
    naming ``option``) and that the C compiler works
    (:class:`h2plant.fmu.build.CompilerError`). Both are ``ValueError``: the commands' exit
    code 2. Nothing is checked when every FMU is up to date: a read-only folder of built
    FMUs is fine."""
    todo = to_build(variants, folder, rebuild=rebuild)
    if todo:
        from ..cli import check_output_dir
        from .build import check_compiler

        check_output_dir(fmu_dir(folder), option)
        check_compiler()
    return todo


def ensure_fmus(variants, folder: str | Path | None = None, *, rebuild: bool = False,
                jobs: int | None = None, log=None, hint: str = "",
                option: str = "the FMU folder") -> dict[str, Path]:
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
    option : str
        How the messages name ``folder`` when it cannot be written (:func:`check_build`).

    Returns
    -------
    dict
        variant -> ``Path`` of its ``.fmu``.
    """
    from ..progress import status

    say = log or status
    folder = fmu_dir(folder)
    variants = list(variants)
    paths = {v: folder / f"{v}.fmu" for v in variants}
    todo = check_build(variants, folder, rebuild=rebuild, option=option)
    reused = [v for v in variants if v not in todo]
    for v in todo:
        if not rebuild and paths[v].is_file():
            say(f"{paths[v]} is stale (built from other model data or code): rebuilding it")
    if reused:
        say(f"reusing the up-to-date FMUs {', '.join(reused)} in {folder}{hint}")
    if todo:
        from .build import build_variants

        build_variants(todo, folder, jobs=jobs, log=say)
    return paths


def fmu_for(variant: str, path: str | Path | None = None, **kwargs) -> Path:
    """The FMU of ``variant`` a script was given, or the one the commands use.

    Parameters
    ----------
    variant : str
        A name of ``h2plant.plant.VARIANTS`` (what the script needs).
    path : str or Path, optional
        What the user gave: an ``.fmu`` file, a folder holding ``<variant>.fmu`` (such as
        ``build/fmu``) or an extracted FMU (a folder with ``modelDescription.xml``). None:
        :func:`ensure_fmus` in the default folder (built there if missing or stale).
    **kwargs
        Passed to :func:`ensure_fmus` when ``path`` is None.

    Returns
    -------
    Path

    Raises
    ------
    FileNotFoundError
        One line: ``path`` does not exist, or is a folder without the FMU.
    """
    if path is None:
        return ensure_fmus([variant], **kwargs)[variant]
    path = Path(path)
    expected = f"expected the {variant} FMU (h2plant build-fmu builds it into build/fmu)"
    if path.is_dir():
        if (path / f"{variant}.fmu").is_file():
            return path / f"{variant}.fmu"
        if (path / "modelDescription.xml").is_file():
            return path
        raise FileNotFoundError(f"{path}: is a folder without {variant}.fmu; {expected}, or "
                                "the folder holding it")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file; {expected}")
    return path
