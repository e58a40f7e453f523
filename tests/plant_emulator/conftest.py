"""Helpers for the plant emulator tests: a socket-free harness around :class:`Px4`, a small pymavlink
UDP client, and a server factory fixture (random free ports, always stopped)."""

from __future__ import annotations

import math
import os
import select
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402
from pymavlink.dialects.v20 import development  # noqa: E402

from plant_emulator.px4 import Px4, Px4Config  # noqa: E402
from plant_emulator.scenario import load_scenario  # noqa: E402
from plant_emulator.server import EmulatorServer  # noqa: E402
from plant_emulator.vehicle import Vehicle  # noqa: E402

M = mavlink
RATES_ONLY = M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE  # 128
IGNORE_ALL = 0xFF  # neither attitude nor rates: not a setpoint, not a proof of life
ACC, TMP, DEN, UNS, FAIL = (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED, M.MAV_RESULT_DENIED,
                            M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_FAILED)
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = M.MAV_CMD_DO_SET_MODE
NAN = float("nan")


def decode_all(data: bytes) -> list[Any]:
    p = mavlink.MAVLink(None)
    p.robust_parsing = True
    return [m for m in (p.parse_buffer(data) or []) if m.get_msgId() >= 0]


class Harness:
    """Px4 + Vehicle driven without sockets, exactly like the server's event loop (no impairment).

    The vehicle is the generic :class:`Vehicle` (the PX4 logic is under test, not the SIH twin); EKF2's
    start-up is 1 s unless ``estimator_startup_s`` says otherwise (px4_sih_quadx's own is 36 s)."""

    def __init__(self, scenario: str = "px4_sih_quadx", params: dict[str, float] | None = None,
                 sysid: int = 255, compid: int = 190, vehicle: Any = None, recorder: Any = None, **cfg: Any) -> None:
        cfg.setdefault("estimator_startup_s", 1.0)
        self.vehicle = vehicle if vehicle is not None else Vehicle(load_scenario(scenario), physics_hz=1000.0, seed=0)
        self.px4 = Px4(self.vehicle, params=params, config=Px4Config(**cfg), recorder=recorder)
        self.tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = development.MAVLink(None)  # PX4's dialect (CURRENT_MODE)
        self.out: list[Any] = []
        #: with Px4Config(gcs_link=True): what the GCS link sent, and its own parser
        self.gcs_out: list[Any] = []
        self._gcs_rx = development.MAVLink(None)
        self._collect(self.px4.on_time(0.0))

    @property
    def t(self) -> float:
        return self.vehicle.t

    def _collect(self, items: list[tuple[int, bytes]]) -> None:
        for _, data in items:
            self.out.extend(self.rx.parse_buffer(data) or [])
        if "gcs" in self.px4.links:
            for _, data in self.px4.take_outbox("gcs"):
                self.gcs_out.extend(self._gcs_rx.parse_buffer(data) or [])

    def send(self, msg: Any, link: str = "onboard") -> list[Any]:
        """Deliver a message now on a link; returns the replies it produced on that link."""
        data = msg.pack(self.tx)
        self.tx.seq = (self.tx.seq + 1) & 0xFF
        decoded = mavlink.MAVLink(None).parse_buffer(data)[0]
        self.px4.handle(decoded, self.t, link)
        replies = []
        parser = self.rx if link == "onboard" else self._gcs_rx
        for _, b in self.px4.take_outbox(link):
            replies.extend(parser.parse_buffer(b) or [])
        (self.out if link == "onboard" else self.gcs_out).extend(replies)
        if link != "onboard":
            self._collect(self.px4.take_outbox())
        return replies

    def command(self, cmd: int, *params: float, target: tuple[int, int] = (1, 1), link: str = "onboard") -> int | None:
        """COMMAND_LONG -> result of its COMMAND_ACK (None if no ack)."""
        p = list(params) + [0.0] * (7 - len(params))
        replies = self.send(self.tx.command_long_encode(target[0], target[1], cmd, 0, *p), link)
        acks = [r for r in replies if r.get_type() == "COMMAND_ACK" and r.command == cmd]
        return acks[-1].result if acks else None

    def sat(self, type_mask: int = RATES_ONLY, rates: tuple[float, float, float] = (0.0, 0.0, 0.0),
            thrust: float = 0.0, q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0),
            target: tuple[int, int] = (1, 1)) -> None:
        self.send(self.tx.set_attitude_target_encode(int(self.t * 1000), target[0], target[1], type_mask, list(q),
                                                     rates[0], rates[1], rates[2], thrust))

    def run(self, duration: float, every: Callable[[Harness], None] | None = None,
            every_s: float = 0.02) -> None:
        """Advance simulated time by duration, calling every(self) each every_s (e.g. a setpoint)."""
        t_end = self.t + duration
        next_cb = self.t
        while self.t < t_end - 1e-9:
            if every is not None and self.t >= next_cb - 1e-9:
                every(self)
                next_cb += every_s
            t_next = min(self.px4.next_event_time(), t_end, next_cb if every is not None else math.inf)
            n = math.ceil((t_next - self.t) * 1000.0 - 1e-6)
            if n > 0:
                self.vehicle.advance(n / 1000.0)
            self._collect(self.px4.on_time(self.t))

    def last(self, type_name: str, link: str = "onboard") -> Any:
        for m in reversed(self.out if link == "onboard" else self.gcs_out):
            if m.get_type() == type_name:
                return m
        raise AssertionError(f"no {type_name} received")

    def of_type(self, type_name: str, link: str = "onboard") -> list[Any]:
        return [m for m in (self.out if link == "onboard" else self.gcs_out) if m.get_type() == type_name]

    def statustexts(self) -> list[str]:
        """The STATUSTEXTs without PX4's trailing tab (commander's texts end in one)."""
        return [m.text.rstrip("\t") for m in self.of_type("STATUSTEXT")]


@pytest.fixture
def harness() -> Callable[..., Harness]:
    return Harness


def stream(h: Harness) -> None:
    """A proof-of-life rate setpoint with zero thrust."""
    h.sat(RATES_ONLY, (0, 0, 0), 0.0)


class Joystick:
    """A pilot's sticks for the harness: :meth:`__call__` (a ``Harness.run`` callback, every 50 ms) sends
    MANUAL_CONTROL with the current x, y, z, r (z 0..1000, 500 centre) on ``link`` while :attr:`on`;
    ``also`` runs another callback each time (a setpoint stream)."""

    def __init__(self, z: int = 500, x: int = 0, y: int = 0, r: int = 0, link: str = "onboard",
                 also: Callable[[Harness], None] | None = None) -> None:
        self.x, self.y, self.z, self.r = x, y, z, r
        self.link = link
        self.on = True
        self.also = also

    def set(self, **kw: int) -> Joystick:
        for k, v in kw.items():
            setattr(self, k, v)
        return self

    def __call__(self, h: Harness) -> None:
        if self.on:
            h.send(h.tx.manual_control_encode(1, self.x, self.y, self.z, self.r, 0), self.link)
        if self.also is not None:
            self.also(h)


def posctl_takeoff(h: Harness, js: Joystick, height: float = 2.0, climb_z: int = 850) -> None:
    """A pilot's take-off in Position mode with the harness: sticks (throttle down) for 0.3 s, arm, the motors'
    spool-up, climb to ``height`` above the ground and centre the sticks."""
    js.set(z=0, x=0, y=0, r=0)
    js.on = True
    h.run(max(0.3, 1.1 - h.t), js, 0.05)  # the sticks are seen and EKF2 has started
    assert h.px4.mode == "POSCTL"  # the first joystick input selected Position mode (never a mode change)
    assert h.command(ARM, 1) == ACC
    h.run(1.1, js, 0.05)
    js.z = climb_z
    t_end = h.t + 20.0
    while -h.vehicle.state.position[2] < height - 0.3 and h.t < t_end:
        h.run(0.05, js, 0.05)
    js.z = 500


def armed_offboard(h: Harness, thrust: float = 0.0) -> None:
    h.run(1.1, stream)
    assert h.command(SET_MODE, 1, 6) == ACC
    assert h.command(ARM, 1) == ACC
    assert h.px4.mode == "OFFBOARD" and h.px4.armed


def climb(h: Harness, z_target: float = -3.0, duration: float = 6.0) -> None:
    """Fly an altitude P loop in OFFBOARD rate mode (the SIH quad hovers at 0.49)."""
    def ctrl(hh: Harness) -> None:
        st = hh.vehicle.state
        thr = 0.49 + 0.12 * (st.position[2] - z_target) + 0.08 * st.velocity[2]
        hh.sat(RATES_ONLY, (0, 0, 0), min(max(thr, 0.0), 1.0))
    h.run(duration, ctrl, 0.004)


class MavClient:
    """A small pymavlink client over UDP (127.0.0.1) for one emulator.

    It answers every ATTITUDE_QUATERNION with a SET_ATTITUDE_TARGET made by :attr:`setpoint`
    (``f(client) -> (type_mask, rates, thrust) | None``; None: no answer). The default answer ignores
    everything (type_mask 0xFF): it releases the lockstep clock without being a proof of life.
    """

    def __init__(self, port: int, sysid: int = 255, compid: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.dest = ("127.0.0.1", port)
        self.tx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.last: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.log: list[tuple[float, Any]] = []  # (sim time, message) of selected types
        self.keep: set[str] = {"COMMAND_ACK", "STATUSTEXT", "PARAM_VALUE", "HEARTBEAT", "EXTENDED_SYS_STATE",
                               "TIMESYNC", "AUTOPILOT_VERSION", "HOME_POSITION", "MESSAGE_INTERVAL", "PING"}
        self.sim_t = 0.0
        self.setpoint: Callable[[MavClient], tuple[int, tuple[float, float, float], float] | None] = \
            lambda c: (IGNORE_ALL, (0.0, 0.0, 0.0), 0.0)
        self.on_message: Callable[[MavClient, Any], None] | None = None

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def close(self) -> None:
        self.sock.close()

    def send(self, msg: Any) -> None:
        self.sock.sendto(msg.pack(self.tx), self.dest)
        self.tx.seq = (self.tx.seq + 1) & 0xFF

    def send_raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    def heartbeat(self) -> None:
        self.send(self.tx.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def _handle(self, m: Any) -> None:
        ty = m.get_type()
        self.last[ty] = m
        self.counts[ty] = self.counts.get(ty, 0) + 1
        tb = getattr(m, "time_boot_ms", None)
        if tb is not None and ty in ("ATTITUDE_QUATERNION", "ATTITUDE", "LOCAL_POSITION_NED"):
            self.sim_t = max(self.sim_t, tb / 1000.0)
        if ty in self.keep:
            self.log.append((self.sim_t, m))
        if self.on_message is not None:
            self.on_message(self, m)
        if ty == "ATTITUDE_QUATERNION":
            sp = self.setpoint(self)
            if sp is not None:
                tm, r, thr = sp
                self.send(self.tx.set_attitude_target_encode(m.time_boot_ms, 1, 1, tm, [1, 0, 0, 0], r[0], r[1], r[2],
                                                             thr))

    def pump(self, timeout: float = 0.05) -> int:
        """Receive and handle whatever arrives within timeout (wall s). Returns messages handled."""
        n = 0
        r, _, _ = select.select([self.sock], [], [], timeout)
        if not r:
            return 0
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            for m in self.rx.parse_buffer(data) or []:
                if m.get_msgId() >= 0:
                    self._handle(m)
                    n += 1
        return n

    def pump_until(self, pred: Callable[[MavClient], bool], timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pred(self):
                return True
            self.pump(0.02)
        return pred(self)

    def pump_for_sim(self, dt: float, timeout: float = 30.0) -> None:
        """Pump until simulated time (seen in telemetry) advanced by dt."""
        t0 = self.sim_t
        assert self.pump_until(lambda c: c.sim_t >= t0 + dt, timeout), f"sim time stuck at {self.sim_t}"

    def connect(self, timeout: float = 10.0) -> None:
        """Send a heartbeat and wait for the vehicle's."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.heartbeat()
            if self.pump_until(lambda c: "HEARTBEAT" in c.last, 0.3):
                return
        raise TimeoutError("no HEARTBEAT from the emulator")

    def wait(self, type_name: str, pred: Callable[[Any], bool] = lambda m: True, timeout: float = 10.0,
             after: int = 0) -> Any:
        """Wait for a logged message (type in :attr:`keep`) at log index >= after matching pred."""
        assert type_name in self.keep
        deadline = time.monotonic() + timeout
        i = after
        while True:
            while i < len(self.log):
                m = self.log[i][1]
                i += 1
                if m.get_type() == type_name and pred(m):
                    return m
            if time.monotonic() > deadline:
                raise TimeoutError(f"no {type_name} matching within {timeout} s")
            self.pump(0.02)

    def command(self, cmd: int, *params: float, target: tuple[int, int] = (1, 1), timeout: float = 5.0,
                use_int: bool = False) -> int:
        """COMMAND_LONG (or COMMAND_INT) and wait for its COMMAND_ACK; returns the result."""
        p = list(params) + [0.0] * (7 - len(params))
        mark = len(self.log)
        if use_int:
            self.send(self.tx.command_int_encode(target[0], target[1], 0, cmd, 0, 0, p[0], p[1], p[2], p[3],
                                                 int(p[4]), int(p[5]), p[6]))
        else:
            self.send(self.tx.command_long_encode(target[0], target[1], cmd, 0, *p))
        ack = self.wait("COMMAND_ACK", lambda m: m.command == cmd, timeout, after=mark)
        return int(ack.result)

    def set_rate(self, msgid: int, hz: float) -> int:
        return self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / hz if hz > 0 else -1)

    def heartbeat_state(self) -> tuple[bool, int, int]:
        """(armed, main mode, sub mode) from the last HEARTBEAT."""
        hb = self.last["HEARTBEAT"]
        return (bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), (hb.custom_mode >> 16) & 0xFF,
                (hb.custom_mode >> 24) & 0xFF)


@pytest.fixture
def emulator() -> Iterator[Callable[..., tuple[EmulatorServer, MavClient]]]:
    """Factory: ``srv, cli = emulator(lockstep=True, **kw)`` - started on a free port, with a
    connected client; everything is stopped at teardown. EKF2's start-up is 1 s unless
    ``estimator_startup_s`` says otherwise (px4_sih_quadx's own 36 s would slow every test down).

    The client's socket is the emulator's peer from the start: in lockstep the clock runs freely until
    the first ATTITUDE_QUATERNION (the estimator's start-up), and the client must not miss that instant
    (otherwise it would connect at a sim time that depends on the machine's load)."""
    made: list[tuple[EmulatorServer, MavClient]] = []

    def make(**kw: Any) -> tuple[EmulatorServer, MavClient]:
        kw.setdefault("bind", ("127.0.0.1", 0))
        kw.setdefault("lockstep", True)
        kw.setdefault("estimator_startup_s", 1.0)
        cli = MavClient(0)
        kw.setdefault("peer", ("127.0.0.1", cli.port))
        try:
            srv = EmulatorServer(**kw)
            cli.dest = ("127.0.0.1", srv.bound_port)
        except BaseException:
            cli.close()
            raise
        made.append((srv, cli))
        srv.start()
        cli.connect()
        return srv, cli

    yield make
    for srv, cli in made:
        srv.stop()
        cli.close()
        assert srv.error is None, f"emulator loop failed: {srv.error!r}"


class SerialClient(MavClient):
    """:class:`MavClient` on the emulator's serial link: it opens the pty's slave (the symlink ``path``) as a
    program opens a UART and reads MAVLink from it as a byte stream."""

    def __init__(self, path: str, sysid: int = 255, compid: int = 190) -> None:
        super().__init__(0, sysid, compid)
        self.sock.close()
        self.fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        self.rx_bytes = 0

    @property
    def port(self) -> int:
        raise AttributeError("a serial client has no port")

    def close(self) -> None:
        os.close(self.fd)

    def send(self, msg: Any) -> None:
        os.write(self.fd, msg.pack(self.tx))
        self.tx.seq = (self.tx.seq + 1) & 0xFF

    def send_raw(self, data: bytes) -> None:
        os.write(self.fd, data)

    def pump(self, timeout: float = 0.05) -> int:
        r, _, _ = select.select([self.fd], [], [], timeout)
        if not r:
            return 0
        n = 0
        while True:
            try:
                data = os.read(self.fd, 65536)
            except BlockingIOError:
                break
            if not data:
                break
            self.rx_bytes += len(data)
            for m in self.rx.parse_buffer(data) or []:
                if m.get_msgId() >= 0:
                    self._handle(m)
                    n += 1
        return n
