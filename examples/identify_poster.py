"""Identify four parameters of the Kinetic H2 car from synthetic 4-poster rig data, end to end.

What it shows: how rig data go into ``h2plant identify`` and what comes out. It

1. builds (or reuses) the H2Poster FMU;
2. makes two random 4-poster tests (posts 0.5-18 Hz at 4 mm RMS, 8 s each; currents 0.3/0.6 A
   in one, 1.0/1.6 A in the other) and "measures" them on the FMU with the accumulator gas
   volume, the chamber-line bore, the CES section scale and the front spring rate moved off
   their defaults (the truth below), adding sensor noise of 0.1 m/s2, 0.5 mm and 10 kPa;
3. writes ``examples/identify_poster.toml`` next to the data and runs ``h2plant identify`` on it;
4. compares the estimates and their 95 % intervals with the truth.

Run from any folder (a few minutes on 2 cores: 136 FMU runs, 553 s of worker time, 286 s
wall, measured on a loaded machine after the merge of main; report.md's Cost section gives
yours)::

    python examples/identify_poster.py --out results/identify_poster

``--duration`` sets the length of each test (s), ``--workers`` the parallel FMU runs.
"""

from __future__ import annotations

import argparse
import csv
import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
TRUTH = {  # the "real car": each parameter off its FMU default
    "accumulator.V0": 8.5e-4 * 1.06,     # m3, default 0.85 L
    "chamber_line.bore": 0.016 * 0.96,   # m, default 16 mm
    "ces.area_scale": 1.08,              # 1, default 1
    "front.spring_rate": 5.0e4 * 0.95,   # N/m, default 50 kN/m
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("results/identify_poster"))
    ap.add_argument("--duration", type=float, default=8.0, help="length of each test [s]")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--seed", type=int, default=1, help="noise and programme seed")
    args = ap.parse_args(argv)

    from h2plant.cli import main as h2plant
    from h2plant.identify.programme import write_synthetic
    from h2plant.modeldata import tomllib
    from h2plant.scenarios.runner import ensure_fmus, fmu_dir

    fmu = ensure_fmus(["H2Poster"], fmu_dir())["H2Poster"]
    template = HERE / "identify_poster.toml"
    doc = tomllib.loads(template.read_text())  # its [outputs]: what to measure, at what noise
    noise = doc["outputs"]
    args.out.mkdir(parents=True, exist_ok=True)
    data = args.out / "identify_poster_data"
    print(f"making the synthetic rig data in {data} (truth: "
          + ", ".join(f"{k} = {v:.5g}" for k, v in TRUTH.items()) + ")", file=sys.stderr)
    for name, currents, k in (("poster_soft", (0.3, 0.6), 0), ("poster_firm", (1.0, 1.6), 1)):
        write_synthetic(data / f"{name}.csv", fmu, duration=args.duration, noise=noise,
                        params=TRUTH, seed=args.seed + k, currents=currents,
                        current_period=args.duration / 2)
    spec_path = args.out / "identify_poster.toml"
    shutil.copyfile(template, spec_path)
    fit = args.out / "fit"
    cmd = ["identify", str(spec_path), "--out", str(fit)]
    if args.workers:
        cmd += ["--workers", str(args.workers)]
    print("h2plant " + " ".join(cmd), file=sys.stderr)
    code = h2plant(cmd)
    if code not in (0, 1) or not (fit / "estimates.csv").is_file():
        return code
    print(f"\n{'parameter':<20} {'truth':>11} {'estimate':>11} {'std err':>9} "
          f"{'95 % interval':>25}  covers")
    covered = 0
    with open(fit / "estimates.csv") as fh:
        for row in csv.DictReader(fh):
            p, est, lo, hi = row["parameter"], float(row["estimate"]), float(row["ci_low"]), \
                float(row["ci_high"])
            ok = lo <= TRUTH[p] <= hi
            covered += ok
            print(f"{p:<20} {TRUTH[p]:11.5g} {est:11.5g} {float(row['std_error']):9.2g} "
                  f"{lo:12.6g} .. {hi:<11.6g} {'yes' if ok else 'NO'}")
    print(f"\n{covered} of {len(TRUTH)} intervals hold the truth; report: {fit / 'report.md'}")
    return code


if __name__ == "__main__":
    sys.exit(main())
