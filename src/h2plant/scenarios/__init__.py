"""The paper's experiments (and others) as data, driven through fmpy on the built FMUs.

``model/scenarios/*.toml`` -> :func:`spec.load_scenario`; :func:`runner.run_scenario` runs the
cases in parallel and writes ``DIR/<experiment>/<case>.csv``; :mod:`figures` draws them like
the paper; :mod:`analysis` measures the numbers behind the paper's claims.
"""
