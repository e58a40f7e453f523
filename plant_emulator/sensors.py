"""PX4's gyro pipeline as the rate controller and MAVLink see it (module ``sensors``,
``vehicle_angular_velocity/VehicleAngularVelocity.cpp``).

PX4 publishes ``vehicle_angular_velocity`` once per gyro sample:

* ``xyz``: the raw gyro low-passed by a 2-pole Butterworth at IMU_GYRO_CUTOFF (default 40 Hz,
  ``math::LowPassFilter2p``). This is what mc_rate_control controls and what ATTITUDE_QUATERNION's
  rollspeed/pitchspeed/yawspeed report.
* ``xyz_derivative``: the backward difference of the *raw* gyro, low-passed by a first-order filter at
  IMU_DGYRO_CUTOFF (default 30 Hz, ``AlphaFilter``). It feeds the rate controller's D term.

The notch filters (IMU_GYRO_NF0/NF1, off by default) and the dynamic notches are not modelled.
Plain Python floats: this runs once per simulation step.
"""

from __future__ import annotations

import math

__all__ = ["AlphaFilter", "AngularVelocityFilter", "LowPassFilter2p"]


class LowPassFilter2p:
    """2-pole Butterworth low-pass (bilinear transform, direct form II), like PX4's
    ``math::LowPassFilter2p``. Disabled (pass-through) when the cutoff is <= 0 or >= fs/2.

    Args:
        sample_hz: sample rate, Hz.
        cutoff_hz: -3 dB frequency, Hz.
    """

    def __init__(self, sample_hz: float, cutoff_hz: float) -> None:
        self.enabled = 0.0 < cutoff_hz < sample_hz / 2.0
        if self.enabled:
            ohm = math.tan(math.pi * cutoff_hz / sample_hz)
            c = 1.0 + 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm
            self.b0 = ohm * ohm / c
            self.b1 = 2.0 * self.b0
            self.b2 = self.b0
            self.a1 = 2.0 * (ohm * ohm - 1.0) / c
            self.a2 = (1.0 - 2.0 * math.cos(math.pi / 4.0) * ohm + ohm * ohm) / c
        self._d1 = 0.0
        self._d2 = 0.0

    def reset(self, value: float) -> None:
        """Settle the filter at a constant input ``value`` (its output is then ``value``)."""
        if self.enabled:
            d = value / (1.0 + self.a1 + self.a2)
            self._d1 = self._d2 = d

    def apply(self, x: float) -> float:
        """Filter one sample."""
        if not self.enabled:
            return x
        d0 = x - self._d1 * self.a1 - self._d2 * self.a2
        y = d0 * self.b0 + self._d1 * self.b1 + self._d2 * self.b2
        self._d2 = self._d1
        self._d1 = d0
        return y


class AlphaFilter:
    """First-order low-pass ``y += alpha (x - y)`` with ``alpha = dt / (dt + 1 / (2 pi fc))``, as PX4's
    ``AlphaFilter::setCutoffFreq``; pass-through when the cutoff is <= 0 or >= fs/2."""

    def __init__(self, sample_hz: float, cutoff_hz: float) -> None:
        if 0.0 < cutoff_hz < sample_hz / 2.0:
            dt = 1.0 / sample_hz
            self.alpha = dt / (dt + 1.0 / (2.0 * math.pi * cutoff_hz))
        else:
            self.alpha = 1.0
        self.y = 0.0

    def reset(self, value: float) -> None:
        self.y = value

    def apply(self, x: float) -> float:
        self.y += self.alpha * (x - self.y)
        return self.y


class AngularVelocityFilter:
    """``vehicle_angular_velocity`` from raw gyro samples, per axis (FRD).

    Args:
        sample_hz: gyro rate, Hz (the SIH loop rate).
        gyro_cutoff_hz: IMU_GYRO_CUTOFF.
        dgyro_cutoff_hz: IMU_DGYRO_CUTOFF.
    """

    def __init__(self, sample_hz: float, gyro_cutoff_hz: float = 40.0, dgyro_cutoff_hz: float = 30.0) -> None:
        self.sample_hz = float(sample_hz)
        self._lp = [LowPassFilter2p(sample_hz, gyro_cutoff_hz) for _ in range(3)]
        self._dlp = [AlphaFilter(sample_hz, dgyro_cutoff_hz) for _ in range(3)]
        self._prev: list[float] | None = None
        self.rates = [0.0, 0.0, 0.0]
        self.derivative = [0.0, 0.0, 0.0]

    def reset(self, rates: list[float] | tuple[float, ...] = (0.0, 0.0, 0.0)) -> None:
        """Settle every filter at constant rates (zero angular acceleration)."""
        for k in range(3):
            self._lp[k].reset(float(rates[k]))
            self._dlp[k].reset(0.0)
        self._prev = [float(rates[0]), float(rates[1]), float(rates[2])]
        self.rates = list(self._prev)
        self.derivative = [0.0, 0.0, 0.0]

    def update(self, gyro: tuple[float, float, float]) -> None:
        """One raw gyro sample (rad/s): updates :attr:`rates` (rad/s) and :attr:`derivative` (rad/s^2)."""
        if self._prev is None:
            self.reset(gyro)
            return
        inv_dt = self.sample_hz
        prev = self._prev
        rates, der = self.rates, self.derivative
        for k in range(3):
            x = gyro[k]
            lp = self._lp[k]
            if lp.enabled:  # LowPassFilter2p.apply, inlined
                d1, d2 = lp._d1, lp._d2
                d0 = x - d1 * lp.a1 - d2 * lp.a2
                rates[k] = d0 * lp.b0 + d1 * lp.b1 + d2 * lp.b2
                lp._d2 = d1
                lp._d1 = d0
            else:
                rates[k] = x
            dl = self._dlp[k]  # AlphaFilter.apply, inlined
            dl.y += dl.alpha * ((x - prev[k]) * inv_dt - dl.y)
            der[k] = dl.y
            prev[k] = x
