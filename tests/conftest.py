"""Shared fixtures: the four plant FMUs, built once per test session."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory):
    """``{variant: path}`` of H2Poster, H2Road, RefPoster, RefRoad built from this checkout."""
    from h2plant.fmu import build_fmus
    from h2plant.plant import VARIANTS

    folder = tmp_path_factory.mktemp("fmu")
    build_fmus([make() for make in VARIANTS.values()], folder)
    return {name: folder / f"{name}.fmu" for name in VARIANTS}
