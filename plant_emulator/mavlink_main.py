"""PX4's mavlink module instance (``src/modules/mavlink/mavlink_main.cpp``) as far as every other
emulated mavlink part needs it: the identity (MAV_SYS_ID 1 / MAV_COMP_ID 1, MAVLink 2 only, as PX4
SITL's onboard link), the framing of outgoing messages with one sequence counter (the MAVLink C
library's ``mavlink_helpers.h``: CRC-16/MCRF4XX with the message's CRC_EXTRA), the queue of replies,
STATUSTEXT and COMMAND_ACK, and the C casts PX4 applies to incoming float fields.

No sockets and no clocks here (see :mod:`plant_emulator.wire` and :mod:`plant_emulator.server`).
"""

from __future__ import annotations

import hashlib
import math
import os
import struct
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

__all__ = [
    "ACCEPTED",
    "COMPID",
    "DENIED",
    "EPS_T",
    "FAILED",
    "FrameEncoder",
    "INT32",
    "MSG_ATTITUDE_QUATERNION",
    "MavlinkLog",
    "MSG_SET_ATTITUDE_TARGET",
    "MavlinkOutput",
    "NAN",
    "REAL32",
    "SYSID",
    "TEMPORARILY_REJECTED",
    "UNSUPPORTED",
    "c_int",
    "crc_x25",
    "lroundf",
    "mavlink",
    "target_ok_component",
    "to_float",
]

SYSID = 1
COMPID = 1

# Result codes (MAV_RESULT)
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = mavlink.MAV_RESULT_DENIED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
FAILED = mavlink.MAV_RESULT_FAILED

# Parameter types PX4 uses (MAV_PARAM_TYPE)
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32

MSG_ATTITUDE_QUATERNION = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
MSG_SET_ATTITUDE_TARGET = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET

NAN = float("nan")
#: Tolerance of simulated-time comparisons (s).
EPS_T = 1e-9


def to_float(x: Any, default: float = NAN) -> float:
    """float(x), NaN-safe (returns default for None or non-numbers)."""
    try:
        return float(x)
    except (TypeError, ValueError):
        return default


def c_int(x: float) -> int:
    """Emulates a C float->int cast on x86 for the values PX4 casts: NaN/inf -> 0, else truncation."""
    if not math.isfinite(x):
        return 0
    if abs(x) >= 2**31:
        return 0
    return int(x)


def lroundf(x: float) -> int | None:
    """lroundf(), None for NaN/inf."""
    if not math.isfinite(x):
        return None
    return int(math.floor(abs(x) + 0.5)) * (1 if x >= 0 else -1)


def target_ok_component(ts: int, tc: int) -> bool:
    """The target check of the parameter and mission protocols: this system, this component or all."""
    return ts == SYSID and tc in (COMPID, mavlink.MAV_COMP_ID_ALL)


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


_F32_MAX = 3.4028234663852886e38


def _f32(v: float) -> float:
    return v if abs(v) <= _F32_MAX or not math.isfinite(v) else math.copysign(math.inf, v)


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
        try:
            packed = st.pack(*values)
        except OverflowError:  # a double beyond float32's range: +-inf, as PX4's float fields would hold
            packed = st.pack(*(_f32(v) if isinstance(v, float) else v for v in values))
        payload = packed.rstrip(b"\x00") or b"\x00"
        mav = self.mav
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        mav.total_packets_sent += 1
        sg = mav.signing
        signed = sg.sign_outgoing and sg.secret_key is not None
        hdr = bytes((0xFD, len(payload), 1 if signed else 0, 0, seq, mav.srcSystem, mav.srcComponent, mid & 0xFF,
                     (mid >> 8) & 0xFF, mid >> 16))
        crc = crc_x25(hdr[1:] + payload + extra)
        frame = hdr + payload + bytes((crc & 0xFF, crc >> 8))
        if not signed:
            return frame
        # MAVLink 2 signature block, as pymavlink's packing (plant_emulator.mavlink_signing)
        block = struct.pack("<BQ", sg.link_id, sg.timestamp)[:7]
        sg.timestamp += 1
        return frame + block + hashlib.sha256(sg.secret_key + frame + block).digest()[:6]


class MavlinkLog:
    """``mavlink_log`` (``systemlib/mavlink_log``): a STATUSTEXT goes out on every MAVLink instance, each
    framed with its own sequence counter."""

    def __init__(self) -> None:
        self.outputs: list[MavlinkOutput] = []

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT (truncated to 50 characters) on every instance."""
        for o in self.outputs:
            o.send(o.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))


class MavlinkOutput:
    """The instance's sending side: the pymavlink encoder (``mav``), the framer (``enc``) and the
    queue of replies produced between two events (``(msgid, bytes)``, sent by the server in order).
    With a :class:`MavlinkLog`, STATUSTEXTs go to every instance registered with it."""

    def __init__(self, log: MavlinkLog | None = None) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=COMPID)
        self.enc = FrameEncoder(self.mav)
        self.outbox: list[tuple[int, bytes]] = []
        self.log = log
        if log is not None:
            log.outputs.append(self)

    def send(self, msg: Any) -> None:
        """Queue a pymavlink message object."""
        self.outbox.append((msg.id, self.enc.pack(msg)))

    def take(self) -> list[tuple[int, bytes]]:
        """The queued frames, emptying the queue."""
        out = self.outbox
        self.outbox = []
        return out

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT (truncated to 50 characters), on every instance of the log if there is one."""
        if self.log is not None:
            self.log.statustext(text, severity)
        else:
            self.send(self.mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

    def ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        """Queue a COMMAND_ACK addressed to the sender."""
        self.send(self.mav.command_ack_encode(command, result, 0, 0, src[0], src[1]))
