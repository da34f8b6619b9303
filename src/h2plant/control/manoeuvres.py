"""Excitations of closed-loop runs: ISO 8608 roads, the sleeping policeman, entry curving and a
step steer, each as FMU start values plus input time series.

The campaign of ``h2plant control`` is data: ``model/control/campaign.toml``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

RIGS = ("poster", "road", "any")


@dataclass
class Excitation:
    """What drives one closed-loop run.

    Attributes
    ----------
    name : str
    rig : ``"poster"``, ``"road"`` or ``"any"`` (the ISO roads run on both rigs: on the road
        rig the heights add to the road profile under each wheel).
    duration : float [s]
    speed : float or None [m/s]: forward speed (road rig: ``v0`` and the PI speed target).
    params : dict of FMU start values (road profile, ...).
    """

    name: str
    rig: str
    duration: float
    speed: float | None = None
    params: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.rig not in RIGS:
            raise ValueError(f"{self.name}: rig = {self.rig!r}: expected one of {RIGS}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"{self.name}: duration = {self.duration!r}: expected > 0 s")
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"{self.name}: speed = {self.speed!r}: expected > 0 m/s")

    def inputs(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """FMU input name -> values at the times ``t`` [s] (held over each sample)."""
        return {}

    def start_values(self, rig: str) -> dict:
        if self.rig not in ("any", rig):
            raise ValueError(f"excitation {self.name!r} runs on the {self.rig} rig, not the "
                             f"{rig} rig")
        out = dict(self.params)
        if rig == "road" and self.speed is not None:
            out["v0"] = self.speed
        return out


@dataclass
class IsoRoad(Excitation):
    """ISO 8608 random road: left and right tracks, rear wheels behind by the wheelbase."""

    road_class: str = "C"
    seed: int = 0
    coherence: str = "isotropic"
    track_width: float = 1.555
    wheelbase: float = 2.76
    taper: float = 1.0

    def __post_init__(self):
        super().__post_init__()
        from ..ride.iso8608 import iso8608_tracks

        if self.speed is None:
            raise ValueError(f"{self.name}: an ISO road needs a speed in m/s")
        if not (math.isfinite(self.taper) and 0 <= self.taper < self.duration):
            raise ValueError(f"{self.name}: taper = {self.taper!r}: expected 0 <= taper < "
                             f"duration ({self.duration} s)")
        length = self.speed * self.duration + self.wheelbase
        self.tracks = iso8608_tracks(self.road_class, length, self.seed,
                                     track_width=self.track_width, coherence=self.coherence)

    def inputs(self, t):
        from ..ride.iso8608 import corner_inputs

        t = np.asarray(t, float)
        z = corner_inputs(*self.tracks, self.speed, self.wheelbase, t, s0=self.wheelbase)
        if self.taper > 0:
            w = np.clip(t / self.taper, 0.0, 1.0)
            w = w * w * (3 - 2 * w)  # C1 fade-in from the flat start
            z = {k: v * w for k, v in z.items()}
        return z


@dataclass
class SteerRamp(Excitation):
    """Road-wheel angle ramped (C1 smoothstep) from 0 to ``angle`` [rad] from ``start`` over
    ``rise_time`` [s], then held: entry curving (1 s ramp) or a step steer (0.15 s)."""

    angle: float = 0.0
    start: float = 1.0
    rise_time: float = 1.0

    def __post_init__(self):
        self.rig = "road"
        super().__post_init__()
        if not (math.isfinite(self.rise_time) and self.rise_time > 0):
            raise ValueError(f"{self.name}: rise_time = {self.rise_time!r}: expected > 0 s")

    def inputs(self, t):
        w = np.clip((np.asarray(t, float) - self.start) / self.rise_time, 0.0, 1.0)
        return {"steer": self.angle * w * w * (3 - 2 * w)}


def design_delay(campaign: dict) -> float:
    """The sensor delay [s] the model-based designs compensate (their ``sensor_delay``): the
    campaign's ``delay`` in whole control steps ``dt``, the nearest."""
    dt = campaign["dt"]
    return round(campaign["delay"] / dt) * dt


def load_campaign(path=None) -> dict:
    """``{"dt", "noise", "delay", "currents", "speed_control", "excitations"}`` from the TOML."""
    from ..modeldata import load_toml, model_dir

    doc = load_toml(path or model_dir() / "control" / "campaign.toml")
    c = doc.section("controller")
    out = {
        "dt": c.quantity("dt", "time", positive=True, maximum=0.1),
        "noise": {"accel": c.quantity("accel_noise", "acceleration", nonnegative=True),
                  "vel": c.quantity("vel_noise", "velocity", nonnegative=True)},
        "delay": c.quantity("delay", "time", nonnegative=True, maximum=0.1),
        "currents": [float(v) for v in c.vector("constant_currents", "current")],
    }
    c.finish()
    sc = doc.section("speed_control")
    out["speed_control"] = (sc.quantity("kp", "damping", nonnegative=True),
                            sc.quantity("ki", "stiffness", nonnegative=True))
    sc.finish()
    common = doc.section("road_common")
    coherence = common.string("coherence", ("independent", "identical", "isotropic"))
    taper = common.quantity("taper", "time", nonnegative=True)
    common.finish()
    ex = []
    for sec in doc.sections("road"):
        ex.append(IsoRoad(
            name=sec.string("name"), rig="any",
            duration=sec.quantity("duration", "time", positive=True),
            speed=sec.quantity("speed", "velocity", positive=True),
            road_class=sec.string("road_class", tuple("ABCDEFGH")), seed=sec.integer("seed", 0),
            coherence=coherence, taper=taper))
        sec.finish()
    b = doc.section("bump")
    ex.append(Excitation(
        name=b.string("name"), rig="road", duration=b.quantity("duration", "time", positive=True),
        speed=b.quantity("speed", "velocity", positive=True),
        params={"road.bump_height": b.quantity("height", "length", positive=True),
                "road.bump_length": b.quantity("length", "length", positive=True),
                "road.bump_slope_length": b.quantity("slope_length", "length", positive=True),
                "road.bump_start": b.quantity("start", "length")}))
    b.finish()
    for key in ("curving", "step_steer"):
        s = doc.section(key)
        ex.append(SteerRamp(
            name=s.string("name"), rig="road",
            duration=s.quantity("duration", "time", positive=True),
            speed=s.quantity("speed", "velocity", positive=True),
            angle=s.quantity("angle", "angle"), start=s.quantity("start", "time", nonnegative=True),
            rise_time=s.quantity("rise_time", "time", positive=True)))
        s.finish()
    out["excitations"] = {e.name: e for e in ex}
    m = doc.section("mpc")
    out["mpc"] = {"preview": m.boolean("preview")}
    m.finish()
    cv = doc.section("clairvoyant")
    out["clairvoyant"] = {"roads": cv.strings("roads"),
                          "duration": cv.quantity("duration", "time", positive=True),
                          "max_iterations": int(cv.quantity("max_iterations", "dimensionless",
                                                            positive=True)),
                          "share_target": cv.quantity("share_target", "dimensionless",
                                                      positive=True, maximum=1.0),
                          "gain_target": cv.quantity("gain_target", "dimensionless",
                                                     positive=True, maximum=1.0)}
    cv.finish()
    for name in out["clairvoyant"]["roads"]:
        if name not in out["excitations"] or not hasattr(out["excitations"][name],
                                                         "road_class"):
            raise cv.error("roads", name, "names of the campaign's ISO roads")
    out["robustness"] = _robustness(doc.section("robustness"), out["excitations"])
    doc.finish()
    return out


def _robustness(sec, excitations) -> dict:
    """The ``[robustness]`` section: road, noise factor, delay [s], parameter corners."""
    from ..plant import variant
    from ..units import dimensions, to_si

    name = sec.string("excitation")
    if name not in excitations:
        raise sec.error("excitation", name, "one of " + ", ".join(excitations))
    out = {"excitation": name,
           "noise_factor": sec.quantity("noise_factor", "dimensionless", positive=True),
           "delay": sec.quantity("delay", "time", nonnegative=True, maximum=1.0)}
    units = {v.name: v for v in variant("H2Poster").spec.params}
    params = []
    for p in sec.sections("parameter"):
        pname = p.string("name")
        if pname not in units:
            raise p.error("name", pname, "a parameter of the H2 variants")
        var = units[pname]
        dim = next((d for d in dimensions() if _si_unit_ok(var.unit, d, to_si)), None)
        if dim is None:
            raise p.error("name", pname, f"a parameter with a known unit (has {var.unit!r})")
        lo, hi = p.quantity("low", dim), p.quantity("high", dim)
        if not (var.min <= lo < hi <= var.max):
            raise p.error("low", lo, f"low < high inside the parameter's range "
                                     f"[{var.min:g}, {var.max:g}] {var.unit}")
        params.append((pname, lo, hi))
        p.finish()
    corners = sec.section("corners")
    names = corners.strings("names")
    for c in names:
        if len(c) != len(params) or set(c) - {"l", "h"}:
            raise corners.error("names", c, f"{len(params)} letters l or h, one per parameter")
    corners.finish()
    out["corners"] = {c: {pn: (lo if ch == "l" else hi) for ch, (pn, lo, hi) in zip(c, params)}
                      for c in names}
    out["parameters"] = params
    sec.finish()
    return out


def _si_unit_ok(unit, dim, to_si) -> bool:
    """Whether ``unit`` (a variable's SI unit) is the SI unit of dimension ``dim``."""
    from ..units import UnitError

    try:
        return to_si(1.0, unit, dim) == 1.0
    except UnitError:
        return False
