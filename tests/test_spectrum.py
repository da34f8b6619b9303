"""benchmarks/spectrum.py: the eigenvalues it reports are those of the plant's Jacobian."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import accuracy as A  # noqa: E402
import spectrum as S  # noqa: E402


def test_spectrum_matches_a_finite_difference_jacobian(built_fmus):
    """At the start of the 1 Hz wrap (static equilibrium) and 0.1 s into it, the largest |lambda|
    and the most negative real part of the AD Jacobian equal those of a central-difference
    Jacobian of the same ODE (an independent derivative) to 1e-4, and the equilibrium's largest
    oscillatory mode is the lightly damped line/chamber mode (150-300 Hz)."""
    import casadi as ca

    from h2plant.variables import nominals

    case = A.cases()["wrap_1Hz"].sliced(0.1)
    fmu = built_fmus[case.variant]
    rows = S.spectrum(case, fmu, 0.01, 2)
    spec, t, u, p = A.setup(case, fmu, 0.01)
    ref = A.reference(spec, p, t, u, "hold", rtol=1e-8)
    x = ca.MX.sym("x", spec.nx)
    uu = ca.MX.sym("u", spec.nu)
    f = ca.Function("fd_ode", [x, uu], [spec.ode(x, uu, p)])
    sc = nominals(spec.states)
    uk, _ = A.held_and_slopes(u, t, "hold")
    for r, k in zip(rows, (0, t.size - 2)):
        assert r["t"] == pytest.approx(t[k])
        J = np.empty((spec.nx, spec.nx))
        for j in range(spec.nx):
            d = np.zeros(spec.nx)
            d[j] = 1e-6 * sc[j]
            J[:, j] = (np.array(f(ref.x[k] + d, uk[k])) - np.array(f(ref.x[k] - d, uk[k]))
                       ).ravel() / (2 * d[j])
        ev = np.linalg.eigvals(J)
        assert r["max_abs"] == pytest.approx(np.abs(ev).max(), rel=1e-4)
        assert r["min_real"] == pytest.approx(ev.real.min(), rel=1e-4)
    assert 150.0 < rows[0]["f_hz"] < 300.0 and 0.0 < rows[0]["zeta"] < 0.5


def test_bad_arguments_are_refused(built_fmus, capsys):
    fmu_dir = built_fmus["H2Poster"].parent
    with pytest.raises(SystemExit):
        S.main(["--fmu-dir", str(fmu_dir), "--points", "0"])
    assert "--points 0: expected at least 1" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        S.main(["--fmu-dir", str(fmu_dir), "--case", "bump", "--variant", "RefPoster"])
    assert "expected a *Road variant" in capsys.readouterr().err
