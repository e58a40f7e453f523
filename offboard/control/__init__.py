"""Pure control math: no sockets, clocks or files.

Every controller has ``reset(state, reference=None)`` and ``update(state, reference) -> RateThrustSetpoint``
and exposes the internal signals of its last update as ``.diagnostics``.
"""

from .backstepping import L1OffboardController, L1OnboardController
from .baselines import PX4CascadedController, PX4Gains
from .params import ControllerConfig, L1Gains, NominalModel
from .trajectory import CircleTrajectory, FigureEightTrajectory, SetpointTrajectory, Trajectory
from .types import Diagnostics, RateThrustSetpoint, Reference, VehicleState

__all__ = [
    "CircleTrajectory",
    "ControllerConfig",
    "Diagnostics",
    "FigureEightTrajectory",
    "L1Gains",
    "L1OffboardController",
    "L1OnboardController",
    "NominalModel",
    "PX4CascadedController",
    "PX4Gains",
    "RateThrustSetpoint",
    "Reference",
    "SetpointTrajectory",
    "Trajectory",
    "VehicleState",
]
