"""CasADi -> C code generation, the variable table and the unit parser."""

from __future__ import annotations

import math
import subprocess

import casadi as ca
import fmu_models as M
import numpy as np
import pytest

from h2plant.fmu.codegen import FUNCTION_KEYS, HOT_KEYS, generate_c, plant_functions
from h2plant.fmu.model_description import dependencies, unit_base
from h2plant.fmu.table import SOLVER_PARAMS, STATE_PREFIX, variable_table
from h2plant.variables import Var


def _point(spec, rng):
    """A state away from equilibrium, the default inputs and parameters."""
    p = np.array([v.start for v in spec.params])
    u = np.array([v.start for v in spec.inputs])
    x0 = np.asarray(spec.init(u, p)[0], dtype=float).ravel()
    nom = np.array([v.nominal for v in spec.states])
    return x0 + 0.3 * nom * rng.standard_normal(spec.nx), u, p


@pytest.mark.parametrize("key", ["oscillator", "robertson", "vanderpol", "quarter_car"])
def test_jacobian_and_directional_derivative_match_finite_differences(key):
    spec = M.ALL_SPECS[key]()
    f = plant_functions(spec)
    rng = np.random.default_rng(1)
    x, u, p = _point(spec, rng)
    ref = np.asarray(spec.init(u, p)[1], dtype=float).ravel()
    J = np.array(ca.densify(f["jac"](x, u, p)))
    nom = np.array([v.nominal for v in spec.states])
    Jfd = np.empty_like(J)
    for j in range(spec.nx):
        h = 1e-6 * nom[j]
        e = np.zeros(spec.nx)
        e[j] = h
        Jfd[:, j] = (np.asarray(f["ode"](x + e, u, p)).ravel()
                     - np.asarray(f["ode"](x - e, u, p)).ravel()) / (2 * h)
    scale = np.abs(J).max() + 1e-300
    assert np.max(np.abs(J - Jfd)) / scale < 1e-6
    # forward mode: d(xdot, y) = [J_x J_u] (dx, du)
    dx = rng.standard_normal(spec.nx) * nom
    du = rng.standard_normal(spec.nu)
    dxdot, dy = (np.asarray(v).ravel() for v in f["dirder"](x, u, p, ref, dx, du))
    eps = 1e-6
    fp = np.asarray(f["ode"](x + eps * dx, u + eps * du, p)).ravel()
    fm = np.asarray(f["ode"](x - eps * dx, u - eps * du, p)).ravel()
    yp = np.asarray(f["out"](x + eps * dx, u + eps * du, p, ref)).ravel()
    ym = np.asarray(f["out"](x - eps * dx, u - eps * du, p, ref)).ravel()
    np.testing.assert_allclose(dxdot, (fp - fm) / (2 * eps), rtol=1e-6,
                               atol=1e-6 * (np.abs(dxdot).max() + 1e-300))
    np.testing.assert_allclose(dy, (yp - ym) / (2 * eps), rtol=1e-6,
                               atol=1e-6 * (np.abs(dy).max() + 1e-300))


def test_dense_and_sparse_jacobian_agree():
    spec = M.quarter_car_spec()
    sparse = plant_functions(spec)["jac"]
    dense = plant_functions(spec, jac_dense=True)["jac"]
    x, u, p = _point(spec, np.random.default_rng(2))
    assert sparse.sparsity_out(0).nnz() < spec.nx**2
    assert dense.sparsity_out(0).is_dense()
    np.testing.assert_array_equal(np.array(ca.densify(sparse(x, u, p))),
                                  np.array(dense(x, u, p)))


def test_generated_c_compiles_cleanly_and_names_its_entry_points(tmp_path):
    gen = generate_c(M.quarter_car_spec(), tmp_path)
    text = "".join(f.read_text() for f in gen.c_files)
    assert len(gen.c_files) == 2 and gen.hot_c_file.name == "TestQuarterCar_casadi_hot.c"
    hot = gen.hot_c_file.read_text()
    for key in HOT_KEYS:  # the per-step functions are in the file compiled with HOT_FLAGS
        assert f" {gen.names[key]}(" in hot
    for key in FUNCTION_KEYS:
        name = gen.names[key]
        assert name.startswith("h2g_")
        for suffix in ("", "_work", "_sparsity_in", "_sparsity_out", "_checkout", "_release",
                       "_incref", "_decref", "_n_in", "_n_out"):
            assert f" {name}{suffix}(" in text
    # no mutable static state in the generated code (instances must be independent)
    for line in text.splitlines():
        s = line.strip()
        assert not (s.startswith("static ") and "const" not in s and "(" not in s), line
    for k, f in enumerate(gen.c_files):
        subprocess.run(["gcc", "-std=c99", "-O1", "-fPIC", "-c", str(f), "-o",
                        str(tmp_path / f"g{k}.o")], check=True, capture_output=True)
    assert gen.jac_nnz == plant_functions(M.quarter_car_spec())["jac"].sparsity_out(0).nnz()


def test_variable_table_order_names_and_value_references():
    spec = M.quarter_car_spec()
    table = variable_table(spec)
    assert [r.vr for r in table] == list(range(len(table)))
    kinds = [r.kind for r in table]
    expected = (["time"] + ["param"] * spec.np + ["solver"] * len(SOLVER_PARAMS)
                + ["input"] * spec.nu + ["output"] * spec.ny + ["state"] * spec.nx
                + ["derivative"] * spec.nx)
    assert kinds == expected
    states = [r for r in table if r.kind == "state"]
    ders = [r for r in table if r.kind == "derivative"]
    assert all(s.name == STATE_PREFIX + v.name for s, v in zip(states, spec.states))
    assert all(d.name == f"der({s.name})" and d.derivative_of == s.vr
               for d, s in zip(ders, states))
    by_name = {r.name: r for r in table}
    assert by_name["I_valve"].min == 0.3 and by_name["I_valve"].max == 1.6
    assert by_name["rtol"].start == spec.rtol and by_name["max_step"].start == spec.max_step
    assert by_name["der(state.z_s)"].unit == "m/s"
    assert by_name["der(state.v_s)"].unit == "m/s2"


def test_variable_table_refuses_duplicates_and_bad_starts():
    spec = M.oscillator_spec()
    from dataclasses import replace

    clash = replace(spec, params=spec.params + [Var("F", "N", "clashes with the input")])
    # PlantSpec.check() sees only the groups; the table sees the FMU-wide clash
    clash = replace(clash, ode=ca.Function("o", [ca.SX.sym("x", 2), ca.SX.sym("u"),
                                                 ca.SX.sym("p", 4)], [ca.SX.zeros(2)]),
                    init=ca.Function("i", [ca.SX.sym("u"), ca.SX.sym("p", 4)],
                                     [ca.SX.zeros(2), ca.SX.zeros(1), 0]))
    clash = replace(clash, out=ca.Function("y", [ca.SX.sym("x", 2), ca.SX.sym("u"),
                                                 ca.SX.sym("p", 4), ca.SX.sym("r")],
                                           [ca.SX.zeros(5)]))
    with pytest.raises(ValueError, match="'F' is used by both"):
        variable_table(clash)
    bad = replace(spec, inputs=[Var("F", "N", "force", start=500.0, min=-100.0, max=100.0)])
    with pytest.raises(ValueError, match="start = 500"):
        variable_table(bad)


@pytest.mark.parametrize("unit, expected", [
    ("m", {"m": 1}), ("m/s2", {"m": 1, "s": -2}), ("Pa", {"kg": 1, "m": -1, "s": -2}),
    ("N s/m", {"kg": 1, "s": -1}), ("m3/(s Pa)", {"kg": -1, "m": 4, "s": 1}),
    ("kg m2", {"kg": 1, "m": 2}), ("1", {}), ("1/s", {"s": -1}), ("rad", {"rad": 1}),
    ("N m/rad", {"kg": 1, "m": 2, "s": -2, "rad": -1}), ("A", {"A": 1}),
])
def test_unit_base(unit, expected):
    assert unit_base(unit) == expected


def test_unit_base_unknown_is_none():
    assert unit_base("furlong/fortnight") is None


def test_dependencies_follow_the_sparsity():
    spec = M.quarter_car_spec()
    d = dependencies(spec)
    # z_body = z_s - ref: depends on state 0 only; Fz_tyre = k_t (z_road - z_u): state 2, input 0
    assert d["out_x"][0] == [0] and d["out_u"][0] == []
    assert d["out_x"][5] == [2] and d["out_u"][5] == [0]
    # der(z_s) = v_s
    assert d["der_x"][0] == [1] and d["der_u"][0] == []
    # the damper force lag depends on the valve current, not on the road
    assert d["der_u"][4] == [1]
    # the equilibrium depends on the road height and on masses/stiffnesses, not on damping
    assert 0 in d["init_x_u"][0]
    assert 5 not in d["init_x_p"][0] and 6 not in d["init_x_p"][0]
    assert all(math.isfinite(i) for row in d["init_y_p"] for i in row)


def test_solver_floor_becomes_the_bound_tables_and_names_its_parameter():
    """Var.solver_floor reaches the generated model table as (parameter index, offset); a
    floor naming a parameter the plant lacks is refused, naming the state and the parameter."""
    from dataclasses import replace

    from h2plant.fmu.glue import model_c

    spec = M.oscillator_spec()
    names = {k: f"h2g_{k}" for k in FUNCTION_KEYS}
    k = 2
    floored = replace(spec, states=[replace(spec.states[0],
                                            solver_floor=(spec.params[k].name, -0.5)),
                                    *spec.states[1:]])
    c = model_c(floored, variable_table(floored), "guid", "x.h", names, 0.01)
    assert f"x_floor_param[{spec.nx}] = {{{k}, -1}}" in c
    assert f"x_floor_offset[{spec.nx}] = {{-0.5, 0.0}}" in c
    plain = model_c(spec, variable_table(spec), "guid", "x.h", names, 0.01)
    assert f"x_floor_param[{spec.nx}] = {{-1, -1}}" in plain
    bad = replace(spec, states=[replace(spec.states[0], solver_floor=("no.such", 0.0)),
                                *spec.states[1:]])
    with pytest.raises(ValueError, match=rf"state {spec.states[0].name}: .*'no.such'"):
        model_c(bad, variable_table(bad), "guid", "x.h", names, 0.01)
