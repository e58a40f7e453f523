"""PX4's multicopter body-rate controller (``mc_rate_control``: ``MulticopterRateControl.cpp`` and
``lib/rate_control/rate_control.cpp``), in PX4's units: the output is a *normalized* torque
(-1..1 per axis) for the control allocator, not N m.

Per axis, with e = w_sp - w (w: ``vehicle_angular_velocity.xyz``, dw: its filtered derivative)::

    torque_n = K P e + I_int - K D dw + FF w_sp
    I_int   += i_factor K I e dt,  clamped to +-MC_*R_INT_LIM, frozen while landed,
               not grown further into a saturation the allocator reports,
    i_factor = max(0, 1 - (e / 400 deg/s)^2)

Parameters (PX4 v1.15 defaults): MC_ROLLRATE_P 0.15, _I 0.2, _D 0.003, _FF 0, _K 1, MC_RR_INT_LIM 0.3;
pitch the same (MC_PITCHRATE_*, MC_PR_INT_LIM); MC_YAWRATE_P 0.2, _I 0.1, _D 0, _FF 0, _K 1,
MC_YR_INT_LIM 0.3. K multiplies P, I and D (PX4's "ideal form" gain).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["MC_RATE_PARAMS", "RateControl"]

# name -> PX4 v1.15 default (all REAL32)
MC_RATE_PARAMS: dict[str, float] = {
    "MC_ROLLRATE_P": 0.15, "MC_ROLLRATE_I": 0.2, "MC_ROLLRATE_D": 0.003, "MC_ROLLRATE_FF": 0.0,
    "MC_ROLLRATE_K": 1.0, "MC_RR_INT_LIM": 0.30,
    "MC_PITCHRATE_P": 0.15, "MC_PITCHRATE_I": 0.2, "MC_PITCHRATE_D": 0.003, "MC_PITCHRATE_FF": 0.0,
    "MC_PITCHRATE_K": 1.0, "MC_PR_INT_LIM": 0.30,
    "MC_YAWRATE_P": 0.2, "MC_YAWRATE_I": 0.1, "MC_YAWRATE_D": 0.0, "MC_YAWRATE_FF": 0.0,
    "MC_YAWRATE_K": 1.0, "MC_YR_INT_LIM": 0.30,
}

_AXES = (("MC_ROLLRATE", "MC_RR_INT_LIM"), ("MC_PITCHRATE", "MC_PR_INT_LIM"), ("MC_YAWRATE", "MC_YR_INT_LIM"))
_I_FACTOR_RATE = math.radians(400.0)


class RateControl:
    """The rate PID of mc_rate_control.

    Args:
        params: PX4 parameter values by name (missing names take PX4's defaults).
    """

    def __init__(self, params: Mapping[str, float] | None = None) -> None:
        self.params = dict(MC_RATE_PARAMS)
        self.set_params(params or {})
        self.integral = [0.0, 0.0, 0.0]
        self.saturation_positive = [False, False, False]
        self.saturation_negative = [False, False, False]

    def set_params(self, params: Mapping[str, float]) -> None:
        """Apply parameter values (like PX4's parameters_updated()); unknown names raise KeyError."""
        for name, value in params.items():
            if name not in MC_RATE_PARAMS:
                raise KeyError(name)
            self.params[name] = float(value)
        p = self.params
        self._p, self._i, self._d, self._ff, self._lim = [], [], [], [], []
        for prefix, lim in _AXES:
            k = p[prefix + "_K"]
            self._p.append(k * p[prefix + "_P"])
            self._i.append(k * p[prefix + "_I"])
            self._d.append(k * p[prefix + "_D"])
            self._ff.append(p[prefix + "_FF"])
            self._lim.append(p[lim])

    def reset_integral(self) -> None:
        """Zero the integrators (PX4 does it while disarmed)."""
        self.integral = [0.0, 0.0, 0.0]

    def update(self, rate: list[float], rate_sp: tuple[float, float, float], angular_accel: list[float],
               dt: float, landed: bool) -> tuple[float, float, float]:
        """One loop iteration: rates and setpoint in rad/s FRD, angular acceleration rad/s^2, dt s.

        Returns:
            (3,) normalized torque setpoint (the allocator clips what it cannot produce).
        """
        dt = min(max(dt, 0.000125), 0.02)  # PX4 guards dt the same way
        out = [0.0, 0.0, 0.0]
        integ = self.integral
        for k in range(3):
            e = rate_sp[k] - rate[k]
            out[k] = self._p[k] * e + integ[k] - self._d[k] * angular_accel[k] + self._ff[k] * rate_sp[k]
            if not landed:
                ei = e
                if self.saturation_positive[k]:
                    ei = min(ei, 0.0)
                if self.saturation_negative[k]:
                    ei = max(ei, 0.0)
                f = ei / _I_FACTOR_RATE
                f = max(0.0, 1.0 - f * f)
                v = integ[k] + f * self._i[k] * ei * dt
                if math.isfinite(v):
                    lim = self._lim[k]
                    integ[k] = min(max(v, -lim), lim)
        return out[0], out[1], out[2]
