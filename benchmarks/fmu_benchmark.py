"""Benchmark one plant variant: the FMU's internal solver against its peers, in one run.

For a PlantSpec (a function ``module:callable`` or a variant of ``h2plant.plant.VARIANTS``) and
a scenario of piecewise-constant inputs on a 1 ms grid, this measures

1. the real-time factor inside the FMU: Co-Simulation with a coarse communication step,
   counting only the time spent in ``fmi2DoStep`` (fmpy), and the C driver at rest;
2. end to end through ``fmpy.simulate_fmu`` (Co-Simulation) at a 1 ms output interval;
3. the FMU's own Model Exchange interface under fmpy's CVODE, 1 ms output interval;
4. ``scipy.integrate.solve_ivp`` Radau and BDF with the exact CasADi Jacobian;
5. microseconds per evaluation of the generated functions in C (``eval_bench.c``),

with every result's accuracy judged against a tight-tolerance reference
(:func:`h2plant.reference.simulate_reference`, Radau, rtol 1e-10). Prints one table.

Examples::

    python benchmarks/fmu_benchmark.py --spec tests/fmu_models.py:quarter_car_spec \\
        --input z_road=bump:0.03:0.1:0.3:0.1 --input I_valve=const:1.0 --t-end 1
    python benchmarks/fmu_benchmark.py --variant H2Road --t-end 3 \\
        --input z_road_fl=bump:0.1:0.5:0.3:0.1
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
GRID = 1e-3  # output / input grid of the end-to-end runs [s]


# ---- plant and scenario ----------------------------------------------------------------------

def load_spec(spec: str | None = None, variant: str | None = None):
    """A PlantSpec from ``path/to/module.py:func``, ``package.module:func`` or a variant name."""
    if variant:
        from h2plant.plant import VARIANTS

        return VARIANTS[variant]()
    mod_name, _, func = spec.partition(":")
    if mod_name.endswith(".py"):
        path = Path(mod_name).resolve()
        sys.path.insert(0, str(path.parent))
        modspec = importlib.util.spec_from_file_location(path.stem, path)
        mod = importlib.util.module_from_spec(modspec)
        modspec.loader.exec_module(mod)
    else:
        mod = importlib.import_module(mod_name)
    return getattr(mod, func)()


def input_signal(kind: str, t: np.ndarray) -> np.ndarray:
    """One input on the grid points ``t`` from ``KIND:ARGS``.

    ``const:V``; ``step:V0:V1:T``; ``sine:OFFSET:AMPLITUDE:FREQ_HZ``;
    ``bump:HEIGHT:T_START:LENGTH:RAMP`` (trapezoid, ramps of RAMP seconds inside LENGTH).
    """
    name, *args = kind.split(":")
    a = [float(v) for v in args]
    if name == "const":
        return np.full_like(t, a[0])
    if name == "step":
        return np.where(t >= a[2] - 1e-12, a[1], a[0])
    if name == "sine":
        return a[0] + a[1] * np.sin(2 * np.pi * a[2] * t)
    if name == "bump":
        h, t0, length, ramp = a
        s = t - t0
        up = np.clip(s / ramp, 0, 1)
        down = np.clip((length - s) / ramp, 0, 1)
        return h * np.minimum(up, down) * ((s >= 0) & (s <= length))
    raise ValueError(f"unknown input kind {name!r} (const, step, sine, bump)")


def scenario_inputs(spec, t: np.ndarray, inputs: dict[str, str]) -> np.ndarray:
    """Inputs (nt - 1, nu) held on each interval; unnamed inputs stay at their start values."""
    names = [v.name for v in spec.inputs]
    u = np.tile([v.start for v in spec.inputs], (t.size - 1, 1)).reshape(t.size - 1, spec.nu)
    for n, kind in inputs.items():
        u[:, names.index(n)] = input_signal(kind, t[:-1])
    return u


def fmpy_signal(names: list[str], t: np.ndarray, u: np.ndarray) -> np.ndarray | None:
    """fmpy input table reproducing the piecewise-constant inputs (repeated times at jumps)."""
    if not names:
        return None
    rows = [(t[0], *u[0])]
    for k in range(1, u.shape[0]):
        if not np.array_equal(u[k], u[k - 1]):
            rows.append((t[k], *u[k - 1]))
            rows.append((t[k], *u[k]))
    rows.append((t[-1], *u[-1]))
    return np.array(rows, dtype=[("time", float)] + [(n, float) for n in names])


# ---- measurements ----------------------------------------------------------------------------

@dataclass
class Row:
    """One line of the result table."""

    method: str
    wall: float                   # wall time [s]
    sim: float                    # simulated time [s]
    error: float = float("nan")   # max over outputs of max |y - y_ref| / max |y_ref|
    work: str = ""
    note: str = ""

    @property
    def rtf(self) -> float:
        return self.sim / self.wall if self.wall > 0 else float("inf")


@dataclass
class Report:
    rows: list[Row] = field(default_factory=list)
    evals: dict = field(default_factory=dict)
    build: dict = field(default_factory=dict)


def scaled_error(y: np.ndarray, y_ref: np.ndarray, nominal=None) -> float:
    """max over outputs of max|y - y_ref| / max(max|y_ref|, nominal).

    The nominal floor keeps outputs that stay near zero in a scenario (the lateral position in
    a straight run, the pitch in a symmetric wrap) from turning round-off into huge relative
    errors.
    """
    scale = np.abs(y_ref).max(axis=0)
    if nominal is not None:
        scale = np.maximum(scale, np.asarray(nominal, dtype=float))
    return float(np.max(np.abs(y - y_ref) / np.maximum(scale, 1e-12)))


def fmu_coarse(fmu: Path, t_end: float, step: float, spec, inputs, values) -> tuple[float, dict]:
    """Time inside fmi2DoStep only, coarse communication step; (seconds, solver stats)."""
    from h2plant.fmu.sim import FmuInstance, parse_solver_stats

    t = np.arange(0.0, t_end + 0.5 * step, step)
    u = scenario_inputs(spec, t, inputs)
    inst = FmuInstance(fmu)
    inst.fmu.setDebugLogging(True, ["logSolver"])
    start = dict(values)
    start.update(dict(zip(inst.inputs, u[0])))
    inst.initialize(values=start)
    vr_in = inst.vr(inst.inputs)
    do_step = inst.fmu.fmi2DoStep
    comp = inst.fmu.component
    inside = 0.0
    for k in range(t.size - 1):
        if inst.inputs:
            inst.fmu.setReal(vr_in, list(u[k]))
        tic = time.perf_counter()
        do_step(comp, float(t[k]), float(t[k + 1] - t[k]), 1)
        inside += time.perf_counter() - tic
    inst.fmu.terminate()
    stats = parse_solver_stats(inst.log)
    inst.fmu.freeInstance()
    return inside, stats


def c_driver_rest(fmu_dir: Path, ident: str, guid: str, t_end: float, step: float) -> float:
    """Real-time factor of the C driver at rest (no Python in the loop)."""
    from h2plant.fmu.build import fmi_headers_dir

    exe = Path(tempfile.mkdtemp()) / "fmu_driver"
    subprocess.run(["gcc", "-std=c99", "-O2", "-I", str(fmi_headers_dir()),
                    str(ROOT / "benchmarks" / "fmu_driver.c"), "-ldl", "-o", str(exe)],
                   check=True, capture_output=True)
    out = subprocess.run([str(exe), str(fmu_dir), ident, guid, "--stop", str(t_end), "--step",
                          str(step), "--quiet"], check=True, capture_output=True, text=True).stdout
    return float(out.split("rtf=")[1].split()[0])


def write_eval_point(spec, values, path: Path) -> Path:
    """Write the point the C drivers evaluate at to ``path``: "nx nu np nref", then x, u, p,
    ref, with x the initial equilibrium + 1 % of each state's nominal (off equilibrium, so
    nothing is trivially zero), u the input starts and p the defaults updated by ``values``."""
    from h2plant.reference import parameter_vector

    p = parameter_vector(spec, {k: v for k, v in values.items()
                                if k in [q.name for q in spec.params]})
    u = np.array([v.start for v in spec.inputs])
    x0, ref, _ = (np.asarray(v, dtype=float).ravel() for v in spec.init(u, p))
    x = x0 + 0.01 * np.array([v.nominal for v in spec.states])
    vals = np.concatenate([x, u, p, ref])
    path.write_text(f"{spec.nx} {spec.nu} {spec.np} {spec.nref}\n"
                    + " ".join(repr(float(v)) for v in vals))
    return path


def eval_timings(sources: Path, ident: str, spec, values) -> dict:
    """Microseconds per evaluation of the generated functions (eval_bench.c)."""
    from h2plant.fmu.build import C_FLAGS, GENERATED_FLAGS, HOT_FLAGS

    tmp = Path(tempfile.mkdtemp())
    exe = tmp / "eval_bench"
    # the generated code with the flags of the FMU build; FMUs with the per-step functions in
    # <id>_casadi_hot.c (the right-hand side taking its parameter part pd = h2g_par(p)) have two
    parts = [(sources / f"{ident}_casadi.c", GENERATED_FLAGS)]
    hot = sources / f"{ident}_casadi_hot.c"
    if hot.is_file():
        parts.append((hot, HOT_FLAGS))
    objs, includes = [], []
    for k, (src, flags) in enumerate(parts):
        obj = tmp / f"gen{k}.o"
        subprocess.run(["gcc", *C_FLAGS, *flags, "-c", str(src), "-o", str(obj)], check=True,
                       capture_output=True)
        objs.append(str(obj))
        includes += ["-include", str(src.with_suffix(".h"))]
    subprocess.run(["gcc", "-std=c99", "-O2", "-w", "-I", str(sources), *includes,
                    *(["-DH2_HAS_PAR"] if hot.is_file() else []),
                    str(ROOT / "benchmarks" / "eval_bench.c"), *objs,
                    str(sources / "dense_lu.c"), "-lm", "-o", str(exe)],
                   check=True, capture_output=True)
    data = write_eval_point(spec, values, Path(tempfile.mkdtemp()) / "values.txt")
    out = subprocess.run([str(exe), str(data)], check=True, capture_output=True, text=True).stdout
    return {k: float(v) for k, v in (tok.split("=") for tok in out.split())}


def solve_ivp_peer(spec, t, u, values, method, rtol) -> tuple[float, np.ndarray, str]:
    from h2plant.reference import simulate_reference

    p = {k: v for k, v in values.items() if k in [q.name for q in spec.params]}
    tic = time.perf_counter()
    r = simulate_reference(spec, t, u, p, method=method, rtol=rtol, atol=rtol)
    return time.perf_counter() - tic, r.y, f"nfev {r.nfev}, njev {r.njev}, nlu {r.nlu}"


def run_benchmark(spec, *, t_end: float, inputs: dict[str, str], rtol: float | None = None,
                  fmu: Path | None = None, values: dict | None = None,
                  coarse_step: float = 0.01, ref_rtol: float = 1e-10,
                  work_dir: Path | None = None) -> Report:
    """Run all measurements; see the module docstring.

    Parameters
    ----------
    spec : PlantSpec
    t_end : float
        Simulated time [s].
    inputs : dict
        Input name -> ``KIND:ARGS`` (see :func:`input_signal`).
    rtol : float, optional
        Tolerance of every method (default: the spec's). The FMU's atol (x nominal) equals it.
    fmu : Path, optional
        A built FMU of ``spec``; built into ``work_dir`` if omitted.
    values : dict, optional
        Parameters set in every run.
    coarse_step : float
        Communication step of the in-FMU measurement [s].
    ref_rtol : float
        Tolerance of the reference solution.

    Returns
    -------
    Report
    """
    import fmpy

    from h2plant.fmu.build import build_fmus
    from h2plant.reference import simulate_reference

    rtol = rtol or spec.rtol
    values = dict(values or {})
    fmu_values = {**values, "rtol": rtol, "atol": rtol}
    report = Report()
    work_dir = Path(work_dir or tempfile.mkdtemp(prefix="h2bench_"))
    if fmu is None:
        tic = time.perf_counter()
        res = build_fmus([spec], work_dir)[0]
        report.build = {"seconds": time.perf_counter() - tic, **res.seconds,
                        "jac_nnz": res.jac_nnz, "lines": res.generated_lines}
        fmu, guid, tree = res.fmu, res.guid, res.work_dir / "fmu"
    else:
        from fmpy import extract, read_model_description

        guid = read_model_description(str(fmu)).guid
        tree = Path(extract(str(fmu)))
    sources = tree / "sources"

    t = np.round(np.arange(0.0, t_end + 0.5 * GRID, GRID), 12)
    u = scenario_inputs(spec, t, inputs)
    p_only = {k: v for k, v in values.items() if k in [q.name for q in spec.params]}
    tic = time.perf_counter()
    ref = simulate_reference(spec, t, u, p_only, rtol=ref_rtol, atol=ref_rtol)
    report.rows.append(Row("reference: solve_ivp Radau, tight", time.perf_counter() - tic,
                           t_end, 0.0, f"nfev {ref.nfev}", f"rtol {ref_rtol:g}"))

    inside, stats = fmu_coarse(fmu, t_end, coarse_step, spec, inputs, fmu_values)
    report.rows.append(Row(f"FMU CS, time in doStep ({coarse_step * 1e3:g} ms steps)", inside,
                           t_end, float("nan"),
                           ", ".join(f"{k} {v}" for k, v in stats.items())))
    try:
        rtf = c_driver_rest(tree, spec.identifier, guid, t_end, coarse_step)
        report.rows.append(Row("FMU CS, C driver at rest", t_end / rtf, t_end, float("nan"),
                               "", "no inputs changed"))
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        report.rows.append(Row("FMU CS, C driver at rest", float("nan"), t_end, note=str(exc)))

    names = [v.name for v in spec.inputs]
    sig = fmpy_signal(names, t, u)
    nominal = [v.nominal for v in spec.outputs]
    outputs = [v.name for v in spec.outputs]
    for kind, label in (("CoSimulation", "fmpy simulate_fmu CS, 1 ms"),
                        ("ModelExchange", "fmpy simulate_fmu ME (CVODE), 1 ms")):
        tic = time.perf_counter()
        res = fmpy.simulate_fmu(str(fmu), fmi_type=kind, start_values=fmu_values, input=sig,
                                output_interval=GRID, stop_time=t_end, relative_tolerance=rtol,
                                output=outputs, validate=False)
        wall = time.perf_counter() - tic
        keep = np.r_[np.diff(res["time"]) > 0, True]  # at events keep the later sample
        res = res[keep]
        y = np.column_stack([np.interp(t, res["time"], res[n]) for n in outputs])
        report.rows.append(Row(label, wall, t_end, scaled_error(y, ref.y, nominal)))
    for method in ("Radau", "BDF"):
        wall, y, work = solve_ivp_peer(spec, t, u, values, method, rtol)
        report.rows.append(Row(f"solve_ivp {method} + CasADi J", wall, t_end,
                               scaled_error(y, ref.y, nominal), work))
    # accuracy of the FMU's own CS on the 1 ms grid (same inputs as the reference)
    from h2plant.fmu.sim import simulate_cs

    cs = simulate_cs(fmu, t, u, values=fmu_values)
    report.rows.append(Row("FMU CS via h2plant.fmu.sim, 1 ms", cs.seconds, t_end,
                           scaled_error(cs.y, ref.y, nominal),
                           ", ".join(f"{k} {v}" for k, v in cs.stats.items())))
    try:
        report.evals = eval_timings(sources, spec.identifier, spec, values)
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        report.evals = {"error": str(exc)}
    return report


def print_report(spec, report: Report, rtol: float) -> None:
    print(f"\n{spec.identifier}: nx = {spec.nx}, nu = {spec.nu}, ny = {spec.ny}, rtol = {rtol:g}")
    if report.build:
        b = report.build
        own = {k: v for k, v in b.items() if k.startswith("compile:")
               and k.endswith(("_casadi.c", "_casadi_hot.c"))}
        print(f"build: {b['seconds']:.2f} s total (codegen {b['codegen']:.2f} s, generated C "
              f"{b['lines']} lines, compile {sum(own.values()):.2f} s, Jacobian nnz "
              f"{b['jac_nnz']})")
    if report.evals:
        e = report.evals
        print("C per evaluation [us]: " + ", ".join(
            f"{k[3:]} {v:.3g}" for k, v in e.items() if k.startswith("us_")))
    base = report.rows[1].wall
    print(f"{'method':<48} {'wall [s]':>9} {'RTF':>9} {'x FMU':>7} {'error':>9}  work")
    for r in report.rows:
        ratio = r.wall / base if base > 0 else float("nan")
        print(f"{r.method:<48} {r.wall:9.4f} {r.rtf:9.1f} {ratio:7.1f} {r.error:9.2e}  "
              f"{r.work} {r.note}".rstrip())
    print("x FMU: wall time relative to the FMU's time inside doStep; error: max over outputs "
          "of max|y - y_ref| / max(max|y_ref|, nominal) on the 1 ms grid")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--spec", help="module.py:function or package.module:function")
    src.add_argument("--variant", help="name in h2plant.plant.VARIANTS")
    ap.add_argument("--fmu", type=Path, help="use this built FMU instead of building one")
    ap.add_argument("--t-end", type=float, default=1.0)
    ap.add_argument("--input", action="append", default=[], metavar="NAME=KIND:ARGS")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="parameter value for every run")
    ap.add_argument("--rtol", type=float)
    ap.add_argument("--coarse-step", type=float, default=0.01)
    args = ap.parse_args(argv)
    spec = load_spec(args.spec, args.variant)
    inputs = dict(s.split("=", 1) for s in args.input)
    values = {k: float(v) for k, v in (s.split("=", 1) for s in args.set)}
    rtol = args.rtol or spec.rtol
    report = run_benchmark(spec, t_end=args.t_end, inputs=inputs, rtol=rtol, fmu=args.fmu,
                           values=values, coarse_step=args.coarse_step)
    print_report(spec, report, rtol)
    return 0


if __name__ == "__main__":
    sys.exit(main())
