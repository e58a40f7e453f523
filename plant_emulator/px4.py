"""PX4's behaviour as a companion computer sees it over MAVLink, on top of a simulated :class:`Vehicle`.

Written from PX4's source (v1.14/v1.15: ``mavlink_receiver.cpp``, ``Commander.cpp``,
``UserModeIntention.cpp``, ``offboardCheck.cpp``, ``MulticopterLandDetector.cpp``, the failsafe
framework) and docs/NOTES-px4.md. No sockets and no clocks here: the server feeds decoded messages and
the simulated time in, and sends out the encoded bytes this module produces.

What is modelled
----------------
* Identity: sysid 1 / compid 1, MAV_AUTOPILOT_PX4, type from param MAV_TYPE (2 = quadrotor), MAVLink 2.
* Navigation states with PX4's numbering and HEARTBEAT ``custom_mode`` layout (main mode bits 16-23,
  sub mode bits 24-31), base_mode flags as PX4's ``get_mavlink_navigation_mode`` sets them, and
  system_status STANDBY (disarmed) / ACTIVE (armed) / CRITICAL (armed, failsafe active).
* User mode intention like ``UserModeIntention::change``: while disarmed every mode change is
  accepted; while armed the mode must be able to run (OFFBOARD needs a proof of life younger than
  COM_OF_LOSS_T; manual modes need RC, which the emulator never has; Mission needs a mission, never
  uploaded). Arming is refused in a mode that cannot run or that prevents arming (Land, RTL, ...).
* Commands (COMMAND_LONG and COMMAND_INT) with the ack results of PX4's code paths, see
  :meth:`Px4._command`. Commands addressed to another system are ignored without an ack (PX4 >= 1.14);
  broadcast target_system 0 is accepted only for REQUEST_AUTOPILOT_CAPABILITIES and
  REQUEST_PROTOCOL_VERSION, as in PX4's ``evaluate_target_ok``; setpoint messages accept 0.
* SET_ATTITUDE_TARGET with PX4's type_mask semantics; SET_POSITION_TARGET_LOCAL_NED (LOCAL_NED frame)
  tracked by the built-in position controller. Every accepted setpoint message is a proof of life,
  in any mode; setpoints are applied only in OFFBOARD.
* Offboard loss (COM_OF_LOSS_T) -> COM_OBL_RC_ACT, with PX4's COM_FAIL_ACT_T hold delay before Land /
  RTL; the failsafe clears on a mode change or disarm (``ClearCondition::OnModeChangeOrDisarm``).
* PX4's multicopter land detector (ground contact -> maybe landed -> landed, each LNDMC_TRIG_TIME / 3)
  and auto-disarm (COM_DISARM_LAND after a landing, COM_DISARM_PRFLT without take-off).
* A small cascaded controller (position P -> velocity PID -> thrust vector -> attitude P -> body
  rates) with PX4's default gains for Hold, Land, Takeoff, RTL, offboard attitude and offboard
  position/velocity setpoints. Its rates go to the vehicle's rate loop, its normalized thrust through
  THR_MDL_FAC and the rotors' curve.
* An empty mission/fence/rally plan (MISSION_REQUEST_LIST -> MISSION_COUNT 0; uploads are refused with
  MAV_MISSION_UNSUPPORTED), so ground stations finish their initial sync.
* Parameters with PX4's bytewise encoding of INT32 values, the param protocol, TIMESYNC, PING, the
  stream scheduler (SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL / REQUEST_MESSAGE), AUTOPILOT_VERSION,
  HOME_POSITION, STATUSTEXT for denials and failsafes.
"""

from __future__ import annotations

import logging
import math
import os
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from .actuators import motor_command_from_rel, rel_from_motor_command, thrust_n_to_normalized  # noqa: E402
from .vehicle import Vehicle  # noqa: E402

__all__ = [
    "MAIN_MODE",
    "NavState",
    "ParamStore",
    "Px4",
    "Px4Config",
    "Px4Status",
    "crc_x25",
    "custom_mode_of",
    "mavlink",
    "mode_name",
    "nav_state_from_custom_mode",
]

_log = logging.getLogger("plant_emulator.px4")

SYSID = 1
COMPID = 1
FORCE_DISARM_MAGIC = 21196

# Result codes (MAV_RESULT)
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED

# Landed states (MAV_LANDED_STATE)
LANDED_ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
LANDED_IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
LANDED_TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
LANDED_LANDING = mavlink.MAV_LANDED_STATE_LANDING

MSG_ATTITUDE_QUATERNION = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
MSG_SET_ATTITUDE_TARGET = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET

_NAN = float("nan")
_EPS_T = 1e-9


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
_SUB_AUTO = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6, "FOLLOW_TARGET": 8,
             "PRECLAND": 9}

_AUTO_FLAGS = (mavlink.MAV_MODE_FLAG_AUTO_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
               | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED)
_MANUAL = mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_STAB = mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
_GUIDED = mavlink.MAV_MODE_FLAG_GUIDED_ENABLED

# nav_state -> (main mode, sub mode, base_mode flags, name)
_NAV_INFO: dict[int, tuple[int, int, int, str]] = {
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
_PREVENTS_ARMING = {NavState.AUTO_LAND, NavState.AUTO_RTL, NavState.DESCEND, NavState.AUTO_PRECLAND,
                    NavState.TERMINATION, NavState.AUTO_FOLLOW_TARGET}
#: Modes that need manual control input (RC / joystick) - never available in the emulator.
_NEEDS_RC = {NavState.MANUAL, NavState.ALTCTL, NavState.POSCTL, NavState.ORBIT, NavState.ACRO, NavState.STAB}
#: Modes the built-in controller flies with a climb-rate loop (land detector "climb rate enabled").
_CLIMB_RATE_MODES = {NavState.AUTO_LOITER, NavState.AUTO_LAND, NavState.DESCEND, NavState.AUTO_TAKEOFF,
                     NavState.AUTO_RTL, NavState.AUTO_PRECLAND}


def custom_mode_of(nav_state: int) -> int:
    """HEARTBEAT custom_mode of a nav state: main mode << 16 | sub mode << 24."""
    main, sub, _, _ = _NAV_INFO.get(nav_state, (0, 0, 0, "?"))
    return (main << 16) | (sub << 24)


def mode_name(nav_state: int) -> str:
    """Short name of a nav state (HOLD, OFFBOARD, LAND, ...)."""
    return _NAV_INFO.get(nav_state, (0, 0, 0, f"NAV{nav_state}"))[3]


def nav_state_from_custom_mode(custom_mode: int) -> int | None:
    """The nav state a HEARTBEAT custom_mode denotes (None if unknown)."""
    main = (custom_mode >> 16) & 0xFF
    sub = (custom_mode >> 24) & 0xFF
    for nav, (m, s, _, _) in _NAV_INFO.items():
        if m == main and s == sub and nav not in (NavState.DESCEND, NavState.TERMINATION):
            return nav
    return None


def _f(x: Any, default: float = _NAN) -> float:
    """float(x), NaN-safe (returns default for None or non-numbers)."""
    try:
        return float(x)
    except (TypeError, ValueError):
        return default


def _c_int(x: float) -> int:
    """Emulates a C float->int cast on x86 for the values PX4 casts: NaN/inf -> 0, else truncation."""
    if not math.isfinite(x):
        return 0
    if abs(x) >= 2**31:
        return 0
    return int(x)


def _lround(x: float) -> int | None:
    """lroundf(), None for NaN/inf."""
    if not math.isfinite(x):
        return None
    return int(math.floor(abs(x) + 0.5)) * (1 if x >= 0 else -1)


# --------------------------------------------------------------------------------------------------
# Quaternion helpers (pure floats: they run at the control rate)
# --------------------------------------------------------------------------------------------------


def _qmul(a: tuple[float, ...], b: tuple[float, ...]) -> tuple[float, float, float, float]:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def _qrot_inv(q: tuple[float, ...], v: tuple[float, float, float]) -> tuple[float, float, float]:
    """R(q)^T v: a NED vector into the body frame."""
    w, x, y, z = q
    vx, vy, vz = v
    # R columns/rows from the unit quaternion (body -> NED)
    r00 = 1 - 2 * (y * y + z * z)
    r01 = 2 * (x * y - w * z)
    r02 = 2 * (x * z + w * y)
    r10 = 2 * (x * y + w * z)
    r11 = 1 - 2 * (x * x + z * z)
    r12 = 2 * (y * z - w * x)
    r20 = 2 * (x * z - w * y)
    r21 = 2 * (y * z + w * x)
    r22 = 1 - 2 * (x * x + y * y)
    return (r00 * vx + r10 * vy + r20 * vz, r01 * vx + r11 * vy + r21 * vz, r02 * vx + r12 * vy + r22 * vz)


def _euler(q: tuple[float, ...]) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) of a body->NED quaternion."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    sp = 2 * (w * y - z * x)
    pitch = math.copysign(math.pi / 2, sp) if abs(sp) >= 1 else math.asin(sp)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _quat_from_rotmat(r: list[list[float]]) -> tuple[float, float, float, float]:
    tr = r[0][0] + r[1][1] + r[2][2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    elif r[0][0] > r[1][1] and r[0][0] > r[2][2]:
        s = math.sqrt(1.0 + r[0][0] - r[1][1] - r[2][2]) * 2
        q = ((r[2][1] - r[1][2]) / s, 0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s)
    elif r[1][1] > r[2][2]:
        s = math.sqrt(1.0 + r[1][1] - r[0][0] - r[2][2]) * 2
        q = ((r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s)
    else:
        s = math.sqrt(1.0 + r[2][2] - r[0][0] - r[1][1]) * 2
        q = ((r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s)
    n = math.sqrt(sum(c * c for c in q))
    q = tuple(c / n for c in q)
    return q if q[0] >= 0 else (-q[0], -q[1], -q[2], -q[3])  # type: ignore[return-value]


def _quat_from_body_z_yaw(bz: tuple[float, float, float], yaw: float) -> tuple[float, float, float, float]:
    """PX4's bodyzToAttitude: the attitude whose body z axis is bz (unit, NED) with heading yaw."""
    yc = (-math.sin(yaw), math.cos(yaw), 0.0)
    bx = (yc[1] * bz[2] - yc[2] * bz[1], yc[2] * bz[0] - yc[0] * bz[2], yc[0] * bz[1] - yc[1] * bz[0])
    n = math.sqrt(bx[0] ** 2 + bx[1] ** 2 + bx[2] ** 2)
    if n < 1e-6:  # thrust horizontal and along the heading's y axis: any x will do
        bx = (1.0, 0.0, 0.0)
    else:
        bx = (bx[0] / n, bx[1] / n, bx[2] / n)
    by = (bz[1] * bx[2] - bz[2] * bx[1], bz[2] * bx[0] - bz[0] * bx[2], bz[0] * bx[1] - bz[1] * bx[0])
    r = [[bx[0], by[0], bz[0]], [bx[1], by[1], bz[1]], [bx[2], by[2], bz[2]]]
    return _quat_from_rotmat(r)


# --------------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------------

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32

#: (name, type, default) in PX4's order-independent form; MPC_THR_HOVER and THR_MDL_FAC come from the
#: scenario. COM_OBL_RC_ACT defaults to 5 (Hold) here - PX4's default is 0 (Position, which without RC
#: descends); a companion-only setup sets 5 (see NOTES-px4.md).
_PARAM_DEFS: tuple[tuple[str, int, float], ...] = (
    ("COM_OF_LOSS_T", REAL32, 1.0),
    ("COM_OBL_RC_ACT", INT32, 5),
    ("COM_FAIL_ACT_T", REAL32, 5.0),
    ("COM_DISARM_LAND", REAL32, 2.0),
    ("COM_DISARM_PRFLT", REAL32, 10.0),
    ("COM_RC_IN_MODE", INT32, 0),
    ("NAV_DLL_ACT", INT32, 0),
    ("NAV_RCL_ACT", INT32, 2),
    ("MAV_FWDEXTSP", INT32, 1),
    ("MAV_TYPE", INT32, mavlink.MAV_TYPE_QUADROTOR),
    ("MAV_SYS_ID", INT32, SYSID),
    ("MAV_COMP_ID", INT32, COMPID),
    ("SYS_AUTOSTART", INT32, 10040),
    ("MPC_THR_HOVER", REAL32, 0.5),
    ("THR_MDL_FAC", REAL32, 0.0),
    ("MPC_THR_MIN", REAL32, 0.12),
    ("MPC_THR_MAX", REAL32, 1.0),
    ("MPC_MANTHR_MIN", REAL32, 0.08),
    ("MPC_TILTMAX_AIR", REAL32, 45.0),
    ("MPC_XY_P", REAL32, 0.95),
    ("MPC_Z_P", REAL32, 1.0),
    ("MPC_XY_VEL_P_ACC", REAL32, 1.8),
    ("MPC_XY_VEL_I_ACC", REAL32, 0.4),
    ("MPC_XY_VEL_D_ACC", REAL32, 0.2),
    ("MPC_Z_VEL_P_ACC", REAL32, 4.0),
    ("MPC_Z_VEL_I_ACC", REAL32, 2.0),
    ("MPC_Z_VEL_D_ACC", REAL32, 0.0),
    ("MPC_XY_VEL_MAX", REAL32, 12.0),
    ("MPC_XY_CRUISE", REAL32, 5.0),
    ("MPC_Z_VEL_MAX_UP", REAL32, 3.0),
    ("MPC_Z_VEL_MAX_DN", REAL32, 1.5),
    ("MPC_Z_V_AUTO_DN", REAL32, 1.5),
    ("MPC_LAND_SPEED", REAL32, 0.7),
    ("MPC_LAND_ALT1", REAL32, 10.0),
    ("MPC_LAND_ALT2", REAL32, 5.0),
    ("MPC_TKO_SPEED", REAL32, 1.5),
    ("MIS_TAKEOFF_ALT", REAL32, 2.5),
    ("MC_ROLL_P", REAL32, 6.5),
    ("MC_PITCH_P", REAL32, 6.5),
    ("MC_YAW_P", REAL32, 2.8),
    ("MC_ROLLRATE_MAX", REAL32, 220.0),
    ("MC_PITCHRATE_MAX", REAL32, 220.0),
    ("MC_YAWRATE_MAX", REAL32, 200.0),
    ("LNDMC_TRIG_TIME", REAL32, 1.0),
    ("LNDMC_Z_VEL_MAX", REAL32, 0.5),
    ("LNDMC_XY_VEL_MAX", REAL32, 1.5),
    ("LNDMC_ROT_MAX", REAL32, 20.0),
)


def _float_bits_from_int(v: int) -> float:
    """PX4's bytewise encoding: the int32's bytes reinterpreted as the float field."""
    return struct.unpack("<f", struct.pack("<i", int(v)))[0]


def _int_from_float_bits(f: float) -> int:
    return struct.unpack("<i", struct.pack("<f", f))[0]


try:  # pymavlink's optional C CRC (installed with it here); fall back to binascii
    from fastcrc import crc16 as _fastcrc16

    def crc_x25(data: bytes) -> int:
        """MAVLink's CRC-16/MCRF4XX."""
        return _fastcrc16.mcrf4xx(data, 0xFFFF)
except ImportError:  # pragma: no cover
    import binascii

    _REV8 = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))

    def crc_x25(data: bytes) -> int:
        """MAVLink's CRC-16/MCRF4XX."""
        c = binascii.crc_hqx(data.translate(_REV8), 0xFFFF)  # reflected CCITT = MCRF4XX
        return _REV8[c & 0xFF] << 8 | _REV8[c >> 8]


class FrameEncoder:
    """MAVLink 2 framing for one system/component with one sequence counter.

    :meth:`pack` frames a pymavlink message object; :meth:`fast` frames a message class from its
    field values in wire order (arrays flattened), skipping pymavlink's object construction (about
    3x cheaper; used for the high-rate streams). Both produce identical bytes (tests check this).
    """

    def __init__(self, mav: Any) -> None:
        self.mav = mav
        self._meta: dict[type, tuple[struct.Struct, bytes, int]] = {}

    def pack(self, msg: Any) -> bytes:
        mav = self.mav
        data = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        mav.total_packets_sent += 1
        return bytes(data)

    def fast(self, cls: type, *values: Any) -> bytes:
        meta = self._meta.get(cls)
        if meta is None:
            meta = (cls.unpacker, bytes((cls.crc_extra,)), cls.id)  # type: ignore[attr-defined]
            self._meta[cls] = meta
        st, extra, mid = meta
        payload = st.pack(*values).rstrip(b"\x00") or b"\x00"
        mav = self.mav
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        mav.total_packets_sent += 1
        hdr = bytes((0xFD, len(payload), 0, 0, seq, mav.srcSystem, mav.srcComponent, mid & 0xFF, (mid >> 8) & 0xFF,
                     mid >> 16))
        crc = crc_x25(hdr[1:] + payload + extra)
        return hdr + payload + bytes((crc & 0xFF, crc >> 8))


class ParamStore:
    """The emulator's parameters (names <= 16 chars, INT32 or REAL32), in a fixed order (the index).

    Values are Python floats for REAL32 and ints for INT32. :meth:`wire_value` gives the float that
    goes into PARAM_VALUE.param_value (bytewise for INT32, as PX4 does).
    """

    def __init__(self, defaults: tuple[tuple[str, int, float], ...] = _PARAM_DEFS) -> None:
        self._names: list[str] = []
        self._types: dict[str, int] = {}
        self._values: dict[str, float | int] = {}
        for name, typ, default in defaults:
            self.add(name, typ, default)

    def add(self, name: str, typ: int, value: float) -> None:
        """Declare a parameter (appended to the index)."""
        if name in self._types:
            raise ValueError(f"parameter {name} declared twice")
        if len(name) > 16:
            raise ValueError(f"parameter name {name!r} longer than 16 characters")
        self._names.append(name)
        self._types[name] = typ
        self._values[name] = int(value) if typ == INT32 else float(value)

    @property
    def values(self) -> dict[str, float | int]:
        """The live name -> value mapping (read-only use: fast access from the control loop)."""
        return self._values

    def __contains__(self, name: object) -> bool:
        return name in self._types

    def __getitem__(self, name: str) -> float | int:
        return self._values[name]

    def get(self, name: str, default: float = _NAN) -> float:
        v = self._values.get(name)
        return default if v is None else v

    def set(self, name: str, value: float) -> None:
        """Set by Python value (int params are rounded). Raises KeyError / ValueError."""
        if name not in self._types:
            raise KeyError(name)
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"{name}: value must be finite, got {value!r}")
        self._values[name] = int(round(v)) if self._types[name] == INT32 else v

    @property
    def names(self) -> list[str]:
        return list(self._names)

    def index(self, name: str) -> int:
        return self._names.index(name)

    def type(self, name: str) -> int:
        return self._types[name]

    def wire_value(self, name: str) -> float:
        v = self._values[name]
        return _float_bits_from_int(int(v)) if self._types[name] == INT32 else float(v)

    def set_from_wire(self, name: str, wire: float) -> None:
        """Set from a PARAM_SET float, decoded by the parameter's own type (bytewise for INT32, as
        PX4 does: a client sending 5.0 as a C-cast float sets 1084227584)."""
        if self._types[name] == INT32:
            self._values[name] = _int_from_float_bits(float(wire))
        else:
            v = float(wire)
            if not math.isfinite(v):
                raise ValueError(f"{name}: non-finite value")
            # round-trip through float32 like PX4's storage
            self._values[name] = struct.unpack("<f", struct.pack("<f", v))[0]

    def __len__(self) -> int:
        return len(self._names)

    def hash(self) -> int:
        """A 32-bit hash of names and values (PX4's _HASH_CHECK is a CRC32 of the same idea)."""
        import zlib

        crc = 0
        for n in self._names:
            crc = zlib.crc32(n.encode() + struct.pack("<f", self.wire_value(n)), crc)
        return crc & 0xFFFFFFFF


# --------------------------------------------------------------------------------------------------
# Configuration, status
# --------------------------------------------------------------------------------------------------


@dataclass
class Px4Config:
    """Emulator settings that are not PX4 parameters.

    ready_delay_s: simulated time until the emulated estimator is ready (before: arming is
        TEMPORARILY_REJECTED, LOCAL_POSITION_NED / ODOMETRY / GLOBAL_POSITION_INT / HOME are not sent).
    local_z_offset_m: added to the reported local z (LOCAL_POSITION_NED, ODOMETRY, HOME x/y/z); PX4
        SITL shows +1.0..+1.6 m at rest; 0 reports the simulator's z (ground at the scenario's ground z).
    origin_lat_deg, origin_lon_deg, origin_alt_m: the EKF origin (default PX4 SITL's Zurich origin).
    control_hz: rate of the autopilot's own loop (state machine, land detector, built-in controller).
    max_stream_hz: upper limit of SET_MESSAGE_INTERVAL (the physics rate).
    flight_sw_version: (major, minor, patch) reported in AUTOPILOT_VERSION.
    accept_broadcast_commands: also accept COMMAND_LONG / COMMAND_INT with target_system 0. PX4 does
        not (``evaluate_target_ok`` wants its own system id except for REQUEST_AUTOPILOT_CAPABILITIES and
        REQUEST_PROTOCOL_VERSION), so the default is False: a client that works here works on PX4.
    """

    ready_delay_s: float = 1.0
    local_z_offset_m: float = 0.0
    origin_lat_deg: float = 47.397742
    origin_lon_deg: float = 8.545594
    origin_alt_m: float = 488.0
    control_hz: float = 250.0
    max_stream_hz: float = 1000.0
    flight_sw_version: tuple[int, int, int] = (1, 15, 2)
    accept_broadcast_commands: bool = False


@dataclass(frozen=True)
class Px4Status:
    """A snapshot of the autopilot state.

    mode: name of the reported nav state (HOLD, OFFBOARD, LAND, ...); user_mode: the user intention
    (differs from mode during a failsafe); altitude_m: height above the ground (m, up positive).
    """

    t: float
    mode: str
    nav_state: int
    custom_mode: int
    user_mode: str
    armed: bool
    landed_state: int
    failsafe: bool
    ready: bool
    altitude_m: float
    position_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    thrust: float
    offboard_age_s: float


@dataclass
class _Meas:
    """Measurement as floats (converted once per simulated instant)."""

    t: float
    pos: tuple[float, float, float]
    vel: tuple[float, float, float]
    q: tuple[float, float, float, float]
    rates: tuple[float, float, float]
    f_body: tuple[float, float, float]
    acc: tuple[float, float, float]
    landed: bool


@dataclass
class _Stream:
    name: str
    msgid: int
    default_hz: float
    build: Callable[[float, _Meas], bytes | None]
    interval: float = 0.0  # s; 0 = disabled
    next_due: float = 0.0
    needs_position: bool = False


@dataclass
class _OffboardSetpoint:
    kind: str  # "rates" | "attitude" | "local"
    t: float
    rates: tuple[float, float, float | None] = (0.0, 0.0, None)
    thrust: float = 0.0
    q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    yaw_rate: float | None = None
    pos: tuple[float | None, float | None, float | None] = (None, None, None)
    vel: tuple[float | None, float | None, float | None] = (None, None, None)
    acc: tuple[float | None, float | None, float | None] = (None, None, None)
    yaw: float | None = None
    type_mask: int = 0


@dataclass
class _LandDetector:
    """PX4's MulticopterLandDetector, condensed. States start landed (PX4 boots landed)."""

    ground_contact: bool = True
    maybe_landed: bool = True
    landed: bool = True
    _gc_since: float | None = None
    _ml_since: float | None = None
    _l_since: float | None = None

    @staticmethod
    def _hyst(state: bool, raw: bool, since: float | None, t: float, delay: float) -> tuple[bool, float | None]:
        """false->true after `delay` of raw true; true->false immediately."""
        if raw == state:
            return state, None
        if not raw:
            return False, None
        if since is None:
            since = t
        if t - since >= delay - _EPS_T:
            return True, None
        return state, since

    def force_landed(self) -> None:
        self.ground_contact = self.maybe_landed = self.landed = True
        self._gc_since = self._ml_since = self._l_since = None

    def update(self, t: float, params: ParamStore, thrust: float, vel: tuple[float, float, float],
               rates: tuple[float, float, float], climb_rate_mode: bool, in_descend: bool) -> None:
        pv = params.values
        trig = max(0.0, pv["LNDMC_TRIG_TIME"]) / 3.0
        thr_min = pv["MPC_THR_MIN"]
        hover = pv["MPC_THR_HOVER"]
        maybe = self.maybe_landed
        zmax = pv["LNDMC_Z_VEL_MAX"] * (2.5 if maybe else 1.0)
        vertical = abs(vel[2]) > zmax
        horizontal = math.hypot(vel[0], vel[1]) > pv["LNDMC_XY_VEL_MAX"]
        low_thrust = thrust <= thr_min + (hover - thr_min) * 0.3
        gc = low_thrust
        if climb_rate_mode and not maybe and not self.landed:
            gc = gc and in_descend
        gc = gc and not horizontal and not vertical
        hyst = self._hyst
        self.ground_contact, self._gc_since = hyst(self.ground_contact, gc, self._gc_since, t, trig)
        if climb_rate_mode:
            min_thr = thr_min + (hover - thr_min) * 0.1
        else:
            min_thr = pv["MPC_MANTHR_MIN"] + 0.01
        rot_max = math.radians(pv["LNDMC_ROT_MAX"]) * (2.5 if maybe else 1.0)
        ml = thrust <= min_thr and math.hypot(rates[0], rates[1]) <= rot_max and self.ground_contact
        self.maybe_landed, self._ml_since = hyst(maybe, ml, self._ml_since, t, trig)
        self.landed, self._l_since = hyst(self.landed, self.maybe_landed, self._l_since, t, trig)


class _PositionControl:
    """PX4-like cascade with the MPC_* / MC_* gains from the parameter store."""

    def __init__(self) -> None:
        self.int_v = [0.0, 0.0, 0.0]

    def reset(self) -> None:
        self.int_v = [0.0, 0.0, 0.0]

    def velocity_setpoint(self, p: ParamStore, m: _Meas, pos_sp: tuple[float | None, ...],
                          vel_ff: tuple[float | None, ...]) -> list[float | None]:
        kxy = p.get("MPC_XY_P", 0.95)
        kz = p.get("MPC_Z_P", 1.0)
        vsp: list[float | None] = [None, None, None]
        for i in range(3):
            ps, vf = pos_sp[i], vel_ff[i]
            if ps is not None:
                vsp[i] = (kxy if i < 2 else kz) * (ps - m.pos[i]) + (vf if vf is not None else 0.0)
            elif vf is not None:
                vsp[i] = vf
        # limits
        vxy_max = p.get("MPC_XY_VEL_MAX", 12.0)
        if vsp[0] is not None and vsp[1] is not None:
            n = math.hypot(vsp[0], vsp[1])
            if n > vxy_max:
                vsp[0] *= vxy_max / n
                vsp[1] *= vxy_max / n
        if vsp[2] is not None:
            vsp[2] = min(max(vsp[2], -p.get("MPC_Z_VEL_MAX_UP", 3.0)), p.get("MPC_Z_VEL_MAX_DN", 1.5))
        return vsp

    def update(self, p: ParamStore, m: _Meas, dt: float, vel_sp: list[float | None],
               acc_ff: tuple[float | None, ...], yaw_sp: float, yaw_rate_ff: float,
               integrate: bool = True) -> tuple[tuple[float, float, float], float]:
        """One step: velocity setpoint (None per axis: no velocity control on that axis, acceleration
        feed-forward only) -> (body rates rad/s, normalized thrust)."""
        g = 9.81
        kp = (p.get("MPC_XY_VEL_P_ACC", 1.8), p.get("MPC_XY_VEL_P_ACC", 1.8), p.get("MPC_Z_VEL_P_ACC", 4.0))
        ki = (p.get("MPC_XY_VEL_I_ACC", 0.4), p.get("MPC_XY_VEL_I_ACC", 0.4), p.get("MPC_Z_VEL_I_ACC", 2.0))
        kd = (p.get("MPC_XY_VEL_D_ACC", 0.2), p.get("MPC_XY_VEL_D_ACC", 0.2), p.get("MPC_Z_VEL_D_ACC", 0.0))
        acc = [0.0, 0.0, 0.0]
        for i in range(3):
            a_ff = acc_ff[i] if acc_ff[i] is not None else 0.0
            vs = vel_sp[i]
            if vs is None:
                acc[i] = a_ff
                continue
            e = vs - m.vel[i]
            if integrate:
                self.int_v[i] = min(max(self.int_v[i] + e * dt, -5.0), 5.0)
            acc[i] = kp[i] * e + ki[i] * self.int_v[i] - kd[i] * m.acc[i] + a_ff
        hover = min(max(p.get("MPC_THR_HOVER", 0.5), 0.05), 0.95)
        # specific force wanted (NED): f = a - g e_z ; thrust along -body z
        fx, fy, fz = acc[0], acc[1], min(acc[2] - g, -0.1 * g)  # never ask for less than 10 % of g up
        tilt_max = math.radians(min(max(p.get("MPC_TILTMAX_AIR", 45.0), 1.0), 89.0))
        fxy = math.hypot(fx, fy)
        fxy_max = -fz * math.tan(tilt_max)
        if fxy > fxy_max and fxy > 0:
            fx *= fxy_max / fxy
            fy *= fxy_max / fxy
        n = math.sqrt(fx * fx + fy * fy + fz * fz)
        bz = (-fx / n, -fy / n, -fz / n)
        thrust = n * hover / g
        thrust = min(max(thrust, p.get("MPC_THR_MIN", 0.12)), p.get("MPC_THR_MAX", 1.0))
        q_des = _quat_from_body_z_yaw(bz, yaw_sp)
        return attitude_rates(p, m.q, q_des, yaw_rate_ff), thrust


def attitude_rates(p: ParamStore, q: tuple[float, ...], q_des: tuple[float, ...],
                   yaw_rate_ff: float = 0.0) -> tuple[float, float, float]:
    """PX4's attitude P controller (without yaw de-prioritisation): body rates from the error
    quaternion q^-1 q_des, limited by MC_*RATE_MAX."""
    qe = _qmul((q[0], -q[1], -q[2], -q[3]), q_des)
    s = 2.0 if qe[0] >= 0 else -2.0
    gains = (p.get("MC_ROLL_P", 6.5), p.get("MC_PITCH_P", 6.5), p.get("MC_YAW_P", 2.8))
    lim = (math.radians(p.get("MC_ROLLRATE_MAX", 220.0)), math.radians(p.get("MC_PITCHRATE_MAX", 220.0)),
           math.radians(p.get("MC_YAWRATE_MAX", 200.0)))
    ff_b = _qrot_inv(q, (0.0, 0.0, yaw_rate_ff)) if yaw_rate_ff else (0.0, 0.0, 0.0)
    out = []
    for i in range(3):
        r = gains[i] * s * qe[i + 1] + ff_b[i]
        out.append(min(max(r, -lim[i]), lim[i]))
    return out[0], out[1], out[2]


# --------------------------------------------------------------------------------------------------
# The autopilot
# --------------------------------------------------------------------------------------------------


class Px4:
    """PX4 emulation around a :class:`Vehicle`.

    Args:
        vehicle: the simulated airframe (its scenario gives MPC_THR_HOVER and THR_MDL_FAC).
        params: overrides of parameter defaults, ``{"COM_OBL_RC_ACT": 4, ...}`` (unknown names raise
            KeyError).
        config: emulator settings.
        stream_suppressed: ``f(stream_name, t) -> bool`` for sensor dropout windows.

    The server drives it: :meth:`handle` for each received message, :meth:`on_time` at each event
    instant (returns the datagrams due, each as ``(msgid, bytes)``), :meth:`next_event_time` for the
    scheduler, :meth:`take_outbox` for replies produced by :meth:`handle`.
    """

    def __init__(self, vehicle: Vehicle, params: Mapping[str, float] | None = None,
                 config: Px4Config | None = None,
                 stream_suppressed: Callable[[str, float], bool] | None = None) -> None:
        self.vehicle = vehicle
        self.scenario = vehicle.scenario
        self.config = config or Px4Config()
        self.stream_suppressed = stream_suppressed
        self.mav = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
        self.enc = FrameEncoder(self.mav)
        self.params = ParamStore()
        act = self.scenario.actuator
        self.params.set("THR_MDL_FAC", act.thr_mdl_fac)
        self.params.set("MPC_THR_HOVER", float(thrust_n_to_normalized(self.scenario.hover_thrust_n, act)))
        for k, v in (params or {}).items():
            self.params.set(str(k), v)
        self._gravity = float(self.scenario.gravity)
        self._ground_z = float(self.scenario.ground.z)
        # state
        self.armed = False
        self.user_nav = NavState.AUTO_LOITER
        self._nav_after_disarm = NavState.AUTO_LOITER
        self.failsafe = False
        self._failsafe_nav = NavState.AUTO_LOITER
        self._failsafe_action_nav: int | None = None
        self._failsafe_action_t = 0.0
        self._arm_t = 0.0
        self._taken_off = False
        self._landed_since: float | None = 0.0
        self.land = _LandDetector()
        self._landed_state = LANDED_ON_GROUND
        self._last_pol = -math.inf  # proof of life (sim time)
        self._sp: _OffboardSetpoint | None = None
        self._pc = _PositionControl()
        self._hold_target: tuple[float, float, float] = (0.0, 0.0, self._ground_z)
        self._hold_yaw = 0.0
        self._takeoff_target: tuple[float, float, float] | None = None
        self._rtl_phase = 0
        self._rates_cmd: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._thrust01 = 0.0
        self._cmd_type_mask = 128
        self._cmd_q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
        self._motors_off = True
        self.home: tuple[float, float, float] | None = None
        self._home_yaw = 0.0
        self._outbox: list[tuple[int, bytes]] = []
        self._m: _Meas | None = None
        self._m_k = -1.0
        self.dt_ctrl = 1.0 / float(self.config.control_hz)
        self._next_tick = 0.0
        self._last_tick_t = 0.0
        self.counters: dict[str, int] = {"rx": 0, "setpoints": 0, "setpoints_ignored": 0, "commands": 0,
                                         "bad_messages": 0}
        self._streams: list[_Stream] = []
        self._by_id: dict[int, _Stream] = {}
        self._build_streams()
        self._next_stream_t = 0.0
        self._loop_dt = self.dt_ctrl
        self._recompute_next_stream()
        self.vehicle.command_rates((0.0, 0.0, 0.0), 0.0)

    # ---------------------------------------------------------------------------------------------
    # Derived state
    # ---------------------------------------------------------------------------------------------
    @property
    def nav_state(self) -> int:
        """The reported navigation state (the failsafe's while one is active)."""
        return self._failsafe_nav if self.failsafe else self.user_nav

    @property
    def mode(self) -> str:
        return mode_name(self.nav_state)

    @property
    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE_*)."""
        return self._landed_state

    def ready(self, t: float | None = None) -> bool:
        """The emulated estimator is ready (attitude and position valid)."""
        tt = self.vehicle.t if t is None else t
        return tt >= self.config.ready_delay_s - _EPS_T

    def status(self) -> Px4Status:
        """Snapshot; positions are the vehicle's true state (reading it draws no sensor noise, so
        calling this from another thread never changes a run)."""
        st = self.vehicle.state
        t = st.t
        nav = self.nav_state
        p = tuple(float(c) for c in st.position)
        v = tuple(float(c) for c in st.velocity)
        return Px4Status(t=t, mode=mode_name(nav), nav_state=nav, custom_mode=custom_mode_of(nav),
                         user_mode=mode_name(self.user_nav), armed=self.armed, landed_state=self._landed_state,
                         failsafe=self.failsafe, ready=self.ready(t), altitude_m=self._ground_z - p[2],
                         position_ned=p, velocity_ned=v, thrust=self._thrust01,  # type: ignore[arg-type]
                         offboard_age_s=t - self._last_pol)

    def _meas(self) -> _Meas:
        veh = self.vehicle
        k = veh.t
        if self._m is None or k != self._m_k:
            mm = veh.measure()
            p, v, q, w, f, a = (mm.position.tolist(), mm.velocity.tolist(), mm.quaternion.tolist(),
                                mm.body_rates.tolist(), mm.specific_force_body.tolist(), mm.acceleration_ned.tolist())
            self._m = _Meas(mm.t, (p[0], p[1], p[2]), (v[0], v[1], v[2]), (q[0], q[1], q[2], q[3]),
                            (w[0], w[1], w[2]), (f[0], f[1], f[2]), (a[0], a[1], a[2]), bool(mm.landed))
            self._m_k = k
        return self._m

    # ---------------------------------------------------------------------------------------------
    # Outgoing helpers
    # ---------------------------------------------------------------------------------------------
    def _send(self, msg: Any) -> None:
        self._outbox.append((msg.id, self.enc.pack(msg)))

    def take_outbox(self) -> list[tuple[int, bytes]]:
        """Replies produced by :meth:`handle` / state changes since the last call."""
        out = self._outbox
        self._outbox = []
        return out

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT (truncated to 50 characters)."""
        self._send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def _ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        self._send(self.mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))

    # ---------------------------------------------------------------------------------------------
    # Incoming
    # ---------------------------------------------------------------------------------------------
    def handle(self, msg: Any, t: float) -> None:
        """Process one decoded MAVLink message received at simulated time t. Never raises on bad
        content (malformed or absurd values are counted and ignored)."""
        self.counters["rx"] += 1
        try:
            mid = msg.get_msgId()
            if mid < 0:  # BAD_DATA / unknown
                self.counters["bad_messages"] += 1
                return
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if src == (SYSID, COMPID):
                return  # our own echo / a clash: PX4 ignores commands with its own ids
            h = self._handlers.get(mid)
            if h is not None:
                h(self, msg, t, src)
        except Exception:  # noqa: BLE001 - bad input must never take the emulator down
            self.counters["bad_messages"] += 1
            _log.debug("error handling %s", msg, exc_info=True)

    # -- setpoints ---------------------------------------------------------------------------------
    @staticmethod
    def _target_ok_setpoint(ts: int, tc: int) -> bool:
        return ts in (0, SYSID) and tc in (0, COMPID)

    def _proof_of_life(self, t: float) -> None:
        self._last_pol = t

    def _on_set_attitude_target(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if self.params.values["MAV_FWDEXTSP"] != 1 or not self._target_ok_setpoint(msg.target_system,
                                                                                   msg.target_component):
            self.counters["setpoints_ignored"] += 1
            return
        tm = int(msg.type_mask)
        attitude = not (tm & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
        body_rates = (not (tm & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE)
                      and not (tm & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE))
        throttle_ignore = bool(tm & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE)
        if not (attitude or body_rates):
            self.counters["setpoints_ignored"] += 1
            return  # PX4 publishes nothing: not even a proof of life
        if body_rates and not attitude and throttle_ignore:
            # Newer PX4 ignores a rate setpoint without thrust (older ones applied zero thrust).
            self.counters["setpoints_ignored"] += 1
            return
        self._proof_of_life(t)
        thrust = _f(msg.thrust)
        multicopter = self.params.values["MAV_TYPE"] in (2, 3, 4, 13, 14, 15)
        if attitude:
            q = [_f(c) for c in msg.q]
            n = math.sqrt(sum(c * c for c in q)) if all(math.isfinite(c) for c in q) else _NAN
            if not (math.isfinite(n) and n > 0.5):
                self.counters["setpoints_ignored"] += 1
                return
            qd = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
            if throttle_ignore or not multicopter:
                thr = 0.0  # thrust_body stays zero (fill_thrust not called / GENERIC drops it)
            elif not math.isfinite(thrust):
                self.counters["setpoints_ignored"] += 1
                return
            else:
                thr = min(max(thrust, 0.0), 1.0)
            yr = None
            if not (tm & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE):
                yr = _f(msg.body_yaw_rate)
                yr = yr if math.isfinite(yr) else None
            sp = _OffboardSetpoint("attitude", t, q=qd, thrust=thr, yaw_rate=yr, type_mask=tm)
        else:
            r = _f(msg.body_roll_rate)
            pch = _f(msg.body_pitch_rate)
            y: float | None = None
            if not (tm & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE):
                y = _f(msg.body_yaw_rate)
                if not math.isfinite(y):
                    self.counters["setpoints_ignored"] += 1
                    return
            if not (math.isfinite(r) and math.isfinite(pch) and math.isfinite(thrust)):
                self.counters["setpoints_ignored"] += 1
                return
            thr = min(max(thrust, 0.0), 1.0) if multicopter else 0.0
            sp = _OffboardSetpoint("rates", t, rates=(r, pch, y), thrust=thr, type_mask=tm)
        self.counters["setpoints"] += 1
        if self.nav_state == NavState.OFFBOARD:
            self._sp = sp
            if sp.kind == "rates" and self.armed:
                self._apply_rate_setpoint(sp)

    def _on_set_position_target_local_ned(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if int(self.params.get("MAV_FWDEXTSP", 1)) != 1 or not self._target_ok_setpoint(msg.target_system,
                                                                                        msg.target_component):
            self.counters["setpoints_ignored"] += 1
            return
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            self.statustext("SET_POSITION_TARGET_LOCAL_NED coordinate frame unsupported",
                            mavlink.MAV_SEVERITY_CRITICAL)
            self.counters["setpoints_ignored"] += 1
            return
        tm = int(msg.type_mask)

        def pick(bit: int, v: Any, offset: float = 0.0) -> float | None:
            if tm & bit:
                return None
            x = _f(v)
            return x + offset if math.isfinite(x) else None

        zoff = self.config.local_z_offset_m
        pos = (pick(1, msg.x), pick(2, msg.y), pick(4, msg.z, -zoff))
        vel = (pick(8, msg.vx), pick(16, msg.vy), pick(32, msg.vz))
        acc = (pick(64, msg.afx), pick(128, msg.afy), pick(256, msg.afz))
        if acc != (None, None, None) and tm & 512:
            self.statustext("SET_POSITION_TARGET_LOCAL_NED force not supported", mavlink.MAV_SEVERITY_CRITICAL)
            return
        if pos == (None, None, None) and vel == (None, None, None) and acc == (None, None, None):
            self.statustext("SET_POSITION_TARGET_LOCAL_NED invalid", mavlink.MAV_SEVERITY_CRITICAL)
            self.counters["setpoints_ignored"] += 1
            return
        self._proof_of_life(t)
        self.counters["setpoints"] += 1
        yaw = pick(1024, msg.yaw)
        yr = pick(2048, msg.yaw_rate)
        sp = _OffboardSetpoint("local", t, pos=pos, vel=vel, acc=acc, yaw=yaw, yaw_rate=yr, type_mask=tm)
        if self.nav_state == NavState.OFFBOARD:
            if self._sp is None or self._sp.kind != "local":
                self._pc.reset()
            self._sp = sp

    # -- commands ----------------------------------------------------------------------------------
    def _on_command_long(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        p = [_f(msg.param1), _f(msg.param2), _f(msg.param3), _f(msg.param4), _f(msg.param5), _f(msg.param6),
             _f(msg.param7)]
        self._command(int(msg.command), p, int(msg.target_system), int(msg.target_component), t, src)

    def _on_command_int(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        x, y = int(msg.x), int(msg.y)
        if x == 0x7FF80000 and y == 0x7FF80000:
            self._ack(int(msg.command), DENIED, src)  # NaN sent as int by accident (PX4 checks this)
            return
        p5 = _NAN if (x == 2**31 - 1 and y == 2**31 - 1) else x / 1e7
        p6 = _NAN if (x == 2**31 - 1 and y == 2**31 - 1) else y / 1e7
        p = [_f(msg.param1), _f(msg.param2), _f(msg.param3), _f(msg.param4), p5, p6, _f(msg.z)]
        self._command(int(msg.command), p, int(msg.target_system), int(msg.target_component), t, src)

    def _command(self, cmd: int, p: list[float], ts: int, tc: int, t: float, src: tuple[int, int]) -> None:
        """PX4's handle_message_command_both + Commander::handle_command, for the commands it knows."""
        self.counters["commands"] += 1
        if cmd in (mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION):
            target_ok = ts in (0, SYSID)
        else:
            target_ok = (ts == SYSID or (ts == 0 and self.config.accept_broadcast_commands)) and tc in (
                COMPID, mavlink.MAV_COMP_ID_ALL)
        if not target_ok:
            return  # PX4 >= 1.14: "Ignore command ..." (no ack)
        C = mavlink
        if cmd == C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self._ack(cmd, self._request_message(C.MAVLINK_MSG_ID_AUTOPILOT_VERSION, t), src)
        elif cmd == C.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            self._ack(cmd, DENIED, src)  # PROTOCOL_VERSION is not in this MAVLink dialect
        elif cmd == C.MAV_CMD_GET_HOME_POSITION:
            self._ack(cmd, self._request_message(C.MAVLINK_MSG_ID_HOME_POSITION, t), src)
        elif cmd == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = self._set_message_interval(_c_int(p[0] + 0.5) if math.isfinite(p[0]) else -1, p[1])
            self._ack(cmd, ACCEPTED if ok else FAILED, src)
        elif cmd == C.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = _c_int(p[0] + 0.5) if math.isfinite(p[0]) else 0
            st = self._by_id.get(mid)
            iv = -1 if st is None or st.interval <= 0 else int(round(st.interval * 1e6))
            self._send(self.mav.message_interval_encode(mid & 0xFFFF, iv))
            self._ack(cmd, ACCEPTED, src)
        elif cmd == C.MAV_CMD_REQUEST_MESSAGE:
            mid = _lround(p[0])
            res = DENIED if mid is None or not 0 <= mid <= 0xFFFF else self._request_message(mid, t)
            self._ack(cmd, res, src)
        elif cmd == C.MAV_CMD_COMPONENT_ARM_DISARM:
            action = _lround(p[0])
            if action not in (0, 1):
                # PX4: "Unsupported ARM_DISARM param" and cmd_result stays UNSUPPORTED -> no ack at all
                self.statustext(f"Unsupported ARM_DISARM param: {p[0]:.3f}", mavlink.MAV_SEVERITY_CRITICAL)
                return
            forced = _lround(p[1]) == FORCE_DISARM_MAGIC
            res = self.arm(t) if action == 1 else self.disarm(t, forced=forced, reason="command")
            self._ack(cmd, res, src)
        elif cmd == C.MAV_CMD_DO_SET_MODE:
            self._ack(cmd, self._do_set_mode(_c_int(p[0]) & 0xFF, _c_int(p[1]) & 0xFF, _c_int(p[2]) & 0xFF, t), src)
        elif cmd == C.MAV_CMD_NAV_LAND:
            ok = self.request_nav(NavState.AUTO_LAND, t)
            if ok:
                self.statustext("Landing at current position")
            self._ack(cmd, ACCEPTED if ok else TEMPORARILY_REJECTED, src)
        elif cmd == C.MAV_CMD_NAV_TAKEOFF:
            self._ack(cmd, ACCEPTED if self.request_nav(NavState.AUTO_TAKEOFF, t) else TEMPORARILY_REJECTED, src)
        elif cmd == C.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            ok = self.request_nav(NavState.AUTO_RTL, t)
            if ok:
                self.statustext("Returning to launch")
            self._ack(cmd, ACCEPTED if ok else TEMPORARILY_REJECTED, src)
        elif cmd == C.MAV_CMD_DO_FLIGHTTERMINATION:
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
            self._ack(cmd, res, src)
        elif cmd == C.MAV_CMD_RUN_PREARM_CHECKS:
            self._ack(cmd, ACCEPTED, src)
        elif cmd == C.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            self._ack(cmd, ACCEPTED if _c_int(p[0]) == 0 else DENIED, src)
        else:
            self._ack(cmd, UNSUPPORTED, src)

    def _do_set_mode(self, base_mode: int, main: int, sub: int, t: float) -> int:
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
                        self.statustext("Unsupported auto mode", mavlink.MAV_SEVERITY_CRITICAL)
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

    def _on_set_mode(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if int(msg.target_system) not in (0, SYSID):
            return
        cm = int(msg.custom_mode)
        res = self._do_set_mode(int(msg.base_mode) & 0xFF, (cm >> 16) & 0xFF, (cm >> 24) & 0xFF, t)
        self._ack(mavlink.MAV_CMD_DO_SET_MODE, res, src)

    # -- params ------------------------------------------------------------------------------------
    @staticmethod
    def _target_ok_param(ts: int, tc: int) -> bool:
        return ts == SYSID and tc in (COMPID, mavlink.MAV_COMP_ID_ALL)

    def _param_value(self, name: str) -> None:
        ps = self.params
        self._send(self.mav.param_value_encode(name.encode("ascii"), ps.wire_value(name), ps.type(name), len(ps),
                                               ps.index(name)))

    @staticmethod
    def _param_name(raw: Any) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", "replace")
        return str(raw).split("\x00", 1)[0].strip()

    def _on_param_request_list(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if not self._target_ok_param(msg.target_system, msg.target_component):
            return
        for name in self.params.names:
            self._param_value(name)

    def _on_param_request_read(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if not self._target_ok_param(msg.target_system, msg.target_component):
            return
        idx = int(msg.param_index)
        if idx >= 0:
            names = self.params.names
            if idx < len(names):
                self._param_value(names[idx])
            return
        name = self._param_name(msg.param_id)
        if name == "_HASH_CHECK":
            self._send(self.mav.param_value_encode(b"_HASH_CHECK", _float_bits_from_int(
                struct.unpack("<i", struct.pack("<I", self.params.hash()))[0]), mavlink.MAV_PARAM_TYPE_UINT32,
                len(self.params), 0xFFFF))
        elif name in self.params:
            self._param_value(name)
        else:
            self.statustext(f"[pm] unknown param: {name}", mavlink.MAV_SEVERITY_WARNING)

    def _on_param_set(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if not self._target_ok_param(msg.target_system, msg.target_component):
            return
        name = self._param_name(msg.param_id)
        if name not in self.params:
            self.statustext(f"[pm] unknown param: {name}", mavlink.MAV_SEVERITY_WARNING)
            return
        try:
            self.params.set_from_wire(name, _f(msg.param_value))
        except ValueError:
            pass  # non-finite float: keep the old value, echo it
        self._param_value(name)

    # -- timesync / ping -----------------------------------------------------------------------------
    def _on_timesync(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if int(msg.tc1) == 0:
            self._send(self.mav.timesync_encode(int(round(t * 1e9)), int(msg.ts1)))

    def _on_ping(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if int(msg.target_system) == 0 and int(msg.target_component) == 0:
            self._send(self.mav.ping_encode(int(msg.time_usec), int(msg.seq), src[0], src[1]))

    # -- mission protocol (empty plan: enough for ground stations to finish their sync) ---------------
    def _on_mission_request_list(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if self._target_ok_param(msg.target_system, msg.target_component):
            self._send(self.mav.mission_count_encode(src[0], src[1], 0, int(msg.mission_type)))

    def _on_mission_count(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if self._target_ok_param(msg.target_system, msg.target_component):
            self._send(self.mav.mission_ack_encode(src[0], src[1], mavlink.MAV_MISSION_UNSUPPORTED,
                                                   int(msg.mission_type)))

    def _on_mission_clear_all(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if self._target_ok_param(msg.target_system, msg.target_component):
            self._send(self.mav.mission_ack_encode(src[0], src[1], mavlink.MAV_MISSION_ACCEPTED,
                                                   int(msg.mission_type)))

    _handlers: dict[int, Callable[[Px4, Any, float, tuple[int, int]], None]] = {
        mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: _on_set_attitude_target,
        mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: _on_set_position_target_local_ned,
        mavlink.MAVLINK_MSG_ID_COMMAND_LONG: _on_command_long,
        mavlink.MAVLINK_MSG_ID_COMMAND_INT: _on_command_int,
        mavlink.MAVLINK_MSG_ID_SET_MODE: _on_set_mode,
        mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _on_param_request_list,
        mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _on_param_request_read,
        mavlink.MAVLINK_MSG_ID_PARAM_SET: _on_param_set,
        mavlink.MAVLINK_MSG_ID_TIMESYNC: _on_timesync,
        mavlink.MAVLINK_MSG_ID_PING: _on_ping,
        mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: _on_mission_request_list,
        mavlink.MAVLINK_MSG_ID_MISSION_COUNT: _on_mission_count,
        mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: _on_mission_clear_all,
    }

    # ---------------------------------------------------------------------------------------------
    # Modes, arming, failsafes
    # ---------------------------------------------------------------------------------------------
    def offboard_available(self, t: float) -> bool:
        """offboardCheck: a proof of life younger than COM_OF_LOSS_T."""
        return t < self._last_pol + max(0.0, self.params.values["COM_OF_LOSS_T"]) - _EPS_T

    def can_run(self, nav: int, t: float) -> bool:
        """Whether a mode's requirements are met now."""
        if nav in _NEEDS_RC or nav in (NavState.AUTO_MISSION, NavState.AUTO_FOLLOW_TARGET):
            return False
        if nav == NavState.TERMINATION:
            return True
        if not self.ready(t):
            return False
        if nav == NavState.OFFBOARD:
            return self.offboard_available(t)
        return True

    def request_nav(self, nav: int, t: float) -> bool:
        """UserModeIntention::change: always allowed while disarmed; while armed the mode must be able
        to run. Never out of TERMINATION. An accepted change clears an active failsafe."""
        if self.nav_state == NavState.TERMINATION:
            return False
        if self.armed and not self.can_run(nav, t):
            self.statustext(f"Switching to {mode_name(nav).lower()} is currently not possible",
                            mavlink.MAV_SEVERITY_CRITICAL)
            return False
        prev = self.nav_state
        self.user_nav = nav
        if nav not in _PREVENTS_ARMING:
            self._nav_after_disarm = nav
        self.failsafe = False
        self._failsafe_action_nav = None
        if nav != prev or nav != NavState.OFFBOARD:
            self._enter_nav(nav, prev, t)
        return True

    def _enter_nav(self, nav: int, prev: int, t: float) -> None:
        """Initialise the built-in controller for a new nav state."""
        m = self._meas()
        if nav == NavState.OFFBOARD:
            self._sp = None
            return
        if nav in (NavState.AUTO_LOITER, NavState.AUTO_LAND, NavState.DESCEND, NavState.AUTO_RTL,
                   NavState.AUTO_PRECLAND, NavState.AUTO_TAKEOFF):
            if prev not in _CLIMB_RATE_MODES:
                self._pc.reset()
            self._hold_target = m.pos
            self._hold_yaw = _euler(m.q)[2]
            self._rtl_phase = 0
            if nav == NavState.AUTO_TAKEOFF:
                self._takeoff_target = None

    def _trigger_failsafe(self, t: float, reason: str) -> None:
        act = int(self.params.get("COM_OBL_RC_ACT", 5))
        # 0 Position / 1 Altitude / 2 Manual need RC: without it PX4 descends (Land); 3 Return;
        # 4 Land; 5 Hold; 6 Terminate; 7 Disarm.
        action_nav = {0: NavState.AUTO_LAND, 1: NavState.AUTO_LAND, 2: NavState.AUTO_LAND, 3: NavState.AUTO_RTL,
                      4: NavState.AUTO_LAND, 5: NavState.AUTO_LOITER}.get(act)
        self.statustext(f"Failsafe activated: {reason}", mavlink.MAV_SEVERITY_CRITICAL)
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
            self._failsafe_nav = NavState.AUTO_LOITER
            self._failsafe_action_nav = action_nav
            self._failsafe_action_t = t + delay
        else:
            self._failsafe_nav = action_nav
            self._failsafe_action_nav = None
        self._enter_nav(self._failsafe_nav, prev, t)

    def arm(self, t: float) -> int:
        """Arm (MAV_RESULT)."""
        if self.armed:
            return ACCEPTED
        nav = self.nav_state
        reason = None
        if not self.ready(t):
            reason = "system not ready (estimator initialising)"
        elif nav in _PREVENTS_ARMING:
            reason = "mode not suitable for arming"
        elif not self.can_run(nav, t):
            reason = f"{mode_name(nav).lower()} mode not available"
        if reason is not None:
            self.statustext(f"Arming denied: {reason}", mavlink.MAV_SEVERITY_CRITICAL)
            return TEMPORARILY_REJECTED
        self.armed = True
        self._arm_t = t
        self._taken_off = False
        self._landed_since = t if self.land.landed else None
        self._motors_off = False
        self._pc.reset()
        m = self._meas()
        self.home = m.pos
        self._home_yaw = _euler(m.q)[2]
        if nav == NavState.OFFBOARD:
            if self._sp is not None and self._sp.kind == "rates":
                self._apply_rate_setpoint(self._sp)
        else:
            self._enter_nav(nav, nav, t)
        self._send_home(t)
        self.statustext("Armed by external command")
        return ACCEPTED

    def disarm(self, t: float, forced: bool = False, reason: str = "command") -> int:
        """Disarm (MAV_RESULT): refused in flight unless forced (param2 = 21196)."""
        if not self.armed:
            return ACCEPTED
        if not forced and not (self.land.landed or self.land.maybe_landed):
            self.statustext("Disarming denied: not landed", mavlink.MAV_SEVERITY_CRITICAL)
            return TEMPORARILY_REJECTED
        self.armed = False
        self.failsafe = False
        self._failsafe_action_nav = None
        self.user_nav = self._nav_after_disarm
        self._sp = None
        self._motors_off = True
        self._thrust01 = 0.0
        self._rates_cmd = (0.0, 0.0, 0.0)
        self.vehicle.command_rates((0.0, 0.0, 0.0), 0.0)
        self.land.force_landed()  # "when not armed, consider to be landed"
        self._landed_state = LANDED_ON_GROUND
        self.statustext(f"Disarmed by {reason}")
        return ACCEPTED

    # ---------------------------------------------------------------------------------------------
    # Actuation
    # ---------------------------------------------------------------------------------------------
    def _thrust_n(self, thrust01: float) -> float:
        act = self.scenario.actuator
        u = motor_command_from_rel(thrust01, min(max(self.params.values["THR_MDL_FAC"], 0.0), 1.0))
        return act.thrust_max_n * rel_from_motor_command(u, act.motor_curve_fac)

    def _command_vehicle(self, rates: tuple[float, float, float], thrust01: float, type_mask: int = 128,
                         q: tuple[float, float, float, float] | None = None) -> None:
        thrust01 = min(max(thrust01, 0.0), 1.0)
        if thrust01 == self._thrust01 and rates == self._rates_cmd and not self._motors_off:
            self._cmd_type_mask = type_mask
            return  # unchanged: the vehicle holds its command (zero-order hold)
        self._rates_cmd = rates
        self._thrust01 = thrust01
        self._cmd_type_mask = type_mask
        if q is not None:
            self._cmd_q = q
        self.vehicle.command_rates(rates, self._thrust_n(thrust01))

    def _apply_rate_setpoint(self, sp: _OffboardSetpoint) -> None:
        r, p, y = sp.rates
        if y is None:  # ignored axis: the rate controller holds the measured rate
            y = self._meas().rates[2]
        self._command_vehicle((r, p, y), sp.thrust, sp.type_mask)

    # ---------------------------------------------------------------------------------------------
    # Time
    # ---------------------------------------------------------------------------------------------
    def next_event_time(self) -> float:
        """The next simulated time at which :meth:`on_time` has something to do."""
        return min(self._next_tick, self._next_stream_t)

    def on_time(self, t: float) -> list[tuple[int, bytes]]:
        """Run everything due at simulated time t; return the datagrams to send, in order (outbox
        first, then telemetry; ATTITUDE_QUATERNION last of its instant)."""
        if t >= self._next_tick - _EPS_T:
            dt = t - self._last_tick_t if t > self._last_tick_t else self.dt_ctrl
            self._last_tick_t = t
            self._tick(t, min(dt, 0.1))
            self._next_tick += self.dt_ctrl
            if self._next_tick <= t + _EPS_T:
                self._next_tick = t + self.dt_ctrl
        out = self._outbox
        self._outbox = []
        if t >= self._next_stream_t - _EPS_T:
            self._emit_streams(t, out)
        return out

    def _tick(self, t: float, dt: float) -> None:
        m = self._meas()
        nav = self.nav_state
        p = self.params
        # Failsafe: offboard signal lost while the user wants OFFBOARD
        if self.armed and self.user_nav == NavState.OFFBOARD and not self.failsafe and not self.offboard_available(t):
            self._trigger_failsafe(t, "offboard control signal lost")
            nav = self.nav_state
        if self.failsafe and self._failsafe_action_nav is not None and t >= self._failsafe_action_t - _EPS_T:
            prev = self._failsafe_nav
            self._failsafe_nav = self._failsafe_action_nav
            self._failsafe_action_nav = None
            self._enter_nav(self._failsafe_nav, prev, t)
            nav = self.nav_state
        # Built-in controller (sets _thrust01 used by the land detector)
        climb_rate_mode = False
        in_descend = False
        if self.armed:
            climb_rate_mode, in_descend = self._control(t, dt, m, nav)
        # Land detector
        was_landed = self.land.landed
        self.land.update(t, p, self._thrust01 if self.armed else 0.0, m.vel, m.rates, climb_rate_mode, in_descend)
        if not self.armed:
            self.land.force_landed()
        if self.armed and was_landed and not self.land.landed:
            self._taken_off = True
            self._landed_since = None
        elif self.land.landed and not was_landed:
            self._landed_since = t
        # Landed state for EXTENDED_SYS_STATE
        if self.land.landed:
            self._landed_state = LANDED_ON_GROUND
        elif not self.land.maybe_landed:
            ls = LANDED_IN_AIR
            if nav == NavState.AUTO_TAKEOFF:
                ls = LANDED_TAKEOFF
            elif nav in (NavState.AUTO_LAND, NavState.DESCEND, NavState.AUTO_PRECLAND) or (
                    nav == NavState.AUTO_RTL and self._rtl_phase == 1):
                ls = LANDED_LANDING
            self._landed_state = ls
        # Auto-disarm
        if self.armed:
            t_land = p.values["COM_DISARM_LAND"]
            t_pre = p.values["COM_DISARM_PRFLT"]
            if self._taken_off:
                if t_land > 0 and self.land.landed and self._landed_since is not None and \
                        t - self._landed_since >= t_land - _EPS_T:
                    self.disarm(t, forced=True, reason="landing")
            elif t_pre > 0 and t - self._arm_t >= t_pre - _EPS_T:
                self.disarm(t, forced=True, reason="auto preflight disarming")

    def _control(self, t: float, dt: float, m: _Meas, nav: int) -> tuple[bool, bool]:
        """Run the built-in controller for the current nav state. Returns (climb_rate_mode, in_descend)
        for the land detector."""
        p = self.params
        if nav == NavState.OFFBOARD:
            sp = self._sp
            if sp is None:
                return False, False
            if sp.kind == "rates":
                if sp.rates[2] is None:
                    self._apply_rate_setpoint(sp)
                return False, False
            if sp.kind == "attitude":
                rates = attitude_rates(p, m.q, sp.q, sp.yaw_rate or 0.0)
                self._command_vehicle(rates, sp.thrust, sp.type_mask, sp.q)
                return False, False
            # local position / velocity / acceleration
            vsp = self._pc.velocity_setpoint(p, m, sp.pos, sp.vel)
            yaw = sp.yaw if sp.yaw is not None else self._hold_yaw
            if sp.yaw is None and sp.yaw_rate is not None:
                self._hold_yaw = yaw = _wrap_pi(self._hold_yaw + sp.yaw_rate * dt)
            rates, thr = self._pc.update(p, m, dt, vsp, sp.acc, yaw, sp.yaw_rate or 0.0)
            if self.land.maybe_landed and not (vsp[2] is not None and vsp[2] < -0.1):
                rates, thr = (0.0, 0.0, 0.0), 0.0
            self._command_vehicle(rates, thr, 0)
            return True, vsp[2] is not None and vsp[2] > 0.3
        if nav == NavState.TERMINATION or nav in _NEEDS_RC or nav in (NavState.AUTO_MISSION,
                                                                       NavState.AUTO_FOLLOW_TARGET):
            # cannot run armed (only reachable by a forced path): hold
            nav = NavState.AUTO_LOITER
        home = self.home or m.pos
        pos_sp: tuple[float | None, float | None, float | None]
        vel_ff: tuple[float | None, float | None, float | None] = (None, None, None)
        if nav == NavState.AUTO_LOITER:
            if self.land.landed:
                self._command_vehicle((0.0, 0.0, 0.0), 0.0, 0)  # PX4 idles on the ground in auto modes
                self._hold_target = m.pos
                self._pc.reset()
                return True, False
            pos_sp = self._hold_target
        elif nav == NavState.AUTO_TAKEOFF:
            if self._takeoff_target is None:
                self._takeoff_target = (m.pos[0], m.pos[1], home[2] - max(0.5, p.get("MIS_TAKEOFF_ALT", 2.5)))
            tx, ty, tz = self._takeoff_target
            vz = -min(p.get("MPC_TKO_SPEED", 1.5), max(0.3, (m.pos[2] - tz) * p.get("MPC_Z_P", 1.0)))
            pos_sp = (tx, ty, None)
            vel_ff = (None, None, vz)
            if abs(m.pos[2] - tz) < 0.15:
                self.user_nav = NavState.AUTO_LOITER
                self._nav_after_disarm = NavState.AUTO_LOITER
                self._hold_target = self._takeoff_target
                pos_sp = self._takeoff_target
                vel_ff = (None, None, None)
        elif nav == NavState.AUTO_RTL and self._rtl_phase == 0:
            dx, dy = home[0] - m.pos[0], home[1] - m.pos[1]
            d = math.hypot(dx, dy)
            if d < 1.0:
                self._rtl_phase = 1
                self._hold_target = (home[0], home[1], m.pos[2])
                pos_sp = (home[0], home[1], None)
                vel_ff = (None, None, self._land_speed(m, home))
            else:
                v = min(p.get("MPC_XY_CRUISE", 5.0), d * p.get("MPC_XY_P", 0.95))
                pos_sp = (None, None, self._hold_target[2])
                vel_ff = (v * dx / d, v * dy / d, None)
        else:  # AUTO_LAND, DESCEND, PRECLAND, RTL landing phase
            pos_sp = (self._hold_target[0], self._hold_target[1], None)
            vel_ff = (None, None, self._land_speed(m, home))
        vsp = self._pc.velocity_setpoint(p, m, pos_sp, vel_ff)
        rates, thr = self._pc.update(p, m, dt, vsp, (None, None, None), self._hold_yaw, 0.0,
                                     integrate=not self.land.maybe_landed)
        in_descend = vsp[2] is not None and vsp[2] > 0.3
        if self.land.maybe_landed and nav != NavState.AUTO_TAKEOFF:
            rates, thr = (0.0, 0.0, 0.0), 0.0  # "if maybe_landed, mc_pos_control goes into idle"
        self._command_vehicle(rates, thr, 0)
        return True, in_descend

    def _land_speed(self, m: _Meas, home: tuple[float, float, float]) -> float:
        """PX4's land descent speed: MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below
        MPC_LAND_ALT2, linear in between (height above the ground)."""
        p = self.params
        h = self._ground_z - m.pos[2]
        v_fast, v_slow = p.get("MPC_Z_V_AUTO_DN", 1.5), p.get("MPC_LAND_SPEED", 0.7)
        a1, a2 = p.get("MPC_LAND_ALT1", 10.0), p.get("MPC_LAND_ALT2", 5.0)
        if h >= a1:
            return v_fast
        if h <= a2 or a1 <= a2:
            return v_slow
        return v_slow + (v_fast - v_slow) * (h - a2) / (a1 - a2)

    # ---------------------------------------------------------------------------------------------
    # Streams
    # ---------------------------------------------------------------------------------------------
    def _build_streams(self) -> None:
        S = _Stream
        M = mavlink
        streams = [
            S("HEARTBEAT", M.MAVLINK_MSG_ID_HEARTBEAT, 1.0, self._b_heartbeat),
            S("SYS_STATUS", M.MAVLINK_MSG_ID_SYS_STATUS, 5.0, self._b_sys_status),
            S("EXTENDED_SYS_STATE", M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0, self._b_extended_sys_state),
            S("BATTERY_STATUS", M.MAVLINK_MSG_ID_BATTERY_STATUS, 0.5, self._b_battery_status),
            S("TIMESYNC", M.MAVLINK_MSG_ID_TIMESYNC, 10.0, self._b_timesync),
            S("ALTITUDE", M.MAVLINK_MSG_ID_ALTITUDE, 10.0, self._b_altitude, needs_position=True),
            S("ATTITUDE_TARGET", M.MAVLINK_MSG_ID_ATTITUDE_TARGET, 10.0, self._b_attitude_target),
            S("GLOBAL_POSITION_INT", M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50.0, self._b_global_position_int,
              needs_position=True),
            S("ODOMETRY", M.MAVLINK_MSG_ID_ODOMETRY, 30.0, self._b_odometry, needs_position=True),
            S("LOCAL_POSITION_NED", M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 30.0, self._b_local_position_ned,
              needs_position=True),
            S("ATTITUDE", M.MAVLINK_MSG_ID_ATTITUDE, 100.0, self._b_attitude),
            S("HIGHRES_IMU", M.MAVLINK_MSG_ID_HIGHRES_IMU, 50.0, self._b_highres_imu),
            S("HOME_POSITION", M.MAVLINK_MSG_ID_HOME_POSITION, 0.0, self._b_home_position, needs_position=True),
            # last: the lockstep sync message closes its instant
            S("ATTITUDE_QUATERNION", M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0, self._b_attitude_quaternion),
        ]
        for s in streams:
            s.interval = 1.0 / s.default_hz if s.default_hz > 0 else 0.0
            s.next_due = 0.0
        self._streams = streams
        self._by_id = {s.msgid: s for s in streams}
        self._aq_stream = self._by_id[MSG_ATTITUDE_QUATERNION]

    @property
    def aq_interval(self) -> float:
        """Current ATTITUDE_QUATERNION interval (s; 0 = disabled): the lockstep sync period."""
        return self._aq_stream.interval

    def _recompute_next_stream(self) -> None:
        """Next stream emission time, on the grid of the emulated MAVLink loop: streams are sent at
        multiples of ``min(control period, fastest stream interval)`` (PX4's mavlink thread also
        quantizes the streams to its loop; the mean rate is exact)."""
        nt = math.inf
        fastest = self.dt_ctrl
        for s in self._streams:
            iv = s.interval
            if iv > 0:
                if s.next_due < nt:
                    nt = s.next_due
                if iv < fastest:
                    fastest = iv
        self._loop_dt = fastest
        if nt != math.inf:
            nt = math.ceil(nt / fastest - 1e-6) * fastest
        self._next_stream_t = nt

    def stream_interval(self, name_or_id: str | int) -> float:
        """Current interval (s) of a stream by name or message id (0 = disabled)."""
        for s in self._streams:
            if s.name == name_or_id or s.msgid == name_or_id:
                return s.interval
        raise KeyError(name_or_id)

    def set_stream_rate(self, name_or_id: str | int, hz: float) -> None:
        """Set a stream's rate directly (Hz; 0 disables; capped at config.max_stream_hz)."""
        for s in self._streams:
            if s.name == name_or_id or s.msgid == name_or_id:
                hz = min(float(hz), self.config.max_stream_hz)
                s.interval = 1.0 / hz if hz > 0 else 0.0
                s.next_due = self.vehicle.t
                self._recompute_next_stream()
                return
        raise KeyError(name_or_id)

    def _set_message_interval(self, msgid: int, interval_us: float) -> bool:
        """PX4's set_message_interval: HEARTBEAT cannot be changed, unknown ids fail, < 0 disables,
        0 (or NaN) restores the default, > 0 sets the interval (capped at the physics rate)."""
        if msgid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return False
        s = self._by_id.get(msgid)
        if s is None:
            return False
        if interval_us < -0.00001:
            s.interval = 0.0
        elif interval_us > 0.00001:
            s.interval = max(interval_us * 1e-6, 1.0 / self.config.max_stream_hz)
        else:
            s.interval = 1.0 / s.default_hz if s.default_hz > 0 else 0.0
        s.next_due = self.vehicle.t
        self._recompute_next_stream()
        return True

    def _request_message(self, msgid: int, t: float) -> int:
        """MAV_CMD_REQUEST_MESSAGE: send the message once now (ACCEPTED) or DENIED if unavailable."""
        if msgid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._send(self._autopilot_version())
            return ACCEPTED
        s = self._by_id.get(msgid)
        if s is None:
            return DENIED
        if s.needs_position and not self.ready(t):
            return DENIED
        if msgid == mavlink.MAVLINK_MSG_ID_HOME_POSITION and self.home is None:
            return DENIED
        data = s.build(t, self._meas())
        if data is None:
            return DENIED
        self._outbox.append((s.msgid, data))
        return ACCEPTED

    def _emit_streams(self, t: float, out: list[tuple[int, bytes]]) -> None:
        m = None
        ready = None
        supp = self.stream_suppressed
        te = t + 1e-6 * self._loop_dt
        for s in self._streams:
            iv = s.interval
            if iv <= 0.0 or te < s.next_due:
                continue
            nd = s.next_due + iv
            s.next_due = nd if nd > te else t + iv
            if s.needs_position:
                if ready is None:
                    ready = self.ready(t)
                if not ready:
                    continue
            if supp is not None and supp(s.name, t):
                continue
            if m is None:
                m = self._meas()
            data = s.build(t, m)
            if data is not None:
                out.append((s.msgid, data))
        self._recompute_next_stream()

    # builders -------------------------------------------------------------------------------------
    def _pack(self, msg: Any) -> bytes:
        return self.enc.pack(msg)

    def _b_heartbeat(self, t: float, m: _Meas) -> bytes:
        nav = self.nav_state
        main, sub, flags, _ = _NAV_INFO.get(nav, (0, 0, 0, ""))
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | flags
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            state = mavlink.MAV_STATE_CRITICAL if self.failsafe else mavlink.MAV_STATE_ACTIVE
        else:
            state = mavlink.MAV_STATE_STANDBY
        mav_type = int(self.params.get("MAV_TYPE", 2)) & 0xFF
        return self.enc.fast(mavlink.MAVLink_heartbeat_message, (main << 16) | (sub << 24), mav_type,
                             mavlink.MAV_AUTOPILOT_PX4, base, state, 3)

    _SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
                | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_LOGGING | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
                | mavlink.MAV_SYS_STATUS_PREARM_CHECK)

    def _b_sys_status(self, t: float, m: _Meas) -> bytes:
        health = self._SENSORS
        if not self.ready(t):
            health &= ~(mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_GPS
                        | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
        elif not self.armed and (self.nav_state in _PREVENTS_ARMING or not self.can_run(self.nav_state, t)):
            health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
        return self._pack(self.mav.sys_status_encode(self._SENSORS, self._SENSORS, health, 150, 16200, -1, 100,
                                                     0, 0, 0, 0, 0, 0))

    def _b_extended_sys_state(self, t: float, m: _Meas) -> bytes:
        return self._pack(self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, self._landed_state))

    def _b_battery_status(self, t: float, m: _Meas) -> bytes:
        cells = [4050, 4050, 4050, 4050, 65535, 65535, 65535, 65535, 65535, 65535]
        return self._pack(self.mav.battery_status_encode(0, mavlink.MAV_BATTERY_FUNCTION_ALL,
                                                         mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells, -1, -1, -1, 100))

    def _b_timesync(self, t: float, m: _Meas) -> bytes:
        return self.enc.fast(mavlink.MAVLink_timesync_message, 0, int(round(t * 1e9)))

    def _local_z(self, z: float) -> float:
        return z + self.config.local_z_offset_m

    def _b_altitude(self, t: float, m: _Meas) -> bytes:
        z = m.pos[2]
        amsl = self.config.origin_alt_m - z
        rel = (self.home[2] - z) if self.home is not None else -self._local_z(z)
        return self.enc.fast(mavlink.MAVLink_altitude_message, int(t * 1e6), amsl, amsl, -self._local_z(z), rel,
                             _NAN, _NAN)

    def _b_attitude_target(self, t: float, m: _Meas) -> bytes:
        r = self._rates_cmd
        q = self._cmd_q
        return self.enc.fast(mavlink.MAVLink_attitude_target_message, int(t * 1000) & 0xFFFFFFFF, q[0], q[1], q[2],
                             q[3], r[0], r[1], r[2], self._thrust01, self._cmd_type_mask & 0xFF)

    def _latlon(self, x: float, y: float) -> tuple[int, int]:
        lat0 = self.config.origin_lat_deg
        lat = lat0 + math.degrees(x / 6371000.0)
        lon = self.config.origin_lon_deg + math.degrees(y / (6371000.0 * math.cos(math.radians(lat0))))
        return int(round(lat * 1e7)), int(round(lon * 1e7))

    def _b_global_position_int(self, t: float, m: _Meas) -> bytes:
        x, y, z = m.pos
        lat, lon = self._latlon(x, y)
        alt_mm = int(round((self.config.origin_alt_m - z) * 1000))
        home_z = self.home[2] if self.home is not None else self._ground_z
        rel_mm = int(round((home_z - z) * 1000))
        yaw = _euler(m.q)[2]
        hdg = int(round(math.degrees(yaw) % 360.0 * 100)) % 36000
        vx, vy, vz = (max(-32768, min(32767, int(round(c * 100)))) for c in m.vel)
        return self.enc.fast(mavlink.MAVLink_global_position_int_message, int(t * 1000) & 0xFFFFFFFF, lat, lon,
                             alt_mm, rel_mm, vx, vy, vz, hdg)

    _NAN21 = [_NAN] * 21

    def _b_odometry(self, t: float, m: _Meas) -> bytes:
        x, y, z = m.pos
        vb = _qrot_inv(m.q, m.vel)  # PX4 sends the velocity in the body frame (child_frame_id BODY_FRD)
        w = m.rates
        q = m.q
        return self.enc.fast(mavlink.MAVLink_odometry_message, int(t * 1e6), x, y, self._local_z(z), q[0], q[1], q[2],
                             q[3], vb[0], vb[1], vb[2], w[0], w[1], w[2], *self._NAN21, *self._NAN21,
                             mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, 0,
                             mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)

    def _b_local_position_ned(self, t: float, m: _Meas) -> bytes:
        x, y, z = m.pos
        vx, vy, vz = m.vel
        return self.enc.fast(mavlink.MAVLink_local_position_ned_message, int(t * 1000) & 0xFFFFFFFF, x, y,
                             self._local_z(z), vx, vy, vz)

    def _b_attitude(self, t: float, m: _Meas) -> bytes:
        roll, pitch, yaw = _euler(m.q)
        w = m.rates
        return self.enc.fast(mavlink.MAVLink_attitude_message, int(t * 1000) & 0xFFFFFFFF, roll, pitch, yaw, w[0],
                             w[1], w[2])

    _MAG_NED = (0.216, 0.0096, 0.428)  # Gauss, roughly Zurich (SITL's origin)
    _IMU_FIELDS = 0b1_1011_1111_1111  # acc, gyro, mag, abs pressure, pressure alt, temperature

    def _b_highres_imu(self, t: float, m: _Meas) -> bytes:
        f = m.f_body
        w = m.rates
        mag = _qrot_inv(m.q, self._MAG_NED)
        alt = self.config.origin_alt_m - m.pos[2]
        press = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        return self.enc.fast(mavlink.MAVLink_highres_imu_message, int(t * 1e6), f[0], f[1], f[2], w[0], w[1], w[2],
                             mag[0], mag[1], mag[2], press, 0.0, alt, 25.0, self._IMU_FIELDS, 0)

    def _b_home_position(self, t: float, m: _Meas) -> bytes | None:
        if self.home is None:
            return None
        x, y, z = self.home
        lat, lon = self._latlon(x, y)
        alt_mm = int(round((self.config.origin_alt_m - z) * 1000))
        hy = self._home_yaw
        q = [math.cos(hy / 2), 0.0, 0.0, math.sin(hy / 2)]
        return self._pack(self.mav.home_position_encode(lat, lon, alt_mm, x, y, self._local_z(z), q, 0.0, 0.0, 0.0,
                                                        int(t * 1e6)))

    def _send_home(self, t: float) -> None:
        data = self._b_home_position(t, self._meas())
        if data is not None:
            self._outbox.append((mavlink.MAVLINK_MSG_ID_HOME_POSITION, data))

    def _b_attitude_quaternion(self, t: float, m: _Meas) -> bytes:
        q = m.q
        w = m.rates
        return self.enc.fast(mavlink.MAVLink_attitude_quaternion_message, int(t * 1000) & 0xFFFFFFFF, q[0], q[1],
                             q[2], q[3], w[0], w[1], w[2], 0.0, 0.0, 0.0, 0.0)

    def _autopilot_version(self) -> Any:
        M = mavlink
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        ma, mi, pa = self.config.flight_sw_version
        sw = (ma << 24) | (mi << 16) | (pa << 8) | 255  # FIRMWARE_VERSION_TYPE_OFFICIAL
        uid = 0x4E4D455F58345850  # "PX4_EMN"
        return self.mav.autopilot_version_encode(caps, sw, 0, 0, 0, bytes(8), bytes(8), bytes(8), 0x26AC, 0x11, uid,
                                                 bytes(18))


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
