"""``offboard fly``'s program: a self-armed flight, from the first heartbeat to disarmed on the ground,
with PX4's rules (the simulator's flow; on a real airframe a pilot engages ``offboard serve`` instead).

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

Safety: the checks of :mod:`offboard.session.safety` (the watchdog, the mission's envelope, the tracking
error, the heartbeat, the log), each with its action, and this program's own:

* the take-off check (:class:`TakeoffCheck`): less than ``takeoff_min_fraction`` of the take-off altitude
  climbed when the climb leg ends, or PX4 still ON_GROUND below half of it: thrust to zero and disarm on
  the ground (exit 5), not a mission flown from the ground;
* no touchdown ``land_timeout_s`` after the descent's reference ended -> Land;
* the safe mode is Hold (``--safe-action land``: Land), Land during the landing phases;
* SIGINT/SIGTERM: a controlled landing from where the reference is (hold 1 s, then descend); a second
  signal: stop commanding and ask for Hold;
* PX4 leaving OFFBOARD by itself (RC takeover, failsafe) or disarming in the air: stop commanding at
  once and report; the daemon never requests a mode back (never fights the pilot). PX4 disarming by
  itself while the descent is stopped on the ground (COM_DISARM_LAND) is a landing;
* a vehicle already armed at the first heartbeat, or armed by someone else during the wait: refused
  (exit 4) before anything is sent (a second daemon never takes over a flight in progress);
* an autopilot reboot (the link: heartbeat back after a silence, clock restarted): in flight the daemon
  ends, sending nothing more; before arming it asks for its streams again and waits again;
* the flight log failing to write (full disk): the safe action in flight, a refusal before arming.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from ..control.level import leveling_rates
from ..control.trajectory import smooth_move
from ..control.types import RateThrustSetpoint, Reference, VehicleState
from ..link import HOLD, LAND, OFFBOARD, LandedState, MavLink, PX4Mode, Tick
from ..session.config import ExitCode
from ..session.core import Session
from ..session.safety import Stage
from ..session.truth import SidewaysDrift
from .legs import DescentTrajectory

__all__ = ["FlySession", "GroundRules", "Phase", "TakeoffCheck"]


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
_LANDING = (Phase.LAND, Phase.TOUCHDOWN, Phase.DISARM)


@dataclass
class GroundRules:
    """When the take-off and the landing stop flying the position law and only level the vehicle.

    Landing (:meth:`landing_contact`): the law asks for less than ``level_thrust_fraction`` of the hover
    thrust (it pushes a vehicle that no longer descends: the descent's reference goes on below the ground);
    the estimate is within the ground band, from ``level_agl_m`` above the arming height to
    ``level_below_m`` below it (touchdown is due: the impact must not reach the law's rates); or the vehicle
    stopped (|v_z| below ``stopped_m_s``) anywhere below ``level_agl_m``. Further below the band and still
    descending, the estimate has drifted (EKF2's height drifts by a metre over a flight on PX4 SITL SIH) and
    the position law flies on: a vehicle that believed itself down 1.3 m above the ground, flown on zero
    rates, held its 4.6 deg of tilt and ran 1.7 m sideways into the geofence.

    Take-off (:meth:`before_liftoff`): until the law's thrust first reaches ``takeoff_thrust_fraction`` of
    the nominal hover thrust the vehicle still stands on the ground. Its attitude commands are pointless
    there (the ground holds the attitude) and would be held as a rate error until lift-off: on PX4 SITL SIH
    the law's -0.5 rad/s roll command of the 0.8 s on the ground rolled the vehicle 7 deg the moment it
    lifted. PX4's mc_pos_control does the same before its take-off ramp (no corrections while not taken
    off). The latch is for good: a thrust that dips again in the air does not level the vehicle.
    """

    hover_n: float
    level_agl_m: float = 0.10
    level_below_m: float = 0.15
    stopped_m_s: float = 0.2
    level_thrust_fraction: float = 0.5
    takeoff_thrust_fraction: float = 1.0
    _lifted: bool = False

    def landing_contact(self, agl_m: float, vz: float, thrust_n: float) -> bool:
        if thrust_n < self.level_thrust_fraction * self.hover_n:
            return True
        if agl_m >= self.level_agl_m:
            return False
        return agl_m > -self.level_below_m or abs(vz) < self.stopped_m_s

    def before_liftoff(self, thrust_n: float) -> bool:
        if not self._lifted and thrust_n >= self.takeoff_thrust_fraction * self.hover_n:
            self._lifted = True
        return not self._lifted

    def reset_liftoff(self) -> None:
        self._lifted = False


@dataclass
class TakeoffCheck:
    """At the end of the climb leg: did the take-off happen? It did not when less than ``min_fraction``
    of the take-off altitude was climbed, or when PX4's land detector still says ON_GROUND below half of
    it. The action: thrust to zero and disarm on the ground (not the mission flown from the ground)."""

    altitude_m: float
    duration_s: float
    min_fraction: float = 0.3
    name = "take-off"

    def check(self, climbed_m: float, px4_on_ground: bool) -> str | None:
        want = self.altitude_m
        if climbed_m < self.min_fraction * want or (px4_on_ground and climbed_m < 0.5 * want):
            return (f"take-off did not happen: {climbed_m:.2f} m above the arming point after the "
                    f"{self.duration_s:g} s climb to {want:g} m" + (" (PX4: ON_GROUND)" if px4_on_ground else ""))
        return None


class FlySession(Session):
    """Flies one mission on one vehicle, self-armed (see the module docstring)."""

    Phase = Phase

    def __init__(self, *args, **kw) -> None:
        super().__init__(*args, **kw)
        c = self.cfg
        fp = self.mission.flight
        self.ground = GroundRules(self.hover_n, c.land_level_agl_m, c.land_level_below_m, c.land_stopped_m_s,
                                  c.land_level_thrust_fraction, c.takeoff_level_thrust_fraction)
        self.takeoff_check = TakeoffCheck(fp.takeoff_altitude_m, fp.takeoff_duration_s, c.takeoff_min_fraction)
        self._exit_on_done = ExitCode.OK
        self._reason_on_done = "mission flown and landed"
        self._completed = False
        self._mission_done = False
        self._attempts = 0
        self._offboard_seen = False
        self._armed_seen = False
        self._deadline = math.inf  # wall-clock deadline of the current waiting step
        self._next_try = 0.0
        self._good_since: float | None = None
        self._prestream_t0: float | None = None
        self._ref_traj = None
        self._ref_t0 = 0.0
        self._mission_t0 = 0.0
        self._prefetch: tuple | None = None
        self._touch_since: float | None = None
        self._ramp_from = 0.0
        self._land_deadline = math.inf
        self._flight_t0: float | None = None
        self._flight_t1: float | None = None
        self._why_not_ready = ""
        self._last_why_not_ready = ""
        self._log_origin: np.ndarray | None = None
        self._retry_at: float | None = None
        self._takeoff_end = math.inf
        self._climb_end = math.inf  # vehicle time the climb leg ends (the take-off check)
        self._land_blocked = False  # landing: the last tick's descent was stopped (the vehicle is down)
        self._waited_s: float | None = None
        self._land_drift = SidewaysDrift()
        self._measured_rates: dict | None = None  # the streams' delivered rates, measured before OFFBOARD

    # ---- main --------------------------------------------------------------------------------

    def _main(self, link: MavLink) -> None:
        self._event(f"connecting {self.link_config.url} (mission {self.mission.name}, vehicle "
                    f"{self.mission.vehicle.name}, controller {self.controller_name} at {self.rate_hz:g} Hz)")
        self._start_wait()
        bound = f"within {self.cfg.wait_s:g} s" if self.cfg.wait_s is not None else "(no bound: --wait-s S sets one)"
        self._event(f"waiting for the vehicle {bound}: heartbeat, then valid attitude and position telemetry")
        if not self._wait_heartbeat(link):
            return
        if self._interrupts:
            self._finish_now(ExitCode.INTERRUPTED, "interrupted before take-off; nothing flown")
            return
        if link.status.armed:  # before anything is sent: no stream request, no setpoint
            self._finish_now(ExitCode.REFUSED, "vehicle already armed (a flight in progress, another controller's?): "
                             "refusing to take over; nothing sent")
            return
        if not self._fit_link() or not self._streams():
            return
        self._loop()

    def _streams(self) -> bool:
        """The STREAMS step, then PREFLIGHT. False if a signal ended it (the session is finished)."""
        self._set_phase(Phase.STREAMS)
        answer = None if not self.cfg.prestream else (lambda tick: self._send_neutral(tick))
        if not self._request_streams(answer):
            return False
        self._set_phase(Phase.PREFLIGHT)
        self._deadline = self._wait_deadline
        self._good_since = None
        return True

    def _commanding(self) -> bool:
        return self.phase in _ARMED and not self._stop_commanding

    def _interrupt_is_failure(self) -> bool:
        return True

    # ---- summary -----------------------------------------------------------------------------

    def _summary(self, code: ExitCode, reason: str) -> dict:
        s = super()._summary(code, reason)
        s["completed"] = self._completed
        s["flight_time_s"] = (self._flight_t1 - self._flight_t0) \
            if self._flight_t0 is not None and self._flight_t1 is not None else None
        s["wait_time_s"] = round(self._waited_s, 2) if self._waited_s is not None else None
        # how far the vehicle went sideways while landing (the descent is vertical): from where the descent
        # began to touchdown, the largest horizontal distance, estimate and SIH truth (None: no landing)
        s["landing_drift_m"] = self._land_drift.max_m
        s["truth_landing_drift_m"] = self.truth.land_drift.max_m
        return s

    def _stream_rates(self) -> dict | None:
        return self._measured_rates if self._measured_rates is not None else super()._stream_rates()

    def _truth_landing(self) -> bool:
        return self.phase == Phase.LAND

    # ---- checks ------------------------------------------------------------------------------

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
            self._release(ExitCode.FAILSAFE, f"in flight, {what}; stopped commanding")
        elif self.phase in _PRE_ARM:
            self._event(what + " (its streams were asked for again when its heartbeat came back)")

    def _on_log_failure(self) -> None:
        why = f"flight log write failed ({self.log.failed})"
        if self.phase in _ARMED and not self._stop_commanding:
            self._abort(why)
        elif self.phase in _PRE_ARM:
            self._finish_now(ExitCode.REFUSED, why + " before arming; nothing flown")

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
                self._streams()
                return
        if self.phase == Phase.ABORT:
            if self._abort_followup():
                ack = self._abort_outcome()
                self._finish_now(self._abort_code, f"{self._abort_reason} (PX4 -> {self._abort_mode.name}: {ack})")
            return
        if self._offboard_seen and st.mode != OFFBOARD and st.heartbeat_seq > self._hb_seq_mark:
            if self.phase in _PRE_ARM:
                self._release(ExitCode.REFUSED, f"PX4 left OFFBOARD before arming (now {st.mode.name})")
            elif self.phase in (Phase.TOUCHDOWN, Phase.DISARM) and not st.armed:
                self._landed_done()
            else:
                self._release(ExitCode.FAILSAFE, f"PX4 left OFFBOARD by itself (now {st.mode.name}: RC takeover "
                              "or PX4 failsafe); stopped commanding")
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
                self._release(ExitCode.FAILSAFE, "vehicle disarmed in the air (kill switch or PX4 failsafe)")
            return
        if self.phase in _ARMED:
            trip = self.monitor.run(Stage.ALWAYS, self._fill_view(None))
            if trip is not None:
                self._act(trip)

    def _on_silence(self) -> None:
        """No tick within the poll timeout."""
        if self.phase in _ARMED and not self._stop_commanding:
            trip = self.monitor.run(Stage.SILENCE, self._fill_view(None))
            if trip is not None:
                self._act(trip)
        elif self.phase in _PRE_ARM and self.phase not in _WAIT and \
                time.perf_counter() - self._last_tick_rx > self.cfg.telemetry_timeout_s:
            # (during the wait, only wait_s bounds it: an autopilot that boots sends nothing for a while)
            self._finish_now(ExitCode.NO_VEHICLE, f"no attitude telemetry for "
                             f"{time.perf_counter() - self._last_tick_rx:.1f} s during {self.phase.value}")

    def _check_deadlines(self) -> None:
        """Bounded waits of the pre-arm steps (wall clock)."""
        if self.phase == Phase.PREFLIGHT:
            self._wait_status(self._waiting_for())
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

    def _waiting_for(self) -> str:
        return self.telemetry.waiting_for(self.phase in (Phase.CONNECT, Phase.STREAMS), self._why_not_ready,
                                          self._last_why_not_ready, self.cfg.preflight_good_s)

    def _preflight_ok(self, tick: Tick) -> bool:
        why = self.telemetry.problem(tick, self.stale_limit, at_rest=True)
        self._why_not_ready = why
        if why:
            self._last_why_not_ready = why
        return not why

    # ---- per tick ----------------------------------------------------------------------------

    def _on_tick(self, tick: Tick) -> None:
        phase = self.phase
        if self._stop_commanding:
            return
        self.telemetry.observe(tick)  # every new, finite position sample, before arming too
        if phase in _ARMED:
            self._missed(tick)
            trip = self.monitor.run(Stage.TICK, self._fill_view(tick, landing=phase == Phase.LAND))
            if trip is not None:
                self._act(trip)
                return
            if phase in _CLOSED_LOOP:
                trip = self.monitor.run(Stage.ENVELOPE, self.view)
                if trip is not None:
                    self._act(trip)
                    return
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
        if self.phase not in _WAIT:  # streams at their final rate
            self._missed(tick)
        t_sent = self.link.send_rates_thrust((0.0, 0.0, 0.0), 0.0)
        self.acc.step(tick.t, t_sent - tick.rx)
        if self.log is not None:
            self.log.row(self._row(tick, tick.state, None, None, 0.0, 0.0, t_sent - tick.rx,
                                   log_origin=self._provisional_origin(tick.state)))

    def _provisional_origin(self, s: VehicleState | None) -> np.ndarray | None:
        """Before arming the log's positions are relative to a provisional origin above the start."""
        if s is None:
            return None
        if self.origin is not None:
            return self.origin
        if self._log_origin is None:
            self._log_origin = s.position + np.array([0.0, 0.0, -self.mission.flight.takeoff_altitude_m])
        return self._log_origin

    def _t_mission(self, tick: Tick) -> float | None:
        return (tick.t - self._mission_t0) if self.phase == Phase.MISSION else None

    # ---- pre-arm sequencing ------------------------------------------------------------------

    def _check_rate(self) -> bool:
        ok = self._build_for_delivered_rate()
        self._measured_rates = self.telemetry.rates_summary()
        return ok

    def _rate_refused(self, reason: str) -> None:
        self._refused(reason)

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

    def _refused(self, reason: str) -> None:
        self._release(ExitCode.REFUSED, reason)

    # ---- flight legs -------------------------------------------------------------------------

    def _start_takeoff(self, tick: Tick) -> None:
        s = tick.state
        fp = self.mission.flight
        self.home = np.array(s.position, dtype=float)
        self.origin = self.home + np.array([0.0, 0.0, -fp.takeoff_altitude_m])
        self._flight_t0 = tick.t
        self.truth.set_home(fp.takeoff_altitude_m, "arming point")
        home_mf = self.home - self.origin
        first = self.mission.trajectory.sample(0.0).position
        self._ref_traj = smooth_move(home_mf, first, max(0.5, fp.takeoff_duration_s))
        self._ref_t0 = tick.t
        self._takeoff_end = tick.t + max(0.5, fp.takeoff_duration_s) + fp.settle_s
        self._climb_end = tick.t + max(0.5, fp.takeoff_duration_s)
        self._armed_seen = False
        self.ground.reset_liftoff()
        self._hb_seq_mark = self.link.status.heartbeat_seq
        sm = self.telemetry.mission_frame(s, self.origin)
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

    def _closed_loop(self, tick: Tick) -> None:
        s = tick.state
        t = tick.t
        in_mission = self.phase == Phase.MISSION
        ref = self._reference(t)
        sm = self.telemetry.mission_frame(s, self.origin)
        out = self._law_setpoint(sm, ref)
        if out is None:
            return
        rates, thrust_n = out
        if (self.phase == Phase.LAND and self._ground_contact(sm, thrust_n)) or (
                self.phase == Phase.TAKEOFF and self.ground.before_liftoff(thrust_n)):
            # on the ground the thrust falls to its minimum, where the law's rate gain (1/T in M^-1) is at its
            # largest and any attitude command is pointless: level the vehicle instead, so that noise cannot
            # tip it over (level, not zero: zero rates would hold whatever tilt it has)
            rates = np.array(leveling_rates(s.attitude, self.cfg.land_level_gain_per_s, self.max_rate))
        u, latency = self._send(tick, rates, thrust_n)
        # --- after the setpoint is out: bookkeeping
        self._last_sp = RateThrustSetpoint(rates, thrust_n)
        self._last_ref = ref
        err_vec = sm.position - ref.position
        err = float(np.linalg.norm(err_vec))
        self._last_err = err
        if self._check_tracking(t, err, sm, tick):
            return
        sigma, zt = self._diagnostics()
        self._count_source(tick)
        if in_mission and self.phase == Phase.MISSION:
            qx, qy = float(s.attitude[1]), float(s.attitude[2])
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy)))))
            if self.acc.mission_step(t - self._mission_t0, err_vec, thrust_n, u, rates, sigma, zt, tilt):
                if self.link_config.truth:
                    self.truth.add_reference(t, ref.position)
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
        """Landing: the vehicle is at (or on) the ground, so the position law's attitude commands stop
        (:class:`GroundRules`)."""
        return self.ground.landing_contact(self._height_above_home(sm), float(sm.velocity[2]), thrust_n)

    def _height_above_home(self, sm: VehicleState) -> float:
        """The estimate's height above the arming position, m (sm in the mission frame)."""
        return float((self.home - self.origin)[2]) - float(sm.position[2])

    def _px4_on_ground(self) -> bool:
        """PX4's land detector says ON_GROUND in an EXTENDED_SYS_STATE received within the last 0.5 s."""
        st = self.link.status
        return st.landed_state == LandedState.ON_GROUND and time.perf_counter() - st.ext_state_rx < 0.5

    def _check_tracking(self, t: float, err: float, sm: VehicleState, tick: Tick) -> bool:
        """The take-off check at the end of the climb, and the tracking-error checks during the mission.
        True when the flight was stopped (the setpoint already sent stands; nothing more)."""
        if self.phase == Phase.TAKEOFF and t >= self._climb_end:
            self._climb_end = math.inf  # once
            why = self.takeoff_check.check(self._height_above_home(sm), self._px4_on_ground())
            if why:
                self._exit_on_done, self._reason_on_done = ExitCode.FAILSAFE, why
                self._failsafe = why
                self._event(f"FAILSAFE: {why}; cutting thrust and disarming on the ground")
                self._ramp_from = self._last_sp.thrust_n if self._last_sp is not None else 0.0
                self._set_phase(Phase.TOUCHDOWN, "take-off failed: thrust to zero, then disarm")
                return True
        if self.phase != Phase.MISSION:
            return False
        v = self.view
        v.error_m, v.mission = err, True
        trip = self.monitor.run(Stage.AFTER, v)
        if trip is not None:
            self._act(trip)
            return True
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
        u, latency = self._send(tick, np.zeros(3), thrust_n)
        if self.log is not None:
            sm = self.telemetry.mission_frame(tick.state, self.origin)
            self.log.row(self._row(tick, sm, self._last_ref, np.zeros(3), thrust_n, u, latency))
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
        if self.phase in _LANDING:
            return LAND
        return LAND if self.cfg.safe_action == "land" else HOLD

    def _aborted(self) -> None:
        self._flight_t1 = self._t_now
        self._set_phase(Phase.ABORT)

    def _released(self, code: ExitCode, reason: str) -> None:
        if self.phase in _ARMED:
            self._flight_t1 = self._t_now
        self._finish_now(code, reason)
