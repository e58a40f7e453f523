"""Reference legs around a mission (pure): the take-off climb, the descent, and the join from the state the
vehicle is in when a program takes it over to the mission's first point."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control.trajectory import SetpointTrajectory, smooth_move
from ..control.types import Reference

__all__ = ["DescentTrajectory", "join", "smooth_move"]

# smootherstep of order 9: s(0) = 0, s(1) = 1, derivatives 1..4 vanish at both ends (C^4 joins)
_S = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_S_INT = _S.integ()
_S_D = [_S.deriv(k) for k in (1, 2, 3)]


@dataclass
class DescentTrajectory:
    """A vertical descent from rest at ``start``: the speed ramps from 0 to ``speed`` (m/s, down) with a
    C^4 profile over ``ramp_s``, then stays constant until z reaches ``floor_z`` (NED, below the
    ground, so that the vehicle touches down while the reference still descends), where it stops."""

    start: np.ndarray
    speed: float
    floor_z: float
    ramp_s: float = 1.0
    hold_s: float = 0.0  # hold at ``start`` first (after an interrupt)

    def sample(self, t: float) -> Reference:
        p = np.array(self.start, dtype=float)
        t = t - self.hold_s
        if t <= 0.0:
            return Reference(position=p)
        v, Ta = self.speed, self.ramp_s
        if t < Ta:
            tau = t / Ta
            dz = v * Ta * float(_S_INT(tau))
            vel = v * float(_S(tau))
            acc = v * float(_S_D[0](tau)) / Ta
            jerk = v * float(_S_D[1](tau)) / Ta**2
            snap = v * float(_S_D[2](tau)) / Ta**3
        else:
            dz = v * Ta * 0.5 + v * (t - Ta)
            vel, acc, jerk, snap = v, 0.0, 0.0, 0.0
        z = p[2] + dz
        if z >= self.floor_z:
            p[2] = self.floor_z
            return Reference(position=p)
        p[2] = z
        e = np.array([0.0, 0.0, 1.0])
        return Reference(position=p, velocity=vel * e, acceleration=acc * e, jerk=jerk * e, snap=snap * e)

    @property
    def duration(self) -> float:
        dist = max(0.0, self.floor_z - float(self.start[2]))
        return self.hold_s + self.ramp_s + max(0.0, dist - self.speed * self.ramp_s * 0.5) / self.speed


def join(start, velocity, end, duration: float) -> SetpointTrajectory:
    """A C^4 reference from where the vehicle is and how it moves (``start``, ``velocity``; its
    acceleration and higher derivatives taken as zero) to rest at ``end`` within ``duration``: the set
    point filter of :func:`smooth_move`, started with that velocity. Where a pilot hands a moving vehicle
    over, the reference so begins at its state: no step in the position or velocity error."""
    bw = 13.0 / max(duration, 1e-3)
    return SetpointTrajectory([(0.0, np.asarray(end, dtype=float))], bandwidth=bw, duration=duration,
                              start=np.asarray(start, dtype=float), start_velocity=np.asarray(velocity, dtype=float))
