"""``h2plant build-fmu``: build the FMU variants of ``h2plant.plant.VARIANTS``.

Light at import; CasADi and the build machinery are imported inside :func:`run`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import positive_int

VARIANT_NAMES = ("H2Poster", "H2Road", "RefPoster", "RefRoad")  # h2plant.plant.VARIANT_TABLE


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--variant", action="extend", nargs="+", metavar="NAME",
        help="variant(s) to build, several values and/or repeated "
        f"({', '.join(VARIANT_NAMES)}); default: all",
    )
    parser.add_argument(
        "-o", "--out", type=Path, default=Path("build/fmu"),
        help="output folder for the .fmu files (default: build/fmu)",
    )
    parser.add_argument(
        "-j", "--jobs", type=positive_int, default=None,
        help="parallel compiler processes, at least 1 (default: number of CPUs)",
    )
    parser.add_argument("--list", action="store_true", help="list the variants and exit")


def _variants() -> list[str]:
    try:
        from h2plant.plant import VARIANTS
    except ImportError as exc:
        raise ValueError(
            f"h2plant.plant.VARIANTS is not available ({exc}); expected a dict name -> "
            "zero-argument callable returning a PlantSpec"
        ) from exc
    return list(VARIANTS)


def run(args: argparse.Namespace) -> int:
    import sys

    from ..cli import UserError, check_output_dir, new_output_dir

    if args.list:
        for name in _variants():
            print(name)
        return 0
    known = _variants()
    names = list(dict.fromkeys(args.variant or known))  # each once, in the order given
    unknown = [n for n in names if n not in known]
    if unknown:
        raise UserError(f"--variant {' '.join(unknown)}: unknown variant; expected one of "
                        f"{', '.join(known)}")
    check_output_dir(args.out)
    from ..progress import status
    from .build import build_variants

    with new_output_dir(args.out):
        results = build_variants(names, args.out, jobs=args.jobs, log=status)
    t_specs = results[0].seconds.get("spec", 0.0) if results else 0.0
    print(f"{'FMU':<28} {'codegen':>8} {'C lines':>8} {'compile':>8} {'link':>6}  file")
    for r in results:
        own = max((v for k, v in r.seconds.items()
                   if k.startswith("compile:") and k.endswith("_casadi.c")), default=0.0)
        print(f"{r.identifier:<28} {r.seconds['codegen']:8.2f} {r.generated_lines:8d} "
              f"{own:8.2f} {r.seconds['link']:6.2f}  {r.fmu}")
    pool = results[0].seconds.get("compile_pool_wall", 0.0) if results else 0.0
    print(f"building the specs {t_specs:.2f} s, parallel compile {pool:.2f} s")
    sys.stdout.flush()
    return 0
