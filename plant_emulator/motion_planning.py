"""PX4's ``src/lib/motion_planning`` (``VelocitySmoothing.cpp``, ``ManualVelocitySmoothingZ.cpp``): the
jerk-limited velocity trajectory the manual flight tasks smooth the vertical stick with (MPC_POS_MODE 3
and 4).

:class:`VelocitySmoothing`: from the current (acceleration, velocity, position) to a velocity setpoint in
the least time with the jerk and acceleration limited: a jerk phase T1, a constant-acceleration phase T2
and a jerk phase T3 of the opposite sign (``updateDurationsMinimizeTotalTime``), evaluated piecewise
(``updateTraj``). :class:`ManualVelocitySmoothingZ`: the vertical one, with separate limits up and down,
which locks the position when the trajectory has stopped (|v| < 0.1 m/s, |a| < 0.2 m/s^2) with the stick
at rest, and on unlocking restarts from the controller's velocity setpoint and the estimated position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["ManualVelocitySmoothingZ", "VelocitySmoothing"]

_EPS = 1.1920929e-07  # FLT_EPSILON


def _sign(x: float) -> int:
    return (x > 0) - (x < 0)


@dataclass
class _State:
    j: float = 0.0
    a: float = 0.0
    v: float = 0.0
    x: float = 0.0


class VelocitySmoothing:
    """VelocitySmoothing: a time-optimal jerk-limited velocity trajectory (module docstring)."""

    def __init__(self, accel: float = 0.0, vel: float = 0.0, pos: float = 0.0) -> None:
        self.max_jerk = 1.0
        self.max_accel = 1.0
        self.max_vel = 1.0
        self.t1 = self.t2 = self.t3 = 0.0
        self._local_time = 0.0
        self._direction = 0
        self._vel_sp = 0.0
        self.state = _State()
        self._init = _State()
        self.reset(accel, vel, pos)

    def reset(self, accel: float, vel: float, pos: float) -> None:
        self.state = _State(0.0, accel, vel, pos)
        self._init = _State(0.0, accel, vel, pos)

    def set_current_velocity(self, v: float) -> None:
        self.state.v = self._init.v = v

    def set_current_position(self, x: float) -> None:
        self.state.x = self._init.x = x

    @staticmethod
    def _saturate_t1(a0: float, j: float, t1: float, a_max: float) -> float:
        acc = a0 + j * t1
        if acc > a_max:
            return (a_max - a0) / j
        if acc < -a_max:
            return (-a_max - a0) / j
        return t1

    def _compute_t1(self, a0: float, v3: float, j: float, a_max: float) -> float:
        delta = 2.0 * a0 * a0 + 4.0 * j * v3
        if delta < 0.0:
            return 0.0
        sd = math.sqrt(delta)
        t1p = (-a0 + 0.5 * sd) / j
        t1m = (-a0 - 0.5 * sd) / j
        t3p = a0 / j + t1p
        t3m = a0 / j + t1m
        t1 = 0.0
        if t1p >= 0.0 and t3p >= 0.0:
            t1 = t1p
        elif t1m >= 0.0 and t3m >= 0.0:
            t1 = t1m
        return max(self._saturate_t1(a0, j, t1, a_max), 0.0)

    @staticmethod
    def _compute_t2(t1: float, t3: float, a0: float, v3: float, j: float) -> float:
        den = a0 + j * t1
        t2 = 0.0
        if abs(den) > _EPS:
            t2 = (-0.5 * t1 * t1 * j - t1 * t3 * j - t1 * a0 + 0.5 * t3 * t3 * j - t3 * a0 + v3) / den
        return max(t2, 0.0)

    def _vel_at_zero_acc(self) -> float:
        s = self.state
        v = s.v
        if abs(s.a) > _EPS:
            j = -_sign(s.a) * self.max_jerk
            t = -s.a / j
            v = s.v + s.a * t + 0.5 * j * t * t
        return v

    def update_durations(self, vel_setpoint: float) -> None:
        """updateDurations: plan from the current state to the (clipped) velocity setpoint."""
        self._vel_sp = min(max(vel_setpoint, -self.max_vel), self.max_vel)
        self._local_time = 0.0
        self._init = _State(self.state.j, self.state.a, self.state.v, self.state.x)
        direction = _sign(self._vel_sp - self._vel_at_zero_acc())
        self._direction = direction if direction != 0 else _sign(self.state.a)
        j = self._direction * self.max_jerk
        dv = self._vel_sp - self.state.v
        if abs(j) > _EPS:
            self.t1 = self._compute_t1(self.state.a, dv, j, self.max_accel)
            self.t3 = max(self.state.a / j + self.t1, 0.0)
            self.t2 = self._compute_t2(self.t1, self.t3, self.state.a, dv, j)
        else:
            self.t1 = self.t2 = self.t3 = 0.0

    @staticmethod
    def _poly(j: float, a0: float, v0: float, x0: float, t: float, d: float) -> _State:
        jt = d * j
        t2 = t * t
        return _State(jt, a0 + jt * t, v0 + a0 * t + 0.5 * jt * t2, x0 + v0 * t + 0.5 * a0 * t2 + jt * t2 * t / 6.0)

    def update_traj(self, dt: float) -> None:
        """updateTraj: the state dt further along the planned trajectory."""
        self._local_time += dt
        rem = self._local_time
        i = self._init
        t1 = min(rem, self.t1)
        s = self._poly(self.max_jerk, i.a, i.v, i.x, t1, self._direction)
        rem -= t1
        if rem > 0.0:
            t2 = min(rem, self.t2)
            s = self._poly(0.0, s.a, s.v, s.x, t2, 0.0)
            rem -= t2
        if rem > 0.0:
            t3 = min(rem, self.t3)
            s = self._poly(self.max_jerk, s.a, s.v, s.x, t3, -self._direction)
            rem -= t3
        if rem > 0.0:
            s = self._poly(0.0, 0.0, s.v, s.x, rem, 0.0)
        self.state = s


class ManualVelocitySmoothingZ:
    """ManualVelocitySmoothingZ (module docstring)."""

    def __init__(self) -> None:
        self.trajectory = VelocitySmoothing()
        self.max_accel_up = self.max_accel_down = 1.0
        self.max_vel_up = self.max_vel_down = 1.0
        self.state = _State()
        self.vel_sp_feedback = 0.0
        self.position_estimate = 0.0
        self.position_lock_active = False
        self.position_setpoint_locked = math.nan

    def reset(self, accel: float, vel: float, pos: float) -> None:
        self.trajectory.reset(accel, vel, pos)
        self.position_lock_active = False
        self.position_setpoint_locked = math.nan

    def set_current_position(self, pos: float) -> None:
        self.state.x = pos
        self.trajectory.set_current_position(pos)
        self.position_estimate = pos
        if self.position_lock_active:
            self.position_setpoint_locked = pos

    def update(self, dt: float, velocity_target: float) -> None:
        tr = self.trajectory
        tr.update_traj(dt)
        s = tr.state
        self.state = _State(s.j, s.a, s.v, s.x)
        if velocity_target < 0.0:  # up
            tr.max_accel, tr.max_vel = self.max_accel_up, self.max_vel_up
        else:
            tr.max_accel, tr.max_vel = self.max_accel_down, self.max_vel_down
        if abs(self.state.v) < 0.1 and abs(self.state.a) < 0.2 and abs(velocity_target) <= _EPS:
            self.position_lock_active = True
            self.position_setpoint_locked = self.state.x
        else:
            if self.position_lock_active:
                fb = self.vel_sp_feedback if math.isfinite(self.vel_sp_feedback) else self.state.v
                tr.set_current_velocity(fb)
                self.state.v = fb
                self.position_lock_active = False
                self.position_setpoint_locked = math.nan
            tr.set_current_position(self.position_estimate)
        tr.update_durations(velocity_target)
