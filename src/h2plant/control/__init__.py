"""Controller design on the plant: exact linearisations (python-control), the semi-active
design model, the reduced plant, the valve force map, the controllers (an MPC among them), the
clairvoyant bound and the closed loop on the FMU. Guide: ``docs/control.md``."""

from .linear import (
    Invariants,
    OperatingPoint,
    bilinear_terms,
    invariant_basis,
    linearize,
    linearize_fmu,
    modal_transform,
    operating_point,
)

__all__ = ["linearize"]
__all__ += ["Invariants", "OperatingPoint", "bilinear_terms", "invariant_basis", "linearize_fmu",
            "modal_transform", "operating_point"]

# semi-active control: design model, valve map, controllers, closed loop
from .clairvoyant import BoundResult, clairvoyant_bound  # noqa: E402
from .closed_loop import (  # noqa: E402
    Case,
    ClosedLoopResult,
    CurrentSchedule,  # noqa: E402
    closed_loop,
    run_cases,
)
from .controllers import (  # noqa: E402
    DEFAULTS,
    NAMES,
    Controller,
    KalmanEstimator,  # noqa: E402
    design,
)
from .controllers import _valve_map_cached as valve_force_map  # noqa: E402
from .design_model import DesignModel, circuit_stiffness, design_model  # noqa: E402
from .reduced_plant import ReducedPlant, reduced_plant  # noqa: E402
from .valve_map import I_MAX, I_MIN, ValveForceMap  # noqa: E402

__all__ += ["Case", "ClosedLoopResult", "closed_loop", "run_cases", "DEFAULTS", "NAMES",
            "Controller", "design", "valve_force_map", "DesignModel", "circuit_stiffness",
            "design_model", "I_MAX", "I_MIN", "ValveForceMap", "BoundResult",
            "clairvoyant_bound", "CurrentSchedule", "KalmanEstimator", "ReducedPlant",
            "reduced_plant"]
