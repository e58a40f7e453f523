"""Quaternion and Euler helpers of PX4's ``src/lib/matrix`` (``Quaternion``, ``Dcm``, ``Euler``),
``src/lib/mathlib`` (``math/Functions.hpp``: expo, deadzone, sqrt_linear; ``math/filter/AlphaFilter.hpp``;
``lib/slew_rate/SlewRate.hpp``) and ``src/lib/hysteresis`` (``systemlib::Hysteresis``), as the emulated
modules use them: pure floats, because they run at the control rate (numpy's per-call overhead would
dominate).

Conventions: quaternions (w, x, y, z) rotating body FRD vectors into NED, ZYX Euler angles.
"""

from __future__ import annotations

import math

__all__ = ["AlphaFilter", "Hysteresis", "SlewRate", "constrain", "deadzone", "euler", "expo", "expo_deadzone",
           "qmul", "qrot_inv", "quat_from_body_z_yaw", "quat_from_rotmat", "quat_from_yaw", "sqrt_linear", "wrap_pi"]


def qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Hamilton product a * b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def qrot_inv(q: tuple[float, ...], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """R(q)^T v: a NED vector into the body frame."""
    w, x, y, z = q
    vx, vy, vz = v
    # R columns/rows from the unit quaternion (body -> NED)
    r00 = 1 - 2 * (y * y + z * z)
    r01 = 2 * (x * y - w * z)
    r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z)
    r11 = 1 - 2 * (x * x + z * z)
    r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    return (r00 * vx + r10 * vy + r20 * vz, r01 * vx + r11 * vy + r21 * vz, r02 * vx + r12 * vy + r22 * vz)


def euler(q: tuple[float, ...]) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) of a body->NED quaternion (matrix::Eulerf)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    sp = 2 * (w * y - z * x)
    pitch = math.copysign(math.pi / 2, sp) if abs(sp) >= 1 else math.asin(sp)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def quat_from_rotmat(r: list[list[float]]) -> tuple[float, float, float, float]:
    """matrix::Quaternion(Dcm): the unit quaternion of a rotation matrix, w >= 0."""
    tr = r[0][0] + r[1][1] + r[2][2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    elif r[0][0] > r[1][1] and r[0][0] > r[2][2]:
        s = math.sqrt(1.0 + r[0][0] - r[1][1] - r[2][2]) * 2
        q = ((r[2][1] - r[1][2]) / s, 0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s)
    elif r[1][1] > r[2][2]:
        s = math.sqrt(1.0 + r[1][1] - r[0][0] - r[2][2]) * 2
        q = ((r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s)
    else:
        s = math.sqrt(1.0 + r[2][2] - r[0][0] - r[1][1]) * 2
        q = ((r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s)
    n = math.sqrt(sum(c * c for c in q))
    q = tuple(c / n for c in q)
    return q if q[0] >= 0 else (-q[0], -q[1], -q[2], -q[3])  # type: ignore[return-value]


def quat_from_body_z_yaw(bz: tuple[float, float, float], yaw: float) -> tuple[float, float, float, float]:
    """PX4's bodyzToAttitude: the attitude whose body z axis is bz (unit, NED) with heading yaw."""
    yc = (-math.sin(yaw), math.cos(yaw), 0.0)
    bx = (yc[1] * bz[2] - yc[2] * bz[1], yc[2] * bz[0] - yc[0] * bz[2], yc[0] * bz[1] - yc[1] * bz[0])
    n = math.sqrt(bx[0] ** 2 + bx[1] ** 2 + bx[2] ** 2)
    if n < 1e-6:  # thrust horizontal and along the heading's y axis: any x will do
        bx = (1.0, 0.0, 0.0)
    else:
        bx = (bx[0] / n, bx[1] / n, bx[2] / n)
    by = (bz[1] * bx[2] - bz[2] * bx[1], bz[2] * bx[0] - bz[0] * bx[2], bz[0] * bx[1] - bz[1] * bx[0])
    r = [[bx[0], by[0], bz[0]], [bx[1], by[1], bz[1]], [bx[2], by[2], bz[2]]]
    return quat_from_rotmat(r)


def wrap_pi(a: float) -> float:
    """matrix::wrap_pi: an angle into [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def quat_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """The level attitude with heading yaw."""
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def constrain(x: float, lo: float, hi: float) -> float:
    """math::constrain."""
    return lo if x < lo else hi if x > hi else x


def expo(value: float, e: float) -> float:
    """math::expo: (1 - e) x + e x^3 on x, e clipped to [-1, 1] and [0, 1]."""
    x = constrain(value, -1.0, 1.0)
    ec = constrain(e, 0.0, 1.0)
    return (1 - ec) * x + ec * x * x * x


def deadzone(value: float, dz: float) -> float:
    """math::deadzone: zero within +-dz, rescaled linearly to reach +-1 at +-1 outside it."""
    x = constrain(value, -1.0, 1.0)
    dzc = constrain(dz, 0.0, 0.99)
    if abs(x) <= dzc:
        return 0.0
    return (x - math.copysign(dzc, x)) / (1 - dzc)


def expo_deadzone(value: float, e: float, dz: float) -> float:
    """math::expo_deadzone: expo of the deadzoned value."""
    return expo(deadzone(value, dz), e)


def sqrt_linear(value: float) -> float:
    """math::sqrt_linear: 0 below 0, sqrt below 1, linear above."""
    if value < 0.0:
        return 0.0
    return math.sqrt(value) if value < 1.0 else value


class AlphaFilter:
    """AlphaFilter<float>: first-order low pass, alpha = dt / (tau + dt) set per sample."""

    def __init__(self, state: float = 0.0) -> None:
        self.alpha = 0.0
        self.state = state

    def set_parameters(self, dt: float, tau: float) -> None:
        den = tau + dt
        if den > 1e-7:
            self.alpha = dt / den

    def reset(self, state: float) -> None:
        self.state = state

    def update(self, sample: float) -> float:
        self.state += self.alpha * (sample - self.state)
        return self.state


class SlewRate:
    """SlewRate<float>: the value follows its target at most ``slew_rate`` per second."""

    def __init__(self, value: float = 0.0) -> None:
        self.slew_rate = 0.0
        self.value = value

    def update(self, target: float, dt: float) -> float:
        step = self.slew_rate * dt
        self.value = constrain(target, self.value - step, self.value + step)
        return self.value


class Hysteresis:
    """systemlib::Hysteresis: the state follows a requested change only after it has been requested for the
    change's time (``time_from_false`` to become true, ``time_from_true`` to become false; seconds)."""

    def __init__(self, state: bool = False, time_from_false: float = 0.0, time_from_true: float = 0.0) -> None:
        self.state = state
        self.requested = state
        self.time_from_false = time_from_false
        self.time_from_true = time_from_true
        self._since = 0.0

    def set_state_and_update(self, new_state: bool, now: float) -> None:
        if new_state != self.state:
            if new_state != self.requested:
                self.requested = new_state
                self._since = now
        else:
            self.requested = self.state
        self.update(now)

    def update(self, now: float) -> None:
        if self.requested != self.state:
            wait = self.time_from_true if self.state else self.time_from_false
            if now >= self._since + wait - 1e-9:
                self.state = self.requested
