"""Identification: fit the plant's uncertain parameters to measured rig data, with honest
uncertainties (``h2plant identify``; user guide: docs/identify.md).

Modules by job: the spec (:mod:`.spec`), measurement files (:mod:`.data`), the forward model's
parallel FMU runs (:mod:`.runs`), the estimator (:mod:`.estimator`), uncertainty and
identifiability (:mod:`.uncertainty`), the whole pipeline (:mod:`.driver`), outputs
(:mod:`.report`, :mod:`.figures`, :mod:`.fitted`), synthetic test programmes and
measurements (:mod:`.programme`), the command (:mod:`.cli`).
"""
