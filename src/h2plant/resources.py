"""Where h2plant's data folders are: in a source checkout, or inside an installed package.

The repository keeps ``model/`` (the declarative model data), ``c_src/`` (the generic FMI 2.0
layer in C) and ``fmu_build/`` (the FMU build recipe) at its top level. A wheel or a
``pip install .`` ships the same three folders as package data under ``h2plant/_data/`` (the
mapping is in ``setup.py``). :func:`data_dir` returns the checkout's folder when this package is
imported from a checkout's ``src/`` (editable install, ``PYTHONPATH=src``), else the installed
copy, so every caller works the same in both layouts.
"""

from __future__ import annotations

import functools
from pathlib import Path

__all__ = ["DATA_FOLDERS", "checkout_root", "data_dir", "installed_data_root", "logical_name"]

#: The data folders, by their name at the top of the repository.
DATA_FOLDERS = ("model", "c_src", "fmu_build")

_PKG = Path(__file__).resolve().parent


def checkout_root() -> Path | None:
    """The source checkout this package is imported from (the folder holding ``pyproject.toml``,
    ``model/`` and ``src/h2plant``), or None for an installed package.

    Only the checkout whose ``src/h2plant`` *is* this package counts: an installed h2plant in a
    virtual environment that happens to sit inside a checkout (``.venv/``) uses its own data.
    """
    if _PKG.parent.name != "src":
        return None
    root = _PKG.parent.parent
    if (root / "pyproject.toml").is_file() and (root / "model").is_dir():
        return root
    return None


def installed_data_root() -> Path:
    """``h2plant/_data``: where an installed package keeps its copy of the data folders."""
    return _PKG / "_data"


def data_dir(name: str) -> Path:
    """The folder ``name`` (one of :data:`DATA_FOLDERS`): the checkout's if this package runs
    from a checkout, else the installed copy. The path is returned even when it does not exist,
    so that the caller can say what it needed it for."""
    if name not in DATA_FOLDERS:
        raise ValueError(f"data folder {name!r}: expected one of {', '.join(DATA_FOLDERS)}")
    root = checkout_root()
    if root is not None:
        return root / name
    return installed_data_root() / name


def logical_name(path: str | Path) -> str:
    """A file's name as the repository spells it (``model/...``, ``c_src/...``,
    ``fmu_build/...``, ``src/h2plant/...``), whichever layout it was found in; a file outside
    them keeps its absolute path. Used for FMU GUIDs, so that a wheel and a checkout of the same
    sources give the same GUID."""
    p = Path(path).resolve()
    for name, base in _bases():
        if p.is_relative_to(base):
            return f"{name}/{p.relative_to(base).as_posix()}"
    return p.as_posix()


@functools.lru_cache(maxsize=1)
def _bases() -> tuple[tuple[str, Path], ...]:
    return (*((n, data_dir(n).resolve()) for n in DATA_FOLDERS), ("src/h2plant", _PKG))
