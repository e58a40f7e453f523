"""PX4's mc_pos_control module (``src/modules/mc_pos_control/PositionControl/PositionControl.cpp``,
``MulticopterPositionControl.cpp``), condensed: the small cascade the emulator flies Hold, Land,
Takeoff, RTL and offboard position / velocity / acceleration setpoints with.

position P (MPC_XY_P, MPC_Z_P) -> velocity limits (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN)
-> velocity PID to an acceleration (MPC_XY_VEL_P_ACC / _I_ACC / _D_ACC, MPC_Z_VEL_P_ACC / _I_ACC /
_D_ACC; the derivative on the measured acceleration, the integral clamped) -> thrust vector with the
tilt limit MPC_TILTMAX_AIR, thrust scaled by MPC_THR_HOVER and limited to [MPC_THR_MIN, MPC_THR_MAX]
-> attitude (``bodyzToAttitude``) -> body rates by mc_att_control's P
(:func:`plant_emulator.mc_att_control.attitude_rates`).
"""

from __future__ import annotations

import math

from .mathlib import quat_from_body_z_yaw
from .mavlink_parameters import ParamStore
from .mc_att_control import attitude_rates
from .uorb import Sample

__all__ = ["PositionControl"]


class PositionControl:
    """PX4-like cascade with the MPC_* / MC_* gains from the parameter store."""

    def __init__(self) -> None:
        self.int_v = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        self.int_v = [0.0, 0.0, 0.0]

    def velocity_setpoint(self, p: ParamStore, m: Sample, pos_sp: tuple[float | None, ...],
                          vel_ff: tuple[float | None, ...]) -> list[float | None]:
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
        vxy_max = p.get("MPC_XY_VEL_MAX", 12.0)
        if vsp[0] is not None and vsp[1] is not None:
            n = math.hypot(vsp[0], vsp[1])
            if n > vxy_max:
                vsp[0] *= vxy_max / n
                vsp[1] *= vxy_max / n
        if vsp[2] is not None:
            vsp[2] = min(max(vsp[2], -p.get("MPC_Z_VEL_MAX_UP", 3.0)), p.get("MPC_Z_VEL_MAX_DN", 1.5))
        return vsp

    def update(self, p: ParamStore, m: Sample, dt: float, vel_sp: list[float | None],
               acc_ff: tuple[float | None, ...], yaw_sp: float, yaw_rate_ff: float,
               integrate: bool = True) -> tuple[tuple[float, float, float], float]:
        """One step: velocity setpoint (None per axis: no velocity control on that axis, acceleration
        feed-forward only) -> (body rates rad/s, normalized thrust)."""
        g = 9.81
        kp = (p.get("MPC_XY_VEL_P_ACC", 1.8), p.get("MPC_XY_VEL_P_ACC", 1.8), p.get("MPC_Z_VEL_P_ACC", 4.0))
        ki = (p.get("MPC_XY_VEL_I_ACC", 0.4), p.get("MPC_XY_VEL_I_ACC", 0.4), p.get("MPC_Z_VEL_I_ACC", 2.0))
        kd = (p.get("MPC_XY_VEL_D_ACC", 0.2), p.get("MPC_XY_VEL_D_ACC", 0.2), p.get("MPC_Z_VEL_D_ACC", 0.0))
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            a_ff = acc_ff[i] if acc_ff[i] is not None else 0.0
            vs = vel_sp[i]
            if vs is None:
                acc[i] = a_ff
                continue
            e = vs - m.vel[i]
            if integrate:
                self.int_v[i] = min(max(self.int_v[i] + e * dt, -5.0), 5.0)
            acc[i] = kp[i] * e + ki[i] * self.int_v[i] - kd[i] * m.acc[i] + a_ff
        hover = min(max(p.get("MPC_THR_HOVER", 0.5), 0.05), 0.95)
        # specific force wanted (NED): f = a - g e_z ; thrust along -body z
        fx, fy, fz = acc[0], acc[1], min(acc[2] - g, -0.1 * g)  # never ask for less than 10 % of g up
        tilt_max = math.radians(min(max(p.get("MPC_TILTMAX_AIR", 45.0), 1.0), 89.0))
        fxy = math.hypot(fx, fy)
        fxy_max = -fz * math.tan(tilt_max)
        if fxy > fxy_max and fxy > 0:
            fx *= fxy_max / fxy
            fy *= fxy_max / fxy
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        bz = (-fx / n, -fy / n, -fz / n)
        thrust = n * hover / g
        thrust = min(max(thrust, p.get("MPC_THR_MIN", 0.12)), p.get("MPC_THR_MAX", 1.0))
        q_des = quat_from_body_z_yaw(bz, yaw_sp)
        return attitude_rates(p, m.q, q_des, yaw_rate_ff), thrust
