"""``h2plant build-fmu``: build the FMU variants of ``h2plant.plant.VARIANTS``.

Light at import (the command-line parser imports every command module); CasADi and the build
machinery are imported inside :func:`run`.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--variant", action="append", metavar="NAME",
        help="variant to build (repeatable); default: all of h2plant.plant.VARIANTS",
    )
    parser.add_argument(
        "-o", "--out", type=Path, default=Path("build/fmu"),
        help="output folder for the .fmu files (default: build/fmu)",
    )
    parser.add_argument(
        "-j", "--jobs", type=int, default=None,
        help="parallel compiler processes (default: number of CPUs)",
    )
    parser.add_argument("--list", action="store_true", help="list the variants and exit")


def _variants() -> dict:
    try:
        from h2plant.plant import VARIANTS
    except ModuleNotFoundError as exc:
        if exc.name in ("h2plant.plant",):
            raise ValueError(
                "h2plant.plant is not available yet: build-fmu needs h2plant.plant.VARIANTS "
                "(a dict name -> zero-argument callable returning a PlantSpec)"
            ) from exc
        raise
    except ImportError as exc:
        raise ValueError(
            f"h2plant.plant does not define VARIANTS ({exc}); expected a dict name -> "
            "zero-argument callable returning a PlantSpec"
        ) from exc
    return dict(VARIANTS)


def run(args: argparse.Namespace) -> int:
    import time

    variants = _variants()
    if args.list:
        for name in variants:
            print(name)
        return 0
    names = args.variant or list(variants)
    unknown = [n for n in names if n not in variants]
    if unknown:
        raise ValueError(f"unknown variant(s) {', '.join(unknown)}; known: "
                         f"{', '.join(variants)}")
    from .build import build_fmus

    tic = time.perf_counter()
    specs = [variants[n]() for n in names]
    t_specs = time.perf_counter() - tic
    results = build_fmus(specs, args.out, jobs=args.jobs)
    total = time.perf_counter() - tic
    print(f"{'FMU':<28} {'codegen':>8} {'C lines':>8} {'compile':>8} {'link':>6}  file")
    for r in results:
        own = max((v for k, v in r.seconds.items()
                   if k.startswith("compile:") and k.endswith("_casadi.c")), default=0.0)
        print(f"{r.identifier:<28} {r.seconds['codegen']:8.2f} {r.generated_lines:8d} "
              f"{own:8.2f} {r.seconds['link']:6.2f}  {r.fmu}")
    pool = results[0].seconds.get("compile_pool_wall", 0.0) if results else 0.0
    print(f"building the specs {t_specs:.2f} s, parallel compile {pool:.2f} s, total "
          f"{total:.2f} s")
    return 0
