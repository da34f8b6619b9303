"""The numbers behind the paper's claims, measured on the experiment results.

Each check returns rows ``(claim, measured, verdict)``; :func:`summary_markdown` writes them as
the table that ``h2plant paper`` leaves in ``DIR/summary.md`` (and that README quotes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .runner import RunResult

H2_CURRENTS = ("H2_0.3A", "H2_0.6A", "H2_1.0A", "H2_1.6A")


@dataclass
class Check:
    claim: str
    measured: str
    ok: bool


def _by(results, experiment):
    return {r.case: r for r in results if r.experiment == experiment}


def periodic_amplitude(r: RunResult, name: str, frequency: float, periods: int = 1) -> float:
    """Half peak-to-peak of ``name`` over the last ``periods`` periods (the settled response)."""
    t = r.t
    mask = t >= t[-1] - periods / frequency - 1e-12
    y = r[name][mask]
    return 0.5 * float(y.max() - y.min())


def wrap_amplitudes(results) -> dict[float, dict[str, float]]:
    """Roll amplitude [rad] per wrap frequency [Hz] and case."""
    out = {}
    for r in results:
        if r.experiment.startswith("wrap_") and r.experiment.endswith("Hz"):
            f = float(r.experiment[5:-2])
            out.setdefault(f, {})[r.case] = periodic_amplitude(r, "roll", f)
    return dict(sorted(out.items()))


def check_wrap(results) -> list[Check]:
    amps = wrap_amplitudes(results)
    rows = []
    for f in (1.0, 5.0):
        if f not in amps or "Ref_ARB" not in amps[f]:
            continue
        a = amps[f]
        h2 = {c: a[c] for c in H2_CURRENTS if c in a}
        worst = max(h2.values())
        rows.append(
            Check(
                f"wrap {f:g} Hz: H2 rolls less than the reference car with ARB at every current",
                "roll amplitude "
                + ", ".join(f"{c[3:]} {v * 1e3:.2f}" for c, v in h2.items())
                + f" vs Ref ARB {a['Ref_ARB'] * 1e3:.2f} mrad",
                worst < a["Ref_ARB"],
            )
        )
    return rows


def steady(r: RunResult, name: str, window: float = 1.0) -> float:
    """Mean of ``name`` over the last ``window`` seconds."""
    return float(np.mean(r[name][r.t >= r.t[-1] - window]))


def path_radius(r: RunResult, window: float = 2.0) -> float:
    """Radius [m] of the circle fitted (algebraic least squares) to the last ``window`` s of
    the CoG path."""
    m = r.t >= r.t[-1] - window
    x, y = r["x_body"][m], r["y_body"][m]
    A = np.c_[2 * x, 2 * y, np.ones_like(x)]
    cx, cy, c0 = np.linalg.lstsq(A, x**2 + y**2, rcond=None)[0]
    return float(np.sqrt(c0 + cx**2 + cy**2))


def check_curving(results) -> list[Check]:
    rows = []
    R5 = _by(results, "curving_5deg")
    if {"Ref_ARB", "Ref_noARB"} <= set(R5):
        roll = {c: steady(r, "roll") for c, r in R5.items()}
        h2 = [roll[c] for c in H2_CURRENTS if c in roll]
        rows.append(
            Check(
                "curving 5 deg: steady roll ordered car without ARB > car with ARB > H2",
                f"noARB {roll['Ref_noARB']:.4f}, ARB {roll['Ref_ARB']:.4f}, H2 "
                f"{min(h2):.4f}-{max(h2):.4f} rad",
                roll["Ref_noARB"] > roll["Ref_ARB"] > max(h2),
            )
        )
        spread = (max(h2) - min(h2)) / np.mean(h2)
        rows.append(
            Check(
                "curving 5 deg: the four H2 currents reach the same steady roll (5 %)",
                f"spread {100 * spread:.2f} %",
                spread < 0.05,
            )
        )
        # transient: largest difference of the H2 roll curves during the steering ramp
        h2r = [R5[c] for c in H2_CURRENTS if c in R5]
        if len(h2r) > 1:
            stack = np.array([r["roll"] for r in h2r])
            diff = float((stack.max(0) - stack.min(0)).max())
            rows.append(
                Check(
                    "curving 5 deg: H2 currents differ in the transient",
                    f"largest roll difference between currents {diff * 1e3:.3f} mrad "
                    f"({100 * diff / np.mean(h2):.1f} % of steady roll)",
                    diff > 1.5 * (max(h2) - min(h2)),
                )
            )
        rn = roll["Ref_noARB"]
        rows.append(
            Check(
                "curving 5 deg: steady roll of the car without ARB in 0.015-0.035 rad",
                f"{rn:.4f} rad",
                0.015 <= rn <= 0.035,
            )
        )
        for c in ("Ref_ARB", "H2_1.0A"):
            if c in R5:
                r = R5[c]
                ay, v, R = steady(r, "ay_body"), steady(r, "vx"), path_radius(r)
                rows.append(
                    Check(
                        f"curving 5 deg ({c}): steady lateral acceleration = v^2/R",
                        f"ay {ay:.3f} m/s2, v^2/R {v * v / R:.3f} m/s2 (R {R:.1f} m)",
                        abs(ay - v * v / R) < 0.02 * abs(ay),
                    )
                )
    R15 = _by(results, "curving_15deg")
    if "Ref_ARB" in R15:
        us = {c: steady(r, "understeer") for c, r in R15.items()}
        h2 = {c: us[c] for c in H2_CURRENTS if c in us}
        rows.append(
            Check(
                "curving 15 deg: understeer mean\\|alpha_F\\| - mean\\|alpha_R\\| "
                "lower for H2 than the car with ARB",
                "H2 "
                + ", ".join(f"{c[3:]} {v * 1e3:.2f}" for c, v in h2.items())
                + f" vs ARB {us['Ref_ARB'] * 1e3:.2f} mrad",
                max(h2.values()) < us["Ref_ARB"],
            )
        )
    return rows


def settling_time(r: RunResult, name: str = "z_body", band: float = 0.05) -> float:
    """Last time [s] at which ``|name|`` exceeds ``band`` times its peak."""
    y = np.abs(r[name])
    above = np.nonzero(y > band * y.max())[0]
    return float(r.t[above[-1]]) if above.size else 0.0


def residual_oscillation(r: RunResult, name: str = "z_body", after: float = 1.5) -> float:
    """Half peak-to-peak of ``name`` after ``after`` s (once both axles are over the bump)."""
    y = r[name][r.t >= after]
    return 0.5 * float(y.max() - y.min())


def check_bump(results) -> list[Check]:
    R = _by(results, "bump")
    if not {"H2_0.3A", "H2_1.6A"} <= set(R):
        return []
    lo, hi = R["H2_0.3A"], R["H2_1.6A"]
    rows = [
        Check(
            "bump: at 0.3 A the displacement oscillates more than at 1.6 A",
            f"residual oscillation after 1.5 s: 0.3 A {residual_oscillation(lo) * 1e3:.2f} mm, "
            f"1.6 A {residual_oscillation(hi) * 1e3:.2f} mm",
            residual_oscillation(lo) > residual_oscillation(hi),
        ),
        Check(
            "bump: at 0.3 A the displacement settles later than at 1.6 A",
            f"5 % settling time 0.3 A {settling_time(lo):.2f} s, 1.6 A {settling_time(hi):.2f} s",
            settling_time(lo) > settling_time(hi),
        ),
    ]
    pk = {c: float(np.abs(r["az_body"]).max()) for c, r in R.items()}
    rows.append(
        Check(
            "bump: peak vertical acceleration higher at 1.6 A than at 0.3 A",
            f"0.3 A {pk['H2_0.3A']:.2f}, 1.6 A {pk['H2_1.6A']:.2f} m/s2",
            pk["H2_1.6A"] > pk["H2_0.3A"],
        )
    )
    worst = max(pk.values())
    rows.append(
        Check(
            "bump: acceleration peaks within about +-10 m/s2 (paper Fig. 14)",
            "peaks " + ", ".join(f"{c} {v:.1f}" for c, v in pk.items()),
            worst <= 12.0,
        )
    )
    return rows


def all_checks(results) -> list[Check]:
    return check_wrap(results) + check_curving(results) + check_bump(results)


def summary_markdown(checks: list[Check], amps: dict | None = None) -> str:
    lines = ["| claim (paper section 6) | measured | holds |", "|---|---|---|"]
    for c in checks:
        lines.append(f"| {c.claim} | {c.measured} | {'yes' if c.ok else '**no**'} |")
    if amps:
        cases = sorted(
            {k for a in amps.values() for k in a}, key=lambda c: (c.startswith("Ref"), c)
        )
        lines += [
            "",
            "Wrap: roll amplitude [mrad] against frequency",
            "",
            "| frequency | " + " | ".join(cases) + " |",
            "|---|" + "---|" * len(cases),
        ]
        for f, a in amps.items():
            lines.append(
                f"| {f:g} Hz | "
                + " | ".join(f"{a[c] * 1e3:.3f}" if c in a else "" for c in cases)
                + " |"
            )
    return "\n".join(lines) + "\n"
