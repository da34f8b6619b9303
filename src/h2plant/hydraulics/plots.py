"""``h2plant plot-valves --out DIR``: valve-group and cylinder characteristics as PNG (+ CSV).

Figures
-------
``valve_group.png``
    The global characteristic ``dp_group(Q, I)`` of one H2 valve group (check-valve pair + CES
    valve, eq. 18-20) at 0.3, 0.6, 1.0 and 1.6 A, full range and a zoom on the check valves'
    cracking region around Q = 0. Q > 0 flows into the chamber.
``force_velocity.png``
    Damping force against stroke rate of one H2 cylinder (the other three at rest) at each current
    and of the reference twin-tube damper: steady flow through the valve groups and lines into
    the accumulators held at their static pressure (:meth:`Circuit.steady_state`), static rod
    force removed. Force > 0 pushes the cylinder apart; Zdot > 0 is extension (rebound), so
    rebound damping is negative.

The numbers behind each curve go to ``valve_group.csv`` and ``force_velocity.csv``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

CURRENTS = (0.3, 0.6, 1.0, 1.6)  # [A] the paper's settings (sec. 6)
Q_MAX = 2.5e-3  # [m3/s] flow range of the valve-group plot (1.3 m/s through A_comp)
Q_ZOOM = 3e-5  # [m3/s] zoom range around Q = 0 (check-valve cracking)
V_MAX = 1.0  # [m/s] stroke-rate range of the force-velocity plot
L_PER_MIN = 1e-3 / 60  # [m3/s] one litre per minute
BAR = 1e5  # [Pa]


MIN_POINTS = 5  # a curve through both flow directions and zero


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..cli import int_in

    parser.add_argument("--out", "-o", type=Path, default=Path("results/valves"),
                        help="output directory (default: results/valves)")
    parser.add_argument("--circuit", default="kinetic_h2",
                        help="Kinetic H2 netlist with a valve_group component (name or path; "
                        "default kinetic_h2)")
    parser.add_argument("--reference", default="reference_dampers",
                        help="reference damper netlist, passive (no CES valve group; name or "
                        "path; default reference_dampers)")
    parser.add_argument("--points", type=int_in(MIN_POINTS, 5001), default=121,
                        help=f"points per curve, {MIN_POINTS}-5001 (default 121)")
    parser.add_argument("--dpi", type=int_in(20, 1000), default=150,
                        help="figure resolution, 20-1000 (default 150)")


def _components(circuit) -> list[str]:
    return list(dict.fromkeys(
        e.component.name for b in circuit.netlist.branches for e in b.elements
    ))


def run(args) -> int:
    from ..cli import check_output_dir, new_output_dir

    check_output_dir(args.out)
    with new_output_dir(args.out) as out:
        return _run(args, out)


def _run(args, out: Path) -> int:
    import time

    from ..cli import UserError
    from ..progress import Progress, status

    t0 = time.perf_counter()
    status(f"assembling the circuits {args.circuit} and {args.reference} ...")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .circuit import load_circuit

    h2 = load_circuit(args.circuit)
    if "valve_group" not in _components(h2):
        raise UserError(
            f"--circuit {args.circuit}: expected a Kinetic H2 netlist with a 'valve_group' "
            f"component (e.g. kinetic_h2); its components: {', '.join(_components(h2))}"
        )
    ref = load_circuit(args.reference)
    if "valve_group" in _components(ref):  # the H2 circuit is no reference damper
        raise UserError(
            f"--reference {args.reference}: expected a passive damper netlist without CES "
            f"'valve_group' components (e.g. reference_dampers); its components: "
            f"{', '.join(_components(ref))}"
        )
    for opt, c in (("--circuit", h2), ("--reference", ref)):
        if not c.cylinders:
            raise UserError(f"{opt} {args.circuit if c is h2 else args.reference}: "
                            "expected a netlist with cylinders")
    # a twin-tube damper is a piston valve and a base valve to the reservoir
    twin = {"piston_valve", "base_valve"} <= set(_components(ref))
    ref_label = "reference twin-tube damper" if twin else f"reference damper ({ref.name})"
    status(f"circuits assembled in {time.perf_counter() - t0:.1f} s")

    # -- valve group characteristic ---------------------------------------------------------
    status("valve-group characteristics ...")
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5))
    rows = []
    for ax, qmax in zip(axes, (Q_MAX, Q_ZOOM), strict=True):
        Q = np.linspace(-qmax, qmax, args.points)
        for I in CURRENTS:
            dp = h2.component_drop("valve_group", Q, I=I)
            ax.plot(Q / L_PER_MIN, dp / BAR, label=f"{I:.1f} A")
            if qmax == Q_MAX:
                rows += [(I, q, d) for q, d in zip(Q, dp, strict=True)]
        ax.axhline(0, color="0.7", lw=0.5)
        ax.axvline(0, color="0.7", lw=0.5)
        ax.set_xlabel("flow Q [L/min]  (> 0 into the chamber)")
        ax.set_ylabel("pressure drop dp_group [bar]")
        ax.grid(alpha=0.3)
        ax.legend(title="CES current")
    axes[0].set_title("H2 valve group: check pair + CES valve")
    axes[1].set_title("zoom: check-valve cracking around Q = 0")
    fig.tight_layout()
    fig.savefig(out / "valve_group.png", dpi=args.dpi)
    plt.close(fig)
    _csv(out / "valve_group.csv", "current [A],flow [m3/s],pressure_drop [Pa]", rows)

    # -- force-velocity ---------------------------------------------------------------------
    v = np.linspace(-V_MAX, V_MAX, args.points)
    cyl = h2.cylinders[0]
    fig, ax = plt.subplots(figsize=(7.5, 5))
    rows = []
    F_static = h2.static_force()[0]
    bar = Progress(len(CURRENTS) + 1, "force-velocity curves (steady flow solves)")
    for I in CURRENTS:
        F = np.array([h2.steady_state({cyl: vi}, I=I)[1][0] for vi in v]) - F_static
        ax.plot(v, F / 1e3, label=f"H2 cylinder, {I:.1f} A")
        rows += [(f"H2 {I:.1f} A", vi, Fi) for vi, Fi in zip(v, F, strict=True)]
        bar.step(f"H2 {I:.1f} A")
    F_static_ref = ref.static_force()[0]
    F = np.array([ref.steady_state({ref.cylinders[0]: vi})[1][0] for vi in v]) - F_static_ref
    bar.step("reference damper")
    ax.plot(v, F / 1e3, "k--", lw=2, label=ref_label)
    rows += [("reference", vi, Fi) for vi, Fi in zip(v, F, strict=True)]
    ax.axhline(0, color="0.7", lw=0.5)
    ax.axvline(0, color="0.7", lw=0.5)
    ax.set_xlabel("stroke rate Zdot [m/s]  (> 0 extension / rebound)")
    ax.set_ylabel("damping force F - F_static [kN]  (> 0 pushes apart)")
    ax.set_title("Steady-flow force-velocity curves")
    top = 1.05 * max(abs(r[2]) for r in rows) / 1e3  # every curve whole, 1.6 A included
    ax.set_ylim(-top, top)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "force_velocity.png", dpi=args.dpi)
    plt.close(fig)
    _csv(out / "force_velocity.csv", "curve,stroke_rate [m/s],force [N]", rows)
    for name in ("valve_group.png", "force_velocity.png"):
        print(out / name)
    return 0


def _csv(path: Path, header: str, rows) -> None:
    with open(path, "w") as fh:
        fh.write(header + "\n")
        for r in rows:
            fh.write(",".join(f"{x:.9g}" if isinstance(x, float) else str(x) for x in r) + "\n")
