"""Data types shared by every controller, simulator and the MAVLink edge.

Frames and units follow PX4: world NED, body FRD, SI units, quaternions in
MAVLink order ``(w, x, y, z)`` rotating body vectors into NED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

GRAVITY = 9.81  # m/s^2, Table I's g
E_Z = np.array([0.0, 0.0, 1.0])


def _vec3(v, name: str) -> np.ndarray:
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,):
        raise ValueError(f"{name} must have 3 elements, got shape {a.shape}")
    return a


def finite_floats(*vectors) -> bool:
    """True when no entry of the vectors (arrays or sequences of floats) is NaN or inf: one Python sum
    over the entries (inf - inf is NaN), the hot-path check. A sum that overflows counts as not finite."""
    total = 0.0
    for a in vectors:
        total += sum(a.tolist() if isinstance(a, np.ndarray) else a)
    return math.isfinite(total)


def tilt_cone_scale(x: float, y: float, up: float, tan_max: float) -> float:
    """The factor (<= 1) that brings the horizontal part (x, y) of a thrust vector whose upward part is
    ``up`` (N, >= 0) back into the cone of half-angle atan(tan_max) around vertical, its vertical part kept
    (PX4's MPC_TILTMAX_AIR limit); 1.0 inside the cone."""
    hmax = up * tan_max
    hn = math.sqrt(x * x + y * y)
    return hmax / hn if hn > hmax else 1.0


def rotmat_rows(q) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    """The rows of R (body FRD -> NED) of a quaternion (w, x, y, z), normalised, as Python floats."""
    w, x, y, z = q.tolist() if isinstance(q, np.ndarray) else (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.0:  # a zero quaternion has no rotation: NaN rows, as a division by its zero norm gives
        n = math.nan
    w, x, y, z = w / n, x / n, y / n, z / n
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def quat_to_rotmat(q) -> np.ndarray:
    """Rotation matrix R (body FRD -> NED) of a quaternion (w, x, y, z); normalises q."""
    return np.array(rotmat_rows(q))


def rotmat_to_quat(R) -> np.ndarray:
    """Quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def skew(a) -> np.ndarray:
    """The map a -> [a]x of the paper (eq. (3)): skew(a) @ b == cross(a, b)."""
    x, y, z = a
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def yaw_of(R) -> float:
    """Heading (rad) of a body-to-NED rotation matrix."""
    return float(np.arctan2(R[1, 0], R[0, 0]))


@dataclass
class VehicleState:
    """What the controller knows about the vehicle at time ``t``.

    Attributes:
        t: time in s (vehicle clock).
        position: (3,) m, NED.
        velocity: (3,) m/s, NED.
        attitude: (4,) quaternion (w, x, y, z), body FRD -> NED.
        body_rates: (3,) rad/s, FRD.
        acceleration: (3,) m/s^2, NED, the kinematic acceleration dv/dt; ``None`` when not measured.
    """

    t: float
    position: np.ndarray
    velocity: np.ndarray
    attitude: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    body_rates: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acceleration: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.t = float(self.t)
        self.position = _vec3(self.position, "position")
        self.velocity = _vec3(self.velocity, "velocity")
        q = np.asarray(self.attitude, dtype=float).reshape(-1)
        if q.shape != (4,):
            raise ValueError(f"attitude must be a quaternion (w, x, y, z), got shape {q.shape}")
        self.attitude = q
        self.body_rates = _vec3(self.body_rates, "body_rates")
        if self.acceleration is not None:
            self.acceleration = _vec3(self.acceleration, "acceleration")

    @property
    def rotation(self) -> np.ndarray:
        """R, body FRD -> NED (3, 3)."""
        return quat_to_rotmat(self.attitude)

    def is_finite(self) -> bool:
        """All fields finite and a usable (non-zero) quaternion."""
        acc = self.acceleration
        try:  # the fields are float arrays (the hot path)
            q = self.attitude.tolist()
            total = (self.t + sum(self.position.tolist()) + sum(self.velocity.tolist()) + sum(q)
                     + sum(self.body_rates.tolist()) + (0.0 if acc is None else sum(acc.tolist())))
            ok = math.isfinite(total)  # one sum over every entry (inf - inf is NaN; an overflow counts as not finite)
        except AttributeError:  # a field set to a sequence after construction
            q = list(self.attitude)
            ok = finite_floats(self.position, self.velocity, q, self.body_rates, (self.t,), () if acc is None else acc)
        return ok and q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] > 1e-12


@dataclass
class Reference:
    """Desired trajectory sample x_T and its derivatives (NED, SI), plus the yaw-rate command of (31).

    position (m), velocity (m/s), acceleration (m/s^2), jerk (m/s^3), snap (m/s^4): each (3,).
    yaw_rate: omega_zd in rad/s (body z, FRD).
    """

    position: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))
    jerk: np.ndarray = field(default_factory=lambda: np.zeros(3))
    snap: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw_rate: float = 0.0

    def __post_init__(self) -> None:
        self.position = _vec3(self.position, "position")
        self.velocity = _vec3(self.velocity, "velocity")
        self.acceleration = _vec3(self.acceleration, "acceleration")
        self.jerk = _vec3(self.jerk, "jerk")
        self.snap = _vec3(self.snap, "snap")
        self.yaw_rate = float(self.yaw_rate)

    def is_finite(self) -> bool:
        """No entry NaN or inf (one sum over every entry; a sum that overflows counts as not finite)."""
        try:  # the fields are float arrays (the hot path)
            total = (sum(self.position.tolist()) + sum(self.velocity.tolist()) + sum(self.acceleration.tolist())
                     + sum(self.jerk.tolist()) + sum(self.snap.tolist()) + self.yaw_rate)
        except AttributeError:  # a field set to a sequence after construction
            return finite_floats(self.position, self.velocity, self.acceleration, self.jerk, self.snap,
                                 (self.yaw_rate,))
        return math.isfinite(total)

    @staticmethod
    def hold(position) -> Reference:
        return Reference(position=position)

    @classmethod
    def trusted(cls, position: np.ndarray, velocity: np.ndarray, acceleration: np.ndarray, jerk: np.ndarray,
                snap: np.ndarray, yaw_rate: float) -> Reference:
        """A Reference from float arrays of shape (3,) and a float, without the checks (the trajectories'
        hot path: they build those arrays themselves)."""
        r = cls.__new__(cls)
        r.position, r.velocity, r.acceleration, r.jerk, r.snap, r.yaw_rate = (
            position, velocity, acceleration, jerk, snap, yaw_rate)
        return r


@dataclass
class RateThrustSetpoint:
    """Controller output.

    body_rates: (3,) rad/s FRD, the rate setpoint PX4's rate loop tracks.
    thrust_n: collective thrust magnitude in N (always >= 0); the MAVLink edge maps it to 0..1.
    torque_nm: (3,) N m, only set by the onboard (paper) law, which commands torques directly
        (simulation only); ``None`` for offboard controllers.
    """

    body_rates: np.ndarray
    thrust_n: float
    torque_nm: np.ndarray | None = None

    def is_finite(self) -> bool:
        if self.torque_nm is None and isinstance(self.body_rates, np.ndarray):  # the offboard laws' (hot path)
            return math.isfinite(sum(self.body_rates.tolist()) + float(self.thrust_n))
        ok = finite_floats(self.body_rates, (float(self.thrust_n),))
        if self.torque_nm is not None:
            ok = ok and finite_floats(self.torque_nm)
        return ok


@dataclass
class Diagnostics:
    """Internal signals of the last ``update()``, for logs and summaries (SI units)."""

    sigma_hat: np.ndarray = field(default_factory=lambda: np.zeros(3))  # sigma_hat_v (3,) [m/s^2]
    z_tilde: np.ndarray = field(default_factory=lambda: np.zeros(3))  # predictor error z~ (3,) or (6,)
    thrust_vector_d: np.ndarray = field(default_factory=lambda: np.zeros(3))  # T_d (N), NED
    position_error: np.ndarray = field(default_factory=lambda: np.zeros(3))  # z_x (m)
    saturated: bool = False
