"""Baselines a PX4 user compares against.

* The paper's nonadaptive backstepping: :class:`~offboard.control.backstepping.L1OffboardController` with
  ``gains.adaptive = False`` (sigma from the nominal model, never adapted); built by the mission factory.
* :class:`PX4CascadedController`: PX4's multicopter position control structure (mc_pos_control's
  PositionControl plus mc_att_control's attitude P loop): P on position, PID on velocity with a hover-thrust
  feed-forward, thrust vector to attitude, attitude P to body rates. Default gains are PX4's defaults.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import ControllerConfig
from .types import E_Z, Diagnostics, RateThrustSetpoint, Reference, VehicleState, finite_floats, quat_to_rotmat, yaw_of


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
        r = reference
        ok = state.is_finite() and finite_floats(r.position, r.velocity, r.acceleration)
        if not (ok and np.isfinite(r.yaw_rate)):
            self.diagnostics.saturated = True
            return RateThrustSetpoint(body_rates=np.zeros(3), thrust_n=self.m_hat * self.g)
        if not self._initialised:
            self.reset(state, reference)
        k = self.gains
        R = quat_to_rotmat(state.attitude)
        # position P -> velocity setpoint with feed-forward (PositionControl::_positionControl)
        kp = np.array([k.xy_p, k.xy_p, k.z_p])
        vel_sp = reference.velocity + kp * (reference.position - state.position)
        vel_sp[:2] = _limit_norm(vel_sp[:2], k.vel_max_xy)
        vel_sp[2] = float(np.clip(vel_sp[2], -k.vel_max_z, k.vel_max_z))
        # velocity PID -> acceleration setpoint (PositionControl::_velocityControl), D on the measurement
        vp = np.array([k.xy_vel_p, k.xy_vel_p, k.z_vel_p])
        vi = np.array([k.xy_vel_i, k.xy_vel_i, k.z_vel_i])
        vd = np.array([k.xy_vel_d, k.xy_vel_d, k.z_vel_d])
        vel_err = vel_sp - state.velocity
        if state.acceleration is not None:
            vel_dot = state.acceleration
        else:
            vel_dot = (state.velocity - self._prev_vel) / self.Ts
        self._prev_vel = state.velocity.copy()
        acc_sp = reference.acceleration + vp * vel_err + vi * self._vel_int - vd * vel_dot
        # thrust vector: a = g e_z + T_vec / m^  ->  T_vec = m^ (a - g e_z); tilt limited
        T_vec = self.m_hat * (acc_sp - self.g * E_Z)
        T_vec = _limit_tilt(T_vec, np.radians(k.tilt_max_deg))
        T_mag = float(np.linalg.norm(T_vec))
        T_cmd = float(np.clip(T_mag, self.T_min, self.T_max))
        saturated = T_cmd != T_mag
        # anti-windup as PX4: integrate only while the thrust is not saturated
        if not saturated:
            self._vel_int += vel_err * self.Ts
            self._vel_int = np.clip(self._vel_int, -5.0, 5.0)
        # attitude setpoint from the thrust direction and yaw (ControlMath::bodyzToAttitude)
        self._yaw_sp += reference.yaw_rate * self.Ts
        body_z = -T_vec / max(T_mag, 1e-6)
        R_sp = _bodyz_to_rotmat(body_z, self._yaw_sp)
        rates = self._attitude_p(R, R_sp, reference.yaw_rate)
        d = self.diagnostics
        d.position_error = state.position - reference.position
        d.thrust_vector_d = T_vec
        d.saturated = saturated
        return RateThrustSetpoint(body_rates=rates, thrust_n=T_cmd)

    def _attitude_p(self, R: np.ndarray, R_sp: np.ndarray, yaw_rate_ff: float) -> np.ndarray:
        """mc_att_control's P law on the rotation error, yaw de-weighted (AttitudeControl::update)."""
        k = self.gains
        R_err = R.T @ R_sp
        # rotation vector of R_err (small/moderate angles)
        angle = np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1.0, 1.0))
        axis = np.array([R_err[2, 1] - R_err[1, 2], R_err[0, 2] - R_err[2, 0], R_err[1, 0] - R_err[0, 1]])
        s = np.sin(angle)
        e = axis * (0.5 * angle / s) if s > 1e-9 else 0.5 * axis
        gains = np.array([k.roll_p, k.pitch_p, k.yaw_p * k.yaw_weight])
        rates = gains * e
        rates[2] += yaw_rate_ff
        return np.clip(rates, -k.max_rate, k.max_rate)


def _limit_norm(v: np.ndarray, n: float) -> np.ndarray:
    m = float(np.linalg.norm(v))
    return v * (n / m) if m > n else v


def _limit_tilt(T_vec: np.ndarray, tilt_max: float) -> np.ndarray:
    """Keep the thrust vector within tilt_max of straight up (-e_z), keeping its vertical part."""
    up = -T_vec[2]
    if up <= 1e-6:
        up = 1e-6
    h = T_vec[:2]
    hmax = up * np.tan(tilt_max)
    hn = float(np.linalg.norm(h))
    if hn > hmax:
        h = h * (hmax / hn)
    return np.array([h[0], h[1], -up])


def _bodyz_to_rotmat(body_z: np.ndarray, yaw: float) -> np.ndarray:
    """Rotation whose third column is body_z and whose heading is yaw (PX4's bodyzToAttitude)."""
    z = body_z / np.linalg.norm(body_z)
    y_c = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    x = np.cross(y_c, z)
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])
