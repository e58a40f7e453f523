"""``offboard serve``'s engagement state machine (pure: no link, no clock; the service feeds it what PX4
reports and acts on the transitions it returns).

States:

* ``wait``: no autopilot yet, or its telemetry not valid (a booting PX4, a reboot): nothing sent.
* ``standby``: the vehicle is there but not armed in the air in another mode: nothing sent.
* ``shadow``: armed, in the air, in a mode other than OFFBOARD, no failsafe: the law runs in shadow and
  its setpoints are streamed, so that PX4 accepts the pilot's switch (PX4 ignores them outside OFFBOARD).
* ``engaged``: PX4 reports OFFBOARD while we stream: the mission is flown.
* ``holdoff``: PX4 left OFFBOARD by the pilot's (or a ground station's, or our own mission end's) choice:
  nothing is streamed for ``holdoff_s``, so that a bounced switch does not re-engage; then ``standby``.
* ``lockout``: an exit from OFFBOARD that the pilot did not command (PX4's failsafe, or our own safety
  action): nothing is streamed until the pilot has chosen another mode, or the vehicle has landed and
  disarmed.

Why the lockout: PX4 v1.15's offboard-loss failsafe is a mode fallback that clears when the condition
clears (commander/failsafe ``checkModeFallback``, ``ClearCondition::WhenConditionClears``): the user's
intended mode stays OFFBOARD, so setpoints that flow again take PX4 back to OFFBOARD by itself, with no
pilot action. How a companion tells the pilot's choice from a failsafe:

* CURRENT_MODE (PX4 builds with MAVLink's development dialect, SITL among them): ``intended_custom_mode``
  is ``vehicle_status.nav_state_user_intention``. A failsafe leaves it at OFFBOARD; the pilot's mode
  switch (RC or a ground station's command) changes it.
* Without CURRENT_MODE: HEARTBEAT's ``system_status`` is MAV_STATE_CRITICAL while armed with a failsafe
  action in effect (streams/HEARTBEAT.hpp); the pilot's own mode change ends the fallback (ACTIVE again).

A mode serve asked for itself (its safe action) changes the intention too, so it is remembered: it does
not count as the pilot's choice; another mode does. The pilot who re-selects the very mode serve asked
for cannot be told apart from serve's request: then only another mode, or landing, ends the lockout.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from ..link import OFFBOARD, PX4Mode

__all__ = ["Engagement", "ServeState", "Transition", "VehicleView"]


class ServeState(StrEnum):
    WAIT = "wait"
    STANDBY = "standby"
    SHADOW = "shadow"
    ENGAGED = "engaged"
    HOLDOFF = "holdoff"
    LOCKOUT = "lockout"


@dataclass(frozen=True)
class VehicleView:
    """What the machine reads from PX4: armed, in the air (EXTENDED_SYS_STATE IN_AIR, fresh), the mode
    flown (HEARTBEAT, or CURRENT_MODE's custom_mode when newer), HEARTBEAT's failsafe (system_status
    CRITICAL), CURRENT_MODE's intended mode (None when PX4 does not send it), and the vehicle time (s)."""

    armed: bool
    in_air: bool
    mode: PX4Mode
    failsafe: bool
    intended: PX4Mode | None
    t: float

    @property
    def offboard(self) -> bool:
        return self.mode == OFFBOARD

    @property
    def offboard_intended(self) -> bool:
        """The user's intention is still OFFBOARD while PX4 flies something else: a failsafe's fallback."""
        if self.intended is not None:
            return self.intended == OFFBOARD
        return self.failsafe


@dataclass(frozen=True)
class Transition:
    old: ServeState
    new: ServeState
    reason: str


class Engagement:
    """The states above; :meth:`update` gives the transition a view causes (None: stay). ``ready``
    tells whether serve can stream at all (valid telemetry, controller built, PX4's applied thrust known)."""

    def __init__(self, holdoff_s: float = 2.0) -> None:
        self.holdoff_s = float(holdoff_s)
        self.state = ServeState.WAIT
        self._holdoff_until = -1.0
        self._requested: PX4Mode | None = None  # the mode serve asked for when it locked out (its safe action)
        self._request_seen = False
        self.engagements = 0

    # ---- driven by the service -------------------------------------------------------------------
    def to(self, new: ServeState, reason: str) -> Transition:
        t = Transition(self.state, new, reason)
        self.state = new
        return t

    def connected(self) -> Transition | None:
        """Telemetry became valid (first time, or again after a reboot or a silence)."""
        if self.state == ServeState.WAIT:
            return self.to(ServeState.STANDBY, "telemetry valid")
        return None

    def lost(self, why: str) -> Transition | None:
        """Telemetry gone or the autopilot rebooted: back to waiting (a lockout ends with a reboot: the
        vehicle is on the ground, disarmed)."""
        if self.state == ServeState.WAIT:
            return None
        self._requested = None
        return self.to(ServeState.WAIT, why)

    def handback(self, t: float, reason: str) -> Transition:
        """Left OFFBOARD by a choice (the pilot's, a ground station's, or our own mission end)."""
        self._holdoff_until = t + self.holdoff_s
        return self.to(ServeState.HOLDOFF, reason)

    def lockout(self, reason: str, requested: PX4Mode | None = None) -> Transition:
        """An exit from OFFBOARD the pilot did not command; ``requested``: the mode serve asked for."""
        self._requested = requested
        self._request_seen = False
        return self.to(ServeState.LOCKOUT, reason)

    def forget_request(self) -> None:
        """The mode serve asked for did not take effect (refused, or PX4's own failsafe came first): any
        mode PX4 flies from now on is not serve's choice."""
        self._requested = None
        self._request_seen = False

    # ---- the rules -------------------------------------------------------------------------------
    def update(self, v: VehicleView, ready: bool = True) -> Transition | None:
        s = self.state
        if s == ServeState.WAIT:
            return None
        if s == ServeState.ENGAGED:
            if v.offboard and v.armed:
                return None
            if not v.armed:
                return self.to(ServeState.STANDBY, "PX4 disarmed")
            if v.offboard_intended:
                return self.lockout(f"PX4 left OFFBOARD in a failsafe (now {v.mode.name}, the intended mode still "
                                    "OFFBOARD)")
            return self.handback(v.t, f"PX4 now {v.mode.name}, not in a failsafe (the pilot's or a ground station's "
                                      "choice)")
        if s == ServeState.LOCKOUT:
            return self._lockout_update(v)
        if s == ServeState.HOLDOFF:
            if v.t < self._holdoff_until:
                return None
            return self.to(ServeState.STANDBY, f"hold-off of {self.holdoff_s:g} s over")
        if not v.armed:
            return self.to(ServeState.STANDBY, "disarmed") if s != ServeState.STANDBY else None
        if s == ServeState.SHADOW:
            if v.offboard:
                self.engagements += 1
                return self.to(ServeState.ENGAGED, f"PX4 in OFFBOARD: engagement {self.engagements}")
            if v.offboard_intended:
                return self.lockout(f"a failsafe with OFFBOARD still intended (PX4 flies {v.mode.name})")
            if not v.in_air:
                return self.to(ServeState.STANDBY, "on the ground")
            if not ready:
                return self.to(ServeState.STANDBY, "not ready to stream")
            return None
        # standby
        if v.offboard:
            return self.lockout("PX4 is in OFFBOARD on setpoints that are not ours: never taking over a flight "
                                "in progress")
        if v.offboard_intended:
            return self.lockout(f"a failsafe with OFFBOARD intended (PX4 flies {v.mode.name}): streaming would let "
                                "PX4 return to OFFBOARD by itself")
        if v.in_air and ready:
            return self.to(ServeState.SHADOW, f"armed in the air in {v.mode.name}: shadow stream on, ready for the "
                           "pilot's switch to OFFBOARD")
        return None

    def _lockout_update(self, v: VehicleView) -> Transition | None:
        if not v.armed:
            self._requested = None
            return self.to(ServeState.STANDBY, "lockout over: the vehicle is disarmed")
        req = self._requested
        if req is not None and not self._request_seen:
            if (v.intended == req) if v.intended is not None else (v.mode == req and not v.failsafe):
                self._request_seen = True  # from now on that mode is serve's choice, not the pilot's
        if v.offboard:
            return None  # PX4 in OFFBOARD on somebody's setpoints, or its stale proof of life: hands off
        if v.offboard_intended:
            return None
        chosen = v.intended if v.intended is not None else v.mode
        if req is not None and self._request_seen and chosen == req:
            return None
        self._requested = None
        self._holdoff_until = v.t + self.holdoff_s
        return self.to(ServeState.HOLDOFF, f"lockout over: the pilot chose {chosen.name}")
