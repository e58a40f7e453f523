"""What sits between a setpoint and the rigid body: PX4's thrust curve, the rotors, and PX4's rate loop.

* Thrust curve: PX4 maps a normalized thrust setpoint r (0..1) to a motor command u by inverting its
  model ``r = f_px4 u^2 + (1 - f_px4) u`` (param THR_MDL_FAC); the true rotors then make
  ``T = thrust_max (f_true u^2 + (1 - f_true) u)``. Equal factors give ``T = thrust_max r``.
* Motor lag: first-order on the thrust (time constant ``actuator.motor_tau_s``); it is integrated as a
  state of the RK4 step in :mod:`plant_emulator.dynamics`. Torque lag (``actuator.torque_tau_s``) is an
  exact discrete first-order filter applied once per step.
* Rate loop: :class:`RatePID`, PX4's angular-acceleration PID with D on the measurement, producing the
  torque ``tau = J_ctrl alpha + w x (J_ctrl w)`` (which cancels the gyroscopic term of (5) when
  J_ctrl = J and E = I; E is not inverted, PX4 does not know it).

Everything here works on Python floats: it runs once per physics step. The rate loop's arithmetic is the
kernel :func:`rate_pid_update` (plant_emulator.jit: run as Python, or compiled inside the generic plant's tick).
"""

from __future__ import annotations

import math

import numpy as np

from .jit import enabled as jit_enabled
from .jit import kernel, python
from .scenario import ActuatorParams, RateControllerParams

__all__ = [
    "RatePID",
    "first_order_alpha",
    "motor_command_from_rel",
    "normalized_to_thrust_n",
    "rel_from_motor_command",
    "thrust_n_to_normalized",
]


def motor_command_from_rel(r: float, fac: float) -> float:
    """Solve ``r = fac u^2 + (1 - fac) u`` for the motor command u in [0, 1] (PX4's THR_MDL_FAC inverse).

    r is clipped to [0, 1]; fac in [0, 1] (0: linear).
    """
    r = min(max(float(r), 0.0), 1.0)
    if fac <= 1e-12 or r == 0.0:
        return r
    b = 1.0 - fac
    # Numerically stable root of fac u^2 + b u - r = 0 (u >= 0).
    return 2.0 * r / (b + math.sqrt(b * b + 4.0 * fac * r))


def rel_from_motor_command(u: float, fac: float) -> float:
    """Relative thrust ``fac u^2 + (1 - fac) u`` of a motor command u in [0, 1]."""
    u = min(max(float(u), 0.0), 1.0)
    return fac * u * u + (1.0 - fac) * u


def normalized_to_thrust_n(thrust_01: float, act: ActuatorParams) -> float:
    """Collective thrust (N, before motor lag) produced by PX4 for a normalized thrust setpoint 0..1."""
    u = motor_command_from_rel(thrust_01, act.thr_mdl_fac)
    return act.thrust_max_n * rel_from_motor_command(u, act.motor_curve_fac)


def thrust_n_to_normalized(thrust_n: float, act: ActuatorParams) -> float:
    """Inverse of :func:`normalized_to_thrust_n`: the setpoint 0..1 that yields thrust_n (N), clipped."""
    rel_true = min(max(float(thrust_n) / act.thrust_max_n, 0.0), 1.0)
    u = motor_command_from_rel(rel_true, act.motor_curve_fac)
    return rel_from_motor_command(u, act.thr_mdl_fac)


def first_order_alpha(dt: float, tau: float) -> float:
    """Exact ZOH gain of a first-order lag: ``y += alpha (u - y)`` with ``alpha = 1 - exp(-dt/tau)``;
    1 when tau <= 0 (no lag)."""
    if tau <= 0.0:
        return 1.0
    return 1.0 - math.exp(-dt / tau)


class RatePID:
    """PX4-like body-rate controller (mc_rate_control): per axis

        alpha = P (w_sp - w) + I int(w_sp - w) dt - D dw_f/dt + FF w_sp          [rad/s^2]
        tau   = J_ctrl alpha + w x (J_ctrl w),  saturated to +-torque_max          [N m]

    with the integral term clamped to +-i_limit (anti-windup) and dw_f/dt the backward difference of
    the measured rate passed through a first-order low-pass at d_cutoff_hz.

    Args:
        params: the scenario's rate-controller parameters.
        torque_max_nm: (3,) saturation, N m.
        dt: loop period, s.
    """

    def __init__(self, params: RateControllerParams, torque_max_nm: np.ndarray, dt: float) -> None:
        self.dt = float(dt)
        fc = params.d_cutoff_hz
        self._d_alpha = 1.0 if fc <= 0 else 1.0 - math.exp(-2.0 * math.pi * fc * self.dt)
        # the kernel's constants (offsets PID_*)
        self.constants = [self.dt, self._d_alpha, *(float(x) for x in params.p), *(float(x) for x in params.i),
                          *(float(x) for x in params.d), *(float(x) for x in params.ff),
                          *(float(x) for x in params.i_limit), *(float(x) for x in torque_max_nm),
                          *(float(x) for row in params.inertia for x in row)]
        self.state = [0.0] * PID_STATE_SIZE  # integrators, last rate, "has a last rate", D filter, saturated
        self.reset()

    @property
    def integral(self) -> list[float]:
        """The I terms (3,), rad/s^2 (a copy)."""
        return self.state[PID_INT:PID_INT + 3]

    @property
    def saturated(self) -> bool:
        """Whether the last torque hit its limit on some axis."""
        return bool(self.state[PID_SAT])

    def reset(self) -> None:
        """Zero the integrators and the derivative filter."""
        python(rate_pid_reset)(self.state, 0)

    def reset_integral(self) -> None:
        """Zero the integrators only (PX4 does this while landed)."""
        python(rate_pid_reset_integral)(self.state, 0)

    def update(self, w_sp: list[float] | tuple[float, ...], w: list[float] | tuple[float, ...],
               integrate: bool = True) -> tuple[float, float, float]:
        """One loop iteration.

        Args:
            w_sp: (3,) rate setpoint, rad/s FRD.
            w: (3,) measured body rates, rad/s FRD.
            integrate: False freezes the integrators (e.g. on the ground).

        Returns:
            (3,) torque, N m, body FRD (after saturation).
        """
        args = (float(w_sp[0]), float(w_sp[1]), float(w_sp[2]), float(w[0]), float(w[1]), float(w[2]), bool(integrate))
        if jit_enabled():  # the kernel (and the one it calls) compiled: hand it arrays
            x = np.array(self.state, dtype=float)
            out = rate_pid_update(np.array(self.constants), x, 0, *args)
            self.state = x.tolist()
            return out
        return rate_pid_update(self.constants, self.state, 0, *args)


# RatePID's constants (dt, D filter gain, P, I, D, FF, I limit, torque limit (3 each), J_ctrl (9, row-major))
PID_DT, PID_DA, PID_P, PID_I, PID_D, PID_FF, PID_ILIM, PID_TMAX, PID_J = 0, 1, 2, 5, 8, 11, 14, 17, 20
PID_SIZE = 29
# and its state: integrators (3), last measured rate (3), whether there is one, D filter (3), saturated
PID_INT, PID_WPREV, PID_HASPREV, PID_DW, PID_SAT = 0, 3, 6, 7, 10
PID_STATE_SIZE = 11


@kernel
def rate_pid_reset(x, o):
    """RatePID.reset on the state x[o:o + PID_STATE_SIZE]."""
    for i in range(PID_STATE_SIZE):
        x[o + i] = 0.0


@kernel
def rate_pid_reset_integral(x, o):
    """RatePID.reset_integral on the state x[o:o + PID_STATE_SIZE]: the integrators only."""
    x[o + PID_INT] = x[o + PID_INT + 1] = x[o + PID_INT + 2] = 0.0


@kernel
def rate_pid_update(c, x, o, sp0, sp1, sp2, w0, w1, w2, integrate):
    """One RatePID iteration on the state x[o:o + PID_STATE_SIZE]: returns the torque (3 floats, N m)."""
    dt = c[PID_DT]
    a = c[PID_DA]
    if x[o + PID_HASPREV] != 0.0:
        pv0, pv1, pv2 = x[o + PID_WPREV], x[o + PID_WPREV + 1], x[o + PID_WPREV + 2]
    else:
        pv0, pv1, pv2 = w0, w1, w2
    al0 = _pid_axis(c, x, o, 0, sp0, w0, pv0, dt, a, integrate)
    al1 = _pid_axis(c, x, o, 1, sp1, w1, pv1, dt, a, integrate)
    al2 = _pid_axis(c, x, o, 2, sp2, w2, pv2, dt, a, integrate)
    x[o + PID_WPREV], x[o + PID_WPREV + 1], x[o + PID_WPREV + 2] = w0, w1, w2
    x[o + PID_HASPREV] = 1.0
    j = PID_J
    hx = c[j] * w0 + c[j + 1] * w1 + c[j + 2] * w2
    hy = c[j + 3] * w0 + c[j + 4] * w1 + c[j + 5] * w2
    hz = c[j + 6] * w0 + c[j + 7] * w1 + c[j + 8] * w2
    # tau = J alpha + w x (J w): cancels (5)'s J^-1 (J w x w) term for J_ctrl = J.
    t0 = c[j] * al0 + c[j + 1] * al1 + c[j + 2] * al2 + (w1 * hz - w2 * hy)
    t1 = c[j + 3] * al0 + c[j + 4] * al1 + c[j + 5] * al2 + (w2 * hx - w0 * hz)
    t2 = c[j + 6] * al0 + c[j + 7] * al1 + c[j + 8] * al2 + (w0 * hy - w1 * hx)
    sat = 0.0
    m0, m1, m2 = c[PID_TMAX], c[PID_TMAX + 1], c[PID_TMAX + 2]
    if t0 > m0:
        t0, sat = m0, 1.0
    elif t0 < -m0:
        t0, sat = -m0, 1.0
    if t1 > m1:
        t1, sat = m1, 1.0
    elif t1 < -m1:
        t1, sat = -m1, 1.0
    if t2 > m2:
        t2, sat = m2, 1.0
    elif t2 < -m2:
        t2, sat = -m2, 1.0
    x[o + PID_SAT] = sat
    return t0, t1, t2


@kernel
def _pid_axis(c, x, o, k, sp, w, pv, dt, a, integrate):
    """One axis of :func:`rate_pid_update`: updates its integrator and D filter, returns alpha (rad/s^2)."""
    e = sp - w
    if integrate:
        lim = c[PID_ILIM + k]
        v = x[o + PID_INT + k] + c[PID_I + k] * e * dt
        x[o + PID_INT + k] = lim if v > lim else (-lim if v < -lim else v)
    dw = x[o + PID_DW + k] + a * ((w - pv) / dt - x[o + PID_DW + k])
    x[o + PID_DW + k] = dw
    return c[PID_P + k] * e + x[o + PID_INT + k] - c[PID_D + k] * dw + c[PID_FF + k] * sp
