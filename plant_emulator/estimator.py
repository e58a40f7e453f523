"""PX4's ekf2 module as its subscribers see it (``src/modules/ekf2/EKF2.cpp``): when it publishes
``vehicle_attitude`` and ``vehicle_local_position`` (+ ``vehicle_global_position``,
``vehicle_odometry``), and from when on. The values are the simulated vehicle's measurement (its
seeded, EKF-like errors); this module models the timing only.

Timing, as measured on PX4 v1.15.2 SITL SIH:

* The IMU (``sensor_combined``, from ``vehicle_imu``) runs at IMU_INTEG_RATE (the SITL start-up sets
  250 Hz): :attr:`EstimatorConfig.imu_hz`.
* ``vehicle_attitude`` is published at every IMU sample (the output predictor).
* ``vehicle_local_position`` (and global position, odometry) at every filter update: EKF2 runs its
  filter when the IMU down-sampler has accumulated EKF2_PREDICT_US (default 10000 us) less half an IMU
  period, i.e. every 2nd sample at 250 Hz (8 ms, 125 Hz): :attr:`EstimatorConfig.position_every_n_imu`
  (see :func:`filter_update_every_n`).
* Nothing of either is published before EKF2's start-up: on SIH SITL the first ATTITUDE_QUATERNION
  arrived 35-38 s after boot (:attr:`EstimatorConfig.startup_s`). Until then PX4 sends HEARTBEAT and
  the other non-estimator messages, and commander refuses to arm (TEMPORARILY_REJECTED).
  :attr:`EstimatorConfig.attitude_startup_s` lets the attitude start earlier than the position (the
  tilt alignment finishes before the position checks pass, as on hardware).

A MAVLink stream tied to one of these topics sends only a sample it has not sent yet (see
:mod:`plant_emulator.mavlink_streams`), so no stream is faster than its topic: ATTITUDE_QUATERNION at
most 250 Hz, LOCAL_POSITION_NED and ODOMETRY at most 125 Hz with the defaults.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from .mavlink_main import EPS_T
from .uorb import Sample, Topic

__all__ = ["Ekf2", "EstimatorConfig", "filter_update_every_n"]


def filter_update_every_n(imu_hz: float, predict_us: float = 10000.0) -> int:
    """Every how many IMU samples EKF2 runs its filter: the down-sampler emits when the accumulated dt
    reaches EKF2_PREDICT_US less half an IMU period (``ImuDownSampler``)."""
    dt_us = 1e6 / imu_hz
    return max(1, math.ceil((predict_us - 0.5 * dt_us) / dt_us - 1e-9))


@dataclass(frozen=True)
class EstimatorConfig:
    """The timing of EKF2's outputs (see the module docstring).

    startup_s: simulated time of EKF2's start-up: no attitude and no position before it; arming is
        refused until the position is valid.
    attitude_startup_s: the attitude's own start (None: startup_s); at most startup_s.
    imu_hz: IMU_INTEG_RATE, Hz: the IMU sample rate, vehicle_attitude's publication rate.
    position_every_n_imu: the filter update (vehicle_local_position) every n IMU samples (None: from
        EKF2_PREDICT_US's default, :func:`filter_update_every_n`; 2 at 250 Hz).
    """

    startup_s: float = 1.0
    attitude_startup_s: float | None = None
    imu_hz: float = 250.0
    position_every_n_imu: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.startup_s) and self.startup_s >= 0):
            raise ValueError(f"estimator startup_s must be >= 0, got {self.startup_s!r}")
        a = self.attitude_startup_s
        if a is not None and not (math.isfinite(a) and 0 <= a <= self.startup_s):
            raise ValueError(f"estimator attitude_startup_s must be in [0, startup_s = {self.startup_s:g}], "
                             f"got {a!r}")
        if not (math.isfinite(self.imu_hz) and self.imu_hz > 0):
            raise ValueError(f"estimator imu_hz must be positive, got {self.imu_hz!r}")
        n = self.position_every_n_imu
        if n is not None and (isinstance(n, bool) or int(n) != n or n < 1):
            raise ValueError(f"estimator position_every_n_imu must be an integer >= 1, got {n!r}")

    @property
    def attitude_start_s(self) -> float:
        """When vehicle_attitude is first published (s)."""
        return self.startup_s if self.attitude_startup_s is None else self.attitude_startup_s

    @property
    def filter_every_n(self) -> int:
        """The filter update period in IMU samples."""
        n = self.position_every_n_imu
        return filter_update_every_n(self.imu_hz) if n is None else int(n)

    def with_startup(self, startup_s: float) -> EstimatorConfig:
        """The same with another start-up; an earlier attitude start stays (clipped to the new one)."""
        att = self.attitude_startup_s
        return EstimatorConfig(startup_s=float(startup_s),
                               attitude_startup_s=None if att is None else min(att, float(startup_s)),
                               imu_hz=self.imu_hz, position_every_n_imu=self.position_every_n_imu)


class Ekf2:
    """Publishes the estimator's topics at their PX4 times (call :meth:`update` at every
    :meth:`next_sample_time`)."""

    def __init__(self, config: EstimatorConfig) -> None:
        self.config = config
        self.imu_hz = float(config.imu_hz)
        self.n = config.filter_every_n
        #: sensor_combined: every IMU sample, from boot
        self.sensor_combined = Topic("sensor_combined")
        #: vehicle_attitude: every IMU sample, after the attitude start
        self.vehicle_attitude = Topic("vehicle_attitude")
        #: vehicle_local_position / vehicle_global_position / vehicle_odometry: every filter update
        self.vehicle_local_position = Topic("vehicle_local_position")
        self.vehicle_global_position = Topic("vehicle_global_position")
        self.vehicle_odometry = Topic("vehicle_odometry")
        hz = self.imu_hz
        self._k = 0  # index of the next IMU sample
        self._k_att = max(0, math.ceil(config.attitude_start_s * hz - 1e-6))
        k_pos = max(0, math.ceil(config.startup_s * hz - 1e-6))
        self._k_pos = math.ceil(k_pos / self.n) * self.n
        #: the first sample times of the attitude and of the position
        self.t_attitude_valid = self._k_att / hz
        self.t_position_valid = self._k_pos / hz
        self._position_topics = (self.vehicle_local_position, self.vehicle_global_position, self.vehicle_odometry)

    def attitude_valid(self, t: float) -> bool:
        return t >= self.t_attitude_valid - EPS_T

    def position_valid(self, t: float) -> bool:
        """The local position is valid (EKF2 started): commander's "estimator ready"."""
        return t >= self.t_position_valid - EPS_T

    def next_sample_time(self) -> float:
        """Time of the next IMU sample (the next publication of anything)."""
        return self._k / self.imu_hz

    def update(self, t: float, measure: Callable[[], Sample]) -> None:
        """Publish every sample due at or before t (with the measurement of t)."""
        hz = self.imu_hz
        k = self._k
        if k / hz > t + EPS_T:
            return
        m = measure()
        n = self.n
        while k / hz <= t + EPS_T:
            tk = k / hz
            self.sensor_combined.publish(tk, m)
            if k >= self._k_att:
                self.vehicle_attitude.publish(tk, m)
            if k >= self._k_pos and k % n == 0:
                for tp in self._position_topics:
                    tp.publish(tk, m)
            k += 1
        self._k = k

    def next_publication(self, topic: Topic) -> float:
        """Time of the next publication of one of this estimator's topics."""
        k = self._k
        if topic is self.sensor_combined:
            kk = k
        elif topic is self.vehicle_attitude:
            kk = max(k, self._k_att)
        elif any(topic is tp for tp in self._position_topics):
            kk = max(k, self._k_pos)
            kk = math.ceil(kk / self.n) * self.n
        else:
            return math.inf
        return kk / self.imu_hz
