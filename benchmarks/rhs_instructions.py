"""Machine instructions per right-hand side of each FMU's generated model, counted by valgrind.

Timings on a shared VM move by 2x from run to run (``eval_bench.c`` gave 20-37 us for one and
the same H2Road ODE within a minute); instruction counts do not. For each ``<variant>.fmu`` in
``--fmu-dir`` (and in ``--baseline`` for a ratio), this compiles the FMU's own generated C
with a small driver that evaluates ``h2g_ode`` at an off-equilibrium state (the initial
equilibrium + 1 % of each nominal), runs it under ``valgrind --tool=callgrind`` for 10 and for
110 evaluations and reports the difference / 100 (start-up removed), with the largest model
functions (inclusive instructions, named from the ``/* name:(...) */`` comments of the
generated source): what one ``fmi2GetDerivatives`` costs in the model.

FMUs of this build keep the right-hand side in ``sources/<id>_casadi_hot.c`` with its
parameter part apart (``h2g_par``, evaluated once before the loop, as the FMU does once per
parameter change; ``h2g_ode`` takes it as a fourth argument); older FMUs have it in
``sources/<id>_casadi.c`` with three arguments. Each is compiled with the flags of the build
that made it, unless ``--flags`` / ``--baseline-flags`` say otherwise (to measure one lever at
a time: the same sources at other flags). Example::

    python benchmarks/rhs_instructions.py --fmu-dir build/fmu --baseline build/fmu_a \\
        --out benchmarks/RESULTS_rhs.md
"""

from __future__ import annotations

import argparse
import datetime
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
int main(int argc, char **argv)
{
    int nx, nu, np, nref, i, k, reps = atoi(argv[2]);
    double *x, *u, *p, *xd;
    FILE *f = fopen(argv[1], "r");
    casadi_int a = 0, r = 0, iw = 0, w = 0;
    if (!f || fscanf(f, "%d %d %d %d", &nx, &nu, &np, &nref) != 4) return 2;
    x = calloc(nx + 1, 8); u = calloc(nu + 1, 8); p = calloc(np + 1, 8); xd = calloc(nx + 1, 8);
    for (i = 0; i < nx; ++i) if (fscanf(f, "%lf", &x[i]) != 1) return 2;
    for (i = 0; i < nu; ++i) if (fscanf(f, "%lf", &u[i]) != 1) return 2;
    for (i = 0; i < np; ++i) if (fscanf(f, "%lf", &p[i]) != 1) return 2;
    fclose(f);
    h2g_ode_work(&a, &r, &iw, &w);
#ifdef H2_HAS_PAR
    { /* the parameter part, once (the FMU: once per parameter change) */
        casadi_int a2 = 0, r2 = 0, iw2 = 0, w2 = 0;
        h2g_par_work(&a2, &r2, &iw2, &w2);
        if (a2 > a) a = a2;
        if (r2 > r) r = r2;
        if (iw2 > iw) iw = iw2;
        if (w2 > w) w = w2;
    }
#endif
    {
        const casadi_real **arg = calloc(a + 1, sizeof(*arg));
        casadi_real **res = calloc(r + 1, sizeof(*res));
        casadi_int *iwv = calloc(iw + 1, sizeof(casadi_int));
        casadi_real *wv = calloc(w + 1, sizeof(casadi_real));
#ifdef H2_HAS_PAR
        casadi_real *pd = calloc(h2g_par_sparsity_out(0)[0] + 1, sizeof(casadi_real));
        arg[0] = p; res[0] = pd;
        if (h2g_par(arg, res, iwv, wv, 0)) return 3;
#endif
        for (k = 0; k < reps; ++k) {
            arg[0] = x; arg[1] = u; arg[2] = p; res[0] = xd;
#ifdef H2_HAS_PAR
            arg[3] = pd;
#endif
            if (h2g_ode(arg, res, iwv, wv, 0)) return 3;
        }
    }
    printf("%.17g\n", xd[0]);
    return 0;
}
"""


def _callgrind(exe: Path, values: Path, reps: int, out: Path) -> int:
    r = subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(exe),
                        str(values), str(reps)], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"valgrind on {exe.name} failed ({r.returncode}): {r.stderr[-500:]}")
    m = re.search(r"Collected : (\d+)", r.stderr)
    if not m:
        raise RuntimeError(f"no instruction count in valgrind's output: {r.stderr[-500:]}")
    return int(m.group(1))


#: flags of the generated right-hand side in builds before the hot file (benchmarks/RESULTS_rhs.md)
OLD_FLAGS = ["-O1"]


def rhs_source(fmu_sources: Path, variant: str) -> tuple[Path, bool]:
    """The generated file holding ``h2g_ode`` and whether it has the parameter part apart."""
    hot = fmu_sources / f"{variant}_casadi_hot.c"
    return (hot, True) if hot.is_file() else (fmu_sources / f"{variant}_casadi.c", False)


def count(fmu: Path, top: int = 6, flags: list[str] | None = None) -> dict:
    """``{"per_ode": instructions per h2g_ode, "top": [(model function, per ODE), ...],
    "flags": the optimisation flags used}``; ``flags`` None: the build's own."""
    from cost_breakdown import function_names
    from fmu_benchmark import write_eval_point

    from h2plant.fmu.build import C_FLAGS, HOT_FLAGS
    from h2plant.plant import VARIANTS

    variant = fmu.stem
    tmp = Path(tempfile.mkdtemp(prefix="rhs_instr_"))
    try:
        zipfile.ZipFile(fmu).extractall(tmp)
        src = tmp / "sources"
        (tmp / "driver.c").write_text(DRIVER)
        gen, has_par = rhs_source(src, variant)
        own = [f for f in (HOT_FLAGS if has_par else OLD_FLAGS) if f.startswith("-O")
               or f.startswith("-f")]
        opt = list(flags) if flags is not None else own
        base = [f for f in C_FLAGS if not f.startswith("-O")]
        subprocess.run(["gcc", *base, *opt, "-w", "-c", str(gen), "-o", str(tmp / "gen.o")],
                       check=True, capture_output=True)
        subprocess.run(["gcc", "-O2", "-g", *(["-DH2_HAS_PAR"] if has_par else []), "-include",
                        str(gen.with_suffix(".h")), str(tmp / "driver.c"), str(tmp / "gen.o"),
                        "-lm", "-o", str(tmp / "drv")], check=True, capture_output=True)
        values = write_eval_point(VARIANTS[variant](), {}, tmp / "values.txt")
        n10 = _callgrind(tmp / "drv", values, 10, tmp / "cg10")
        n110 = _callgrind(tmp / "drv", values, 110, tmp / "cg110")
        names = function_names(gen.read_text(), variant)
        if has_par:  # the hot file's internal symbols carry its own prefix
            names = {k.replace(f"{variant}_casadi_", f"{variant}_casadi_hot_", 1): v
                     for k, v in names.items()}
        report = subprocess.run(["callgrind_annotate", "--inclusive=yes", str(tmp / "cg110")],
                                capture_output=True, text=True, check=True).stdout
        rows = []
        for line in report.splitlines():
            m = re.match(r"\s*([\d,]+) \([\s\d.]+%\)\s+(?:\S*:)?(\w+) \[", line)
            if m and m.group(2) in names:
                rows.append((names[m.group(2)], int(m.group(1).replace(",", "")) / 110))
        seen, top_rows = set(), []
        for name, n in sorted(rows, key=lambda r: -r[1]):
            if name not in seen and name not in (f"{variant}_ode", "ode"):
                seen.add(name)
                top_rows.append((name, n))
        return {"per_ode": (n110 - n10) / 100.0, "top": top_rows[:top], "flags": opt}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--fmu-dir", type=Path, required=True, help="folder with <variant>.fmu files")
    ap.add_argument("--baseline", type=Path, help="folder with the FMUs to compare against")
    ap.add_argument("--variant", nargs="+", default=None,
                    help="variants (default: every .fmu in --fmu-dir)")
    ap.add_argument("--flags", help="optimisation flags for the FMUs of --fmu-dir instead of "
                    "their build's (e.g. \"-O1\")")
    ap.add_argument("--baseline-flags", help="the same for --baseline")
    ap.add_argument("--out", type=Path, help="also write the table to this Markdown file")
    a = ap.parse_args(argv)
    if shutil.which("valgrind") is None:
        ap.error("valgrind is not installed (apt install valgrind)")
    if not a.fmu_dir.is_dir():
        ap.error(f"--fmu-dir {a.fmu_dir}: not a folder")
    from h2plant.plant import VARIANTS

    variants = a.variant or sorted(f.stem for f in a.fmu_dir.glob("*.fmu"))
    if not variants:
        ap.error(f"--fmu-dir {a.fmu_dir}: no .fmu files")
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        ap.error(f"variant(s) {', '.join(unknown)}: not h2plant variants "
                 f"(expected some of {', '.join(VARIANTS)})")
    if a.baseline is not None:
        missing = [v for v in variants if not (a.baseline / f"{v}.fmu").is_file()]
        if missing:
            ap.error(f"--baseline {a.baseline}: no {', '.join(m + '.fmu' for m in missing)}")
    lines = ["| variant | instructions per ODE | flags | baseline | its flags | ratio | largest "
             "functions (inclusive, per ODE) |", "|---|---|---|---|---|---|---|"]
    for v in variants:
        fmu = a.fmu_dir / f"{v}.fmu"
        if not fmu.is_file():
            ap.error(f"--variant {v}: no {fmu}")
        c = count(fmu, flags=a.flags.split() if a.flags else None)
        base = (count(a.baseline / f"{v}.fmu", flags=a.baseline_flags.split()
                      if a.baseline_flags else None) if a.baseline else None)
        top = ", ".join(f"{n} {k:.0f}" for n, k in c["top"])
        b_txt = f"{base['per_ode']:.0f} | {' '.join(base['flags'])}" if base else " | "
        r_txt = f"{base['per_ode'] / c['per_ode']:.2f}" if base else ""
        lines.append(f"| {v} | {c['per_ode']:.0f} | {' '.join(c['flags'])} | {b_txt} | {r_txt} "
                     f"| {top} |")
        print(lines[-1], flush=True)
    cmd = "python benchmarks/rhs_instructions.py " + " ".join(argv if argv is not None else sys.argv[1:])
    commit = subprocess.run(["git", "-C", str(HERE), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip() or "unknown"
    head = [
        "# Instructions per right-hand side (valgrind callgrind)", "",
        f"Written by `{cmd}`; do not edit by hand. "
        f"{datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC, {platform.machine()}, "
        f"Python {platform.python_version()}, code at commit {commit}. Ratio = baseline / this (above 1: fewer instructions now).",
        "",
    ]
    if a.out:
        a.out.write_text("\n".join(head + lines) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
