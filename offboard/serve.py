"""``offboard serve MISSION``: the companion daemon for real vehicles; ``offboard shadow MISSION``: the law
run on a live vehicle without ever commanding it.

    offboard serve MISSION [--connect URL] [--once] [--holdoff-s S] [--shadow] ...   (``--help`` lists all)

The pilot takes off in Position mode, flips the switch to OFFBOARD when the vehicle is steady and flips
back whenever they like; ``serve`` runs all along as a service (systemd: deploy/offboard-serve.service):

* it starts before the autopilot if it likes, waits for it as long as it takes, and survives an autopilot
  reboot (it asks for its streams again and waits for valid telemetry again);
* it **never arms, takes off or disarms** (the link refuses to send COMPONENT_ARM_DISARM from it);
* while the vehicle is armed in the air in another mode it runs the law in shadow, warmed up on the thrust
  PX4 applies (ATTITUDE_TARGET), and streams its setpoints, so that PX4 accepts the switch; PX4 ignores
  them outside OFFBOARD;
* when PX4 reports OFFBOARD it flies the mission from where the vehicle is (:mod:`offboard.programs.engaged`),
  with every safety check of ``offboard fly`` (:mod:`offboard.session.safety`); its safe action asks PX4 for
  Position when a pilot's sticks are present (SYS_STATUS RC_RECEIVER), Hold otherwise;
* when PX4 leaves OFFBOARD it stops commanding at once, says so and closes that engagement's log; after a
  hold-off (2 s) it streams the shadow again, ready for the next engagement; after an exit the pilot did
  not command (PX4's failsafe, its own safety action) it streams nothing until the pilot has chosen
  another mode, or the vehicle has landed and disarmed (:mod:`offboard.session.engagement`).

Logs: ``<log>/<time>-serve-<mission>/events.log`` (the service), ``engagement-NNN/`` per engagement
(flight.csv from ``pre_engage_log_s`` before the switch, events.log, summary.json), and with ``--shadow``
``shadow-NNN/`` per flight (what the law would have sent beside what PX4 did). Stdout: one line per event.
Exit: 0 on SIGTERM/SIGINT, or with ``--once`` when the engagement ended by a handback or the mission's end;
5 when it ended in a failsafe; 2 for a bad file; 4 for a port in use.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np

from .flightlog import EventLog, FlightLog, LogWriteError, SummaryAccumulator, unique_dir
from .link import HOLD, LAND, POSCTL, LandedState, LinkConfig, MavLink, PX4Mode, SigningConfig, Tick
from .mission import ON_END, Mission, MissionError, load
from .programs.engaged import EngagedMission, Leg
from .session.config import ExitCode, FlightResult, SessionConfig, StatusInfo
from .session.core import Session
from .session.engagement import Engagement, ServeState, Transition, VehicleView
from .session.guardian import GuardianLink
from .session.safety import Action, Stage, tilt_deg
from .session.truth import TruthRecorder

__all__ = ["SHADOW_CONTROLLERS", "ServeSession", "add_arguments", "main", "serve_main", "vehicle_view"]

#: the laws with a defined shadow warm-up (``shadow``): the L1 law and its nonadaptive form
SHADOW_CONTROLLERS = ("l1", "l1-paper", "backstepping")
#: checks that mean "we cannot see the vehicle" (our own stall, a link cut, telemetry gone): PX4's own
#: offboard-loss failsafe is in charge once it has left OFFBOARD; a mode is asked for only while it has not
_WATCHDOG = ("clock gap", "stale position", "telemetry silence", "heartbeat loss")
ATT_TARGET_FRESH_S = 0.5  # PX4's applied thrust must be this fresh to stream the shadow (ATTITUDE_TARGET)
EXT_STATE_FRESH_S = 1.5  # EXTENDED_SYS_STATE (the landed state) must be this fresh to count as in the air
CURRENT_MODE_FRESH_S = 5.0  # CURRENT_MODE this fresh: its intended mode is used (PX4 sends it at >= 2 Hz asked)
GUARDIAN_HOLD_PERIOD_S = 0.1  # while engaged, the guardian's position hold follows the estimate this often


def vehicle_view(st, now: float, t: float) -> VehicleView:
    """What the engagement machine reads, from the link's :class:`~offboard.link.VehicleStatus` at wall time
    ``now``: the mode flown (the newer of HEARTBEAT and CURRENT_MODE), the intended mode from CURRENT_MODE
    when it is fresh and agrees with that mode, in the air from a fresh EXTENDED_SYS_STATE. A heartbeat newer
    than the last CURRENT_MODE and showing another mode means the mode just changed: CURRENT_MODE's intended
    mode is then stale, and the heartbeat's own failsafe state (system_status CRITICAL) decides (seen on the
    emulator: the heartbeat showed the pilot's Position while the last CURRENT_MODE still said OFFBOARD)."""
    mode = st.mode
    intended = None
    if st.current_mode is not None and now - st.current_mode_rx < CURRENT_MODE_FRESH_S:
        if st.current_mode_rx > st.heartbeat_rx:
            mode, intended = st.current_mode, st.intended_mode
        elif st.current_mode == st.mode:
            intended = st.intended_mode
    in_air = st.landed_state == LandedState.IN_AIR and now - st.ext_state_rx < EXT_STATE_FRESH_S
    return VehicleView(armed=st.armed, in_air=in_air, mode=mode, failsafe=st.failsafe, intended=intended, t=t)


class ServeSession(Session):
    """The service (see the module docstring). ``run()`` returns when a signal stops it (exit 0), or with
    ``once`` when the first engagement has ended."""

    Phase = ServeState

    def __init__(self, mission: Mission, link_config: LinkConfig | None = None,
                 config: SessionConfig | None = None, log_root: str | Path | None = None,
                 on_event=None, on_status=None, meta: dict | None = None, once: bool = False,
                 shadow_only: bool = False) -> None:
        super().__init__(mission, link_config, config, None, on_event, on_status, meta)
        if self.controller_name not in SHADOW_CONTROLLERS:
            raise ValueError(f"offboard serve flies {', '.join(SHADOW_CONTROLLERS)} (their shadow warm-up is "
                             f"defined), not {self.controller_name!r}")
        self.once = bool(once)
        self.shadow_only = bool(shadow_only)
        self.machine = Engagement(self.cfg.holdoff_s)
        self.program = EngagedMission(mission, self.cfg.engage_join_s)
        name = f"{'shadow' if shadow_only else 'serve'}-{mission.name}"
        self.service_dir = unique_dir(Path(log_root), name) if log_root is not None else None
        self.service_log = EventLog(self.service_dir) if self.service_dir is not None else None
        self.engagement_results: list[dict] = []
        self._ready_since: float | None = None
        self._ready_wall: float | None = None
        self._why_not_ready = ""
        self._last_why_not_ready = ""
        self._valid = False  # the last tick's telemetry was usable
        self._shadow_origin: np.ndarray | None = None
        self._shadow_note = ""
        self._pre_rows: deque[list] = deque(maxlen=max(1, int(self.cfg.pre_engage_log_s * self.rate_hz * 1.5)))
        self._engaged_started = False
        self._engage_t0 = math.nan
        self._engage_wall0 = 0.0
        self._engage_n = 0
        self._switch: dict = {}
        self._end_request: PX4Mode | None = None
        self._exit_after_request = False
        self._shadow_flight = 0
        self._shadow_log: FlightLog | None = None
        self._last_state = None
        self._streamed = 0
        self._last_sp_shadow: tuple | None = None
        self._holdoff_noted = False
        self.guardian: GuardianLink | None = None
        self._guardian_hold_t = -math.inf  # vehicle time of the guardian's newest position hold

    # ---- events and logs ---------------------------------------------------------------------

    def _event(self, text: str) -> None:
        t = self._t_now if math.isfinite(self._t_now) else None
        if self.service_log is not None:
            self.service_log.event(text, t)
        if self.log is not None:
            self.log.event(text, t)
        if self.on_event is not None:
            self.on_event(text)

    def _close_logs(self) -> None:
        if self.log is not None:
            self.log.close()
            self.log = None
        if self._shadow_log is not None:
            self._shadow_log.close()
        if self.service_log is not None:
            self.service_log.close()

    def _finish_now(self, code: ExitCode, reason: str) -> FlightResult:
        if self.log is not None:  # an engagement still open (an internal error): close it with the reason
            self._end_engagement("stopped", reason, code)
        self._event(f"exit {int(code)} ({code.name}): {reason}")
        summary = self._service_summary(code, reason)
        self._result = FlightResult(code, reason, summary, str(self.service_dir) if self.service_dir else None)
        if self.service_log is not None:
            try:
                self.service_log.write_summary(summary)
            except OSError as e:
                if self.on_event is not None:
                    self.on_event(f"cannot write summary.json: {e}")
        self._finished = True
        return self._result

    def _service_summary(self, code: ExitCode, reason: str) -> dict:
        link = self.link
        return {"mission": self.mission.name, "vehicle": self.mission.vehicle.name, "controller": self.controller_name,
                "mode": "shadow" if self.shadow_only else "serve", "rate_hz": self.rate_hz,
                "rate_hz_requested": self.rate_requested, **self.meta, "exit_code": int(code),
                "exit_name": code.name, "reason": reason, "engagements": self.engagement_results,
                "setpoints_sent": link.stats.setpoints_sent if link is not None else 0,
                "commands_sent": link.stats.commands_sent if link is not None else 0,
                "stream_requests": dict(self.telemetry.results),
                "stream_rates_hz": self.telemetry.rates_summary() if link is not None and self.telemetry.plan else None,
                "log_dir": str(self.service_dir) if self.service_dir else None}

    # ---- main --------------------------------------------------------------------------------

    def _start_guardian(self, link: MavLink) -> None:
        """The guardian (offboard/session/guardian.py): stops the vehicle if this process dies or stalls while
        engaged. Not with signing (its frames would be pre-signed, hence stale) nor on links without an fd."""
        fd = link.raw_fd()
        if self.shadow_only or not self.cfg.guardian:
            return
        if fd is None or self.link_config.signing is not None:
            self._event("guardian: not available on this link (signing, or not UDP/serial): a dead or stalled serve "
                        "leaves PX4 its last setpoint for COM_OF_LOSS_T")
            return
        try:
            self.guardian = GuardianLink(fd, stall_s=self.cfg.guardian_stall_s, hold_s=self.cfg.guardian_hold_s)
        except OSError as e:
            self._event(f"guardian: cannot start ({e})")
            return
        addr = link.autopilot_address
        self.guardian.destination(f"{addr[0]}:{addr[1]}" if addr is not None else "")
        self.guardian.frames(link.hold_frames())
        self._guardian_hold_t = -math.inf
        self._event(f"guardian: pid {self.guardian.proc.pid}; if serve dies or stalls {self.cfg.guardian_stall_s:g} s "
                    f"while engaged it streams a position hold at PX4's newest estimate for "
                    f"{self.cfg.guardian_hold_s:g} s (PX4 brakes to a stop there), then PX4's own offboard-loss "
                    "failsafe follows")

    def _main(self, link: MavLink) -> None:
        link.forbid_arming = True  # serve never arms, takes off or disarms: the link refuses to
        what = "shadowing (never commanding)" if self.shadow_only else "serving"
        self._event(f"{what} mission {self.mission.name} on {self.link_config.url} (vehicle "
                    f"{self.mission.vehicle.name}, controller {self.controller_name} at {self.rate_hz:g} Hz; "
                    f"on_end {self.mission.on_end}; hold-off {self.cfg.holdoff_s:g} s)")
        self._start_wait()
        if not self._wait_heartbeat(link):
            return
        self._start_guardian(link)
        try:
            if not self._fit_link() or not self._streams():
                return
            self._loop()
        finally:
            if self.guardian is not None:
                self.guardian.quit()

    def _extra_streams(self, rate_hz: float, thin: bool) -> dict[str, float]:
        """PX4's applied thrust for the shadow's warm-up (ATTITUDE_TARGET) and the pilot's intended mode
        (CURRENT_MODE, on PX4 builds with the development dialect: PX4 sends it on every mode change and at
        2 Hz, whatever is asked); slower on a thin link."""
        if thin:
            return {"ATTITUDE_TARGET": min(rate_hz, 10.0), "CURRENT_MODE": 2.0}
        return {"ATTITUDE_TARGET": min(rate_hz, 50.0), "CURRENT_MODE": 10.0}

    def _streams(self) -> bool:
        self._transition(self.machine.lost("asking for the streams"))
        self.controller = None  # rebuilt for what PX4 delivers now
        if not self._request_streams(None):
            return False
        self._ready_since = None
        self._event("waiting for valid telemetry")
        return True

    def _interrupt_is_failure(self) -> bool:
        return False

    def _commanding(self) -> bool:
        return self.phase == ServeState.ENGAGED and not self._stop_commanding

    def _transition(self, tr: Transition | None) -> None:
        if tr is None:
            return
        self._set_phase(tr.new, tr.reason)
        if tr.new == ServeState.SHADOW:
            self._stop_commanding = False
            self._shadow_origin = None
        if tr.new == ServeState.LOCKOUT:
            self._event(f"LOCKOUT: {tr.reason}; streaming nothing until the pilot chooses another mode, or the "
                        "vehicle lands and disarms")
        if tr.new == ServeState.HOLDOFF:
            self._event(f"hold-off: streaming nothing for {self.cfg.holdoff_s:g} s")

    # ---- what PX4 says ------------------------------------------------------------------------

    def _view(self) -> VehicleView:
        return vehicle_view(self.link.status, time.perf_counter(), self._t_now if math.isfinite(self._t_now) else 0.0)

    def _ready(self) -> bool:
        """Whether the shadow can be streamed: valid telemetry, a controller, PX4's applied thrust known."""
        if not self._valid:
            self._shadow_note = f"telemetry not valid ({self._why_not_ready})"
            return False
        if self.controller is None:
            self._shadow_note = "controller not built yet"
            return False
        at = self.link.attitude_target
        if at is None or time.perf_counter() - at.rx > ATT_TARGET_FRESH_S:
            self._shadow_note = "no fresh ATTITUDE_TARGET (PX4's applied thrust) to warm the law up on"
            return False
        return True

    def _check_interrupts(self) -> None:
        n = self._interrupts
        if n <= self._interrupt_handled:
            return
        self._interrupt_handled = n
        if self.phase == ServeState.ENGAGED and not self._stop_commanding and n == 1:
            mode = self._safe_mode()
            self._event(f"signal while engaged: handing the vehicle to PX4 ({mode.name}), then exiting")
            self._exit_after_request = True
            self._abort(f"signal: stopping the service (PX4 -> {mode.name})", ExitCode.OK, failsafe=False, mode=mode)
            return
        self._finish_now(ExitCode.OK, "stopped by a signal" + (" (a second one)" if n > 1 else ""))

    def _check_status(self) -> None:
        link = self.link
        st = link.status
        g = self.guardian
        if g is not None and g.acted() and self.phase == ServeState.ENGAGED and not self._stop_commanding:
            # this process stalled (no control step for guardian_stall_s): the guardian is stopping the vehicle
            self._release(ExitCode.FAILSAFE, f"the guardian stopped the vehicle: serve made no control step for "
                          f"{self.cfg.guardian_stall_s:g} s (stalled?); stopped commanding")
            return
        if link.stats.reboots != self._reboots or link.stats.heartbeat_returns != self._hb_returns:
            rebooted = link.stats.reboots != self._reboots
            self._reboots, self._hb_returns = link.stats.reboots, link.stats.heartbeat_returns
            what = "the autopilot rebooted" if rebooted else \
                f"the autopilot's heartbeat came back after {link.last_silence_s:.1f} s of silence"
            if self.phase == ServeState.ENGAGED and not self._stop_commanding:
                self._release(ExitCode.FAILSAFE, f"in flight, {what}; stopped commanding")
            self._event(f"{what}: asking for the streams again, then waiting for valid telemetry")
            self._pending = None
            self._streams()
            return
        if self.phase == ServeState.WAIT:
            return
        if time.perf_counter() - st.heartbeat_rx > self.cfg.heartbeat_lost_s:
            if self.phase == ServeState.ENGAGED and not self._stop_commanding:
                trip = self.monitor.run(Stage.ALWAYS, self._fill_view(None))
                if trip is not None:
                    self._act(trip)
                return
            self._transition(self.machine.lost(f"no heartbeat for {time.perf_counter() - st.heartbeat_rx:.1f} s"))
            self._ready_since = None
            return
        v = self._view()
        if self.phase == ServeState.LOCKOUT:
            self._follow_request(v)
            if self._finished:
                return
        if self.phase == ServeState.ENGAGED and not self._stop_commanding:
            trip = self.monitor.run(Stage.ALWAYS, self._fill_view(None))
            if trip is not None:
                self._act(trip)
                return
        was = self.phase
        tr = self.machine.update(v, self._ready())
        if tr is None:
            if was == ServeState.HOLDOFF and v.offboard and not self._holdoff_noted:
                self._holdoff_noted = True
                self._event("PX4 entered OFFBOARD during the hold-off (on our last setpoint's proof of life): not "
                            "engaging; PX4 falls back after COM_OF_LOSS_T")
            return
        self._holdoff_noted = False
        if was == ServeState.ENGAGED:
            self._stop_commanding = True  # not one setpoint after the message that shows it
            outcome = "handback" if tr.new == ServeState.HOLDOFF else "failsafe" if tr.new == ServeState.LOCKOUT \
                else "disarmed"
            code = ExitCode.OK if outcome == "handback" else ExitCode.FAILSAFE
            if outcome == "handback":
                self._event(f"HANDBACK: {tr.reason}; stopped commanding")
            else:
                self._event(f"FAILSAFE: {tr.reason}; stopped commanding")
                self._failsafe = tr.reason
            self._transition(tr)
            self._end_engagement(outcome, tr.reason, code)
            return
        self._transition(tr)
        if tr.new == ServeState.ENGAGED:
            self._engaged_started = False

    def _follow_request(self, v: VehicleView) -> None:
        """After our own safe-mode request: PX4's answer, or PX4's own failsafe first."""
        pc = self._pending
        if pc is None:
            return
        if pc.done:
            self._event(f"DO_SET_MODE {self._abort_mode.name} -> {pc.result.name}; PX4 mode now {v.mode.name}")
            if not pc.result.accepted:
                self.machine.forget_request()  # it did not take effect: what PX4 flies is not our choice
            self._pending = None
        elif not v.offboard:
            # PX4 left OFFBOARD before answering (its own offboard-loss failsafe, or the pilot): the request is
            # moot; cancel it so that it does not land later and pass for the pilot's choice
            self.link.cancel_commands()
            self._event(f"PX4 left OFFBOARD by itself (now {v.mode.name}) before answering DO_SET_MODE "
                        f"{self._abort_mode.name}: request cancelled")
            self.machine.forget_request()
            self._pending = None
        if self._pending is None and self._exit_after_request:
            self._finish_now(ExitCode.OK, "stopped by a signal")

    def _on_silence(self) -> None:
        if self.phase == ServeState.ENGAGED and not self._stop_commanding:
            trip = self.monitor.run(Stage.SILENCE, self._fill_view(None))
            if trip is not None:
                self._act(trip)
        elif self.phase != ServeState.WAIT and time.perf_counter() - self._last_tick_rx > 1.0:
            self._valid = False
            self._why_not_ready = f"no attitude sample for {time.perf_counter() - self._last_tick_rx:.1f} s"

    def _check_deadlines(self) -> None:
        if self.phase == ServeState.WAIT:
            self._wait_status(self.telemetry.waiting_for(False, self._why_not_ready, self._last_why_not_ready,
                                                         self.cfg.preflight_good_s))

    # ---- per tick ----------------------------------------------------------------------------

    def _on_tick(self, tick: Tick) -> None:
        self.telemetry.observe(tick)
        why = self.telemetry.problem(tick, self.stale_limit, at_rest=False)
        self._valid = not why
        self._why_not_ready = why
        if why:
            self._last_why_not_ready = why
        else:
            self._last_state = tick.state
        phase = self.phase
        if phase == ServeState.WAIT:
            self._wait_tick(tick)
            return
        if self.controller is None and self._ready_wall is not None and time.perf_counter() - self._ready_wall > 1.5:
            self._build()
        if phase == ServeState.ENGAGED:
            if not self._stop_commanding:
                self._engaged_tick(tick)
            return
        if self.shadow_only:
            self._shadow_only_tick(tick)
            return
        st = self.link.status
        if phase == ServeState.SHADOW:
            if self._valid and self._ready():
                self._shadow_tick(tick, send=True)
        elif phase in (ServeState.HOLDOFF, ServeState.LOCKOUT) and st.armed and self._valid and self._ready():
            self._shadow_tick(tick, send=False)  # kept warm, nothing sent

    def _wait_tick(self, tick: Tick) -> None:
        if not self._valid:
            self._ready_since = None
            return
        if self._ready_since is None:
            self._ready_since = tick.t
        if tick.t - self._ready_since >= self.cfg.preflight_good_s:
            self._event(f"vehicle ready after {time.perf_counter() - self._wait_t0:.1f} s: telemetry valid "
                        f"({'armed' if self.link.status.armed else 'disarmed'}, {self.link.status.mode.name})")
            self.link.reset_rate_counters()
            self._ready_wall = time.perf_counter()
            self._transition(self.machine.connected())

    def _build(self) -> None:
        if not self._build_for_delivered_rate():
            return
        self._pre_rows = deque(maxlen=max(1, int(self.cfg.pre_engage_log_s * self.rate_hz * 1.5)))
        self._event(f"controller {self.controller_name} built for {self.rate_hz:g} Hz")

    def _rate_refused(self, reason: str) -> None:
        self._event(f"REFUSED: {reason}; never streaming")
        self._ready_wall = math.inf  # not rebuilt until the streams are asked for again
        if self.once:
            self._finish_now(ExitCode.REFUSED, reason)

    def _applied_thrust_n(self) -> float:
        at = self.link.attitude_target
        return self.thrust_model.to_newtons(at.thrust, self.hover_n)

    def _shadow_tick(self, tick: Tick, send: bool) -> tuple | None:
        s = tick.state
        if self._shadow_origin is None:
            self._shadow_origin = np.array(s.position, dtype=float)
        sm = self.telemetry.mission_frame(s, self._shadow_origin)
        applied = self._applied_thrust_n()
        sp = self.controller.shadow(sm, applied)
        if not sp.is_finite():
            return None
        rates = np.clip(sp.body_rates, -self.max_rate, self.max_rate)
        thrust_n = min(max(float(sp.thrust_n), self.thrust_min), self.thrust_max)
        u = self.thrust_model.to_normalized(thrust_n, self.hover_n)
        latency = 0.0
        if send:
            self._missed(tick)
            t_sent = self.link.send_rates_thrust(rates, u)
            latency = t_sent - tick.rx
            self._streamed += 1
        self._last_sp_shadow = (rates, thrust_n, u, applied)
        sigma, zt = self._diagnostics()
        # the ring's rows hold the link frame's positions (the shadow's origin moves between flights and
        # hold-offs); an engagement's log shifts them into its own frame
        row = self._row(tick, sm, None, rates, thrust_n, u, latency, sigma, zt, None,
                        log_origin=-self._shadow_origin, px4=self.link.attitude_target)
        self._pre_rows.append(row)
        return rates, thrust_n, u, row

    # ---- shadow (never commanding) -------------------------------------------------------------

    def _shadow_only_tick(self, tick: Tick) -> None:
        st = self.link.status
        flying = st.armed and st.landed_state == LandedState.IN_AIR
        if not flying:
            if self._shadow_log is not None:
                self._event(f"shadow flight {self._shadow_flight} ended ({'disarmed' if not st.armed else 'landed'})")
                self._shadow_log.close()
                self._shadow_log = None
                self._shadow_origin = None
                self.controller = self.mission.build_controller(self.controller_name, self.rate_hz) \
                    if self.controller is not None else None
            return
        if not (self._valid and self._ready()):
            return
        if self._shadow_log is None and self.service_dir is not None:
            self._shadow_flight += 1
            try:
                self._shadow_log = FlightLog(self.service_dir, directory=self.service_dir /
                                             f"shadow-{self._shadow_flight:03d}")
            except LogWriteError as e:
                self._event(f"cannot write the shadow log: {e}")
                return
            self._event(f"shadow flight {self._shadow_flight}: logging what the law would send beside what PX4 "
                        f"does (PX4 in {st.mode.name})")
        out = self._shadow_tick(tick, send=False)
        if out is not None and self._shadow_log is not None:
            self._shadow_log.row(out[3])

    # ---- engaged -----------------------------------------------------------------------------

    def _start_engagement(self, tick: Tick) -> bool:
        self._engage_n = self.machine.engagements
        s = tick.state
        self.origin = np.array(s.position, dtype=float)
        self.home = self.origin.copy()
        self._engage_t0 = tick.t
        self._engage_wall0 = time.perf_counter()
        self._guardian_hold_t = -math.inf  # the guardian's hold follows this engagement from its first step
        nom = self.mission.vehicle.nominal
        self.acc = SummaryAccumulator(gravity=nom.gravity, mass_hat_kg=nom.mass_kg,
                                      adaptive=self.controller_name in ("l1", "l1-paper"))
        last_truth = self.truth.last
        self.truth = TruthRecorder(self.link_config.truth, self._event)
        self.truth.last = last_truth  # the newest sample before the switch: the engagement's truth frame
        self.truth.set_home(0.0, "engagement point")
        self.monitor.reset()
        self._failsafe = None
        self._end_request = None
        self._src_counts = {"new": 0, "predicted": 0, "held": 0}
        self.phase_times = {}
        if self.service_dir is not None:
            try:
                self.log = FlightLog(self.service_dir, directory=self.service_dir / f"engagement-{self._engage_n:03d}")
                o = self.origin
                for row in self._pre_rows:  # the shadow before the switch, in this engagement's frame
                    if row[5] is not None:
                        row = list(row)
                        row[5], row[6], row[7] = row[5] - o[0], row[6] - o[1], row[7] - o[2]
                    self.log.row(row)
            except LogWriteError as e:
                self._event(f"engagement {self._engage_n}: cannot write its log ({e})")
                self.log = None
                self._abort(f"flight log cannot be written ({e})")
                return False
        sm = self.telemetry.mission_frame(s, self.origin)
        self.program.start(tick.t, sm.velocity)
        at = self.link.attitude_target
        prev = self._last_sp_shadow
        self._switch = {"t": tick.t, "position_ned": self.origin.tolist(), "velocity_mps": sm.velocity.tolist(),
                        "tilt_deg": tilt_deg(s), "px4_thrust_norm": at.thrust if at is not None else None,
                        "shadow_thrust_norm": prev[2] if prev is not None else None,
                        "max_move_m_2s": 0.0, "max_tilt_deg_2s": tilt_deg(s)}
        self._event(f"ENGAGED {self._engage_n}: flying {self.mission.name} from the engagement point "
                    f"{np.round(self.origin, 2).tolist()} m NED (moving {np.linalg.norm(sm.velocity):.2f} m/s, tilt "
                    f"{tilt_deg(s):.1f} deg, PX4 thrust {self._switch['px4_thrust_norm']}); log "
                    f"{self.log.directory if self.log is not None else '-'}")
        self._engaged_started = True
        return True

    def _engaged_tick(self, tick: Tick) -> None:
        if not self._engaged_started:
            if tick.state is None or not tick.state.is_finite():
                self._act_watchdog("no valid state at the switch")
                return
            if not self._start_engagement(tick):
                return
        self._missed(tick)
        v = self._fill_view(tick)
        trip = self.monitor.run(Stage.TICK, v) or self.monitor.run(Stage.ENVELOPE, v)
        if trip is not None:
            self._act(trip)
            return
        s = tick.state
        t = tick.t
        leg = self.program.leg(t)
        ref = self.program.reference(t)
        sm = self.telemetry.mission_frame(s, self.origin)
        out = self._law_setpoint(sm, ref)
        if out is None:
            return
        rates, thrust_n = out
        u, latency = self._send(tick, rates, thrust_n)
        if self.guardian is not None:
            self.guardian.engaged_step()
            # PX4's frame (the link's, not the mission's); a non-finite estimate keeps the last hold (the NaN
            # check trips before this anyway)
            if t - self._guardian_hold_t >= GUARDIAN_HOLD_PERIOD_S and bool(np.all(np.isfinite(s.position))):
                self._guardian_hold_t = t
                self.guardian.frames(self.link.hold_frames(s.position), replace=True)
        if t - self._engage_t0 <= 1e-9:
            self._switch["first_thrust_norm"] = u
        self._last_sp_engaged = (rates, thrust_n)
        self._last_ref = ref
        err_vec = sm.position - ref.position
        err = float(np.linalg.norm(err_vec))
        self._last_err = err
        if t - self._engage_t0 <= 2.0:
            self._switch["max_move_m_2s"] = max(self._switch["max_move_m_2s"], float(np.linalg.norm(sm.position)))
            self._switch["max_tilt_deg_2s"] = max(self._switch["max_tilt_deg_2s"], tilt_deg(s))
        v.error_m, v.mission = err, leg == Leg.MISSION
        trip = self.monitor.run(Stage.AFTER, v)
        if trip is not None:
            self._act(trip)
            return
        sigma, zt = self._diagnostics()
        self._count_source(tick)
        tm = self.program.t_mission(t)
        if leg == Leg.MISSION and tm is not None:
            qx, qy = float(s.attitude[1]), float(s.attitude[2])
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy)))))
            if self.acc.mission_step(tm, err_vec, thrust_n, u, rates, sigma, zt, tilt) and self.link_config.truth:
                self.truth.add_reference(t, ref.position)
        if self.log is not None:
            self.log.row(self._row(tick, sm, ref, rates, thrust_n, u, latency, sigma, zt, err,
                                   px4=self.link.attitude_target))
        if leg == Leg.END and not self.program.end_announced:
            self.program.end_announced = True
            self._mission_end()

    def _t_mission(self, tick: Tick) -> float | None:
        if self.phase == ServeState.ENGAGED and self._engaged_started:
            return self.program.t_mission(tick.t)
        return None

    def _mission_end(self) -> None:
        on_end = self.mission.on_end
        if on_end == "hold":
            self._event(f"mission {self.mission.name} done: holding its last point until the pilot switches away")
            return
        mode = HOLD if on_end == "px4_hold" else LAND
        self._end_request = mode
        self._event(f"mission {self.mission.name} done: asking PX4 for {mode.name} (on_end {on_end}); holding the "
                    "last point until PX4 leaves OFFBOARD")
        self.link.set_mode_async(mode)

    def _end_engagement(self, outcome: str, reason: str, code: ExitCode) -> None:
        """Close the engagement's log with its summary; remember its result; --once ends the service."""
        if self._engage_n == 0 or self.log is None and not self._engaged_started:
            return
        summary = Session._summary(self, code, reason)
        summary.update({"engagement": self._engage_n, "outcome": outcome,
                        "engaged_s": (self._t_now - self._engage_t0) if math.isfinite(self._engage_t0) else None,
                        "on_end": self.mission.on_end, "switch": dict(self._switch),
                        "completed": self.program.leg(self._t_now) == Leg.END if self._engaged_started else False})
        if self.log is not None:
            try:
                self.log.write_summary(summary)
            except OSError as e:
                self._event(f"cannot write the engagement's summary.json: {e}")
            self._event(f"engagement {self._engage_n} ended ({outcome}): RMS "
                        f"{_cm(summary.get('rms_position_error_m'))}, max {_cm(summary.get('max_position_error_m'))}; "
                        f"log {self.log.directory}")
            self.log.close()
            self.log = None
        self.engagement_results.append({k: summary.get(k) for k in (
            "engagement", "outcome", "reason", "engaged_s", "completed", "rms_position_error_m",
            "max_position_error_m", "max_tilt_deg_after_takeoff", "failsafe", "log_dir", "switch")})
        self._engaged_started = False
        self.origin = self.home = None
        if self.guardian is not None:
            self.guardian.idle()
        if self.once and not self._exit_after_request:
            self._finish_now(ExitCode.OK if outcome == "handback" else ExitCode.FAILSAFE,
                             f"--once: engagement {self._engage_n} ended ({outcome}: {reason})")

    # ---- stopping ----------------------------------------------------------------------------

    def _safe_mode(self) -> PX4Mode:
        if self.link is not None and self.link.status.rc_present:
            return POSCTL  # a pilot's sticks are there: Position mode, the pilot's own
        return LAND if self.cfg.safe_action == "land" else HOLD

    def _act(self, trip) -> None:
        if trip.check in _WATCHDOG:
            self._act_watchdog(trip.reason)
        elif trip.action == Action.RELEASE:
            self._release(ExitCode.FAILSAFE, trip.reason)
        elif trip.action == Action.LAND:
            self._abort(trip.reason, mode=LAND)
        else:
            self._abort(trip.reason)

    def _act_watchdog(self, reason: str) -> None:
        """We cannot see the vehicle (our stall, the link, its telemetry). With the guardian: it streams a
        position hold (PX4 brakes to a stop instead of flying our last body rates), then PX4's own
        offboard-loss failsafe follows with the user's intended mode still OFFBOARD, so that the pilot's next
        choice is seen. Without it: while PX4 still reports OFFBOARD the safe mode is asked for; once it has
        left OFFBOARD its own failsafe is in charge and nothing is asked (a late request would pass for the
        pilot's choice)."""
        if self.guardian is not None and self.guardian.alive:
            self.guardian.stop_vehicle()
            self._release(ExitCode.FAILSAFE, f"{reason}; the guardian stops the vehicle, then PX4's offboard-loss "
                          "failsafe follows")
        elif self._view().offboard:
            self._abort(reason)
        else:
            self._release(ExitCode.FAILSAFE, f"{reason} (PX4 already out of OFFBOARD: its failsafe is in charge)")

    def _aborted(self) -> None:
        self._transition(self.machine.lockout(self._abort_reason, requested=self._abort_mode))
        self._end_engagement("failsafe" if self._abort_code != ExitCode.OK else "stopped", self._abort_reason,
                             self._abort_code)

    def _released(self, code: ExitCode, reason: str) -> None:
        st = self.link.status
        if st.armed:
            self._transition(self.machine.lockout(reason, None))
        else:
            self._transition(self.machine.to(ServeState.STANDBY, reason))
        self._end_engagement("failsafe", reason, code)

    def _on_log_failure(self) -> None:
        if self.phase == ServeState.ENGAGED and not self._stop_commanding:
            self._abort(f"flight log write failed ({self.log.failed})")

    def _on_internal_error(self, e: Exception) -> None:
        if self._commanding():
            self._abort(f"internal error: {e!r}")
        elif self.phase == ServeState.SHADOW:
            self._transition(self.machine.lockout(f"internal error in the shadow: {e!r}"))

    def _maybe_status(self) -> None:
        if self.on_status is None:
            return
        now = time.perf_counter()
        if now < self._status_next:
            return
        self._status_next = now + self.cfg.status_period_s
        st = self.link.status
        self.on_status(StatusInfo(self.phase.value, st.mode.name if st.heartbeats else "-", st.armed, self._t_now,
                                  self._last_err if self.phase == ServeState.ENGAGED else None,
                                  self._achieved_rate(), self.link.stats.setpoints_sent))


def _cm(x) -> str:
    return f"{x * 100:.1f} cm" if isinstance(x, float) else "-"


# --------------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser, shadow: bool = False) -> None:
    from .fly import DEFAULT_URL

    p.add_argument("mission", help="mission YAML file (or a name in missions/)")
    p.add_argument("--connect", metavar="URL", default=DEFAULT_URL,
                   help=f"the autopilot's pymavlink URL (default {DEFAULT_URL}: PX4 SITL's onboard link; on a "
                        "companion: /dev/ttyAMA0:921600 for TELEM2)")
    p.add_argument("--vehicle", metavar="NAME|FILE", help="nominal airframe the controller believes (default: the "
                   "mission's)")
    p.add_argument("--rate", type=float, metavar="HZ", help="control rate (default: the mission's)")
    p.add_argument("--controller", choices=SHADOW_CONTROLLERS, help="default: the mission's")
    p.add_argument("--log", metavar="DIR", default="logs", help="root of the log directories (default ./logs)")
    p.add_argument("--summary", metavar="FILE.json", help="also write the service's summary JSON here at exit")
    p.add_argument("--stale-ms", type=float, metavar="MS",
                   help="telemetry watchdog limit while engaged (default: max(100 ms, 5 control periods))")
    p.add_argument("--wait-s", type=float, metavar="S", help="bound the wait for the autopilot's heartbeat (default: "
                   "none, a service waits as long as it takes)")
    p.add_argument("--heartbeat-lost-s", type=float, default=3.5, metavar="S",
                   help="engaged, no autopilot heartbeat (1 Hz) for S seconds: the safe action (default 3.5)")
    p.add_argument("--sysid", type=int, default=0, help="autopilot system id (default: first heard)")
    p.add_argument("--position-mode", choices=("predict", "hold"), default="predict",
                   help="between position samples: predict from the IMU (default) or hold")
    p.add_argument("--odometry", action="store_true", help="take position/velocity from ODOMETRY")
    p.add_argument("--truth", action="store_true", help="ask PX4 SIH for its ground truth (HIL_STATE_QUATERNION)")
    p.add_argument("--rt-priority", type=int, metavar="N", help="SCHED_FIFO priority N for the control loop")
    p.add_argument("--override-design", action="store_true",
                   help="fly even when the design check (offboard design) refuses the mission at the delivered rate")
    sk = p.add_mutually_exclusive_group()
    sk.add_argument("--signing-key", metavar="HEX|PASSPHRASE", help="MAVLink 2 signing key (see offboard fly)")
    sk.add_argument("--signing-key-file", metavar="FILE", help="the signing key from a file")
    p.add_argument("--quiet", action="store_true", help="no status lines (events only)")
    if not shadow:
        p.add_argument("--on-end", choices=ON_END, help="when the engaged trajectory has ended: hold its last point "
                       "until the pilot switches away, ask PX4 for Hold, or for Land (default: the mission's on_end)")
        p.add_argument("--once", action="store_true", help="exit when the first engagement has ended")
        p.add_argument("--holdoff-s", type=float, default=2.0, metavar="S",
                       help="after a handback, stream nothing for S seconds (default 2: a bounced switch does not "
                            "re-engage)")
        p.add_argument("--safe-action", choices=("hold", "land"), default="hold",
                       help="the safe action without a pilot's sticks (with them: Position)")
        p.add_argument("--shadow", action="store_true", help="never command: the same as offboard shadow")
        p.add_argument("--no-guardian", action="store_true",
                       help="no guardian process (by default it stops the vehicle with a position hold if "
                            "serve dies or stalls while engaged, instead of PX4 flying the last body rates for "
                            "COM_OF_LOSS_T)")
        p.add_argument("--guardian-stall-s", type=float, default=0.4, metavar="S",
                       help="the guardian acts after S seconds without a control step while engaged (default 0.4)")


class _Lines:
    """Events on stdout, one line each (journald adds the time); status lines every 5 s unless quiet."""

    def __init__(self, quiet: bool, prefix: str) -> None:
        self.quiet = quiet
        self.prefix = prefix
        self._next = 0.0

    def event(self, text: str) -> None:
        sys.stdout.write(f"{self.prefix}{text}\n")
        sys.stdout.flush()

    def status(self, s: StatusInfo) -> None:
        if self.quiet:
            return
        now = time.perf_counter()
        if now < self._next:
            return
        self._next = now + 5.0
        err = f" err {s.error_m * 100:.1f} cm" if s.error_m is not None else ""
        self.event(f"status: {s.phase}, PX4 {s.mode} {'armed' if s.armed else 'disarmed'}{err}, "
                   f"{s.setpoints} setpoints sent")


def serve_main(args: argparse.Namespace, shadow: bool = False) -> int:
    shadow = shadow or bool(getattr(args, "shadow", False))
    prog = "offboard shadow" if shadow else "offboard serve"
    out = _Lines(args.quiet, "")
    try:
        mission = load(args.mission, vehicle=args.vehicle)
    except MissionError as e:
        out.event(f"{prog}: refused: {e}")
        return int(ExitCode.BAD_MISSION)
    if getattr(args, "on_end", None):
        mission = replace(mission, on_end=args.on_end)
    controller = args.controller or mission.controller
    if controller not in SHADOW_CONTROLLERS:
        out.event(f"{prog}: refused: controller {controller!r}: serve flies {', '.join(SHADOW_CONTROLLERS)} (their "
                  "shadow warm-up before the switch is defined); use --controller")
        return int(ExitCode.BAD_MISSION)
    if args.rate is not None and not (1.0 <= args.rate <= 2000.0):
        out.event(f"{prog}: refused: --rate: expected 1..2000 Hz, got {args.rate:g}")
        return int(ExitCode.BAD_MISSION)
    signing = None
    if args.signing_key or args.signing_key_file:
        try:
            signing = (SigningConfig.from_text(args.signing_key) if args.signing_key else
                       SigningConfig.from_file(args.signing_key_file))
        except (OSError, ValueError) as e:
            out.event(f"{prog}: refused: signing key: {e}")
            return int(ExitCode.BAD_MISSION)
    from .fly import design_check

    rate = float(args.rate or mission.rate_hz)
    reasons = design_check(mission, "none", rate, controller, None)
    if reasons and not args.override_design:
        for r in reasons:
            out.event(f"{prog}: refused by the design check: {r}")
        out.event("(offboard design MISSION shows the figures; --override-design flies anyway)")
        return int(ExitCode.BAD_MISSION)

    def rate_check(delivered_hz: float) -> str | None:
        if args.override_design:
            return None
        why = design_check(mission, "none", delivered_hz, controller, None)
        return "; ".join(why) if why else None

    try:
        cfg = SessionConfig(rate_hz=args.rate, controller=args.controller,
                            safe_action=getattr(args, "safe_action", "hold"),
                            stale_limit_s=args.stale_ms / 1e3 if args.stale_ms else None, wait_s=args.wait_s,
                            heartbeat_lost_s=args.heartbeat_lost_s,
                            rate_check=rate_check, rt_priority=args.rt_priority,
                            holdoff_s=getattr(args, "holdoff_s", 2.0),
                            guardian=not getattr(args, "no_guardian", False),
                            guardian_stall_s=getattr(args, "guardian_stall_s", 0.4))
        link_cfg = LinkConfig(url=args.connect, target_system=args.sysid, signing=signing,
                              position_source="odometry" if args.odometry else "local_position_ned",
                              position_mode=args.position_mode, truth=args.truth)
        session = ServeSession(mission, link_cfg, cfg, log_root=args.log, on_event=out.event, on_status=out.status,
                               meta={"connect": args.connect}, once=getattr(args, "once", False), shadow_only=shadow)
    except (ValueError, OSError) as e:
        out.event(f"{prog}: refused: {e}")
        return int(ExitCode.BAD_MISSION)
    res = session.run()
    if args.summary:
        try:
            Path(args.summary).parent.mkdir(parents=True, exist_ok=True)
            Path(args.summary).write_text(json.dumps(res.summary, indent=2, default=str) + "\n")
        except OSError as e:
            out.event(f"cannot write {args.summary}: {e}")
    return int(res.exit_code)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="offboard serve", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    return serve_main(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
