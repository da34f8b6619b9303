"""Key performance indicators of one sweep run, by name.

A run is one experiment (a scenario experiment or a closed-loop excitation) on one design
point; its recorded outputs are a time vector ``t`` [s] and a dict ``y`` of FMU output name ->
array. Which indicators make sense depends on the kind of excitation:

``periodic``
    sine inputs (the wrap experiments): amplitudes over the last period of the settled response.
``steady``
    a steering ramp held to the end (entry curving, step steer): the steady values over the last
    30 % of the run, overshoot.
``transient``
    a single obstacle (the sleeping policeman): peaks, settling time, residual oscillation.
``random``
    an ISO 8608 road: ISO 2631 weighted accelerations, dynamic tyre load.

Indicators common to every kind (peaks, ISO 2631 ride values, dynamic tyre load, the peak
circuit pressure) apply to all. :data:`KPIS` lists them with unit and meaning; ``h2plant sweep
--list-kpis SCENARIO`` prints the names one applies to.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CORNERS = ("fl", "fr", "rl", "rr")
KINDS = ("periodic", "steady", "transient", "random")


@dataclass(frozen=True)
class Kpi:
    name: str
    unit: str
    meaning: str
    kinds: tuple[str, ...]  # the run kinds it applies to


_ALL = KINDS
KPIS: dict[str, Kpi] = {k.name: k for k in (
    Kpi("roll_amplitude", "rad", "half peak-to-peak body roll over the last period",
        ("periodic",)),
    Kpi("tyre_load_amplitude_rel", "1", "largest over the corners of the half peak-to-peak tyre "
        "load over the last period, relative to the corner's static load", ("periodic",)),
    Kpi("roll_steady", "rad", "mean body roll over the last 30 % of the run (steady roll)",
        ("steady",)),
    Kpi("roll_overshoot", "1", "peak roll in the direction of the steady roll / steady roll - 1",
        ("steady",)),
    Kpi("ay_steady", "m/s2", "mean body lateral acceleration over the last 30 % of the run",
        ("steady",)),
    Kpi("understeer_steady", "rad", "mean|alpha_front| - mean|alpha_rear| over the last 30 % "
        "of the run (road rig)", ("steady",)),
    Kpi("settling_time", "s", "last time |z_body| exceeds 5 % of its peak", ("transient",)),
    Kpi("residual_oscillation", "m", "half peak-to-peak z_body over the last half of the run",
        ("transient",)),
    Kpi("roll_peak", "rad", "largest |body roll|", _ALL),
    Kpi("roll_rms", "rad", "RMS body roll about its initial value", _ALL),
    Kpi("z_peak", "m", "largest |body heave z_body - z_body(0)|", _ALL),
    Kpi("az_peak", "m/s2", "largest |body vertical acceleration|", _ALL),
    Kpi("wk_rms_az", "m/s2", "ISO 2631-1 Wk-weighted RMS of the body vertical acceleration", _ALL),
    Kpi("vdv_az", "m/s1.75", "ISO 2631-1 vibration dose value of the Wk-weighted az_body", _ALL),
    Kpi("tyre_load_rms_rel", "1", "dynamic tyre load: largest over the corners of RMS(Fz - "
        "static) / static, static = the load at t = 0", _ALL),
    Kpi("tyre_load_min_rel", "1", "smallest tyre load over corners and time / its static load "
        "(0: a wheel lifts)", _ALL),
    Kpi("travel_peak", "m", "largest |cylinder stroke - its mean| over the corners", _ALL),
    Kpi("pressure_peak", "Pa", "largest pressure of any hydraulic volume (FMU outputs in Pa)",
        _ALL),
)}


def kpis_for(kind: str, rig: str) -> list[str]:
    """The names that apply to a run of ``kind`` on ``rig`` ("poster" or "road")."""
    names = [k.name for k in KPIS.values() if kind in k.kinds]
    if rig != "road":
        names = [n for n in names if n != "understeer_steady"]
    return names


def _last_period(t, frequency: float):
    return t >= t[-1] - 1.0 / frequency - 1e-12


def compute(names, kind: str, t, y: dict, *, frequency: float | None = None,
            pressure_outputs=()) -> dict[str, float]:
    """The KPIs ``names`` of one run (``frequency`` [Hz]: the periodic excitation's lowest)."""
    t = np.asarray(t, float)
    names = list(names)
    out: dict[str, float] = {}
    need = set(names)
    static = {c: float(y[f"Fz_tyre_{c}"][0]) for c in CORNERS if f"Fz_tyre_{c}" in y}
    if need & {"wk_rms_az", "vdv_az", "tyre_load_rms_rel", "travel_peak"}:
        from ..ride.kpi import ride_kpis

        sig = {k: v for k, v in y.items() if k == "az_body" or k.startswith(("Fz_tyre_",
                                                                              "stroke_"))}
        rk = ride_kpis(t, sig, static)
        for k in ("wk_rms_az", "vdv_az", "tyre_load_rms_rel", "travel_peak"):
            if k in need:
                out[k] = rk[k]
    roll = np.asarray(y["roll"]) if "roll" in y else None
    for n in names:
        if n in out:
            continue
        if n == "roll_amplitude":
            m = _last_period(t, frequency)
            out[n] = 0.5 * float(roll[m].max() - roll[m].min())
        elif n == "tyre_load_amplitude_rel":
            m = _last_period(t, frequency)
            out[n] = max(0.5 * float(y[f"Fz_tyre_{c}"][m].max() - y[f"Fz_tyre_{c}"][m].min())
                         / static[c] for c in CORNERS)
        elif n in ("roll_steady", "ay_steady", "understeer_steady", "roll_overshoot"):
            m = t >= t[0] + 0.7 * (t[-1] - t[0])
            if n == "ay_steady":
                out[n] = float(np.mean(y["ay_body"][m]))
            elif n == "understeer_steady":
                a = {c: np.abs(y[f"alpha_{c}"][m]) for c in CORNERS}
                out[n] = float(np.mean(0.5 * (a["fl"] + a["fr"]) - 0.5 * (a["rl"] + a["rr"])))
            else:
                steady = float(np.mean(roll[m]))
                if n == "roll_steady":
                    out[n] = steady
                else:
                    sign = 1.0 if steady >= 0 else -1.0
                    peak = sign * float(np.max(sign * roll))
                    out[n] = peak / steady - 1.0 if steady != 0 else float("nan")
        elif n == "settling_time":
            z = np.abs(y["z_body"] - y["z_body"][0])
            above = np.nonzero(z > 0.05 * z.max())[0]
            out[n] = float(t[above[-1]]) if above.size else 0.0
        elif n == "residual_oscillation":
            z = y["z_body"][t >= t[0] + 0.5 * (t[-1] - t[0])]
            out[n] = 0.5 * float(z.max() - z.min())
        elif n == "roll_peak":
            out[n] = float(np.max(np.abs(roll)))
        elif n == "roll_rms":
            out[n] = float(np.sqrt(np.mean((roll - roll[0]) ** 2)))
        elif n == "z_peak":
            out[n] = float(np.max(np.abs(y["z_body"] - y["z_body"][0])))
        elif n == "az_peak":
            out[n] = float(np.max(np.abs(y["az_body"])))
        elif n == "tyre_load_min_rel":
            out[n] = min(float(np.min(y[f"Fz_tyre_{c}"])) / static[c] for c in CORNERS)
        elif n == "pressure_peak":
            if not pressure_outputs:
                raise ValueError("pressure_peak: this FMU has no pressure output (unit Pa)")
            out[n] = max(float(np.max(y[p])) for p in pressure_outputs)
        else:
            raise ValueError(f"KPI {n!r}: expected one of {', '.join(KPIS)}")
    return {n: out[n] for n in names}
