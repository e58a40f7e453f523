"""A velocity made consistent with the position: removes the estimator's slow velocity bias.

Why: PX4's EKF2 fuses GPS into its position, but its velocity can run 0.1-0.3 m/s off for seconds
(on PX4 v1.15.2 SITL SIH, the logged velocity integrates to a path 0.5-3 m away from the logged position
over a 10-25 s flight, while SIH's true velocity integrates to its true position within 5 cm).
The position law (8) feeds the velocity error back with A_v and the position error with A_x, so a velocity
bias ``b`` holds the position ``b / |A_x|`` away from the reference: 10 cm at A_x = -1 for b = 0.1 m/s.
The L1 adaptation cannot remove it: a velocity offset is not a force, and it does not show in the
predictor's error (the predictor follows the measured velocity).

What: a second-order observer of the bias ``b`` (per axis) from the position and velocity samples::

    x^' = (v - b^) + l1 (p - x^)          l1 = 2 zeta w
    b^' =          - l2 (p - x^)          l2 = w^2

The law is given ``v - b^``. Above the bandwidth ``w`` that is the estimator's velocity; below it, the
derivative of the estimator's position. If the position and velocity are consistent (p' = v, as on a
vehicle without this estimator error), ``b^`` stays 0 and the law sees the velocity unchanged: the
observer is transparent to the design check's loop. Pure math: the caller passes the sample times.

Units: m, m/s, s, rad/s; arrays of shape (3,) in any frame (a bias does not depend on the origin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["VelocityBiasObserver", "VelocityObserverConfig"]


@dataclass(frozen=True)
class VelocityObserverConfig:
    """bandwidth_rad_s: w above (0: off, the velocity passes unchanged). damping: zeta.
    vertical_bandwidth_rad_s: w of the down axis, if it differs (None: bandwidth_rad_s). PX4's horizontal
    and vertical estimates come from different sensors (GPS; barometer and GPS height), and their errors
    differ: on SIH the horizontal velocity bias follows EKF2's attitude error, the vertical one does not.
    max_bias_mps: |b^| per axis is clamped to this (a larger disagreement is not a bias to trust).
    max_gap_s: a position sample further apart than this from the previous one restarts the observer
    from that sample with its bias kept (a gap is not information about the bias).
    max_jump_m: a sample this far from the prediction is a jump of the estimate (an EKF reset, a GPS
    glitch), not a drift: the observer restarts from it with its bias kept. A drift of 0.2 m/s moves the
    prediction by less than 2 mm per 125 Hz sample."""

    bandwidth_rad_s: float = 0.0
    vertical_bandwidth_rad_s: float | None = None
    damping: float = 0.7
    max_bias_mps: float = 0.5
    max_gap_s: float = 0.5
    max_jump_m: float = 0.1

    def __post_init__(self) -> None:
        for name in ("bandwidth_rad_s", "vertical_bandwidth_rad_s", "damping", "max_bias_mps", "max_gap_s",
                     "max_jump_m"):
            v = getattr(self, name)
            if v is None and name == "vertical_bandwidth_rad_s":
                continue
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                raise ValueError(f"velocity observer: {name} must be a finite number >= 0, got {v!r}")
        if self.enabled and self.damping <= 0.0:
            raise ValueError("velocity observer: damping must be > 0 when a bandwidth is > 0")

    @property
    def bandwidths(self) -> np.ndarray:
        """w per axis (3,), rad/s: [N, E, D] (0 on an axis: its velocity passes unchanged)."""
        wz = self.bandwidth_rad_s if self.vertical_bandwidth_rad_s is None else self.vertical_bandwidth_rad_s
        return np.array([self.bandwidth_rad_s, self.bandwidth_rad_s, wz], dtype=float)

    @property
    def enabled(self) -> bool:
        return bool(np.any(self.bandwidths > 0.0))


@dataclass
class VelocityBiasObserver:
    """Feed each new position sample with :meth:`update`; correct any velocity with :meth:`correct`.

    >>> obs = VelocityBiasObserver(VelocityObserverConfig(bandwidth_rad_s=1.0))
    >>> for k in range(2000):  # a vehicle at rest whose estimator reports 0.1 m/s east
    ...     _ = obs.update(k * 0.01, np.zeros(3), np.array([0.0, 0.1, 0.0]))
    >>> np.round(obs.bias, 3).tolist()
    [0.0, 0.1, 0.0]
    """

    config: VelocityObserverConfig
    x_hat: np.ndarray | None = None
    bias: np.ndarray = field(default_factory=lambda: np.zeros(3))
    t: float | None = None
    v_last: np.ndarray | None = None
    restarts: int = 0  # jumps and gaps the observer restarted on

    def __post_init__(self) -> None:
        w, z = self.config.bandwidths, self.config.damping
        self._on = w > 0.0  # per axis; an axis with w = 0 keeps b^ = 0
        self._enabled = bool(np.any(self._on))
        self._l1, self._l2 = 2.0 * z * w, w * w
        self._l1f, self._l2f, self._onf = self._l1.tolist(), self._l2.tolist(), self._on.tolist()

    @property
    def enabled(self) -> bool:
        """Whether any axis has a bandwidth (the config's ``enabled``, fixed at construction)."""
        return self._enabled

    def reset(self) -> None:
        self.x_hat, self.t, self.v_last = None, None, None
        self.bias = np.zeros(3)

    def update(self, t: float, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """Take a position sample and the velocity sample of the same instant (s, m, m/s); returns the
        corrected velocity ``velocity - bias``. A sample that is not finite, or not newer than the last
        one, changes nothing. (On Python floats per axis: it runs on every control tick.)"""
        v = np.asarray(velocity, dtype=float)
        if not self._enabled:
            return v
        cfg = self.config
        p = np.asarray(position, dtype=float)
        pl, vl = p.tolist(), v.tolist()
        if not math.isfinite(t + sum(pl) + sum(vl)):
            return v - self.bias
        if self.x_hat is None or self.t is None or self.v_last is None or t - self.t > cfg.max_gap_s:
            if self.x_hat is not None:
                self.restarts += 1
            self.x_hat, self.t, self.v_last = p.copy(), t, v.copy()
            return v - self.bias
        dt = t - self.t
        if dt <= 0.0:
            return v - self.bias
        (l10, l11, l12), (l20, l21, l22), (on0, on1, on2) = self._l1f, self._l2f, self._onf
        x0, x1, x2 = self.x_hat.tolist()
        b0, b1, b2 = self.bias.tolist()
        w0, w1, w2 = self.v_last.tolist()
        p0, p1, p2 = pl
        v0, v1, v2 = vl
        # the prediction integrates the velocity with the trapezoid rule (a curved path at 125 Hz would
        # otherwise look like a bias of a few mm/s), then the correction over the interval (dt << 1/w);
        # an axis that is off follows the position (x^ = p)
        xp0 = x0 + (0.5 * (v0 + w0) - b0) * dt if on0 else p0
        xp1 = x1 + (0.5 * (v1 + w1) - b1) * dt if on1 else p1
        xp2 = x2 + (0.5 * (v2 + w2) - b2) * dt if on2 else p2
        r0, r1, r2 = p0 - xp0, p1 - xp1, p2 - xp2
        if max(abs(r0), abs(r1), abs(r2)) > cfg.max_jump_m:
            self.restarts += 1
            self.x_hat, self.t, self.v_last = p.copy(), t, v.copy()
            return v - self.bias
        self.x_hat = np.array((xp0 + l10 * dt * r0, xp1 + l11 * dt * r1, xp2 + l12 * dt * r2))
        m = cfg.max_bias_mps  # clamp |b^| <= m per axis
        b0 = min(max(b0 - l20 * dt * r0, -m), m)
        b1 = min(max(b1 - l21 * dt * r1, -m), m)
        b2 = min(max(b2 - l22 * dt * r2, -m), m)
        self.bias = np.array((b0, b1, b2))
        self.t, self.v_last = t, v.copy()
        return np.array((v0 - b0, v1 - b1, v2 - b2))

    def correct(self, velocity: np.ndarray) -> np.ndarray:
        """``velocity - bias`` (unchanged when the observer is off)."""
        v = np.asarray(velocity, dtype=float)
        return v - self.bias if self._enabled else v
