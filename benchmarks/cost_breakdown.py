"""Where the CPU of the FMU's Co-Simulation goes: perf samples grouped by generated function.

Runs ``benchmarks/solver_profile.py`` (the FMU at its defaults, or ``--set`` overrides, inside
``fmi2DoStep``) under ``perf record`` and counts the samples that fall in the FMU's shared
library, by symbol. CasADi's generated C names its functions ``<prefix>_casadi_f<N>``; the
generated source inside the FMU (``sources/<id>_casadi.c``, a comment ``/* name:(...) */`` above
each definition) maps each ``f<N>`` back to the model function it implements (``corner_h_jac``,
``valve_group_valve_group_drop``, ...). Those are then grouped:

* the five-link kinematics tables (``corner_kinematics_*``, ``kinematics_eval_*``:
  :mod:`h2plant.vehicle.kinematics_table`); for FMUs built on the exact closure (the reference
  formulation) the loop-closure Newton: ``corner_closure`` and ``corner_hJ`` (the unrolled
  Newton), or ``corner_h_jac``, ``corner_newton``, ``corner_guess`` and CasADi's QR and Newton
  helpers (``qr``, ``house``, ``qr_trs``, ``qr_mv``, ``qr_solve``, ``newton``, ...);
* corner dynamics (mass matrix, forces; ``corner_poster`` / ``corner_road``) and the chassis
  equations (``car_eom``);
* hydraulics (valve groups, lines, volumes, accumulators, cylinders, the algebraic solves);
* the rest of the generated ODE (``ode`` and the functions it inlines). The FMU's ODE entry
  point ``h2g_ode`` is one flat SX function (h2plant.fmu.codegen): the corners, the chassis
  and the hydraulics are all in it, so for a breakdown among them count instructions of the
  model's functions instead (``benchmarks/rhs_instructions.py`` on the Python side, or a build
  whose ODE is not expanded);
* the solver: ``lu_factor``, ``lu_solve`` (dense LU of I/(h gamma) - J), ``ros_step``,
  ``erk_step`` (DOPRI5) and the rest of ``c_src/``;
* libm (``sin``, ``exp``, ``pow``, ...) as called from the model.

Shares are of the samples in the FMU library plus libm, i.e. of the FMU's own CPU (Python and
fmpy around the calls left out). Needs Linux ``perf`` (``perf_event_paranoid`` <= 2 or root).
Example::

    python benchmarks/cost_breakdown.py --fmu-dir build/fmu --variant H2Poster \\
        --scenario wrap1 --dt 0.01 --duration 2 [--out benchmarks/RESULTS_cost.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from collections import Counter
from pathlib import Path

HERE = Path(__file__).resolve().parent

TABLES = ("corner_kinematics_", "kinematics_eval_")
NEWTON = ("corner_h_jac", "corner_newton", "corner_guess", "corner_hJ", "corner_closure")
CASADI_HELPERS_NEWTON = ("qr", "house", "qr_trs", "qr_mv", "qr_solve", "qr_colcomb", "qr_sparsities",
                         "newton", "norm_inf", "sq", "copy", "axpy", "fill", "clear", "dot")
CORNER = ("corner_poster", "corner_road", "car_eom", "corner_accel_poster", "corner_accel_road",
          "tyre", "magic_formula")
HYDRAULIC_WORDS = ("valve", "line", "volume", "accumulator", "cylinder", "junction", "check",
                   "blow", "ces", "orifice", "damper", "bleed", "fluid", "force")
SOLVER = ("lu_factor", "lu_solve", "ros_step", "ros_integrate", "ros_adaptive", "erk_step",
          "erk_adaptive", "erk_after_accept", "ensure_f0", "spectral_radius", "auto_back",
          "integrate_fixed", "scaled_norm", "all_finite",
          "h2_eval_jac_fd", "h2_eval_ode", "h2_eval_ode_u", "rhs_cb", "jac_cb", "ramp_rhs_cb",
          "ramp_jac_cb", "ramp_ft_cb", "h2_do_step", "past_deadline", "wall_seconds")


def function_names(source: str, prefix: str) -> dict[str, str]:
    """``{"<prefix>_casadi_f7": "corner_poster", ...}`` from a CasADi-generated C file."""
    names, current = {}, None
    for line in source.splitlines():
        m = re.match(r"/\* ([A-Za-z0-9_]+):\(", line)
        if m:
            current = m.group(1)
            continue
        m = re.match(r"static int casadi_(f\d+)\(", line)
        if m and current:
            names[f"{prefix}_casadi_{m.group(1)}"] = current
            current = None
    return names


def group_of(symbol: str, model_fn: str | None, prefix: str) -> str:
    """The group of one sampled symbol (see the module docstring)."""
    if model_fn is not None:
        if model_fn.startswith(TABLES):
            return "five-link kinematics tables"
        if model_fn.startswith(NEWTON):  # corner_closure_1, ... for other pivot orders
            return "loop-closure Newton"
        if model_fn in CORNER or model_fn.startswith(("corner_", "car_")):
            return "corner dynamics and chassis (mass matrix, forces)"
        if any(w in model_fn for w in HYDRAULIC_WORDS):
            return "hydraulics (valves, lines, volumes)"
        return "rest of the generated ODE"
    short = symbol[len(prefix) + len("_casadi_"):] if symbol.startswith(f"{prefix}_casadi_") else None
    if short is not None:
        if short in CASADI_HELPERS_NEWTON:
            return "loop-closure Newton"
        return "rest of the generated ODE"
    if symbol.startswith(f"{prefix}_") or symbol.startswith("h2g_"):
        return "rest of the generated ODE"
    if symbol in SOLVER or symbol.startswith(("ros_", "lu_", "h2_")):
        return "solver (LU, stages, DOPRI5, FD Jacobian driver)"
    return "other (FMI layer)"


def parse_report(text: str) -> Counter:
    """``Counter({(dso, symbol): percent})`` from ``perf report --stdio --sort dso,symbol``."""
    out: Counter = Counter()
    for line in text.splitlines():
        m = re.match(r"\s*([\d.]+)%\s+(\S+)\s+\[\.\]\s+(\S+)", line)
        if m:
            out[(m.group(2), m.group(3))] += float(m.group(1))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--fmu-dir", type=Path, default=Path("build/fmu"))
    ap.add_argument("--variant", default="H2Poster")
    ap.add_argument("--scenario", default="wrap1")
    ap.add_argument("--dt", type=float, default=0.01)
    ap.add_argument("--mode", default="hold", choices=["hold", "ramp"])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--top", type=int, default=12, help="symbols listed (default 12)")
    ap.add_argument("--out", type=Path, help="also write the tables to this Markdown file")
    args = ap.parse_args(argv)
    if shutil.which("perf") is None:
        ap.error("perf not found: this benchmark samples with Linux perf (apt-get install "
                 "linux-perf)")
    fmu = args.fmu_dir / f"{args.variant}.fmu"
    if not fmu.is_file():
        ap.error(f"--fmu-dir {args.fmu_dir}: no {fmu.name} (h2plant build-fmu -o {args.fmu_dir})")
    with zipfile.ZipFile(fmu) as z:
        src_name = f"sources/{args.variant}_casadi.c"
        if src_name not in z.namelist():
            ap.error(f"{fmu}: no {src_name} (an FMU built by h2plant build-fmu ships it)")
        names = function_names(z.read(src_name).decode(), args.variant)
    profile = [sys.executable, str(HERE / "solver_profile.py"), "--fmu-dir", str(args.fmu_dir),
               "--variant", args.variant, "--scenario", args.scenario, "--dt", str(args.dt),
               "--mode", args.mode, "--duration", str(args.duration), "--repeat",
               str(args.repeat), *sum((["--set", s] for s in args.set), [])]
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "perf.data"
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        rec = subprocess.run(["perf", "record", "-q", "-F", "2000", "-o", str(data), *profile],
                             capture_output=True, text=True, env=env)
        if rec.returncode != 0:
            sys.stderr.write(rec.stderr)
            raise SystemExit(f"perf record failed (exit {rec.returncode}); see above")
        rep = subprocess.run(["perf", "report", "-i", str(data), "--stdio", "--no-children",
                              "--sort", "dso,symbol"], capture_output=True, text=True)
    samples = parse_report(rep.stdout)
    lib = f"{args.variant}.so"
    own = {k: v for k, v in samples.items() if k[0] == lib or k[0].startswith("libm")}
    total = sum(own.values())
    if total <= 0:
        raise SystemExit(f"no samples in {lib}: is perf allowed to sample this process?")
    groups: Counter = Counter()
    symbols: Counter = Counter()
    for (dso, sym), pct in own.items():
        g = "libm (sin, exp, pow, ... from the model)" if dso.startswith("libm") else \
            group_of(sym, names.get(sym), args.variant)
        groups[g] += pct
        symbols[(sym, names.get(sym, ""), g)] += pct
    head = (f"# cost_breakdown: {args.variant} {args.scenario} at {args.dt * 1e3:g} ms "
            f"({args.mode}), {args.duration:g} s x {args.repeat}"
            + (f", --set {' '.join(args.set)}" if args.set else " at the defaults"))
    lines = [head, "",
             f"Date {time.strftime('%Y-%m-%d %H:%M:%S %Z')}, {platform.node()}, "
             f"{os.cpu_count()} CPUs, load average at the end "
             + " ".join(f"{x:.2f}" for x in os.getloadavg()) + "; command `python "
             "benchmarks/cost_breakdown.py " + " ".join(argv if argv is not None else sys.argv[1:])
             + "`. Shares of the perf samples in the FMU library and libm "
             f"({total:.1f} % of all samples of the run; the rest is Python, fmpy and the "
             "start-up).", "",
             "| group | share of the FMU's CPU |", "|---|---|"]
    for g, pct in groups.most_common():
        lines.append(f"| {g} | {100 * pct / total:.1f} % |")
    lines += ["", "| symbol | model function | group | share |", "|---|---|---|---|"]
    for (sym, fn, g), pct in symbols.most_common(args.top):
        lines.append(f"| `{sym}` | {fn or ''} | {g} | {100 * pct / total:.1f} % |")
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
