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

import numpy as np

from .jit import kernel, python

__all__ = ["MC_RATE_PARAMS", "RateControl", "rate_control_update"]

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

    Its gains (:attr:`gains`, (15,): K P, K I, K D, FF and the integrator limit per axis) and its state
    (:attr:`state`, (9,): integrators, then the allocator's positive and negative saturation flags) are
    float arrays, so that the SIH tick runs the same kernel, :func:`rate_control_update`.

    Args:
        params: PX4 parameter values by name (missing names take PX4's defaults).
    """

    def __init__(self, params: Mapping[str, float] | None = None) -> None:
        self.params = dict(MC_RATE_PARAMS)
        self.gains = np.zeros(15)
        self.state = np.zeros(9)
        self.set_params(params or {})

    def set_params(self, params: Mapping[str, float]) -> None:
        """Apply parameter values (like PX4's parameters_updated()); unknown names raise KeyError."""
        for name, value in params.items():
            if name not in MC_RATE_PARAMS:
                raise KeyError(name)
            self.params[name] = float(value)
        p = self.params
        for k, (prefix, lim) in enumerate(_AXES):
            kk = p[prefix + "_K"]
            self.gains[k] = kk * p[prefix + "_P"]
            self.gains[3 + k] = kk * p[prefix + "_I"]
            self.gains[6 + k] = kk * p[prefix + "_D"]
            self.gains[9 + k] = p[prefix + "_FF"]
            self.gains[12 + k] = p[lim]

    @property
    def integral(self) -> list[float]:
        return self.state[0:3].tolist()

    @property
    def saturation_positive(self) -> list[bool]:
        return [bool(x) for x in self.state[3:6]]

    @property
    def saturation_negative(self) -> list[bool]:
        return [bool(x) for x in self.state[6:9]]

    def set_saturation(self, positive: list[bool], negative: list[bool]) -> None:
        """The allocator's report of the last output (control_allocator_status)."""
        self.state[3:6] = [float(bool(x)) for x in positive]
        self.state[6:9] = [float(bool(x)) for x in negative]

    def reset_integral(self) -> None:
        """Zero the integrators (PX4 does it while disarmed)."""
        self.state[0:3] = 0.0

    def update(self, rate: list[float], rate_sp: tuple[float, float, float], angular_accel: list[float],
               dt: float, landed: bool) -> tuple[float, float, float]:
        """One loop iteration: rates and setpoint in rad/s FRD, angular acceleration rad/s^2, dt s.

        Returns:
            (3,) normalized torque setpoint (the allocator clips what it cannot produce).
        """
        src = [float(v) for v in (*rate, *rate_sp, *angular_accel)]
        st = self.state.tolist()
        out = python(rate_control_update)(self.gains.tolist(), st, 0, src, 0, 3, 6, float(dt), bool(landed))
        self.state[:] = st
        return float(out[0]), float(out[1]), float(out[2])


@kernel
def rate_control_update(gains, st, o, src, o_rate, o_sp, o_acc, dt, landed):
    """RateControl::update per axis (module docstring): returns the normalized torque (3 floats). gains (15,);
    the state st[o:o + 9] is updated in place (the integrators; the saturation flags are read); the rates,
    set point and angular acceleration are src[o_rate:], src[o_sp:], src[o_acc:] (3 each)."""
    dt = min(max(dt, 0.000125), 0.02)  # PX4 guards dt the same way
    out0 = out1 = out2 = 0.0
    for k in range(3):
        sp = src[o_sp + k]
        e = sp - src[o_rate + k]
        v_out = gains[k] * e + st[o + k] - gains[6 + k] * src[o_acc + k] + gains[9 + k] * sp
        if k == 0:
            out0 = v_out
        elif k == 1:
            out1 = v_out
        else:
            out2 = v_out
        if not landed:
            ei = e
            if st[o + 3 + k] != 0.0:
                ei = min(ei, 0.0)
            if st[o + 6 + k] != 0.0:
                ei = max(ei, 0.0)
            f = ei / _I_FACTOR_RATE
            f = max(0.0, 1.0 - f * f)
            v = st[o + k] + f * gains[3 + k] * ei * dt
            if math.isfinite(v):
                lim = gains[12 + k]
                st[o + k] = min(max(v, -lim), lim)
    return out0, out1, out2
