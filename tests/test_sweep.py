"""``h2plant sweep``: spec checks, designs, the sensitivity estimators against analytic
indices, the resumable store, and tiny real sweeps on the FMUs (local processes and a dask
LocalCluster with 2 workers, one of them killed mid-sweep)."""

from __future__ import annotations

import math
import textwrap

import numpy as np
import pytest

from h2plant.modeldata import ModelDataError
from h2plant.sweep import design, sensitivity
from h2plant.sweep.spec import check_parameters, load_spec


def _spec(tmp_path, body: str, name="s.toml"):
    p = tmp_path / name
    p.write_text(textwrap.dedent(body))
    return p


BASE = """
variant = "H2"
scenario = "curving/curving_5deg"
method = "grid"
samples = 2
kpis = ["roll_steady"]
duration = 0.5
[parameters]
"accumulator.V0" = [4e-4, 1.2e-3]
"""


# -- spec errors: file, key, value and what is expected -------------------------------------


@pytest.mark.parametrize("change, key, expected", [
    (("method = \"grid\"", "method = \"montecarlo\""), "method", "'grid', 'lhs', 'sobol'"),
    (("kpis = [\"roll_steady\"]", "kpis = [\"roll_steddy\"]"), "kpis[0]", "one of"),
    (("kpis = [\"roll_steady\"]", "kpis = [\"roll_amplitude\"]"), "kpis[0]", "a KPI of"),
    (("scenario = \"curving/curving_5deg\"", "scenario = \"wrapp\""), "scenario", "a scenario"),
    (("scenario = \"curving/curving_5deg\"", "scenario = \"curving/x\""), "scenario",
     "an experiment of curving"),
    (("\"accumulator.V0\" = [4e-4, 1.2e-3]", "\"accumulator.V0\" = [1.2e-3, 4e-4]"),
     "parameters.accumulator.V0", "low < high"),
    (("\"accumulator.V0\" = [4e-4, 1.2e-3]", "\"accumulator.V0\" = [1, 2, 3]"),
     "parameters.accumulator.V0", "a range [low, high]"),
    (("method = \"grid\"\nsamples = 2", "method = \"sobol\"\nsamples = 6"), "samples",
     "a power of 2"),
    (("duration = 0.5", "duration = 0.505"), "duration", "a multiple"),
    (("duration = 0.5", "duration = 50.0"), "duration", "a time in (0, 10]"),
    (("variant = \"H2\"", "variant = \"H2Poster\""), "variant", "road-rig variant"),
    (("variant = \"H2\"", "variant = \"H2\"\ncontroler = \"lqr\""), "controler", ""),
])
def test_bad_spec_is_refused_naming_file_key_and_value(tmp_path, change, key, expected):
    body = BASE.replace(*change)
    assert body != BASE
    p = _spec(tmp_path, body)
    with pytest.raises(ModelDataError) as err:
        load_spec(p)
    msg = str(err.value)
    assert str(p) in msg and f"'{key}'" in msg and expected in msg


def test_parameters_checked_against_the_fmu(tmp_path, built_fmus):
    spec = load_spec(_spec(tmp_path, BASE.replace("accumulator.V0", "accumulator.V00")))
    with pytest.raises(ModelDataError, match=r"parameters\.accumulator\.V00.*a parameter of "
                                             r"the FMU H2Road \(similar: accumulator\.V0"):
        check_parameters(spec, built_fmus)
    spec = load_spec(_spec(tmp_path, BASE.replace("[4e-4, 1.2e-3]", "[4e-4, 0.5]")))
    with pytest.raises(ModelDataError, match=r"range of accumulator\.V0 in H2Road: "
                                             r"\[1e-06, 0\.1\] m3 \(0\.5 is outside\)"):
        check_parameters(spec, built_fmus)


def test_list_kpis_prints_one_name_per_line(capsys):
    from h2plant.cli import main

    assert main(["sweep", "--list-kpis", "wrap/wrap_1Hz"]) == 0
    names = capsys.readouterr().out.split()
    assert "roll_amplitude" in names and "pressure_peak" in names
    assert "roll_steady" not in names
    assert main(["sweep", "--list-kpis", "control/iso_C_20"]) == 0
    names = capsys.readouterr().out.split()
    assert "wk_rms_az" in names and "roll_amplitude" not in names
    assert main(["sweep", "--list-kpis", "nope"]) == 2
    assert "--list-kpis" in capsys.readouterr().err


# -- designs and estimators --------------------------------------------------------------------


def test_designs():
    ps = [design.Parameter("a", 0.0, 1.0), design.Parameter("b", values=(1.0, 2.0, 5.0))]
    g = design.grid(ps, 4)
    assert len(g) == 12 and {p.values["b"] for p in g} == {1.0, 2.0, 5.0}
    assert sorted({p.values["a"] for p in g}) == pytest.approx([0, 1 / 3, 2 / 3, 1])
    lh = design.lhs([design.Parameter("a", 2.0, 4.0)] * 1, 10, seed=3)
    strata = sorted(int((p.values["a"] - 2.0) / 0.2) for p in lh)
    assert strata == list(range(10))  # one point in each tenth: a Latin hypercube
    assert design.lhs(ps, 10, seed=3) == design.lhs(ps, 10, seed=3)
    cont = [design.Parameter("a", 0.0, 1.0), design.Parameter("c", -1.0, 1.0)]
    s = design.saltelli(cont, 8, seed=1)
    assert len(s) == 8 * 4
    by = {(p.block, p.sample): p.values for p in s}
    for j in range(8):
        assert by["AB1", j] == {"a": by["B", j]["a"], "c": by["A", j]["c"]}
        assert by["AB2", j] == {"a": by["A", j]["a"], "c": by["B", j]["c"]}


def _ishigami(x, a=7.0, b=0.1):
    return np.sin(x[:, 0]) + a * np.sin(x[:, 1]) ** 2 + b * x[:, 2] ** 4 * np.sin(x[:, 0])


def test_sobol_indices_of_the_ishigami_function():
    """Analytic indices (Ishigami & Homma 1990; Sobol' & Levitan 1999), a = 7, b = 0.1."""
    a, b = 7.0, 0.1
    V1 = 0.5 * (1 + b * np.pi**4 / 5) ** 2
    V2 = a**2 / 8
    V13 = b**2 * np.pi**8 * (1 / 18 - 1 / 50)
    V = V1 + V2 + V13
    S1 = np.array([V1, V2, 0.0]) / V
    ST = np.array([V1 + V13, V2, V13]) / V
    ps = [design.Parameter(n, -np.pi, np.pi) for n in ("x1", "x2", "x3")]
    pts = design.saltelli(ps, 2**13, seed=7)
    X = np.array([[p.values[n] for n in ("x1", "x2", "x3")] for p in pts])
    f = _ishigami(X)
    blk = np.array([p.block for p in pts])
    fAB = [f[blk == f"AB{i}"] for i in (1, 2, 3)]
    r = sensitivity.sobol_indices(f[blk == "A"], f[blk == "B"], fAB, bootstrap=200)
    assert r["S1"] == pytest.approx(S1, abs=0.02)
    assert r["ST"] == pytest.approx(ST, abs=0.02)
    for i in range(3):  # the bootstrap intervals hold the true values
        assert r["S1_ci"][i][0] - 0.01 <= S1[i] <= r["S1_ci"][i][1] + 0.01
        assert r["ST_ci"][i][0] - 0.01 <= ST[i] <= r["ST_ci"][i][1] + 0.01


def test_src_of_a_linear_model():
    """y = 3 x1 - x2 + 0 x3, x_i independent uniform on [0, 1], [0, 2], [0, 1]:
    SRC_i = b_i sd(x_i) / sd(y) with sd(x) = w / sqrt(12)."""
    ps = [design.Parameter("x1", 0, 1), design.Parameter("x2", 0, 2),
          design.Parameter("x3", 0, 1)]
    pts = design.lhs(ps, 2000, seed=2)
    X = np.array([[p.values[n] for n in ("x1", "x2", "x3")] for p in pts])
    y = 3 * X[:, 0] - X[:, 1]
    coef, r2 = sensitivity.src(X, y)
    sd = np.array([1, 2, 1]) / np.sqrt(12)
    want = np.array([3, -1, 0]) * sd / np.sqrt(9 * sd[0] ** 2 + sd[1] ** 2)
    assert coef == pytest.approx(want, abs=0.025)  # sample sd and LHS correlations: O(n^-1/2)
    b = coef * y.std() / X.std(axis=0)  # the fit recovers the coefficients exactly
    assert b == pytest.approx([3, -1, 0], abs=1e-9)
    assert r2 == pytest.approx(1.0, abs=1e-9)


# -- store ---------------------------------------------------------------------------------


def test_store_rewrites_atomically_and_reloads(tmp_path):
    from h2plant.sweep.store import ResultStore, read_results

    st = ResultStore(tmp_path, ["a"], ["k"], interval=1e9)
    for i in range(3):
        st.add({"run": i, "experiment": "e", "sample": i, "block": "", "a": float(i),
                "k": (math.nan if i == 2 else 2.0 * i), "status": "ok", "message": "",
                "wall_time": 1.0, "sim_time": 0.9, "input_hash": f"h{i}"})
    assert not (tmp_path / "results.parquet").exists()  # not flushed yet (interval)
    st.close()
    t = read_results(tmp_path)
    assert t.column("k").to_pylist() == [0.0, 2.0, None]
    assert (tmp_path / "results.csv").read_text().count("\n") == 4
    again = ResultStore(tmp_path, ["a"], ["k"])
    assert again.status_of("h1") == "ok" and again.status_of("h9") is None
    assert not list(tmp_path.glob(".*.tmp"))


# -- real runs on the FMUs -----------------------------------------------------------------


TINY = """
variant = "H2"
scenario = ["wrap/wrap_20Hz", "curving/curving_5deg"]
method = "grid"
samples = 2
duration = 0.1
kpis = ["roll_amplitude", "tyre_load_amplitude_rel", "roll_steady", "pressure_peak"]
[parameters]
"accumulator.V0" = [5e-4, 1.2e-3]
"accumulator.p0" = { values = [1.0e6, 2.5e6] }
"""


def test_worker_reuses_one_instance_and_reset_repeats_runs(tmp_path, built_fmus):
    """fmi2Reset between runs: a run repeated after others gives the same KPIs, and equals
    the scenario runner's (fresh instance) result; a refused parameter is a failed row."""
    from h2plant.scenarios.runner import run_case
    from h2plant.scenarios.spec import h2_case
    from h2plant.sweep import kpis as K
    from h2plant.sweep.runs import FmuBlob, run_one, worker_stats

    spec = load_spec(_spec(tmp_path, TINY))
    wrap, curv = spec.experiments
    blob = FmuBlob.read("H2Road", built_fmus["H2Road"])
    kp = spec.kpis_of(curv)
    pa = {"accumulator.V0": 5e-4, "accumulator.p0": 1.0e6}
    pb = {"accumulator.V0": 1.2e-3, "accumulator.p0": 1.0e6}
    first = run_one(blob, curv, pa, kp)
    other = run_one(blob, curv, pb, kp)
    bad = run_one(blob, curv, {**pa, "accumulator.p0": 2.5e6}, kp)
    again = run_one(blob, curv, pa, kp)
    assert first["status"] == other["status"] == again["status"] == "ok"
    assert again["roll_steady"] == first["roll_steady"]  # bitwise: reset is complete
    assert again["pressure_peak"] == first["pressure_peak"]
    assert other["roll_steady"] != first["roll_steady"]
    assert bad["status"] == "failed" and "accumulator.p0 < circuit.p_static" in bad["message"]
    st = worker_stats()[blob.sha256]
    assert st["instances"] == st["instantiations"] == 1 and st["resets"] == 3
    # second formulation: the scenario runner on a fresh instance
    from dataclasses import replace

    e = replace(curv.scenario_experiment, duration=0.1)
    ref = run_case(built_fmus["H2Road"], "road", e, h2_case(1.0), curv.speed)
    y = {n: ref.y[:, i] for i, n in enumerate(ref.names)}
    want = K.compute(kp, "steady", ref.t, y, pressure_outputs=[
        n for n in ref.names if n.startswith("p_")])
    same = run_one(blob, curv, {}, kp)  # the FMU's defaults, as run_case
    assert same["roll_steady"] == pytest.approx(want["roll_steady"], rel=1e-12, abs=1e-15)
    assert same["pressure_peak"] == pytest.approx(want["pressure_peak"], rel=1e-12)


def _rows(store):
    return {h: r for h, r in store.rows.items()}


def _same(a, b) -> bool:
    def norm(v):
        return None if v is None or (isinstance(v, float) and math.isnan(v)) else v

    return norm(a) == norm(b)


def test_tiny_sweep_local_then_resume_then_dask_with_a_worker_killed(tmp_path, built_fmus):
    import os

    from h2plant.sweep.driver import analyse, run_sweep

    spec = load_spec(_spec(tmp_path, TINY))
    out = tmp_path / "local"
    rep = run_sweep(spec, built_fmus, out, workers=2)
    assert rep.ran == 8 and rep.failed == 4  # p0 = 2.5 MPa > p_static: refused
    rows = _rows(rep.store)
    for r in rows.values():
        if r["accumulator.p0"] == 2.5e6:
            assert r["status"] == "failed" and "p_static" in r["message"]
        else:
            assert r["status"] == "ok" and r["sim_time"] > 0
            assert r["wall_time"] >= r["sim_time"]
    wrap = [r for r in rows.values() if r["experiment"] == "wrap/wrap_20Hz"
            and r["status"] == "ok"]
    assert len(wrap) == 2
    assert all(r["roll_amplitude"] > 0 and r.get("roll_steady") is None for r in wrap)
    # resume: nothing to do; a grown grid runs only the new points
    assert run_sweep(spec, built_fmus, out, workers=2).ran == 0
    spec3 = load_spec(_spec(tmp_path, TINY.replace("samples = 2", "samples = 3"), "s3.toml"))
    import psutil

    killed_local = []

    def kill_pool_worker(row):  # a local worker process dies: a new pool runs the rest
        if not killed_local:
            kids = [c for c in psutil.Process().children()
                    if "resource_tracker" not in " ".join(c.cmdline())]
            os.kill(kids[0].pid, 9)
            killed_local.append(kids[0].pid)

    rep3 = run_sweep(spec3, built_fmus, out, workers=2, on_row=kill_pool_worker)
    assert killed_local
    assert rep3.skipped == 8 and rep3.ran == 4  # the new V0 level (midpoint) only
    files = analyse(spec3, out)
    assert (out / "sensitivity.md").exists() and any(p.suffix == ".png" for p in files)

    # dask LocalCluster, 2 workers: the same numbers; one worker killed after the first row
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None,
                      silence_logs=40) as cluster, Client(cluster) as client:
        killed = []

        def kill_one(row):
            if not killed:
                w = sorted(client.scheduler_info()["workers"])[0]
                pid = client.run(os.getpid, workers=[w])[w]
                os.kill(pid, 9)
                killed.append(pid)

        rep_d = run_sweep(spec3, built_fmus, tmp_path / "dask", workers=2, dask=client,
                          on_row=kill_one)
    assert killed and rep_d.ran == 12
    from h2plant.sweep.store import read_results

    dk = read_results(tmp_path / "dask").to_pylist()
    local = {r["input_hash"]: r for r in read_results(out).to_pylist()}
    assert len(dk) == 12 and {r["input_hash"] for r in dk} == set(local)  # none lost or twice
    for r in dk:
        assert r["status"] == local[r["input_hash"]]["status"], r["message"]
        for k in spec3.kpis:
            assert _same(r[k], local[r["input_hash"]][k]), k


def test_sobol_analysis_of_a_stored_table(tmp_path):
    """The stored-results path: a Saltelli design of the spec, Ishigami values as a KPI, one
    base sample with a failed AB_2 run (left out of every index), through results.parquet."""
    from h2plant.sweep.store import ResultStore, read_results

    body = """
    variant = "H2"
    scenario = "wrap/wrap_1Hz"
    method = "sobol"
    samples = 1024
    seed = 5
    kpis = ["roll_peak"]
    [parameters]
    x1 = [-3.141592653589793, 3.141592653589793]
    x2 = [-3.141592653589793, 3.141592653589793]
    x3 = [-3.141592653589793, 3.141592653589793]
    """
    spec = load_spec(_spec(tmp_path, body))
    pts = design.design(spec.method, list(spec.parameters), spec.samples, spec.seed)
    X = np.array([[p.values[n] for n in ("x1", "x2", "x3")] for p in pts])
    f = _ishigami(X)
    st = ResultStore(tmp_path / "out", ["x1", "x2", "x3"], ["roll_peak"], interval=1e9)
    for k, (p, v) in enumerate(zip(pts, f)):
        bad = p.block == "AB2" and p.sample == 7
        st.add({"run": k, "experiment": "wrap/wrap_1Hz", "sample": p.sample, "block": p.block,
                **p.values, "roll_peak": None if bad else float(v),
                "status": "failed" if bad else "ok", "message": "", "input_hash": f"h{k}"})
    st.close()
    rows = sensitivity.analyse(spec, read_results(tmp_path / "out"))
    a, b = 7.0, 0.1
    V1, V2 = 0.5 * (1 + b * np.pi**4 / 5) ** 2, a**2 / 8
    V13 = b**2 * np.pi**8 * (1 / 18 - 1 / 50)
    V = V1 + V2 + V13
    want = {"x1": (V1 / V, (V1 + V13) / V), "x2": (V2 / V, V2 / V), "x3": (0.0, V13 / V)}
    assert [r.parameter for r in rows] == ["x1", "x2", "x3"]
    for r in rows:
        assert r.method == "sobol" and r.n == 1023
        assert r.S1 == pytest.approx(want[r.parameter][0], abs=0.05)
        assert r.ST == pytest.approx(want[r.parameter][1], abs=0.05)
    sensitivity.write(rows, spec, tmp_path)
    assert "Saltelli (2010)" in (tmp_path / "sensitivity.md").read_text()


def test_indices_that_cannot_be_estimated_say_why(tmp_path):
    """One base sample whose AB_1 run failed in a Sobol' design of N = 2, and a grid KPI with
    one successful run: no NaN in sensitivity.md, the reason instead."""
    from types import SimpleNamespace as NS

    import pyarrow as pa

    rows = [{"experiment": "e", "block": b, "sample": j, "status": st, "k": v, "a": 0.1 * j,
             "b": 0.2 * j} for b, j, st, v in (
        ("A", 0, "ok", 1.0), ("B", 0, "ok", 2.0), ("AB1", 0, "failed", None),
        ("AB2", 0, "ok", 1.5), ("A", 1, "ok", 1.1), ("B", 1, "ok", 2.1), ("AB1", 1, "ok", 1.2),
        ("AB2", 1, "ok", 1.6))]
    table = pa.Table.from_pylist(rows)
    ps = [NS(name="a"), NS(name="b")]
    exp = NS(key="e")
    spec = NS(method="sobol", parameters=ps, experiments=[exp], kpis_of=lambda e: ["k"],
              samples=2, seed=0, title="t", n_points=8)
    out = sensitivity.analyse(spec, table)
    assert [r.note for r in out] == ["too few complete base samples: 1 of 2 (A, B and every "
                                     "AB_i run successful); the estimators need at least 2"] * 2
    sensitivity.write(out, spec, tmp_path)
    text = (tmp_path / "sensitivity.md").read_text()
    assert "nan" not in text and "- e, k: too few complete base samples: 1 of 2" in text
    assert "too few complete" in (tmp_path / "sensitivity.csv").read_text()
    grid = NS(**{**vars(spec), "method": "grid"})
    ok = [r for r in rows if r["block"] == "A"]
    out = sensitivity.analyse(grid, pa.Table.from_pylist(ok[:1]))
    assert out[0].note == "too few successful runs: 1; the linear fit of 2 parameter(s) needs " \
        "at least 4"
    out = sensitivity.analyse(grid, pa.Table.from_pylist(
        [{**ok[0], "sample": j, "a": 0.1 * j, "b": 0.3 * j % 0.7, "k": 3.0} for j in range(6)]))
    assert out[0].note == "the KPI does not vary over the 6 successful runs"


SAMPLE = """
variant = "H2"
scenario = ["wrap/wrap_5Hz", "control/iso_C_20"]
method = "grid"
samples = 2
duration = 1.0
kpis = ["roll_amplitude", "tyre_load_amplitude_rel", "pressure_peak", "wk_rms_az",
        "tyre_load_rms_rel", "travel_peak"]
[parameters]
"accumulator.V0" = [1.2e-3, 1.5e-3]
"""


def test_sweep_runs_at_the_task_preset_within_half_a_percent_of_trace(tmp_path, built_fmus):
    """`h2plant sweep` runs the Kinetic H2 variants at the task preset (--solver-preset task,
    the default): a sample of its runs (the 5 Hz wrap on the poster, 1 s of ISO class C at
    20 m/s on the road) gives every indicator within 0.5 % of the trace defaults, the bound
    of the preset (issue 26; benchmarks/RESULTS_preset.md measured 0.27 % at most); the
    reference cars are left at their defaults."""
    from dataclasses import replace

    from h2plant.sweep.cli import TASK_PRESET, _with_preset
    from h2plant.sweep.runs import FmuBlob, run_one

    spec = load_spec(_spec(tmp_path, SAMPLE))
    task, line = _with_preset(spec, "task")
    assert "solver_preset" in line and "0.27 %" in line
    trace, _ = _with_preset(spec, "trace")
    assert trace is spec
    for e_task, e in zip(task.experiments, spec.experiments):
        assert e_task.start == {**TASK_PRESET, **e.start}
        blob = FmuBlob.read(e.variant, built_fmus[e.variant])
        kp = spec.kpis_of(e)
        a = run_one(blob, e, {}, kp)
        b = run_one(blob, e_task, {}, kp)
        assert a["status"] == b["status"] == "ok", (a, b)
        for k in kp:
            scale = max(abs(a[k]), 1e-3 if k != "pressure_peak" else 1e3)
            assert abs(b[k] - a[k]) <= 5e-3 * scale, (e.key, k, a[k], b[k])
    ref = replace(spec.experiments[0], variant="RefPoster")
    assert _with_preset(replace(spec, experiments=(ref,)), "task")[0].experiments[0].start \
        == ref.start
