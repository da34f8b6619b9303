"""The hydraulic ODEs generate plain C that compiles and reproduces CasADi's own evaluation.

This guards the rule that nothing in the ODE may need a non-codegen plugin (e.g. the ``newton``
rootfinder): the reference dampers' algebraic flows are unrolled Newton iterations in SX.
"""

from __future__ import annotations

import subprocess

import casadi as ca
import numpy as np
import pytest
from required_tools import require_tool

from h2plant.hydraulics import load_circuit


@pytest.fixture(autouse=True)
def _gcc():
    require_tool("gcc")


@pytest.mark.parametrize("name", ["kinetic_h2", "reference_dampers"])
def test_generated_c_matches_casadi(name, tmp_path):
    c = load_circuit(name)
    src = tmp_path / f"{name}_ode.c"
    cg = ca.CodeGenerator(src.name, {"with_header": False})
    cg.add(c.ode)
    cg.add(c.force)
    cg.generate(str(tmp_path) + "/")
    lib = tmp_path / f"{name}_ode.so"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", str(src), "-o", str(lib), "-lm"], check=True,
                   capture_output=True)
    ode_c = ca.external("ode", str(lib))
    force_c = ca.external("force", str(lib))
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = c.rest_state() * (1 + 0.2 * rng.standard_normal(c.nx))
        x[c.nv:] = 1e-3 * rng.standard_normal(c.nx - c.nv)
        u = c.make_u(Z=rng.uniform(0.02, 0.14, 4), Zdot=rng.uniform(-1, 1, 4))
        ref = np.asarray(c.ode_expanded(x, u, c.p0)).ravel()
        np.testing.assert_allclose(np.asarray(ode_c(x, u, c.p0)).ravel(), ref, rtol=1e-12,
                                   atol=1e-12 * np.abs(ref).max())
        np.testing.assert_allclose(np.asarray(force_c(x, u, c.p0)).ravel(),
                                   np.asarray(c.force(x, u, c.p0)).ravel(), rtol=1e-13)
    lines = src.read_text().count("\n")
    print(f"\n{name}: generated ode+force C {lines} lines")
    assert lines < 6000  # shared component functions keep it compact
