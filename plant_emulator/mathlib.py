"""Quaternion and Euler helpers of PX4's ``src/lib/matrix`` (``Quaternion``, ``Dcm``, ``Euler``) and
``src/lib/mathlib``, as the emulated modules use them: pure floats, because they run at the control
rate (numpy's per-call overhead would dominate).

Conventions: quaternions (w, x, y, z) rotating body FRD vectors into NED, ZYX Euler angles.
"""

from __future__ import annotations

import math

__all__ = ["euler", "qmul", "qrot_inv", "quat_from_body_z_yaw", "quat_from_rotmat", "wrap_pi"]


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
