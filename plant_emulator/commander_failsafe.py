"""PX4 commander's failsafe state machine (``src/modules/commander/failsafe``: ``framework.cpp``,
``framework.h``, ``failsafe.cpp``), for the conditions the emulator has: manual control (RC / joystick)
loss and the mode fallback (offboard signal lost, a mode that cannot run).

The framework keeps a list of actions, one per condition (caller). Each commander cycle
(``FailsafeBase::update``):

1. arming or disarming removes the actions that clear OnDisarm / OnModeChangeOrDisarm; a change of the
   user's intended mode (or an active user takeover) removes OnModeChangeOrDisarm ones;
2. ``checkStateAndMode`` adds an action for each failed condition (``checkFailsafe``) and, when a condition
   clears, removes the action if its clear condition is WhenConditionClears (else only marks it cleared);
   an action whose check did not run is treated as cleared;
3. the worst action is selected; an action added with UserTakeoverAllowed::Auto and COM_FAIL_ACT_T > 0.1
   first holds for the (start) delay (delayed Hold); a mode switch by the user (while the action stays the
   same) or stick movement takes over from Hold / RTL / Land / Descend; then the fallback chain: Position ->
   Altitude -> Stabilized -> Hold -> RTL -> Land -> Descend -> Terminate, each taken when it can run
   (``modeCanRun``: the estimator, mission, offboard and home requirements - not manual control, which is
   "handled separately").

The conditions (``Failsafe::checkStateAndMode``):

* manual control loss: ``manual_control_signal_lost`` -> NAV_RCL_ACT (1 Hold, 2 Return, 3 Land, 5 Terminate,
  6 Disarm; Return clears OnModeChangeOrDisarm, the others WhenConditionClears), cause ManualControlLoss;
  not checked with COM_RC_IN_MODE 4, in the modes excepted by COM_RCL_EXCEPT (bit 0 Mission, bit 1 Hold and
  Takeoff, bit 2 Offboard), or while manual control was already lost when the vehicle armed (until it comes);
* mode fallback (last, ``checkModeFallback``): the user's mode needs the offboard signal and it is lost ->
  COM_OBL_RC_ACT (0 Position, 1 Altitude, 2 Stabilized, 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm),
  with the user intention unchanged; Position that cannot run -> Altitude -> Stabilized (COM_POSCTL_NAVL 0)
  or -> Land -> Descend (1); a mode that cannot run -> Return. It is added with UserTakeoverAllowed::Always
  (no delayed Hold) and clears WhenConditionClears: setpoints coming back end it at once.

Not emulated (their conditions never occur here): GCS connection loss (NAV_DLL_ACT), battery, geofence,
wind, flight time, failure detector, VTOL, deferred failsafes.

Parameters: COM_FAIL_ACT_T, NAV_RCL_ACT, COM_RCL_EXCEPT, COM_RC_IN_MODE, COM_OBL_RC_ACT, COM_POSCTL_NAVL.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from enum import IntEnum

from .commander_mode_util import REQUIREMENTS, NavState
from .mavlink_parameters import ParamStore

__all__ = ["Action", "ActionOptions", "Cause", "ClearCondition", "Failsafe", "FailsafeFlags", "Takeover",
           "mode_can_run", "mode_from_action"]


class Action(IntEnum):
    """FailsafeBase::Action: later ones take precedence."""

    NONE = 0
    WARN = 1
    FALLBACK_POSCTRL = 2
    FALLBACK_ALTCTRL = 3
    FALLBACK_STAB = 4
    HOLD = 5
    RTL = 6
    LAND = 7
    DESCEND = 8
    DISARM = 9
    TERMINATE = 10


class ClearCondition(IntEnum):
    WHEN_CONDITION_CLEARS = 0
    ON_MODE_CHANGE_OR_DISARM = 1
    ON_DISARM = 2
    NEVER = 3


class Cause(IntEnum):
    GENERIC = 0
    MANUAL_CONTROL_LOSS = 1
    GCS_CONNECTION_LOSS = 2


class Takeover(IntEnum):
    """UserTakeoverAllowed (ordered: later is more restrictive)."""

    ALWAYS = 0
    ALWAYS_MODE_SWITCH_ONLY = 1
    AUTO = 2
    NEVER = 3


@dataclass
class ActionOptions:
    """FailsafeBase::ActionOptions."""

    action: Action = Action.NONE
    clear_condition: ClearCondition = ClearCondition.WHEN_CONDITION_CLEARS
    cause: Cause = Cause.GENERIC
    allow_user_takeover: Takeover = Takeover.AUTO
    can_be_deferred: bool = True
    state_failure: bool = False
    activated: bool = False
    id: str = ""


@dataclass
class FailsafeFlags:
    """failsafe_flags (msg/FailsafeFlags.msg): the conditions; the mode requirements are
    :data:`plant_emulator.commander_mode_util.REQUIREMENTS`."""

    angular_velocity_invalid: bool = True
    attitude_invalid: bool = True
    local_position_invalid: bool = True
    local_position_invalid_relaxed: bool = True
    global_position_invalid: bool = True
    local_altitude_invalid: bool = True
    auto_mission_missing: bool = True
    offboard_control_signal_lost: bool = True
    home_position_invalid: bool = True
    manual_control_signal_lost: bool = True


_CAN_RUN_CHECKS = (("angular_velocity_invalid", "angular_velocity"), ("attitude_invalid", "attitude"),
                   ("local_position_invalid", "local_position"),
                   ("local_position_invalid_relaxed", "local_position_relaxed"),
                   ("global_position_invalid", "global_position"), ("local_altitude_invalid", "local_alt"),
                   ("auto_mission_missing", "mission"), ("offboard_control_signal_lost", "offboard_signal"),
                   ("home_position_invalid", "home_position"))


def mode_can_run(flags: FailsafeFlags, mode: int) -> bool:
    """FailsafeBase::modeCanRun: every requirement of the mode met (manual control is not checked here)."""
    m = 1 << mode
    for flag, req in _CAN_RUN_CHECKS:
        if getattr(flags, flag) and REQUIREMENTS.get(req, 0) & m:
            return False
    return True


def mode_from_action(action: Action, user_intended_mode: int) -> int:
    """FailsafeBase::modeFromAction."""
    return {Action.FALLBACK_POSCTRL: NavState.POSCTL, Action.FALLBACK_ALTCTRL: NavState.ALTCTL,
            Action.FALLBACK_STAB: NavState.STAB, Action.HOLD: NavState.AUTO_LOITER, Action.RTL: NavState.AUTO_RTL,
            Action.LAND: NavState.AUTO_LAND, Action.DESCEND: NavState.DESCEND}.get(action, user_intended_mode)


@dataclass
class _Selected:
    """SelectedActionState."""

    action: Action = Action.NONE
    delayed_action: Action = Action.NONE
    cause: Cause = Cause.GENERIC
    updated_user_intended_mode: int = 0
    user_takeover: bool = False


#: NAV_RCL_ACT / NAV_DLL_ACT -> (action, clear condition, takeover) (fromNavDllOrRclActParam)
_RCL_ACT = {1: (Action.HOLD, ClearCondition.WHEN_CONDITION_CLEARS, Takeover.AUTO),
            2: (Action.RTL, ClearCondition.ON_MODE_CHANGE_OR_DISARM, Takeover.AUTO),
            3: (Action.LAND, ClearCondition.WHEN_CONDITION_CLEARS, Takeover.AUTO),
            5: (Action.TERMINATE, ClearCondition.NEVER, Takeover.NEVER),
            6: (Action.DISARM, ClearCondition.WHEN_CONDITION_CLEARS, Takeover.NEVER)}
#: COM_OBL_RC_ACT -> (action, the mode the fallback continues from) (fromOffboardLossActParam)
_OBL_ACT = {0: (Action.FALLBACK_POSCTRL, NavState.POSCTL), 1: (Action.FALLBACK_ALTCTRL, NavState.ALTCTL),
            2: (Action.FALLBACK_STAB, NavState.STAB), 3: (Action.RTL, NavState.AUTO_RTL),
            4: (Action.LAND, NavState.AUTO_LAND), 5: (Action.HOLD, NavState.AUTO_LOITER),
            6: (Action.TERMINATE, NavState.TERMINATION), 7: (Action.DISARM, -1)}


@dataclass
class Failsafe:
    """FailsafeBase + Failsafe (module docstring). ``notify(text)`` receives the user notifications
    (mavlink_log_critical), in PX4's words."""

    params: ParamStore
    notify: Callable[[str], None]
    actions: list[ActionOptions] = field(default_factory=list)
    selected_action: Action = Action.NONE
    user_takeover_active: bool = False
    _last_update: float | None = None
    _last_armed: bool = False
    _last_user_intended_mode: int = NavState.AUTO_LOITER
    _last_flags: FailsafeFlags = field(default_factory=FailsafeFlags)
    _notification_required: bool = False
    _current_delay: float = 0.0
    _current_start_delay: float | None = None
    _was_armed: bool = False
    _manual_control_lost_at_arming: bool = False
    _last_state_mode_fallback: bool = False
    _idle_key: tuple[bool, int, tuple[bool, ...]] | None = None

    @property
    def in_failsafe(self) -> bool:
        """inFailsafe: an action other than None / Warn is selected."""
        return self.selected_action not in (Action.NONE, Action.WARN)

    def _fail_act_t(self) -> float:
        return float(self.params.values["COM_FAIL_ACT_T"])

    # ---------------------------------------------------------------------------------------------
    def update(self, t: float, armed: bool, user_intended_mode: int, user_intended_mode_updated: bool,
               rc_sticks_takeover_request: bool, flags: FailsafeFlags) -> int:
        """FailsafeBase::update: returns the (possibly changed) user intended mode."""
        if self._current_start_delay is None:
            self._current_start_delay = self._fail_act_t()
        # a cycle in which nothing can change (no action, no delay running or recharging, the same state and
        # conditions as the last cycle, no request) leaves everything as it is: skip the work
        fk = (flags.angular_velocity_invalid, flags.attitude_invalid, flags.local_position_invalid,
              flags.local_position_invalid_relaxed, flags.global_position_invalid, flags.local_altitude_invalid,
              flags.auto_mission_missing, flags.offboard_control_signal_lost, flags.home_position_invalid,
              flags.manual_control_signal_lost)
        key = (armed, user_intended_mode, fk)
        if (key == self._idle_key and not user_intended_mode_updated and not rc_sticks_takeover_request
                and not self.actions and self.selected_action == Action.NONE and not self.user_takeover_active
                and self._current_delay == 0.0 and self._current_start_delay >= self._fail_act_t()):
            self._last_update = t
            return user_intended_mode
        if self._last_update is None:
            self._last_update = t
        dt = max(0.0, t - self._last_update)
        if self._last_armed != armed:
            self._remove_actions(ClearCondition.ON_DISARM)
            self._remove_actions(ClearCondition.ON_MODE_CHANGE_OR_DISARM)
            self.user_takeover_active = False
        user_intended_mode_updated = user_intended_mode_updated or self._last_user_intended_mode != user_intended_mode
        if user_intended_mode_updated or self.user_takeover_active:
            self._remove_actions(ClearCondition.ON_MODE_CHANGE_OR_DISARM)
        self._current_delay = max(0.0, self._current_delay - dt)  # updateDelay
        self._check_state_and_mode(t, armed, user_intended_mode, flags)
        self._remove_non_activated_actions()
        self._clear_delay_if_needed(flags)
        sel = self._get_selected_action(armed, user_intended_mode, flags, user_intended_mode_updated,
                                        rc_sticks_takeover_request)
        self._update_start_delay(dt, sel.delayed_action != Action.NONE)
        if sel.action > self.selected_action or (sel.action != Action.NONE and self._notification_required):
            self._notify_user(sel)
        self._notification_required = False
        self._last_user_intended_mode = sel.updated_user_intended_mode
        self.user_takeover_active = sel.user_takeover
        self.selected_action = sel.action
        self._last_update = t
        self._last_flags = replace(flags)
        self._last_armed = armed
        self._idle_key = key
        return self._last_user_intended_mode

    def _notify_user(self, sel: _Selected) -> None:
        if sel.action == Action.HOLD and sel.delayed_action != Action.NONE:
            self.notify(f"Failsafe activated: entering Hold for {int(self._current_delay + 0.5)} seconds")
        else:
            self.notify("Failsafe activated")

    def _update_start_delay(self, dt: float, delay_active: bool) -> None:
        """updateStartDelay: the start delay shrinks while a delay runs and grows back at a quarter of the rate."""
        assert self._current_start_delay is not None
        if delay_active:
            self._current_start_delay = max(0.0, self._current_start_delay - dt)
        else:
            self._current_start_delay = min(self._current_start_delay + dt / 4, self._fail_act_t())

    def _remove_actions(self, condition: ClearCondition) -> None:
        self.actions = [a for a in self.actions if a.state_failure or a.clear_condition != condition]

    def _remove_action(self, a: ActionOptions) -> None:
        """removeAction: drop it if it clears with its condition, else only mark the condition cleared."""
        if a.clear_condition == ClearCondition.WHEN_CONDITION_CLEARS:
            self.actions.remove(a)
        else:
            a.state_failure = False

    def _remove_non_activated_actions(self) -> None:
        for a in list(self.actions):
            if not a.activated:
                self._remove_action(a)
        for a in self.actions:
            a.activated = False

    def check_failsafe(self, caller_id: str, last_state_failure: bool, cur_state_failure: bool,
                       options: ActionOptions) -> bool:
        """FailsafeBase::checkFailsafe."""
        found = next((a for a in self.actions if a.id == caller_id), None)
        if cur_state_failure:
            if found is not None:
                found.state_failure = True
                found.activated = True
                found.action = options.action  # the action may change, the rest is kept
            else:
                a = replace(options, id=caller_id, state_failure=True, activated=True)
                if options.allow_user_takeover == Takeover.AUTO:
                    if self._fail_act_t() > 0.1:
                        if options.action != Action.WARN and self._current_delay == 0:
                            self._current_delay = self._current_start_delay or 0.0
                        a.allow_user_takeover = Takeover.ALWAYS
                    else:
                        a.allow_user_takeover = Takeover.ALWAYS_MODE_SWITCH_ONLY
                if options.action == Action.WARN:
                    self._notification_required = True
                if options.action >= Action.HOLD:  # not a fallback
                    self.user_takeover_active = False
                self.actions.append(a)
        elif last_state_failure and found is not None:
            self._remove_action(found)
        return cur_state_failure

    # ---------------------------------------------------------------------------------------------
    def _check_state_and_mode(self, t: float, armed: bool, uim: int, flags: FailsafeFlags) -> None:
        """Failsafe::checkStateAndMode for the emulated conditions."""
        if not self._was_armed and armed:
            self._manual_control_lost_at_arming = flags.manual_control_signal_lost
        elif not armed:
            self._manual_control_lost_at_arming = flags.manual_control_signal_lost
        self._was_armed = armed
        pv = self.params.values
        if not flags.manual_control_signal_lost:
            self._manual_control_lost_at_arming = False
        exc = int(pv["COM_RCL_EXCEPT"])
        ignored = ((uim == NavState.AUTO_MISSION and exc & 1) or (uim == NavState.AUTO_LOITER and exc & 2)
                   or (uim == NavState.OFFBOARD and exc & 4) or (uim == NavState.AUTO_TAKEOFF and exc & 2)
                   or self._manual_control_lost_at_arming)
        if int(pv["COM_RC_IN_MODE"]) != 4 and not ignored:
            act = _RCL_ACT.get(int(pv["NAV_RCL_ACT"]))
            opts = ActionOptions(cause=Cause.MANUAL_CONTROL_LOSS)
            if act is not None:
                opts.action, opts.clear_condition, opts.allow_user_takeover = act
            self.check_failsafe("manual_control_signal_lost", self._last_flags.manual_control_signal_lost,
                                flags.manual_control_signal_lost, opts)
        fallback = self.check_mode_fallback(flags, uim)
        self._last_state_mode_fallback = self.check_failsafe(
            "mode_fallback", self._last_state_mode_fallback, fallback != Action.NONE,
            ActionOptions(fallback, allow_user_takeover=Takeover.ALWAYS, can_be_deferred=False))

    def check_mode_fallback(self, flags: FailsafeFlags, uim: int) -> Action:
        """Failsafe::checkModeFallback (the user's intended mode is a local copy: not changed)."""
        pv = self.params.values
        action = Action.NONE
        if flags.offboard_control_signal_lost and REQUIREMENTS["offboard_signal"] & (1 << uim):
            action, uim = _OBL_ACT.get(int(pv["COM_OBL_RC_ACT"]), _OBL_ACT[0])
            if action == Action.DISARM:
                return action
        if int(pv["COM_POSCTL_NAVL"]) == 1:
            if uim == NavState.POSCTL and not mode_can_run(flags, uim):
                action, uim = Action.LAND, NavState.AUTO_LAND
                if not mode_can_run(flags, uim):
                    action, uim = Action.DESCEND, NavState.DESCEND
        else:
            if uim == NavState.POSCTL and not mode_can_run(flags, uim):
                action, uim = Action.FALLBACK_ALTCTRL, NavState.ALTCTL
            if uim == NavState.ALTCTL and not mode_can_run(flags, uim):
                action, uim = Action.FALLBACK_STAB, NavState.STAB
        if not mode_can_run(flags, uim):
            action = Action.RTL
        return action

    def _clear_delay_if_needed(self, flags: FailsafeFlags) -> None:
        if (self.selected_action > Action.HOLD or not mode_can_run(flags, NavState.AUTO_LOITER)
                or self.user_takeover_active):
            self._current_delay = 0.0

    def _get_selected_action(self, armed: bool, uim: int, flags: FailsafeFlags, uim_updated: bool,
                             rc_takeover: bool) -> _Selected:
        """FailsafeBase::getSelectedAction."""
        sel = _Selected(updated_user_intended_mode=uim)
        if self.selected_action == Action.TERMINATE:  # Terminate never clears
            sel.action = Action.TERMINATE
            return sel
        if not armed:
            return sel
        allow = Takeover.ALWAYS
        for a in self.actions:
            if a.allow_user_takeover > allow:
                allow = a.allow_user_takeover
            if a.action > sel.action:
                sel.action = a.action
                sel.cause = a.cause
        if (self._current_delay > 0 and not self.user_takeover_active and allow <= Takeover.ALWAYS_MODE_SWITCH_ONLY
                and sel.action not in (Action.DISARM, Action.TERMINATE)):
            sel.delayed_action = sel.action
            sel.action = Action.HOLD
            allow = Takeover.ALWAYS_MODE_SWITCH_ONLY
        want_switch = uim_updated and self.selected_action == sel.action
        want = want_switch or rc_takeover
        takeover_allowed = ((allow == Takeover.ALWAYS and (self.user_takeover_active or want))
                            or (allow == Takeover.ALWAYS_MODE_SWITCH_ONLY
                                and (self.user_takeover_active or want_switch)))
        if sel.action in (Action.HOLD, Action.RTL, Action.LAND, Action.DESCEND) and takeover_allowed:
            if not self.user_takeover_active and rc_takeover:
                sel.updated_user_intended_mode = NavState.POSCTL
            sel.action = Action.WARN
            sel.user_takeover = True
            sel.delayed_action = Action.NONE
            fb = self.check_mode_fallback(flags, mode_from_action(sel.action, sel.updated_user_intended_mode))
            if fb > sel.action:
                sel.action = fb
        # the fallback chain: each mode taken if it can run
        chain = (Action.FALLBACK_POSCTRL, Action.FALLBACK_ALTCTRL, Action.FALLBACK_STAB, Action.HOLD, Action.RTL,
                 Action.LAND, Action.DESCEND)
        if sel.action in chain:
            for a in chain[chain.index(sel.action):]:
                if mode_can_run(flags, mode_from_action(a, uim)):
                    sel.action = a
                    break
                sel.cause = Cause.GENERIC
            else:
                sel.action = Action.TERMINATE
        # UX: already landing (precision landing): no RTL (or Land)
        if sel.updated_user_intended_mode == NavState.AUTO_LAND and (
                Action.RTL in (sel.action, sel.delayed_action)) and mode_can_run(flags, NavState.AUTO_LAND):
            sel.action, sel.delayed_action = Action.WARN, Action.NONE
        if sel.updated_user_intended_mode == NavState.AUTO_PRECLAND and (
                {Action.RTL, Action.LAND} & {sel.action, sel.delayed_action}) and \
                mode_can_run(flags, NavState.AUTO_PRECLAND):
            sel.action, sel.delayed_action = Action.WARN, Action.NONE
        return sel
