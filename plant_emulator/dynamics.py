"""Rigid-body dynamics of the paper's quadrotor model, disturbances, wind gusts and ground contact.

State vector (14 Python floats, the hot loop avoids numpy):

    s = [x, y, z, vx, vy, vz, qw, qx, qy, qz, p, q, r, T]

position (m) and velocity (m/s) NED, quaternion body FRD -> NED, body rates (rad/s) FRD, and T the
actual collective thrust (N) after the motor lag. The right-hand side is

    x_dot = v                                                              (1)
    v_dot = -diag(drag)(v - w)/m + g e_z + (eta/m)(-T R e_z) + zeta_v(t)   (2), thrust vector -T R e_z
    q_dot = 1/2 q (x) (0, omega)            (R_dot = R [omega]x)           (3)
    omega_dot = J^-1 (J omega x omega) + J^-1 E tau + zeta_omega(t)        (5)
    T_dot = (T_c - T)/motor_tau             (T = T_c when motor_tau = 0)

or, for the ideal ``first_order`` rate loop, ``omega_dot = (omega_sp - omega)/tau_rate``.
Integration is classical RK4 with the inputs (T_c, tau, wind, mass) held over the step (zero-order
hold) and zeta evaluated at the stage times; the quaternion is renormalised after every step.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import kernel, python
from .scenario import Disturbance, Scenario, WindParams, quat_from_euler

__all__ = [
    "GustProcess",
    "RigidBody",
    "SineSum",
    "level_quaternion",
    "quat_conjugate",
    "quat_from_euler",
    "quat_from_rotvec",
    "quat_multiply",
    "quat_normalize",
    "quat_to_euler",
    "quat_to_rotmat",
    "rotmat_to_quat",
    "yaw_of_quaternion",
]

# --------------------------------------------------------------------------------------------------
# Quaternion helpers (w, x, y, z), Hamilton product, body -> NED. Own copies: never import offboard.
# --------------------------------------------------------------------------------------------------


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with w >= 0, (4,)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a (x) b, (4,)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ])


def quat_conjugate(q: np.ndarray) -> np.ndarray:
    """Inverse rotation of a unit quaternion, (4,)."""
    return np.array([q[0], -q[1], -q[2], -q[3]], dtype=float)


def quat_to_rotmat(q: np.ndarray) -> np.ndarray:
    """R (3, 3), body FRD -> NED, of a quaternion (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotmat_to_quat(r: np.ndarray) -> np.ndarray:
    """Quaternion (w >= 0) of a rotation matrix (Shepperd's method), (4,)."""
    r = np.asarray(r, dtype=float)
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    return quat_normalize(np.array(q))


def quat_from_rotvec(v: np.ndarray) -> np.ndarray:
    """Quaternion of the rotation vector v (axis * angle, rad), (4,)."""
    v = np.asarray(v, dtype=float)
    ang = float(np.linalg.norm(v))
    if ang < 1e-12:
        return np.array([1.0, 0.5 * v[0], 0.5 * v[1], 0.5 * v[2]]) / math.sqrt(1.0 + 0.25 * ang * ang)
    s = math.sin(0.5 * ang) / ang
    return np.array([math.cos(0.5 * ang), s * v[0], s * v[1], s * v[2]])


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw) in rad of a quaternion, (3,)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def yaw_of_quaternion(qw: float, qx: float, qy: float, qz: float) -> float:
    """Heading (rad) of a body -> NED quaternion: atan2(R10, R00)."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def level_quaternion(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float, float, float]:
    """The level attitude (roll = pitch = 0) with the same heading."""
    psi = yaw_of_quaternion(qw, qx, qy, qz)
    return math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi)


# --------------------------------------------------------------------------------------------------
# Disturbances and wind
# --------------------------------------------------------------------------------------------------


class SineSum:
    """Fast evaluator of a :class:`~plant_emulator.scenario.Disturbance` on Python floats.

    ``terms_list`` (rows of axis, amplitude, omega, phase) and ``terms_array`` (m, 4) are the same terms for the
    SIH tick's kernel (:func:`sine_sum`), as Python or compiled."""

    def __init__(self, d: Disturbance) -> None:
        self.const = (float(d.constant[0]), float(d.constant[1]), float(d.constant[2]))
        self.terms = tuple((s.axis, float(s.amplitude), float(s.omega), float(s.phase)) for s in d.sines)
        self.const_array = np.array(self.const, dtype=float)
        self.terms_list = [[float(a), amp, om, ph] for a, amp, om, ph in self.terms]
        self.terms_array = np.array([[float(a), amp, om, ph] for a, amp, om, ph in self.terms],
                                    dtype=float).reshape(-1, 4)

    def __call__(self, t: float) -> tuple[float, float, float]:
        """(3,) value at t (s)."""
        if not self.terms:
            return self.const
        return python(sine_sum)(self.const, self.terms_list, t)


@kernel
def sine_sum(const, terms, t):
    """SineSum's value at t (s), 3 floats: const (3,) plus the terms (m rows of axis, amplitude, omega,
    phase). Arrays (compiled) or lists (Python)."""
    o0, o1, o2 = const[0], const[1], const[2]
    for j in range(len(terms)):
        row = terms[j]
        v = row[1] * math.sin(row[2] * t + row[3])
        a = int(row[0])
        if a == 0:
            o0 += v
        elif a == 1:
            o1 += v
        else:
            o2 += v
    return o0, o1, o2


class NormalBlocks:
    """Standard normals from a seeded Generator, drawn ``per_step * 4096`` at a time (the same sequence as
    ``per_step`` per step) and kept as a list and as an array, for the kernels as Python and compiled
    (:mod:`plant_emulator.jit`). ``i`` is the next index; the kernel that consumes them advances it."""

    BLOCK = 4096

    def __init__(self, rng: np.random.Generator, per_step: int) -> None:
        self.rng, self.per_step = rng, int(per_step)
        self.values: list[float] = []
        self.array = np.zeros(0)
        self.i = 0

    def available(self) -> int:
        """Steps the current block still covers, drawing the next block when it is used up."""
        if self.i + self.per_step > len(self.values):
            self.array = self.rng.standard_normal(self.per_step * self.BLOCK)
            self.values = self.array.tolist()
            self.i = 0
        return (len(self.values) - self.i) // self.per_step

    def block(self, compiled: bool):
        """The current block, as an array (compiled kernels) or a list (Python)."""
        return self.array if compiled else self.values


class GustProcess:
    """First-order Gauss-Markov gusts per NED axis, stepped on the physics clock (Dryden-like).

    ``g[k+1] = a g[k] + sigma sqrt(1 - a^2) n[k]``, ``a = exp(-h / tau)``, n ~ N(0, 1) from a seeded
    numpy Generator; the initial value is drawn from the stationary distribution N(0, sigma^2).

    Args:
        wind: the scenario's wind parameters.
        h: step, s.
        rng: the generator (consumed only here, so other random draws do not change the gusts).
    """

    def __init__(self, wind: WindParams, h: float, rng: np.random.Generator) -> None:
        self.enabled = wind.has_gusts
        self.sigma = [float(x) for x in wind.gust_sigma_mps]
        tau = [float(x) for x in wind.gust_time_constant_s]
        self.a = [math.exp(-h / t) for t in tau]
        self.b = [s * math.sqrt(max(0.0, 1.0 - a * a)) for s, a in zip(self.sigma, self.a)]
        self.rng = rng
        self.value = [0.0, 0.0, 0.0]
        if self.enabled:
            n = self.rng.standard_normal(3)
            self.value = [self.sigma[k] * float(n[k]) for k in range(3)]
        self.normals = NormalBlocks(rng, 3)  # after the initial draw

    def steps_available(self) -> int:
        """Steps the block of normals still covers (NormalBlocks.available); unbounded without gusts."""
        return self.normals.available() if self.enabled else 1 << 30

    def step(self) -> None:
        """Advance one physics step."""
        if not self.enabled:
            return
        nb = self.normals
        nb.available()
        python(gust_step)(self.a, self.b, self.value, 0, nb.values, nb.i)
        nb.i += 3


@kernel
def gust_step(a, b, value, o, buf, i):
    """One GustProcess step: value[o:o + 3] <- a value + b n with the normals buf[i:i + 3]."""
    value[o] = a[0] * value[o] + b[0] * buf[i]
    value[o + 1] = a[1] * value[o + 1] + b[1] * buf[i + 1]
    value[o + 2] = a[2] * value[o + 2] + b[2] * buf[i + 2]


# --------------------------------------------------------------------------------------------------
# Rigid body
# --------------------------------------------------------------------------------------------------


class RigidBody:
    """Constants and held inputs of the model, plus the RK4 step.

    Held inputs (set before :meth:`step`, constant over it): ``thrust_cmd`` T_c (N, already saturated),
    ``torque`` (3,) body torque tau (N m), ``wind`` (3,) NED m/s, ``mass`` (kg), ``rate_sp`` (3,) rad/s
    (only with ``first_order_rates``).
    """

    def __init__(self, sc: Scenario) -> None:
        self.g = float(sc.gravity)
        self.eta = float(sc.thrust_efficiency)
        self.drag = tuple(float(x) for x in sc.drag_n_per_mps)
        j = np.asarray(sc.inertia, dtype=float)
        ji = np.linalg.inv(j)
        self.J = tuple(tuple(float(x) for x in row) for row in j)
        self.Jinv = tuple(tuple(float(x) for x in row) for row in ji)
        k = ji @ np.asarray(sc.torque_effectiveness, dtype=float)  # kappa_omega = J^-1 E of (5)
        self.K = tuple(tuple(float(x) for x in row) for row in k)
        self.motor_tau = float(sc.actuator.motor_tau_s)
        self.zeta_v = SineSum(sc.zeta_v)
        self.zeta_w = SineSum(sc.zeta_omega)
        self.rate_tau = float(sc.rate_controller.tau_s)
        # held inputs
        self.thrust_cmd = 0.0
        self.torque = (0.0, 0.0, 0.0)
        self.wind = [0.0, 0.0, 0.0]
        self.mass = float(sc.mass_kg)
        self.rate_sp = (0.0, 0.0, 0.0)
        self.first_order_rates = False

    # The right-hand side ------------------------------------------------------------------------

    def _make_rhs(self):
        """Bind constants and held inputs into a fast closure f(s, zv, zw) -> ds (14-tuple)."""
        g = self.g
        inv_m = 1.0 / self.mass
        eta_m = self.eta * inv_m
        dx, dy, dz = self.drag
        wx, wy, wz = self.wind
        tc = self.thrust_cmd
        lag = self.motor_tau > 0.0
        inv_mtau = 1.0 / self.motor_tau if lag else 0.0
        k = self.K
        t0, t1, t2 = self.torque
        # kappa_omega tau, constant over the step (5)
        kt0 = k[0][0] * t0 + k[0][1] * t1 + k[0][2] * t2
        kt1 = k[1][0] * t0 + k[1][1] * t1 + k[1][2] * t2
        kt2 = k[2][0] * t0 + k[2][1] * t1 + k[2][2] * t2
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self.J
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = self.Jinv
        fo = self.first_order_rates
        inv_rtau = 1.0 / self.rate_tau
        sp0, sp1, sp2 = self.rate_sp

        def rhs(s, zv, zw):
            _, _, _, vx, vy, vz, qw, qx, qy, qz, p, q, r, thr = s
            # (2): thrust vector -T R e_z; R e_z = third column of R, written homogeneously in q.
            ft = eta_m * thr
            ax = -dx * (vx - wx) * inv_m - ft * 2.0 * (qx * qz + qw * qy) + zv[0]
            ay = -dy * (vy - wy) * inv_m - ft * 2.0 * (qy * qz - qw * qx) + zv[1]
            az = -dz * (vz - wz) * inv_m + g - ft * (qw * qw - qx * qx - qy * qy + qz * qz) + zv[2]
            # (3): q_dot = 1/2 q (x) (0, omega)
            dqw = -0.5 * (qx * p + qy * q + qz * r)
            dqx = 0.5 * (qw * p + qy * r - qz * q)
            dqy = 0.5 * (qw * q + qz * p - qx * r)
            dqz = 0.5 * (qw * r + qx * q - qy * p)
            if fo:
                dp = (sp0 - p) * inv_rtau
                dq = (sp1 - q) * inv_rtau
                dr = (sp2 - r) * inv_rtau
            else:
                # (5): J^-1 (J w x w) + kappa_omega tau + zeta_omega
                hx = j00 * p + j01 * q + j02 * r
                hy = j10 * p + j11 * q + j12 * r
                hz = j20 * p + j21 * q + j22 * r
                cx = hy * r - hz * q
                cy = hz * p - hx * r
                cz = hx * q - hy * p
                dp = i00 * cx + i01 * cy + i02 * cz + kt0 + zw[0]
                dq = i10 * cx + i11 * cy + i12 * cz + kt1 + zw[1]
                dr = i20 * cx + i21 * cy + i22 * cz + kt2 + zw[2]
            dthr = (tc - thr) * inv_mtau if lag else 0.0
            return (vx, vy, vz, ax, ay, az, dqw, dqx, dqy, dqz, dp, dq, dr, dthr)

        return rhs

    def derivative(self, t: float, s: list[float]) -> tuple[float, ...]:
        """ds/dt (14,) at time t (s) with the held inputs."""
        return self._make_rhs()(s, self.zeta_v(t), self.zeta_w(t))

    def acceleration(self, t: float, s: list[float]) -> tuple[float, float, float]:
        """v_dot (3,) NED, m/s^2, of (2) at time t with the held inputs."""
        d = self.derivative(t, s)
        return d[3], d[4], d[5]

    # Integration ---------------------------------------------------------------------------------

    def step(self, t: float, s: list[float], h: float) -> list[float]:
        """One classical RK4 step of length h (s) from state s at time t; returns the new state
        with a renormalised quaternion. With no motor lag the thrust state is set to T_c."""
        if self.motor_tau <= 0.0:
            s = list(s)
            s[13] = self.thrust_cmd
        f = self._make_rhs()
        zv, zw = self.zeta_v, self.zeta_w
        hh = 0.5 * h
        tm = t + hh
        zv0, zw0 = zv(t), zw(t)
        zvm, zwm = zv(tm), zw(tm)
        zv1, zw1 = zv(t + h), zw(t + h)
        k1 = f(s, zv0, zw0)
        k2 = f([a + hh * b for a, b in zip(s, k1)], zvm, zwm)
        k3 = f([a + hh * b for a, b in zip(s, k2)], zvm, zwm)
        k4 = f([a + h * b for a, b in zip(s, k3)], zv1, zw1)
        h6 = h / 6.0
        out = [a + h6 * (b + 2.0 * (c + d) + e) for a, b, c, d, e in zip(s, k1, k2, k3, k4)]
        n = 1.0 / math.sqrt(out[6] * out[6] + out[7] * out[7] + out[8] * out[8] + out[9] * out[9])
        out[6] *= n
        out[7] *= n
        out[8] *= n
        out[9] *= n
        return out


def rest_on_ground(s: list[float], ground_z: float) -> None:
    """Put the state at rest on the ground (in place): z = ground z, zero velocity and body rates,
    roll and pitch levelled, heading kept. The thrust state is untouched."""
    s[2] = ground_z
    s[3] = s[4] = s[5] = 0.0
    s[10] = s[11] = s[12] = 0.0
    s[6], s[7], s[8], s[9] = level_quaternion(s[6], s[7], s[8], s[9])
