"""The flight session: from the first heartbeat to disarmed on the ground, with PX4's rules.

Flow (each step logged as an event; every phase after the stream request answers each attitude sample
with exactly one SET_ATTITUDE_TARGET, which also keeps a lockstep emulator's clock running):

1. **connect**: wait for the autopilot's heartbeat (its system/component IDs; others are ignored).
2. **streams**: MAV_CMD_SET_MESSAGE_INTERVAL for ATTITUDE_QUATERNION, LOCAL_POSITION_NED (or ODOMETRY)
   and HIGHRES_IMU at the control rate, EXTENDED_SYS_STATE at min(rate, 50 Hz), and with ``--truth``
   HIL_STATE_QUATERNION at 50 Hz (PX4 SIH's ground truth; a refusal or silence is noted, never fatal).
3. **preflight**: telemetry must be fresh (position no older than the stale limit, vehicle clock), finite
   and sane (unit quaternion, at rest), the vehicle disarmed and not in the air, for 0.3 s.
   Steps 1-3 are *the wait*: a companion computer boots with PX4, whose EKF2 publishes attitude only
   about 36 s after boot, so the session waits for as long as it takes (``wait_s`` bounds it: exit 3),
   with a status line every ``wait_status_period_s`` (5 s) saying what it waits for. Nothing but neutral
   setpoints is sent before the wait ends: no OFFBOARD request, no arming. A signal ends it (exit 6).
4. **prestream**: neutral setpoints (zero rates, zero thrust) for ``max(1 s, flight.prestream_s)`` of
   vehicle time. The delivered rate of every requested stream is measured here and logged (summary:
   ``stream_rates_hz``); if PX4 delivers an attitude rate more than 10 % off the request, the controller
   is built for the delivered rate (and the log says so), after the optional ``rate_check`` hook
   (``offboard fly`` re-runs the pre-arm design check there) accepts it. A position stream slower than
   the attitude stream (PX4: EKF2's filter-update rate) is only noted: the loop runs at the attitude
   rate and the link predicts the position between samples (``position_mode``).
5. **offboard**: DO_SET_MODE (param1 = 1, param2 = 6); wait for a heartbeat showing OFFBOARD.
6. **arming**: COMPONENT_ARM_DISARM, retried while TEMPORARILY_REJECTED (bounded by ``arm_timeout_s``).
7. **takeoff**: the home position is the position at arming (LOCAL_POSITION_NED z is not 0 on the ground
   in SITL); the mission origin is home raised by ``flight.takeoff_altitude_m``. The same controller flies
   a C^4 climb (``smooth_move``) to the trajectory's first point, then holds it ``flight.settle_s``.
8. **mission**: the trajectory, positions relative to the mission origin, sampled on the vehicle clock.
9. **land**: a vertical descent at ``flight.land_speed_m_s`` (C^4 speed ramp) that continues
   ``land_below_home_m`` (3 m) below the arming height (EKF2's height drifts by more than a metre over a
   flight: with 1 m, a PX4 SITL vehicle hovered 0.3 m above the ground at the reference's end); touchdown
   is a fresh EXTENDED_SYS_STATE ON_GROUND within 0.5 m of home height, or the
   vehicle stopped (|v_z| < 0.2 m/s) within 0.5 m of home height while the reference is 0.25 m below it,
   for 0.3 s, or stopped so while a fresh ON_GROUND says it is down whatever its estimated height (EKF2's
   height drifts). While landing the geofence has no floor (its z max is not enforced). At the ground
   (the estimate from 10 cm above to 15 cm below the arming height, or stopped anywhere below 10 cm, or
   the law asking for less than half the hover thrust) the body-rate commands only level the vehicle
   (``offboard.control.level``): the thrust falls to its minimum there, where the law's 1/T rate gain
   would turn noise and the impact into large rates. Further below and still descending, the estimate
   has drifted and the position law flies on.
10. **touchdown**: thrust ramped to zero over 0.5 s (zero rates), then **disarm** (retried while PX4
    says "not landed"), done when the ACK or the heartbeat says disarmed.

The loop is driven by the vehicle's telemetry: each attitude sample is one control step on the
vehicle's clock (the reference is sampled at its timestamp; the sample for the next expected tick is
computed after the setpoint is out, so that it is off the telemetry -> setpoint path). Each flight.csv
row says whether its position sample was ``new``, ``predicted`` or ``held`` (``pos_source``).

Ground truth (``--truth``, PX4 SIH): truth.csv, and ``truth_rms_position_error_m`` /
``truth_max_position_error_m`` over the window of ``rms_position_error_m`` (true position relative to the
true position at arming, in the mission frame, against the reference interpolated at the truth times).
The landing's sideways drift, ``landing_drift_m`` (estimate) and ``truth_landing_drift_m``: the largest
horizontal distance from where the descent began, until touchdown.

Safety (the daemon never sends a setpoint computed from stale or non-finite data):

* Watchdog: a tick whose position sample is older than ``stale_limit_s`` (vehicle clock; default
  ``max(0.1 s, 5 periods)``), a vehicle-time gap between ticks above it, or no tick for that long (wall
  clock) while armed -> stop commanding and ask PX4 for the safe mode (Hold = AUTO/LOITER by default,
  ``--safe-action land`` for AUTO/LAND; Land during the landing phases), with the reason logged.
* Limits from the mission: tilt above ``limits.max_tilt_deg``, a measured body rate above
  ``limits.max_body_rate_rad_s``, a position outside the geofence box (relative to home), a non-finite
  state or controller output -> the same safe action. Commanded rates are clamped to the rate limit and
  thrust to the vehicle's [thrust_min_n, thrust_max_n] (the controllers already stay inside).
* SIGINT/SIGTERM: a controlled landing from where the reference is (hold 1 s, then descend); a second
  signal: stop commanding and ask for Hold.
* PX4 leaving OFFBOARD by itself (RC takeover, failsafe) or disarming in the air: stop commanding at
  once and report; the daemon never requests a mode back (never fights the pilot). PX4 disarming by
  itself while the descent is stopped on the ground (COM_DISARM_LAND) is a landing.
* No touchdown ``land_timeout_s`` after the descent's reference ended -> Land.
* A vehicle already armed at the first heartbeat, or armed by someone else during the wait: refused
  (exit 4) before anything is sent (a second daemon never takes over a flight in progress).
* An autopilot reboot (the link: heartbeat back after a silence, clock restarted): in flight the daemon
  ends, sending nothing more; before arming it asks for its streams again and waits again.
* The flight log failing to write (full disk): the safe action in flight, a refusal before arming.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from enum import IntEnum, StrEnum

import numpy as np

from .control.level import leveling_rates
from .control.trajectory import smooth_move
from .control.types import RateThrustSetpoint, Reference, VehicleState
from .control.velocity_observer import VelocityBiasObserver
from .flightlog import FlightLog, SummaryAccumulator
from .link import (
    HOLD,
    LAND,
    OFFBOARD,
    LandedState,
    LinkBusyError,
    LinkConfig,
    LinkError,
    MavLink,
    PendingCommand,
    PX4Mode,
    Tick,
    result_name,
)
from .mission import Mission

__all__ = [
    "DescentTrajectory",
    "ExitCode",
    "FlightResult",
    "FlightSession",
    "Phase",
    "SessionConfig",
    "StatusInfo",
    "euler_deg",
    "truth_tracking_error",
]


class ExitCode(IntEnum):
    """Process exit codes of ``offboard fly`` (documented in the README)."""

    OK = 0  # mission flown, landed and disarmed
    ERROR = 1  # unexpected internal error
    BAD_MISSION = 2  # mission/vehicle/scenario file refused; nothing was sent
    NO_VEHICLE = 3  # no autopilot heartbeat, link could not be opened, or telemetry never became valid
    REFUSED = 4  # PX4 refused OFFBOARD or arming, pre-flight checks failed (armed / in the air), port in use
    FAILSAFE = 5  # aborted in flight: watchdog, limits, NaN, PX4 left OFFBOARD, disarmed in the air
    INTERRUPTED = 6  # SIGINT/SIGTERM: landed after the first signal, or Hold after the second


class Phase(StrEnum):
    CONNECT = "connect"
    STREAMS = "streams"
    PREFLIGHT = "preflight"
    PRESTREAM = "prestream"
    OFFBOARD = "offboard"
    ARMING = "arming"
    TAKEOFF = "takeoff"
    MISSION = "mission"
    LAND = "land"
    TOUCHDOWN = "touchdown"
    DISARM = "disarm"
    DONE = "done"
    ABORT = "abort"  # stopped commanding after a failsafe; waiting for PX4 to confirm the safe mode


_PRE_ARM = (Phase.CONNECT, Phase.STREAMS, Phase.PREFLIGHT, Phase.PRESTREAM, Phase.OFFBOARD, Phase.ARMING)
_WAIT = (Phase.CONNECT, Phase.STREAMS, Phase.PREFLIGHT)  # waiting for the vehicle: nothing but neutral setpoints
_CLOSED_LOOP = (Phase.TAKEOFF, Phase.MISSION, Phase.LAND)
_ARMED = (Phase.TAKEOFF, Phase.MISSION, Phase.LAND, Phase.TOUCHDOWN, Phase.DISARM)


@dataclass
class SessionConfig:
    """Knobs of a flight session (the mission supplies the rest).

    rate_hz / controller: override the mission's. safe_action: "hold" or "land" (what the daemon asks
    PX4 for on a failsafe in the air). stale_limit_s: watchdog limit (None: max(0.1 s, 5 periods)).
    wait_s: bound on the whole wait for the vehicle (heartbeat, then valid attitude and position
    telemetry; wall clock from :meth:`FlightSession.run`); None waits as long as it takes.
    wait_status_period_s: how often the wait says what it is waiting for.
    telemetry_timeout_s: after the wait, before arming: no attitude sample for this long -> exit 3.
    prestream: False sends nothing before asking for OFFBOARD (for tests: PX4 must refuse).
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
    land_level_agl_m: float = 0.10  # landing: below this height above home -> levelling rates (_ground_contact)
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

    def __post_init__(self) -> None:
        if self.safe_action not in ("hold", "land"):
            raise ValueError(f"safe_action must be 'hold' or 'land', got {self.safe_action!r}")
        if self.wait_s is not None and not (math.isfinite(self.wait_s) and self.wait_s >= 0.0):
            raise ValueError(f"wait_s must be a number of seconds >= 0 (or None: no bound), got {self.wait_s!r}")
        if not (math.isfinite(self.wait_status_period_s) and self.wait_status_period_s > 0.0):
            raise ValueError(f"wait_status_period_s must be > 0, got {self.wait_status_period_s!r}")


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


# --------------------------------------------------------------------------------------------------
# Reference legs around the mission (pure)
# --------------------------------------------------------------------------------------------------

# smootherstep of order 9: s(0) = 0, s(1) = 1, derivatives 1..4 vanish at both ends (C^4 joins)
_S = np.polynomial.Polynomial([0, 0, 0, 0, 0, 126, -420, 540, -315, 70])
_S_INT = _S.integ()
_S_D = [_S.deriv(k) for k in (1, 2, 3)]


@dataclass
class DescentTrajectory:
    """A vertical descent from rest at ``start``: the speed ramps from 0 to ``speed`` (m/s, down) with a
    C^4 profile over ``ramp_s``, then stays constant until z reaches ``floor_z`` (NED, below the
    ground, so that the vehicle touches down while the reference still descends), where it stops."""

    start: np.ndarray
    speed: float
    floor_z: float
    ramp_s: float = 1.0
    hold_s: float = 0.0  # hold at ``start`` first (after an interrupt)

    def sample(self, t: float) -> Reference:
        p = np.array(self.start, dtype=float)
        t = t - self.hold_s
        if t <= 0.0:
            return Reference(position=p)
        v, Ta = self.speed, self.ramp_s
        if t < Ta:
            tau = t / Ta
            dz = v * Ta * float(_S_INT(tau))
            vel = v * float(_S(tau))
            acc = v * float(_S_D[0](tau)) / Ta
            jerk = v * float(_S_D[1](tau)) / Ta**2
            snap = v * float(_S_D[2](tau)) / Ta**3
        else:
            dz = v * Ta * 0.5 + v * (t - Ta)
            vel, acc, jerk, snap = v, 0.0, 0.0, 0.0
        z = p[2] + dz
        if z >= self.floor_z:
            p[2] = self.floor_z
            return Reference(position=p)
        p[2] = z
        e = np.array([0.0, 0.0, 1.0])
        return Reference(position=p, velocity=vel * e, acceleration=acc * e, jerk=jerk * e, snap=snap * e)

    @property
    def duration(self) -> float:
        dist = max(0.0, self.floor_z - float(self.start[2]))
        return self.hold_s + self.ramp_s + max(0.0, dist - self.speed * self.ramp_s * 0.5) / self.speed


def tilt_deg(state: VehicleState) -> float:
    """Angle between body z and NED z (deg)."""
    R = state.rotation
    return math.degrees(math.acos(max(-1.0, min(1.0, float(R[2, 2])))))


# --------------------------------------------------------------------------------------------------
# The session
# --------------------------------------------------------------------------------------------------


class FlightSession:
    """Flies one mission on one vehicle. ``run()`` returns a :class:`FlightResult`; it never raises for
    flight problems (they become exit codes), only for programming errors.

    Args:
        mission: the loaded mission (with the vehicle model).
        link_config: how to reach the autopilot.
        config: session knobs.
        log: where to write the per-flight log (None: no files).
        on_event: called with each event line (for the console).
        on_status: called with a :class:`StatusInfo` every ``status_period_s`` (wall clock).
        meta: extra keys for the summary (scenario, URL...).
    """

    def __init__(self, mission: Mission, link_config: LinkConfig | None = None,
                 config: SessionConfig | None = None, log: FlightLog | None = None,
                 on_event: Callable[[str], None] | None = None,
                 on_status: Callable[[StatusInfo], None] | None = None,
                 meta: dict | None = None) -> None:
        self.mission = mission
        self.link_config = link_config or LinkConfig()
        self.cfg = config or SessionConfig()
        self.log = log
        self.on_event = on_event
        self.on_status = on_status
        self.meta = dict(meta or {})
        self.rate_requested = float(self.cfg.rate_hz or mission.rate_hz)
        self.rate_hz = self.rate_requested
        self.controller_name = self.cfg.controller or mission.controller
        self.period = 1.0 / self.rate_hz
        self.stale_limit = self.cfg.stale_limit_s or max(0.1, 5.0 / self.rate_hz)
        nom = mission.vehicle.nominal
        self.hover_n = nom.hover_thrust_n
        self.thrust_min, self.thrust_max = nom.thrust_min_n, nom.thrust_max_n
        self.thrust_model = mission.vehicle.thrust_model
        self.max_rate = float(mission.limits.max_body_rate_rad_s)
        self.max_tilt = float(mission.limits.max_tilt_deg)
        self.geo_min = np.asarray(mission.limits.geofence_min, dtype=float)
        self.geo_max = np.asarray(mission.limits.geofence_max, dtype=float)
        self._cos_max_tilt = math.cos(math.radians(self.max_tilt))
        self._prefetch: tuple | None = None
        self.acc = SummaryAccumulator(gravity=nom.gravity, mass_hat_kg=nom.mass_kg)
        self.controller = None
        self.link: MavLink | None = None
        self.phase = Phase.CONNECT
        self.phase_t0 = math.nan  # vehicle time the phase began
        self.phase_wall0 = time.perf_counter()
        self.phase_times: dict[str, float] = {}
        self._interrupts = 0
        self._interrupt_handled = 0
        self._stop_commanding = False
        self._finished = False
        self._result: FlightResult | None = None
        self._exit_on_done = ExitCode.OK
        self._reason_on_done = "mission flown and landed"
        self._failsafe: str | None = None
        self._completed = False
        self._mission_done = False
        self._pending: PendingCommand | None = None
        self._attempts = 0
        self._offboard_seen = False
        self._armed_seen = False
        self._hb_seq_mark = 0
        self._deadline = math.inf  # wall-clock deadline of the current waiting step
        self._next_try = 0.0
        self._good_since: float | None = None
        self._prestream_t0: float | None = None
        self._last_tick_rx = -math.inf
        self._last_t: float | None = None
        self.home: np.ndarray | None = None
        self.origin: np.ndarray | None = None
        self._ref_traj = None
        self._ref_t0 = 0.0
        self._mission_t0 = 0.0
        self._last_ref: Reference | None = None
        self._last_sp = RateThrustSetpoint(np.zeros(3), 0.0)
        self._touch_since: float | None = None
        self._ramp_from = 0.0
        self._land_deadline = math.inf
        self._status_next = 0.0
        self._rate_window: deque[float] = deque(maxlen=256)
        self._last_err: float | None = None
        self._flight_t0: float | None = None
        self._flight_t1: float | None = None
        self._old_handlers: dict[int, object] = {}
        self._t_now = math.nan
        self._why_not_ready = ""
        self._last_why_not_ready = ""
        self._log_origin: np.ndarray | None = None
        self._retry_at: float | None = None
        self._takeoff_end = math.inf
        self._liftoff_thrust = False  # take-off: the thrust has reached the lift-off share of hover (_before_liftoff)
        self._climb_end = math.inf  # vehicle time the climb leg ends (the take-off check)
        self._err_warned = False  # tracking error above limits.warn_position_error_m, said once per excursion
        self._max_err_limit = float(mission.limits.max_position_error_m)
        self._warn_err = float(mission.limits.warn_position_error_m)
        self._abort_code = ExitCode.FAILSAFE
        self._abort_reason = ""
        self._abort_mode = HOLD
        self._abort_resends = 0  # safe-mode requests sent again after a timeout (at most 2)
        self._land_blocked = False  # landing: the last tick's descent was stopped (the vehicle is down)
        self._reboots = 0  # autopilot reboots handled (link.stats.reboots)
        self._hb_returns = 0  # heartbeats back after a silence handled (link.stats.heartbeat_returns)
        # the wait for a (booting) vehicle
        self._wait_t0 = time.perf_counter()
        self._wait_deadline = math.inf
        self._wait_next_status = math.inf
        self._waited_s: float | None = None
        # streams and position sources
        self._stream_plan: dict[str, float] = {}
        self._stream_results: dict[str, str] = {}
        self.stream_rates: dict[str, float | None] | None = None
        self._src_counts = {"new": 0, "predicted": 0, "held": 0}
        # the velocity made consistent with the position (vehicle file's estimator block; off: unchanged)
        self._vobs = VelocityBiasObserver(self.mission.vehicle.velocity_observer)
        self._vbias_max = 0.0
        # the landing's sideways drift, in the estimate and in the truth
        self._land_drift, self._truth_land_drift = _SidewaysDrift(), _SidewaysDrift()
        # ground truth (HIL_STATE_QUATERNION)
        self._truth_note_done = False
        self._truth_last = None  # newest TruthSample
        self._truth_home: np.ndarray | None = None  # true NED (link frame) at arming
        # after arming: vehicle time and true mission-frame position (x, y, z flat), in compact arrays
        self._truth_t = array("d")
        self._truth_p = array("d")
        self._truth_received = 0
        # the reference over the error window (t_mission >= 0.5 s), kept only to score it against the truth
        self._ref_t = array("d")
        self._ref_p = array("d")

    # ---- public ------------------------------------------------------------------------------

    def request_stop(self) -> None:
        """What SIGINT/SIGTERM do: the first call lands, the second asks for Hold. Thread-safe."""
        self._interrupts += 1

    def run(self) -> FlightResult:
        self._install_signals()
        restore_sched = self._set_priority()
        try:
            try:
                link = MavLink(self.link_config, on_statustext=self._on_statustext)
                link.open()
            except LinkBusyError as e:  # another daemon listens there: never share a vehicle's link
                return self._finish_now(ExitCode.REFUSED, str(e))
            except LinkError as e:
                return self._finish_now(ExitCode.NO_VEHICLE, str(e))
            self.link = link
            link.predict_max_s = self.stale_limit
            try:
                self._run(link)
            except Exception as e:  # outside the flight loop (connect, stream requests): nothing armed
                if self._result is None:
                    self._finish_now(ExitCode.ERROR, f"internal error: {e!r}")
            finally:
                link.close()
            assert self._result is not None
            return self._result
        finally:
            self._restore_signals()
            if restore_sched is not None:
                restore_sched()
            if self.log is not None:
                self.log.close()

    # ---- plumbing ----------------------------------------------------------------------------

    def _set_priority(self) -> Callable[[], None] | None:
        """SCHED_FIFO for this thread when asked (a companion computer shared with other work); returns
        how to undo it. Without the privilege it says so and flies at normal priority."""
        prio = self.cfg.rt_priority
        if not prio:
            return None
        import os

        try:
            old_policy, old_param = os.sched_getscheduler(0), os.sched_getparam(0)
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(prio)))
        except (AttributeError, OSError, ValueError) as e:
            self._event(f"real-time priority {prio} not available ({e}); running at normal priority")
            return None
        self._event(f"control loop at SCHED_FIFO priority {prio}")

        def restore() -> None:
            try:
                os.sched_setscheduler(0, old_policy, old_param)
            except OSError:
                pass

        return restore

    def _install_signals(self) -> None:
        if not self.cfg.install_signal_handlers or threading.current_thread() is not threading.main_thread():
            return

        def handler(signum, _frame) -> None:
            self.request_stop()

        for s in (signal.SIGINT, signal.SIGTERM):
            try:
                self._old_handlers[s] = signal.signal(s, handler)
            except (ValueError, OSError):
                pass

    def _restore_signals(self) -> None:
        for s, h in self._old_handlers.items():
            try:
                signal.signal(s, h)
            except (ValueError, OSError, TypeError):
                pass
        self._old_handlers.clear()

    def _event(self, text: str) -> None:
        t = self._t_now if math.isfinite(self._t_now) else None
        if self.log is not None:
            self.log.event(text, t)
        if self.on_event is not None:
            self.on_event(text)

    def _on_statustext(self, severity: int, text: str) -> None:
        self._event(f"PX4[{severity}]: {text}")

    def _set_phase(self, phase: Phase, note: str = "") -> None:
        if phase == self.phase:
            return
        self.phase = phase
        self.phase_t0 = self._t_now
        self.phase_wall0 = time.perf_counter()
        if math.isfinite(self._t_now):
            self.phase_times.setdefault(phase.value, self._t_now)
        self._event(f"phase {phase.value}" + (f": {note}" if note else ""))

    def _mode_name(self) -> str:
        return self.link.status.mode.name if self.link is not None and self.link.status.heartbeats else "-"

    def _finish_now(self, code: ExitCode, reason: str) -> FlightResult:
        self._event(f"exit {int(code)} ({code.name}): {reason}")
        self._result = FlightResult(code, reason, self._summary(code, reason),
                                    str(self.log.directory) if self.log is not None else None)
        if self.log is not None:
            try:
                self.log.write_summary(self._result.summary)
            except OSError as e:  # a full disk: the result still reaches the caller (and --summary)
                if self.on_event is not None:
                    self.on_event(f"cannot write summary.json: {e}")
        self._finished = True
        return self._result

    def _summary(self, code: ExitCode, reason: str) -> dict:
        s: dict = {
            "mission": self.mission.name,
            "vehicle": self.mission.vehicle.name,
            "controller": self.controller_name,
            "rate_hz": self.rate_hz,
            "rate_hz_requested": self.rate_requested,
        }
        s.update(self.meta)
        s.update(self.acc.result())
        link = self.link
        s.update({
            "completed": self._completed,
            "failsafe": self._failsafe,
            "exit_code": int(code),
            "exit_name": code.name,
            "reason": reason,
            "setpoints_sent": link.stats.setpoints_sent if link is not None else 0,
            "stale_limit_s": self.stale_limit,
            "flight_time_s": (self._flight_t1 - self._flight_t0)
            if self._flight_t0 is not None and self._flight_t1 is not None else None,
            "phase_times_s": dict(self.phase_times),
            "home_ned": self.home.tolist() if self.home is not None else None,
            "origin_ned": self.origin.tolist() if self.origin is not None else None,
            "log_dir": str(self.log.directory) if self.log is not None else None,
        })
        s["position_mode"] = self.link_config.position_mode
        s["pos_source_counts"] = dict(self._src_counts)  # closed-loop steps (take-off, mission, landing)
        s["wait_time_s"] = _r(self._waited_s) if self._waited_s is not None else None
        vc = self._vobs.config
        s["velocity_observer_rad_s"] = vc.bandwidths.tolist() if vc.enabled else None  # [N, E, D]
        s["velocity_bias_final_mps"] = self._vobs.bias.round(4).tolist() if vc.enabled else None
        s["velocity_bias_max_mps"] = _r(self._vbias_max) if vc.enabled else None
        rates = self.stream_rates
        if rates is None and link is not None and self._stream_plan:
            rates = {k: _r(link.delivered_rate_hz(k)) for k in self._stream_plan}
        s["stream_rates_hz"] = rates
        s["stream_requests"] = dict(self._stream_results)  # SET_MESSAGE_INTERVAL result per stream
        s.update(self._truth_summary())
        # how far the vehicle went sideways while landing (the descent is vertical): from where the descent
        # began to touchdown, the largest horizontal distance, estimate and SIH truth (None: no landing)
        s["landing_drift_m"] = _clean(self._land_drift.max_m)
        s["truth_landing_drift_m"] = _clean(self._truth_land_drift.max_m)
        if link is not None:
            s["link"] = asdict(link.stats)
            s["delivered_rates_hz"] = {k: _r(link.delivered_rate_hz(k)) for k in
                                       ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "HIGHRES_IMU",
                                        "EXTENDED_SYS_STATE", "HIL_STATE_QUATERNION")
                                       if math.isfinite(link.delivered_rate_hz(k))}
        return s

    def _truth_summary(self) -> dict:
        """Tracking error against PX4 SIH's ground truth over the window of ``rms_position_error_m``."""
        out: dict = {"truth_requested": bool(self.link_config.truth), "truth_samples_received": self._truth_received,
                     "truth_rms_position_error_m": None, "truth_max_position_error_m": None,
                     "truth_samples": None}
        if not self._truth_received:
            return out
        rms, mx, n = truth_tracking_error(self._truth_t, self._truth_p, self._ref_t, self._ref_p)
        out.update(truth_rms_position_error_m=_clean(rms), truth_max_position_error_m=_clean(mx), truth_samples=n)
        return out

    # ---- main loop ---------------------------------------------------------------------------

    def _run(self, link: MavLink) -> None:
        cfg = self.cfg
        self._event(f"connecting {self.link_config.url} (mission {self.mission.name}, vehicle "
                    f"{self.mission.vehicle.name}, controller {self.controller_name} at {self.rate_hz:g} Hz)")
        self._wait_t0 = time.perf_counter()
        self._wait_deadline = self._wait_t0 + cfg.wait_s if cfg.wait_s is not None else math.inf
        self._wait_next_status = self._wait_t0 + cfg.wait_status_period_s
        bound = f"within {cfg.wait_s:g} s" if cfg.wait_s is not None else "(no bound: --wait-s S sets one)"
        self._event(f"waiting for the vehicle {bound}: heartbeat, then valid attitude and position telemetry")
        while link.status.heartbeats == 0:  # link.wait_heartbeat, but a signal ends the wait
            if self._interrupts:
                self._finish_now(ExitCode.INTERRUPTED, "interrupted while waiting for the autopilot's heartbeat; "
                                 "nothing flown")
                return
            if time.perf_counter() > self._wait_deadline:
                self._finish_now(ExitCode.NO_VEHICLE, f"no autopilot heartbeat on {self.link_config.url} within "
                                 f"{cfg.wait_s:g} s (--wait-s)")
                return
            self._wait_status(f"the autopilot's heartbeat on {self.link_config.url}")
            link.poll(0.05)
        st = link.status
        sysid, compid = link.target
        self._event(f"autopilot {sysid}/{compid}: autopilot type {st.autopilot}, vehicle type {st.mav_type}, "
                    f"mode {st.mode.name}, {'armed' if st.armed else 'disarmed'}")
        if not st.is_px4:
            self._finish_now(ExitCode.REFUSED, f"autopilot type {st.autopilot} is not PX4 (MAV_AUTOPILOT_PX4 = 12)")
            return
        if self._interrupts:
            self._finish_now(ExitCode.INTERRUPTED, "interrupted before take-off; nothing flown")
            return

        if st.armed:  # before anything is sent: no stream request, no setpoint
            self._finish_now(ExitCode.REFUSED, "vehicle already armed (a flight in progress, another controller's?): "
                             "refusing to take over; nothing sent")
            return
        if not self._request_streams():
            return

        self._last_tick_rx = time.perf_counter()
        truth = self.link_config.truth
        while not self._finished:
            tick = link.poll(self._poll_timeout())
            try:
                if tick is not None:
                    self._t_now = tick.t
                    self._last_tick_rx = tick.rx
                if truth:
                    try:
                        self._drain_truth()
                    except Exception as e:  # the truth is a by-product: it must never end a flight
                        truth = False
                        self._event(f"truth: processing failed ({e!r}); ignoring HIL_STATE_QUATERNION from now on")
                self._check_interrupts()
                if not self._finished:
                    self._check_status()
                if not self._finished:
                    if tick is None:
                        self._on_silence()
                    else:
                        self._on_tick(tick)
                if not self._finished and self.log is not None and self.log.failed:
                    self._on_log_failure()
                if not self._finished:
                    self._check_deadlines()
                if not self._finished and self.phase == Phase.PREFLIGHT:
                    self._wait_status(self._waiting_for())
                self._maybe_status()
            except Exception as e:  # a bug must not leave the vehicle on its last setpoint
                import traceback

                self._event("internal error: " + "".join(traceback.format_exception_only(e)).strip())
                if self.log is not None:
                    self.log.event(traceback.format_exc())
                if self.phase in _ARMED and not self._stop_commanding:
                    self._abort(f"internal error: {e!r}")
                    self._abort_code = ExitCode.ERROR
                else:
                    self._finish_now(ExitCode.ERROR, f"internal error: {e!r}")

    def _request_streams(self) -> bool:
        """The STREAMS step, then PREFLIGHT. False if a signal ended it (the session is finished)."""
        link = self.link
        self._set_phase(Phase.STREAMS)
        answer = None if not self.cfg.prestream else (lambda tick: self._send_neutral(tick))
        plan = link.stream_plan(self.rate_hz)
        self._stream_plan = dict(plan)
        for name, hz in plan.items():  # one by one, so that a signal is not kept waiting for all the ACKs
            if self._interrupts:
                self._finish_now(ExitCode.INTERRUPTED, "interrupted while asking for the telemetry streams; "
                                 "nothing flown")
                return False
            res = link.request_streams(self.rate_hz, {name: hz}, on_tick=answer)[name]
            self._stream_results[name] = res.name
            self._event(f"SET_MESSAGE_INTERVAL {name} {hz:g} Hz (interval {1e6 / hz:.0f} us) -> {res.name}")
            if name == link.TRUTH_MSG and not res.accepted:
                self._truth_note(f"PX4 answered {res.name} to SET_MESSAGE_INTERVAL HIL_STATE_QUATERNION")
        self._set_phase(Phase.PREFLIGHT)
        self._deadline = self._wait_deadline
        self._good_since = None
        return True

    def _on_reboot(self) -> None:
        """The link saw the autopilot's clock restart after a heartbeat silence: PX4 rebooted."""
        info = self.link.last_reboot
        self._reboots += 1
        what = (f"the autopilot rebooted: its heartbeat came back after {info.silence_s:.1f} s of silence and its "
                f"clock restarted ({info.clock_before_s:.1f} s -> {info.clock_after_s:.1f} s)")
        if self.phase == Phase.ABORT:  # the watchdog stopped commanding when it went silent
            self._event(what + "; it is disarmed: nothing more sent")
            self._finish_now(self._abort_code, f"{self._abort_reason}; then {what}")
        elif self.phase in _ARMED:
            self._stop(ExitCode.FAILSAFE, f"in flight, {what}; stopped commanding")
        elif self.phase in _PRE_ARM:
            self._event(what + " (its streams were asked for again when its heartbeat came back)")

    def _on_log_failure(self) -> None:
        """A write to the flight log failed (full disk): what flies from now on would not be recorded."""
        why = f"flight log write failed ({self.log.failed})"
        if self.phase in _ARMED and not self._stop_commanding:
            self._abort(why)
        elif self.phase in _PRE_ARM:
            self._finish_now(ExitCode.REFUSED, why + " before arming; nothing flown")

    def _poll_timeout(self) -> float:
        if self.phase in _ARMED and not self._stop_commanding:
            remaining = self._last_tick_rx + self.stale_limit - time.perf_counter()
            return min(0.02, max(0.0005, remaining))
        return 0.02

    # ---- checks ------------------------------------------------------------------------------

    def _check_interrupts(self) -> None:
        n = self._interrupts
        if n <= self._interrupt_handled:
            return
        self._interrupt_handled = n
        if self.phase in _PRE_ARM:
            self._event("signal: stopping before take-off")
            self._stop_commanding = True
            if self.phase == Phase.ARMING:  # an arm request may still be accepted: take it back
                res = self.link.arm(False)
                self._event(f"DISARM -> {res.name}")
            if self.phase in _WAIT:
                self._finish_now(ExitCode.INTERRUPTED, f"interrupted while waiting for {self._waiting_for()} "
                                 f"({time.perf_counter() - self._wait_t0:.0f} s); nothing flown")
            else:
                self._finish_now(ExitCode.INTERRUPTED, "interrupted before take-off; nothing flown")
            return
        if self.phase == Phase.ABORT:
            return
        self._exit_on_done = ExitCode.INTERRUPTED
        if n >= 2:
            self._abort("second signal: Hold", ExitCode.INTERRUPTED, failsafe=False)
            return
        self._reason_on_done = "interrupted by a signal: landed"
        if self.phase in (Phase.TAKEOFF, Phase.MISSION):
            self._event("signal: controlled landing (a second signal asks PX4 for Hold)")
            start = self._last_ref.position if self._last_ref is not None else np.zeros(3)
            self._start_landing(start, hold_s=1.0)
        else:
            self._event("signal: already landing")

    def _check_status(self) -> None:
        """Mode and armed changes from the heartbeat; heartbeat loss."""
        link = self.link
        st = link.status
        if link.stats.reboots != self._reboots:
            self._on_reboot()
            return
        if link.stats.heartbeat_returns != self._hb_returns:
            self._hb_returns = link.stats.heartbeat_returns
            if self.phase in _PRE_ARM and self.phase != Phase.CONNECT:
                # PX4 may have rebooted (and forgotten SET_MESSAGE_INTERVAL): ask again, wait again
                self._event(f"the autopilot's heartbeat came back after {link.last_silence_s:.1f} s of silence "
                            "(a reboot?): asking for the streams again, then waiting for valid telemetry")
                self._pending = None
                self._offboard_seen = False
                self._request_streams()
                return
        if self.phase == Phase.ABORT:
            pc = self._pending
            if (pc is not None and pc.done and pc.result.result is None and self._abort_resends < 2
                    and self._last_tick_rx > pc.sent_at + pc.timeout_s):
                # no answer at all (the link was down: the usual cause of the abort), and PX4's telemetry is
                # back on the same clock (a reboot would have been seen on that sample, and ended the flight)
                self._abort_resends += 1
                self._event(f"no answer to DO_SET_MODE {self._abort_mode.name} (link down?); PX4 is heard again: "
                            "asking again")
                self._pending = link.set_mode_async(self._abort_mode)
                self._hb_seq_mark = st.heartbeat_seq
                self.phase_wall0 = time.perf_counter()  # the linger starts again
                return
            if time.perf_counter() - self.phase_wall0 > self.cfg.abort_linger_s or (
                    self._pending is not None and self._pending.done and st.heartbeat_seq > self._hb_seq_mark):
                self._linger_done()
            return
        if self._offboard_seen and st.mode != OFFBOARD and st.heartbeat_seq > self._hb_seq_mark:
            if self.phase in _PRE_ARM:
                self._stop(ExitCode.REFUSED, f"PX4 left OFFBOARD before arming (now {st.mode.name})")
            elif self.phase in (Phase.TOUCHDOWN, Phase.DISARM) and not st.armed:
                self._landed_done()
            else:
                self._stop(ExitCode.FAILSAFE, f"PX4 left OFFBOARD by itself (now {st.mode.name}: RC takeover or "
                           "PX4 failsafe); stopped commanding")
            return
        if self.phase in _ARMED and self._armed_seen and not st.armed:
            if self.phase in (Phase.TOUCHDOWN, Phase.DISARM):
                self._landed_done()
            elif self.phase == Phase.LAND and self._land_blocked:
                # PX4's commander disarms COM_DISARM_LAND (2 s) after its land detector says landed, in
                # any mode: it can come before our own touchdown (here the descent had stopped)
                self._event("PX4 disarmed by itself while the descent was stopped on the ground (its land "
                            "detector and COM_DISARM_LAND)")
                self._landed_done()
            else:
                self._stop(ExitCode.FAILSAFE, "vehicle disarmed in the air (kill switch or PX4 failsafe)")
            return
        if self.phase in _ARMED and time.perf_counter() - st.heartbeat_rx > self.cfg.heartbeat_lost_s:
            self._abort(f"no heartbeat for {time.perf_counter() - st.heartbeat_rx:.1f} s")

    def _on_silence(self) -> None:
        """No tick within the poll timeout."""
        now = time.perf_counter()
        quiet = now - self._last_tick_rx
        if self.phase in _ARMED and not self._stop_commanding:
            if quiet > self.stale_limit:
                self._abort(f"telemetry stale: no attitude sample for {quiet * 1e3:.0f} ms (limit "
                            f"{self.stale_limit * 1e3:.0f} ms)")
        elif self.phase in _PRE_ARM and self.phase not in _WAIT and quiet > self.cfg.telemetry_timeout_s:
            # (during the wait, only wait_s bounds it: an autopilot that boots sends nothing for a while)
            self._finish_now(ExitCode.NO_VEHICLE, f"no attitude telemetry for {quiet:.1f} s during "
                             f"{self.phase.value}")

    def _check_deadlines(self) -> None:
        """Bounded waits of the pre-arm steps (wall clock)."""
        if time.perf_counter() <= self._deadline or self._stop_commanding:
            return
        if self.phase == Phase.PREFLIGHT:
            self._finish_now(ExitCode.NO_VEHICLE, f"telemetry not valid within {self.cfg.wait_s:g} s (--wait-s): "
                             f"still waiting for {self._waiting_for()}")
        elif self.phase == Phase.OFFBOARD:
            self._refused(f"OFFBOARD not confirmed by the heartbeat (mode {self._mode_name()})")
        elif self.phase == Phase.ARMING:
            self._refused(f"arming not accepted within {self.cfg.arm_timeout_s:g} s{self._last_px4_text()}")
        elif self.phase == Phase.DISARM:
            self._abort("could not disarm after landing", mode=LAND)

    def _preflight_ok(self, tick: Tick) -> bool:
        s = tick.state
        why = ""
        if s is None:
            why = "no LOCAL_POSITION_NED/ODOMETRY sample yet"
        elif tick.position_age_s > self.stale_limit:
            why = f"position sample {tick.position_age_s * 1e3:.0f} ms old"
        elif not s.is_finite():
            why = "non-finite state"
        elif float(np.linalg.norm(s.velocity)) > 0.5:
            why = f"vehicle moving ({np.linalg.norm(s.velocity):.2f} m/s)"
        elif s.acceleration is not None and float(np.linalg.norm(s.acceleration)) > 3.0:
            why = f"acceleration {np.linalg.norm(s.acceleration):.1f} m/s^2 at rest (IMU or attitude wrong)"
        elif tilt_deg(s) > 30.0:
            why = f"tilted {tilt_deg(s):.0f} deg on the ground"
        self._why_not_ready = why
        if why:
            self._last_why_not_ready = why
        return not why

    # ---- per tick ----------------------------------------------------------------------------

    def _missed(self, tick: Tick) -> None:
        """Vehicle periods since the previous answered tick that got no setpoint of their own: the gap
        in the vehicle clock counts them (samples we were too late for are inside that gap)."""
        gap = tick.gap_s
        missed = tick.superseded
        if math.isfinite(gap) and gap > 1.5 * self.period:
            missed = max(missed, int(round(gap / self.period)) - 1)
        self.acc.missed_periods += missed

    def _on_tick(self, tick: Tick) -> None:
        phase = self.phase
        if self._stop_commanding:
            return
        self._observe_velocity(tick)  # every new, finite position sample, before arming too
        if phase in _ARMED:
            self._missed(tick)
            if math.isfinite(tick.gap_s) and tick.gap_s > self.stale_limit:
                self._abort(f"telemetry gap of {tick.gap_s * 1e3:.0f} ms (vehicle clock; limit "
                            f"{self.stale_limit * 1e3:.0f} ms)")
                return
            if tick.state is None or tick.position_age_s > self.stale_limit:
                self._abort(f"telemetry stale: position sample {tick.position_age_s * 1e3:.0f} ms old (limit "
                            f"{self.stale_limit * 1e3:.0f} ms)")
                return
            if not tick.state.is_finite():
                self._abort("non-finite state (NaN/inf in telemetry)")
                return
            if phase in _CLOSED_LOOP:
                self._closed_loop(tick)
            else:
                self._touchdown_tick(tick)
            return
        # pre-arm phases: neutral setpoints, sequencing
        if phase in _PRE_ARM and phase != Phase.ARMING and self.link.status.armed:
            # armed by someone else while we wait (another controller, a ground station): hands off
            self._refused("vehicle armed by someone else before our arming request: refusing to take over; "
                          "no setpoint sent since")
            return
        if phase == Phase.PREFLIGHT:
            if self._preflight_ok(tick):
                if self._good_since is None:
                    self._good_since = tick.t
                st = self.link.status
                if st.landed_state == LandedState.IN_AIR:
                    self._refused("vehicle reports IN_AIR: refusing to take off from the air")
                    return
                if tick.t - self._good_since >= self.cfg.preflight_good_s:
                    self._waited_s = time.perf_counter() - self._wait_t0
                    self._event(f"vehicle ready after {self._waited_s:.1f} s of waiting: telemetry valid, at "
                                "rest, disarmed")
                    self.link.reset_rate_counters()
                    self._prestream_t0 = tick.t
                    self._set_phase(Phase.PRESTREAM, f"{max(1.0, self.mission.flight.prestream_s):g} s of "
                                    "neutral setpoints" if self.cfg.prestream else "(skipped)")
            else:
                self._good_since = None
        if self.cfg.prestream:  # (a test knob turns it off: PX4 must then refuse)
            self._send_neutral(tick)
        if phase == Phase.PRESTREAM:
            need = max(1.0, self.mission.flight.prestream_s) if self.cfg.prestream else 0.0
            if tick.t - self._prestream_t0 >= need and self._check_rate():
                self._request_offboard()
        elif phase == Phase.OFFBOARD:
            self._offboard_step()
        elif phase == Phase.ARMING:
            self._arming_step(tick)

    def _send_neutral(self, tick: Tick) -> None:
        if self.phase not in (Phase.CONNECT, Phase.STREAMS, Phase.PREFLIGHT):  # streams at their final rate
            self._missed(tick)
        t_sent = self.link.send_rates_thrust((0.0, 0.0, 0.0), 0.0)
        self.acc.step(tick.t, t_sent - tick.rx)
        if self.log is not None:
            s = tick.state
            self.log.row(self._row(tick, s, None, None, 0.0, 0.0, t_sent - tick.rx))

    # ---- pre-arm sequencing ------------------------------------------------------------------

    def _check_rate(self) -> bool:
        link = self.link
        delivered = link.delivered_rate_hz("ATTITUDE_QUATERNION")
        pos_name = link.position_msg
        pos_rate = link.delivered_rate_hz(pos_name)
        plan = self._stream_plan or link.stream_plan(self.rate_requested)
        measured = {name: link.delivered_rate_hz(name) for name in plan}
        self.stream_rates = {name: _r(hz) for name, hz in measured.items()}
        parts = [f"{name} {hz:.1f} Hz" if math.isfinite(hz) else f"{name} none received" for name, hz in
                 measured.items()]
        asked = ", ".join(f"{hz:g}" for hz in plan.values())
        self._event(f"delivered rates: {', '.join(parts)} (asked {asked} Hz)")
        if math.isfinite(delivered) and math.isfinite(pos_rate) and pos_rate < (1.0 - self.cfg.rate_tolerance) * \
                delivered:
            how = ("predicts the position between samples from the IMU (p + v dt + a dt^2/2, vehicle clock)"
                   if self.link_config.position_mode == "predict" else
                   "holds the last position sample between samples (--position-mode hold)")
            self._event(f"note: {pos_name} comes at {pos_rate:.0f} Hz, slower than ATTITUDE_QUATERNION "
                        f"({delivered:.0f} Hz): the controller runs at the attitude rate and {how}")
        if self.link_config.truth and not self._truth_received:
            self._truth_note("no HIL_STATE_QUATERNION received during the pre-stream (PX4 SIH sends it, a real "
                             "airframe does not)")
        rate = self.rate_requested
        if math.isfinite(delivered) and abs(delivered - rate) > self.cfg.rate_tolerance * rate:
            rate = float(round(delivered))
            self._event(f"controller built for the delivered {rate:g} Hz instead of {self.rate_requested:g} Hz")
        if rate != self.rate_requested and self.cfg.rate_check is not None:
            why = self.cfg.rate_check(rate)
            if why:
                self._refused(f"PX4 delivers {rate:g} Hz and the pre-arm design check refuses that rate: {why}")
                return False
        self.rate_hz = rate
        self.period = 1.0 / rate
        if self.cfg.stale_limit_s is None:
            self.stale_limit = max(0.1, 5.0 / rate)
        link.predict_max_s = self.stale_limit  # predict up to the watchdog limit, which then takes over
        self.controller = self.mission.build_controller(self.controller_name, rate)
        self.acc.adaptive = self.controller_name in ("l1", "l1-paper", "l1-onboard")
        return True

    def _request_offboard(self) -> None:
        self._attempts += 1
        self._pending = self.link.set_mode_async(OFFBOARD)
        self._set_phase(Phase.OFFBOARD, "DO_SET_MODE OFFBOARD (param1 = 1, param2 = 6)")
        self._deadline = time.perf_counter() + self.cfg.offboard_confirm_timeout_s + 5.0

    def _offboard_step(self) -> None:
        pc = self._pending
        st = self.link.status
        if pc is not None:
            if not pc.done:
                return
            res = pc.result
            self._pending = None
            self._event(f"DO_SET_MODE OFFBOARD -> {res.name} ({res.attempts} attempt(s))")
            if res.accepted:
                self._hb_seq_mark = st.heartbeat_seq
                self._deadline = time.perf_counter() + self.cfg.offboard_confirm_timeout_s
            elif res.result == 1 and self._attempts < self.cfg.offboard_retries:  # TEMPORARILY_REJECTED
                self._retry_at = time.perf_counter() + 0.5
                return
            else:
                self._refused(f"PX4 refused OFFBOARD: {res.name}{self._last_px4_text()}")
                return
        if self._retry_at is not None:
            if time.perf_counter() >= self._retry_at:
                self._retry_at = None
                self._request_offboard()
            return
        if st.mode == OFFBOARD and st.heartbeat_seq > self._hb_seq_mark:
            self._offboard_seen = True
            self._hb_seq_mark = st.heartbeat_seq
            self._attempts = 0
            self._arm()

    def _arm(self) -> None:
        self._attempts += 1
        self._pending = self.link.arm_async(True)
        if self.phase != Phase.ARMING:
            self._set_phase(Phase.ARMING, "COMPONENT_ARM_DISARM 1")
            self._deadline = time.perf_counter() + self.cfg.arm_timeout_s

    def _arming_step(self, tick: Tick) -> None:
        pc = self._pending
        if pc is None:
            if time.perf_counter() >= self._next_try:
                self._arm()
            return
        if not pc.done:
            return
        res = pc.result
        self._pending = None
        if res.accepted:
            self._event(f"ARM -> ACCEPTED ({self._attempts} request(s))")
            self._start_takeoff(tick)
        elif res.result == 1 or res.result is None:  # TEMPORARILY_REJECTED (estimator not ready...) / no ACK
            if self._attempts == 1 or self._attempts % 5 == 0:
                self._event(f"ARM -> {res.name}{self._last_px4_text()}; retrying")
            self._next_try = time.perf_counter() + self.cfg.arm_retry_period_s
        else:
            self._refused(f"PX4 refused arming: {res.name}{self._last_px4_text()}")

    def _last_px4_text(self) -> str:
        if self.link is not None and self.link.statustext:
            return f" (PX4: {self.link.statustext[-1][1]})"
        return ""

    def _refused(self, reason: str) -> None:
        self._stop(ExitCode.REFUSED, reason)

    # ---- flight legs -------------------------------------------------------------------------

    def _start_takeoff(self, tick: Tick) -> None:
        s = tick.state
        fp = self.mission.flight
        self.home = np.array(s.position, dtype=float)
        self.origin = self.home + np.array([0.0, 0.0, -fp.takeoff_altitude_m])
        self._flight_t0 = tick.t
        if self._truth_last is not None:  # the true position at arming: the truth's frame from now on
            self._truth_home = np.array(self._truth_last.ned, dtype=float)
            self._event(f"truth: arming point at {np.round(self._truth_home, 3).tolist()} m from the first truth "
                        f"sample (lat {self._truth_last.lat_deg:.7f}, lon {self._truth_last.lon_deg:.7f}, alt "
                        f"{self._truth_last.alt_m:.3f} m)")
        elif self.link_config.truth:
            self._truth_note("no HIL_STATE_QUATERNION before arming: no truth frame, truth errors not computed")
        home_mf = self.home - self.origin
        first = self.mission.trajectory.sample(0.0).position
        self._ref_traj = smooth_move(home_mf, first, max(0.5, fp.takeoff_duration_s))
        self._ref_t0 = tick.t
        self._takeoff_end = tick.t + max(0.5, fp.takeoff_duration_s) + fp.settle_s
        self._climb_end = tick.t + max(0.5, fp.takeoff_duration_s)
        self._armed_seen = False
        self._liftoff_thrust = False
        self._hb_seq_mark = self.link.status.heartbeat_seq
        sm = self._mission_frame(s)
        ref = self._ref_traj.sample(0.0)
        self.controller.reset(sm, ref)
        self._set_phase(Phase.TAKEOFF, f"home {np.round(self.home, 3).tolist()} m NED; climbing "
                        f"{fp.takeoff_altitude_m:g} m in {fp.takeoff_duration_s:g} s")

    def _start_landing(self, start: np.ndarray, hold_s: float = 0.0) -> None:
        fp = self.mission.flight
        home_mf = self.home - self.origin
        self._ref_traj = DescentTrajectory(start=np.array(start, dtype=float), speed=max(0.1, fp.land_speed_m_s),
                                           floor_z=float(home_mf[2]) + self.cfg.land_below_home_m, ramp_s=1.0,
                                           hold_s=hold_s)
        self._ref_t0 = self._t_now
        self._touch_since = None
        self._land_deadline = self._t_now + self._ref_traj.duration + self.cfg.land_timeout_s
        self._set_phase(Phase.LAND, f"descending at {fp.land_speed_m_s:g} m/s")

    def _observe_velocity(self, tick: Tick) -> None:
        """Feed the velocity observer with each position sample not used before (every tick before arming
        too, so that the bias is known at take-off)."""
        s = tick.state
        if s is not None and tick.position_source == "new" and s.is_finite():
            self._vobs.update(tick.t, s.position, s.velocity)
            self._vbias_max = max(self._vbias_max, float(np.max(np.abs(self._vobs.bias))))

    def _mission_frame(self, s: VehicleState) -> VehicleState:
        """The state the law sees: mission-frame position, and the velocity less the observer's bias."""
        return VehicleState(t=s.t, position=s.position - self.origin, velocity=self._vobs.correct(s.velocity),
                            attitude=s.attitude, body_rates=s.body_rates, acceleration=s.acceleration)

    def _reference(self, t: float) -> Reference:
        """The reference at vehicle time t; moves take-off -> mission -> land when a leg ends."""
        phase = self.phase
        if phase == Phase.TAKEOFF and t >= self._takeoff_end:
            self._mission_t0 = t
            self._set_phase(Phase.MISSION, f"{self.mission.trajectory.duration:g} s")
        elif phase == Phase.MISSION and t - self._mission_t0 >= self.mission.trajectory.duration:
            self._mission_done = True
            end = self.mission.trajectory.sample(self.mission.trajectory.duration).position
            self._start_landing(end)
        pf = self._prefetch
        if pf is not None and pf[0] is self.phase and pf[1] is self._ref_traj and abs(pf[2] - t) < 1e-7:
            return pf[3]
        return self._sample(t)

    def _sample(self, t: float) -> Reference:
        if self.phase == Phase.MISSION:
            return self.mission.trajectory.sample(t - self._mission_t0)
        return self._ref_traj.sample(t - self._ref_t0)

    def _prefetch_next(self, t: float, gap: float) -> None:
        """Sample the reference for the expected next tick now, off the telemetry -> setpoint path."""
        t_next = t + (gap if math.isfinite(gap) and 0.0 < gap < 4.0 * self.period else self.period)
        self._prefetch = (self.phase, self._ref_traj, t_next, self._sample(t_next))

    def _limits_violation(self, s: VehicleState) -> str:
        """The mission's envelope on the measured state ('' when inside). Plain floats: this runs on the
        telemetry -> setpoint path."""
        qw, qx, qy, qz = (float(c) for c in s.attitude)
        n2 = qw * qw + qx * qx + qy * qy + qz * qz
        cos_tilt = 1.0 - 2.0 * (qx * qx + qy * qy) / n2  # R[2, 2]
        if cos_tilt < self._cos_max_tilt:
            return f"tilt {tilt_deg(s):.1f} deg > limits.max_tilt_deg {self.max_tilt:g}"
        w = max(abs(float(c)) for c in s.body_rates)
        if w > self.max_rate:
            return f"body rate {w:.2f} rad/s > limits.max_body_rate_rad_s {self.max_rate:g}"
        p, h, lo, hi = s.position, self.home, self.geo_min, self.geo_max
        # while landing the fence has no floor: the descent goes on below the arming height by design (until
        # touchdown or the landing deadline), and the estimated height may have drifted below it
        floor = math.inf if self.phase == Phase.LAND else float(hi[2])
        for i in range(3):
            rel = float(p[i]) - float(h[i])
            if rel < lo[i] or rel > (hi[i] if i < 2 else floor):
                relv = np.round(s.position - self.home, 2).tolist()
                return f"position {relv} m (from home) outside the geofence {lo.tolist()}..{hi.tolist()}"
        return ""

    def _closed_loop(self, tick: Tick) -> None:
        s = tick.state
        why = self._limits_violation(s)
        if why:
            self._abort(f"limit: {why}")
            return
        t = tick.t
        in_mission = self.phase == Phase.MISSION
        ref = self._reference(t)
        sm = self._mission_frame(s)
        try:
            sp = self.controller.update(sm, ref)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as e:
            self._abort(f"controller error: {e}")
            return
        if not sp.is_finite():
            self._abort("controller output not finite (NaN/inf): stopped commanding")
            return
        rates = np.clip(sp.body_rates, -self.max_rate, self.max_rate)
        thrust_n = min(max(float(sp.thrust_n), self.thrust_min), self.thrust_max)
        if (self.phase == Phase.LAND and self._ground_contact(sm, thrust_n)) or (
                self.phase == Phase.TAKEOFF and self._before_liftoff(thrust_n)):
            # on the ground the thrust falls to its minimum, where the law's rate gain (1/T in M^-1) is at its
            # largest and any attitude command is pointless: level the vehicle instead, so that noise cannot
            # tip it over (level, not zero: zero rates would hold whatever tilt it has)
            rates = np.array(leveling_rates(s.attitude, self.cfg.land_level_gain_per_s, self.max_rate))
        u = self.thrust_model.to_normalized(thrust_n, self.hover_n)
        t_sent = self.link.send_rates_thrust(rates, u)
        latency = t_sent - tick.rx
        # --- after the setpoint is out: bookkeeping
        self._last_sp = RateThrustSetpoint(rates, thrust_n)
        self._last_ref = ref
        self.acc.step(t, latency)
        self._rate_window.append(t)
        d = getattr(self.controller, "diagnostics", None)
        err_vec = sm.position - ref.position
        err = float(np.linalg.norm(err_vec))
        self._last_err = err
        if self._check_tracking(t, err, sm):
            return
        sigma = d.sigma_hat if d is not None and d.sigma_hat is not None else np.zeros(3)
        zt = float(np.max(np.abs(d.z_tilde))) if d is not None and d.z_tilde is not None and len(d.z_tilde) else 0.0
        src = tick.position_source
        if src in self._src_counts:
            self._src_counts[src] += 1
        if in_mission and self.phase == Phase.MISSION:
            qx, qy = float(s.attitude[1]), float(s.attitude[2])
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy)))))
            if self.acc.mission_step(t - self._mission_t0, err_vec, thrust_n, u, rates, sigma, zt, tilt):
                if self.link_config.truth:
                    rp = ref.position
                    self._ref_t.append(t)
                    self._ref_p.extend((float(rp[0]), float(rp[1]), float(rp[2])))
        if self.log is not None:
            self.log.row(self._row(tick, sm, ref, rates, thrust_n, u, latency, sigma, zt, err))
        if self.phase in _CLOSED_LOOP:
            self._prefetch_next(t, tick.gap_s)
        if not self._armed_seen and self.link.status.armed and self.link.status.heartbeat_seq > self._hb_seq_mark:
            self._armed_seen = True
        if self.phase == Phase.LAND:
            self._land_drift.add(float(sm.position[0]), float(sm.position[1]))
            self._detect_touchdown(sm, ref, t)

    def _ground_contact(self, sm: VehicleState, thrust_n: float) -> bool:
        """Landing: the vehicle is at (or on) the ground, so the position law's attitude commands stop.

        Any of: the law asks for less than ``land_level_thrust_fraction`` of the hover thrust (it pushes a
        vehicle that no longer descends: the descent's reference goes on below the ground); the estimate is
        within the ground band, from ``land_level_agl_m`` above the arming height to ``land_level_below_m``
        below it (touchdown is due: the impact must not reach the law's rates); or the vehicle stopped
        (|v_z| below ``land_stopped_m_s``) anywhere below ``land_level_agl_m``. Further below the band
        and still descending, the estimate has drifted (EKF2's height drifts by a metre over a flight on PX4
        SITL SIH) and the position law flies on: a vehicle that believed itself down 1.3 m above the ground,
        flown on zero rates, held its 4.6 deg of tilt and ran 1.7 m sideways into the geofence."""
        c = self.cfg
        if thrust_n < c.land_level_thrust_fraction * self.hover_n:
            return True
        agl = self._height_above_home(sm)
        if agl >= c.land_level_agl_m:
            return False
        return agl > -c.land_level_below_m or abs(float(sm.velocity[2])) < c.land_stopped_m_s

    def _before_liftoff(self, thrust_n: float) -> bool:
        """Take-off: the law's thrust has not yet reached ``takeoff_level_thrust_fraction`` of the nominal
        hover thrust since the climb began, so the vehicle still stands on the ground. Its attitude commands
        are pointless there (the ground holds the attitude) and would be held as a rate error until lift-off:
        on PX4 SITL SIH the law's -0.5 rad/s roll command of the 0.8 s on the ground rolled the vehicle 7 deg
        the moment it lifted. PX4's mc_pos_control does the same before its take-off ramp (no corrections
        while not taken off)."""
        if not self._liftoff_thrust and thrust_n >= self.cfg.takeoff_level_thrust_fraction * self.hover_n:
            self._liftoff_thrust = True
        return not self._liftoff_thrust

    def _height_above_home(self, sm: VehicleState) -> float:
        """The estimate's height above the arming position, m (sm in the mission frame)."""
        return float((self.home - self.origin)[2]) - float(sm.position[2])

    def _px4_on_ground(self) -> bool:
        """PX4's land detector says ON_GROUND in an EXTENDED_SYS_STATE received within the last 0.5 s."""
        st = self.link.status
        return st.landed_state == LandedState.ON_GROUND and time.perf_counter() - st.ext_state_rx < 0.5

    def _check_tracking(self, t: float, err: float, sm: VehicleState) -> bool:
        """The take-off check at the end of the climb, and the tracking-error limit and warning during the
        mission. True when the flight was stopped (the setpoint already sent stands; nothing more)."""
        if self.phase == Phase.TAKEOFF and t >= self._climb_end:
            self._climb_end = math.inf  # once
            climbed = self._height_above_home(sm)
            want = self.mission.flight.takeoff_altitude_m
            on_ground = self._px4_on_ground()
            if climbed < self.cfg.takeoff_min_fraction * want or (on_ground and climbed < 0.5 * want):
                why = (f"take-off did not happen: {climbed:.2f} m above the arming point after the "
                       f"{self.mission.flight.takeoff_duration_s:g} s climb to {want:g} m"
                       + (" (PX4: ON_GROUND)" if on_ground else ""))
                self._exit_on_done, self._reason_on_done = ExitCode.FAILSAFE, why
                self._failsafe = why
                self._event(f"FAILSAFE: {why}; cutting thrust and disarming on the ground")
                self._ramp_from = self._last_sp.thrust_n if self._last_sp is not None else 0.0
                self._set_phase(Phase.TOUCHDOWN, "take-off failed: thrust to zero, then disarm")
                return True
        if self.phase != Phase.MISSION:
            return False
        if err > self._max_err_limit:
            self._abort(f"limit: tracking error {err:.2f} m > limits.max_position_error_m {self._max_err_limit:g}")
            return True
        if err > self._warn_err and not self._err_warned:
            self._err_warned = True
            self._event(f"WARNING: tracking error {err:.2f} m > limits.warn_position_error_m {self._warn_err:g}")
        elif err < 0.8 * self._warn_err:
            self._err_warned = False
        return False

    def _detect_touchdown(self, sm: VehicleState, ref: Reference, t: float) -> None:
        agl = self._height_above_home(sm)
        stopped = abs(float(sm.velocity[2])) < self.cfg.land_stopped_m_s
        blocked = stopped and float(ref.position[2]) - float(sm.position[2]) > 0.25
        self._land_blocked = blocked
        # PX4's landed state counts only when it is fresh and the state agrees (near home height): a stale
        # or wrong ON_GROUND must never cut the thrust in the air
        px4_landed = self._px4_on_ground() and t - self.phase_t0 > 0.5
        on_ground = px4_landed and agl < 0.5
        # PX4's land detector and a descent that cannot go on agree, whatever the estimated height says:
        # EKF2's height can drift by a metre over a flight (PX4 SITL SIH), so that the ground is not where
        # the arming height was
        drifted = blocked and px4_landed and agl >= 0.5
        if on_ground or (blocked and agl < 0.5) or drifted:
            if self._touch_since is None:
                self._touch_since = t
            if on_ground or t - self._touch_since >= 0.3:
                how = ("EXTENDED_SYS_STATE ON_GROUND" if on_ground else
                       "EXTENDED_SYS_STATE ON_GROUND and stopped, away from the arming height (estimate drift)"
                       if drifted else "stopped on the ground")
                self._ramp_from = self._last_sp.thrust_n
                self._set_phase(Phase.TOUCHDOWN, f"{how} ({agl:+.2f} m from home height); cutting thrust")
                return
        else:
            self._touch_since = None
        if t > self._land_deadline:
            self._abort(f"no touchdown within the expected landing time (the descent's {self._ref_traj.duration:.1f} s "
                        f"+ {self.cfg.land_timeout_s:g} s)", mode=LAND)

    def _touchdown_tick(self, tick: Tick) -> None:
        t = tick.t
        ramp = self.cfg.touchdown_ramp_s
        x = (t - self.phase_t0) / ramp if ramp > 0 else 1.0
        thrust_n = self._ramp_from * max(0.0, 1.0 - x)
        u = self.thrust_model.to_normalized(thrust_n, self.hover_n) if thrust_n > 0 else 0.0
        t_sent = self.link.send_rates_thrust((0.0, 0.0, 0.0), u)
        self.acc.step(t, t_sent - tick.rx)
        self._rate_window.append(t)
        if self.log is not None:
            sm = self._mission_frame(tick.state)
            self.log.row(self._row(tick, sm, self._last_ref, np.zeros(3), thrust_n, u, t_sent - tick.rx))
        if not self._armed_seen and self.link.status.armed and self.link.status.heartbeat_seq > self._hb_seq_mark:
            self._armed_seen = True
        if self.phase == Phase.TOUCHDOWN and x >= 1.0:
            self._set_phase(Phase.DISARM, "waiting for PX4's landed state, then disarming")
            self._deadline = time.perf_counter() + self.cfg.disarm_timeout_s
            self._pending = None
            self._next_try = 0.0
            self._attempts = 0
        elif self.phase == Phase.DISARM:
            self._disarm_step()

    def _disarm_step(self) -> None:
        st = self.link.status
        now = time.perf_counter()
        pc = self._pending
        if pc is not None and pc.done:
            res = pc.result
            self._pending = None
            if res.accepted:
                self._event(f"DISARM -> ACCEPTED ({self._attempts} request(s))")
                self._landed_done()
                return
            if self._attempts == 1 or self._attempts % 5 == 0:
                self._event(f"DISARM -> {res.name}{self._last_px4_text()}; retrying")
            self._next_try = now + 0.5
        ready = st.landed_state in (LandedState.ON_GROUND, LandedState.UNDEFINED) or \
            now - self.phase_wall0 > 4.0
        if self._pending is None and ready and now >= self._next_try:
            self._attempts += 1
            self._pending = self.link.arm_async(False)

    def _landed_done(self) -> None:
        self._flight_t1 = self._t_now
        self._completed = self._mission_done
        self._stop_commanding = True
        self._set_phase(Phase.DONE, "disarmed on the ground")
        code = self._exit_on_done
        reason = self._reason_on_done if self._mission_done or code != ExitCode.OK else "landed"
        self._finish_now(code, reason)

    # ---- stopping ----------------------------------------------------------------------------

    def _safe_mode(self) -> PX4Mode:
        if self.phase in (Phase.LAND, Phase.TOUCHDOWN, Phase.DISARM):
            return LAND
        return LAND if self.cfg.safe_action == "land" else HOLD

    def _abort(self, reason: str, code: ExitCode = ExitCode.FAILSAFE, failsafe: bool = True,
               mode: PX4Mode | None = None) -> None:
        """Stop commanding now and ask PX4 for the safe mode; finish once PX4 confirms (or after a linger)."""
        if self._stop_commanding:
            return
        mode = mode or (HOLD if not failsafe else self._safe_mode())
        self._stop_commanding = True
        if failsafe:
            self._failsafe = reason
        self._abort_code, self._abort_reason = code, reason
        self._event(f"{'FAILSAFE' if failsafe else 'STOP'}: {reason}; stopped commanding, asking PX4 for "
                    f"{mode.name}")
        self._abort_mode = mode
        self._pending = self.link.set_mode_async(mode)
        self._hb_seq_mark = self.link.status.heartbeat_seq
        self._flight_t1 = self._t_now
        self._set_phase(Phase.ABORT)

    def _linger_done(self) -> None:
        pc = self._pending
        res = pc.result if pc is not None else None
        st = self.link.status
        ack = result_name(res.result) if res is not None else "no answer yet"
        self._event(f"DO_SET_MODE {self._abort_mode.name} -> {ack}; PX4 mode now {st.mode.name}, "
                    f"{'armed' if st.armed else 'disarmed'}")
        self._finish_now(self._abort_code, f"{self._abort_reason} (PX4 -> {self._abort_mode.name}: {ack})")

    def _stop(self, code: ExitCode, reason: str) -> None:
        """Stop commanding without asking for a mode (PX4 or the pilot is in charge, or nothing flew)."""
        self._stop_commanding = True
        if code == ExitCode.FAILSAFE:
            self._failsafe = reason
        if self.phase in _ARMED:
            self._flight_t1 = self._t_now
        self._event(("FAILSAFE: " if code == ExitCode.FAILSAFE else "") + reason)
        self._finish_now(code, reason)

    # ---- status and log ----------------------------------------------------------------------

    def _achieved_rate(self) -> float | None:
        w = self._rate_window
        if len(w) < 2 or w[-1] <= w[0]:
            return None
        return (len(w) - 1) / (w[-1] - w[0])

    def _maybe_status(self) -> None:
        if self.on_status is None:
            return
        now = time.perf_counter()
        if now < self._status_next:
            return
        self._status_next = now + self.cfg.status_period_s
        st = self.link.status
        self.on_status(StatusInfo(self.phase.value, st.mode.name if st.heartbeats else "-", st.armed,
                                  self._t_now, self._last_err, self._achieved_rate(), self.link.stats.setpoints_sent))

    def _row(self, tick: Tick, s: VehicleState | None, ref: Reference | None, rates, thrust_n: float,
             u: float | None, latency: float, sigma=None, zt=None, err=None) -> list:
        st = self.link.status
        tm = (tick.t - self._mission_t0) if self.phase == Phase.MISSION else None
        row: list = [tick.t, tm, self.phase.value, st.mode.name if st.heartbeats else "", st.armed]
        if s is not None:
            pos = s.position
            if self.origin is None:  # before arming: relative to a provisional origin above the start
                if self._log_origin is None:
                    self._log_origin = pos + np.array([0.0, 0.0, -self.mission.flight.takeoff_altitude_m])
                pos = pos - self._log_origin
            vel = tick.state.velocity if tick.state is not None else s.velocity  # the autopilot's, uncorrected
            row += [*pos.tolist(), *vel.tolist(), *s.attitude.tolist(), *s.body_rates.tolist()]
            row += s.acceleration.tolist() if s.acceleration is not None else [None] * 3
        else:
            row += [None] * 16
        if ref is not None:
            row += [*ref.position.tolist(), *ref.velocity.tolist()]
        else:
            row += [None] * 6
        row += [*(rates.tolist() if rates is not None else [0.0, 0.0, 0.0]), thrust_n, u]
        row += [*(sigma.tolist() if sigma is not None else [None] * 3), zt, err, latency * 1e3,
                tick.position_age_s * 1e3 if math.isfinite(tick.position_age_s) else None,
                tick.position_source if tick.state is not None else None]
        row += self._vobs.bias.tolist() if self._vobs.config.enabled else [None] * 3
        return row

    # ---- the wait for the vehicle ------------------------------------------------------------

    def _waiting_for(self) -> str:
        """What the wait is waiting for, in words."""
        link = self.link
        if link is None or link.status.heartbeats == 0:
            return f"the autopilot's heartbeat on {self.link_config.url}"
        if self.phase in (Phase.CONNECT, Phase.STREAMS):
            return "the stream requests to be answered"
        pos = link.position_msg
        if link.last_attitude_t is None:
            has_pos = link.last_position_t is not None
            return f"attitude telemetry (ATTITUDE_QUATERNION; {pos} {'arriving' if has_pos else 'none yet'})"
        quiet = time.perf_counter() - link.last_rx
        if quiet > 1.0:
            return f"attitude telemetry (no ATTITUDE_QUATERNION for {quiet:.0f} s)"
        if self._why_not_ready:
            return f"valid telemetry ({self._why_not_ready})"
        last = f"; last problem: {self._last_why_not_ready}" if self._last_why_not_ready else ""
        return f"telemetry to stay valid for {self.cfg.preflight_good_s:g} s{last}"

    def _wait_status(self, what: str) -> None:
        """Every ``wait_status_period_s`` of the wait: what it waits for and for how long so far."""
        now = time.perf_counter()
        if now < self._wait_next_status:
            return
        self._wait_next_status = now + self.cfg.wait_status_period_s
        bound = f" of {self.cfg.wait_s:g} s (--wait-s)" if self.cfg.wait_s is not None else ""
        self._event(f"waiting for {what}: {now - self._wait_t0:.1f} s so far{bound}")

    # ---- ground truth ------------------------------------------------------------------------

    def _truth_note(self, why: str) -> None:
        if self._truth_note_done:
            return
        self._truth_note_done = True
        self._event(f"truth: {why}; flying on without ground truth (truth_* summary keys null unless it "
                    "arrives later)")

    def _drain_truth(self) -> None:
        for ts in self.link.pop_truth():
            self._truth_received += 1
            self._truth_last = ts
            home = self._truth_home
            rel = ts.ned - home if home is not None else ts.ned
            if home is not None:
                z_up = self.mission.flight.takeoff_altitude_m  # mission frame = arming point raised by this
                self._truth_t.append(ts.t)
                self._truth_p.extend((float(rel[0]), float(rel[1]), float(rel[2]) + z_up))
                if self.phase == Phase.LAND:
                    self._truth_land_drift.add(float(rel[0]), float(rel[1]))
            if self.log is not None:
                roll, pitch, yaw = euler_deg(ts.q)
                self.log.truth_row([ts.t, self.phase.value, "arming" if home is not None else "first",
                                    *rel.tolist(), *ts.velocity.tolist(), roll, pitch, yaw, *ts.rates.tolist()])


class _SidewaysDrift:
    """How far a descent went sideways: the largest horizontal distance (m) of the positions added from the
    first one (None before any)."""

    def __init__(self) -> None:
        self._start: tuple[float, float] | None = None
        self.max_m: float | None = None

    def add(self, x: float, y: float) -> None:
        if self._start is None:
            self._start, self.max_m = (x, y), 0.0
        else:
            self.max_m = max(self.max_m, math.hypot(x - self._start[0], y - self._start[1]))


def euler_deg(q) -> tuple[float, float, float]:
    """Roll, pitch, yaw (ZYX Euler angles, deg) of a (w, x, y, z) body -> NED quaternion."""
    w, x, y, z = (float(c) for c in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def truth_tracking_error(truth_t, truth_p, ref_t, ref_p) -> tuple[float | None, float | None, int]:
    """RMS and max of |truth - reference| over the truth samples inside the reference's time span, the
    reference (at its own times, e.g. the control ticks) linearly interpolated at the truth times. Pure.
    Returns (rms, max, samples used); (None, None, 0) when no truth sample falls in the span. Non-finite
    samples are skipped."""
    if len(ref_t) == 0 or len(truth_t) == 0:
        return None, None, 0
    rt = np.asarray(ref_t, dtype=float)
    rp = np.asarray(ref_p, dtype=float).reshape(-1, 3)
    tt = np.asarray(truth_t, dtype=float)
    tp = np.asarray(truth_p, dtype=float).reshape(-1, 3)
    order = np.argsort(rt, kind="stable")
    rt, rp = rt[order], rp[order]
    inside = (tt >= rt[0]) & (tt <= rt[-1]) & np.all(np.isfinite(tp), axis=1) & np.isfinite(tt)
    if not np.any(inside):
        return None, None, 0
    tt, tp = tt[inside], tp[inside]
    ref = np.column_stack([np.interp(tt, rt, rp[:, i]) for i in range(3)])
    e = np.linalg.norm(tp - ref, axis=1)
    return float(np.sqrt(np.mean(e * e))), float(np.max(e)), int(len(e))


def _r(x: float) -> float | None:
    return round(float(x), 2) if math.isfinite(x) else None


def _clean(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None
