"""Baselines a PX4 user compares against.

* The paper's nonadaptive backstepping: :class:`~offboard.control.backstepping.L1OffboardController` with
  ``gains.adaptive = False`` (sigma from the nominal model, never adapted); built by the mission factory.
* :class:`PX4CascadedController`: PX4's multicopter position control structure (mc_pos_control's
  PositionControl plus mc_att_control's attitude P loop): P on position, PID on velocity with a hover-thrust
  feed-forward, thrust vector to attitude, attitude P to body rates. Default gains are PX4's defaults.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import ControllerConfig
from .types import (
    Diagnostics,
    RateThrustSetpoint,
    Reference,
    VehicleState,
    finite_floats,
    quat_to_rotmat,
    rotmat_rows,
    tilt_cone_scale,
    yaw_of,
)


@dataclass(frozen=True)
class PX4Gains:
    """PX4 parameter defaults (v1.15): MPC_* position/velocity, MC_* attitude."""

    xy_p: float = 0.95  # MPC_XY_P, 1/s
    z_p: float = 1.0  # MPC_Z_P
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC, 1/s
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC, 1/s^2
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC
    z_vel_d: float = 0.0  # MPC_Z_VEL_D_ACC
    tilt_max_deg: float = 45.0  # MPC_TILTMAX_AIR
    roll_p: float = 6.5  # MC_ROLL_P
    pitch_p: float = 6.5  # MC_PITCH_P
    yaw_p: float = 2.8  # MC_YAW_P
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT
    max_rate: float = 3.84  # MC_ROLLRATE_MAX = 220 deg/s
    vel_max_xy: float = 12.0  # MPC_XY_VEL_MAX
    vel_max_z: float = 3.0  # MPC_Z_VEL_MAX_UP/DN


class PX4CascadedController:
    """PX4-style cascaded position controller producing body rates and thrust in newtons.

    The hover-thrust feed-forward is the nominal model's m^ g (PX4's MPC_THR_HOVER in newtons). The velocity
    integrator absorbs a wrong hover thrust slowly (MPC_Z_VEL_I_ACC), which is what a PX4 user relies on.
    """

    name = "pid"

    def __init__(self, config: ControllerConfig | None = None, gains: PX4Gains | None = None):
        self.config = config or ControllerConfig()
        self.gains = gains or PX4Gains()
        self.Ts = self.config.Ts
        self.m_hat = self.config.nominal.mass_kg
        self.g = self.config.nominal.gravity
        self.T_min, self.T_max = self.config.nominal.thrust_min_n, self.config.nominal.thrust_max_n
        self.diagnostics = Diagnostics()
        self._vel_int = np.zeros(3)
        self._prev_vel = None
        self._yaw_sp = 0.0
        self._initialised = False

    def reset(self, state: VehicleState, reference: Reference | None = None) -> None:
        self._vel_int = np.zeros(3)
        self._prev_vel = state.velocity.copy()
        self._yaw_sp = yaw_of(quat_to_rotmat(state.attitude)) if state.is_finite() else 0.0
        self._initialised = True

    def update(self, state: VehicleState, reference: Reference) -> RateThrustSetpoint:
        """One period, on Python floats per axis (the simulations' hot path), PX4's arithmetic in PX4's order."""
        r = reference
        ok = state.is_finite() and finite_floats(r.position, r.velocity, r.acceleration)
        if not (ok and math.isfinite(r.yaw_rate)):
            self.diagnostics.saturated = True
            return RateThrustSetpoint(body_rates=np.zeros(3), thrust_n=self.m_hat * self.g)
        if not self._initialised:
            self.reset(state, reference)
        k, Ts, m = self.gains, self.Ts, self.m_hat
        p0, p1, p2 = state.position.tolist()
        v0, v1, v2 = state.velocity.tolist()
        rp0, rp1, rp2 = r.position.tolist()
        rv0, rv1, rv2 = r.velocity.tolist()
        ra0, ra1, ra2 = r.acceleration.tolist()
        # position P -> velocity setpoint with feed-forward (PositionControl::_positionControl)
        s0, s1 = rv0 + k.xy_p * (rp0 - p0), rv1 + k.xy_p * (rp1 - p1)
        s2 = rv2 + k.z_p * (rp2 - p2)
        n = math.sqrt(s0 * s0 + s1 * s1)  # the horizontal speed limit
        if n > k.vel_max_xy:
            s0, s1 = s0 * (k.vel_max_xy / n), s1 * (k.vel_max_xy / n)
        s2 = min(max(s2, -k.vel_max_z), k.vel_max_z)
        # velocity PID -> acceleration setpoint (PositionControl::_velocityControl), D on the measurement
        e0, e1, e2 = s0 - v0, s1 - v1, s2 - v2
        if state.acceleration is not None:
            d0, d1, d2 = state.acceleration.tolist()
        else:
            w0, w1, w2 = self._prev_vel.tolist()
            d0, d1, d2 = (v0 - w0) / Ts, (v1 - w1) / Ts, (v2 - w2) / Ts
        self._prev_vel = state.velocity.copy()
        i0, i1, i2 = self._vel_int.tolist()
        a0 = ra0 + k.xy_vel_p * e0 + k.xy_vel_i * i0 - k.xy_vel_d * d0
        a1 = ra1 + k.xy_vel_p * e1 + k.xy_vel_i * i1 - k.xy_vel_d * d1
        a2 = ra2 + k.z_vel_p * e2 + k.z_vel_i * i2 - k.z_vel_d * d2
        # thrust vector: a = g e_z + T_vec / m^  ->  T_vec = m^ (a - g e_z); tilt limited, its vertical part kept
        t0, t1, up = m * (a0 - 0.0), m * (a1 - 0.0), -(m * (a2 - self.g))
        if up <= 1e-6:
            up = 1e-6
        f = tilt_cone_scale(t0, t1, up, math.tan(math.radians(k.tilt_max_deg)))
        t0, t1 = t0 * f, t1 * f
        t2 = -up
        T_mag = math.sqrt(t0 * t0 + t1 * t1 + t2 * t2)
        T_cmd = min(max(T_mag, self.T_min), self.T_max)
        saturated = T_cmd != T_mag
        # anti-windup as PX4: integrate only while the thrust is not saturated
        if not saturated:
            self._vel_int = np.array((min(max(i0 + e0 * Ts, -5.0), 5.0), min(max(i1 + e1 * Ts, -5.0), 5.0),
                                      min(max(i2 + e2 * Ts, -5.0), 5.0)))
        # attitude setpoint from the thrust direction and yaw (ControlMath::bodyzToAttitude)
        self._yaw_sp += r.yaw_rate * Ts
        tm = max(T_mag, 1e-6)
        rates = self._attitude_p(rotmat_rows(state.attitude), (-t0 / tm, -t1 / tm, -t2 / tm), self._yaw_sp,
                                 r.yaw_rate)
        d = self.diagnostics
        d.position_error = np.array((p0 - rp0, p1 - rp1, p2 - rp2))
        d.thrust_vector_d = np.array((t0, t1, t2))
        d.saturated = saturated
        return RateThrustSetpoint(body_rates=rates, thrust_n=T_cmd)

    def _attitude_p(self, R, body_z, yaw: float, yaw_rate_ff: float) -> np.ndarray:
        """mc_att_control's P law (AttitudeControl::update, yaw de-weighted) towards the attitude whose body z
        is ``body_z`` and whose heading is ``yaw`` (ControlMath::bodyzToAttitude); R: the rows of the current
        rotation matrix."""
        k = self.gains
        bz0, bz1, bz2 = body_z
        nz = math.sqrt(bz0 * bz0 + bz1 * bz1 + bz2 * bz2)
        z0, z1, z2 = bz0 / nz, bz1 / nz, bz2 / nz
        c0, c1 = -math.sin(yaw), math.cos(yaw)  # y_c = (-sin yaw, cos yaw, 0)
        x0, x1, x2 = c1 * z2 - 0.0 * z1, 0.0 * z0 - c0 * z2, c0 * z1 - c1 * z0  # y_c x z
        nx = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if nx < 1e-6:
            x0, x1, x2, nx = 1.0, 0.0, 0.0, 1.0
        x0, x1, x2 = x0 / nx, x1 / nx, x2 / nx
        y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0  # z x x
        S = ((x0, y0, z0), (x1, y1, z1), (x2, y2, z2))  # R_sp, columns x, y, z
        # R_err = R' R_sp
        E = [[R[0][i] * S[0][j] + R[1][i] * S[1][j] + R[2][i] * S[2][j] for j in range(3)] for i in range(3)]
        # rotation vector of R_err (small/moderate angles)
        angle = math.acos(min(max((E[0][0] + E[1][1] + E[2][2] - 1) / 2, -1.0), 1.0))
        a0, a1, a2 = E[2][1] - E[1][2], E[0][2] - E[2][0], E[1][0] - E[0][1]
        s = math.sin(angle)
        f = 0.5 * angle / s if s > 1e-9 else 0.5
        mr = k.max_rate
        return np.array((min(max(k.roll_p * (a0 * f), -mr), mr), min(max(k.pitch_p * (a1 * f), -mr), mr),
                         min(max(k.yaw_p * k.yaw_weight * (a2 * f) + yaw_rate_ff, -mr), mr)))

