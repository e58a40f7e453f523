"""The loop every flight program runs on: the link polled once per attitude sample, the checks of the
safety monitor, the law's setpoint out, events and the log; the program decides the rest.

:class:`Session` is the base of ``offboard fly``'s self-armed flight (:class:`offboard.fly.FlySession`)
and of ``offboard serve``'s service (:class:`offboard.serve.ServeSession`). It owns:

* the :class:`~offboard.session.telemetry.Telemetry` (link, streams, velocity observer, mission frame);
* the :class:`~offboard.session.safety.SafetyMonitor` (a list of checks, each with its action);
* the controller, built for the rate PX4 actually delivers (:meth:`Session._build_for_delivered_rate`),
  and the law's step with its clamps (:meth:`Session._law_setpoint`) and its bookkeeping;
* events (one line each: the console, ``events.log``), phases, the status line, the summary;
* stopping: :meth:`Session._abort` stops commanding now and asks PX4 for a mode; :meth:`Session._release`
  stops commanding and asks for nothing (PX4 or the pilot is in charge);
* SIGINT/SIGTERM (:meth:`Session.request_stop`), SCHED_FIFO when asked.

A subclass implements :meth:`Session._main` (after the link is open) and the per-loop hooks
(:meth:`Session._on_tick`, :meth:`Session._on_silence`, :meth:`Session._check_status`,
:meth:`Session._check_interrupts`, :meth:`Session._check_deadlines`).

The daemon never sends a setpoint computed from stale or non-finite data: the ``TICK`` checks run on
each sample before the law does, and a controller output that is not finite is never sent.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict
from enum import StrEnum

import numpy as np

from ..control.types import RateThrustSetpoint, Reference, VehicleState
from ..flightlog import FlightLog, SummaryAccumulator
from ..link import HOLD, LinkBusyError, LinkConfig, LinkError, MavLink, PendingCommand, PX4Mode, Tick, result_name
from ..mission import Mission
from .bandwidth import (
    PX4_KEPT_STREAMS,
    THIN_LINK_OFF,
    THIN_STATUSTEXT_HZ,
    max_rate_for_link,
    px4_serial_budget_bytes_s,
    serial_link,
    stream_bytes_per_s,
)
from .config import ExitCode, FlightResult, SessionConfig, StatusInfo
from .safety import Action, SafetyMonitor, SafetyView, Trip, standard_checks
from .telemetry import Telemetry, rate_or_none
from .truth import TruthRecorder

__all__ = ["Session"]

_DELIVERED = ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "HIGHRES_IMU", "EXTENDED_SYS_STATE",
              "HIL_STATE_QUATERNION", "ATTITUDE_TARGET", "CURRENT_MODE")


class Session:
    """One program's session on one vehicle. ``run()`` returns a :class:`FlightResult`; it never raises
    for flight problems (they become exit codes), only for programming errors.

    Args:
        mission: the loaded mission (with the vehicle model).
        link_config: how to reach the autopilot.
        config: session knobs.
        log: where to write the log (None: no files).
        on_event: called with each event line (for the console).
        on_status: called with a :class:`StatusInfo` every ``status_period_s`` (wall clock).
        meta: extra keys for the summary (scenario, URL...).
    """

    #: the subclass's phase enum; the first member is the phase a session starts in
    Phase: type[StrEnum]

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
        self.acc = SummaryAccumulator(gravity=nom.gravity, mass_hat_kg=nom.mass_kg)
        self.telemetry = Telemetry(self.link_config, mission.vehicle.velocity_observer, self._on_statustext)
        self.monitor = SafetyMonitor(standard_checks(mission.limits, self.stale_limit, self.cfg.heartbeat_lost_s),
                                     on_warn=self._on_warn)
        self.view = SafetyView()
        self.truth = TruthRecorder(self.link_config.truth, self._event)
        self.controller = None
        self.link: MavLink | None = None
        self.phase = next(iter(self.Phase))
        self.phase_t0 = math.nan  # vehicle time the phase began
        self.phase_wall0 = time.perf_counter()
        self.phase_times: dict[str, float] = {}
        self._interrupts = 0
        self._interrupt_handled = 0
        self._stop_commanding = False
        self._finished = False
        self._result: FlightResult | None = None
        self._failsafe: str | None = None
        self._pending: PendingCommand | None = None
        self._hb_seq_mark = 0
        self._last_tick_rx = -math.inf
        self.home: np.ndarray | None = None  # the flight's reference point, link frame (geofence around it)
        self.origin: np.ndarray | None = None  # the mission frame's origin, link frame
        self._last_ref: Reference | None = None
        self._last_sp = RateThrustSetpoint(np.zeros(3), 0.0)
        self._status_next = 0.0
        self._rate_window: deque[float] = deque(maxlen=256)
        self._last_err: float | None = None
        self._old_handlers: dict[int, object] = {}
        self._t_now = math.nan
        self._abort_code = ExitCode.FAILSAFE
        self._abort_reason = ""
        self._abort_mode = HOLD
        self._abort_resends = 0  # safe-mode requests sent again after a timeout (at most 2)
        self._reboots = 0  # autopilot reboots handled (link.stats.reboots)
        self._hb_returns = 0  # heartbeats back after a silence handled (link.stats.heartbeat_returns)
        self._wait_t0 = time.perf_counter()
        self._wait_deadline = math.inf
        self._wait_next_status = math.inf
        self._src_counts = {"new": 0, "predicted": 0, "held": 0}

    # ---- public ------------------------------------------------------------------------------

    def request_stop(self) -> None:
        """What SIGINT/SIGTERM do (the program decides what that means). Thread-safe."""
        self._interrupts += 1

    def run(self) -> FlightResult:
        self._install_signals()
        restore_sched = self._set_priority()
        try:
            try:
                link = self.telemetry.open()
            except LinkBusyError as e:  # another daemon listens there: never share a vehicle's link
                return self._finish_now(ExitCode.REFUSED, str(e))
            except LinkError as e:
                return self._finish_now(ExitCode.NO_VEHICLE, str(e))
            self.link = link
            link.predict_max_s = self.stale_limit
            try:
                self._main(link)
            except Exception as e:  # outside the flight loop (connect, stream requests): nothing commanded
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
            self._close_logs()

    # ---- what a program implements -------------------------------------------------------------

    def _main(self, link: MavLink) -> None:  # pragma: no cover - every program implements it
        raise NotImplementedError

    def _on_tick(self, tick: Tick) -> None:  # pragma: no cover
        raise NotImplementedError

    def _on_silence(self) -> None:
        """No tick within the poll timeout."""

    def _check_status(self) -> None:
        """Mode and armed changes from the heartbeat; heartbeat loss."""

    def _check_interrupts(self) -> None:
        """A signal arrived (``self._interrupts`` grew)."""

    def _check_deadlines(self) -> None:
        """Bounded waits (wall clock)."""

    def _commanding(self) -> bool:
        """Whether setpoints computed by the law are being flown now (the watchdog's poll timeout)."""
        return False

    def _close_logs(self) -> None:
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

    def _on_warn(self, trip: Trip) -> None:
        self._event(f"WARNING: {trip.reason}")

    def _set_phase(self, phase: StrEnum, note: str = "") -> None:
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

    def _last_px4_text(self) -> str:
        if self.link is not None and self.link.statustext:
            return f" (PX4: {self.link.statustext[-1][1]})"
        return ""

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
            "failsafe": self._failsafe,
            "exit_code": int(code),
            "exit_name": code.name,
            "reason": reason,
            "setpoints_sent": link.stats.setpoints_sent if link is not None else 0,
            "stale_limit_s": self.stale_limit,
            "phase_times_s": dict(self.phase_times),
            "home_ned": self.home.tolist() if self.home is not None else None,
            "origin_ned": self.origin.tolist() if self.origin is not None else None,
            "log_dir": str(self.log.directory) if self.log is not None else None,
        })
        s["position_mode"] = self.link_config.position_mode
        s["pos_source_counts"] = dict(self._src_counts)  # closed-loop steps
        s.update(self.telemetry.observer_summary())
        rates = self._stream_rates()
        s["stream_rates_hz"] = rates
        s["stream_requests"] = dict(self.telemetry.results)  # SET_MESSAGE_INTERVAL result per stream
        s.update(self.truth.summary())
        if link is not None:
            s["link"] = asdict(link.stats)
            s["delivered_rates_hz"] = {k: rate_or_none(link.delivered_rate_hz(k)) for k in _DELIVERED
                                       if math.isfinite(link.delivered_rate_hz(k))}
        return s

    def _stream_rates(self) -> dict | None:
        if self.link is not None and self.telemetry.plan:
            return self.telemetry.rates_summary()
        return None

    # ---- the wait for the autopilot ------------------------------------------------------------

    def _wait_heartbeat(self, link: MavLink) -> bool:
        """The autopilot's heartbeat (a signal or the wait's bound ends it: the session finishes). Then it
        must be PX4. True when the session may go on."""
        cfg = self.cfg
        while link.status.heartbeats == 0:  # link.wait_heartbeat, but a signal ends the wait
            if self._interrupts:
                self._finish_now(ExitCode.INTERRUPTED if self._interrupt_is_failure() else ExitCode.OK,
                                 "interrupted while waiting for the autopilot's heartbeat; nothing flown")
                return False
            if time.perf_counter() > self._wait_deadline:
                self._finish_now(ExitCode.NO_VEHICLE, f"no autopilot heartbeat on {self.link_config.url} within "
                                 f"{cfg.wait_s:g} s (--wait-s)")
                return False
            self._wait_status(f"the autopilot's heartbeat on {self.link_config.url}")
            link.poll(0.05)
        st = link.status
        sysid, compid = link.target
        self._event(f"autopilot {sysid}/{compid}: autopilot type {st.autopilot}, vehicle type {st.mav_type}, "
                    f"mode {st.mode.name}, {'armed' if st.armed else 'disarmed'}")
        if not st.is_px4:
            self._finish_now(ExitCode.REFUSED, f"autopilot type {st.autopilot} is not PX4 (MAV_AUTOPILOT_PX4 = 12)")
            return False
        return True

    def _interrupt_is_failure(self) -> bool:
        """Whether a signal ends the session with exit 6 (fly) or 0 (a service's normal stop)."""
        return True

    def _start_wait(self) -> None:
        cfg = self.cfg
        self._wait_t0 = time.perf_counter()
        self._wait_deadline = self._wait_t0 + cfg.wait_s if cfg.wait_s is not None else math.inf
        self._wait_next_status = self._wait_t0 + cfg.wait_status_period_s

    def _wait_status(self, what: str) -> None:
        """Every ``wait_status_period_s`` of the wait: what it waits for and for how long so far."""
        now = time.perf_counter()
        if now < self._wait_next_status:
            return
        self._wait_next_status = now + self.cfg.wait_status_period_s
        bound = f" of {self.cfg.wait_s:g} s (--wait-s)" if self.cfg.wait_s is not None else ""
        self._event(f"waiting for {what}: {now - self._wait_t0:.1f} s so far{bound}")

    def _extra_streams(self, rate_hz: float, thin: bool) -> dict[str, float]:
        """Streams a program asks for on top of the link's plan (serve: ATTITUDE_TARGET, CURRENT_MODE)."""
        return {}

    def _fit_link(self) -> bool:
        """A serial link carries so many bytes per second: the control rate is cut to what it carries (and
        the design check asked whether the mission may fly there), saying why. On a link too thin for the
        asked rate, the plan is thinned (no IMU, slow extras) and PX4's default streams the daemon does not
        read are turned off. False when even that does not fit, or the design check refuses the rate (the
        session is finished)."""
        ser = serial_link(self.link_config.url, self.link_config.baud)
        if ser is None:
            return True
        dev, baud, given = ser
        budget = px4_serial_budget_bytes_s(baud)
        def plan(r: float) -> dict[str, float]:
            kept = dict(PX4_KEPT_STREAMS)  # PX4 sends them (or counts them) whatever is asked
            if self.link.thin:
                kept["STATUSTEXT"] = THIN_STATUSTEXT_HZ
            return {**self.telemetry.stream_plan(r, self._extra_streams(r, self.link.thin)), **kept}

        asked = self.rate_hz
        full = plan(asked)  # the plan at the asked rate before the link is known thin
        # PX4 counts every stream of the link against its budget, the ones nobody reads too: turn those off
        keep = set(full) | set(plan(1.0))
        for name in THIN_LINK_OFF:
            if name in keep or self._interrupts:
                continue
            res = self.telemetry.request_stream_off(name)
            self._event(f"SET_MESSAGE_INTERVAL {name} off -> {res} (a serial link: PX4's budget is for the daemon's "
                        "streams)")
        need = stream_bytes_per_s(full)
        if need <= budget:
            return True
        self.link.thin = True
        for name in sorted(set(full) - set(plan(asked))):  # what the thin plan leaves out (the IMU): off too
            res = self.telemetry.request_stream_off(name)
            self._event(f"SET_MESSAGE_INTERVAL {name} off -> {res} (a thin link)")
        res = self.telemetry.request_stream("STATUSTEXT", THIN_STATUSTEXT_HZ, None)
        self._event(f"SET_MESSAGE_INTERVAL STATUSTEXT {THIN_STATUSTEXT_HZ:g} Hz -> {res} (a thin link: PX4 counts its "
                    "20 Hz of 66 B against the budget)")
        cap = max_rate_for_link(baud, plan, budget_bytes_s=budget, max_rate_hz=int(asked))
        why = (f"the {baud}-baud link {dev}{'' if given else ' (baud not in the URL: assumed)'} carries "
               f"{budget:.0f} B/s of PX4's telemetry (its default budget, baud/20, MAV_x_RATE 0): the streams "
               f"at {asked:g} Hz need {need:.0f} B/s")
        if cap < 1:
            self._link_refused(f"{why}; not even 1 Hz fits")
            return False
        if self.cfg.rate_check is not None:
            refusal = self.cfg.rate_check(float(cap))
            if refusal:
                self._link_refused(f"{why}; it carries {cap} Hz at most, and the design check refuses that rate: "
                                   f"{refusal}")
                return False
        self._event(f"{why}; flying at {cap} Hz, the most it carries with the IMU stream left out (the position "
                    "held between samples) and the landed state at 5 Hz")
        self.rate_hz = self.rate_requested = float(cap)
        self.period = 1.0 / self.rate_hz
        if self.cfg.stale_limit_s is None:
            self.stale_limit = max(0.1, 5.0 / self.rate_hz)
        self.monitor.set_stale_limit(self.stale_limit)
        self.link.predict_max_s = self.stale_limit
        return True

    def _request_streams(self, answer: Callable[[Tick], None] | None,
                         extra: dict[str, float] | None = None) -> bool:
        """SET_MESSAGE_INTERVAL for every stream of the plan, one by one (so that a signal is not kept
        waiting for all the ACKs). False if a signal ended it (the session is finished)."""
        link = self.link
        plan = self.telemetry.stream_plan(self.rate_hz, extra if extra is not None else
                                          self._extra_streams(self.rate_hz, link.thin))
        for name, hz in plan.items():
            if self._interrupts:
                self._finish_now(ExitCode.INTERRUPTED if self._interrupt_is_failure() else ExitCode.OK,
                                 "interrupted while asking for the telemetry streams; nothing flown")
                return False
            res = self.telemetry.request_stream(name, hz, answer)
            self._event(f"SET_MESSAGE_INTERVAL {name} {hz:g} Hz (interval {1e6 / hz:.0f} us) -> {res}")
            if name == link.TRUTH_MSG and res != "ACCEPTED":
                self.truth.note(f"PX4 answered {res} to SET_MESSAGE_INTERVAL HIL_STATE_QUATERNION")
        return True

    # ---- the loop ----------------------------------------------------------------------------

    def _loop(self) -> None:
        """Until the session finishes: one pass per attitude sample (or poll timeout)."""
        link = self.link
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
                self._maybe_status()
            except Exception as e:  # a bug must not leave the vehicle on its last setpoint
                import traceback

                self._event("internal error: " + "".join(traceback.format_exception_only(e)).strip())
                if self.log is not None:
                    self.log.event(traceback.format_exc())
                self._on_internal_error(e)

    def _on_internal_error(self, e: Exception) -> None:
        if self._commanding():
            self._abort(f"internal error: {e!r}")
            self._abort_code = ExitCode.ERROR
        else:
            self._finish_now(ExitCode.ERROR, f"internal error: {e!r}")

    def _on_log_failure(self) -> None:
        """A write to the log failed (full disk): what flies from now on would not be recorded."""

    def _poll_timeout(self) -> float:
        if self._commanding():
            remaining = self._last_tick_rx + self.stale_limit - time.perf_counter()
            return min(0.02, max(0.0005, remaining))
        return 0.02

    def _fill_view(self, tick: Tick | None, landing: bool = False, mission: bool = False) -> SafetyView:
        v = self.view
        v.now = time.perf_counter()
        v.tick = tick
        v.state = tick.state if tick is not None else None
        v.home = self.home
        v.landing, v.mission = landing, mission
        v.error_m = None
        v.last_tick_rx = self._last_tick_rx
        v.heartbeat_rx = self.link.status.heartbeat_rx if self.link is not None else -math.inf
        v.log_failed = self.log.failed if self.log is not None else None
        return v

    def _act(self, trip: Trip) -> None:
        """A check tripped: its action."""
        if trip.action == Action.RELEASE:
            self._release(ExitCode.FAILSAFE, trip.reason)
        elif trip.action == Action.LAND:
            from ..link import LAND

            self._abort(trip.reason, mode=LAND)
        else:
            self._abort(trip.reason)

    def _missed(self, tick: Tick) -> None:
        """Vehicle periods since the previous answered tick that got no setpoint of their own: the gap
        in the vehicle clock counts them (samples we were too late for are inside that gap)."""
        gap = tick.gap_s
        missed = tick.superseded
        if math.isfinite(gap) and gap > 1.5 * self.period:
            missed = max(missed, int(round(gap / self.period)) - 1)
        self.acc.missed_periods += missed

    # ---- the controller and its setpoint -------------------------------------------------------

    def _build_for_delivered_rate(self, plan: dict[str, float] | None = None) -> bool:
        """Measure what PX4 delivers; build the controller for the delivered attitude rate (after the
        ``rate_check`` hook accepts it). False if the check refused it (the session is stopping)."""
        link = self.link
        delivered = link.delivered_rate_hz("ATTITUDE_QUATERNION")
        pos_name = link.position_msg
        pos_rate = link.delivered_rate_hz(pos_name)
        measured = self.telemetry.measured_rates()
        parts = [f"{name} {hz:.1f} Hz" if math.isfinite(hz) else f"{name} none received" for name, hz in
                 measured.items()]
        asked = ", ".join(f"{hz:g}" for hz in self.telemetry.plan.values())
        self._event(f"delivered rates: {', '.join(parts)} (asked {asked} Hz)")
        if math.isfinite(delivered) and math.isfinite(pos_rate) and pos_rate < (1.0 - self.cfg.rate_tolerance) * \
                delivered:
            how = ("predicts the position between samples from the IMU (p + v dt + a dt^2/2, vehicle clock)"
                   if self.link_config.position_mode == "predict" else
                   "holds the last position sample between samples (--position-mode hold)")
            self._event(f"note: {pos_name} comes at {pos_rate:.0f} Hz, slower than ATTITUDE_QUATERNION "
                        f"({delivered:.0f} Hz): the controller runs at the attitude rate and {how}")
        if self.link_config.truth and not self.truth.received:
            self.truth.note("no HIL_STATE_QUATERNION received during the pre-stream (PX4 SIH sends it, a real "
                            "airframe does not)")
        rate = self.rate_requested
        if math.isfinite(delivered) and abs(delivered - rate) > self.cfg.rate_tolerance * rate:
            rate = float(round(delivered))
            self._event(f"controller built for the delivered {rate:g} Hz instead of {self.rate_requested:g} Hz")
        if rate != self.rate_requested and self.cfg.rate_check is not None:
            why = self.cfg.rate_check(rate)
            if why:
                self._rate_refused(f"PX4 delivers {rate:g} Hz and the pre-arm design check refuses that rate: {why}")
                return False
        self.rate_hz = rate
        self.period = 1.0 / rate
        if self.cfg.stale_limit_s is None:
            self.stale_limit = max(0.1, 5.0 / rate)
        self.monitor.set_stale_limit(self.stale_limit)
        link.predict_max_s = self.stale_limit  # predict up to the watchdog limit, which then takes over
        self.controller = self.mission.build_controller(self.controller_name, rate)
        self.acc.adaptive = self.controller_name in ("l1", "l1-paper", "l1-onboard")
        return True

    def _rate_refused(self, reason: str) -> None:
        self._release(ExitCode.REFUSED, reason)

    def _link_refused(self, reason: str) -> None:
        """The link cannot carry a rate the mission may fly at: nothing will change that, so the session ends."""
        self._finish_now(ExitCode.REFUSED, reason + "; nothing flown (a faster link, SER_TEL2_BAUD 921600, or a "
                         "mission designed for a lower rate)")

    def _law_setpoint(self, sm: VehicleState, ref: Reference) -> tuple[np.ndarray, float] | None:
        """The controller's step, clamped to the rate limit and the vehicle's thrust range; None (and the
        safe action taken) when it raised or returned something not finite: nothing is sent then."""
        try:
            sp = self.controller.update(sm, ref)
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as e:
            self._abort(f"controller error: {e}")
            return None
        if not sp.is_finite():
            self._abort("controller output not finite (NaN/inf): stopped commanding")
            return None
        rates = np.clip(sp.body_rates, -self.max_rate, self.max_rate)
        thrust_n = min(max(float(sp.thrust_n), self.thrust_min), self.thrust_max)
        return rates, thrust_n

    def _send(self, tick: Tick, rates, thrust_n: float) -> tuple[float, float]:
        """SET_ATTITUDE_TARGET with the thrust through the vehicle's thrust model; returns (the normalized
        thrust sent, the latency from the sample's reception)."""
        u = self.thrust_model.to_normalized(thrust_n, self.hover_n) if thrust_n > 0 else 0.0
        t_sent = self.link.send_rates_thrust(rates, u)
        latency = t_sent - tick.rx
        self.acc.step(tick.t, latency)
        self._rate_window.append(tick.t)
        return u, latency

    def _diagnostics(self) -> tuple[np.ndarray, float]:
        d = getattr(self.controller, "diagnostics", None)
        sigma = d.sigma_hat if d is not None and d.sigma_hat is not None else np.zeros(3)
        zt = float(np.max(np.abs(d.z_tilde))) if d is not None and d.z_tilde is not None and len(d.z_tilde) else 0.0
        return sigma, zt

    def _count_source(self, tick: Tick) -> None:
        src = tick.position_source
        if src in self._src_counts:
            self._src_counts[src] += 1

    # ---- stopping ----------------------------------------------------------------------------

    def _safe_mode(self) -> PX4Mode:
        """The mode a ``SAFE_MODE`` check asks PX4 for."""
        from ..link import LAND

        return LAND if self.cfg.safe_action == "land" else HOLD

    def _abort(self, reason: str, code: ExitCode = ExitCode.FAILSAFE, failsafe: bool = True,
               mode: PX4Mode | None = None) -> None:
        """Stop commanding now and ask PX4 for the safe mode (:meth:`_aborted` follows)."""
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
        self._abort_resends = 0
        self._pending = self.link.set_mode_async(mode)
        self._hb_seq_mark = self.link.status.heartbeat_seq
        self._aborted()

    def _aborted(self) -> None:
        """After :meth:`_abort` asked for the mode (the program's next state)."""

    def _abort_followup(self) -> bool:
        """While waiting for PX4 to confirm the safe mode: a request that got no answer at all (the link
        was down: the usual cause of the abort) is sent again, at most twice, once PX4's telemetry is back
        on the same clock. Returns True when PX4 confirmed (or the wait is over)."""
        pc = self._pending
        st = self.link.status
        if (pc is not None and pc.done and pc.result.result is None and self._abort_resends < 2
                and self._last_tick_rx > pc.sent_at + pc.timeout_s):
            self._abort_resends += 1
            self._event(f"no answer to DO_SET_MODE {self._abort_mode.name} (link down?); PX4 is heard again: "
                        "asking again")
            self._pending = self.link.set_mode_async(self._abort_mode)
            self._hb_seq_mark = st.heartbeat_seq
            self.phase_wall0 = time.perf_counter()  # the linger starts again
            return False
        return time.perf_counter() - self.phase_wall0 > self.cfg.abort_linger_s or (
            self._pending is not None and self._pending.done and st.heartbeat_seq > self._hb_seq_mark)

    def _abort_outcome(self) -> str:
        pc = self._pending
        res = pc.result if pc is not None else None
        st = self.link.status
        ack = result_name(res.result) if res is not None else "no answer yet"
        self._event(f"DO_SET_MODE {self._abort_mode.name} -> {ack}; PX4 mode now {st.mode.name}, "
                    f"{'armed' if st.armed else 'disarmed'}")
        return ack

    def _release(self, code: ExitCode, reason: str) -> None:
        """Stop commanding without asking for a mode (PX4 or the pilot is in charge, or nothing flew)."""
        self._stop_commanding = True
        if code == ExitCode.FAILSAFE:
            self._failsafe = reason
        self._event(("FAILSAFE: " if code == ExitCode.FAILSAFE else "") + reason)
        self._released(code, reason)

    def _released(self, code: ExitCode, reason: str) -> None:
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

    def _t_mission(self, tick: Tick) -> float | None:
        """Seconds since the mission trajectory started (None outside it): the log's t_mission."""
        return None

    def _row(self, tick: Tick, s: VehicleState | None, ref: Reference | None, rates, thrust_n: float,
             u: float | None, latency: float, sigma=None, zt=None, err=None, log_origin: np.ndarray | None = None,
             px4=None) -> list:
        st = self.link.status
        row: list = [tick.t, self._t_mission(tick), self.phase.value, st.mode.name if st.heartbeats else "",
                     st.armed]
        if s is not None:
            pos = s.position if log_origin is None else s.position - log_origin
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
        vobs = self.telemetry.vobs
        row += vobs.bias.tolist() if vobs.config.enabled else [None] * 3
        row += [*px4.rates.tolist(), px4.thrust] if px4 is not None else [None] * 4  # PX4's ATTITUDE_TARGET
        return row

    # ---- ground truth ------------------------------------------------------------------------

    def _truth_landing(self) -> bool:
        return False

    def _drain_truth(self) -> None:
        landing = self._truth_landing()
        for ts in self.link.pop_truth():
            self.truth.add(ts, self.phase.value, self.log, landing)

