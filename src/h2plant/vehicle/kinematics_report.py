"""``h2plant kinematics``: suspension kinematics of the five-link corners against wheel travel.

Draws, for the front-left and rear-left corners, camber, toe, half-track change (contact point),
wheel recession, the coilover (cylinder) motion ratio and the loop-closure residual against
wheel travel, and the front road-wheel angles against rack travel. Writes PNG figures and the
numbers as CSV.
"""

from __future__ import annotations

import argparse
from pathlib import Path

MAX_TRAVEL = 0.14  # [m] beyond it the five-link loop closure leaves its design range


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ..cli import float_in, int_in

    parser.add_argument(
        "--out",
        "-o",
        type=Path,
        default=Path("results/kinematics"),
        help="output folder for kinematics.png, steering.png and CSV files "
        "(default: results/kinematics)",
    )
    parser.add_argument(
        "--travel",
        type=float_in(0.0, MAX_TRAVEL, "m", open_lo=True),
        default=0.10,
        metavar="M",
        help=f"wheel travel range +-M metres, in (0, {MAX_TRAVEL}] (default 0.10)",
    )
    parser.add_argument("--points", type=int_in(5, 2001), default=81,
                        help="points per sweep, 5-2001 (default 81)")


def sweep(travel: float = 0.10, points: int = 81):
    """Kinematic quantities of the fl and rl corners over ``[-travel, travel]``.

    Returns
    -------
    dict corner -> dict of numpy arrays: travel [m], camber [deg], toe_in [deg],
    half_track_change [mm], recession [mm], motion_ratio [-], residual [m].
    """
    import casadi as ca
    import numpy as np

    from .corner import CornerKinematics
    from .data import load_car_data

    data = load_car_data()
    kin = CornerKinematics()  # the loop closure alone: no equations of motion needed here
    geoms = {c: data.corners[c].flat() for c in ("fl", "fr", "rl")}
    guess = {c: kin.fit_guess(data.corners[c], data.max_rack_travel) for c in geoms}
    R0 = data.tyre.unloaded_radius
    t = np.linspace(-travel, travel, points)
    out = {}
    R_fun = ca.Function("R", [kin.v], [kin.R_rel])
    for c in ("fl", "rl"):
        cg = data.corners[c]
        geom = geoms[c]
        rows = {
            k: []
            for k in (
                "camber",
                "toe_in",
                "half_track_change",
                "recession",
                "coil_length",
                "residual",
            )
        }
        for ti in t:
            v = np.array(kin.solve(ti, 0.0, geom, guess[c])).ravel()
            res = np.abs(np.array(kin.loop.residual(v, np.r_[geom[2] + ti, 0.0, geom]))).max()
            R = np.array(R_fun(v))
            axis = R[:, 1]
            rho = np.array([v[0], v[1], cg.wheel_centre[2] + ti])
            down = -(np.array([0, 0, 1.0]) - axis[2] * axis)
            down /= np.linalg.norm(down)
            contact = rho + R0 * down
            contact_d = cg.wheel_centre - np.array([0, 0, R0])
            rows["camber"].append(-np.degrees(np.arcsin(axis[2])))
            rows["toe_in"].append(np.degrees(np.arctan2(axis[0], axis[1])))
            rows["half_track_change"].append(1e3 * (contact[1] - contact_d[1]))
            rows["recession"].append(-1e3 * (rho[0] - cg.wheel_centre[0]))
            rows["coil_length"].append(np.linalg.norm(rho + R @ cg.coil_carrier - cg.coil_chassis))
            rows["residual"].append(res)
        d = {k: np.array(val) for k, val in rows.items()}
        d["travel"] = t
        d["motion_ratio"] = -np.gradient(d.pop("coil_length"), t)
        out[c] = d
    racks = np.linspace(-data.max_rack_travel, data.max_rack_travel, points)
    steer = {"rack": racks}
    for c in ("fl", "fr"):
        steer[c] = np.array(
            [np.degrees(np.array(kin.solve(0.0, s, geoms[c], guess[c])).ravel()[4]) for s in racks]
        )
    out["steering"] = steer
    return out


def run(args) -> int:
    import math

    from ..cli import UserError, new_output_dir

    # also for callers that build args without the parser's checks
    if not (math.isfinite(args.travel) and 0 < args.travel <= MAX_TRAVEL):
        raise UserError(f"--travel {args.travel}: expected a range in (0, {MAX_TRAVEL}] m")
    if not 5 <= args.points <= 2001:
        raise UserError(f"--points {args.points}: expected an integer in [5, 2001]")
    with new_output_dir(args.out) as out:
        return _run(args, out)


def _run(args, out: Path) -> int:
    import time

    from ..progress import status

    t0 = time.perf_counter()
    status("solving the loop closure over the travel and steering range ...")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    data = sweep(args.travel, args.points)
    status(f"loop closure solved in {time.perf_counter() - t0:.1f} s; drawing")
    panels = [
        ("camber", "camber [deg]"),
        ("toe_in", "toe-in [deg]"),
        ("half_track_change", "half-track change at contact [mm]"),
        ("recession", "wheel recession (rearward) [mm]"),
        ("motion_ratio", "coilover motion ratio dZ/dtravel [-]"),
        ("residual", "loop-closure residual [m]"),
    ]
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), constrained_layout=True)
    for ax, (key, label) in zip(axes.ravel(), panels):
        for c, style in (("fl", "-"), ("rl", "--")):
            y = data[c][key]
            if key == "residual":
                ax.semilogy(1e3 * data[c]["travel"], np.maximum(y, 1e-18), style, label=c.upper())
            else:
                ax.plot(1e3 * data[c]["travel"], y, style, label=c.upper())
        ax.set_xlabel("wheel travel (bump +) [mm]")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend()
    fig.suptitle("Five-link corner kinematics (Chrono generic multilink scaled to the A6)")
    fig.savefig(out / "kinematics.png", dpi=120)
    plt.close(fig)
    st = data["steering"]
    fig, ax = plt.subplots(figsize=(6, 4.5), constrained_layout=True)
    ax.plot(1e3 * st["rack"], st["fl"], label="front left")
    ax.plot(1e3 * st["rack"], st["fr"], label="front right")
    ax.set_xlabel("rack travel [mm]")
    ax.set_ylabel("road-wheel angle (left +) [deg]")
    ax.set_title("Steering: front road-wheel angles against rack travel", fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.savefig(out / "steering.png", dpi=120)
    plt.close(fig)
    for c in ("fl", "rl"):
        d = data[c]
        cols = [
            "travel",
            "camber",
            "toe_in",
            "half_track_change",
            "recession",
            "motion_ratio",
            "residual",
        ]
        units = ["m", "deg", "deg", "mm", "mm", "1", "m"]
        header = ",".join(f"{k} [{u}]" for k, u in zip(cols, units))
        np.savetxt(
            out / f"kinematics_{c}.csv",
            np.c_[tuple(d[k] for k in cols)],
            delimiter=",",
            header=header,
            comments="",
        )
    np.savetxt(
        out / "steering.csv",
        np.c_[st["rack"], st["fl"], st["fr"]],
        delimiter=",",
        header="rack [m],delta_fl [deg],delta_fr [deg]",
        comments="",
    )
    worst = max(data[c]["residual"].max() for c in ("fl", "rl"))
    mr = data["fl"]["motion_ratio"][len(data["fl"]["travel"]) // 2]
    print(
        f"wrote {out}/kinematics.png, steering.png and CSV; largest loop-closure residual "
        f"{worst:.1e} m; front motion ratio at design {mr:.3f}"
    )
    return 0
