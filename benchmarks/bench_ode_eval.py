"""Microseconds per evaluation of the generated model functions, timed in C.

For each model (the car on the poster and on the road; the plant variants once they exist) this
generates C for the ODE right-hand side and its exact state Jacobian with CasADi, compiles a
small timing driver with gcc -O2, and reports the mean time per call over many calls (no Python
in the loop), with the size of the generated code. Usage::

    python benchmarks/bench_ode_eval.py [--models car_poster car_road ...] [--calls N]
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

DRIVER = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "gen.h"
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }
static const double X0[] = {%(x0)s};
#define TIME(F, LABEL) do { \
    casadi_int na, nr, niw, nw; F##_work(&na, &nr, &niw, &nw); \
    const double **arg = malloc(sizeof(double*) * (na > 1 ? na : 1)); \
    double **res = malloc(sizeof(double*) * (nr > 1 ? nr : 1)); \
    casadi_int *iw = malloc(sizeof(casadi_int) * (niw + 1)); double *w = malloc(sizeof(double) * (nw + 1)); \
    double *out = malloc(sizeof(double) * %(nout)d); arg[0] = X0; res[0] = out; \
    for (int k = 0; k < 10; k++) F(arg, res, iw, w, 0); \
    int n = %(calls)d; double t0 = now(); for (int k = 0; k < n; k++) F(arg, res, iw, w, 0); \
    printf("%%s %%.4f\n", LABEL, (now() - t0) / n * 1e6); free(arg); free(res); free(iw); free(w); free(out); } while (0)
int main(void) { TIME(bench_ode, "ode"); TIME(bench_jac, "jac"); return 0; }
"""


def time_model(ode: ca.Function, x0: np.ndarray, calls: int = 20000) -> dict:
    """Time ``ode(x)`` (one input, the state) and its state Jacobian in C."""
    x = ca.MX.sym("x", ode.sparsity_in(0))
    f = ca.Function("bench_ode", [x], [ode(x)], {"max_num_dir": 1})
    J = ca.Function("bench_jac", [x], [ca.densify(ca.jacobian(f(x), x))], {"max_num_dir": 1})
    nx = x.numel()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        cg = ca.CodeGenerator("gen.c", {"with_header": True})
        cg.add(f)
        cg.add(J)
        cg.generate(str(tmp) + "/")
        lines = sum(1 for _ in open(tmp / "gen.c"))
        (tmp / "main.c").write_text(
            DRIVER % {"x0": ",".join(repr(float(v)) for v in x0), "nout": nx * nx, "calls": calls}
        )
        t0 = time.perf_counter()
        subprocess.run(
            [
                "gcc",
                "-O2",
                "-o",
                str(tmp / "bench"),
                str(tmp / "main.c"),
                str(tmp / "gen.c"),
                "-lm",
            ],
            check=True,
        )
        t_compile = time.perf_counter() - t0
        out = subprocess.run(
            [str(tmp / "bench")], capture_output=True, text=True, check=True
        ).stdout
    times = {k: float(v) for k, v in (line.split() for line in out.strip().splitlines())}
    return {
        "nx": nx,
        "lines": lines,
        "compile_s": t_compile,
        "ode_us": times["ode"],
        "jac_us": times["jac"],
    }


def _car(rig):
    from h2plant.vehicle import car

    m = car(rig)
    x0 = m.equilibrium()
    x = ca.MX.sym("x", len(x0))
    return ca.Function(f"car_{rig}", [x], [m.ode(x, m.u0, m.p0)]), x0


MODELS = {"car_poster": lambda: _car("poster"), "car_road": lambda: _car("road")}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    ap.add_argument("--calls", type=int, default=20000, help="calls per timing (default 20000)")
    args = ap.parse_args(argv)
    print(
        f"# {time.strftime('%Y-%m-%d')} {platform.node()} {platform.processor() or platform.machine()}"
        f" Python {platform.python_version()} CasADi {ca.__version__}"
    )
    print(
        f"{'model':<12} {'nx':>4} {'C lines':>8} {'gcc -O2 [s]':>11} {'ode [us]':>9} {'jac [us]':>9} {'jac/ode':>7}"
    )
    for name in args.models:
        f, x0 = MODELS[name]()
        r = time_model(f, x0, args.calls)
        print(
            f"{name:<12} {r['nx']:>4} {r['lines']:>8} {r['compile_s']:>11.1f} {r['ode_us']:>9.2f} "
            f"{r['jac_us']:>9.1f} {r['jac_us'] / r['ode_us']:>7.1f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
