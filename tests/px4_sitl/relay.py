"""A UDP relay between a vehicle's onboard MAVLink link and a companion program, for tests: it forwards every
datagram both ways, can cut the link for a while, and records what crossed it.

    relay = Relay(vehicle_port=14540, daemon_port=D).start()   # PX4 sends to 14540; the daemon listens on D
    relay.cut(2.0)                                             # nothing crosses for 2 s
    relay.records                                              # (time, direction, message name, details)

PX4 SITL sends its onboard link to 127.0.0.1:14540 and answers whoever sends to it (its partner latch): the
relay binds 14540, forwards to the daemon's ``udpin:127.0.0.1:D`` from a socket of its own, and forwards the
daemon's answers to the address PX4 sent from. What it records (monotonic wall time, parsed with pymavlink):
the vehicle's HEARTBEATs (mode, system_status, armed), CURRENT_MODEs, ATTITUDE_TARGETs (thrust) and
HIL_STATE_QUATERNIONs (PX4 SIH's truth, when the daemon asked for it), and the daemon's SET_ATTITUDE_TARGETs
(thrust) and COMMAND_LONGs. A datagram dropped by a cut is recorded as dropped.
"""

from __future__ import annotations

import os
import select
import socket
import threading
import time
from dataclasses import dataclass

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402

mav = mavutil.mavlink


@dataclass(frozen=True)
class Record:
    t: float  # time.monotonic()
    direction: str  # "vehicle" (from the vehicle) | "daemon" (from the daemon)
    name: str  # message type
    mode: tuple[int, int] | None = None  # HEARTBEAT / CURRENT_MODE: (main, sub) of the mode flown
    intended: tuple[int, int] | None = None  # CURRENT_MODE's intended mode
    system_status: int | None = None
    armed: bool | None = None
    command: int | None = None  # COMMAND_LONG's command
    thrust: float | None = None  # SET_ATTITUDE_TARGET (daemon) / ATTITUDE_TARGET (vehicle): normalized thrust
    truth: tuple[float, ...] | None = None  # HIL_STATE_QUATERNION: (lat deg, lon deg, alt m, qw, qx, qy, qz)
    position: tuple[float, float, float] | None = None  # LOCAL_POSITION_NED: EKF2's estimate (x, y, z m)
    dropped: bool = False


def _mode(custom_mode: int) -> tuple[int, int]:
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


class Relay:
    def __init__(self, vehicle_port: int = 14540, daemon_port: int = 0, host: str = "127.0.0.1") -> None:
        self.host = host
        self.vehicle_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_sock.bind((host, vehicle_port))
        self.daemon_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.daemon_sock.bind((host, 0))
        self.daemon_addr = (host, daemon_port)
        self.vehicle_addr: tuple[str, int] | None = None
        self.records: list[Record] = []
        self._cut_until = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="relay", daemon=True)
        self._parsers = {"vehicle": mav.MAVLink(None), "daemon": mav.MAVLink(None)}
        for p in self._parsers.values():
            p.robust_parsing = True
        self.lock = threading.Lock()

    def start(self) -> Relay:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self.vehicle_sock.close()
        self.daemon_sock.close()

    def cut(self, seconds: float) -> None:
        """Drop everything both ways for ``seconds`` from now."""
        self._cut_until = time.monotonic() + float(seconds)

    @property
    def cutting(self) -> bool:
        return time.monotonic() < self._cut_until

    def _record(self, direction: str, data: bytes, dropped: bool) -> None:
        try:
            msgs = self._parsers[direction].parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a test tool: never stop relaying
            return
        now = time.monotonic()
        out = []
        for m in msgs:
            name = m.get_type()
            if direction == "vehicle" and name == "HEARTBEAT" and m.get_srcComponent() == 1:
                out.append(Record(now, direction, name, mode=_mode(m.custom_mode), system_status=m.system_status,
                                  armed=bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED), dropped=dropped))
            elif direction == "vehicle" and name == "HIL_STATE_QUATERNION":
                q = tuple(float(c) for c in m.attitude_quaternion)
                out.append(Record(now, direction, name, truth=(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, *q),
                                  dropped=dropped))
            elif direction == "vehicle" and name == "LOCAL_POSITION_NED":
                out.append(Record(now, direction, name, position=(float(m.x), float(m.y), float(m.z)),
                                  dropped=dropped))
            elif direction == "vehicle" and name == "ATTITUDE_TARGET":
                out.append(Record(now, direction, name, thrust=float(m.thrust), dropped=dropped))
            elif direction == "vehicle" and name == "CURRENT_MODE":
                out.append(Record(now, direction, name, mode=_mode(m.custom_mode),
                                  intended=_mode(m.intended_custom_mode), dropped=dropped))
            elif direction == "daemon" and name == "SET_ATTITUDE_TARGET":
                out.append(Record(now, direction, name, thrust=float(m.thrust), dropped=dropped))
            elif direction == "daemon" and name == "SET_POSITION_TARGET_LOCAL_NED":
                out.append(Record(now, direction, name, dropped=dropped))
            elif direction == "daemon" and name in ("COMMAND_LONG", "COMMAND_INT"):
                out.append(Record(now, direction, name, command=getattr(m, "command", None), dropped=dropped))
        if out:
            with self.lock:
                self.records.extend(out)

    def _run(self) -> None:
        socks = [self.vehicle_sock, self.daemon_sock]
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select(socks, [], [], 0.05)
            except (OSError, ValueError):
                return
            for s in ready:
                try:
                    data, addr = s.recvfrom(65535)
                except OSError:
                    continue
                dropped = self.cutting
                if s is self.vehicle_sock:
                    self.vehicle_addr = addr
                    self._record("vehicle", data, dropped)
                    if not dropped:
                        try:
                            self.daemon_sock.sendto(data, self.daemon_addr)
                        except OSError:
                            pass
                else:
                    self._record("daemon", data, dropped)
                    if not dropped and self.vehicle_addr is not None:
                        try:
                            self.vehicle_sock.sendto(data, self.vehicle_addr)
                        except OSError:
                            pass

    # ---- what the tests ask ----------------------------------------------------------------------
    def snapshot(self) -> list[Record]:
        with self.lock:
            return list(self.records)

    def setpoints_between(self, t0: float, t1: float) -> int:
        return sum(1 for r in self.snapshot() if r.name == "SET_ATTITUDE_TARGET" and t0 < r.t <= t1
                   and not r.dropped)

    def velocity_holds(self) -> list[float]:
        """Times of the guardian's zero-velocity setpoints (SET_POSITION_TARGET_LOCAL_NED) that crossed."""
        return [r.t for r in self.snapshot() if r.name == "SET_POSITION_TARGET_LOCAL_NED" and not r.dropped]

    def commands(self) -> list[int]:
        return [r.command for r in self.snapshot() if r.name in ("COMMAND_LONG", "COMMAND_INT")]

    def first_mode_change(self, after: float, away_from: tuple[int, int]) -> float | None:
        """The time of the first message from the vehicle (HEARTBEAT or CURRENT_MODE) after ``after`` that
        shows a mode other than ``away_from``."""
        for r in self.snapshot():
            if r.direction == "vehicle" and r.t > after and r.mode is not None and r.mode != away_from \
                    and not r.dropped:
                return r.t
        return None
