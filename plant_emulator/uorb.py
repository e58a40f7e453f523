"""The uORB messages the emulated PX4 modules pass each other (PX4's ``msg/*.msg``), as dataclasses,
and :class:`Topic`, a publication with a sequence counter (``uORB::Subscription::update`` semantics:
a subscriber sees a sample once).

* :class:`Sample`: what the estimator and the sensors publish, converted to floats once per simulated
  instant: position / velocity / acceleration (``vehicle_local_position``), attitude and body rates
  (``vehicle_attitude``, ``vehicle_angular_velocity``), specific force (``sensor_combined``) and the
  simulator's ground contact.
* :class:`OffboardSetpoint`: an accepted offboard setpoint (``vehicle_rates_setpoint``,
  ``vehicle_attitude_setpoint`` or ``trajectory_setpoint``, with the type_mask it came with).
* :class:`ManualControlSetpoint`: ``manual_control_setpoint`` (msg/ManualControlSetpoint.msg): the
  pilot's sticks in [-1, 1] (throttle too), their source, the sample's time and validity.
* :class:`AttitudeSetpoint` / :class:`RatesSetpoint`: ``vehicle_attitude_setpoint`` and
  ``vehicle_rates_setpoint`` as the ATTITUDE_TARGET stream reads them, each with a publication counter
  (:class:`SetpointTopic`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["AttitudeSetpoint", "ManualControlSetpoint", "OffboardSetpoint", "RatesSetpoint", "Sample", "SetpointTopic",
           "Topic"]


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


#: manual_control_setpoint.data_source (ManualControlSetpoint.msg)
SOURCE_UNKNOWN = 0
SOURCE_RC = 1
SOURCE_MAVLINK_0 = 2


@dataclass
class ManualControlSetpoint:
    """manual_control_setpoint: sticks in [-1, 1] (throttle -1 = low, 0 = centre), PX4's field names;
    ``timestamp_sample`` the time the input arrived, ``timestamp`` the time manual_control published it."""

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    throttle: float = -1.0
    buttons: int = 0
    data_source: int = SOURCE_UNKNOWN
    timestamp_sample: float = -math.inf
    timestamp: float = -math.inf
    valid: bool = False
    sticks_moving: bool = False


@dataclass
class AttitudeSetpoint:
    """vehicle_attitude_setpoint: q_d and the norm of thrust_body (normalized collective thrust)."""

    t: float
    q_d: tuple[float, float, float, float]
    thrust: float


@dataclass
class RatesSetpoint:
    """vehicle_rates_setpoint: body rates (rad/s; NaN for an ignored axis) and the collective thrust."""

    t: float
    rates: tuple[float, float, float]
    thrust: float


@dataclass(eq=False)
class SetpointTopic:
    """A uORB topic of setpoints: the latest message and a publication counter (0: never published)."""

    name: str
    generation: int = 0
    msg: AttitudeSetpoint | RatesSetpoint | None = None

    def publish(self, msg: AttitudeSetpoint | RatesSetpoint) -> None:
        self.generation += 1
        self.msg = msg
