"""Eigenvalues of the plant's Jacobian along a scenario: how stiff is the ODE where it runs?

For each case of ``benchmarks/accuracy.py`` (the FMU's inputs, held over 10 ms communication
steps), this integrates the reference (CVODES on the CasADi model, cached with ``--ref-cache``)
and evaluates the exact state Jacobian df/dx (CasADi AD of the same ODE) at ``--points`` instants
spread over the slice. It prints, per instant, the largest |lambda|, the most negative real part,
and the frequency and damping ratio of the oscillatory eigenvalue of largest modulus; then the
ranges over all instants. An explicit method of stability boundary ``beta`` (DOPRI5: about 3.3
on the negative real axis) is stable at steps below ``beta / max |lambda|``.

    python benchmarks/spectrum.py --fmu-dir build/fmu --case bump --case wrap_1Hz \\
        --ref-cache build/accuracy_ref
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import accuracy as A  # noqa: E402

#: Stability polynomial of DOPRI5's 5th-order solution, R(z) = sum_k DOPRI5_R[k] z^k: the
#: Taylor terms to z^5 and z^6 / 600 (the method's b and A; Hairer, Norsett & Wanner I, II.4).
DOPRI5_R = (1.0, 1.0, 1.0 / 2, 1.0 / 6, 1.0 / 24, 1.0 / 120, 1.0 / 600)
#: ... of the classical RK4 (the FMU's solver = 6): the Taylor terms to z^4.
RK4_R = (1.0, 1.0, 1.0 / 2, 1.0 / 6, 1.0 / 24)


def stability_radius(theta: float, coeffs=DOPRI5_R, r_max: float = 10.0) -> float:
    """Largest r with |R(r e^(i theta))| <= 1 on the whole segment [0, r] (theta: the angle of
    h lambda, pi on the negative real axis): a grid of 2000 points to the first crossing, then
    bisection to 1e-12."""
    z = np.exp(1j * theta)

    def amp(r):
        return abs(np.polyval(coeffs[::-1], r * z))

    grid = np.linspace(0.0, r_max, 2001)[1:]
    bad = [r for r in grid if amp(r) > 1.0 + 1e-14]
    if not bad:
        return r_max
    hi = bad[0]
    lo = hi - (grid[1] - grid[0])
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if amp(mid) <= 1.0 + 1e-14 else (lo, mid)
    return lo


def stable_step(ev: np.ndarray, coeffs=DOPRI5_R) -> float:
    """Largest step [s] at which an explicit method (stability polynomial ``coeffs``) is stable
    for every eigenvalue in ``ev`` with a negative real part (the growing and neutral ones, the
    car's free coordinates, bound no explicit or implicit method): min over them of
    radius(angle) / |lambda|; inf if none."""
    ev = np.asarray(ev, dtype=complex)
    ev = ev[ev.real < -1e-9 * max(np.abs(ev).max(initial=0.0), 1.0)]
    if ev.size == 0:
        return float("inf")
    # conjugate pairs share a radius: one angle per pair
    return float(min(stability_radius(float(np.angle(lam)), coeffs) / abs(lam)
                     for lam in ev if lam.imag >= 0))


def spectrum(case: A.Case, fmu: Path, dt: float, points: int, ref_cache=None) -> list[dict]:
    """One dict per instant: t, max_abs, min_real, (f_hz, zeta) of the oscillatory
    eigenvalue of largest modulus (None if all are real), and h_dopri5, DOPRI5's largest stable
    step there (:func:`stable_step`), h_rk4 the same for RK4, and max_imag, the largest
    |Im lambda| [1/s]."""
    import casadi as ca

    spec, t, u, p = A.setup(case, fmu, dt)
    ref = A.cached_reference(spec, p, t, u, "hold", A.REF_RTOL, ref_cache)
    x = ca.MX.sym("x", spec.nx)
    uu = ca.MX.sym("u", spec.nu)
    jac = ca.Function("state_jacobian", [x, uu], [ca.jacobian(spec.ode(x, uu, p), x)])
    uk, _ = A.held_and_slopes(u, t, "hold")
    out = []
    for k in np.linspace(0, t.size - 2, points).round().astype(int):
        ev = np.linalg.eigvals(np.array(jac(ref.x[k], uk[k])))
        osc = ev[np.abs(ev.imag) > 1e-9 * np.abs(ev).max()]
        row = {"t": float(t[k]), "max_abs": float(np.abs(ev).max()),
               "min_real": float(ev.real.min()), "f_hz": None, "zeta": None,
               "h_dopri5": stable_step(ev), "h_rk4": stable_step(ev, RK4_R),
               "max_imag": float(np.abs(ev.imag).max())}
        if osc.size:
            lam = osc[np.argmax(np.abs(osc))]
            row["f_hz"] = float(abs(lam.imag) / (2 * np.pi))
            row["zeta"] = float(-lam.real / abs(lam))
        out.append(row)
    return out


def main(argv=None) -> int:
    all_cases = A.cases()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fmu-dir", type=Path, required=True,
                    help="folder with the built <variant>.fmu files (its start values are used)")
    ap.add_argument("--case", action="append", choices=list(all_cases),
                    help="scenario (repeat; default all)")
    ap.add_argument("--variant", help="run the cases on this variant of the same rig")
    ap.add_argument("--dt", type=float, default=0.01, help="communication step [s] (0.01)")
    ap.add_argument("--points", type=int, default=12, help="instants per case (12)")
    ap.add_argument("--ref-cache", type=Path, metavar="DIR", help="reference cache folder")
    args = ap.parse_args(argv)
    if args.points < 1:
        ap.error(f"--points {args.points}: expected at least 1")
    print("| case | variant | t [s] | max abs(lambda) [1/s] | most negative Re [1/s] | "
          "largest oscillatory mode [Hz] | its damping ratio | DOPRI5 stable to [ms] | "
          "RK4 stable to [ms] |")
    print("|---|---|---|---|---|---|---|---|---|")
    allrows = []
    for name in args.case or list(all_cases):
        case = all_cases[name]
        if args.variant:
            case = A.on_variant(case, args.variant, ap.error)
        fmu = args.fmu_dir / f"{case.variant}.fmu"
        if not fmu.is_file():
            ap.error(f"--fmu-dir {args.fmu_dir}: no {fmu.name}")
        for r in spectrum(case, fmu, args.dt, args.points, args.ref_cache):
            allrows.append(r)
            osc = (f"{r['f_hz']:.0f} | {r['zeta']:.3f}" if r["f_hz"] is not None else "- | -")
            print(f"| {name} | {case.variant} | {r['t']:.2f} | {r['max_abs']:.0f} | "
                  f"{r['min_real']:.0f} | {osc} | {1e3 * r['h_dopri5']:.3f} | "
                  f"{1e3 * r['h_rk4']:.3f} |")
    big = [r["max_abs"] for r in allrows]
    osc = [r for r in allrows if r["f_hz"] is not None]
    print(f"\nmax |lambda| {min(big):.0f} to {max(big):.0f} 1/s; most negative real part "
          f"{min(r['min_real'] for r in allrows):.0f} 1/s"
          + (f"; largest oscillatory modes {min(r['f_hz'] for r in osc):.0f}-"
             f"{max(r['f_hz'] for r in osc):.0f} Hz, damping ratio "
             f"{min(r['zeta'] for r in osc):.3f}-{max(r['zeta'] for r in osc):.3f}" if osc else "")
          + f"; stable steps at the smallest: DOPRI5 {1e3 * min(r['h_dopri5'] for r in allrows):.3f}"
          f" ms, RK4 {1e3 * min(r['h_rk4'] for r in allrows):.3f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
