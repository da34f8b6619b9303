"""Work against precision: the FMU's Co-Simulation solver vs its own Model Exchange under
fmpy's CVODE, over a range of tolerances, in one run on one scenario.

Both run from the same built (and once extracted) FMU with the same held inputs, on the same
output grid (``--dt``); the error of both is measured against the independent CVODES reference
of ``benchmarks/accuracy.py`` (the CasADi model, rtol 1e-10, the same held inputs), with the
metrics of that file: body outputs scaled by max(max|y_ref|, nominal), pressures and az_body by
their swing; the error of a run is the larger of the two. Feedthrough samples are aligned: at an
input change fmpy's ME result holds two samples at the same time, and the one before the event
(with the input held over the step just ended, as the CS FMU reports it) is kept.

CPU: the CS run is the whole stepping loop (``fmi2SetReal`` + ``fmi2DoStep`` + ``fmi2GetReal``
from Python); the ME run is ``fmpy.simulate_fmu`` on the extracted folder (instantiation
included, a few ms). The ratio "CVODE / CS at equal error" interpolates CVODE's curve
(log CPU against log error) at each CS point's error. Usage::

    python benchmarks/work_precision.py --fmu-dir build/fmu --case bump --dt 0.01
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

# CPU inside fmi2DoStep is measured with time.process_time, which counts every thread of this
# process: NumPy's OpenBLAS worker threads spin after each BLAS call (4.7 % of the samples
# of a perf profile of solver_profile.py on 2 cores), so they are kept to the main thread.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import accuracy as A  # noqa: E402

CS_RTOLS = (1e-3, 1e-4, 1e-5, 1e-6, 1e-7)
ME_RTOLS = (1e-4, 1e-5, 1e-6, 1e-7, 1e-8)


@dataclass
class Point:
    method: str
    rtol: float | None      # None: the FMU's default
    seconds: float
    body: float
    swing: float
    work: str = ""

    @property
    def error(self) -> float:
        return max(self.body, self.swing)


@dataclass
class Curve:
    case: A.Case
    dt: float
    cs: list[Point] = field(default_factory=list)
    me: list[Point] = field(default_factory=list)
    ref_seconds: float = 0.0

    def cvode_cost_at(self, error: float) -> float:
        """CVODE's CPU [s] at ``error``, log-log interpolated on its curve (nan outside it)."""
        pts = sorted((p.error, p.seconds) for p in self.me if np.isfinite(p.error))
        if len(pts) < 2:
            return float("nan")
        e, s = np.log10([q[0] for q in pts]), np.log10([q[1] for q in pts])
        le = np.log10(error)
        if le < e.min() or le > e.max():
            return float("nan")
        order = np.argsort(e)
        return float(10 ** np.interp(le, e[order], s[order]))


def _me_run(unzip_dir, names_in, t, u, values, rtol, outputs, dt):
    """fmpy ME + CVODE on the held inputs (a jump table), outputs aligned to ``t``."""
    import fmpy

    uk = u[:-1]
    rows = [(t[0], *uk[0])]
    for k in range(1, uk.shape[0]):
        if not np.array_equal(uk[k], uk[k - 1]):
            rows += [(t[k], *uk[k - 1]), (t[k], *uk[k])]
    rows.append((t[-1], *uk[-1]))
    sig = np.array(rows, dtype=[("time", float)] + [(n, float) for n in names_in])
    tic = time.perf_counter()
    res = fmpy.simulate_fmu(str(unzip_dir), fmi_type="ModelExchange", start_values=dict(values),
                            input=sig, output_interval=dt, stop_time=float(t[-1]),
                            relative_tolerance=rtol, output=list(outputs), validate=False)
    wall = time.perf_counter() - tic
    keep = np.r_[True, np.diff(res["time"]) > 0]  # at an event keep the sample before it
    res = res[keep]
    y = np.column_stack([np.interp(t, res["time"], res[n]) for n in outputs])
    return wall, y


def work_precision(case: A.Case, fmu, dt: float = 0.01, cs_rtols=CS_RTOLS, me_rtols=ME_RTOLS,
                   progress=None) -> Curve:
    """Both curves of one case (see the module docstring)."""
    from fmpy import extract

    spec, t, u, p = A.setup(case, fmu, dt)
    ref = A.reference(spec, p, t, u, "hold")
    body, swing = A.signal_groups(spec)
    outs = body + swing
    curve = Curve(case, dt, ref_seconds=ref.seconds)
    unzip = Path(extract(str(fmu)))
    names_in = [v.name for v in spec.inputs]
    try:
        for rtol in (None, *cs_rtols):
            vals = dict(case.values) if rtol is None else {**case.values, "rtol": rtol,
                                                           "atol": rtol}
            tic = time.perf_counter()
            r = A.run_fmu(fmu, spec, t, u, vals, "hold", outs, unzip_dir=unzip)
            wall = time.perf_counter() - tic
            e = A.errors(spec, r.y, outs, ref.y)
            curve.cs.append(Point("FMU Co-Simulation", rtol, wall, e["body"][0], e["swing"][0],
                                  A._stats_text(r.stats)))
            if progress:
                progress(f"  CS rtol {rtol or 'default'}: {wall:.3f} s")
        for rtol in me_rtols:
            try:
                wall, y = _me_run(unzip, names_in, t, u, {**case.values}, rtol, outs, dt)
            except Exception as exc:  # noqa: BLE001 - report the peer's failure, keep going
                curve.me.append(Point("fmpy ME + CVODE", rtol, float("nan"), float("nan"),
                                      float("nan"), f"failed: {str(exc)[:60]}"))
                continue
            e = A.errors(spec, y, outs, ref.y)
            curve.me.append(Point("fmpy ME + CVODE", rtol, wall, e["body"][0], e["swing"][0]))
            if progress:
                progress(f"  ME rtol {rtol:g}: {wall:.3f} s")
    finally:
        import shutil

        shutil.rmtree(unzip, ignore_errors=True)
    return curve


def curve_table(curve: Curve) -> str:
    """Markdown table: both curves, and for each CS point CVODE's CPU at the same error."""
    lines = ["| method | rtol | CPU [s] | x real time | body error | pressures/az error | "
             "error | CVODE CPU at this error / CS CPU |", "|---|---|---|---|---|---|---|---|"]
    for p in curve.cs + curve.me:
        ratio = ""
        if p in curve.cs:
            c = curve.cvode_cost_at(p.error)
            ratio = f"{c / p.seconds:.2f}" if np.isfinite(c) else "outside CVODE's range"
        rt = "default" if p.rtol is None else f"{p.rtol:.0e}"
        rtf = curve.case.duration / p.seconds if p.seconds > 0 else float("nan")
        lines.append(f"| {p.method} | {rt} | {p.seconds:.3f} | {rtf:.1f} | {p.body:.2e} | "
                     f"{p.swing:.2e} | {p.error:.2e} | {ratio} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    all_cases = A.cases()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmu-dir", type=Path, required=True,
                    help="folder with the built <variant>.fmu files")
    ap.add_argument("--case", choices=list(all_cases), default="bump")
    ap.add_argument("--duration", type=float, help="slice length [s] (default: the case's)")
    ap.add_argument("--dt", type=float, default=0.01,
                    help="communication / output interval [s] of every run (default 10 ms)")
    args = ap.parse_args(argv)
    case = all_cases[args.case]
    if args.duration:
        case = case.sliced(args.duration)
    fmu = args.fmu_dir / f"{case.variant}.fmu"
    if not fmu.is_file():
        ap.error(f"--fmu-dir {args.fmu_dir}: no {fmu.name}")
    curve = work_precision(case, fmu, args.dt,
                           progress=lambda m: print(m, file=sys.stderr, flush=True))
    print(f"# {case.name} on {case.variant}, {case.duration:g} s, output every "
          f"{args.dt * 1e3:g} ms; reference: CVODES on the CasADi model, rtol 1e-10")
    print(curve_table(curve))
    return 0


if __name__ == "__main__":
    sys.exit(main())
