"""Pure control math: no sockets, clocks or files. See README for the API."""

from .params import ControllerConfig, L1Gains, NominalModel
from .types import Diagnostics, RateThrustSetpoint, Reference, VehicleState

__all__ = [
    "ControllerConfig",
    "Diagnostics",
    "L1Gains",
    "NominalModel",
    "RateThrustSetpoint",
    "Reference",
    "VehicleState",
]
