"""A simulated pilot: a ground station with a joystick on PX4's GCS link (not a PX4 module).

It talks MAVLink 2 (pymavlink's development dialect, as PX4 builds) over UDP to the emulator's GCS link
(``EmulatorServer(gcs_bind=..., gcs_peer=...)``) or to real PX4 SITL's (``udpin:127.0.0.1:14550``: PX4
sends there from 18570 and answers the address it hears from), from a background thread:

* a HEARTBEAT as MAV_TYPE_GCS once a second;
* once :meth:`Pilot.sticks` was called, MANUAL_CONTROL at 20 Hz (x pitch, y roll, r yaw in -1000..1000, z
  throttle 0..1000 with 500 the centre), until :meth:`Pilot.release` (the stick stream stops: PX4 declares
  manual control lost COM_RC_LOSS_T later);
* commands (:meth:`Pilot.set_mode`, :meth:`Pilot.arm`, :meth:`Pilot.disarm`, :meth:`Pilot.command`) wait for
  their COMMAND_ACK (0.5 s, 3 tries) and return the MAV_RESULT;
* the vehicle's state from its telemetry: :attr:`Pilot.mode`, :attr:`Pilot.armed`, :attr:`Pilot.landed`,
  :attr:`Pilot.altitude` (above home), :attr:`Pilot.vehicle_time`; :meth:`Pilot.takeoff` (Position mode,
  arm with the throttle down, climb with the throttle up to a height, then centre it), :meth:`Pilot.land`,
  :meth:`Pilot.wait_mode`.

The vehicle's clock
-------------------
The emulator usually runs in lockstep, 10-20 times faster than the wall clock, and the GCS link does not
stop its clock: a pilot that sent its sticks every 50 ms of wall time would look to the autopilot like a
stick stream with gaps of 0.5-1 s, i.e. lost (COM_RC_LOSS_T 0.5 s). So the pilot sends on the vehicle's
clock: it asks for TIMESYNC at 50 Hz on the GCS link (PX4's TIMESYNC stream carries its boot time, from boot,
before EKF2 starts) and sends a MANUAL_CONTROL for every 50 ms of vehicle time (and every 50 ms of wall
time, for a vehicle slower than real time). The heartbeat likewise. :attr:`Pilot.max_stick_gap_s` is the
longest vehicle-time gap between two stick messages it sent.

To keep up when its process also runs the emulator thread and a daemon under test (one GIL), the thread does
little: it blocks in ``select`` (releasing the GIL) until a datagram comes or a send is due, parses what came
and sends; on connecting it turns the GCS link's high-rate streams it does not need off (ATTITUDE,
ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ATTITUDE_TARGET, POSITION_TARGET_LOCAL_NED, SERVO_OUTPUT_RAW,
RC_CHANNELS) and asks for GLOBAL_POSITION_INT at 10 Hz and EXTENDED_SYS_STATE at 5 Hz (``streams=``).

Usage::

    with Pilot("udpin:127.0.0.1:14550") as pilot:     # or the emulator's gcs_peer address
        pilot.takeoff(2.0)                            # POSCTL, arm, climb, hover with centred sticks
        assert pilot.set_mode("OFFBOARD") == 0        # MAV_RESULT_ACCEPTED
        ...
        pilot.set_mode("POSCTL")
"""

from __future__ import annotations

import math
import os
import select
import socket
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import development as mavlink  # noqa: E402

from .commander_mode_util import mode_name, nav_state_from_custom_mode  # noqa: E402

__all__ = ["MODES", "PILOT_STREAMS", "Pilot", "PilotStats"]

M = mavlink
#: mode name -> (main mode, sub mode) of DO_SET_MODE (px4_custom_mode.h)
MODES: dict[str, tuple[int, int]] = {"MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "TAKEOFF": (4, 2),
                                     "HOLD": (4, 3), "MISSION": (4, 4), "RTL": (4, 5), "LAND": (4, 6),
                                     "ACRO": (5, 0), "OFFBOARD": (6, 0), "STABILIZED": (7, 0)}
#: the GCS link's streams the pilot asks for on connecting (message id -> Hz; < 0: off)
PILOT_STREAMS: dict[int, float] = {
    M.MAVLINK_MSG_ID_TIMESYNC: 50.0, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0, M.MAVLINK_MSG_ID_ATTITUDE: -1.0,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: -1.0, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: -1.0,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: -1.0, M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: -1.0,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: -1.0, M.MAVLINK_MSG_ID_RC_CHANNELS: -1.0}
_STICK_PERIOD_S = 0.05
_HEARTBEAT_PERIOD_S = 1.0


def _parse_url(url: str) -> tuple[bool, tuple[str, int]]:
    """``udpin:HOST:PORT`` (listen there, answer the sender) or ``udpout:HOST:PORT`` (send there)."""
    kind, _, rest = url.partition(":")
    host, _, port = rest.rpartition(":")
    if kind not in ("udpin", "udpout") or not port:
        raise ValueError(f"expected udpin:HOST:PORT or udpout:HOST:PORT, got {url!r}")
    return kind == "udpin", (host or "127.0.0.1", int(port))


def _clip(v: float, lo: int) -> int:
    return max(lo, min(1000, int(round(v))))


@dataclass(frozen=True)
class PilotStats:
    """What the pilot sent: stick messages, heartbeats, the longest vehicle-time gap between two stick
    messages, datagrams received."""

    sticks_sent: int
    heartbeats_sent: int
    max_stick_gap_s: float
    rx_messages: int


class Pilot:
    """A ground station with a joystick (module docstring).

    Args:
        url: ``udpin:HOST:PORT`` (default PX4 SITL's GCS peer ``udpin:127.0.0.1:14550``) or ``udpout:HOST:PORT``.
        sysid, compid: the GCS's MAVLink identity (QGroundControl's 255 / 190).
        target_system: PX4's system id (MANUAL_CONTROL's target and the commands'); 0: the first autopilot
            heard.
        streams: the stream rates asked for on connecting (:data:`PILOT_STREAMS`).
    """

    def __init__(self, url: str = "udpin:127.0.0.1:14550", sysid: int = 255, compid: int = 190,
                 target_system: int = 0, streams: Mapping[int, float] | None = None) -> None:
        self.url = url
        self._server, self._addr = _parse_url(url)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        if self._server:
            self.sock.bind(self._addr)
            self._dest: tuple[str, int] | None = None
        else:
            self.sock.bind(("0.0.0.0", 0))
            self._dest = self._addr
        self.sock.setblocking(False)
        self.tx = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True
        self.target_system = int(target_system)
        self.streams = dict(PILOT_STREAMS if streams is None else streams)
        self._lock = threading.Lock()  # sending (tx sequence) and the state below
        self._cond = threading.Condition(threading.Lock())
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        # the vehicle's state
        self.heartbeat: Any = None
        self.custom_mode = 0
        self.base_mode = 0
        self.system_status = 0
        self.landed_state = 0
        self.relative_alt_m = math.nan
        self.vz_m_s = 0.0
        self.vehicle_time = 0.0
        self.last: dict[str, Any] = {}
        self._autopilot: tuple[int, int] | None = None
        self._acks: list[tuple[int, Any]] = []
        self._ack_count = 0
        self._statustexts: list[str] = []
        # the stick stream
        self._sticks: tuple[int, int, int, int] | None = None
        self._stick_due_vt = 0.0
        self._stick_due_wall = 0.0
        self._last_stick_vt: float | None = None
        self._hb_due_vt = 0.0
        self._hb_due_wall = 0.0
        self._sticks_sent = 0
        self._heartbeats_sent = 0
        self._max_gap = 0.0
        self._rx_messages = 0

    # ---------------------------------------------------------------------------------------------
    # Life cycle
    # ---------------------------------------------------------------------------------------------
    def start(self, timeout_s: float = 30.0) -> Pilot:
        """Start the thread, wait for the autopilot's HEARTBEAT (wall seconds) and ask for the streams."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="pilot", daemon=True)
            self._thread.start()
        if not self.wait_for(lambda p: p.heartbeat is not None, timeout_s):
            raise TimeoutError(f"no autopilot HEARTBEAT on {self.url} within {timeout_s} s")
        for mid, hz in self.streams.items():
            self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 1e6 / hz if hz > 0 else -1.0, 0.0)
        return self

    def stop(self) -> None:
        """Stop the thread and close the socket."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None
        self.sock.close()

    def __enter__(self) -> Pilot:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def port(self) -> int:
        """The local UDP port."""
        return int(self.sock.getsockname()[1])

    # ---------------------------------------------------------------------------------------------
    # The vehicle's state
    # ---------------------------------------------------------------------------------------------
    @property
    def nav_state(self) -> int | None:
        """The nav state the last HEARTBEAT showed (None: unknown)."""
        return nav_state_from_custom_mode(self.custom_mode) if self.heartbeat is not None else None

    @property
    def mode(self) -> str:
        """The mode the last HEARTBEAT showed: POSCTL, OFFBOARD, HOLD, LAND, ... ("" before one)."""
        nav = self.nav_state
        return "" if nav is None else mode_name(nav)

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def landed(self) -> bool:
        """EXTENDED_SYS_STATE says on the ground."""
        return self.landed_state == M.MAV_LANDED_STATE_ON_GROUND

    @property
    def altitude(self) -> float:
        """Height above home (GLOBAL_POSITION_INT.relative_alt), m."""
        return self.relative_alt_m

    @property
    def statustexts(self) -> list[str]:
        with self._cond:
            return list(self._statustexts)

    def stats(self) -> PilotStats:
        with self._lock:
            return PilotStats(self._sticks_sent, self._heartbeats_sent, self._max_gap, self._rx_messages)

    @property
    def max_stick_gap_s(self) -> float:
        """The longest vehicle-time gap between two MANUAL_CONTROL sent (while the sticks were held)."""
        return self.stats().max_stick_gap_s

    def wait_for(self, predicate: Callable[[Pilot], bool], timeout_s: float = 10.0) -> bool:
        """Wait (wall seconds) until predicate(self) holds; False on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not predicate(self):
                rem = deadline - time.monotonic()
                if rem <= 0:
                    return False
                self._cond.wait(min(rem, 0.05))
        return True

    def wait_mode(self, name: str, timeout_s: float = 10.0) -> bool:
        """Wait until the HEARTBEAT shows mode ``name``."""
        return self.wait_for(lambda p: p.mode == name, timeout_s)

    def wait_vehicle_time(self, dt: float, timeout_s: float = 30.0) -> bool:
        """Wait until dt of the vehicle's time has passed."""
        t0 = self.vehicle_time
        return self.wait_for(lambda p: p.vehicle_time >= t0 + dt, timeout_s)

    # ---------------------------------------------------------------------------------------------
    # The pilot's inputs
    # ---------------------------------------------------------------------------------------------
    def sticks(self, x: int = 0, y: int = 0, z: int = 500, r: int = 0) -> None:
        """Hold the sticks (MANUAL_CONTROL x, y, r in -1000..1000, z 0..1000, 500 centre); the stream starts
        with the next send."""
        with self._lock:
            start = self._sticks is None
            self._sticks = (_clip(x, -1000), _clip(y, -1000), _clip(z, 0), _clip(r, -1000))
            if start:
                self._stick_due_vt = self.vehicle_time
                self._stick_due_wall = 0.0
                self._last_stick_vt = None
            self._send_sticks_locked(time.monotonic())

    def release(self) -> None:
        """Stop sending sticks (the joystick is gone: PX4's manual control loss)."""
        with self._lock:
            self._sticks = None

    def command(self, cmd: int, *params: float, timeout_s: float = 0.5, retries: int = 3) -> int:
        """COMMAND_LONG to the autopilot; the result of its COMMAND_ACK (MAV_RESULT). Raises TimeoutError
        without an ack after ``retries`` tries of ``timeout_s`` (wall seconds)."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        for attempt in range(max(1, retries)):
            with self._cond:
                mark = self._ack_count
            with self._lock:
                self._send_locked(self.tx.command_long_encode(self._target(), 1, cmd, attempt, *p))
            deadline = time.monotonic() + timeout_s
            with self._cond:
                while True:
                    for n, ack in self._acks:
                        if n >= mark and ack.command == cmd:
                            return int(ack.result)
                    rem = deadline - time.monotonic()
                    if rem <= 0:
                        break
                    self._cond.wait(min(rem, 0.05))
        raise TimeoutError(f"no COMMAND_ACK for command {cmd}")

    def set_mode(self, name: str) -> int:
        """DO_SET_MODE (param1 1: custom mode, param2 main mode, param3 sub mode) by name (:data:`MODES`)."""
        main, sub = MODES[name.upper()]
        return self.command(M.MAV_CMD_DO_SET_MODE, 1, main, sub)

    def arm(self) -> int:
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def disarm(self, force: bool = False) -> int:
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)

    def takeoff(self, height_m: float, climb_z: int = 850, lead_s: float = 0.3, timeout_s: float = 60.0) -> float:
        """A pilot's take-off in Position mode: sticks centred with the throttle down, POSCTL, arm, wait for
        the motors to spool up (1.2 s of vehicle time), throttle ``climb_z`` until the height above home is
        reached (``lead_s`` of climb ahead, for the braking), then the sticks centred. Returns the height.
        Raises RuntimeError if a step is refused, TimeoutError if the height is not reached."""
        self.sticks(z=0)
        self.wait_vehicle_time(0.3)
        if self.mode != "POSCTL":
            res = self.set_mode("POSCTL")
            if res != M.MAV_RESULT_ACCEPTED or not self.wait_mode("POSCTL", 5.0):
                raise RuntimeError(f"POSCTL refused (MAV_RESULT {res})")
        res = self.arm()
        if res != M.MAV_RESULT_ACCEPTED:
            raise RuntimeError(f"arming refused (MAV_RESULT {res}): {self.statustexts[-3:]}")
        self.wait_vehicle_time(1.2)
        self.sticks(z=climb_z)
        ok = self.wait_for(lambda p: p.altitude - p.vz_m_s * lead_s >= height_m, timeout_s)
        self.sticks()
        if not ok:
            raise TimeoutError(f"height {height_m} m not reached (at {self.altitude:.2f} m)")
        return self.altitude

    def land(self, descend_z: int = 250, timeout_s: float = 60.0) -> bool:
        """Descend with the throttle at ``descend_z`` until the vehicle is on the ground, then throttle down
        (PX4 disarms COM_DISARM_LAND later). True once landed."""
        self.sticks(z=descend_z)
        ok = self.wait_for(lambda p: p.landed, timeout_s)
        self.sticks(z=0)
        return ok

    # ---------------------------------------------------------------------------------------------
    # The thread
    # ---------------------------------------------------------------------------------------------
    def _target(self) -> int:
        return self.target_system or (self.heartbeat.get_srcSystem() if self.heartbeat is not None else 1)

    def _send_locked(self, msg: Any) -> None:
        dest = self._dest
        if dest is None:
            return
        try:
            self.sock.sendto(msg.pack(self.tx), dest)
        except OSError:
            pass
        self.tx.seq = (self.tx.seq + 1) & 0xFF

    def _send_sticks_locked(self, wall: float) -> None:
        s = self._sticks
        if s is None or self._dest is None:
            return
        x, y, z, r = s
        self._send_locked(self.tx.manual_control_encode(self._target(), x, y, z, r, 0))
        vt = self.vehicle_time
        if self._last_stick_vt is not None:
            self._max_gap = max(self._max_gap, vt - self._last_stick_vt)
        self._last_stick_vt = vt
        self._sticks_sent += 1
        # every 50 ms of vehicle time on a fixed grid; a new grid after a stall or a clock reset (reboot)
        due = self._stick_due_vt + _STICK_PERIOD_S
        if due < vt - _STICK_PERIOD_S or due > vt + 2 * _STICK_PERIOD_S:
            due = vt + _STICK_PERIOD_S
        self._stick_due_vt = due
        self._stick_due_wall = wall + _STICK_PERIOD_S

    def _periodic(self, wall: float) -> None:
        with self._lock:
            vt = self.vehicle_time
            if self._dest is not None and (vt >= self._hb_due_vt or wall >= self._hb_due_wall):
                self._send_locked(self.tx.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                           M.MAV_STATE_ACTIVE))
                self._heartbeats_sent += 1
                self._hb_due_vt = vt + _HEARTBEAT_PERIOD_S
                self._hb_due_wall = wall + _HEARTBEAT_PERIOD_S
            if self._sticks is not None and (vt >= self._stick_due_vt - 1e-6 or wall >= self._stick_due_wall):
                self._send_sticks_locked(wall)

    def _run(self) -> None:
        sock = self.sock
        while not self._stop.is_set():
            wall = time.monotonic()
            wait = max(0.0, min(self._stick_due_wall if self._sticks is not None else wall + 0.05,
                                self._hb_due_wall, wall + 0.05) - wall)
            try:
                r, _, _ = select.select([sock], [], [], wait)
            except (OSError, ValueError):
                return
            if r:
                self._receive()
            self._periodic(time.monotonic())

    def _receive(self) -> None:
        msgs: list[Any] = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if self._server and self._dest is None:
                self._dest = (addr[0], addr[1])  # answer the autopilot's address (udpin)
            try:
                msgs.extend(m for m in (self.rx.parse_buffer(data) or []) if m.get_msgId() >= 0)
            except Exception:  # noqa: BLE001 - a bad datagram must not stop the pilot
                self.rx.buf = bytearray()
                self.rx.buf_index = 0
        if not msgs:
            return
        with self._cond:
            for m in msgs:
                self._handle(m)
            self._cond.notify_all()

    def _handle(self, m: Any) -> None:
        self._rx_messages += 1
        ty = m.get_type()
        src = (m.get_srcSystem(), m.get_srcComponent())
        if self._autopilot is None:
            # the autopilot: the first heartbeat of an autopilot (PX4 forwards other components' messages)
            if ty != "HEARTBEAT" or m.autopilot == M.MAV_AUTOPILOT_INVALID or \
                    (self.target_system and src[0] != self.target_system):
                return
            self._autopilot = src
        if src != self._autopilot:
            return
        if ty == "HEARTBEAT":
            self.heartbeat = m
            self.custom_mode = int(m.custom_mode)
            self.base_mode = int(m.base_mode)
            self.system_status = int(m.system_status)
        elif ty == "TIMESYNC":
            if int(m.tc1) == 0 and int(m.ts1) > 0:
                self.vehicle_time = max(self.vehicle_time, int(m.ts1) * 1e-9)
        elif ty == "GLOBAL_POSITION_INT":
            self.relative_alt_m = m.relative_alt / 1000.0
            self.vz_m_s = m.vz / 100.0
            self.vehicle_time = max(self.vehicle_time, m.time_boot_ms / 1000.0)
        elif ty == "EXTENDED_SYS_STATE":
            self.landed_state = int(m.landed_state)
        elif ty == "COMMAND_ACK":
            self._acks.append((self._ack_count, m))
            self._ack_count += 1
            del self._acks[:-50]
        elif ty == "STATUSTEXT":
            text = m.text if isinstance(m.text, str) else bytes(m.text).decode("ascii", "replace")
            self._statustexts.append(text.rstrip("\x00"))
            del self._statustexts[:-200]
        self.last[ty] = m
