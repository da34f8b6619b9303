"""FMI 2.0 export: the variable table, modelDescription.xml, generated glue C and packaging.

The plant contract they consume is :class:`h2plant.plant_spec.PlantSpec`; the CasADi -> C step
is :mod:`.codegen`. ``build_fmu`` and ``build_fmus`` are imported lazily so that
``import h2plant.fmu`` (and the command line) stays light.
"""

__all__ = ["build_fmu", "build_fmus"]


def build_fmu(spec, out_dir, **kwargs):
    """Build ``<out_dir>/<identifier>.fmu``; see :func:`h2plant.fmu.build.build_fmu`."""
    from .build import build_fmu as _build_fmu

    return _build_fmu(spec, out_dir, **kwargs)


def build_fmus(specs, out_dir, **kwargs):
    """Build several variants in one parallel compile; see :func:`h2plant.fmu.build.build_fmus`."""
    from .build import build_fmus as _build_fmus

    return _build_fmus(specs, out_dir, **kwargs)
