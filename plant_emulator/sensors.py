"""PX4's gyro pipeline as the rate controller and MAVLink see it (module ``sensors``,
``vehicle_angular_velocity/VehicleAngularVelocity.cpp``).

PX4 publishes ``vehicle_angular_velocity`` once per gyro sample:

* ``xyz``: the raw gyro low-passed by a 2-pole Butterworth at IMU_GYRO_CUTOFF (default 40 Hz,
  ``math::LowPassFilter2p``). This is what mc_rate_control controls and what ATTITUDE_QUATERNION's
  rollspeed/pitchspeed/yawspeed report.
* ``xyz_derivative``: the backward difference of the *raw* gyro, low-passed by a first-order filter at
  IMU_DGYRO_CUTOFF (default 30 Hz, ``AlphaFilter``). It feeds the rate controller's D term.

The notch filters (IMU_GYRO_NF0/NF1, off by default) and the dynamic notches are not modelled.
The per-sample update is a kernel (:mod:`plant_emulator.jit`): it runs once per SIH tick.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import kernel

__all__ = ["AlphaFilter", "AngularVelocityFilter", "LowPassFilter2p", "angular_velocity_update", "filter_coefficients",
           "filter_reset"]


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

    The filter's coefficients and state live in two float arrays (``coef``, ``st``) so that the SIH
    tick (:func:`plant_emulator.simulator_sih.sih_ticks`) runs the same kernel, :func:`angular_velocity_update`.

    Args:
        sample_hz: gyro rate, Hz (the SIH loop rate).
        gyro_cutoff_hz: IMU_GYRO_CUTOFF.
        dgyro_cutoff_hz: IMU_DGYRO_CUTOFF.
    """

    def __init__(self, sample_hz: float, gyro_cutoff_hz: float = 40.0, dgyro_cutoff_hz: float = 30.0) -> None:
        self.sample_hz = float(sample_hz)
        self.coef = filter_coefficients(sample_hz, gyro_cutoff_hz, dgyro_cutoff_hz)
        self.st = np.zeros(FILTER_STATE_SIZE)
        self._started = False

    @property
    def rates(self) -> list[float]:
        """Filtered body rates, rad/s (``xyz``)."""
        return self.st[12:15].tolist()

    @property
    def derivative(self) -> list[float]:
        """Filtered angular acceleration, rad/s^2 (``xyz_derivative``)."""
        return self.st[15:18].tolist()

    def reset(self, rates: list[float] | tuple[float, ...] = (0.0, 0.0, 0.0)) -> None:
        """Settle every filter at constant rates (zero angular acceleration)."""
        filter_reset(self.coef, self.st, 0, float(rates[0]), float(rates[1]), float(rates[2]))
        self._started = True

    def update(self, gyro: tuple[float, float, float]) -> None:
        """One raw gyro sample (rad/s): updates :attr:`rates` (rad/s) and :attr:`derivative` (rad/s^2)."""
        if not self._started:
            self.reset(gyro)
            return
        angular_velocity_update(self.coef, self.st, 0, float(gyro[0]), float(gyro[1]), float(gyro[2]))


FILTER_STATE_SIZE = 18  # per axis: LowPassFilter2p delays d1, d2; AlphaFilter y; previous raw sample; outputs


def filter_coefficients(sample_hz: float, gyro_cutoff_hz: float, dgyro_cutoff_hz: float) -> np.ndarray:
    """(22,) coefficients of :func:`angular_velocity_update`: per axis k, [enabled, b0, b1, b2, a1, a2] of the
    LowPassFilter2p at 6 k; the AlphaFilter's alpha at 18 + k; the sample rate (1 / dt) at 21."""
    c = np.zeros(22)
    for k in range(3):
        lp = LowPassFilter2p(sample_hz, gyro_cutoff_hz)
        if lp.enabled:
            c[6 * k:6 * k + 6] = (1.0, lp.b0, lp.b1, lp.b2, lp.a1, lp.a2)
        c[18 + k] = AlphaFilter(sample_hz, dgyro_cutoff_hz).alpha
    c[21] = float(sample_hz)
    return c


@kernel
def filter_reset(coef, st, o, r0, r1, r2):
    """Settle the filters of st[o:o + FILTER_STATE_SIZE] at constant rates r (zero derivative), as
    LowPassFilter2p.reset and AlphaFilter.reset(0) do."""
    for k in range(3):
        x = r0 if k == 0 else (r1 if k == 1 else r2)
        j = 6 * k
        if coef[j] != 0.0:
            d = x / (1.0 + coef[j + 4] + coef[j + 5])
            st[o + k] = d
            st[o + 3 + k] = d
        st[o + 6 + k] = 0.0
        st[o + 9 + k] = x
        st[o + 12 + k] = x
        st[o + 15 + k] = 0.0


@kernel
def angular_velocity_update(coef, st, o, g0, g1, g2):
    """One raw gyro sample (g0, g1, g2) rad/s through the filters of st[o:o + FILTER_STATE_SIZE]: at o + 12
    the low-passed rates, at o + 15 the low-passed derivative of the raw gyro (LowPassFilter2p.apply and
    AlphaFilter.apply). st and coef: float arrays (compiled) or lists (Python)."""
    inv_dt = coef[21]
    for k in range(3):
        x = g0 if k == 0 else (g1 if k == 1 else g2)
        j = 6 * k
        if coef[j] != 0.0:
            d1 = st[o + k]
            d2 = st[o + 3 + k]
            d0 = x - d1 * coef[j + 4] - d2 * coef[j + 5]
            st[o + 12 + k] = d0 * coef[j + 1] + d1 * coef[j + 2] + d2 * coef[j + 3]
            st[o + 3 + k] = d1
            st[o + k] = d0
        else:
            st[o + 12 + k] = x
        y = st[o + 6 + k]
        y += coef[18 + k] * ((x - st[o + 9 + k]) * inv_dt - y)
        st[o + 6 + k] = y
        st[o + 15 + k] = y
        st[o + 9 + k] = x
