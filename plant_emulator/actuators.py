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

Everything here works on Python floats: it runs once per physics step.
"""

from __future__ import annotations

import math

import numpy as np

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
        self._p = [float(x) for x in params.p]
        self._i = [float(x) for x in params.i]
        self._d = [float(x) for x in params.d]
        self._ff = [float(x) for x in params.ff]
        self._ilim = [float(x) for x in params.i_limit]
        self._tmax = [float(x) for x in torque_max_nm]
        self._j = [[float(x) for x in row] for row in params.inertia]
        fc = params.d_cutoff_hz
        self._d_alpha = 1.0 if fc <= 0 else 1.0 - math.exp(-2.0 * math.pi * fc * self.dt)
        self.reset()

    def reset(self) -> None:
        """Zero the integrators and the derivative filter."""
        self.integral = [0.0, 0.0, 0.0]  # rad/s^2, the I term
        self._w_prev: list[float] | None = None
        self._dw = [0.0, 0.0, 0.0]
        self.saturated = False

    def reset_integral(self) -> None:
        """Zero the integrators only (PX4 does this while landed)."""
        self.integral[0] = self.integral[1] = self.integral[2] = 0.0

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
        dt = self.dt
        prev = self._w_prev if self._w_prev is not None else w
        a = self._d_alpha
        dw = self._dw
        integ = self.integral
        alpha = [0.0, 0.0, 0.0]
        for k in range(3):
            e = w_sp[k] - w[k]
            if integrate:
                lim = self._ilim[k]
                v = integ[k] + self._i[k] * e * dt
                integ[k] = lim if v > lim else (-lim if v < -lim else v)
            dw[k] += a * ((w[k] - prev[k]) / dt - dw[k])
            alpha[k] = self._p[k] * e + integ[k] - self._d[k] * dw[k] + self._ff[k] * w_sp[k]
        self._w_prev = [w[0], w[1], w[2]]
        j = self._j
        wx, wy, wz = w[0], w[1], w[2]
        hx = j[0][0] * wx + j[0][1] * wy + j[0][2] * wz
        hy = j[1][0] * wx + j[1][1] * wy + j[1][2] * wz
        hz = j[2][0] * wx + j[2][1] * wy + j[2][2] * wz
        # tau = J alpha + w x (J w): cancels (5)'s J^-1 (J w x w) term for J_ctrl = J.
        t = (
            j[0][0] * alpha[0] + j[0][1] * alpha[1] + j[0][2] * alpha[2] + (wy * hz - wz * hy),
            j[1][0] * alpha[0] + j[1][1] * alpha[1] + j[1][2] * alpha[2] + (wz * hx - wx * hz),
            j[2][0] * alpha[0] + j[2][1] * alpha[1] + j[2][2] * alpha[2] + (wx * hy - wy * hx),
        )
        tm = self._tmax
        out = []
        sat = False
        for k in range(3):
            v = t[k]
            if v > tm[k]:
                v, sat = tm[k], True
            elif v < -tm[k]:
                v, sat = -tm[k], True
            out.append(v)
        self.saturated = sat
        return out[0], out[1], out[2]
