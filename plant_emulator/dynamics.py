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

from .jit import enabled as jit_enabled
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


@kernel
def yaw_of_quaternion(qw: float, qx: float, qy: float, qz: float) -> float:
    """Heading (rad) of a body -> NED quaternion: atan2(R10, R00)."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


@kernel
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

    The arithmetic is the kernels :func:`rigid_body_rhs` and :func:`rigid_body_rk4` (plant_emulator.jit: run
    as Python or compiled), on the constants :attr:`constants` (offsets ``RB_*``).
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
        self.constants = [self.g, self.eta, *self.drag, *(x for row in self.J for x in row),
                          *(x for row in self.Jinv for x in row), *(x for row in self.K for x in row),
                          self.motor_tau, self.rate_tau]
        # held inputs
        self.thrust_cmd = 0.0
        self.torque = (0.0, 0.0, 0.0)
        self.wind = [0.0, 0.0, 0.0]
        self.mass = float(sc.mass_kg)
        self.rate_sp = (0.0, 0.0, 0.0)
        self.first_order_rates = False
        self._w = [0.0] * RK4_SCRATCH

    def _inputs(self) -> tuple:
        t0, t1, t2 = self.torque
        w0, w1, w2 = self.wind
        s0, s1, s2 = self.rate_sp
        return (self.mass, float(self.thrust_cmd), t0, t1, t2, w0, w1, w2, bool(self.first_order_rates), s0, s1, s2)

    def derivative(self, t: float, s: list[float]) -> tuple[float, ...]:
        """ds/dt (14,) at time t (s) with the held inputs."""
        out = [0.0] * 14
        m, tc, t0, t1, t2, w0, w1, w2, fo, s0, s1, s2 = self._inputs()
        kt0, kt1, kt2 = python(torque_accel)(self.constants, t0, t1, t2)
        zv, zw = self.zeta_v(t), self.zeta_w(t)
        python(rigid_body_rhs)(self.constants, list(s), 0, m, tc, kt0, kt1, kt2, w0, w1, w2, fo, s0, s1, s2,
                               zv[0], zv[1], zv[2], zw[0], zw[1], zw[2], out, 0)
        return tuple(out)

    def acceleration(self, t: float, s: list[float]) -> tuple[float, float, float]:
        """v_dot (3,) NED, m/s^2, of (2) at time t with the held inputs."""
        d = self.derivative(t, s)
        return d[3], d[4], d[5]

    def step(self, t: float, s: list[float], h: float) -> list[float]:
        """One classical RK4 step of length h (s) from state s at time t; returns the new state
        with a renormalised quaternion. With no motor lag the thrust state is set to T_c."""
        zv, zw = self.zeta_v, self.zeta_w
        if jit_enabled():  # the kernel (and those it calls) compiled: hand it arrays
            a = np.array(s, dtype=float)
            rigid_body_rk4(np.array(self.constants), a, 0, t, h, *self._inputs(), zv.const_array, zv.terms_array,
                           zw.const_array, zw.terms_array, np.zeros(RK4_SCRATCH))
            return a.tolist()
        out = [float(x) for x in s]
        rigid_body_rk4(self.constants, out, 0, t, h, *self._inputs(), zv.const, zv.terms_list, zw.const,
                       zw.terms_list, self._w)
        return out


# RigidBody.constants: offsets (gravity, eta, drag (3), J, J^-1, kappa_omega = J^-1 E (9 each, row-major),
# motor tau, first-order rate-loop tau)
RB_G, RB_ETA, RB_DRAG, RB_J, RB_JI, RB_K, RB_MTAU, RB_RTAU = 0, 1, 2, 5, 14, 23, 32, 33
RB_SIZE = 34
RK4_SCRATCH = 70  # the RK4 kernel's scratch: k1..k4 and the stage state, 14 each


@kernel
def torque_accel(c, t0, t1, t2):
    """kappa_omega tau (3 floats) of (5), constant over a step."""
    k = RB_K
    return (c[k] * t0 + c[k + 1] * t1 + c[k + 2] * t2, c[k + 3] * t0 + c[k + 4] * t1 + c[k + 5] * t2,
            c[k + 6] * t0 + c[k + 7] * t1 + c[k + 8] * t2)


@kernel
def rigid_body_rhs(c, y, oy, mass, tc, kt0, kt1, kt2, wx, wy, wz, fo, sp0, sp1, sp2, zv0, zv1, zv2, zw0, zw1, zw2,
                   out, oo):
    """ds/dt of the state y[oy:oy + 14] into out[oo:oo + 14]: (1)-(3), (5) (or the first-order rate loop when
    ``fo``) and the motor lag, with the held inputs mass (kg), T_c (N), kappa_omega tau (kt, rad/s^2), wind
    (m/s NED) and rate set point (rad/s), and zeta_v, zeta_omega at the stage time."""
    vx, vy, vz = y[oy + 3], y[oy + 4], y[oy + 5]
    qw, qx, qy, qz = y[oy + 6], y[oy + 7], y[oy + 8], y[oy + 9]
    p, q, r, thr = y[oy + 10], y[oy + 11], y[oy + 12], y[oy + 13]
    inv_m = 1.0 / mass
    eta_m = c[RB_ETA] * inv_m
    dx, dy, dz = c[RB_DRAG], c[RB_DRAG + 1], c[RB_DRAG + 2]
    # (2): thrust vector -T R e_z; R e_z = third column of R, written homogeneously in q.
    ft = eta_m * thr
    out[oo] = vx
    out[oo + 1] = vy
    out[oo + 2] = vz
    out[oo + 3] = -dx * (vx - wx) * inv_m - ft * 2.0 * (qx * qz + qw * qy) + zv0
    out[oo + 4] = -dy * (vy - wy) * inv_m - ft * 2.0 * (qy * qz - qw * qx) + zv1
    out[oo + 5] = -dz * (vz - wz) * inv_m + c[RB_G] - ft * (qw * qw - qx * qx - qy * qy + qz * qz) + zv2
    # (3): q_dot = 1/2 q (x) (0, omega)
    out[oo + 6] = -0.5 * (qx * p + qy * q + qz * r)
    out[oo + 7] = 0.5 * (qw * p + qy * r - qz * q)
    out[oo + 8] = 0.5 * (qw * q + qz * p - qx * r)
    out[oo + 9] = 0.5 * (qw * r + qx * q - qy * p)
    if fo:
        inv_rtau = 1.0 / c[RB_RTAU]
        out[oo + 10] = (sp0 - p) * inv_rtau
        out[oo + 11] = (sp1 - q) * inv_rtau
        out[oo + 12] = (sp2 - r) * inv_rtau
    else:
        # (5): J^-1 (J w x w) + kappa_omega tau + zeta_omega
        j = RB_J
        hx = c[j] * p + c[j + 1] * q + c[j + 2] * r
        hy = c[j + 3] * p + c[j + 4] * q + c[j + 5] * r
        hz = c[j + 6] * p + c[j + 7] * q + c[j + 8] * r
        cx = hy * r - hz * q
        cy = hz * p - hx * r
        cz = hx * q - hy * p
        i = RB_JI
        out[oo + 10] = c[i] * cx + c[i + 1] * cy + c[i + 2] * cz + kt0 + zw0
        out[oo + 11] = c[i + 3] * cx + c[i + 4] * cy + c[i + 5] * cz + kt1 + zw1
        out[oo + 12] = c[i + 6] * cx + c[i + 7] * cy + c[i + 8] * cz + kt2 + zw2
    out[oo + 13] = (tc - thr) * (1.0 / c[RB_MTAU]) if c[RB_MTAU] > 0.0 else 0.0


@kernel
def rigid_body_accel(c, s, o, t, mass, tc, wx, wy, wz, zvc, zvt, w):
    """v_dot (3 floats, m/s^2 NED) of (2) at the state s[o:o + 14] and time t (the torque does not enter it);
    w: scratch of at least 14."""
    zv0, zv1, zv2 = sine_sum(zvc, zvt, t)
    rigid_body_rhs(c, s, o, mass, tc, 0.0, 0.0, 0.0, wx, wy, wz, False, 0.0, 0.0, 0.0, zv0, zv1, zv2, 0.0, 0.0, 0.0,
                   w, 0)
    return w[3], w[4], w[5]


@kernel
def rigid_body_rk4(c, s, o, t, h, mass, tc, tq0, tq1, tq2, wx, wy, wz, fo, sp0, sp1, sp2, zvc, zvt, zwc, zwt, w):
    """One classical RK4 step of length h (s) of the state s[o:o + 14] at time t, in place, with the inputs held
    (zero-order hold) and zeta at the stage times; the quaternion renormalised after the step. With no motor lag
    the thrust state is set to T_c first. w: scratch of RK4_SCRATCH floats."""
    if c[RB_MTAU] <= 0.0:
        s[o + 13] = tc
    kt0, kt1, kt2 = torque_accel(c, tq0, tq1, tq2)
    hh = 0.5 * h
    tm = t + hh
    zv0, zv1, zv2 = sine_sum(zvc, zvt, t)
    zw0, zw1, zw2 = sine_sum(zwc, zwt, t)
    zm0, zm1, zm2 = sine_sum(zvc, zvt, tm)
    zn0, zn1, zn2 = sine_sum(zwc, zwt, tm)
    ze0, ze1, ze2 = sine_sum(zvc, zvt, t + h)
    zf0, zf1, zf2 = sine_sum(zwc, zwt, t + h)
    rigid_body_rhs(c, s, o, mass, tc, kt0, kt1, kt2, wx, wy, wz, fo, sp0, sp1, sp2, zv0, zv1, zv2, zw0, zw1, zw2,
                   w, 0)
    for i in range(14):
        w[56 + i] = s[o + i] + hh * w[i]
    rigid_body_rhs(c, w, 56, mass, tc, kt0, kt1, kt2, wx, wy, wz, fo, sp0, sp1, sp2, zm0, zm1, zm2, zn0, zn1, zn2,
                   w, 14)
    for i in range(14):
        w[56 + i] = s[o + i] + hh * w[14 + i]
    rigid_body_rhs(c, w, 56, mass, tc, kt0, kt1, kt2, wx, wy, wz, fo, sp0, sp1, sp2, zm0, zm1, zm2, zn0, zn1, zn2,
                   w, 28)
    for i in range(14):
        w[56 + i] = s[o + i] + h * w[28 + i]
    rigid_body_rhs(c, w, 56, mass, tc, kt0, kt1, kt2, wx, wy, wz, fo, sp0, sp1, sp2, ze0, ze1, ze2, zf0, zf1, zf2,
                   w, 42)
    h6 = h / 6.0
    for i in range(14):
        s[o + i] = s[o + i] + h6 * (w[i] + 2.0 * (w[14 + i] + w[28 + i]) + w[42 + i])
    n = 1.0 / math.sqrt(s[o + 6] * s[o + 6] + s[o + 7] * s[o + 7] + s[o + 8] * s[o + 8] + s[o + 9] * s[o + 9])
    s[o + 6] *= n
    s[o + 7] *= n
    s[o + 8] *= n
    s[o + 9] *= n


@kernel
def mass_steps_due(t, mc_t, mc_m, x, i_mass, i_next):
    """Apply the scenario's mass steps due at t (s): to the masses mc_m (kg) at the times mc_t (s), a step
    being due from 1 ns before its time; x[i_mass] is the current mass, x[i_next] the index of the next step.
    True if one was applied."""
    changed = False
    i = int(x[i_next])
    while i < len(mc_t) and t >= mc_t[i] - 1e-9:
        x[i_mass] = mc_m[i]
        i += 1
        changed = True
    x[i_next] = float(i)
    return changed


def rest_on_ground(s: list[float], ground_z: float) -> None:
    """Put the state at rest on the ground (in place): z = ground z, zero velocity and body rates,
    roll and pitch levelled, heading kept. The thrust state is untouched. (The kernel :func:`ground_rest`, run as
    Python on any indexable state.)"""
    python(ground_rest)(s, ground_z)


@kernel
def ground_rest(s, ground_z):
    """:func:`rest_on_ground`'s kernel (inside the generic plant's tick)."""
    s[2] = ground_z
    s[3] = s[4] = s[5] = 0.0
    s[10] = s[11] = s[12] = 0.0
    s[6], s[7], s[8], s[9] = level_quaternion(s[6], s[7], s[8], s[9])
