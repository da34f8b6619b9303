"""Digest of the FMUs' outputs on the paper's experiments, to show that a change is bitwise neutral.

Runs every experiment x case of every scenario (``h2plant paper``'s runs) on the FMUs in
``--fmu-dir`` and writes, per run, the SHA-256 of the raw float64 bytes of its time grid and its
outputs (not the rounded CSV). ``--compare A.json B.json`` prints the runs that differ and
exits 1 if any does.

    python ci/fmu_output_digest.py --fmu-dir build/fmu --out /tmp/before.json
    ... change, rebuild ...
    python ci/fmu_output_digest.py --fmu-dir build/fmu --out /tmp/after.json
    python ci/fmu_output_digest.py --compare /tmp/before.json /tmp/after.json
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path


def digest(fmu_dir: Path, jobs: int | None) -> dict[str, dict]:
    import numpy as np

    from h2plant.scenarios.runner import VARIANTS, run_scenario
    from h2plant.scenarios.spec import load_scenario, scenario_names

    fmus = {v: fmu_dir / f"{v}.fmu" for v in VARIANTS}
    missing = [str(p) for p in fmus.values() if not p.is_file()]
    if missing:
        raise SystemExit(f"--fmu-dir {fmu_dir}: missing {', '.join(missing)}")
    out: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in scenario_names():
            for r in run_scenario(load_scenario(name), tmp, fmus, jobs=jobs):
                y = np.ascontiguousarray(r.y, dtype=np.float64)
                t = np.ascontiguousarray(r.t, dtype=np.float64)
                out[f"{name}/{r.experiment}/{r.case}"] = {
                    "names": list(r.names),
                    "shape": list(y.shape),
                    "sha256": hashlib.sha256(t.tobytes() + y.tobytes()).hexdigest(),
                }
    return out


def compare(a: Path, b: Path) -> int:
    da, db = json.loads(a.read_text()), json.loads(b.read_text())
    bad = 0
    for key in sorted(set(da) | set(db)):
        if key not in da or key not in db:
            print(f"{key}: only in {a if key in da else b}")
            bad += 1
        elif da[key] != db[key]:
            what = "names" if da[key]["names"] != db[key]["names"] else "values"
            print(f"{key}: {what} differ")
            bad += 1
    print(f"{len(set(da) | set(db))} runs, {bad} differ")
    return 1 if bad else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmu-dir", type=Path, help="folder with the four FMUs")
    ap.add_argument("--out", type=Path, help="JSON file to write")
    ap.add_argument("--jobs", type=int, default=None, help="parallel runs (default: cores)")
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"))
    args = ap.parse_args(argv)
    if args.compare:
        return compare(*args.compare)
    if not (args.fmu_dir and args.out):
        ap.error("give --fmu-dir and --out, or --compare A B")
    d = digest(args.fmu_dir, args.jobs)
    args.out.write_text(json.dumps(d, indent=1, sort_keys=True))
    print(f"{len(d)} runs digested into {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
