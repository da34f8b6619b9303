"""The benchmark script runs on a test model and reports every peer with its accuracy."""

from __future__ import annotations

import sys
from pathlib import Path

import fmu_models as M
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import fmu_benchmark as B  # noqa: E402


def test_input_signals():
    t = np.linspace(0.0, 1.0, 1001)
    bump = B.input_signal("bump:0.1:0.2:0.3:0.1", t)
    assert bump.max() == 0.1 and bump[t < 0.2].max() == 0.0 and bump[t > 0.5].max() == 0.0
    assert np.allclose(B.input_signal("sine:1:2:1", np.array([0.25])), 3.0)
    step = B.input_signal("step:0.3:1.6:0.5", t)
    assert step[0] == 0.3 and step[-1] == 1.6


def test_benchmark_runs_on_the_quarter_car(capsys):
    fmu = M.built_fmus()["quarter_car"].fmu
    spec = M.quarter_car_spec()
    report = B.run_benchmark(spec, t_end=0.2, fmu=fmu, rtol=1e-4,
                             inputs={"z_road": "bump:0.02:0.05:0.1:0.02"})
    B.print_report(spec, report, 1e-4)
    out = capsys.readouterr().out
    for label in ("FMU CS, time in doStep", "fmpy simulate_fmu ME (CVODE)", "solve_ivp Radau",
                  "solve_ivp BDF"):
        assert label in out
    rows = {r.method: r for r in report.rows}
    fmu_rows = [r for r in report.rows if r.method.startswith("FMU CS via")]
    assert fmu_rows and fmu_rows[0].error < 1e-2
    assert rows["fmpy simulate_fmu CS, 1 ms"].error < 1e-2
    assert all(k in report.evals for k in ("us_ode", "us_jac", "us_lu"))
