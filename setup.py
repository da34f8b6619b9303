"""Package layout (everything else is in pyproject.toml).

The repository keeps model/, c_src/ and fmu_build/ at its top level; a wheel ships them as package
data under h2plant/_data/ (found at run time by h2plant.resources), so an installed h2plant builds
FMUs and runs every experiment without the checkout.
"""

from setuptools import find_packages, setup

DATA = ("model", "c_src", "fmu_build")

setup(
    packages=find_packages("src") + [f"h2plant._data.{d}" for d in DATA],
    package_dir={"": "src", **{f"h2plant._data.{d}": d for d in DATA}},
    package_data={"h2plant": ["py.typed"], **{f"h2plant._data.{d}": ["**/*"] for d in DATA}},
)
