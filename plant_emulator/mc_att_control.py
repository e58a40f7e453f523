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
  curve into newtons. It also keeps what ATTITUDE_TARGET reports (rates, thrust, attitude, type_mask).
"""

from __future__ import annotations

import math
from typing import Any

from .actuators import motor_command_from_rel, rel_from_motor_command
from .mathlib import qmul, qrot_inv
from .mavlink_parameters import ParamStore

__all__ = ["RateSetpointOutput", "attitude_rates"]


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
        own_allocation = getattr(vehicle, "px4_params", None) is not None
        self._command_normalized = getattr(vehicle, "command_normalized", None) if own_allocation else None

    def thrust_n(self, thrust01: float) -> float:
        """Normalized thrust -> newtons: THR_MDL_FAC's inverse gives the motor command, the rotors'
        true curve (scenario) the thrust."""
        act = self.vehicle.scenario.actuator
        u = motor_command_from_rel(thrust01, min(max(self.params.values["THR_MDL_FAC"], 0.0), 1.0))
        return act.thrust_max_n * rel_from_motor_command(u, act.motor_curve_fac)

    def command(self, rates: tuple[float, float, float], thrust01: float, type_mask: int = 128,
                q: tuple[float, float, float, float] | None = None) -> None:
        thrust01 = min(max(thrust01, 0.0), 1.0)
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
