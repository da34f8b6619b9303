"""Package layout (everything else is in pyproject.toml).

The repository keeps model/, c_src/ and fmu_build/ at its top level; a wheel ships them as package
data under h2plant/_data/ (found at run time by h2plant.resources), so an installed h2plant builds
FMUs and runs every experiment without the checkout. Each folder (and each of its subfolders) is
declared as a data-only package, the form setuptools supports without deprecation warnings.
"""

from pathlib import Path

from setuptools import find_packages, setup

HERE = Path(__file__).resolve().parent
DATA = ("model", "c_src", "fmu_build")


def _data_packages() -> dict[str, str]:
    """``{package name: folder}`` for every data folder and its subfolders."""
    out = {}
    for top in DATA:
        for d in sorted([HERE / top, *(p for p in (HERE / top).rglob("*") if p.is_dir())]):
            if "__pycache__" in d.parts:
                continue
            rel = d.relative_to(HERE).as_posix()
            out["h2plant._data." + rel.replace("/", ".")] = rel
    return out


PKGS = _data_packages()

setup(
    packages=find_packages("src") + list(PKGS),
    package_dir={"": "src", **PKGS},
    package_data={"h2plant": ["py.typed"], **{name: ["*"] for name in PKGS}},
)
