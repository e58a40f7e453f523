"""What every flight program's session shares: exit codes, the knobs, the result and the status line."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

__all__ = ["ExitCode", "FlightResult", "SessionConfig", "StatusInfo"]


class ExitCode(IntEnum):
    """Process exit codes of ``offboard fly`` / ``serve`` / ``shadow`` (documented in docs/commands.md)."""

    OK = 0  # mission flown, landed and disarmed (fly); SIGTERM, or --once's engagement ended (serve)
    ERROR = 1  # unexpected internal error
    BAD_MISSION = 2  # mission/vehicle/scenario file refused; nothing was sent
    NO_VEHICLE = 3  # no autopilot heartbeat, link could not be opened, or telemetry never became valid
    REFUSED = 4  # PX4 refused OFFBOARD or arming, pre-flight checks failed (armed / in the air), port in use
    FAILSAFE = 5  # aborted in flight: watchdog, limits, NaN, PX4 left OFFBOARD, disarmed in the air
    INTERRUPTED = 6  # SIGINT/SIGTERM: landed after the first signal, or Hold after the second (fly)


@dataclass
class SessionConfig:
    """Knobs of a flight session (the mission supplies the rest).

    rate_hz / controller: override the mission's. safe_action: "hold" or "land" (what the daemon asks
    PX4 for on a failsafe in the air; ``offboard serve`` asks for Position instead when a pilot's sticks
    are present). stale_limit_s: watchdog limit (None: max(0.1 s, 5 periods)).
    wait_s: bound on the whole wait for the vehicle (heartbeat, then valid attitude and position
    telemetry; wall clock from the session's start); None waits as long as it takes.
    wait_status_period_s: how often the wait says what it is waiting for.
    telemetry_timeout_s: after the wait, before arming: no attitude sample for this long -> exit 3.
    prestream: False sends nothing before asking for OFFBOARD (for tests: PX4 must refuse).
    holdoff_s: ``serve``: after a handback, how long nothing is streamed (a bounced switch does not
    re-engage).
    """

    rate_hz: float | None = None
    controller: str | None = None
    safe_action: str = "hold"
    stale_limit_s: float | None = None
    wait_s: float | None = None
    wait_status_period_s: float = 5.0
    telemetry_timeout_s: float = 30.0
    preflight_good_s: float = 0.3
    offboard_confirm_timeout_s: float = 3.5
    offboard_retries: int = 3
    arm_timeout_s: float = 30.0
    arm_retry_period_s: float = 1.0
    heartbeat_lost_s: float = 3.5
    touchdown_ramp_s: float = 0.5
    land_below_home_m: float = 3.0  # the descent's reference goes on to this far below the arming height
    land_level_agl_m: float = 0.10  # landing: below this height above home -> levelling rates (ground contact)
    land_level_below_m: float = 0.15  # ... down to this far below it; further down only once stopped
    land_stopped_m_s: float = 0.2  # landing: |v_z| below this is "stopped" (touchdown, levelling)
    land_level_thrust_fraction: float = 0.5  # landing: thrust below this share of hover -> levelling rates
    land_level_gain_per_s: float = 4.0  # the levelling law's tilt decay rate, 1/s (offboard.control.level)
    takeoff_min_fraction: float = 0.3  # the climb must reach this share of the take-off altitude, else disarm
    takeoff_level_thrust_fraction: float = 1.0  # take-off: levelling rates until the law's thrust first
    # reaches this share of the nominal hover thrust (before that the rotors cannot lift the vehicle)
    disarm_timeout_s: float = 15.0
    land_timeout_s: float = 15.0  # no touchdown this long after the descent's reference ended -> LAND
    abort_linger_s: float = 3.0
    rate_tolerance: float = 0.10
    prestream: bool = True
    rate_check: Callable[[float], str | None] | None = None  # re-check the design at a delivered rate
    rt_priority: int | None = None  # SCHED_FIFO priority for the control loop (Linux, needs CAP_SYS_NICE)
    install_signal_handlers: bool = True
    status_period_s: float = 0.25
    holdoff_s: float = 2.0  # serve: nothing streamed this long (vehicle time) after a handback
    engage_join_s: float = 2.0  # serve: the reference's join from the engagement state to the mission's start
    pre_engage_log_s: float = 2.0  # serve: shadow rows kept and written at the head of an engagement's log
    guardian: bool = True  # serve: a guardian process stops the vehicle if serve dies or stalls while engaged
    guardian_stall_s: float = 0.4  # ... after this long without a control step (wall clock)
    guardian_hold_s: float = 0.5  # ... by streaming a position hold this long (then PX4's failsafe)

    def __post_init__(self) -> None:
        if self.safe_action not in ("hold", "land"):
            raise ValueError(f"safe_action must be 'hold' or 'land', got {self.safe_action!r}")
        if self.wait_s is not None and not (math.isfinite(self.wait_s) and self.wait_s >= 0.0):
            raise ValueError(f"wait_s must be a number of seconds >= 0 (or None: no bound), got {self.wait_s!r}")
        if not (math.isfinite(self.wait_status_period_s) and self.wait_status_period_s > 0.0):
            raise ValueError(f"wait_status_period_s must be > 0, got {self.wait_status_period_s!r}")
        if not (math.isfinite(self.heartbeat_lost_s) and self.heartbeat_lost_s > 1.0):
            raise ValueError(f"heartbeat_lost_s must be > 1 s (PX4 sends it at 1 Hz), got {self.heartbeat_lost_s!r}")
        if not (math.isfinite(self.holdoff_s) and self.holdoff_s >= 0.0):
            raise ValueError(f"holdoff_s must be a number of seconds >= 0, got {self.holdoff_s!r}")
        if not (math.isfinite(self.engage_join_s) and self.engage_join_s > 0.0):
            raise ValueError(f"engage_join_s must be > 0, got {self.engage_join_s!r}")


@dataclass
class StatusInfo:
    """What the live status line shows."""

    phase: str
    mode: str
    armed: bool
    t: float
    error_m: float | None
    rate_hz: float | None
    setpoints: int
    note: str = ""


@dataclass
class FlightResult:
    exit_code: ExitCode
    reason: str
    summary: dict = field(default_factory=dict)
    log_dir: str | None = None
