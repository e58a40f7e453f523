"""PX4 commander's mode utilities (``src/modules/commander/ModeUtil``: ``mode_requirements.cpp``,
``control_mode.cpp``; ``px4_custom_mode.h``; ``src/lib/modes/standard_modes.hpp``): the navigation states,
their HEARTBEAT custom_mode, what each mode requires to run, and the controllers each enables
(``vehicle_control_mode``), from which HEARTBEAT's base_mode flags come.
"""

from __future__ import annotations

from .mavlink_main import mavlink

__all__ = [
    "CLIMB_RATE_MODES",
    "MAIN_MODE",
    "MANUAL_MODES",
    "NAV_INFO",
    "NAV_STATE_NAMES",
    "PREVENTS_ARMING",
    "REQUIREMENTS",
    "ControlMode",
    "NavState",
    "base_mode_flags",
    "control_mode",
    "custom_mode_of",
    "mode_name",
    "nav_state_from_custom_mode",
    "standard_mode",
]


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

#: nav_state -> (main mode, sub mode, base_mode flags of vehicle_control_mode, name); OFFBOARD's flags
#: depend on the setpoint kind (:func:`base_mode_flags`)
NAV_INFO: dict[int, tuple[int, int, int, str]] = {}

_NAMES = {NavState.MANUAL: (1, 0, "MANUAL"), NavState.ALTCTL: (2, 0, "ALTCTL"), NavState.POSCTL: (3, 0, "POSCTL"),
          NavState.ORBIT: (3, 1, "ORBIT"), NavState.AUTO_MISSION: (4, 4, "MISSION"),
          NavState.AUTO_LOITER: (4, 3, "HOLD"), NavState.AUTO_RTL: (4, 5, "RTL"),
          NavState.AUTO_TAKEOFF: (4, 2, "TAKEOFF"), NavState.AUTO_LAND: (4, 6, "LAND"),
          NavState.DESCEND: (4, 6, "DESCEND"), NavState.AUTO_FOLLOW_TARGET: (4, 8, "FOLLOW_TARGET"),
          NavState.AUTO_PRECLAND: (4, 9, "PRECLAND"), NavState.ACRO: (5, 0, "ACRO"),
          NavState.OFFBOARD: (6, 0, "OFFBOARD"), NavState.STAB: (7, 0, "STABILIZED"),
          NavState.TERMINATION: (1, 0, "TERMINATION")}

#: mode_util::nav_state_names (src/lib/modes/ui.hpp), as commander's messages name the modes
NAV_STATE_NAMES = {NavState.MANUAL: "Manual", NavState.ALTCTL: "Altitude", NavState.POSCTL: "Position",
                   NavState.AUTO_MISSION: "Mission", NavState.AUTO_LOITER: "Hold", NavState.AUTO_RTL: "Return",
                   NavState.ACRO: "Acro", NavState.DESCEND: "Descend", NavState.TERMINATION: "Termination",
                   NavState.OFFBOARD: "Offboard", NavState.STAB: "Stabilized", NavState.AUTO_TAKEOFF: "Takeoff",
                   NavState.AUTO_LAND: "Land", NavState.AUTO_FOLLOW_TARGET: "Follow Target",
                   NavState.AUTO_PRECLAND: "Precision Landing", NavState.ORBIT: "Orbit"}
#: Modes flown by the pilot's sticks (mode_req_manual_control).
MANUAL_MODES = frozenset({NavState.MANUAL, NavState.ALTCTL, NavState.POSCTL, NavState.ACRO, NavState.STAB})
#: Modes that prevent arming (mode_req_prevent_arming).
PREVENTS_ARMING = frozenset({NavState.AUTO_LAND, NavState.AUTO_RTL, NavState.DESCEND, NavState.AUTO_PRECLAND,
                             NavState.TERMINATION, NavState.AUTO_FOLLOW_TARGET, NavState.ORBIT})
#: Modes the built-in controller flies with a climb-rate loop (land detector "climb rate enabled").
CLIMB_RATE_MODES = frozenset({NavState.AUTO_LOITER, NavState.AUTO_LAND, NavState.DESCEND, NavState.AUTO_TAKEOFF,
                              NavState.AUTO_RTL, NavState.AUTO_PRECLAND})

# requirement names (failsafe_flags.mode_req_*) -> the nav states needing them (getModeRequirements for a
# rotary wing)
_A, _ATT, _LPOS, _LPOS_R, _GPOS, _ALT, _MIS, _OFB, _HOME, _WIND, _PREV, _MAN = (
    "angular_velocity", "attitude", "local_position", "local_position_relaxed", "global_position", "local_alt",
    "mission", "offboard_signal", "home_position", "wind_and_flight_time_compliance", "prevent_arming",
    "manual_control")
_REQ: dict[int, tuple[str, ...]] = {
    NavState.MANUAL: (_MAN,),
    NavState.ALTCTL: (_A, _ATT, _ALT, _MAN),
    NavState.POSCTL: (_A, _ATT, _ALT, _LPOS_R, _MAN),
    NavState.AUTO_MISSION: (_A, _ATT, _LPOS, _GPOS, _ALT, _MIS, _WIND),
    NavState.AUTO_LOITER: (_A, _ATT, _LPOS, _GPOS, _ALT, _WIND),
    NavState.AUTO_RTL: (_A, _ATT, _LPOS, _GPOS, _ALT, _HOME, _PREV),
    NavState.ACRO: (_A, _MAN),
    NavState.DESCEND: (_A, _ATT, _ALT, _PREV),
    NavState.TERMINATION: (_PREV,),
    NavState.OFFBOARD: (_A, _ATT, _OFB),
    NavState.STAB: (_A, _ATT, _MAN),
    NavState.AUTO_TAKEOFF: (_A, _ATT, _LPOS, _ALT),
    NavState.AUTO_LAND: (_A, _ATT, _ALT, _LPOS, _PREV),
    NavState.AUTO_FOLLOW_TARGET: (_A, _ATT, _LPOS, _ALT, _PREV, _WIND),
    NavState.AUTO_PRECLAND: (_A, _ATT, _LPOS, _ALT, _PREV),
    NavState.ORBIT: (_A, _ATT, _LPOS, _ALT, _PREV, _WIND),
}
#: requirement name -> bit mask over nav states (failsafe_flags.mode_req_<name>)
REQUIREMENTS: dict[str, int] = {}
for _nav, _names in _REQ.items():
    for _n in _names:
        REQUIREMENTS[_n] = REQUIREMENTS.get(_n, 0) | (1 << _nav)


class ControlMode:
    """vehicle_control_mode flags (the ones the emulator uses)."""

    MANUAL = 1
    AUTO = 2
    OFFBOARD = 4
    POSITION = 8
    VELOCITY = 16
    ALTITUDE = 32
    CLIMB_RATE = 64
    ACCELERATION = 128
    ATTITUDE = 256
    RATES = 512


_C = ControlMode
_POS_ALL = _C.POSITION | _C.VELOCITY | _C.ALTITUDE | _C.CLIMB_RATE | _C.ATTITUDE | _C.RATES
_CONTROL: dict[int, int] = {
    NavState.MANUAL: _C.MANUAL | _C.ATTITUDE | _C.RATES,
    NavState.STAB: _C.MANUAL | _C.ATTITUDE | _C.RATES,
    NavState.ALTCTL: _C.MANUAL | _C.ALTITUDE | _C.CLIMB_RATE | _C.ATTITUDE | _C.RATES,
    NavState.POSCTL: _C.MANUAL | _POS_ALL,
    NavState.ACRO: _C.MANUAL | _C.RATES,
    NavState.DESCEND: _C.AUTO | _C.CLIMB_RATE | _C.ATTITUDE | _C.RATES,
    NavState.TERMINATION: 0,
    NavState.AUTO_FOLLOW_TARGET: _POS_ALL,
    NavState.ORBIT: _POS_ALL,
}
for _nav in (NavState.AUTO_RTL, NavState.AUTO_LAND, NavState.AUTO_PRECLAND, NavState.AUTO_MISSION,
             NavState.AUTO_LOITER, NavState.AUTO_TAKEOFF):
    _CONTROL[_nav] = _C.AUTO | _POS_ALL
#: OFFBOARD's controllers per offboard_control_mode (the kind of the last setpoint)
_OFFBOARD_CONTROL = {"local": _C.OFFBOARD | _POS_ALL | _C.ACCELERATION,
                     "attitude": _C.OFFBOARD | _C.ATTITUDE | _C.RATES, "rates": _C.OFFBOARD | _C.RATES,
                     None: _C.OFFBOARD}


def control_mode(nav_state: int, offboard_kind: str | None = None) -> int:
    """getVehicleControlMode for a rotary wing: the ControlMode flags of a nav state (OFFBOARD's from the
    kind of its setpoint: "local", "attitude", "rates", None before any)."""
    if nav_state == NavState.OFFBOARD:
        return _OFFBOARD_CONTROL.get(offboard_kind, _C.OFFBOARD)
    return _CONTROL.get(nav_state, 0)


def base_mode_flags(nav_state: int, offboard_kind: str | None = None) -> int:
    """HEARTBEAT.base_mode's mode flags as streams/HEARTBEAT.hpp sets them from vehicle_control_mode:
    MANUAL_INPUT for manual control, STABILIZE for attitude control, AUTO | STABILIZE | GUIDED for auto."""
    cm = control_mode(nav_state, offboard_kind)
    flags = 0
    if cm & _C.MANUAL:
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if cm & _C.ATTITUDE:
        flags |= mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if cm & _C.AUTO:
        flags |= (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
                  | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED)
    return flags


for _nav, (_main, _sub, _name) in _NAMES.items():
    NAV_INFO[_nav] = (_main, _sub, base_mode_flags(_nav), _name)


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


def standard_mode(nav_state: int) -> int:
    """mode_util::getStandardModeFromNavState (MAV_STANDARD_MODE): RETURN_HOME 5, MISSION 7, LAND 8,
    TAKEOFF 9; NON_STANDARD 0 for every other nav state."""
    return {NavState.AUTO_RTL: 5, NavState.AUTO_MISSION: 7, NavState.AUTO_LAND: 8,
            NavState.AUTO_TAKEOFF: 9}.get(nav_state, 0)
