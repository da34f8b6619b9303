"""Benchmark of ``h2plant sweep``: parallel efficiency, overhead per run, a killed worker.

    python benchmarks/sweep_benchmark.py [--runs 12] [--scenario curving/curving_5deg]
                                         [--fmu-dir build/fmu] [--out benchmarks/RESULTS_sweep.md]

One Latin hypercube over the accumulator volume and precharge on one experiment (default:
the paper's entry curving at 5 deg, 10 s simulated), run four times into fresh folders:

1. local worker processes, 1 worker;
2. local worker processes, 2 workers: parallel efficiency ``T1 / (2 T2)`` (target >= 80 %);
3. a dask LocalCluster with 2 workers;
4. the same LocalCluster sweep with one worker process killed (SIGKILL) after the second run
   finished: every run must come back exactly once, with the same KPIs as in 1.

Overhead per run: everything the sweep spends besides the FMU's own work (the time inside
fmi2SetReal/Initialize/DoStep/GetReal, ``sim_time`` of each row), relative to it. Per run
(target <= 5 %): on 1 worker the runs follow each other, so the time from the end of the first
run to the end of the last holds runs 2..n plus everything the sweep spends on them (dispatch, fmi2Reset, KPIs,
storing the row, the progress bar, as far as they hold the worker up):
``(finished_n - finished_1) / sum(sim_time of runs 2..n) - 1``, ``finished`` being the
worker's clock at the end of each run.
The one-time start-up (worker processes, imports, FMU extraction and instantiation) is
reported apart, and so is the total overhead with it included.
Writes the table to ``--out`` with the machine, the date and the arguments.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import sys
import tempfile
import textwrap
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def _cpu() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=12, help="runs per sweep (default 12)")
    ap.add_argument("--scenario", default="curving/curving_5deg",
                    help="the experiment (default curving/curving_5deg)")
    ap.add_argument("--fmu-dir", type=Path, default=None, help="use the FMUs in this folder as "
                    "they are (default: build/fmu, built if missing or stale)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "RESULTS_sweep.md")
    args = ap.parse_args(argv)

    from distributed import Client, LocalCluster

    from h2plant.scenarios.runner import ensure_fmus, fmu_dir
    from h2plant.sweep.driver import run_sweep
    from h2plant.sweep.spec import load_spec
    from h2plant.sweep.store import read_results

    tmp = Path(tempfile.mkdtemp(prefix="h2plant_sweep_bench_"))
    spec_file = tmp / "bench.toml"
    spec_file.write_text(textwrap.dedent(f"""
        variant = "H2"
        scenario = "{args.scenario}"
        method = "lhs"
        samples = {args.runs}
        seed = 11
        kpis = ["roll_peak", "pressure_peak", "tyre_load_rms_rel"]
        [parameters]
        "accumulator.V0" = [0.5e-3, 1.2e-3]
        "accumulator.p0" = [0.8e6, 1.6e6]
        """))
    spec = load_spec(spec_file)
    if args.fmu_dir is None:
        fmus = ensure_fmus(spec.variants, fmu_dir(None))
    else:
        fmus = {v: args.fmu_dir / f"{v}.fmu" for v in spec.variants}
        missing = [str(p) for p in fmus.values() if not p.is_file()]
        if missing:
            ap.error(f"--fmu-dir {args.fmu_dir}: no {', '.join(missing)}")
    load0 = os.getloadavg()
    quiet = open(os.devnull, "w")
    res = {}

    def sweep(name, on_row=None, **kw):
        out = tmp / name
        times = []  # (time, hash) of each stored result, in completion order

        def stamp(row):
            times.append((time.perf_counter(), row["input_hash"]))
            if on_row is not None:
                on_row(row)

        tic = time.perf_counter()
        rep = run_sweep(spec, fmus, out, stream=quiet, on_row=stamp, **kw)
        el = time.perf_counter() - tic
        rows = read_results(out).to_pylist()
        res[name] = {"elapsed": el, "rows": rows, "failed": rep.failed, "t0": tic,
                     "times": times}
        print(f"{name}: {len(rows)} runs in {el:.2f} s", file=sys.stderr)
        return rows

    try:
        sweep("local_1", workers=1)
        sweep("local_2", workers=2)
        from h2plant.sweep.runs import warm_up

        with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None,
                          silence_logs=40) as cluster, Client(cluster) as client:
            client.run(warm_up)  # spawned workers import h2plant once: cluster start-up
            sweep("dask_2", workers=2, dask=client)
        with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None,
                          silence_logs=40) as cluster, Client(cluster) as client:
            killed = []
            seen = []

            def kill(row):
                seen.append(row["input_hash"])
                if len(seen) == 2 and not killed:
                    w = sorted(client.scheduler_info()["workers"])[0]
                    pid = client.run(os.getpid, workers=[w])[w]
                    os.kill(pid, 9)
                    killed.append(pid)

            sweep("dask_2_killed", workers=2, dask=client, on_row=kill)
            callbacks = list(seen)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    n = args.runs
    T1, T2 = res["local_1"]["elapsed"], res["local_2"]["elapsed"]
    eff = T1 / (2 * T2)
    eff_d = T1 / (2 * res["dask_2"]["elapsed"])
    sims = [r["sim_time"] for r in res["local_1"]["rows"]]
    over_total = (T1 - sum(sims)) / sum(sims)
    # steady state, 1 worker: runs follow each other; the interval between the first and the
    # last result holds runs 2..n and everything the sweep does around them
    rows1 = sorted(res["local_1"]["rows"], key=lambda r: r["finished"])  # the worker's clock
    later = rows1[1:]
    span = rows1[-1]["finished"] - rows1[0]["finished"]
    sim_later = sum(r["sim_time"] for r in later)
    over_run = span / sim_later - 1.0
    over_worker = sum(r["wall_time"] - r["sim_time"] for r in later) / sim_later
    times = res["local_1"]["times"]
    first = next(r for r in rows1 if r["input_hash"] == times[0][1])
    startup = times[0][0] - res["local_1"]["t0"] - first["sim_time"]
    sims2 = [r["sim_time"] for r in res["local_2"]["rows"]]
    over_2 = (2 * T2 - sum(sims2)) / sum(sims2)
    ref = {r["input_hash"]: r for r in res["local_1"]["rows"]}
    kr = res["dask_2_killed"]["rows"]
    hashes = [r["input_hash"] for r in kr]
    same = all(r["status"] == "ok" and all(r[k] == ref[r["input_hash"]][k] for k in spec.kpis)
               for r in kr)
    complete = len(kr) == n and len(set(hashes)) == n and set(hashes) == set(ref)
    once = len(callbacks) == n and len(set(callbacks)) == n
    ok = [r["status"] == "ok" for v in res.values() for r in v["rows"]]

    def yes(b):
        return "yes" if b else "**no**"

    cmd = "python benchmarks/sweep_benchmark.py " + " ".join(argv if argv is not None
                                                              else sys.argv[1:])
    md = f"""# `h2plant sweep` benchmark

- Command: `{cmd.strip()}`
- Date: {datetime.now(timezone.utc).strftime('%Y-%m-%d %H:%M UTC')}
- Machine: {_cpu()}, {os.cpu_count()} logical CPUs, {platform.system()} {platform.release()},
Python {platform.python_version()}; load average at start {load0[0]:.2f} / {load0[1]:.2f} /
{load0[2]:.2f} (1 / 5 / 15 min)
- Sweep: Latin hypercube of {n} points over accumulator.V0 x accumulator.p0 on `{args.scenario}`
(H2 car, 1.0 A); mean FMU time per run (`sim_time`) {sum(sims) / n:.3f} s.
- All {len(ok)} runs ok: {yes(all(ok))}.

| measurement | value | target | met |
|---|---|---|---|
| local, 1 worker: elapsed for {n} runs | {T1:.2f} s ({n / T1:.3f} runs/s) | | |
| local, 2 workers: elapsed | {T2:.2f} s ({n / T2:.3f} runs/s) | | |
| parallel efficiency T1 / (2 T2), local processes | {100 * eff:.1f} % | >= 80 % | {yes(eff >= 0.8)} |
| dask LocalCluster, 2 workers: elapsed (cluster start and the workers' imports excluded) | {res['dask_2']['elapsed']:.2f} s | | |
| parallel efficiency T1 / (2 T_dask) | {100 * eff_d:.1f} % | >= 80 % | {yes(eff_d >= 0.8)} |
| overhead per run, 1 worker, steady state: (end of run n - end of run 1) / sum sim_time of runs 2..n - 1 | {100 * over_run:.2f} % | <= 5 % | {yes(over_run <= 0.05)} |
| ... of which in the worker (fmi2Reset/Terminate, KPIs): sum(wall_time - sim_time) / sum sim_time, runs 2..n | {100 * over_worker:.2f} % | | |
| one-time start-up, 1 worker (pool, imports, FMU extraction and instantiation): time to the first result - its sim_time | {startup:.2f} s | | |
| all overhead, start-up included, 1 worker: (elapsed - sum sim_time) / sum sim_time | {100 * over_total:.2f} % | | |
| all overhead, start-up included, 2 workers: (2 elapsed - sum sim_time) / sum sim_time | {100 * over_2:.2f} % | | |
| worker killed (SIGKILL) after 2 of {n} runs, dask LocalCluster | pid {killed[0] if killed else '-'} | | |
| ... every run in results.parquet exactly once | {len(kr)} rows, {len(set(hashes))} distinct hashes | {n} | {yes(complete)} |
| ... each result reported once | {len(callbacks)} callbacks, {len(set(callbacks))} distinct | {n} | {yes(once)} |
| ... KPIs identical to the 1-worker sweep | | bitwise | {yes(same)} |
"""
    args.out.write_text(md)
    print(md)
    return 0 if (all(ok) and complete and once and same) else 1  # timing targets: see table


if __name__ == "__main__":
    sys.exit(main())
