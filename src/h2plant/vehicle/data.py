"""Vehicle model data: loads ``model/vehicle/*.toml`` into immutable, SI-valued records.

Geometry (hardpoints, wheelbase, CoG position) is *build-time* data: it shapes the generated
kinematics and the Newton starting guesses. Masses, inertias, rates, tyre and road data become
*parameters* of the generated model (see :mod:`h2plant.vehicle.car`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..modeldata import Document, ModelDataError, load_toml, model_dir
from .catalogue import Catalogue, Entry, load_catalogue, load_inputs, parameter_keys
from .forces import RELATIONS

CORNERS = ("fl", "fr", "rl", "rr")
_ROD_POINTS = (
    ("upper_front_chassis", "upper_carrier"),
    ("upper_back_chassis", "upper_carrier"),
    ("lateral_chassis", "lateral_carrier"),
    ("trailing_chassis", "trailing_carrier"),
    ("tierod_chassis", "tierod_carrier"),
)
TIEROD = 4  # index of the rod whose chassis point rides on the steering rack


@dataclass(frozen=True)
class CornerGeometry:
    """Five-link corner in the chassis frame (origin at the sprung-mass CoG, ISO 8855).

    Attributes
    ----------
    name : ``"fl"``, ``"fr"``, ``"rl"`` or ``"rr"``.
    axle : ``"front"`` or ``"rear"``.
    side : +1 left, -1 right.
    steered : the tie rod's chassis point moves along y with the rack.
    wheel_centre : (3,) design wheel-centre position [m]; the carrier's reference point.
    rod_chassis : (5, 3) chassis end of each rod [m], chassis frame, rack centred.
    rod_carrier : (5, 3) carrier end of each rod [m], carrier frame (origin at the wheel centre,
        axes parallel to the chassis at design).
    rod_length : (5,) rod lengths [m].
    coil_chassis : (3,) upper coilover mount [m], chassis frame.
    coil_carrier : (3,) lower coilover mount [m], carrier frame.
    """

    name: str
    axle: str
    side: int
    steered: bool
    wheel_centre: np.ndarray
    rod_chassis: np.ndarray
    rod_carrier: np.ndarray
    rod_length: np.ndarray
    coil_chassis: np.ndarray
    coil_carrier: np.ndarray

    @property
    def coil_length_design(self) -> float:
        """Coilover mount-to-mount length at the design pose [m]."""
        return float(np.linalg.norm(self.wheel_centre + self.coil_carrier - self.coil_chassis))

    def flat(self) -> np.ndarray:
        """All geometry as one vector (the numeric input of the corner functions), length 45."""
        return np.concatenate(
            [
                self.wheel_centre,
                self.rod_chassis.ravel(),
                self.rod_carrier.ravel(),
                self.rod_length,
                self.coil_chassis,
                self.coil_carrier,
                [1.0 if self.steered else 0.0],
            ]
        )


GEOM_SIZE = 45


@dataclass(frozen=True)
class AxleData:
    track: float  # [m]
    unsprung_mass: float  # [kg] per corner
    unsprung_inertia: np.ndarray  # (3,) [kg m2] about carrier axes
    spring_rate: float  # [N/m] at the coilover
    bump_clearance: float  # [m] coilover travel before the bump stop
    bump_stiffness: float  # [N/m^2] quadratic law
    rebound_clearance: float  # [m]
    rebound_stiffness: float  # [N/m^2]
    end_stop_stiffness: float  # [N/m^2] quadratic law past the cylinder's full compression
    arb_rate: float  # [N/m] per unit of left-right travel difference


@dataclass(frozen=True)
class TyreData:
    FNOMIN: float  # [N]
    PCY1: float
    PDY1: float
    PDY2: float
    PEY1: float
    PEY2: float
    PKY1: float
    PKY2: float
    unloaded_radius: float  # [m]
    rolling_resistance: float  # [-]
    vertical_stiffness: float  # [N/m]
    vertical_damping: float  # [N s/m]
    relaxation_length: float  # [m]
    slip_speed_floor: float  # [m/s]


@dataclass(frozen=True)
class RoadData:
    bump_height: float
    bump_start: float
    bump_length: float
    bump_slope_length: float
    bump_corner_radius: float
    table_points: int
    table_start: float
    table_spacing: float
    initial_speed: float


@dataclass(frozen=True)
class CarData:
    """Everything the car model is built from (SI units)."""

    total_mass: float
    wheelbase: float
    front_load_fraction: float
    cog_height: float
    chassis_inertia: np.ndarray  # (3,) Ixx Iyy Izz [kg m2]
    front: AxleData
    rear: AxleData
    rack_wn: float  # [rad/s]
    rack_zeta: float
    max_rack_travel: float  # [m]
    drag_area: float  # [m2]
    air_density: float  # [kg/m3]
    gravity: float  # [m/s2]
    tyre: TyreData
    road: RoadData
    catalogue: Catalogue = None  # the parameter entries the values above come from
    inputs: tuple[Entry, ...] = ()  # the input entries, in input-vector order
    corners: dict[str, CornerGeometry] = field(default_factory=dict)

    @property
    def sprung_mass(self) -> float:
        return self.total_mass - 2 * (self.front.unsprung_mass + self.rear.unsprung_mass)

    @property
    def cog_to_front_axle(self) -> float:
        """Horizontal distance from the sprung CoG forward to the front axle [m].

        The total CoG lies ``(1 - f) L`` behind the front axle (f = front load fraction); the rear
        unsprung masses sit at the rear axle and the front ones at the front axle, so the sprung
        CoG is where the moment balance about the front axle puts it.
        """
        L = self.wheelbase
        a_total = (1.0 - self.front_load_fraction) * L
        return (self.total_mass * a_total - 2 * self.rear.unsprung_mass * L) / self.sprung_mass

    def static_wheel_load(self, corner: str) -> float:
        """Static vertical tyre load of one corner at design [N]."""
        f = self.front_load_fraction if corner[0] == "f" else 1.0 - self.front_load_fraction
        return 0.5 * f * self.total_mass * self.gravity


def _axle(doc: Document, axle: str, cat: Catalogue) -> AxleData:
    sec = doc.section(axle)

    def v(key, dimension):
        return cat.value(f"{axle}.{key}", dimension)

    a = AxleData(
        track=sec.quantity("track", "length", positive=True),
        unsprung_mass=v("unsprung_mass", "mass"),
        unsprung_inertia=np.array([v(f"unsprung_I{ax}", "inertia") for ax in ("xx", "yy", "zz")]),
        spring_rate=v("spring_rate", "stiffness"),
        bump_clearance=v("bump_clearance", "length"),
        bump_stiffness=v("bump_stiffness", "quadratic_stiffness"),
        rebound_clearance=v("rebound_clearance", "length"),
        rebound_stiffness=v("rebound_stiffness", "quadratic_stiffness"),
        end_stop_stiffness=v("end_stop_stiffness", "quadratic_stiffness"),
        arb_rate=v("arb_rate", "stiffness"),
    )
    for key, dimension in (("spring_preload", "force"), ("stroke_design", "length")):
        cat.expect(f"{axle}.{key}", dimension)  # computed when the car is built
    sec.finish(allowed_extra=parameter_keys(sec))
    return a


def _tyre(doc: Document, cat: Catalogue) -> TyreData:
    mf = doc.section("magic_formula")

    dims = {
        "FNOMIN": "force",
        **{k: "dimensionless" for k in ("PCY1", "PDY1", "PDY2", "PEY1", "PEY2", "PKY1", "PKY2")},
        "unloaded_radius": "length",
        "rolling_resistance": "dimensionless",
        "vertical_stiffness": "stiffness",
        "vertical_damping": "damping",
        "relaxation_length": "length",
        "slip_speed_floor": "velocity",
    }
    t = TyreData(**{k: cat.value(f"tyre.{k}", dim) for k, dim in dims.items()})
    for s in (doc.section("structure"), mf):
        s.finish(allowed_extra=parameter_keys(s))
    doc.finish()
    return t


def _road(doc: Document, cat: Catalogue) -> RoadData:
    b = doc.section("bump")
    t = doc.section("table")

    def v(key):
        return cat.value(f"road.{key}", "length")

    cat.expect("road.table_h", "length")
    road = RoadData(
        bump_height=v("bump_height"),
        bump_start=v("bump_start"),
        bump_length=v("bump_length"),
        bump_slope_length=v("bump_slope_length"),
        bump_corner_radius=v("bump_corner_radius"),
        table_points=t.integer("points", minimum=4),
        table_start=t.quantity("start", "length"),
        table_spacing=t.quantity("spacing", "length", positive=True),
        initial_speed=cat.value("v0", "velocity"),
    )
    r = doc.section("rig")
    for s in (b, t, r):
        s.finish(allowed_extra=parameter_keys(s))
    doc.finish()
    return road


def _corners(path: Path, data_no_corners: CarData) -> dict[str, CornerGeometry]:
    doc = load_toml(path)
    sc = doc.section("scale")
    scale = {
        "front": sc.quantity("front", "dimensionless", positive=True),
        "rear": sc.quantity("rear", "dimensionless", positive=True),
    }
    pts_sec = doc.section("points")
    names = ["wheel_centre"] + [n for pair in _ROD_POINTS for n in pair]
    raw = {n: pts_sec.vector(n, "length", 3) for n in dict.fromkeys(names)}
    co = doc.section("coilover")
    raw_coil = {n: co.vector(n, "length", 3) for n in ("chassis", "carrier")}
    for s in (sc, pts_sec, co, doc):
        s.finish()

    d = data_no_corners
    a = d.cog_to_front_axle
    b = d.wheelbase - a
    out = {}
    for name in CORNERS:
        axle = "front" if name[0] == "f" else "rear"
        side = 1 if name[1] == "l" else -1
        s = scale[axle]
        mirror = np.array([1.0, side, 1.0])
        # wheel-centre height at design: unloaded radius minus the static tyre deflection
        z_wc = d.tyre.unloaded_radius - d.static_wheel_load(name) / d.tyre.vertical_stiffness
        origin = np.array([a if axle == "front" else -b, 0.0, z_wc - d.cog_height])

        def chassis(p, origin=origin, s=s, mirror=mirror):
            return origin + s * p * mirror

        wc = chassis(raw["wheel_centre"])
        rod_c = np.array([chassis(raw[c]) for c, _ in _ROD_POINTS])
        rod_w = np.array([chassis(raw[w]) - wc for _, w in _ROD_POINTS])
        lengths = np.linalg.norm(wc + rod_w - rod_c, axis=1)
        out[name] = CornerGeometry(
            name=name,
            axle=axle,
            side=side,
            steered=(axle == "front"),
            wheel_centre=wc,
            rod_chassis=rod_c,
            rod_carrier=rod_w,
            rod_length=lengths,
            coil_chassis=chassis(raw_coil["chassis"]),
            coil_carrier=chassis(raw_coil["carrier"]) - wc,
        )
    half_track = abs(out["fl"].wheel_centre[1])
    if abs(2 * half_track - d.front.track) > 1e-3:
        raise sc.error(
            "front",
            scale["front"],
            f"a scale giving the front track {d.front.track:.4f} m (gives {2 * half_track:.4f} m)",
        )
    half_track = abs(out["rl"].wheel_centre[1])
    if abs(2 * half_track - d.rear.track) > 1e-3:
        raise sc.error(
            "rear",
            scale["rear"],
            f"a scale giving the rear track {d.rear.track:.4f} m (gives {2 * half_track:.4f} m)",
        )
    return out


#: The car's inputs and the quantity each is used as.
INPUT_DIMENSIONS = {
    "F_susp_{c}": "force",
    "z_road_{c}": "length",
    "steer": "angle",
    "F_drive": "force",
}


def _inputs(folder: Path) -> tuple[Entry, ...]:
    doc, entries = load_inputs(folder)
    found = set()
    for e in entries:
        if e.name not in INPUT_DIMENSIONS:
            raise ModelDataError(
                e.file,
                f"{e.field}.input",
                e.name,
                "an input of the car model; known: " + ", ".join(INPUT_DIMENSIONS),
            )
        dim = INPUT_DIMENSIONS[e.name]
        if e.dimension != dim:
            raise ModelDataError(
                e.file, f"{e.field}.unit", e.written_unit, f"a unit of {dim} ({e.name} is one)"
            )
        found.add(e.name)
    missing = [n for n in INPUT_DIMENSIONS if n not in found]
    if missing:
        raise ModelDataError(doc.file, missing[0], "<missing>", "an entry with this input")
    return tuple(entries)


def load_car_data(folder: str | Path | None = None) -> CarData:
    """Load the A6 data set from ``model/vehicle/`` (or ``folder``): the parameter catalogue
    (:mod:`.catalogue`) and the build-time data around it."""
    folder = Path(folder) if folder is not None else model_dir() / "vehicle"
    docs: dict[str, Document] = {}
    cat = load_catalogue(folder, docs)
    doc = docs["audi_a6.toml"]
    v = doc.section("vehicle")
    st = doc.section("steering")
    total_mass = v.quantity("total_mass", "mass", positive=True)
    front = _axle(doc, "front", cat)
    rear = _axle(doc, "rear", cat)
    base = CarData(
        total_mass=total_mass,
        wheelbase=v.quantity("wheelbase", "length", positive=True),
        front_load_fraction=v.quantity(
            "front_load_fraction", "dimensionless", minimum=0.3, maximum=0.7
        ),
        cog_height=v.quantity("cog_height", "length", positive=True),
        chassis_inertia=np.array(
            [cat.value(f"chassis.{k}", "inertia") for k in ("Ixx", "Iyy", "Izz")]
        ),
        front=front,
        rear=rear,
        rack_wn=cat.value("steering.rack_wn", "angular_frequency"),
        rack_zeta=cat.value("steering.rack_zeta", "dimensionless"),
        max_rack_travel=st.quantity("max_rack_travel", "length", positive=True),
        drag_area=cat.value("aero.drag_area", "area"),
        air_density=cat.value("aero.air_density", "density"),
        gravity=cat.value("gravity", "acceleration"),
        tyre=_tyre(docs["tyre_205_60R15.toml"], cat),
        road=_road(docs["road.toml"], cat),
        catalogue=cat,
    )
    cat.expect("chassis.mass", "mass")  # computed: total mass minus the unsprung masses
    if not base.sprung_mass > 0:
        raise v.error("total_mass", v.data["total_mass"], "more than the four unsprung masses")
    for s in (v, st, doc.section("chassis"), doc.section("environment"), doc.section("aero")):
        s.finish(allowed_extra=parameter_keys(s))
    doc.finish()
    cat.finish()
    cat.check_relations(RELATIONS)
    corners = _corners(folder / "five_link.toml", base)
    base = CarData(**{**base.__dict__, "inputs": _inputs(folder)})
    return CarData(**{**base.__dict__, "corners": corners})
