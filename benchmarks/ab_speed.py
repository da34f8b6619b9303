"""Paired speed comparison of two builds of the same FMU variants: A and B alternated.

Single benchmark runs on this project's 2-core VM differ by up to 1.5x between two quiet runs
with identical step counts (benchmarks/RESULTS.md), which hides a 10-20 % change. This runs
the FMUs of two folders *alternately* (A, B, A, B, ...) on the same scenario (inputs held over
each communication step), so that slow
phases of the machine hit both, and reports the CPU inside ``fmi2DoStep`` per run (the same
measurement as ``benchmarks/solver_profile.py``, whose ``run_once`` it uses), the median of
each, the median of the paired ratios B/A with its min and max, and the solver's step counts
of each build from one logged run (equal counts: the difference is the cost per step).

    python benchmarks/ab_speed.py --a /tmp/fmu_before --b build/fmu \\
        --case H2Poster:wrap1:0.01 --case H2Road:bump:0.01 --pairs 7
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # see solver_profile.py

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import solver_profile as SP  # noqa: E402


def parse_case(text: str):
    parts = text.split(":")
    if len(parts) not in (3, 4):
        raise argparse.ArgumentTypeError(
            f"--case {text!r}: expected VARIANT:SCENARIO:DT[:DURATION], e.g. H2Poster:wrap1:0.01")
    variant, name, dt = parts[:3]
    if name not in SP.SCENARIOS:
        raise argparse.ArgumentTypeError(
            f"--case {text!r}: scenario {name!r} is not one of {', '.join(SP.SCENARIOS)}")
    try:
        dt_f = float(dt)
        duration = float(parts[3]) if len(parts) == 4 else None
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--case {text!r}: DT and DURATION must be numbers") from None
    if not dt_f > 0 or (duration is not None and not duration > 0):
        raise argparse.ArgumentTypeError(f"--case {text!r}: DT and DURATION must be > 0")
    return variant, name, dt_f, duration


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog=__doc__.split("\n\n", 1)[1])
    ap.add_argument("--a", type=Path, required=True, help="folder of the 'before' FMUs")
    ap.add_argument("--b", type=Path, required=True, help="folder of the 'after' FMUs")
    ap.add_argument("--case", type=parse_case, action="append", required=True,
                    metavar="VARIANT:SCENARIO:DT[:DURATION]",
                    help=f"repeatable; scenarios: {', '.join(SP.SCENARIOS)}")
    ap.add_argument("--pairs", type=int, default=7, help="A/B pairs per case (default 7)")
    args = ap.parse_args(argv)
    if args.pairs < 1:
        ap.error(f"--pairs {args.pairs}: expected at least 1")
    from fmpy import extract

    for variant, name, *_ in args.case:
        rigs = SP.SCENARIOS[name][0]
        if SP.rig_of(variant) not in rigs:
            ap.error(f"--case {variant}:{name}: {name} runs on the {' and '.join(rigs)} rig, "
                     f"{variant} is a {SP.rig_of(variant)} variant")
    for folder in (args.a, args.b):
        for variant, *_ in args.case:
            if not (folder / f"{variant}.fmu").is_file():
                ap.error(f"{folder / f'{variant}.fmu'} not found")
    print(f"# A/B speed: A = {args.a}, B = {args.b}")
    print(f"\n{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}, {platform.node()}, "
          f"{os.cpu_count()} CPUs, load average at start "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}; command `python benchmarks/"
          f"ab_speed.py {' '.join(sys.argv[1:] if argv is None else argv)}`\n")
    print("| case | A CPU per run [ms] median | B median | B/A paired median (min..max) | "
          "A steps / f / J / LU | B steps / f / J / LU |")
    print("|---|---|---|---|---|---|")
    for variant, name, dt, duration in args.case:
        duration = duration or SP.SCENARIOS[name][1]
        fmus = {k: d / f"{variant}.fmu" for k, d in (("A", args.a), ("B", args.b))}
        trees = {k: extract(str(p)) for k, p in fmus.items()}
        counts = {}
        for k in ("A", "B"):
            _, st = SP.run_once(fmus[k], trees[k], variant, name, dt, "hold", duration, {}, True)
            counts[k] = "/".join(str(st.get(c, "?")) for c in ("steps", "f", "J", "LU"))
        cpu = {"A": [], "B": []}
        for _ in range(args.pairs):
            for k in ("A", "B"):
                c, _ = SP.run_once(fmus[k], trees[k], variant, name, dt, "hold", duration, {},
                                   False)
                cpu[k].append(c)
        ratios = [b / a for a, b in zip(cpu["A"], cpu["B"])]
        print(f"| {variant} {name} {duration:g} s at {dt * 1e3:g} ms | "
              f"{statistics.median(cpu['A']) * 1e3:.0f} | {statistics.median(cpu['B']) * 1e3:.0f} "
              f"| {statistics.median(ratios):.3f} ({min(ratios):.3f}..{max(ratios):.3f}) | "
              f"{counts['A']} | {counts['B']} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
