"""The uORB messages the emulated PX4 modules pass each other (PX4's ``msg/*.msg``), as dataclasses,
and :class:`Topic`, a publication with a sequence counter (``uORB::Subscription::update`` semantics:
a subscriber sees a sample once).

* :class:`Sample`: what the estimator and the sensors publish, converted to floats once per simulated
  instant: position / velocity / acceleration (``vehicle_local_position``), attitude and body rates
  (``vehicle_attitude``, ``vehicle_angular_velocity``), specific force (``sensor_combined``) and the
  simulator's ground contact.
* :class:`OffboardSetpoint`: an accepted offboard setpoint (``vehicle_rates_setpoint``,
  ``vehicle_attitude_setpoint`` or ``trajectory_setpoint``, with the type_mask it came with).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["OffboardSetpoint", "Sample", "Topic"]


@dataclass
class Sample:
    """Measurement as floats (converted once per simulated instant)."""

    t: float
    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    q: tuple[float, float, float, float]
    rates: tuple[float, float, float]
    f_body: tuple[float, float, float]
    acc: tuple[float, float, float]
    landed: bool


@dataclass
class OffboardSetpoint:
    kind: str  # "rates" | "attitude" | "local"
    t: float
    rates: tuple[float, float, float | None] = (0.0, 0.0, None)
    thrust: float = 0.0
    q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    yaw_rate: float | None = None
    pos: tuple[float | None, float | None, float | None] = (None, None, None)
    vel: tuple[float | None, float | None, float | None] = (None, None, None)
    acc: tuple[float | None, float | None, float | None] = (None, None, None)
    yaw: float | None = None
    type_mask: int = 0


@dataclass(eq=False)
class Topic:
    """One uORB topic: its latest sample, the time it was published and how many were published.

    ``generation`` counts publications (0: never published); a subscriber that remembers the
    generation it last consumed knows whether a new sample is there, as ``Subscription::update``.
    """

    name: str
    generation: int = 0
    t: float = -math.inf
    sample: Sample | None = None

    def publish(self, t: float, sample: Sample) -> None:
        self.generation += 1
        self.t = t
        self.sample = sample
