"""``offboard serve``'s program once the pilot has engaged it: the mission flown from where the vehicle is.

The mission origin is the engagement point (the position when PX4 reported OFFBOARD); the reference
starts from the vehicle's position and velocity there (:func:`~offboard.programs.legs.join`, a C^4 leg of
``join_s`` to the trajectory's first point, usually the origin itself), then the trajectory follows on the
vehicle's clock. The take-off leg of ``offboard fly`` does not apply. When the trajectory has ended, the
mission's ``on_end`` says what happens: ``hold`` (its last point, until the pilot switches away),
``px4_hold`` (ask PX4 for Hold) or ``land`` (ask PX4 for Land); serve keeps flying the last point until
PX4 leaves OFFBOARD.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from ..control.types import Reference
from ..mission import Mission
from .legs import join

__all__ = ["EngagedMission", "Leg"]


class Leg(StrEnum):
    JOIN = "join"
    MISSION = "mission"
    END = "end"


class EngagedMission:
    """The references of one engagement (pure; times are the vehicle's clock).

    ``start(t0, velocity)``: the engagement began at vehicle time t0 with the vehicle at the mission
    origin moving at ``velocity`` (m/s NED, the velocity the law sees). Then ``reference(t)`` and ``leg(t)``.
    """

    def __init__(self, mission: Mission, join_s: float = 2.0) -> None:
        self.mission = mission
        self.join_s = float(join_s)
        self.t0 = 0.0
        self._join = None
        self.end_announced = False

    def start(self, t0: float, velocity) -> None:
        self.t0 = float(t0)
        first = self.mission.trajectory.sample(0.0).position
        self._join = join(np.zeros(3), np.asarray(velocity, dtype=float), first, self.join_s)
        self.end_announced = False

    @property
    def mission_t0(self) -> float:
        return self.t0 + self.join_s

    def leg(self, t: float) -> Leg:
        tm = t - self.mission_t0
        if tm < 0.0:
            return Leg.JOIN
        if tm < self.mission.trajectory.duration:
            return Leg.MISSION
        return Leg.END

    def t_mission(self, t: float) -> float | None:
        tm = t - self.mission_t0
        return tm if tm >= 0.0 else None

    def reference(self, t: float) -> Reference:
        tm = t - self.mission_t0
        if tm < 0.0:
            return self._join.sample(t - self.t0)
        return self.mission.trajectory.sample(min(tm, self.mission.trajectory.duration))
