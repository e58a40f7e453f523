"""The safety monitor: a list of checks, each with its action, as PX4's commander lays out its failsafes
(``src/modules/commander/failsafe/``: every check a condition with the action it asks for, evaluated in a
fixed order each cycle; the most severe action wins).

A check reads a :class:`SafetyView` (filled by the session each time the checks run) and returns the reason
it trips, or ``None``. The session acts on the first trip of a stage (:meth:`SafetyMonitor.run`); a
``WARN`` check only says so and the flight goes on. Stages:

* ``TICK``: on each attitude sample, before anything is sent from it (telemetry age and gaps,
  finiteness): a tripped check means no setpoint from this sample;
* ``ENVELOPE``: on each sample the law flies, before its setpoint is computed (the mission's envelope:
  tilt, body rate, geofence);
* ``AFTER``: after the setpoint is out (the tracking error against the reference just flown);
* ``SILENCE``: when no sample came within the poll timeout (the telemetry's silence);
* ``ALWAYS``: every loop (the heartbeat, the log).

Thresholds are attributes, so each check can be tested alone at its threshold; the watchdog's limit
follows the control rate (:meth:`SafetyMonitor.set_stale_limit`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from ..control.types import VehicleState

__all__ = [
    "Action",
    "BodyRateLimit",
    "Check",
    "ClockGap",
    "Geofence",
    "HeartbeatLoss",
    "LogWrite",
    "NonFiniteState",
    "PositionStale",
    "SafetyMonitor",
    "SafetyView",
    "Stage",
    "TelemetrySilence",
    "TiltLimit",
    "TrackingError",
    "TrackingWarning",
    "Trip",
    "standard_checks",
    "tilt_deg",
]


class Action(StrEnum):
    """What a tripped check asks for (PX4's failsafe actions, as a companion can take them)."""

    WARN = "warn"  # say it, fly on
    SAFE_MODE = "safe mode"  # stop commanding, ask PX4 for the program's safe mode (Hold / Land / Position)
    LAND = "land"  # stop commanding, ask PX4 for Land
    RELEASE = "release"  # stop commanding, ask for nothing: PX4 or the pilot is in charge


class Stage(StrEnum):
    TICK = "tick"
    ENVELOPE = "envelope"
    AFTER = "after"
    SILENCE = "silence"
    ALWAYS = "always"


@dataclass(frozen=True)
class Trip:
    check: str
    action: Action
    reason: str


@dataclass
class SafetyView:
    """What the checks read.

    now: wall clock (perf_counter). tick: the attitude sample being answered (TICK/AFTER), with
    ``state`` its assembled state in the link's frame. home: the flight's reference point in the link's
    frame (arming or engagement position; the geofence is around it). landing: the descent is under way
    (the fence has no floor). mission: the mission trajectory is being flown (the tracking checks apply).
    error_m: |position - reference| of the setpoint just sent (AFTER). last_tick_rx / heartbeat_rx: wall
    times of the newest attitude sample and heartbeat. log_failed: the flight log's first write error.
    """

    now: float = 0.0
    tick: object | None = None
    state: VehicleState | None = None
    home: np.ndarray | None = None
    landing: bool = False
    mission: bool = False
    error_m: float | None = None
    last_tick_rx: float = -math.inf
    heartbeat_rx: float = -math.inf
    log_failed: str | None = None


def tilt_deg(state: VehicleState) -> float:
    """Angle between body z and NED z (deg)."""
    R = state.rotation
    return math.degrees(math.acos(max(-1.0, min(1.0, float(R[2, 2])))))


class Check:
    """One rule: ``check(view)`` returns the reason it trips, or None."""

    name = "check"
    action = Action.SAFE_MODE
    stage = Stage.TICK
    prefix = ""  # put before the reason in the trip ("limit: " for the mission's envelope)

    def check(self, v: SafetyView) -> str | None:  # pragma: no cover - every check overrides it
        raise NotImplementedError

    def reset(self) -> None:
        """Forget any state (a new flight or engagement)."""


# ---- telemetry (the watchdog) ----------------------------------------------------------------------


@dataclass
class ClockGap(Check):
    """A vehicle-time gap between two answered attitude samples above the watchdog's limit: the vehicle's
    telemetry stopped for that long (a link drop the socket buffered, or the daemon itself stalled)."""

    limit_s: float = 0.1
    name = "clock gap"
    stage = Stage.TICK

    def check(self, v: SafetyView) -> str | None:
        gap = getattr(v.tick, "gap_s", math.nan)
        if math.isfinite(gap) and gap > self.limit_s:
            return f"telemetry gap of {gap * 1e3:.0f} ms (vehicle clock; limit {self.limit_s * 1e3:.0f} ms)"
        return None


@dataclass
class PositionStale(Check):
    """No position sample, or the one the state was assembled from older than the limit (vehicle time)."""

    limit_s: float = 0.1
    name = "stale position"
    stage = Stage.TICK

    def check(self, v: SafetyView) -> str | None:
        age = getattr(v.tick, "position_age_s", math.inf)
        if v.state is None or age > self.limit_s:
            return (f"telemetry stale: position sample {age * 1e3:.0f} ms old (limit "
                    f"{self.limit_s * 1e3:.0f} ms)")
        return None


@dataclass
class NonFiniteState(Check):
    """NaN or inf anywhere in the assembled state (the link drops such samples; this is the second line)."""

    name = "non-finite state"
    stage = Stage.TICK

    def check(self, v: SafetyView) -> str | None:
        if v.state is not None and not v.state.is_finite():
            return "non-finite state (NaN/inf in telemetry)"
        return None


@dataclass
class TelemetrySilence(Check):
    """No attitude sample for longer than the watchdog's limit (wall clock): the telemetry stopped."""

    limit_s: float = 0.1
    name = "telemetry silence"
    stage = Stage.SILENCE

    def check(self, v: SafetyView) -> str | None:
        quiet = v.now - v.last_tick_rx
        if quiet > self.limit_s:
            return (f"telemetry stale: no attitude sample for {quiet * 1e3:.0f} ms (limit "
                    f"{self.limit_s * 1e3:.0f} ms)")
        return None


@dataclass
class HeartbeatLoss(Check):
    """No heartbeat for ``limit_s`` (wall clock) while the telemetry may still flow."""

    limit_s: float = 3.5
    name = "heartbeat loss"
    stage = Stage.ALWAYS

    def check(self, v: SafetyView) -> str | None:
        quiet = v.now - v.heartbeat_rx
        if quiet > self.limit_s:
            return f"no heartbeat for {quiet:.1f} s"
        return None


@dataclass
class LogWrite(Check):
    """The flight log stopped writing (a full disk): what flies from now on would not be recorded."""

    name = "log write"
    stage = Stage.ALWAYS

    def check(self, v: SafetyView) -> str | None:
        return f"flight log write failed ({v.log_failed})" if v.log_failed else None


# ---- the mission's envelope ------------------------------------------------------------------------


@dataclass
class TiltLimit(Check):
    """The measured tilt above ``limits.max_tilt_deg``."""

    max_deg: float = 35.0
    name = "tilt"
    prefix = "limit: "
    stage = Stage.ENVELOPE

    def __post_init__(self) -> None:
        self._cos = math.cos(math.radians(self.max_deg))

    def check(self, v: SafetyView) -> str | None:
        s = v.state
        if s is None:
            return None
        qw, qx, qy, qz = (float(c) for c in s.attitude)  # plain floats: this runs on the hot path
        n2 = qw * qw + qx * qx + qy * qy + qz * qz
        if 1.0 - 2.0 * (qx * qx + qy * qy) / n2 < self._cos:  # R[2, 2]
            return f"tilt {tilt_deg(s):.1f} deg > limits.max_tilt_deg {self.max_deg:g}"
        return None


@dataclass
class BodyRateLimit(Check):
    """A measured body rate above ``limits.max_body_rate_rad_s`` on any axis."""

    max_rad_s: float = 4.0
    name = "body rate"
    prefix = "limit: "
    stage = Stage.ENVELOPE

    def check(self, v: SafetyView) -> str | None:
        if v.state is None:
            return None
        w = max(abs(float(c)) for c in v.state.body_rates)
        if w > self.max_rad_s:
            return f"body rate {w:.2f} rad/s > limits.max_body_rate_rad_s {self.max_rad_s:g}"
        return None


@dataclass
class Geofence(Check):
    """The position outside the geofence box around the flight's reference point (``home``). While
    landing the box has no floor: the descent goes on below the arming height by design, and the estimated
    height may have drifted below it."""

    lo: np.ndarray = field(default_factory=lambda: np.array([-3.0, -3.0, -3.0]))
    hi: np.ndarray = field(default_factory=lambda: np.array([3.0, 3.0, 1.0]))
    name = "geofence"
    prefix = "limit: "
    stage = Stage.ENVELOPE

    def __post_init__(self) -> None:
        self.lo = np.asarray(self.lo, dtype=float)
        self.hi = np.asarray(self.hi, dtype=float)

    def check(self, v: SafetyView) -> str | None:
        s, h = v.state, v.home
        if s is None or h is None:
            return None
        p, lo, hi = s.position, self.lo, self.hi
        floor = math.inf if v.landing else float(hi[2])
        for i in range(3):
            rel = float(p[i]) - float(h[i])
            if rel < lo[i] or rel > (hi[i] if i < 2 else floor):
                relv = np.round(s.position - h, 2).tolist()
                return f"position {relv} m (from home) outside the geofence {lo.tolist()}..{hi.tolist()}"
        return None


@dataclass
class TrackingError(Check):
    """The tracking error during the mission above ``limits.max_position_error_m``."""

    limit_m: float = 1.5
    name = "tracking error"
    prefix = "limit: "
    stage = Stage.AFTER

    def check(self, v: SafetyView) -> str | None:
        if v.mission and v.error_m is not None and v.error_m > self.limit_m:
            return f"tracking error {v.error_m:.2f} m > limits.max_position_error_m {self.limit_m:g}"
        return None


@dataclass
class TrackingWarning(Check):
    """A warning, once per excursion, when the tracking error passes ``limits.warn_position_error_m``
    (again only after it fell below 80 % of it)."""

    warn_m: float = 0.5
    name = "tracking warning"
    action = Action.WARN
    stage = Stage.AFTER
    _warned: bool = False

    def check(self, v: SafetyView) -> str | None:
        if not v.mission or v.error_m is None:
            return None
        err = v.error_m
        if err > self.warn_m and not self._warned:
            self._warned = True
            return f"tracking error {err:.2f} m > limits.warn_position_error_m {self.warn_m:g}"
        if err < 0.8 * self.warn_m:
            self._warned = False
        return None

    def reset(self) -> None:
        self._warned = False


def standard_checks(limits, stale_limit_s: float, heartbeat_lost_s: float) -> list[Check]:
    """The checks every commanding flight program runs, in their order: the watchdog, the envelope of
    the mission's ``limits`` block, the tracking error, the heartbeat and the log."""
    return [
        HeartbeatLoss(heartbeat_lost_s),
        LogWrite(),
        TelemetrySilence(stale_limit_s),
        ClockGap(stale_limit_s),
        PositionStale(stale_limit_s),
        NonFiniteState(),
        TiltLimit(float(limits.max_tilt_deg)),
        BodyRateLimit(float(limits.max_body_rate_rad_s)),
        Geofence(np.asarray(limits.geofence_min, dtype=float), np.asarray(limits.geofence_max, dtype=float)),
        TrackingError(float(limits.max_position_error_m)),
        TrackingWarning(float(limits.warn_position_error_m)),
    ]


class SafetyMonitor:
    """Runs the checks of a stage in their order. ``run`` returns the first trip that stops the flight
    (``WARN`` trips go to ``on_warn`` and the next check runs), or None."""

    def __init__(self, checks: Iterable[Check], on_warn: Callable[[Trip], None] | None = None) -> None:
        self.checks = list(checks)
        self.on_warn = on_warn
        self._by_stage = {s: [c for c in self.checks if c.stage == s] for s in Stage}

    def add(self, check: Check) -> None:
        self.checks.append(check)
        self._by_stage[check.stage].append(check)

    def get(self, cls: type) -> Check | None:
        return next((c for c in self.checks if isinstance(c, cls)), None)

    def set_stale_limit(self, limit_s: float) -> None:
        """The watchdog's limit, after the controller was built for the delivered rate."""
        for c in self.checks:
            if isinstance(c, ClockGap | PositionStale | TelemetrySilence):
                c.limit_s = float(limit_s)

    def reset(self) -> None:
        for c in self.checks:
            c.reset()

    def run(self, stage: Stage, v: SafetyView) -> Trip | None:
        for c in self._by_stage[stage]:
            why = c.check(v)
            if why is None:
                continue
            trip = Trip(c.name, c.action, c.prefix + why)
            if c.action == Action.WARN:
                if self.on_warn is not None:
                    self.on_warn(trip)
                continue
            return trip
        return None
