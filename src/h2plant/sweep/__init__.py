"""Parameter studies on the FMUs: ``h2plant sweep SPEC.toml --out DIR``.

:mod:`.spec` reads and checks a sweep spec, :mod:`.design` turns it into design points (grid,
Latin hypercube or Saltelli/Sobol'), :mod:`.runs` is what a worker does for one run (an FMU
instantiated once per worker, reset between runs), :mod:`.kpis` the indicators of a run,
:mod:`.execute` the local process pool and the dask.distributed back end, :mod:`.store` the
resumable ``results.parquet``, :mod:`.sensitivity` the Sobol' indices and standardised
regression coefficients and :mod:`.figures` the plots.
"""
