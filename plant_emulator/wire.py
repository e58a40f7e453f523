"""The emulator's wire: UDP endpoint, simulated clocks, and seeded link impairment.

Nothing here knows MAVLink beyond "a datagram" and an integer tag (the message id) that rides along
with each outgoing packet, so that the server can tell when an ATTITUDE_QUATERNION actually left.

* :class:`PtyEndpoint` / :class:`SerialWire` - a serial port instead: a pseudo-terminal pair (the client opens
  the slave's path, e.g. a symlink /tmp/ttyAMA0, like a UART) and one direction of a UART in simulated time
  (at most baud / 10 bytes a second; bytes beyond that wait their turn).
* :class:`UdpEndpoint` - one non-blocking UDP socket bound like PX4 SITL's onboard link (default
  127.0.0.1:14580), sending to a configured peer (default 127.0.0.1:14540) until someone sends to us,
  then to whoever sent last (so both ``udpout:`` clients and listening clients such as MAVSDK's
  ``udpin://0.0.0.0:14540`` work).
* :class:`RealTimeClock` - simulated time follows the wall clock times a speed factor.
* :class:`LockstepGate` - the wall-clock side of lockstep mode (see :mod:`plant_emulator.server`).
* :class:`Impairment` / :class:`ImpairedChannel` - per-direction latency, jitter, loss and duplication
  drawn from a seeded ``numpy.random.Generator``, link-cut windows (both directions dropped) and sensor
  dropout windows (a named stream stops), all in **simulated** time, so a run is replayable from its
  seed (in lockstep mode, with a deterministic client).

Every random draw happens in packet order, so the same packets at the same simulated times give the
same fate.
"""

from __future__ import annotations

import errno
import heapq
import math
import os
import select
import socket
import termios
import time
import tty
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "DirectionImpairment",
    "Impairment",
    "ImpairedChannel",
    "LockstepGate",
    "PtyEndpoint",
    "RealTimeClock",
    "SerialWire",
    "SensorDropout",
    "UdpEndpoint",
    "Window",
    "parse_hostport",
]

#: Socket buffer size asked for both directions (the kernel may cap it, see net.core.rmem_max).
SOCKET_BUFFER_BYTES = 4 * 1024 * 1024
#: Largest datagram we read (a MAVLink 2 frame is at most 280 bytes; PX4 may pack several).
MAX_DATAGRAM = 65535


def parse_hostport(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """Parse ``HOST:PORT`` (or ``:PORT`` / ``PORT``) into a ``(host, port)`` tuple.

    Raises:
        ValueError: malformed text or a port outside 0..65535.
    """
    s = str(text).strip()
    if "://" in s:
        s = s.split("://", 1)[1]
    host, sep, port_s = s.rpartition(":")
    if not sep:
        host, port_s = "", s
    host = host.strip("[]") or default_host
    try:
        port = int(port_s)
    except ValueError as exc:
        raise ValueError(f"expected HOST:PORT, got {text!r}") from exc
    if not 0 <= port <= 65535:
        raise ValueError(f"port out of range in {text!r}")
    return host, port


# --------------------------------------------------------------------------------------------------
# Impairment description
# --------------------------------------------------------------------------------------------------


def _check_prob(name: str, x: float) -> float:
    x = float(x)
    if not (math.isfinite(x) and 0.0 <= x <= 1.0):
        raise ValueError(f"{name} must be a probability in [0, 1], got {x!r}")
    return x


def _check_nonneg(name: str, x: float) -> float:
    x = float(x)
    if not (math.isfinite(x) and x >= 0.0):
        raise ValueError(f"{name} must be finite and >= 0, got {x!r}")
    return x


@dataclass(frozen=True)
class DirectionImpairment:
    """Impairment of one direction of the link.

    latency_s: constant delay, simulated seconds.
    jitter_s: extra delay drawn uniformly in [0, jitter_s] per packet (can reorder packets).
    loss: probability a packet is dropped.
    duplicate: probability a delivered packet is delivered twice (the copy gets its own jitter).
    """

    latency_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    duplicate: float = 0.0

    def __post_init__(self) -> None:
        _check_nonneg("latency_s", self.latency_s)
        _check_nonneg("jitter_s", self.jitter_s)
        _check_prob("loss", self.loss)
        _check_prob("duplicate", self.duplicate)

    @property
    def active(self) -> bool:
        """True if this direction does anything to packets."""
        return bool(self.latency_s or self.jitter_s or self.loss or self.duplicate)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> DirectionImpairment:
        """Build from a mapping with keys latency_s, jitter_s, loss, duplicate (all optional)."""
        d = dict(d or {})
        unknown = set(d) - {"latency_s", "jitter_s", "loss", "duplicate"}
        if unknown:
            raise ValueError(f"unknown impairment keys {sorted(unknown)}")
        return cls(**{k: float(v) for k, v in d.items()})


@dataclass(frozen=True)
class Window:
    """A window of simulated time [start_s, start_s + duration_s)."""

    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        _check_nonneg("start_s", self.start_s)
        _check_nonneg("duration_s", self.duration_s)

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def contains(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s


@dataclass(frozen=True)
class SensorDropout:
    """A telemetry stream (MAVLink message name, e.g. ``"LOCAL_POSITION_NED"``) that stops for a window
    of simulated time, as when PX4 loses that estimate."""

    stream: str
    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        _check_nonneg("start_s", self.start_s)
        _check_nonneg("duration_s", self.duration_s)
        object.__setattr__(self, "stream", str(self.stream).upper())

    def contains(self, t: float) -> bool:
        return self.start_s <= t < self.start_s + self.duration_s


@dataclass
class Impairment:
    """Everything done to the link on purpose.

    uplink: client -> vehicle (setpoints and commands). Its latency delays when a setpoint takes effect.
    downlink: vehicle -> client (telemetry, acks).
    cuts: windows in which both directions are dropped.
    sensor_dropouts: telemetry streams stopped for a window.
    seed: RNG seed; ``None`` takes the server's seed.
    """

    uplink: DirectionImpairment = field(default_factory=DirectionImpairment)
    downlink: DirectionImpairment = field(default_factory=DirectionImpairment)
    cuts: list[Window] = field(default_factory=list)
    sensor_dropouts: list[SensorDropout] = field(default_factory=list)
    seed: int | None = None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None) -> Impairment:
        """Build from a mapping (e.g. parsed YAML)::

            uplink: {latency_s: 0.01, jitter_s: 0.002, loss: 0.05, duplicate: 0.01}
            downlink: {loss: 0.02}
            cuts: [{start_s: 10, duration_s: 2}]
            sensor_dropouts: [{stream: LOCAL_POSITION_NED, start_s: 5, duration_s: 1}]
            seed: 3
        """
        d = dict(d or {})
        unknown = set(d) - {"uplink", "downlink", "cuts", "sensor_dropouts", "seed"}
        if unknown:
            raise ValueError(f"unknown impairment keys {sorted(unknown)}")
        cuts = [Window(float(c["start_s"]), float(c["duration_s"])) for c in d.get("cuts") or []]
        drops = [SensorDropout(str(s["stream"]), float(s["start_s"]), float(s["duration_s"]))
                 for s in d.get("sensor_dropouts") or []]
        seed = d.get("seed")
        return cls(uplink=DirectionImpairment.from_dict(d.get("uplink")),
                   downlink=DirectionImpairment.from_dict(d.get("downlink")),
                   cuts=cuts, sensor_dropouts=drops, seed=None if seed is None else int(seed))

    def is_cut(self, t: float) -> bool:
        """True if the link is cut at simulated time t."""
        for w in self.cuts:
            if w.contains(t):
                return True
        return False

    def stream_dropped(self, name: str, t: float) -> bool:
        """True if the telemetry stream ``name`` is in a dropout window at simulated time t."""
        for d in self.sensor_dropouts:
            if d.stream == name and d.contains(t):
                return True
        return False


@dataclass
class ChannelStats:
    """Counters of one direction."""

    submitted: int = 0
    delivered: int = 0
    lost: int = 0
    cut: int = 0
    duplicated: int = 0


class ImpairedChannel:
    """One direction of the link: packets go in with a simulated time, come out when due.

    Args:
        spec: the direction's impairment.
        impairment: the whole impairment (for link-cut windows).
        rng: the direction's random generator.
    """

    def __init__(self, spec: DirectionImpairment, impairment: Impairment, rng: np.random.Generator) -> None:
        self.spec = spec
        self.impairment = impairment
        self.rng = rng
        self.stats = ChannelStats()
        self._q: list[tuple[float, int, Any, int]] = []
        self._seq = 0
        #: True if the last :meth:`submit` dropped its packet (loss or cut), False if it was delivered
        #: or queued.
        self.last_dropped = False

    @property
    def passthrough(self) -> bool:
        """True if packets pass untouched (no delay, no loss, no duplication, no cut windows)."""
        return not self.spec.active and not self.impairment.cuts

    def _delay(self) -> float:
        sp = self.spec
        d = sp.latency_s
        if sp.jitter_s > 0.0:
            d += sp.jitter_s * float(self.rng.random())
        return d

    def submit(self, t: float, payload: Any, tag: int = -1) -> list[tuple[Any, int]]:
        """Offer a packet (any object: bytes, or a list of decoded messages) at simulated time t.
        Returns the packets due immediately (zero delay); delayed ones are queued for :meth:`due`."""
        st = self.stats
        st.submitted += 1
        self.last_dropped = True
        if self.impairment.cuts and self.impairment.is_cut(t):
            st.cut += 1
            return []
        sp = self.spec
        if sp.loss > 0.0 and float(self.rng.random()) < sp.loss:
            st.lost += 1
            return []
        self.last_dropped = False
        copies = 1
        if sp.duplicate > 0.0 and float(self.rng.random()) < sp.duplicate:
            copies = 2
            st.duplicated += 1
        out: list[tuple[Any, int]] = []
        for _ in range(copies):
            d = self._delay()
            if d <= 0.0:
                out.append((payload, tag))
            else:
                self._seq += 1
                heapq.heappush(self._q, (t + d, self._seq, payload, tag))
        st.delivered += len(out)
        return out

    def due(self, t: float) -> list[tuple[Any, int]]:
        """Pop the queued packets whose release time is <= t (in release order). A packet whose
        release falls into a cut window is dropped then."""
        q = self._q
        out: list[tuple[Any, int]] = []
        imp = self.impairment
        while q and q[0][0] <= t + 1e-12:
            rel, _, payload, tag = heapq.heappop(q)
            if imp.cuts and imp.is_cut(rel):
                self.stats.cut += 1
                continue
            out.append((payload, tag))
        self.stats.delivered += len(out)
        return out

    def next_release(self) -> float:
        """Simulated time of the next queued packet, or +inf."""
        return self._q[0][0] if self._q else math.inf

    def clear(self) -> None:
        self._q.clear()


def make_channels(impairment: Impairment, seed: int) -> tuple[ImpairedChannel, ImpairedChannel]:
    """The (uplink, downlink) channels with independent RNG streams spawned from the seed."""
    s = impairment.seed if impairment.seed is not None else seed
    up_ss, down_ss = np.random.SeedSequence(int(s)).spawn(2)
    up = ImpairedChannel(impairment.uplink, impairment, np.random.Generator(np.random.PCG64(up_ss)))
    down = ImpairedChannel(impairment.downlink, impairment, np.random.Generator(np.random.PCG64(down_ss)))
    return up, down


# --------------------------------------------------------------------------------------------------
# Clocks
# --------------------------------------------------------------------------------------------------


class RealTimeClock:
    """Simulated time = anchor + speed x (wall - wall anchor).

    If the simulation falls behind by more than ``max_lag_s`` of wall time (slow machine, debugger),
    the anchor is moved instead of running a long catch-up burst; :attr:`overruns` counts that.
    """

    def __init__(self, speed: float = 1.0, max_lag_s: float = 0.25) -> None:
        speed = float(speed)
        if not (math.isfinite(speed) and speed > 0):
            raise ValueError(f"speed must be a positive number, got {speed!r}")
        self.speed = speed
        self.max_lag_s = float(max_lag_s)
        self.overruns = 0
        self._wall0 = time.monotonic()
        self._sim0 = 0.0

    def reset(self, sim_t: float) -> None:
        """Anchor simulated time sim_t at the current wall time."""
        self._wall0 = time.monotonic()
        self._sim0 = float(sim_t)

    def target(self) -> float:
        """The simulated time that should have been reached now."""
        return self._sim0 + (time.monotonic() - self._wall0) * self.speed

    def wall_until(self, sim_t: float) -> float:
        """Wall seconds from now until simulated time sim_t is due (may be negative)."""
        return (self._wall0 + (sim_t - self._sim0) / self.speed) - time.monotonic()

    def check_lag(self, sim_t: float) -> None:
        """Re-anchor if the simulation at sim_t lags the wall clock by more than max_lag_s."""
        lag_wall = (self.target() - sim_t) / self.speed
        if lag_wall > self.max_lag_s:
            self.overruns += 1
            self.reset(sim_t)


class LockstepGate:
    """The wall-clock side of lockstep: after each sync point the simulated clock stops until the
    client answers (:meth:`release`) or ``timeout_s`` of wall time has passed.

    Attributes:
        waits: sync points armed; answered: released by the client; timeouts: released by timeout.
        engaged: the client answered the last sync point, so it is streaming in step: the server then
            waits longer for it (a momentarily starved client does not lose its period). One timeout
            disengages the gate until the client answers again.
    """

    def __init__(self) -> None:
        self.armed = False
        self.deadline = 0.0
        self.waits = 0
        self.answered = 0
        self.timeouts = 0
        self.engaged = False
        self._expect = True

    def arm(self, timeout_s: float, expect_answer: bool = True) -> None:
        """Stop the simulated clock now, for at most timeout_s of wall time. ``expect_answer`` False (the
        sync message was lost on the way) keeps the engaged state through the timeout."""
        self.armed = True
        self.deadline = time.monotonic() + max(0.0, float(timeout_s))
        self.waits += 1
        self._expect = expect_answer

    def release(self) -> None:
        """The client answered: the simulated clock may run again."""
        if self.armed:
            self.armed = False
            self.answered += 1
            self.engaged = True

    def remaining(self) -> float:
        """Wall seconds left before the timeout (0 when not armed); releases on expiry."""
        if not self.armed:
            return 0.0
        r = self.deadline - time.monotonic()
        if r <= 0.0:
            self.armed = False
            self.timeouts += 1
            if self._expect:
                self.engaged = False
            return 0.0
        return r


# --------------------------------------------------------------------------------------------------
# UDP
# --------------------------------------------------------------------------------------------------


LATCH_AFTER_S = 3.0  # PX4 mavlink_receiver: a non-localhost partner is latched only after 3 s


class UdpEndpoint:
    """A non-blocking UDP socket with big buffers, with PX4's client latch.

    PX4's ``mavlink_receiver.cpp`` (UDP) sends to its configured partner until it hears a client, then
    latches the source address of the first datagram it receives, once and for good: at once when the
    configured partner is localhost (127.0.0.1, SITL's default), otherwise only after the link has run
    3 s; datagrams that arrive before the latch are dropped unparsed. After the latch PX4 still parses
    datagrams from any address (only MAVLink signing keeps strangers out) but never sends to them.

    Args:
        bind: local (host, port); port 0 picks a free port (see :attr:`bound_port`).
        peer: the configured partner: where to send until the latch; ``None`` sends nothing until then
            (and latches like a localhost partner).
    """

    def __init__(self, bind: tuple[str, int] = ("127.0.0.1", 14580),
                 peer: tuple[str, int] | None = ("127.0.0.1", 14540)) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for opt in (socket.SO_RCVBUF, socket.SO_SNDBUF):
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, opt, SOCKET_BUFFER_BYTES)
            except OSError:
                pass
        self.sock.setblocking(False)
        self.sock.bind((bind[0], int(bind[1])))
        self.peer = (peer[0], int(peer[1])) if peer is not None else None
        self.last_sender: tuple[str, int] | None = None
        self.client: tuple[str, int] | None = None  # the latched client (PX4's client source address)
        self.rx_unlatched = 0  # datagrams dropped before the latch
        self.rx_foreign = 0  # datagrams from an address other than the latched client (still parsed)
        self.rx_datagrams = 0
        self.tx_datagrams = 0
        self.tx_errors = 0
        self._closed = False

    @property
    def bound_address(self) -> tuple[str, int]:
        return self.sock.getsockname()[:2]

    @property
    def bound_port(self) -> int:
        return int(self.sock.getsockname()[1])

    @property
    def destination(self) -> tuple[str, int] | None:
        """Where datagrams go now: the latched client, else the configured peer."""
        return self.client if self.client is not None else self.peer

    def _may_latch(self, now_s: float | None) -> bool:
        if self.peer is None or self.peer[0] in ("127.0.0.1", "localhost"):
            return True
        return now_s is None or now_s > LATCH_AFTER_S

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv_all(self, limit: int = 4096, now_s: float | None = None) -> list[bytes]:
        """Read every datagram waiting (at most ``limit``) and latch the client (class docstring);
        ``now_s``: time since the link started (the vehicle's clock; None: past the 3 s). Returns the
        datagrams to parse: none from before the latch."""
        out: list[bytes] = []
        recv = self.sock.recvfrom
        n = 0
        for _ in range(limit):
            try:
                data, addr = recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # e.g. ECONNREFUSED from an ICMP port-unreachable
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET, errno.EHOSTUNREACH, errno.ENETUNREACH):
                    continue
                break
            n += 1
            sender = (addr[0], addr[1])
            self.last_sender = sender
            if self.client is None:
                if not self._may_latch(now_s):
                    self.rx_unlatched += 1
                    continue
                self.client = sender
            elif sender != self.client:
                self.rx_foreign += 1
            out.append(data)
        self.rx_datagrams += n
        return out

    def send(self, data: bytes) -> None:
        """Send one datagram to :attr:`destination` (silently dropped if there is none or the kernel
        refuses it: UDP gives no guarantee anyway)."""
        dest = self.client if self.client is not None else self.peer
        if dest is None:
            return
        try:
            self.sock.sendto(data, dest)
            self.tx_datagrams += 1
        except OSError:
            self.tx_errors += 1

    def send_many(self, datagrams: Iterable[bytes]) -> None:
        for d in datagrams:
            self.send(d)

    def wait_readable(self, timeout_s: float) -> bool:
        """Block up to timeout_s (wall) for a datagram; True if one is waiting."""
        if timeout_s <= 0.0:
            r, _, _ = select.select([self.sock], [], [], 0.0)
        else:
            r, _, _ = select.select([self.sock], [], [], timeout_s)
        return bool(r)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.sock.close()


# --------------------------------------------------------------------------------------------------
# Serial
# --------------------------------------------------------------------------------------------------

#: termios speed constants by baud rate (a pty ignores them; a client that reads them back sees its own)
_BAUD_CONSTANTS = {b: getattr(termios, f"B{b}") for b in (9600, 19200, 38400, 57600, 115200, 230400, 460800,
                                                         500000, 576000, 921600, 1000000, 1500000, 2000000, 3000000)
                   if hasattr(termios, f"B{b}")}


class SerialWire:
    """One direction of a UART in simulated time: each byte takes 10 bit times (8N1: start, 8 data, stop), so at
    most ``baud / 10`` bytes a second pass; a frame offered while the wire is busy waits until the frames before
    it have gone. A frame is out (delivered) when its last byte is.

    :meth:`submit` queues a frame at time t and returns when its last byte leaves; :meth:`due` pops the frames out
    by time t; :meth:`next_release` is the next one's time.
    """

    def __init__(self, baud: int) -> None:
        baud = int(baud)
        if baud <= 0:
            raise ValueError(f"baud must be positive, got {baud!r}")
        self.baud = baud
        self.bytes_per_s = baud / 10.0
        self.byte_time = 10.0 / baud
        self.busy_until = 0.0
        self._q: deque[tuple[float, Any, int]] = deque()
        self.bytes_submitted = 0
        self.bytes_out = 0
        #: the longest a frame waited for the wire (s, from submit to its first byte)
        self.max_wait_s = 0.0
        #: the last frames' (time the last byte is out, bytes), for checking the wire's rate
        self.history: deque[tuple[float, int]] = deque(maxlen=100_000)

    def submit(self, t: float, data: Any, nbytes: int, tag: int = -1) -> float:
        """Queue a frame of ``nbytes`` at time t (``data``: any payload). Returns its release time."""
        start = self.busy_until if self.busy_until > t else t
        wait = start - t
        if wait > self.max_wait_s:
            self.max_wait_s = wait
        end = start + nbytes * self.byte_time
        self.busy_until = end
        self._q.append((end, data, tag))
        self.history.append((end, nbytes))
        self.bytes_submitted += nbytes
        return end

    def due(self, t: float) -> list[tuple[Any, int]]:
        """The frames whose last byte is out by time t (in order)."""
        q = self._q
        out: list[tuple[Any, int]] = []
        while q and q[0][0] <= t + 1e-12:
            _, data, tag = q.popleft()
            out.append((data, tag))
        return out

    def next_release(self) -> float:
        """Time the next queued frame is out, or +inf."""
        return self._q[0][0] if self._q else math.inf

    @property
    def queued(self) -> int:
        """Frames waiting."""
        return len(self._q)

    def clear(self, t: float) -> None:
        """Drop what is queued (a reboot) and free the wire at time t."""
        self._q.clear()
        self.busy_until = t


class PtyEndpoint:
    """A serial port for the onboard link: a pseudo-terminal pair (``os.openpty``). The client opens the slave
    (:attr:`slave_path`, or the symlink :attr:`path` to it, e.g. ``/tmp/ttyAMA0``) as it would a UART (pyserial,
    ``mavutil.mavlink_connection("/tmp/ttyAMA0", baud=921600)``); the emulator reads and writes the master, a
    byte stream. Both ends are raw (no line discipline). The emulator keeps a slave descriptor open itself, so
    the master never reads a hang-up while no client has the port open; bytes written then wait in the pty (up to
    its buffer; beyond it they are dropped and counted, as a UART's overrun).

    A pty has no real baud rate: the rate is :class:`SerialWire`'s, in simulated time (the server's).

    Args:
        path: where to put a symlink to the slave (an existing symlink there is replaced; any other file there is
            an error); None: only :attr:`slave_path`.
        baud: the baud rate set on the slave's termios (cosmetic: a pty passes bytes at memory speed).
    """

    def __init__(self, path: str | None = None, baud: int = 921600) -> None:
        self.baud = int(baud)
        master, slave = os.openpty()
        try:
            tty.setraw(slave)
            speed = _BAUD_CONSTANTS.get(self.baud)
            if speed is not None:
                attrs = termios.tcgetattr(slave)
                attrs[4] = attrs[5] = speed
                termios.tcsetattr(slave, termios.TCSANOW, attrs)
            os.set_blocking(master, False)
            self.slave_path = os.ttyname(slave)
            self.path: str | None = None
            if path is not None:
                if os.path.lexists(path):
                    if not os.path.islink(path):
                        raise FileExistsError(f"{path} exists and is not a symlink: not replacing it")
                    os.unlink(path)
                os.symlink(self.slave_path, path)
                self.path = path
        except BaseException:
            os.close(master)
            os.close(slave)
            raise
        self.fd = master
        self._slave = slave
        self.rx_bytes = 0
        self.tx_bytes = 0
        self.tx_dropped = 0
        self.rx_reads = 0
        self.tx_writes = 0
        self._closed = False

    def fileno(self) -> int:
        return self.fd

    def read(self, limit: int = 1 << 16) -> bytes:
        """What is waiting on the master (b"" if nothing)."""
        chunks: list[bytes] = []
        n = 0
        while n < limit:
            try:
                data = os.read(self.fd, 4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # EIO: no slave open (cannot happen while ours is)
                if exc.errno == errno.EIO:
                    break
                raise
            if not data:
                break
            chunks.append(data)
            n += len(data)
        if not chunks:
            return b""
        self.rx_reads += 1
        self.rx_bytes += n
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        """Write bytes to the master; what the pty cannot take now is dropped (counted in :attr:`tx_dropped`)."""
        view = memoryview(data)
        while view:
            try:
                k = os.write(self.fd, view)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if k <= 0:
                break
            self.tx_bytes += k
            view = view[k:]
        self.tx_dropped += len(view)
        self.tx_writes += 1

    def wait_readable(self, timeout_s: float) -> bool:
        """Block up to timeout_s (wall) for bytes; True if some are waiting."""
        r, _, _ = select.select([self.fd], [], [], max(0.0, timeout_s))
        return bool(r)

    def close(self) -> None:
        """Close both ends and remove the symlink (if it still points to this pty)."""
        if self._closed:
            return
        self._closed = True
        if self.path is not None:
            try:
                if os.path.islink(self.path) and os.readlink(self.path) == self.slave_path:
                    os.unlink(self.path)
            except OSError:
                pass
        for fd in (self.fd, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass
