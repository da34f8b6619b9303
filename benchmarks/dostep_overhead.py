"""Where the time of one communication step goes: us and instructions per ``fmi2DoStep``.

A closed loop hands the FMU new inputs at every communication point, steps it and reads its
sensors. This runs exactly that from C (``benchmarks/fmu_driver.c``: ``fmi2SetReal`` of the
inputs, ``fmi2DoStep``, ``fmi2GetReal`` of ``az_body``, the four tyre loads and the four strokes,
as ``h2plant control`` reads them), with the input samples of an accuracy case
(``benchmarks/accuracy.py``, default ISO 8608 class C at 20 m/s on H2Poster), at each
communication step and solver setting asked for, and reports

* the wall time per communication step (native run, median over the steps of the fastest of
  ``--repeat`` runs, and the 99.9th percentile), and
* instructions per communication step, split by where they go (valgrind callgrind on the
  stepping loop alone, ``--toggle-collect=step_loop``; counts do not depend on the load of the
  machine): the right-hand sides the solver asks for, the Jacobian, LU factorisations, LU
  solves, the invariant projection (its reference at the start of the step and the projection
  at the end), the outputs (``fmi2GetReal``), the inputs (``fmi2SetReal``) and the rest (the
  solver's own bookkeeping: step-size control, error norms, stage sums, copies, logging).

The per-category microseconds are the native time split in the callgrind proportions. Calls per
step (f, J, LU) come from the same callgrind run. Example::

    python benchmarks/dostep_overhead.py --fmu-dir build/fmu --dt 0.001 0.002 0.01 \\
        --setting trace: --setting ros_1e-2:solver=1,rtol=0.01,atol=0.01 \\
        --out benchmarks/RESULTS_dostep.md

``--setting NAME:K=V,...`` names FMU settings (empty after the colon: the FMU's defaults).
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

SENSORS = ("az_body", *(f"Fz_tyre_{c}" for c in ("fl", "fr", "rl", "rr")),
           *(f"stroke_{c}" for c in ("fl", "fr", "rl", "rr")))
#: category -> the functions whose inclusive instructions it is (c_src names; see cosim.c)
CATEGORIES = {
    "f": ("rhs_cb", "ramp_rhs_cb"),
    "Jacobian": ("jac_cb", "ramp_jac_cb"),
    "LU factor": ("lu_factor", "lu_pattern"),
    "LU solves": ("lu_solve", "lu_solve_pattern"),
    "projection": ("project_cb", "proj_start"),
    "outputs": ("fmi2GetReal",),
    "inputs": ("fmi2SetReal",),
}
#: calls counted per communication step
CALLS = {"f": ("rhs_cb", "ramp_rhs_cb"), "J": ("jac_cb", "ramp_jac_cb"), "LU": ("lu_factor",),
         "solves": ("lu_solve", "lu_solve_pattern"), "out": ("h2g_out",), "inv": ("h2g_inv",)}

DEFAULT_SETTINGS = ("trace:", "ros_1e-2:solver=1,rtol=0.01,atol=0.01")


def parse_setting(text: str) -> tuple[str, dict]:
    name, sep, rest = text.partition(":")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"--setting {text!r}: expected NAME:K=V,... (or NAME: "
                                         "for the defaults)")
    values = {}
    for item in filter(None, rest.split(",")):
        k, eq, v = item.partition("=")
        try:
            values[k.strip()] = float(v)
        except ValueError:
            eq = ""
        if not eq:
            raise argparse.ArgumentTypeError(f"--setting {text!r}: {item!r} is not K=NUMBER")
    return name, values


def build_driver(tmp: Path) -> Path:
    from h2plant.fmu.build import fmi_headers_dir

    exe = tmp / "fmu_driver"
    subprocess.run(["gcc", "-std=c99", "-O2", "-g", "-I", str(fmi_headers_dir()),
                    str(HERE / "fmu_driver.c"), "-ldl", "-o", str(exe)], check=True,
                   capture_output=True)
    return exe


def driver_args(tree: Path, md, values: dict, inputs: Path, stop: float, dt: float) -> list[str]:
    mv = {v.name: v for v in md.modelVariables}
    unknown = [k for k in values if k not in mv]
    if unknown:
        raise ValueError(f"{md.modelName}: no variable(s) {', '.join(unknown)}")
    args = [str(tree), md.coSimulation.modelIdentifier, md.guid, "--stop", repr(stop),
            "--step", repr(dt), "--quiet", "--inputs", str(inputs)]
    for k, v in values.items():
        if mv[k].type == "Integer":
            args += ["--seti", f"{mv[k].valueReference}={int(round(v))}"]
        else:
            args += ["--set", f"{mv[k].valueReference}={v!r}"]
    for s in SENSORS:
        if s in mv:
            args += ["--read", str(mv[s].valueReference)]
    return args


def callgrind_profile(exe: Path, args: list[str], out: Path) -> tuple[dict, dict, int]:
    """(inclusive instructions by function, calls by function, total) of the stepping loop."""
    r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}",
                        "--collect-atstart=no", "--toggle-collect=step_loop", str(exe), *args],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"valgrind failed ({r.returncode}): {r.stderr[-600:]}")
    rep = subprocess.run(["callgrind_annotate", "--inclusive=yes", "--threshold=100", str(out)],
                         capture_output=True, text=True, check=True).stdout
    incl: dict = {}
    total = 0
    for line in rep.splitlines():
        m = re.match(r"\s*([\d,]+) \([\s\d.]+%\)\s+(?:\S*:)?([\w.]+) \[", line)
        if m:
            incl.setdefault(m.group(2), int(m.group(1).replace(",", "")))
        m = re.match(r"\s*([\d,]+) \([\s\d.]+%\)\s+PROGRAM TOTALS", line)
        if m:
            total = int(m.group(1).replace(",", ""))
    # calls and inclusive costs by (caller, callee) from the raw file: "fn=(id) name" opens a
    # caller's block, "cfn=(id) name" names a callee (names are given once, then the id alone),
    # "calls=N ..." is followed by one line "position cost" with the call's inclusive cost
    names: dict = {}
    calls: dict = defaultdict(int)
    edge: dict = defaultdict(int)
    edge_calls: dict = defaultdict(int)
    fn = cfn = None
    pending = False

    def ident(line, key):
        m = re.match(key + r"=\((\d+)\)(?: (.*))?", line)
        if not m:
            return None
        if m.group(2):
            names[m.group(1)] = m.group(2)
        return names.get(m.group(1))

    for line in out.read_text().splitlines():
        if pending:
            parts = line.split()
            if len(parts) >= 2:
                edge[(fn, cfn)] += int(parts[1])
            pending = False
        elif line.startswith("fn="):
            fn = ident(line, "fn")
        elif line.startswith("cfn="):
            cfn = ident(line, "cfn")
        elif line.startswith("calls=") and cfn:
            calls[cfn] += int(line.split("=")[1].split()[0])
            edge_calls[(fn, cfn)] += int(line.split("=")[1].split()[0])
            pending = True
    for (f, g), v in edge_calls.items():  # the projection's LU calls are not the solver's
        if f in CATEGORIES["projection"] and g in ("lu_factor", "lu_solve", "lu_solve_pattern"):
            calls[g] -= v
    incl["_edges"] = dict(edge)
    return incl, dict(calls), total


def measure(fmu: Path, case, dt: float, values: dict, repeat: int, exe: Path,
            valgrind: bool) -> dict:
    import accuracy as A
    from fmpy import extract, read_model_description

    spec, t, u, p = A.setup(case, fmu, dt)
    md = read_model_description(str(fmu))
    mv = {v.name: v.valueReference for v in md.modelVariables}
    tree = Path(extract(str(fmu)))
    tmp = Path(tempfile.mkdtemp(prefix="dostep_"))
    try:
        names = [v.name for v in spec.inputs]
        inp = tmp / "inputs.txt"
        with inp.open("w") as fh:
            fh.write(f"{len(names)} " + " ".join(str(mv[n]) for n in names) + "\n")
            np.savetxt(fh, u[:-1], fmt="%.17g")
        n = t.size - 1
        args = driver_args(tree, md, {**case.values, **values}, inp, n * dt, dt)
        best = None
        for _ in range(repeat):
            times = tmp / "times.txt"
            r = subprocess.run([str(exe), *args, "--times", str(times)], capture_output=True,
                               text=True)
            if r.returncode != 0:
                raise RuntimeError(f"fmu_driver failed: {r.stderr.strip()[-400:]}")
            each = np.loadtxt(times) * 1e6
            if best is None or each.mean() < best.mean():
                best = each
        res = {"n": n, "mean_us": float(best.mean()), "median_us": float(np.median(best)),
               "p999_us": float(np.percentile(best, 99.9)), "max_us": float(best.max())}
        if valgrind:
            incl, calls, total = callgrind_profile(exe, args, tmp / "cg.out")
            edges = incl.pop("_edges")
            cats = {c: sum(incl.get(f, 0) for f in fs) for c, fs in CATEGORIES.items()}
            # the projection's own small LU (G D G^T) is the projection's, not the solver's
            for lu, cat in (("lu_factor", "LU factor"), ("lu_solve", "LU solves"),
                            ("lu_solve_pattern", "LU solves")):
                cats[cat] -= sum(v for (f, g), v in edges.items()
                                 if g == lu and f in CATEGORIES["projection"])
            cats["rest"] = max(total - sum(cats.values()), 0)
            res["instr"] = {c: v / n for c, v in cats.items()}
            res["instr_total"] = total / n
            res["calls"] = {c: sum(calls.get(f, 0) for f in fs) / n for c, fs in CALLS.items()}
        return res
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        shutil.rmtree(tree, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--fmu-dir", type=Path, default=ROOT / "build" / "fmu",
                    help="folder with <variant>.fmu (default build/fmu)")
    ap.add_argument("--case", default="iso_C_poster",
                    help="accuracy case whose inputs are handed over (default iso_C_poster)")
    ap.add_argument("--variant", help="run the case on this variant of its rig")
    ap.add_argument("--duration", type=float, default=2.0, help="simulated time [s] (default 2)")
    ap.add_argument("--dt", type=float, nargs="+", default=[1e-3, 2e-3, 1e-2],
                    help="communication steps [s] (default 0.001 0.002 0.01)")
    ap.add_argument("--setting", type=parse_setting, action="append", default=None,
                    metavar="NAME:K=V,...", help="FMU settings (repeatable; default: "
                    + " and ".join(DEFAULT_SETTINGS) + ")")
    ap.add_argument("--repeat", type=int, default=3, help="native runs, the fastest kept")
    ap.add_argument("--no-valgrind", action="store_true", help="timings only")
    ap.add_argument("--out", type=Path, help="also write the tables to this Markdown file")
    a = ap.parse_args(argv)
    import accuracy as A

    cases = A.cases()
    if a.case not in cases:
        ap.error(f"--case {a.case}: expected one of {', '.join(cases)}")
    case = cases[a.case].sliced(a.duration)
    if a.variant:
        case = A.on_variant(case, a.variant, ap.error)
    fmu = a.fmu_dir / f"{case.variant}.fmu"
    if not fmu.is_file():
        ap.error(f"--fmu-dir {a.fmu_dir}: no {fmu.name}")
    valgrind = not a.no_valgrind
    if valgrind and shutil.which("valgrind") is None:
        ap.error("valgrind is not installed (apt install valgrind), or pass --no-valgrind")
    settings = a.setting or [parse_setting(s) for s in DEFAULT_SETTINGS]
    tic = time.perf_counter()
    load = os.getloadavg()
    exe = build_driver(Path(tempfile.mkdtemp(prefix="dostep_drv_")))
    cat_names = [*CATEGORIES, "rest"]
    lines = ["| setting | dt [ms] | us per step: mean / median / 99.9 % | "
             + " | ".join(f"{c} [us]" for c in cat_names)
             + " | instructions per step | f / J / LU / LU solves / out / inv per step |",
             "|---|---|---|" + "---|" * len(cat_names) + "---|---|"]
    ilines = ["| setting | dt [ms] | " + " | ".join(cat_names) + " | total |",
              "|---|---|" + "---|" * len(cat_names) + "---|"]
    rows = []
    for name, values in settings:
        for dt in a.dt:
            print(f"# {name} at {dt * 1e3:g} ms ...", file=sys.stderr, flush=True)
            r = measure(fmu, case, dt, values, a.repeat, exe, valgrind)
            rows.append((name, values, dt, r))
            if valgrind:
                share = {c: r["instr"][c] / r["instr_total"] for c in cat_names}
                us = " | ".join(f"{r['mean_us'] * share[c]:.1f}" for c in cat_names)
                cl = r["calls"]
                work = (f"{cl['f']:.2f} / {cl['J']:.3f} / {cl['LU']:.2f} / {cl['solves']:.1f} / "
                        f"{cl['out']:.2f} / {cl['inv']:.2f}")
                instr = f"{r['instr_total']:.0f}"
            else:
                us = " | ".join("" for _ in cat_names)
                work = instr = ""
            lines.append(f"| {name} | {dt * 1e3:g} | {r['mean_us']:.1f} / {r['median_us']:.1f} "
                         f"/ {r['p999_us']:.1f} | {us} | {instr} | {work} |")
            print(lines[-1], flush=True)
            if valgrind:
                ilines.append(f"| {name} | {dt * 1e3:g} | "
                              + " | ".join(f"{r['instr'][c]:.0f}" for c in cat_names)
                              + f" | {r['instr_total']:.0f} |")
                print(ilines[-1], flush=True)
    wall = time.perf_counter() - tic
    setting_text = "; ".join(f"`{n}`: " + (", ".join(f"{k} = {v:g}" for k, v in vals.items())
                                            or "the FMU's defaults") for n, vals in settings)
    cmd = "python benchmarks/dostep_overhead.py " + " ".join(
        argv if argv is not None else sys.argv[1:])
    commit = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip() or "unknown"
    head = ["# Cost per communication step", "",
            f"Written by `{cmd}` in {wall:.0f} s; do not edit by hand. "
            f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, "
            f"{platform.node()}, {os.cpu_count()} CPUs, load average at start "
            f"{load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; code at commit {commit}; FMU "
            f"`{fmu}`. Case {case.name} ({case.source}), {case.duration:g} s on {case.variant}; "
            f"each step: fmi2SetReal of the {case.variant} inputs, fmi2DoStep, fmi2GetReal of "
            f"{', '.join(SENSORS)} (a C driver, no Python). Settings: {setting_text}.", "",
            "Microseconds: the native run's mean per step split in the callgrind proportions "
            "of the categories (instructions per step, loop alone). f: right-hand sides the "
            "solver asks for; Jacobian: its evaluation (coloured differences: ncolour + 1 f); "
            "projection: the oil-mass reference at the start of the step and the projection at "
            "its end; outputs / inputs: fmi2GetReal / fmi2SetReal; rest: the solver's own "
            "work (step control, norms, stage sums, copies).", ""]
    if a.out:
        a.out.write_text("\n".join(head + lines + ["", "Instructions per step by category:",
                                                    ""] + ilines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
