"""PX4's mc_pos_control module (``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``,
``MulticopterPositionControl.cpp``), condensed: the small cascade the emulator flies Hold, Land,
Takeoff, RTL and offboard position / velocity / acceleration setpoints with.

position P (MPC_XY_P, MPC_Z_P) -> velocity limits (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN)
-> velocity PID to an acceleration (MPC_XY_VEL_P_ACC / _I_ACC / _D_ACC, MPC_Z_VEL_P_ACC / _I_ACC /
_D_ACC; the derivative on the measured acceleration, the integral clamped) -> thrust vector with the
tilt limit MPC_TILTMAX_AIR, thrust scaled by MPC_THR_HOVER and limited to [MPC_THR_MIN, MPC_THR_MAX]
-> attitude (``bodyzToAttitude``) -> body rates by mc_att_control's P
(:func:`plant_emulator.mc_att_control.attitude_rates`). The attitude and thrust of each step are kept
(:attr:`PositionControl.q_sp`, :attr:`PositionControl.thrust_sp`: ``vehicle_attitude_setpoint``), and the
velocity setpoint after the position loop (:attr:`PositionControl.vel_sp`: ``vehicle_local_position_setpoint``,
the flight tasks' velocity feedback).

:class:`TakeoffHandling` (``Takeoff/Takeoff.cpp``), used for the manual modes: disarmed -> spool-up (armed
for COM_SPOOLUP_TIME) -> ready for take-off -> ramp-up (the flight task wants to take off) -> flight, back to
ready for take-off when landed. Until the ramp-up the controller idles (the least thrust, :data:`IDLE_THRUST`,
level, integrators reset: ``MulticopterPositionControl::Run`` sets a 100 m/s^2 downward acceleration); during
the ramp-up the
upward velocity limit rises linearly over MPC_TKO_RAMP_T from -g / MPC_Z_VEL_P_ACC (which cancels gravity:
zero thrust) to the flight task's limit, so the thrust ramps up smoothly; before the flight the tilt is
limited to MPC_TILTMAX_LND and the thrust may go down to 0 (MPC_THR_MIN in flight).
"""

from __future__ import annotations

import math

from .mathlib import quat_from_body_z_yaw
from .mavlink_parameters import ParamStore
from .mc_att_control import attitude_rates
from .uorb import Sample

__all__ = ["IDLE_THRUST", "PositionControl", "TakeoffHandling", "TakeoffState"]

#: the least thrust the position controller gives (PositionControl::setThrustLimits: at least 10e-4, so that the
#: thrust vector keeps a direction): what ATTITUDE_TARGET shows on the ground and disarmed (PX4 SITL: 0.001)
IDLE_THRUST = 1e-3


class TakeoffState:
    """takeoff_status.takeoff_state (msg/TakeoffStatus.msg)."""

    DISARMED = 1
    SPOOLUP = 2
    READY_FOR_TAKEOFF = 3
    RAMPUP = 4
    FLIGHT = 5


class TakeoffHandling:
    """TakeoffHandling (module docstring)."""

    def __init__(self) -> None:
        self.state = TakeoffState.DISARMED
        self.ramp_progress = 0.0
        self._armed_since: float | None = None

    def update_state(self, p: ParamStore, armed: bool, landed: bool, want_takeoff: bool, t: float,
                     skip: bool = False) -> None:
        """updateTakeoffState (``skip``: position control is off, the state is flight while armed)."""
        if not armed:
            self.state = TakeoffState.DISARMED
            self._armed_since = None
            return
        if self._armed_since is None:
            self._armed_since = t
        spooled_up = t - self._armed_since >= p.get("COM_SPOOLUP_TIME", 1.0) - 1e-9
        st = self.state
        if st == TakeoffState.DISARMED:
            st = TakeoffState.SPOOLUP
        if st == TakeoffState.SPOOLUP and spooled_up:
            st = TakeoffState.READY_FOR_TAKEOFF
        if st == TakeoffState.READY_FOR_TAKEOFF and want_takeoff:
            st = TakeoffState.RAMPUP
            self.ramp_progress = 0.0
        if st == TakeoffState.RAMPUP and self.ramp_progress >= 1.0:
            st = TakeoffState.FLIGHT
        if st == TakeoffState.FLIGHT and landed:
            st = TakeoffState.READY_FOR_TAKEOFF
        self.state = TakeoffState.FLIGHT if skip else st

    def spooled_up(self, p: ParamStore, t: float) -> bool:
        """Armed for COM_SPOOLUP_TIME (mc_att_control's _spooled_up)."""
        return self._armed_since is not None and t - self._armed_since > p.get("COM_SPOOLUP_TIME", 1.0)

    def update_ramp(self, p: ParamStore, dt: float, desired_vz_up: float) -> float:
        """updateRamp: the upward velocity limit (m/s, positive up) of this step."""
        vz_init = -9.81 / max(p.get("MPC_Z_VEL_P_ACC", 4.0), 0.01)
        if self.state < TakeoffState.RAMPUP:
            return vz_init
        if self.state == TakeoffState.RAMPUP:
            ramp_t = p.get("MPC_TKO_RAMP_T", 3.0)
            if ramp_t > dt:
                self.ramp_progress += dt / ramp_t
            else:
                self.ramp_progress = 1.0
            if self.ramp_progress < 1.0:
                return vz_init + self.ramp_progress * (desired_vz_up - vz_init)
        return desired_vz_up


class PositionControl:
    """PX4-like cascade with the MPC_* / MC_* gains from the parameter store."""

    def __init__(self) -> None:
        self.int_v = [0.0, 0.0, 0.0]
        #: the attitude and normalized thrust of the last step (vehicle_attitude_setpoint)
        self.q_sp: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self.thrust_sp = 0.0
        #: the velocity setpoint after the position loop and its limits (None: not controlled)
        self.vel_sp: list[float | None] = [None, None, None]

    def reset(self) -> None:
        self.int_v = [0.0, 0.0, 0.0]
        self.thrust_sp = 0.5

    def velocity_setpoint(self, p: ParamStore, m: Sample, pos_sp: tuple[float | None, ...],
                          vel_ff: tuple[float | None, ...],
                          limits: tuple[float, float, float] | None = None) -> list[float | None]:
        """Position P plus the velocity feed-forward, limited: ``limits`` (horizontal, up, down; m/s) or
        MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN."""
        kxy = p.get("MPC_XY_P", 0.95)
        kz = p.get("MPC_Z_P", 1.0)
        vsp: list[float | None] = [None, None, None]
        for i in range(3):
            ps, vf = pos_sp[i], vel_ff[i]
            if ps is not None:
                vsp[i] = (kxy if i < 2 else kz) * (ps - m.pos[i]) + (vf if vf is not None else 0.0)
            elif vf is not None:
                vsp[i] = vf
        # limits
        if limits is None:
            limits = (p.get("MPC_XY_VEL_MAX", 12.0), p.get("MPC_Z_VEL_MAX_UP", 3.0), p.get("MPC_Z_VEL_MAX_DN", 1.5))
        vxy_max, up, down = limits
        if vsp[0] is not None and vsp[1] is not None:
            n = math.hypot(vsp[0], vsp[1])
            if n > vxy_max:
                vsp[0] *= vxy_max / n
                vsp[1] *= vxy_max / n
        if vsp[2] is not None:  # math::constrain(v, -up, down): the lower bound first (it wins when up < 0)
            z = vsp[2]
            vsp[2] = -up if z < -up else (down if z > down else z)
        self.vel_sp = vsp
        return vsp

    def update(self, p: ParamStore, m: Sample, dt: float, vel_sp: list[float | None],
               acc_ff: tuple[float | None, ...], yaw_sp: float, yaw_rate_ff: float,
               integrate: bool = True, thrust_min: float | None = None,
               tilt_max_deg: float | None = None) -> tuple[tuple[float, float, float], float]:
        """One step: velocity setpoint (None per axis: no velocity control on that axis, acceleration
        feed-forward only) -> (body rates rad/s, normalized thrust). ``thrust_min`` / ``tilt_max_deg``
        override MPC_THR_MIN / MPC_TILTMAX_AIR (the take-off's limits)."""
        g = 9.81
        kp = (p.get("MPC_XY_VEL_P_ACC", 1.8), p.get("MPC_XY_VEL_P_ACC", 1.8), p.get("MPC_Z_VEL_P_ACC", 4.0))
        ki = (p.get("MPC_XY_VEL_I_ACC", 0.4), p.get("MPC_XY_VEL_I_ACC", 0.4), p.get("MPC_Z_VEL_I_ACC", 2.0))
        kd = (p.get("MPC_XY_VEL_D_ACC", 0.2), p.get("MPC_XY_VEL_D_ACC", 0.2), p.get("MPC_Z_VEL_D_ACC", 0.0))
        hover = min(max(p.get("MPC_THR_HOVER", 0.5), 0.05), 0.95)
        t_min = p.get("MPC_THR_MIN", 0.12) if thrust_min is None else thrust_min
        t_max = p.get("MPC_THR_MAX", 1.0)
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            a_ff = acc_ff[i] if acc_ff[i] is not None else 0.0
            vs = vel_sp[i]
            if vs is None:
                acc[i] = a_ff
                continue
            e = vs - m.vel[i]
            # vertical anti-windup (PositionControl::_velocityControl): no integration into a saturated thrust
            held = i == 2 and ((self.thrust_sp <= max(t_min, 0.1 * hover) + 1e-9 and e >= 0.0)
                               or (self.thrust_sp >= t_max - 1e-9 and e <= 0.0))
            if integrate and not held:
                self.int_v[i] = min(max(self.int_v[i] + e * dt, -5.0), 5.0)
            acc[i] = kp[i] * e + ki[i] * self.int_v[i] - kd[i] * m.acc[i] + a_ff
        # specific force wanted (NED): f = a - g e_z ; thrust along -body z
        fx, fy, fz = acc[0], acc[1], min(acc[2] - g, -0.1 * g)  # never ask for less than 10 % of g up
        tilt_deg = p.get("MPC_TILTMAX_AIR", 45.0) if tilt_max_deg is None else tilt_max_deg
        tilt_max = math.radians(min(max(tilt_deg, 1.0), 89.0))
        fxy = math.hypot(fx, fy)
        fxy_max = -fz * math.tan(tilt_max)
        if fxy > fxy_max and fxy > 0:
            fx *= fxy_max / fxy
            fy *= fxy_max / fxy
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        bz = (-fx / n, -fy / n, -fz / n)
        thrust = min(max(n * hover / g, t_min), t_max)
        q_des = quat_from_body_z_yaw(bz, yaw_sp)
        self.q_sp = q_des
        self.thrust_sp = thrust
        return attitude_rates(p, m.q, q_des, yaw_rate_ff), thrust
