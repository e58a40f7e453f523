"""PX4's commander module (``src/modules/commander``: ``Commander.cpp``, ``UserModeIntention.cpp``,
``HealthAndArmingChecks/checks/{offboardCheck,rcAndDataLinkCheck,modeCheck}.cpp``, ``HomePosition.cpp``),
with its mode utilities in :mod:`plant_emulator.commander_mode_util` and its failsafe state machine in
:mod:`plant_emulator.commander_failsafe`.

* Health checks (each commander cycle; PX4 runs them at 10 Hz or on a status change, so it reacts up to
  0.1 s later than the thresholds here): the estimator (EKF2 started: attitude, position, altitude, home
  valid), the offboard signal (``offboardCheck``: a setpoint younger than COM_OF_LOSS_T), manual control
  (``rcAndDataLinkCheck``: manual_control_setpoint valid and published within COM_RC_LOSS_T), which make
  the failsafe flags; a mode can run when its requirements are met (``modeCheck``: manual modes also need
  manual control), it can arm when it can run and does not prevent arming, and the estimator is up.
* User mode intention (``UserModeIntention::change``): while disarmed every mode change is accepted;
  armed, the mode must be able to run (POSCTL may fall back to ALTCTL's requirements with COM_POSCTL_NAVL 0
  for a pilot's switch). A refused change says "Switching to <mode> is currently not available". Disarming
  returns to the last mode that does not prevent arming. ACRO, ORBIT, Mission and Follow Target are not
  emulated: they never run.
* Mode and failsafe (``handleModeIntentionAndFailsafe``): the failsafe state machine gets the user's
  intention and the flags; the reported nav state is its action's mode (the intention while there is none);
  ``vehicle_status.failsafe`` is an action other than None / Warn. A failsafe's Disarm disarms (forced),
  Terminate terminates. A command's mode change takes effect in the cycle it is handled (PX4: the next
  commander cycle, about 10 ms later).
* Manual control (``manualControlCheck``): the throttle stick position for the arming checks (above centre:
  throttle > 0.2, low: < -0.8); armed, sticks moving in an auto mode (COM_RC_OVERRIDE bit 0) or in Offboard
  (bit 1) switch to Position ("Pilot took over using sticks"), or ask the failsafe state machine for a
  takeover while a failsafe is active; disarmed, the first valid MAVLink input selects Position if no mode
  change ever happened. Stick gestures arrive as action requests (``executeActionRequest``).
* Arming (``Commander::arm``): in a manual mode with manual control present, climb-rate modes (Altitude,
  Position) refuse a throttle above centre ("Arming denied: throttle above center"), the others a throttle
  that is not low ("Arming denied: high throttle"); the stick gesture outside a manual mode is refused
  ("Arming denied: switch to manual mode first"); then ``canArm(nav_state)`` ("Arming denied: Resolve
  system health failures first"). Disarming in flight is refused unless forced, or by the RC in a manual
  thrust mode (Stabilized, Manual) with COM_DISARM_MAN.
* Commands Commander::handle_command answers: COMPONENT_ARM_DISARM (21196 forces a disarm), DO_SET_MODE,
  NAV_TAKEOFF / NAV_LAND / NAV_RETURN_TO_LAUNCH, DO_FLIGHTTERMINATION, RUN_PREARM_CHECKS,
  PREFLIGHT_REBOOT_SHUTDOWN; UNSUPPORTED for the rest.
* Auto-disarm: COM_DISARM_LAND after a landing, COM_DISARM_PRFLT without take-off. Home set on arming.

Parameters: COM_OF_LOSS_T, COM_RC_LOSS_T, COM_RC_IN_MODE, COM_RC_OVERRIDE, COM_POSCTL_NAVL, COM_DISARM_MAN,
COM_DISARM_LAND, COM_DISARM_PRFLT, and the failsafe's (COM_OBL_RC_ACT, NAV_RCL_ACT, COM_RCL_EXCEPT,
COM_FAIL_ACT_T).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from .commander_failsafe import Action, Failsafe, FailsafeFlags, mode_can_run, mode_from_action
from .commander_mode_util import (
    CLIMB_RATE_MODES,
    MAIN_MODE,
    MANUAL_MODES,
    NAV_INFO,
    NAV_STATE_NAMES,
    PREVENTS_ARMING,
    ControlMode,
    NavState,
    control_mode,
    custom_mode_of,
    mode_name,
    nav_state_from_custom_mode,
)
from .land_detector import LandDetector
from .manual_control import ACTION_ARM, ACTION_DISARM, ManualControl
from .mathlib import euler
from .mavlink_main import (
    ACCEPTED,
    DENIED,
    EPS_T,
    TEMPORARILY_REJECTED,
    UNSUPPORTED,
    MavlinkOutput,
    c_int,
    lroundf,
    mavlink,
)
from .mavlink_parameters import ParamStore
from .uorb import SOURCE_RC, Sample

__all__ = [
    "CLIMB_RATE_MODES",
    "Commander",
    "FORCE_DISARM_MAGIC",
    "MAIN_MODE",
    "MANUAL_MODES",
    "NAV_INFO",
    "NOT_EMULATED",
    "PREVENTS_ARMING",
    "NavState",
    "custom_mode_of",
    "mode_name",
    "nav_state_from_custom_mode",
]

FORCE_DISARM_MAGIC = 21196
#: Modes PX4 has that the emulator cannot fly: they never run here.
NOT_EMULATED = frozenset({NavState.ACRO, NavState.ORBIT, NavState.AUTO_MISSION, NavState.AUTO_FOLLOW_TARGET})
_RC_REASONS = ("RC",)


class Commander:
    """Modes, arming, failsafes, auto-disarm and home (see the module docstring).

    Args:
        params: the parameter store (COM_*, NAV_*).
        land: the land detector (read: landed / maybe landed; forced landed on disarm).
        out: where STATUSTEXTs go (every link).
        estimator_ready: ``f(t) -> bool``, the estimator's position is valid (arming, mode checks).
        measure: the current :class:`~plant_emulator.uorb.Sample` (home on arming).
        on_enter_nav: ``f(nav, prev, t)``, called when the reported nav state changes (the flight tasks start).
        on_armed: ``f(t, nav)``, called on arming after home is set (motors start, setpoints apply).
        on_disarmed: ``f()``, called on disarming (motors stop, offboard setpoint dropped).
        manual_control: the manual_control module (its published manual_control_setpoint); None: no sticks.
    """

    def __init__(self, params: ParamStore, land: LandDetector, out: MavlinkOutput,
                 estimator_ready: Callable[[float], bool], measure: Callable[[], Sample],
                 on_enter_nav: Callable[[int, int, float], None], on_armed: Callable[[float, int], None],
                 on_disarmed: Callable[[], None], manual_control: ManualControl | None = None) -> None:
        self.params = params
        self.land = land
        self.out = out
        self.estimator_ready = estimator_ready
        self.measure = measure
        self.on_enter_nav = on_enter_nav
        self.on_armed = on_armed
        self.on_disarmed = on_disarmed
        self.manual_control = manual_control
        self.armed = False
        # UserModeIntention
        self.user_nav = NavState.AUTO_LOITER
        self.nav_after_disarm = NavState.AUTO_LOITER
        self._had_mode_change = False
        self.ever_had_mode_change = False
        #: the reported navigation state (vehicle_status.nav_state)
        self._nav_state = NavState.AUTO_LOITER
        self.failsafe_sm = Failsafe(params, lambda text: self._log(text, mavlink.MAV_SEVERITY_CRITICAL))
        self.flags = FailsafeFlags()
        self._user_override_request = False
        self._arm_t = 0.0
        self._taken_off = False
        self._landed_since: float | None = 0.0
        self._last_disarmed_t: float | None = None
        #: the last proof of life of an offboard setpoint stream (sim time) and the kind of that setpoint
        #: ("rates", "attitude", "local": offboard_control_mode)
        self.last_proof_of_life = -math.inf
        self.offboard_kind: str | None = None
        # manual control (manualControlCheck)
        self._mc_generation = 0
        self.throttle_above_center = False
        self.throttle_low = False
        self.home: tuple[float, float, float] | None = None
        self.home_yaw = 0.0
        #: vehicle_status publications: at 2 Hz and on each change of mode, intention, arming or failsafe
        self.status_generation = 0
        self._status_key: tuple[int, int, bool, bool] | None = None
        self._status_t = -math.inf
        self._last_reject_print = -math.inf

    def _log(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """mavlink_log_info / _critical: commander's texts end in a tab (the marker of a text that also went
        out as an event), which PX4 v1.15.2 sends in the STATUSTEXT (measured on SITL)."""
        self.out.statustext(text + "\t", severity)

    # ---------------------------------------------------------------------------------------------
    # State
    # ---------------------------------------------------------------------------------------------
    @property
    def nav_state(self) -> int:
        """The reported navigation state (the failsafe's while one is active)."""
        return self._nav_state

    @property
    def failsafe(self) -> bool:
        """vehicle_status.failsafe: the failsafe state machine's action is neither None nor Warn."""
        return self.failsafe_sm.in_failsafe

    @property
    def user_takeover(self) -> bool:
        """vehicle_status.failsafe_and_user_took_over."""
        return self.failsafe_sm.user_takeover_active

    def proof_of_life(self, t: float, kind: str = "rates") -> None:
        """An accepted offboard setpoint arrived (offboard_control_mode with its kind)."""
        self.last_proof_of_life = t
        self.offboard_kind = kind

    def offboard_available(self, t: float) -> bool:
        """offboardCheck: a proof of life younger than COM_OF_LOSS_T."""
        return t < self.last_proof_of_life + max(0.0, self.params.values["COM_OF_LOSS_T"]) - EPS_T

    def manual_control_present(self, t: float) -> bool:
        """rcAndDataLinkCheck: manual_control_setpoint valid and published within COM_RC_LOSS_T."""
        mc = self.manual_control
        if mc is None:
            return False
        sp = mc.setpoint
        return sp.valid and t - sp.timestamp <= float(self.params.values["COM_RC_LOSS_T"]) + EPS_T

    def health(self, t: float) -> FailsafeFlags:
        """The failsafe flags of the health checks at time t."""
        ready = self.estimator_ready(t)
        f = self.flags
        f.angular_velocity_invalid = f.attitude_invalid = f.local_position_invalid = \
            f.local_position_invalid_relaxed = f.global_position_invalid = f.local_altitude_invalid = \
            f.home_position_invalid = not ready
        f.auto_mission_missing = True
        f.offboard_control_signal_lost = not self.offboard_available(t)
        f.manual_control_signal_lost = not self.manual_control_present(t)
        return f

    def can_run(self, nav: int, t: float) -> bool:
        """Whether a mode's requirements are met now (HealthAndArmingChecks::canRun)."""
        if nav in NOT_EMULATED:
            return False
        flags = self.health(t)
        if nav in MANUAL_MODES and flags.manual_control_signal_lost:
            return False
        return mode_can_run(flags, nav)

    def can_arm(self, nav: int, t: float) -> bool:
        """HealthAndArmingChecks::canArm: the estimator is up, the mode can run and does not prevent arming."""
        return self.estimator_ready(t) and nav not in PREVENTS_ARMING and self.can_run(nav, t)

    def prearm_ok(self, t: float) -> bool:
        """vehicle_status.pre_flight_checks_pass (SYS_STATUS's PREARM_CHECK bit, HEARTBEAT STANDBY)."""
        return self.can_arm(self.nav_state, t)

    # ---------------------------------------------------------------------------------------------
    # Mode changes
    # ---------------------------------------------------------------------------------------------
    def change_intention(self, nav: int, t: float, allow_fallback: bool = False, force: bool = False) -> bool:
        """UserModeIntention::change."""
        self.ever_had_mode_change = True
        self._had_mode_change = True
        allow = force or not self.armed or self.can_run(nav, t)
        if not allow and allow_fallback and int(self.params.values["COM_POSCTL_NAVL"]) == 0 \
                and nav == NavState.POSCTL:
            allow = self.can_run(NavState.ALTCTL, t)
        if allow:
            self.user_nav = nav
            if nav not in PREVENTS_ARMING:
                self.nav_after_disarm = nav
        return allow

    def request_nav(self, nav: int, t: float, allow_fallback: bool = False) -> bool:
        """A mode change asked for by a command or the pilot: the intention changes (or "Switching to ...
        is currently not available"), then the mode and failsafe update runs at once. Asking for the mode
        the vehicle is in restarts its flight task (except OFFBOARD)."""
        if self.nav_state == NavState.TERMINATION:
            return False
        prev = self.nav_state
        ok = self.change_intention(nav, t, allow_fallback)
        if not ok and t > self._last_reject_print + 1.0:  # printRejectMode: at most once a second
            self._last_reject_print = t
            self._log(f"Switching to {NAV_STATE_NAMES.get(nav, mode_name(nav))} is currently not "
                                "available", mavlink.MAV_SEVERITY_CRITICAL)
        self.update_mode(t)
        if ok and self.nav_state == prev == nav and nav != NavState.OFFBOARD:
            self.on_enter_nav(nav, prev, t)
        return ok

    def takeoff_complete(self) -> None:
        """The take-off reached its altitude: continue in Hold (Commander::checkForMissionUpdate). The flight
        task continues into Hold itself (its hold target is the take-off target)."""
        self.user_nav = NavState.AUTO_LOITER
        self.nav_after_disarm = NavState.AUTO_LOITER
        self.ever_had_mode_change = self._had_mode_change = True
        if self._nav_state == NavState.AUTO_TAKEOFF:
            self._nav_state = NavState.AUTO_LOITER

    def update_mode(self, t: float) -> None:
        """handleModeIntentionAndFailsafe: the failsafe state machine, then the reported nav state."""
        flags = self.health(t)
        changed = self._had_mode_change
        self._had_mode_change = False
        fs = self.failsafe_sm
        uim = self.user_nav
        new_uim = fs.update(t, self.armed, uim, changed, self._user_override_request, flags)
        self._user_override_request = False
        if new_uim != uim:  # forced by the failsafe state machine (a stick takeover)
            self.change_intention(new_uim, t, force=True)
            self._had_mode_change = False
        nav = mode_from_action(fs.selected_action, self.user_nav)
        if fs.selected_action == Action.DISARM:
            self.disarm(t, forced=True, reason="failsafe")
            nav = self.user_nav
        elif fs.selected_action == Action.TERMINATE:
            nav = NavState.TERMINATION
            if self.armed:
                self.disarm(t, forced=True, reason="failsafe")
        self._set_nav(nav, t)
        key = (self._nav_state, self.user_nav, self.armed, fs.in_failsafe)
        if key != self._status_key or t >= self._status_t + 0.5 - EPS_T:
            self._status_key = key
            self._status_t = t
            self.status_generation += 1

    def _set_nav(self, nav: int, t: float) -> None:
        prev = self._nav_state
        if nav != prev:
            self._nav_state = nav
            self.on_enter_nav(nav, prev, t)

    # ---------------------------------------------------------------------------------------------
    # Arming
    # ---------------------------------------------------------------------------------------------
    def arm(self, t: float, reason: str = "external command") -> int:
        """Arm (MAV_RESULT): Commander::arm's checks (module docstring)."""
        if self.armed:
            return ACCEPTED
        nav = self.nav_state
        cm = control_mode(nav, self.offboard_kind)
        mc_present = self.manual_control_present(t)
        if cm & ControlMode.MANUAL:
            if cm & ControlMode.CLIMB_RATE and mc_present and self.throttle_above_center:
                self._log("Arming denied: throttle above center", mavlink.MAV_SEVERITY_CRITICAL)
                return TEMPORARILY_REJECTED
            if not cm & ControlMode.CLIMB_RATE and mc_present and not self.throttle_low:
                self._log("Arming denied: high throttle", mavlink.MAV_SEVERITY_CRITICAL)
                return TEMPORARILY_REJECTED
        elif reason in _RC_REASONS:
            self._log("Arming denied: switch to manual mode first", mavlink.MAV_SEVERITY_CRITICAL)
            return TEMPORARILY_REJECTED
        if not self.can_arm(nav, t):
            self._log("Arming denied: Resolve system health failures first", mavlink.MAV_SEVERITY_CRITICAL)
            return TEMPORARILY_REJECTED
        self.armed = True
        self._arm_t = t
        self._taken_off = False
        self._landed_since = t if self.land.landed else None
        m = self.measure()
        self.home = m.pos
        self.home_yaw = euler(m.q)[2]
        self.on_armed(t, nav)
        self._log(f"Armed by {reason}")
        self.update_mode(t)
        return ACCEPTED

    def disarm(self, t: float, forced: bool = False, reason: str = "external command") -> int:
        """Disarm (MAV_RESULT): refused in flight unless forced (param2 = 21196), or by the RC in a manual
        thrust mode with COM_DISARM_MAN."""
        if not self.armed:
            return ACCEPTED
        if not forced:
            landed = self.land.landed or self.land.maybe_landed
            cm = control_mode(self.nav_state, self.offboard_kind)
            manual_thrust = bool(cm & ControlMode.MANUAL) and not cm & ControlMode.CLIMB_RATE
            by_rc = reason in _RC_REASONS
            if not landed and not (manual_thrust and by_rc and int(self.params.values["COM_DISARM_MAN"])):
                if not by_rc:
                    self._log("Disarming denied: not landed", mavlink.MAV_SEVERITY_CRITICAL)
                return TEMPORARILY_REJECTED
        self.armed = False
        self._last_disarmed_t = t
        self.user_nav = self.nav_after_disarm  # UserModeIntention::onDisarm
        self.on_disarmed()
        self.land.force_landed()  # "when not armed, consider to be landed"
        self._log(f"Disarmed by {reason}")
        if reason != "failsafe":
            self.update_mode(t)
        return ACCEPTED

    def execute_action_request(self, action: int, t: float) -> None:
        """executeActionRequest for the stick gestures of manual_control (source RC stick gesture)."""
        if action == ACTION_ARM:
            self.arm(t, reason="RC")
        elif action == ACTION_DISARM:
            self.disarm(t, reason="RC")

    # ---------------------------------------------------------------------------------------------
    # The commander cycle
    # ---------------------------------------------------------------------------------------------
    def manual_control_check(self, t: float) -> None:
        """Commander::manualControlCheck on a new manual_control_setpoint publication."""
        mc = self.manual_control
        if mc is None or mc.generation == self._mc_generation:
            return
        self._mc_generation = mc.generation
        sp = mc.setpoint
        if not sp.valid:
            return
        self.throttle_above_center = sp.throttle > 0.2
        self.throttle_low = sp.throttle < -0.8
        if self.armed:
            cm = control_mode(self.nav_state, self.offboard_kind)
            if sp.sticks_moving and not cm & ControlMode.MANUAL:
                ov = int(self.params.values["COM_RC_OVERRIDE"])
                enabled = bool((cm & ControlMode.AUTO and ov & 1) or (cm & ControlMode.OFFBOARD and ov & 2))
                if enabled:
                    if self.failsafe_sm.selected_action <= Action.WARN:
                        if self.change_intention(NavState.POSCTL, t, allow_fallback=True):
                            self._log("Pilot took over using sticks")
                    else:
                        self._user_override_request = True
        elif not self.ever_had_mode_change and sp.data_source > SOURCE_RC:
            # "if there's never been a mode change force position control as initial state"
            self.change_intention(NavState.POSCTL, t, force=True)

    def update_failsafes(self, t: float) -> None:
        """One commander cycle: manual control check, then the mode and failsafe update."""
        self.manual_control_check(t)
        self.update_mode(t)

    def update_land_detected(self, t: float, was_landed: bool) -> None:
        """After a land detector update: take-off / landing times, then auto-disarm."""
        land = self.land
        if self.armed and was_landed and not land.landed:
            self._taken_off = True
            self._landed_since = None
            self._log("Takeoff detected")
        elif land.landed and not was_landed:
            self._landed_since = t
            if self.armed:
                self._log("Landing detected")
        if self.armed:
            pv = self.params.values
            t_land = pv["COM_DISARM_LAND"]
            t_pre = pv["COM_DISARM_PRFLT"]
            if self._taken_off:
                if t_land > 0 and land.landed and self._landed_since is not None and \
                        t - self._landed_since >= t_land - EPS_T:
                    self.disarm(t, forced=True, reason="landing")
            elif t_pre > 0 and t - self._arm_t >= t_pre - EPS_T:
                self.disarm(t, forced=True, reason="auto preflight disarming")

    # ---------------------------------------------------------------------------------------------
    # Commands
    # ---------------------------------------------------------------------------------------------
    def handle_command(self, cmd: int, p: list[float], t: float) -> int | None:
        """Commander::handle_command for the commands it knows: the MAV_RESULT to acknowledge, or None
        for no acknowledgement at all."""
        C = mavlink
        if cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            action = lroundf(p[0])
            if action not in (0, 1):
                # PX4: "Unsupported ARM_DISARM param" and cmd_result stays UNSUPPORTED -> no ack at all
                self._log(f"Unsupported ARM_DISARM param: {p[0]:.3f}", mavlink.MAV_SEVERITY_CRITICAL)
                return None
            forced = lroundf(p[1]) == FORCE_DISARM_MAGIC
            return self.arm(t) if action == 1 else self.disarm(t, forced=forced)
        if cmd == C.MAV_CMD_DO_SET_MODE:
            return self.do_set_mode(c_int(p[0]) & 0xFF, c_int(p[1]) & 0xFF, c_int(p[2]) & 0xFF, t)
        if cmd == C.MAV_CMD_NAV_LAND:
            ok = self.request_nav(NavState.AUTO_LAND, t)
            if ok:
                self._log("Landing at current position")
            return ACCEPTED if ok else TEMPORARILY_REJECTED
        if cmd == C.MAV_CMD_NAV_TAKEOFF:
            return ACCEPTED if self.request_nav(NavState.AUTO_TAKEOFF, t) else TEMPORARILY_REJECTED
        if cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            ok = self.request_nav(NavState.AUTO_RTL, t)
            if ok:
                self._log("Returning to launch")
            return ACCEPTED if ok else TEMPORARILY_REJECTED
        if cmd == C.MAV_CMD_DO_FLIGHTTERMINATION:
            if p[0] > 0.5 and self.armed:
                self.user_nav = NavState.TERMINATION
                self.disarm(t, forced=True, reason="flight termination")
                self.user_nav = self.nav_after_disarm = NavState.TERMINATION
                self._set_nav(NavState.TERMINATION, t)
                return ACCEPTED
            return DENIED
        if cmd == C.MAV_CMD_RUN_PREARM_CHECKS:
            return ACCEPTED
        if cmd == C.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            return ACCEPTED if c_int(p[0]) == 0 else DENIED
        return UNSUPPORTED

    def do_set_mode(self, base_mode: int, main: int, sub: int, t: float) -> int:
        """Commander's VEHICLE_CMD_DO_SET_MODE: unknown main modes are ACCEPTED without effect, unknown
        AUTO sub modes and refused transitions TEMPORARILY_REJECTED (exactly as PX4)."""
        desired: int | None = None
        denied = False
        if base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            if main == 1:
                desired = NavState.MANUAL
            elif main == 2:
                desired = NavState.ALTCTL
            elif main == 3:
                desired = NavState.POSCTL
            elif main == 4:
                if sub > 0:
                    desired = {3: NavState.AUTO_LOITER, 4: NavState.AUTO_MISSION, 5: NavState.AUTO_RTL,
                               2: NavState.AUTO_TAKEOFF, 6: NavState.AUTO_LAND, 8: NavState.AUTO_FOLLOW_TARGET,
                               9: NavState.AUTO_PRECLAND}.get(sub)
                    if desired is None:
                        denied = True
                        self._log("Unsupported auto mode", mavlink.MAV_SEVERITY_CRITICAL)
                else:
                    desired = NavState.AUTO_MISSION
            elif main == 5:
                desired = NavState.ACRO
            elif main == 7:
                desired = NavState.STAB
            elif main == 6:
                desired = NavState.OFFBOARD
        else:
            if base_mode & mavlink.MAV_MODE_FLAG_AUTO_ENABLED:
                desired = NavState.AUTO_MISSION
            elif base_mode & mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
                if base_mode & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED:
                    desired = NavState.POSCTL
                elif base_mode & mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED:
                    desired = NavState.STAB
                else:
                    desired = NavState.MANUAL
        if desired is not None and not self.request_nav(desired, t):
            denied = True
        return TEMPORARILY_REJECTED if denied else ACCEPTED
