"""Units accepted in ``model/`` files and their conversion to SI.

Every number in ``model/`` is written with a unit; the loader converts it to SI and refuses a
unit of the wrong dimension. Dimensions are named by the quantity they measure (``"length"``,
``"pressure"``, ...); each maps to its SI unit and the other spellings it accepts.
"""

from __future__ import annotations

import math

# dimension -> {unit spelling: factor to the SI unit}. The first entry is the SI unit itself.
_UNITS: dict[str, dict[str, float]] = {
    "dimensionless": {"1": 1.0, "-": 1.0, "%": 0.01},
    "length": {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "km": 1e3},
    "area": {"m2": 1.0, "mm2": 1e-6, "cm2": 1e-4},
    "volume": {"m3": 1.0, "L": 1e-3, "l": 1e-3, "dm3": 1e-3, "cm3": 1e-6, "mL": 1e-6},
    "pressure": {"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "bar": 1e5},
    "mass": {"kg": 1.0, "g": 1e-3, "t": 1e3},
    "density": {"kg/m3": 1.0, "g/cm3": 1e3},
    "kinematic_viscosity": {"m2/s": 1.0, "mm2/s": 1e-6, "cSt": 1e-6},
    "dynamic_viscosity": {"Pa s": 1.0, "mPa s": 1e-3, "cP": 1e-3},
    "flow": {"m3/s": 1.0, "L/min": 1e-3 / 60.0, "l/min": 1e-3 / 60.0, "cm3/s": 1e-6},
    "force": {"N": 1.0, "kN": 1e3},
    "stiffness": {"N/m": 1.0, "N/mm": 1e3, "kN/m": 1e3},
    "quadratic_stiffness": {"N/m2": 1.0},  # force per squared length (bump stops)
    "damping": {"N s/m": 1.0, "kN s/m": 1e3},
    "torsional_stiffness": {"N m/rad": 1.0, "N m/deg": 180.0 / math.pi},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0, "mrad": 1e-3},
    "current": {"A": 1.0, "mA": 1e-3},
    "time": {"s": 1.0, "ms": 1e-3},
    "velocity": {"m/s": 1.0, "km/h": 1.0 / 3.6},
    "acceleration": {"m/s2": 1.0},
    "frequency": {"Hz": 1.0},
    "angular_frequency": {"rad/s": 1.0, "Hz": 2.0 * math.pi},
    "inertia": {"kg m2": 1.0},
    "conductance": {"m3/(s Pa)": 1.0, "(L/min)/bar": 1e-3 / 60.0 / 1e5},
    "resistance": {"Pa s/m3": 1.0, "bar/(L/min)": 1e5 / (1e-3 / 60.0)},
    "quadratic_resistance": {"Pa s2/m6": 1.0, "bar/(L/min)2": 1e5 / (1e-3 / 60.0) ** 2},
    "area_per_current": {"m2/A": 1.0, "mm2/A": 1e-6},
    "per_length": {"1/m": 1.0},
    "inverse_pressure": {"1/Pa": 1.0, "1/N": 1.0},
}

SI_UNIT: dict[str, str] = {dim: next(iter(spellings)) for dim, spellings in _UNITS.items()}


class UnitError(ValueError):
    """A unit spelling that is unknown or of the wrong dimension."""


def dimensions() -> list[str]:
    """Names of all dimensions the loader knows."""
    return list(_UNITS)


def accepted_units(dimension: str) -> list[str]:
    """Unit spellings accepted for ``dimension``, SI unit first."""
    return list(_UNITS[dimension])


def to_si(value: float, unit: str, dimension: str) -> float:
    """Convert ``value`` written in ``unit`` to the SI unit of ``dimension``.

    Raises
    ------
    UnitError
        If ``unit`` is not a spelling of ``dimension``; the message lists the accepted ones.
    """
    if dimension not in _UNITS:
        raise KeyError(f"unknown dimension {dimension!r}")
    table = _UNITS[dimension]
    if unit not in table:
        other = [d for d, t in _UNITS.items() if unit in t]
        found = f" ({unit!r} is a unit of {other[0]})" if other else ""
        raise UnitError(
            f"unit {unit!r} is not a unit of {dimension}{found}; expected one of "
            + ", ".join(repr(u) for u in table)
        )
    return float(value) * table[unit]
