"""PX4's commander module (``src/modules/commander``: ``Commander.cpp``, ``UserModeIntention.cpp``,
``ModeUtil/mode_requirements.cpp``, ``HealthAndArmingChecks/checks/offboardCheck.cpp``, the failsafe
framework ``failsafe/framework.cpp``, ``HomePosition.cpp``) and the nav-state layout of
``px4_custom_mode.h`` / ``commander_helper.cpp``.

* Navigation states with PX4's numbering and HEARTBEAT ``custom_mode`` layout (main mode bits 16-23,
  sub mode bits 24-31), base_mode flags as PX4's ``get_mavlink_navigation_mode`` sets them.
* User mode intention like ``UserModeIntention::change``: while disarmed every mode change is
  accepted; while armed the mode must be able to run (OFFBOARD needs a proof of life younger than
  COM_OF_LOSS_T; manual modes need RC, which the emulator never has; Mission needs a mission, never
  uploaded). Arming is refused (TEMPORARILY_REJECTED) while the estimator is not ready, in a mode that
  cannot run or that prevents arming (Land, RTL, ...).
* Commands Commander::handle_command answers: COMPONENT_ARM_DISARM (21196 forces a disarm), DO_SET_MODE,
  NAV_TAKEOFF / NAV_LAND / NAV_RETURN_TO_LAUNCH, DO_FLIGHTTERMINATION, RUN_PREARM_CHECKS,
  PREFLIGHT_REBOOT_SHUTDOWN; UNSUPPORTED for the rest.
* Offboard loss (COM_OF_LOSS_T) -> COM_OBL_RC_ACT, with COM_FAIL_ACT_T's hold delay before Land /
  RTL; the failsafe clears on a mode change or disarm (``ClearCondition::OnModeChangeOrDisarm``).
* Auto-disarm: COM_DISARM_LAND after a landing, COM_DISARM_PRFLT without take-off.
* Home position set on arming.

Parameters: COM_OF_LOSS_T, COM_OBL_RC_ACT, COM_FAIL_ACT_T, COM_DISARM_LAND, COM_DISARM_PRFLT.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from .land_detector import LandDetector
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
from .uorb import Sample

__all__ = [
    "CLIMB_RATE_MODES",
    "Commander",
    "FORCE_DISARM_MAGIC",
    "MAIN_MODE",
    "NAV_INFO",
    "NEEDS_RC",
    "NavState",
    "PREVENTS_ARMING",
    "custom_mode_of",
    "mode_name",
    "nav_state_from_custom_mode",
]

FORCE_DISARM_MAGIC = 21196


class NavState:
    """PX4 ``vehicle_status.nav_state`` values (the subset the emulator knows)."""

    MANUAL = 0
    ALTCTL = 1
    POSCTL = 2
    AUTO_MISSION = 3
    AUTO_LOITER = 4
    AUTO_RTL = 5
    ACRO = 10
    DESCEND = 12
    TERMINATION = 13
    OFFBOARD = 14
    STAB = 15
    AUTO_TAKEOFF = 17
    AUTO_LAND = 18
    AUTO_FOLLOW_TARGET = 19
    AUTO_PRECLAND = 20
    ORBIT = 21


#: PX4 main modes (px4_custom_mode.h)
MAIN_MODE = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6, "STABILIZED": 7}
SUB_AUTO = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6, "FOLLOW_TARGET": 8,
            "PRECLAND": 9}

_AUTO_FLAGS = (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
               | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED)
_MANUAL = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_STAB = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_GUIDED = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED

#: nav_state -> (main mode, sub mode, base_mode flags, name)
NAV_INFO: dict[int, tuple[int, int, int, str]] = {
    NavState.MANUAL: (1, 0, _MANUAL | _STAB, "MANUAL"),
    NavState.ALTCTL: (2, 0, _MANUAL | _STAB, "ALTCTL"),
    NavState.POSCTL: (3, 0, _MANUAL | _STAB | _GUIDED, "POSCTL"),
    NavState.ORBIT: (3, 1, _MANUAL | _STAB | _GUIDED, "ORBIT"),
    NavState.AUTO_MISSION: (4, 4, _AUTO_FLAGS, "MISSION"),
    NavState.AUTO_LOITER: (4, 3, _AUTO_FLAGS, "HOLD"),
    NavState.AUTO_RTL: (4, 5, _AUTO_FLAGS, "RTL"),
    NavState.AUTO_TAKEOFF: (4, 2, _AUTO_FLAGS, "TAKEOFF"),
    NavState.AUTO_LAND: (4, 6, _AUTO_FLAGS, "LAND"),
    NavState.DESCEND: (4, 6, _AUTO_FLAGS, "DESCEND"),
    NavState.AUTO_FOLLOW_TARGET: (4, 8, _AUTO_FLAGS, "FOLLOW_TARGET"),
    NavState.AUTO_PRECLAND: (4, 9, _AUTO_FLAGS, "PRECLAND"),
    NavState.ACRO: (5, 0, _MANUAL, "ACRO"),
    NavState.OFFBOARD: (6, 0, _AUTO_FLAGS, "OFFBOARD"),
    NavState.STAB: (7, 0, _MANUAL | _STAB, "STABILIZED"),
    NavState.TERMINATION: (1, 0, _MANUAL, "TERMINATION"),
}

#: Modes that prevent arming (mode_requirements: prevent_arming).
PREVENTS_ARMING = {NavState.AUTO_LAND, NavState.AUTO_RTL, NavState.DESCEND, NavState.AUTO_PRECLAND,
                   NavState.TERMINATION, NavState.AUTO_FOLLOW_TARGET}
#: Modes that need manual control input (RC / joystick) - never available in the emulator.
NEEDS_RC = {NavState.MANUAL, NavState.ALTCTL, NavState.POSCTL, NavState.ORBIT, NavState.ACRO, NavState.STAB}
#: Modes the built-in controller flies with a climb-rate loop (land detector "climb rate enabled").
CLIMB_RATE_MODES = {NavState.AUTO_LOITER, NavState.AUTO_LAND, NavState.DESCEND, NavState.AUTO_TAKEOFF,
                    NavState.AUTO_RTL, NavState.AUTO_PRECLAND}


def custom_mode_of(nav_state: int) -> int:
    """HEARTBEAT custom_mode of a nav state: main mode << 16 | sub mode << 24."""
    main, sub, _, _ = NAV_INFO.get(nav_state, (0, 0, 0, "?"))
    return (main << 16) | (sub << 24)


def mode_name(nav_state: int) -> str:
    """Short name of a nav state (HOLD, OFFBOARD, LAND, ...)."""
    return NAV_INFO.get(nav_state, (0, 0, 0, f"NAV{nav_state}"))[3]


def nav_state_from_custom_mode(custom_mode: int) -> int | None:
    """The nav state a HEARTBEAT custom_mode denotes (None if unknown)."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    for nav, (m, s, _, _) in NAV_INFO.items():
        if m == main and s == sub and nav not in (NavState.DESCEND, NavState.TERMINATION):
            return nav
    return None


class Commander:
    """Modes, arming, failsafes, auto-disarm and home (see the module docstring).

    Args:
        params: the parameter store (COM_*).
        land: the land detector (read: landed / maybe landed; forced landed on disarm).
        out: where STATUSTEXTs go.
        estimator_ready: ``f(t) -> bool``, the estimator's position is valid (arming, mode checks).
        measure: the current :class:`~plant_emulator.uorb.Sample` (home on arming).
        on_enter_nav: ``f(nav, prev, t)``, called when a nav state is entered (the flight tasks start).
        on_armed: ``f(t, nav)``, called on arming after home is set (motors start, setpoints apply).
        on_disarmed: ``f()``, called on disarming (motors stop, offboard setpoint dropped).
    """

    def __init__(self, params: ParamStore, land: LandDetector, out: MavlinkOutput,
                 estimator_ready: Callable[[float], bool], measure: Callable[[], Sample],
                 on_enter_nav: Callable[[int, int, float], None], on_armed: Callable[[float, int], None],
                 on_disarmed: Callable[[], None]) -> None:
        self.params = params
        self.land = land
        self.out = out
        self.estimator_ready = estimator_ready
        self.measure = measure
        self.on_enter_nav = on_enter_nav
        self.on_armed = on_armed
        self.on_disarmed = on_disarmed
        self.armed = False
        self.user_nav = NavState.AUTO_LOITER
        self.nav_after_disarm = NavState.AUTO_LOITER
        self.failsafe = False
        self.failsafe_nav = NavState.AUTO_LOITER
        self._failsafe_action_nav: int | None = None
        self._failsafe_action_t = 0.0
        self._arm_t = 0.0
        self._taken_off = False
        self._landed_since: float | None = 0.0
        #: the last proof of life of an offboard setpoint stream (sim time)
        self.last_proof_of_life = -math.inf
        self.home: tuple[float, float, float] | None = None
        self.home_yaw = 0.0

    # ---------------------------------------------------------------------------------------------
    # State
    # ---------------------------------------------------------------------------------------------
    @property
    def nav_state(self) -> int:
        """The reported navigation state (the failsafe's while one is active)."""
        return self.failsafe_nav if self.failsafe else self.user_nav

    def proof_of_life(self, t: float) -> None:
        """An accepted offboard setpoint arrived (offboard_control_mode)."""
        self.last_proof_of_life = t

    def offboard_available(self, t: float) -> bool:
        """offboardCheck: a proof of life younger than COM_OF_LOSS_T."""
        return t < self.last_proof_of_life + max(0.0, self.params.values["COM_OF_LOSS_T"]) - EPS_T

    def can_run(self, nav: int, t: float) -> bool:
        """Whether a mode's requirements are met now."""
        if nav in NEEDS_RC or nav in (NavState.AUTO_MISSION, NavState.AUTO_FOLLOW_TARGET):
            return False
        if nav == NavState.TERMINATION:
            return True
        if not self.estimator_ready(t):
            return False
        if nav == NavState.OFFBOARD:
            return self.offboard_available(t)
        return True

    def prearm_ok(self, t: float) -> bool:
        """The pre-arm checks pass (SYS_STATUS's PREARM_CHECK health bit)."""
        nav = self.nav_state
        return nav not in PREVENTS_ARMING and self.can_run(nav, t)

    # ---------------------------------------------------------------------------------------------
    # Mode changes, arming
    # ---------------------------------------------------------------------------------------------
    def request_nav(self, nav: int, t: float) -> bool:
        """UserModeIntention::change: always allowed while disarmed; while armed the mode must be able
        to run. Never out of TERMINATION. An accepted change clears an active failsafe."""
        if self.nav_state == NavState.TERMINATION:
            return False
        if self.armed and not self.can_run(nav, t):
            self.out.statustext(f"Switching to {mode_name(nav).lower()} is currently not possible",
                                mavlink.MAV_SEVERITY_CRITICAL)
            return False
        prev = self.nav_state
        self.user_nav = nav
        if nav not in PREVENTS_ARMING:
            self.nav_after_disarm = nav
        self.failsafe = False
        self._failsafe_action_nav = None
        if nav != prev or nav != NavState.OFFBOARD:
            self.on_enter_nav(nav, prev, t)
        return True

    def takeoff_complete(self) -> None:
        """The take-off reached its altitude: continue in Hold (navigator's takeoff -> loiter)."""
        self.user_nav = NavState.AUTO_LOITER
        self.nav_after_disarm = NavState.AUTO_LOITER

    def arm(self, t: float) -> int:
        """Arm (MAV_RESULT). Commander::arm: one check, HealthAndArmingChecks::canArm(nav_state), covers the
        estimator (EKF2 not initialised yet) and the mode's requirements (OFFBOARD: a fresh setpoint stream),
        with one text for all of them."""
        if self.armed:
            return ACCEPTED
        nav = self.nav_state
        if nav in PREVENTS_ARMING or not self.can_run(nav, t):
            self.out.statustext("Arming denied: Resolve system health failures first", mavlink.MAV_SEVERITY_CRITICAL)
            return TEMPORARILY_REJECTED
        self.armed = True
        self._arm_t = t
        self._taken_off = False
        self._landed_since = t if self.land.landed else None
        m = self.measure()
        self.home = m.pos
        self.home_yaw = euler(m.q)[2]
        self.on_armed(t, nav)
        self.out.statustext("Armed by external command")
        return ACCEPTED

    def disarm(self, t: float, forced: bool = False, reason: str = "command") -> int:
        """Disarm (MAV_RESULT): refused in flight unless forced (param2 = 21196)."""
        if not self.armed:
            return ACCEPTED
        if not forced and not (self.land.landed or self.land.maybe_landed):
            self.out.statustext("Disarming denied: not landed", mavlink.MAV_SEVERITY_CRITICAL)
            return TEMPORARILY_REJECTED
        self.armed = False
        self.failsafe = False
        self._failsafe_action_nav = None
        self.user_nav = self.nav_after_disarm
        self.on_disarmed()
        self.land.force_landed()  # "when not armed, consider to be landed"
        self.out.statustext(f"Disarmed by {reason}")
        return ACCEPTED

    # ---------------------------------------------------------------------------------------------
    # Failsafes
    # ---------------------------------------------------------------------------------------------
    def _trigger_failsafe(self, t: float, reason: str) -> None:
        act = int(self.params.get("COM_OBL_RC_ACT", 5))
        # 0 Position / 1 Altitude / 2 Manual need RC: without it PX4 descends (Land); 3 Return;
        # 4 Land; 5 Hold; 6 Terminate; 7 Disarm.
        action_nav = {0: NavState.AUTO_LAND, 1: NavState.AUTO_LAND, 2: NavState.AUTO_LAND, 3: NavState.AUTO_RTL,
                      4: NavState.AUTO_LAND, 5: NavState.AUTO_LOITER}.get(act)
        self.out.statustext(f"Failsafe activated: {reason}", mavlink.MAV_SEVERITY_CRITICAL)
        if act in (6, 7):
            self.disarm(t, forced=True, reason="failsafe")
            if act == 6:
                self.user_nav = NavState.TERMINATION
            return
        if action_nav is None:
            action_nav = NavState.AUTO_LOITER
        prev = self.nav_state
        self.failsafe = True
        delay = max(0.0, self.params.get("COM_FAIL_ACT_T", 5.0))
        if action_nav != NavState.AUTO_LOITER and delay > 0 and not self.land.landed:
            self.failsafe_nav = NavState.AUTO_LOITER
            self._failsafe_action_nav = action_nav
            self._failsafe_action_t = t + delay
        else:
            self.failsafe_nav = action_nav
            self._failsafe_action_nav = None
        self.on_enter_nav(self.failsafe_nav, prev, t)

    def update_failsafes(self, t: float) -> None:
        """The failsafe checks of one commander cycle: offboard signal lost while the user wants
        OFFBOARD; the delayed action of an active failsafe (COM_FAIL_ACT_T)."""
        if self.armed and self.user_nav == NavState.OFFBOARD and not self.failsafe and not self.offboard_available(t):
            self._trigger_failsafe(t, "offboard control signal lost")
        if self.failsafe and self._failsafe_action_nav is not None and t >= self._failsafe_action_t - EPS_T:
            prev = self.failsafe_nav
            self.failsafe_nav = self._failsafe_action_nav
            self._failsafe_action_nav = None
            self.on_enter_nav(self.failsafe_nav, prev, t)

    def update_land_detected(self, t: float, was_landed: bool) -> None:
        """After a land detector update: take-off / landing times, then auto-disarm."""
        land = self.land
        if self.armed and was_landed and not land.landed:
            self._taken_off = True
            self._landed_since = None
        elif land.landed and not was_landed:
            self._landed_since = t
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
                self.out.statustext(f"Unsupported ARM_DISARM param: {p[0]:.3f}", mavlink.MAV_SEVERITY_CRITICAL)
                return None
            forced = lroundf(p[1]) == FORCE_DISARM_MAGIC
            return self.arm(t) if action == 1 else self.disarm(t, forced=forced, reason="command")
        if cmd == C.MAV_CMD_DO_SET_MODE:
            return self.do_set_mode(c_int(p[0]) & 0xFF, c_int(p[1]) & 0xFF, c_int(p[2]) & 0xFF, t)
        if cmd == C.MAV_CMD_NAV_LAND:
            ok = self.request_nav(NavState.AUTO_LAND, t)
            if ok:
                self.out.statustext("Landing at current position")
            return ACCEPTED if ok else TEMPORARILY_REJECTED
        if cmd == C.MAV_CMD_NAV_TAKEOFF:
            return ACCEPTED if self.request_nav(NavState.AUTO_TAKEOFF, t) else TEMPORARILY_REJECTED
        if cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            ok = self.request_nav(NavState.AUTO_RTL, t)
            if ok:
                self.out.statustext("Returning to launch")
            return ACCEPTED if ok else TEMPORARILY_REJECTED
        if cmd == C.MAV_CMD_DO_FLIGHTTERMINATION:
            res = DENIED
            if p[0] > 0.5:
                if not self.armed:
                    res = DENIED
                else:
                    self.user_nav = NavState.TERMINATION
                    self.failsafe = False
                    self.disarm(t, forced=True, reason="flight termination")
                    self.user_nav = NavState.TERMINATION
                    res = ACCEPTED
            return res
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
                        self.out.statustext("Unsupported auto mode", mavlink.MAV_SEVERITY_CRITICAL)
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
