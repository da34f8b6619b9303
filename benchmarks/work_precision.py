"""Work against precision: the FMU's Co-Simulation solver vs its own Model Exchange under
fmpy's CVODE, over a range of tolerances, on one scenario.

Both run from the same built FMU with the same inputs; the reference is the FMU's own
Co-Simulation at rtol = atol = 1e-9 (shown by tests/test_fmu_variants.py to agree with an
independent CVODES solution of the CasADi model to 1e-6). Error: max over the key outputs
(z_body, roll, pitch, az_body, the pressures) of max|y - y_ref| / max(max|y_ref|, nominal) on
the output grid (``--dt``). Usage::

    python benchmarks/work_precision.py --fmu build/fmu/H2Road.fmu --set road.bump_height=0.1 \\
        --set road.bump_start=3.0 --t-end 1.5
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

KEY = ("z_body", "roll", "pitch", "az_body", "p_reb_fl", "p_comp_fl", "p_acc_a")


def main(argv=None) -> int:
    import fmpy
    from fmpy import read_model_description

    from h2plant.fmu.sim import simulate_cs

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmu", required=True)
    ap.add_argument("--t-end", type=float, default=1.5)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--dt", type=float, default=1e-3,
                    help="communication / output interval [s] of every run (default 1 ms)")
    ap.add_argument("--wrap", type=float, default=0.0, metavar="HZ",
                    help="poster wrap excitation (0.02 m) at this frequency")
    args = ap.parse_args(argv)
    values = {k: float(v) for k, v in (s.split("=") for s in args.set)}
    md = read_model_description(args.fmu)
    names_in = [v.name for v in md.modelVariables if v.causality == "input"]
    outs = [v for v in md.modelVariables if v.causality == "output" and v.name in KEY]
    names = [v.name for v in outs]
    nominal = np.array([float(v.nominal) if getattr(v, "nominal", None) else 1.0 for v in outs])
    t = np.round(np.arange(0.0, args.t_end + 0.5 * args.dt, args.dt), 12)
    u = np.array([[float(v.start) if v.start is not None else 0.0
                   for v in md.modelVariables if v.causality == "input"]] * (t.size - 1))
    sig = None
    if args.wrap:
        A = 0.02 * np.sin(2 * np.pi * args.wrap * t[:-1])
        for n, g in (("z_road_fl", 1), ("z_road_fr", -1), ("z_road_rl", -1), ("z_road_rr", 1)):
            u[:, names_in.index(n)] = g * A
        rows = [(t[0], *u[0])]
        for k in range(1, u.shape[0]):
            rows += [(t[k], *u[k - 1]), (t[k], *u[k])]
        rows.append((t[-1], *u[-1]))
        sig = np.array(rows, dtype=[("time", float)] + [(n, float) for n in names_in])
    ref = simulate_cs(args.fmu, t, u, {**values, "rtol": 1e-9, "atol": 1e-9}, outputs=names)
    scale = np.maximum(np.abs(ref.y).max(0), nominal)

    def err(y):
        return float((np.abs(y - ref.y) / scale).max())

    print(f"# {args.fmu}, {args.t_end} s, output every {args.dt * 1e3:g} ms; reference: FMU CS "
          "rtol 1e-9")
    print(f"{'method':<34} {'rtol':>7} {'wall [s]':>9} {'RTF':>7} {'error':>9}")
    for rtol in (1e-3, 1e-4, 1e-5, 1e-6):
        r = simulate_cs(args.fmu, t, u, {**values, "rtol": rtol, "atol": rtol}, outputs=names)
        print(f"{'FMU Co-Simulation (ROS34PW2)':<34} {rtol:>7.0e} {r.seconds:>9.3f} "
              f"{args.t_end / r.seconds:>7.1f} {err(r.y):>9.2e}")
    for rtol in (1e-4, 1e-5, 1e-6, 1e-7):
        tic = time.perf_counter()
        try:
            res = fmpy.simulate_fmu(args.fmu, fmi_type="ModelExchange", start_values=values,
                                    input=sig, output_interval=args.dt, stop_time=args.t_end,
                                    relative_tolerance=rtol, output=names, validate=False)
        except Exception as exc:  # noqa: BLE001 - report the peer's failure, keep going
            print(f"{'fmpy ME + CVODE':<34} {rtol:>7.0e}   failed: {str(exc)[:60]}")
            continue
        wall = time.perf_counter() - tic
        keep = np.r_[np.diff(res["time"]) > 0, True]
        res = res[keep]
        y = np.column_stack([np.interp(t, res["time"], res[n]) for n in names])
        print(f"{'fmpy ME + CVODE':<34} {rtol:>7.0e} {wall:>9.3f} {args.t_end / wall:>7.1f} "
              f"{err(y):>9.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
