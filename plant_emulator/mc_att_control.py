"""PX4's mc_att_control module (``src/modules/mc_att_control/AttitudeControl``), condensed, and the
rate setpoint it (or an offboard rate setpoint) hands the rate controller.

* :func:`attitude_rates`: the attitude P controller on the error quaternion with MC_ROLL_P, MC_PITCH_P,
  MC_YAW_P, the yaw-rate feed-forward, and the limits MC_ROLLRATE_MAX, MC_PITCHRATE_MAX,
  MC_YAWRATE_MAX (without PX4's yaw de-prioritisation).
* :class:`RateSetpointOutput`: ``vehicle_rates_setpoint`` + collective thrust as the simulated vehicle's
  rate loop receives them (zero-order hold). A vehicle with PX4's own parameters and allocation (the
  SIH twin: ``px4_params`` and ``command_normalized``) gets the normalized thrust as PX4's rate
  controller hands it to the control allocator; for the generic
  vehicle it goes through THR_MDL_FAC (the control allocator's thrust model) and the rotors' true
  curve into newtons. It also publishes the topics the ATTITUDE_TARGET stream reads:
  ``vehicle_attitude_setpoint`` (:meth:`RateSetpointOutput.publish_attitude`: by mc_pos_control, the stick
  attitude below, or mavlink_receiver for an offboard attitude setpoint) and ``vehicle_rates_setpoint``
  (every rate command: mc_att_control's output or an offboard rate setpoint).
* :class:`ManualAttitude` (``MulticopterAttitudeControl::generate_attitude_setpoint``, ``throttle_curve``):
  Stabilized / Manual mode. Roll and pitch sticks give the tilt (up to MPC_MAN_TILT_MAX, filtered with
  MC_MAN_TILT_TAU) towards the stick's direction, the yaw stick a heading rate (MPC_MAN_Y_MAX), the
  throttle the thrust: MPC_THR_CURVE 0 puts a centred stick at MPC_THR_HOVER (linear from the minimum to
  it and on to MPC_THR_MAX), 1 is linear; the minimum is 0 on the ground and slews (0.05 /s) to
  MPC_MANTHR_MIN in the air; the maximum is 0 until the motors have spooled up (COM_SPOOLUP_TIME), then
  rises at 0.5 /s.
"""

from __future__ import annotations

import math
from typing import Any

from .actuators import motor_command_from_rel, rel_from_motor_command
from .mathlib import AlphaFilter, SlewRate, qmul, qrot_inv, wrap_pi
from .mavlink_parameters import ParamStore
from .uorb import AttitudeSetpoint, ManualControlSetpoint, RatesSetpoint, Sample, SetpointTopic

__all__ = ["ManualAttitude", "RateSetpointOutput", "attitude_rates"]


def attitude_rates(p: ParamStore, q: tuple[float, ...], q_des: tuple[float, ...],
                   yaw_rate_ff: float = 0.0) -> tuple[float, float, float]:
    """PX4's attitude P controller (without yaw de-prioritisation): body rates from the error
    quaternion q^-1 q_des, limited by MC_*RATE_MAX."""
    qe = qmul((q[0], -q[1], -q[2], -q[3]), q_des)
    s = 2.0 if qe[0] >= 0 else -2.0
    gains = (p.get("MC_ROLL_P", 6.5), p.get("MC_PITCH_P", 6.5), p.get("MC_YAW_P", 2.8))
    lim = (math.radians(p.get("MC_ROLLRATE_MAX", 220.0)), math.radians(p.get("MC_PITCHRATE_MAX", 220.0)),
           math.radians(p.get("MC_YAWRATE_MAX", 200.0)))
    ff_b = qrot_inv(q, (0.0, 0.0, yaw_rate_ff)) if yaw_rate_ff else (0.0, 0.0, 0.0)
    out = []
    for i in range(3):
        r = gains[i] * s * qe[i + 1] + ff_b[i]
        out.append(min(max(r, -lim[i]), lim[i]))
    return out[0], out[1], out[2]


class RateSetpointOutput:
    """The rate setpoint and normalized thrust commanded to the vehicle (see the module docstring).

    Args:
        vehicle: the simulated vehicle (``command_rates(rates_rad_s, thrust_n)``, ``scenario.actuator``).
        params: the parameter store (THR_MDL_FAC is read at each new command).
    """

    def __init__(self, vehicle: Any, params: ParamStore) -> None:
        self.vehicle = vehicle
        self.params = params
        self.rates: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.thrust01 = 0.0
        self.type_mask = 128
        self.q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self.motors_off = True
        #: vehicle_attitude_setpoint and vehicle_rates_setpoint (the ATTITUDE_TARGET stream's topics)
        self.att_sp = SetpointTopic("vehicle_attitude_setpoint")
        self.rates_sp = SetpointTopic("vehicle_rates_setpoint")
        own_allocation = getattr(vehicle, "px4_params", None) is not None
        self._command_normalized = getattr(vehicle, "command_normalized", None) if own_allocation else None

    def thrust_n(self, thrust01: float) -> float:
        """Normalized thrust -> newtons: THR_MDL_FAC's inverse gives the motor command, the rotors'
        true curve (scenario) the thrust."""
        act = self.vehicle.scenario.actuator
        u = motor_command_from_rel(thrust01, min(max(self.params.values["THR_MDL_FAC"], 0.0), 1.0))
        return act.thrust_max_n * rel_from_motor_command(u, act.motor_curve_fac)

    def publish_attitude(self, q: tuple[float, float, float, float], thrust01: float) -> None:
        """Publish vehicle_attitude_setpoint (q_d, |thrust_body|) now."""
        self.att_sp.publish(AttitudeSetpoint(self.vehicle.t, q, thrust01))

    def publish_rates(self, rates: tuple[float, float, float], thrust01: float) -> None:
        """Publish vehicle_rates_setpoint now (without commanding the vehicle: disarmed)."""
        self.rates_sp.publish(RatesSetpoint(self.vehicle.t, rates, thrust01))

    def command(self, rates: tuple[float, float, float], thrust01: float, type_mask: int = 128,
                q: tuple[float, float, float, float] | None = None, publish: bool = True) -> None:
        """The rate setpoint and thrust to the rate controller (published as vehicle_rates_setpoint unless
        ``publish`` is False: the caller published it)."""
        thrust01 = min(max(thrust01, 0.0), 1.0)
        if publish:
            self.rates_sp.publish(RatesSetpoint(self.vehicle.t, rates, thrust01))
        if thrust01 == self.thrust01 and rates == self.rates and not self.motors_off:
            self.type_mask = type_mask
            return  # unchanged: the vehicle holds its command (zero-order hold)
        self.rates = rates
        self.thrust01 = thrust01
        self.type_mask = type_mask
        if q is not None:
            self.q = q
        if self._command_normalized is not None:
            self._command_normalized(rates, thrust01)
        else:
            self.vehicle.command_rates(rates, self.thrust_n(thrust01))

    def start(self) -> None:
        """Motors armed: the next command is always sent."""
        self.motors_off = False

    def stop(self) -> None:
        """Motors off (disarmed): zero rates and thrust."""
        self.motors_off = True
        self.thrust01 = 0.0
        self.rates = (0.0, 0.0, 0.0)
        self.vehicle.command_rates((0.0, 0.0, 0.0), 0.0)


class ManualAttitude:
    """Stabilized / Manual mode's attitude setpoint from the sticks (module docstring)."""

    def __init__(self) -> None:
        self.yaw_sp = 0.0
        self.yaw_rate_ff = 0.0
        self._roll = AlphaFilter()
        self._pitch = AlphaFilter()
        self._thr_min = SlewRate(0.0)
        self._thr_min.slew_rate = 0.05
        self._thr_max = SlewRate(0.0)
        self._thr_max.slew_rate = 0.5

    def reset(self, yaw: float) -> None:
        self.yaw_sp = yaw
        self._roll.reset(0.0)
        self._pitch.reset(0.0)

    def update_limits(self, p: ParamStore, dt: float, landed: bool, spooled_up: bool) -> None:
        """The manual throttle's minimum and maximum, which mc_att_control slews every cycle in every mode."""
        self._thr_min.update(0.0 if landed else p.get("MPC_MANTHR_MIN", 0.08), dt)
        if spooled_up:
            self._thr_max.update(1.0, dt)
        else:
            self._thr_max.value = 0.0

    def update(self, p: ParamStore, m: Sample, dt: float, sp: ManualControlSetpoint | None
               ) -> tuple[tuple[float, float, float, float], float]:
        """(q_d, normalized thrust) of this cycle (after :meth:`update_limits`); without valid sticks the
        sticks are centred and the throttle is at the bottom."""
        roll_s, pitch_s, yaw_s, thr_s = (sp.roll, sp.pitch, sp.yaw, sp.throttle) if sp is not None else (0.0, 0.0, 0.0,
                                                                                                        -1.0)
        thr_s = min(max(thr_s, -1.0), 1.0)
        w, x, y, z = m.q
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        self.yaw_rate_ff = yaw_s * math.radians(p.get("MPC_MAN_Y_MAX", 150.0))
        if thr_s < -0.9:  # the arming gesture must not build up a heading error
            self.yaw_sp = yaw
        else:
            self.yaw_sp = wrap_pi(self.yaw_sp + self.yaw_rate_ff * dt)
        tilt_max = math.radians(p.get("MPC_MAN_TILT_MAX", 35.0))
        tau = p.get("MC_MAN_TILT_TAU", 0.0)
        self._roll.set_parameters(dt, tau)
        self._pitch.set_parameters(dt, tau)
        vx, vy = self._roll.update(roll_s * tilt_max), -self._pitch.update(pitch_s * tilt_max)
        n = math.hypot(vx, vy)
        if n > tilt_max:
            vx, vy, n = vx * tilt_max / n, vy * tilt_max / n, tilt_max
        # axis-angle (vx, vy, 0) then the heading: q = q_yaw * q_rp
        if n > 1e-9:
            s = math.sin(n / 2) / n
            q_rp = (math.cos(n / 2), vx * s, vy * s, 0.0)
        else:
            q_rp = (1.0, 0.0, 0.0, 0.0)
        q_yaw = (math.cos(self.yaw_sp / 2), 0.0, 0.0, math.sin(self.yaw_sp / 2))
        q_sp = qmul(q_yaw, q_rp)
        lo, hover, hi = self._thr_min.value, p.get("MPC_THR_HOVER", 0.5), p.get("MPC_THR_MAX", 1.0)
        if int(p.get("MPC_THR_CURVE", 0)) == 1:
            thrust = lo + (thr_s + 1.0) / 2.0 * (hi - lo)
        elif thr_s <= 0.0:
            thrust = lo + (thr_s + 1.0) * (hover - lo)
        else:
            thrust = hover + thr_s * (hi - hover)
        return q_sp, min(thrust, self._thr_max.value)
