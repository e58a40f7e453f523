"""The MAVLink plant emulator: the simulated vehicle (:func:`plant_emulator.vehicle.make_vehicle`: the
generic :class:`~plant_emulator.vehicle.Vehicle` or PX4 SITL's SIH twin), the PX4 model of
:mod:`plant_emulator.px4` and the wire of :mod:`plant_emulator.wire`, in one event loop.

Usage (tests run it in a background thread)::

    with EmulatorServer(bind=("127.0.0.1", 0), peer=None, lockstep=True) as srv:
        port = srv.bound_port          # the client sends here (udpout:127.0.0.1:port)
        ...
        srv.status().mode, srv.sim_time

The GCS link
------------
With ``gcs_bind`` (and ``gcs_peer``, where it sends until a client is heard) the emulator has PX4 SITL's
second MAVLink instance, the GCS link (SITL: bound on 18570, sending to 14550): its own UDP socket, client
latch, stream set (normal mode, SITL's rates), sequence counter and replies; both links drive the same
commander. A pilot's MANUAL_CONTROL and commands come this way. The link impairment, the lockstep gate and
MAVLink signing apply to the onboard link only: the GCS link never releases or stops the clock, so in
lockstep a GCS must keep up with the simulated time by itself (:mod:`plant_emulator.pilot` does).

The serial link
---------------
With ``serial=PATH`` the onboard link is a serial port, as a companion on TELEM2 has it (``offboard fly --connect
/dev/ttyAMA0:921600``): a pseudo-terminal pair (:class:`plant_emulator.wire.PtyEndpoint`) whose slave gets a
symlink at PATH; MAVLink goes over the master as a byte stream, parsed with a stream parser (a frame may span
reads; no datagrams, no client latch). A pty has no baud rate, so each direction is a
:class:`plant_emulator.wire.SerialWire` in simulated time: at most ``serial_baud / 10`` bytes a second, a frame
out when its last byte is, bytes beyond that held back (queued, never dropped). The clock moves in physics
steps, so a frame is written (or handed to PX4) at the step nearest to its last byte. In lockstep the sync point
is the moment the ATTITUDE_QUATERNION's last byte is out, and a SET_ATTITUDE_TARGET still releases the clock as
soon as it is read; it takes effect when its bytes have crossed. The link impairment applies before the wire
(downlink) and after it (uplink). The onboard data rate defaults to ``serial_baud / 20`` (PX4's MAV_x_RATE 0), so
PX4's streams use half the wire; ``onboard_data_rate`` sets it (:mod:`plant_emulator.mavlink_streams`).

Recording
---------
:attr:`EmulatorServer.record` (a :class:`plant_emulator.recorder.Recorder`) keeps the simulated time of every
HEARTBEAT sent on the onboard link with the nav state it showed, every SET_ATTITUDE_TARGET received on the
onboard link, and every command received on either link.

Event loop
----------
Physics advances in whole steps of ``1/physics_hz`` from one event to the next (the SIH twin runs its
own IMU_INTEG_RATE ticks: its rate is the physics rate); events are the autopilot's control ticks
(250 Hz), the estimator's IMU samples (250 Hz), telemetry due times, delayed packets of the impaired
link, and lockstep sync points. At each event instant, in order: delayed uplink packets are handled, the
autopilot ticks, telemetry due at that instant is sent (ATTITUDE_QUATERNION last), delayed downlink
packets are sent. Received datagrams are read between events and handled at the current simulated time.

Real-time mode: simulated time follows the wall clock times ``speed``.

Lockstep contract (what a lockstep client may rely on)
------------------------------------------------------
1. Physics runs in steps of 1/physics_hz; telemetry is emitted when due in simulated time, with
   simulated timestamps (time_boot_ms / time_usec).
2. Every ATTITUDE_QUATERNION is the last message of its simulated instant. Right after one is
   delivered to the socket (or dropped by the impairment), the simulated clock stops until a
   SET_ATTITUDE_TARGET datagram arrives from the client (any: valid, invalid, wrongly addressed; it
   releases the clock as soon as it is read, before any uplink impairment decides its fate), or until
   a wall-clock timeout of one ATTITUDE_QUATERNION period (``lockstep_timeout_s`` overrides it). With
   no controller answering, the simulation thus runs at about real time. Once the client has answered
   the previous sync point it is "engaged" and the timeout grows to ``lockstep_engaged_timeout_s``
   (default 0.5 s), so a client starved of CPU for a moment still gets every period; one timeout
   disengages it (a killed client costs one such wait, then the simulation runs at real time).
3. While the clock is stopped, received setpoints take effect at the stopped instant: a client that
   answers each ATTITUDE_QUATERNION sees no extra telemetry period of command delay. Uplink latency
   of the impairment (simulated seconds) delays setpoints on purpose.
4. With ATTITUDE_QUATERNION disabled, sync points fall every 20 ms of simulated time. Before the
   estimator's start-up (scenario ``estimator.startup_s``, 36 s for ``px4_sih_quadx`` as on PX4 SITL)
   there is no ATTITUDE_QUATERNION and hence no sync point: the clock runs as fast as the CPU allows.
5. A client runs one control step per ATTITUDE_QUATERNION, which it requests at its control rate
   with MAV_CMD_SET_MESSAGE_INTERVAL.
"""

from __future__ import annotations

import logging
import math
import select
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from .mavlink_main import EPS_T
from .mavlink_signing import SigningKey, enable_signing, signing_counts
from .px4 import MSG_ATTITUDE_QUATERNION, MSG_SET_ATTITUDE_TARGET, Px4, Px4Config, Px4Status, crc_x25, mavlink
from .recorder import Recorder
from .scenario import Scenario, load_scenario
from .vehicle import make_vehicle
from .wire import (
    DirectionImpairment,
    Impairment,
    LockstepGate,
    PtyEndpoint,
    RealTimeClock,
    SensorDropout,
    SerialWire,
    UdpEndpoint,
    Window,
    make_channels,
)

__all__ = ["EmulatorServer", "ServerStats"]

log = logging.getLogger("plant_emulator")

_VIRTUAL_SYNC_S = 0.02

_SAT_CLS = mavlink.MAVLink_set_attitude_target_message
_SAT_ST = _SAT_CLS.unpacker
_SAT_EXTRA = bytes((_SAT_CLS.crc_extra,))
_SAT_ORDER = _SAT_CLS.ordered_fieldnames


def fast_decode_set_attitude_target(d: bytes) -> Any | None:
    """Decode a datagram that is exactly one unsigned MAVLink 2 SET_ATTITUDE_TARGET frame without
    pymavlink's byte-wise parser (the lockstep hot path). Returns None for anything else (which then
    goes through pymavlink) - including a bad CRC."""
    n = len(d)
    if n < 13 or d[0] != 0xFD or d[2] != 0 or n != 12 + d[1] or d[7] != 82 or d[8] or d[9]:
        return None
    plen = d[1]
    if crc_x25(d[1:10 + plen] + _SAT_EXTRA) != (d[10 + plen] | d[11 + plen] << 8):
        return None
    size = _SAT_ST.size
    payload = d[10:10 + plen]
    if plen < size:
        payload += bytes(size - plen)
    elif plen > size:
        payload = payload[:size]
    v = _SAT_ST.unpack(payload)
    # wire order: time_boot_ms, q[4], roll, pitch, yaw rate, thrust, target_system, target_component, type_mask
    f = dict(zip(_SAT_ORDER, (v[0], list(v[1:5]), *v[5:])))
    msg = _SAT_CLS(f["time_boot_ms"], f["target_system"], f["target_component"], f["type_mask"], f["q"],
                   f["body_roll_rate"], f["body_pitch_rate"], f["body_yaw_rate"], f["thrust"])
    msg._header = mavlink.MAVLink_header(82, 0, 0, plen, d[4], d[5], d[6])
    return msg


@dataclass(frozen=True)
class ServerStats:
    """Counters of a run.

    sim_time_s / wall_time_s: since start; rtf: sim/wall; steps: physics steps; datagrams in/out;
    rx_bad: undecodable datagrams or frames; lockstep_* : gate counters; overruns: real-time re-anchors.
    uplink / downlink: ``ChannelStats`` as dicts.
    """

    sim_time_s: float
    wall_time_s: float
    rtf: float
    steps: int
    rx_datagrams: int
    tx_datagrams: int
    rx_messages: int
    rx_bad: int
    lockstep_waits: int
    lockstep_answered: int
    lockstep_timeouts: int
    overruns: int
    uplink: dict[str, int]
    downlink: dict[str, int]
    client: tuple[str, int] | None = None  # the latched client address (PX4's partner), None before
    signing: dict[str, int] | None = None  # with a signing key: mavlink_signing.signing_counts of the uplink
    rx_unlatched: int = 0  # datagrams dropped before the latch
    rx_foreign: int = 0  # datagrams from other addresses after it (parsed, never answered)
    gcs_client: tuple[str, int] | None = None  # the GCS link's latched client, None before (or no GCS link)
    gcs_rx_datagrams: int = 0
    gcs_tx_datagrams: int = 0
    serial_tx_bytes: int = 0  # serial link: bytes written to the pty (the wire's output)
    serial_rx_bytes: int = 0  # serial link: bytes read from the pty
    serial_tx_dropped: int = 0  # serial link: bytes the pty could not take (nobody reading)
    serial_tx_max_wait_s: float = 0.0  # serial link: the longest a frame waited for the wire (simulated s)


class EmulatorServer:
    """A PX4-like vehicle on a UDP MAVLink link.

    Args:
        scenario: preset name, YAML path or a :class:`Scenario`.
        bind: local UDP address; port 0 picks a free port (:attr:`bound_port`).
        peer: where telemetry goes until a client sends to us (then: to the last sender); ``None``:
            wait for a client.
        lockstep: lockstep mode (see the module docstring) instead of real time.
        speed: real-time speed factor (ignored in lockstep).
        seed: seed of the vehicle (gusts, sensor noise) and of the link impairment.
        physics_hz: physics step rate; also the highest telemetry rate. A vehicle with its own rate
            (the SIH twin: IMU_INTEG_RATE) sets it.
        impairment: an :class:`Impairment`, or a mapping for :meth:`Impairment.from_dict`.
        params: PX4 parameter overrides, e.g. ``{"COM_OBL_RC_ACT": 4}``; the vehicle's own parameters
            (``vehicle.px4_params()``, e.g. MC_ROLLRATE_P of the SIH twin) included.
        rate_loop: the vehicle's rate loop (None: the scenario's choice).
        estimator_startup_s: EKF2's start-up in simulated seconds (no attitude / position telemetry,
            arming refused before it), overriding the scenario's ``estimator.startup_s`` (None).
        local_z_offset_m: offset added to reported local z (PX4 SITL reports about +1 m at rest).
        lockstep_timeout_s: wall-clock timeout of a lockstep sync point (None: one AQ period, or
            ``lockstep_engaged_timeout_s`` while the client answers every sync point).
        lockstep_engaged_timeout_s: see the lockstep contract above.
        control_hz: rate of the autopilot model's loop.
        pack_datagrams: send the messages of one instant in as few datagrams as possible (at most
            ``max_datagram_bytes`` each), as PX4's UDP link does; False: one message per datagram.
            Impairment (loss, duplication, delay) applies per datagram.
        gcs_bind: the GCS link's local UDP address (PX4 SITL: 127.0.0.1:18570; port 0 picks a free one,
            :attr:`gcs_bound_port`); None: no GCS link.
        gcs_peer: where the GCS link sends until a GCS is heard (PX4 SITL: 127.0.0.1:14550); None: wait for one.
        gcs_sitl_rates: the GCS link's streams as SITL's start script sets them (else the normal mode's).
        record_maxlen: how many records of each kind :attr:`record` keeps.
        serial: the onboard link on a serial port instead of UDP (``bind`` and ``peer`` are then unused): a
            pseudo-terminal pair whose slave gets a symlink at this path (e.g. ``/tmp/ttyAMA0``; a stale symlink
            there is replaced); :attr:`serial_path` is the slave's own path. MAVLink goes over the master as a byte
            stream; the wire carries at most ``serial_baud / 10`` bytes a second each way, in simulated time (see
            "The serial link" in the module docstring). None: UDP.
        serial_baud: the serial link's baud rate.
        onboard_data_rate: the onboard link's data rate (PX4's MAV_x_RATE, B/s): the budget its streams share
            (:mod:`plant_emulator.mavlink_streams`); None: unlimited on UDP (SITL's -r 4000000), ``serial_baud / 20``
            on the serial link (PX4 with MAV_x_RATE 0).
    """

    def __init__(self, scenario: str | Scenario = "px4_sih_quadx", bind: tuple[str, int] = ("127.0.0.1", 14580),
                 peer: tuple[str, int] | None = ("127.0.0.1", 14540), lockstep: bool = False, speed: float = 1.0,
                 seed: int = 0, physics_hz: float = 1000.0, impairment: Impairment | Mapping[str, Any] | None = None,
                 params: Mapping[str, float] | None = None, rate_loop: str | None = None,
                 estimator_startup_s: float | None = None, local_z_offset_m: float = 0.0,
                 lockstep_timeout_s: float | None = None, control_hz: float = 250.0,
                 lockstep_engaged_timeout_s: float = 0.5,
                 pack_datagrams: bool = True, max_datagram_bytes: int = 1200,
                 signing: SigningKey | None = None, gcs_bind: tuple[str, int] | None = None,
                 gcs_peer: tuple[str, int] | None = None, gcs_sitl_rates: bool = True,
                 record_maxlen: int = 200_000, serial: str | None = None, serial_baud: int = 921600,
                 onboard_data_rate: float | None = None) -> None:
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        physics_hz = float(physics_hz)
        if not (math.isfinite(physics_hz) and physics_hz > 0):
            raise ValueError(f"physics_hz must be positive, got {physics_hz!r}")
        self.seed = int(seed)
        self.vehicle = make_vehicle(self.scenario, physics_hz=physics_hz, rate_loop=rate_loop, seed=self.seed)
        self.physics_hz = float(getattr(self.vehicle, "physics_hz", physics_hz))
        if impairment is None:
            impairment = Impairment()
        elif not isinstance(impairment, Impairment):
            impairment = Impairment.from_dict(impairment)
        self.impairment: Impairment = impairment
        self.serial = None if serial is None else str(serial)
        self.serial_baud = int(serial_baud)
        if self.serial is not None and self.serial_baud <= 0:
            raise ValueError(f"serial_baud must be positive, got {serial_baud!r}")
        if onboard_data_rate is None and self.serial is not None:
            onboard_data_rate = self.serial_baud / 20.0  # mavlink_main.cpp: "use 1/2 of bandwidth by default"
        if onboard_data_rate is not None and not (math.isfinite(float(onboard_data_rate)) and onboard_data_rate > 0):
            raise ValueError(f"onboard_data_rate must be positive, got {onboard_data_rate!r}")
        #: the onboard link's data rate, B/s (None: unlimited)
        self.onboard_data_rate = None if onboard_data_rate is None else float(onboard_data_rate)
        cfg = Px4Config(estimator_startup_s=None if estimator_startup_s is None else float(estimator_startup_s),
                        local_z_offset_m=float(local_z_offset_m), control_hz=float(control_hz),
                        max_stream_hz=self.physics_hz, gcs_link=gcs_bind is not None,
                        gcs_sitl_rates=bool(gcs_sitl_rates), onboard_data_rate_bytes_s=self.onboard_data_rate)
        #: the record of heartbeats, setpoints and commands (plant_emulator.recorder)
        self.record = Recorder(record_maxlen)
        self.px4 = Px4(self.vehicle, params=params, config=cfg, stream_suppressed=self._stream_suppressed,
                       recorder=self.record)
        self._rate_loop = rate_loop
        self._reboot_down_s: float | None = None  # a reboot asked for (see reboot())
        self.reboots = 0
        self._up, self._down = make_channels(self.impairment, self.seed)
        self.bind = (bind[0], int(bind[1]))
        self.peer = None if peer is None else (peer[0], int(peer[1]))
        self.lockstep = bool(lockstep)
        self.speed = float(speed)
        self.lockstep_timeout_s = lockstep_timeout_s
        self.lockstep_engaged_timeout_s = float(lockstep_engaged_timeout_s)
        self._sync_lost = False
        self.clock = RealTimeClock(self.speed if not self.lockstep else 1.0)
        self.gate = LockstepGate()
        self.lock = threading.RLock()
        self.endpoint: UdpEndpoint | None = None
        #: the serial link's pty (None on UDP or before :meth:`open`)
        self.serial_endpoint: PtyEndpoint | None = None
        self._serial_on = self.serial is not None
        #: the serial link's two directions (vehicle -> client, client -> vehicle), None on UDP
        self._tx_wire: SerialWire | None = SerialWire(self.serial_baud) if self._serial_on else None
        self._rx_wire: SerialWire | None = SerialWire(self.serial_baud) if self._serial_on else None
        self._rx_partial = 0  # bytes of an unfinished frame the serial parser holds
        self.gcs_bind = None if gcs_bind is None else (gcs_bind[0], int(gcs_bind[1]))
        self.gcs_peer = None if gcs_peer is None else (gcs_peer[0], int(gcs_peer[1]))
        #: the GCS link's socket (None without a GCS link)
        self.gcs_endpoint: UdpEndpoint | None = None
        self._gcs_parser = mavlink.MAVLink(None)
        self._gcs_parser.robust_parsing = True
        self.error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self.signing = signing
        if signing is not None:  # act only on signed frames; sign every frame sent (mavlink_signing)
            enable_signing(self._parser, signing, sign_outgoing=False)
            enable_signing(self.px4.mavlink_out.mav, signing, sign_outgoing=True)
        self._rx_messages = 0
        self._rx_bad = 0
        self._steps = 0
        self._wall_start = 0.0
        self._sim_start = 0.0
        self._next_virtual_sync = 0.0
        self._h = 1.0 / self.physics_hz
        self.pack_datagrams = bool(pack_datagrams)
        self.max_datagram_bytes = int(max_datagram_bytes)

    # ---------------------------------------------------------------------------------------------
    # Life cycle
    # ---------------------------------------------------------------------------------------------
    def open(self) -> None:
        """Bind the socket (done by :meth:`start` / :meth:`run` if needed)."""
        if self._serial_on:
            if self.serial_endpoint is None:
                assert self.serial is not None
                self.serial_endpoint = PtyEndpoint(self.serial, self.serial_baud)
        elif self.endpoint is None:
            self.endpoint = UdpEndpoint(self.bind, self.peer)
        if self.gcs_bind is not None and self.gcs_endpoint is None:
            try:
                self.gcs_endpoint = UdpEndpoint(self.gcs_bind, self.gcs_peer)
            except OSError:
                self._close_onboard()
                raise

    def _close_onboard(self) -> None:
        if self.endpoint is not None:
            self.endpoint.close()
            self.endpoint = None
        if self.serial_endpoint is not None:
            self.serial_endpoint.close()
            self.serial_endpoint = None

    @property
    def serial_path(self) -> str | None:
        """The serial link's slave pty (e.g. /dev/pts/3; :attr:`serial` is the symlink to it), after :meth:`open`;
        None on UDP."""
        if self._serial_on:
            self.open()
            assert self.serial_endpoint is not None
            return self.serial_endpoint.slave_path
        return None

    @property
    def bound_port(self) -> int:
        """The local UDP port (after :meth:`open` / :meth:`start`); raises on the serial link."""
        if self._serial_on:
            raise RuntimeError("the onboard link is serial (serial_path), not UDP")
        self.open()
        assert self.endpoint is not None
        return self.endpoint.bound_port

    @property
    def gcs_bound_port(self) -> int:
        """The GCS link's local UDP port (after :meth:`open` / :meth:`start`); raises without a GCS link."""
        self.open()
        if self.gcs_endpoint is None:
            raise RuntimeError("no GCS link (gcs_bind is None)")
        return self.gcs_endpoint.bound_port

    def start(self, duration_s: float | None = None) -> EmulatorServer:
        """Run the loop in a daemon thread (for ``duration_s`` of simulated time, None: until
        :meth:`stop`). Returns self."""
        if self._thread is not None and self._thread.is_alive():
            return self
        self.open()
        self._stop.clear()
        self._thread = threading.Thread(target=self._run_safe, args=(duration_s,), name="plant-emulator",
                                        daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loop, join the thread, close the socket."""
        self._stop.set()
        th = self._thread
        if th is not None and th is not threading.current_thread():
            th.join(timeout)
        self._thread = None
        self._close_onboard()
        if self.gcs_endpoint is not None:
            self.gcs_endpoint.close()
            self.gcs_endpoint = None

    def __enter__(self) -> EmulatorServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def run(self, duration_s: float | None = None) -> None:
        """Run the loop in the calling thread until :meth:`stop` (from another thread or a signal
        handler) or for ``duration_s`` of simulated time."""
        self.open()
        self._stop.clear()
        self._loop(duration_s)

    def _run_safe(self, duration_s: float | None = None) -> None:
        try:
            self._loop(duration_s)
        except BaseException as exc:  # noqa: BLE001 - report, do not vanish silently
            self.error = exc
            log.exception("plant emulator loop stopped by an error")

    # ---------------------------------------------------------------------------------------------
    # Faults and control from tests
    # ---------------------------------------------------------------------------------------------
    def cut_link(self, start_sim_s: float, duration_s: float) -> None:
        """Drop everything in both directions during [start, start + duration) of simulated time."""
        with self.lock:
            self.impairment.cuts.append(Window(float(start_sim_s), float(duration_s)))

    def drop_stream(self, stream: str, start_sim_s: float, duration_s: float) -> None:
        """Stop the telemetry stream ``stream`` (message name) for a window of simulated time."""
        with self.lock:
            self.impairment.sensor_dropouts.append(SensorDropout(stream, float(start_sim_s), float(duration_s)))

    def set_impairment(self, uplink: DirectionImpairment | Mapping[str, float] | None = None,
                       downlink: DirectionImpairment | Mapping[str, float] | None = None) -> None:
        """Change the per-direction impairment from now on (queued packets keep their fate)."""
        with self.lock:
            if uplink is not None:
                up = uplink if isinstance(uplink, DirectionImpairment) else DirectionImpairment.from_dict(uplink)
                self.impairment.uplink = up
                self._up.spec = up
            if downlink is not None:
                dn = downlink if isinstance(downlink, DirectionImpairment) else DirectionImpairment.from_dict(downlink)
                self.impairment.downlink = dn
                self._down.spec = dn

    def reboot(self, down_s: float = 3.0) -> None:
        """Fault injection: the autopilot resets now, in whatever state it is (a watchdog reset or a
        brownout; on command PX4 reboots only disarmed: commander, VEHICLE_CMD_PREFLIGHT_REBOOT_SHUTDOWN).

        As PX4 SITL SIH, whose simulation restarts with the px4 process, the vehicle and PX4 start again
        from boot: clock at 0, on the ground, disarmed, default stream intervals, EKF2 start-up again, the
        UDP client latch free. Parameters are kept (PX4 stores them). Nothing goes in or out for
        ``down_s`` simulated seconds (the boot); the link's cuts and sensor dropouts of the old boot are
        dropped. Done by the loop between two events."""
        if not (math.isfinite(float(down_s)) and down_s >= 0.0):
            raise ValueError(f"down_s must be >= 0, got {down_s!r}")
        with self.lock:
            self._reboot_down_s = float(down_s)

    def _do_reboot(self) -> None:
        """The reboot asked for by :meth:`reboot` (lock held)."""
        down_s, self._reboot_down_s = self._reboot_down_s, None
        old = self.px4
        kept = dict(old.params.values)
        self.vehicle = make_vehicle(self.scenario, physics_hz=self.physics_hz, rate_loop=self._rate_loop,
                                    seed=self.seed + 1000 * (self.reboots + 1))
        self.px4 = Px4(self.vehicle, params=kept, config=old.config, stream_suppressed=self._stream_suppressed,
                       recorder=self.record)
        if self.signing is not None:
            enable_signing(self.px4.mavlink_out.mav, self.signing, sign_outgoing=True)
        self.impairment.cuts = [Window(0.0, float(down_s))]
        self.impairment.sensor_dropouts = []
        self._up, self._down = make_channels(self.impairment, self.seed + 1000 * (self.reboots + 1))
        if self.endpoint is not None:
            self.endpoint.client = None
        if self._tx_wire is not None and self._rx_wire is not None:  # bytes on the wire are lost
            self._tx_wire.clear(self.vehicle.t)
            self._rx_wire.clear(self.vehicle.t)
            self._rx_partial = 0
        if self.gcs_endpoint is not None:
            self.gcs_endpoint.client = None
        self._reset_parser()
        self._reset_parser(self._gcs_parser)
        self.gate.armed = False
        self._sync_lost = False
        self.clock.reset(self.vehicle.t)
        self._next_virtual_sync = self.vehicle.t
        self.reboots += 1
        log.info("autopilot rebooted (fault injection): %g s of boot silence", down_s)

    def _stream_suppressed(self, name: str, t: float) -> bool:
        drops = self.impairment.sensor_dropouts
        return bool(drops) and self.impairment.stream_dropped(name, t)

    @contextmanager
    def locked(self) -> Iterator[Px4]:
        """Hold the loop between events: ``with srv.locked() as px4: px4.params.set(...)``."""
        with self.lock:
            yield self.px4

    def call(self, fn: Callable[[Px4], Any]) -> Any:
        """Run fn(px4) between two events and return its result."""
        with self.lock:
            return fn(self.px4)

    @property
    def sim_time(self) -> float:
        """Current simulated time, s."""
        return self.vehicle.t

    def status(self) -> Px4Status:
        """A snapshot of the autopilot (mode, armed, landed state, altitude, ...)."""
        with self.lock:
            return self.px4.status()

    def wait_for(self, predicate: Callable[[Px4Status], bool], timeout_s: float = 10.0,
                 poll_s: float = 0.005) -> Px4Status:
        """Poll :meth:`status` until predicate is true (returns it) or raise TimeoutError."""
        deadline = time.monotonic() + timeout_s
        while True:
            st = self.status()
            if predicate(st):
                return st
            if self.error is not None:
                raise RuntimeError("emulator loop failed") from self.error
            if time.monotonic() > deadline:
                raise TimeoutError(f"condition not met within {timeout_s} s (last status {st})")
            time.sleep(poll_s)

    def wait_sim_time(self, t_sim: float, timeout_s: float = 30.0) -> None:
        """Block until simulated time reaches t_sim."""
        self.wait_for(lambda s: s.t >= t_sim - 1e-9, timeout_s)

    def stats(self) -> ServerStats:
        with self.lock:
            ep = self.endpoint
            gep = self.gcs_endpoint
            sep = self.serial_endpoint
            wall = max(time.monotonic() - self._wall_start, 1e-9) if self._wall_start else 0.0
            sim = self.vehicle.t - self._sim_start
            return ServerStats(
                sim_time_s=sim, wall_time_s=wall, rtf=sim / wall if wall > 0 else 0.0, steps=self._steps,
                rx_datagrams=ep.rx_datagrams if ep else 0, tx_datagrams=ep.tx_datagrams if ep else 0,
                rx_messages=self._rx_messages, rx_bad=self._rx_bad, lockstep_waits=self.gate.waits,
                lockstep_answered=self.gate.answered, lockstep_timeouts=self.gate.timeouts,
                overruns=self.clock.overruns, uplink=dict(vars(self._up.stats)), downlink=dict(vars(self._down.stats)),
                client=ep.client if ep else None, rx_unlatched=ep.rx_unlatched if ep else 0,
                rx_foreign=ep.rx_foreign if ep else 0,
                signing=signing_counts(self._parser) if self.signing is not None else None,
                gcs_client=gep.client if gep else None, gcs_rx_datagrams=gep.rx_datagrams if gep else 0,
                gcs_tx_datagrams=gep.tx_datagrams if gep else 0,
                serial_tx_bytes=sep.tx_bytes if sep else 0, serial_rx_bytes=sep.rx_bytes if sep else 0,
                serial_tx_dropped=sep.tx_dropped if sep else 0,
                serial_tx_max_wait_s=self._tx_wire.max_wait_s if self._tx_wire is not None else 0.0)

    # ---------------------------------------------------------------------------------------------
    # The loop
    # ---------------------------------------------------------------------------------------------
    def _sync_timeout(self) -> float:
        if self.lockstep_timeout_s is not None:
            return float(self.lockstep_timeout_s)
        base = self._base_sync_timeout()
        if self.gate.engaged:
            return max(base, self.lockstep_engaged_timeout_s)
        return base

    def _base_sync_timeout(self) -> float:
        iv = self.px4.aq_interval
        return iv if iv > 0 else _VIRTUAL_SYNC_S

    def _reset_parser(self, parser: Any = None) -> None:
        p = self._parser if parser is None else parser
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = mavlink.HEADER_LEN_V1 + 2
        p.have_prefix_error = False

    def _decode(self, datagram: bytes, parser: Any = None) -> list[Any]:
        """The good messages of a datagram (the onboard link's parser unless another is given)."""
        if parser is None:
            parser = self._parser
            fast = fast_decode_set_attitude_target(datagram) if self.signing is None else None
            if fast is not None:
                return [fast]
        try:
            msgs = parser.parse_buffer(datagram) or []
        except Exception:  # noqa: BLE001 - malformed input
            self._rx_bad += 1
            self._reset_parser(parser)
            return []
        # A datagram is a unit: never let a truncated frame swallow the next datagram's start.
        if parser.buf_len() > 0:
            self._reset_parser(parser)
        good = []
        for m in msgs:
            if m.get_msgId() < 0 or m.get_type().startswith("UNKNOWN") or m.get_type() == "BAD_DATA":
                self._rx_bad += 1
                continue
            good.append(m)
        return good

    def _datagrams(self, out: list[tuple[int, bytes]]) -> list[tuple[int, bytes]]:
        """Pack consecutive messages into datagrams of at most ``max_datagram_bytes`` (PX4's UDP link
        also sends several messages per datagram). A datagram holding an ATTITUDE_QUATERNION is tagged
        with its id, others with their first message's id."""
        if not self.pack_datagrams or len(out) == 1:
            return out
        limit = self.max_datagram_bytes
        res: list[tuple[int, bytes]] = []
        buf: list[bytes] = []
        size = 0
        tag = -1
        for mid, data in out:
            if buf and size + len(data) > limit:
                res.append((tag, b"".join(buf)))
                buf, size, tag = [], 0, -1
            buf.append(data)
            size += len(data)
            if tag == -1 or mid == MSG_ATTITUDE_QUATERNION:
                tag = mid
        if buf:
            res.append((tag, b"".join(buf)))
        return res

    def _send_out(self, t: float, out: list[tuple[int, bytes]]) -> bool:
        """Offer messages to the downlink (packed into datagrams); returns True if a datagram holding
        an ATTITUDE_QUATERNION reached its fate (sent or dropped) now."""
        if self._serial_on:
            return self._serial_send(t, out)
        ep = self.endpoint
        assert ep is not None
        down = self._down
        sync = False
        grams = self._datagrams(out)
        if down.passthrough:
            for tag, data in grams:
                ep.send(data)
                if tag == MSG_ATTITUDE_QUATERNION:
                    sync = True
            return sync
        for tag, data in grams:
            delivered = down.submit(t, data, tag)
            for payload, _tag in delivered:
                ep.send(payload)
            if tag == MSG_ATTITUDE_QUATERNION and (delivered or down.last_dropped):
                sync = True
                self._sync_lost = bool(down.last_dropped) and not delivered
        return sync

    def _read(self, ep: UdpEndpoint | None) -> list[bytes]:
        """The datagrams waiting on a link's socket (its client latch runs on the vehicle's clock)."""
        assert ep is not None
        return ep.recv_all(now_s=self.vehicle.t - self._sim_start)

    def _flush_replies(self, t: float) -> None:
        """Send the replies both links produced while messages were handled."""
        px4 = self.px4
        out = px4.take_outbox()
        if out:
            self._send_out(t, out)
        if self.gcs_endpoint is not None:
            self._send_gcs(px4.take_outbox("gcs"))

    # ---------------------------------------------------------------------------------------------
    # The serial link
    # ---------------------------------------------------------------------------------------------
    def _serial_send(self, t: float, out: list[tuple[int, bytes]]) -> bool:
        """Offer frames to the serial wire (after the downlink impairment); True if an ATTITUDE_QUATERNION reached
        its fate now (dropped by the impairment, or its last byte out)."""
        wire = self._tx_wire
        assert wire is not None
        down = self._down
        sync = False
        if down.passthrough:
            for mid, data in out:
                wire.submit(t, data, len(data), mid)
        else:
            for mid, data in out:
                for payload, tag in down.submit(t, data, mid):
                    wire.submit(t, payload, len(payload), tag)
                if mid == MSG_ATTITUDE_QUATERNION and down.last_dropped:
                    sync = True
                    self._sync_lost = True
        return self._serial_flush(t) or sync

    def _serial_flush(self, t: float) -> bool:
        """Write the frames whose last byte is out by now (to the nearest physics step: the clock moves in steps);
        True if an ATTITUDE_QUATERNION was among them."""
        wire = self._tx_wire
        assert wire is not None
        # the loop steps to a frame's release less half a step (the nearest step): the same tolerance here, or a
        # release 2e-15 s past t + h/2 by rounding is never due and the loop stops advancing (seen at 17.956 s)
        if not wire._q or wire.next_release() > t + 0.5 * self._h + EPS_T:
            return False
        due = wire.due(t + 0.5 * self._h + EPS_T)
        sep = self.serial_endpoint
        assert sep is not None
        sep.write(b"".join(d for d, _ in due))
        for _, tag in due:
            if tag == MSG_ATTITUDE_QUATERNION:
                self._sync_lost = False
                return True
        return False

    def _serial_receive(self) -> None:
        """Read what the client wrote, parse it as a byte stream (a frame may span reads) and queue each message on
        the uplink wire: it arrives when its last byte has crossed at baud / 10 bytes a second. A
        SET_ATTITUDE_TARGET releases the lockstep clock as soon as it is read, as on UDP."""
        sep = self.serial_endpoint
        assert sep is not None
        data = sep.read()
        if not data:
            return
        with self.lock:
            t = self.vehicle.t
            parser = self._parser
            try:
                msgs = parser.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - malformed input
                self._rx_bad += 1
                self._reset_parser(parser)
                msgs = []
            wire = self._rx_wire
            assert wire is not None
            used = 0
            for m in msgs:
                n = len(m.get_msgbuf())
                used += n
                if m.get_msgId() < 0 or m.get_type().startswith("UNKNOWN") or m.get_type() == "BAD_DATA":
                    self._rx_bad += 1
                    wire.busy_until = max(wire.busy_until, t) + n * wire.byte_time  # it took wire time all the same
                    continue
                self._rx_messages += 1
                if self.gate.armed and m.get_msgId() == MSG_SET_ATTITUDE_TARGET:
                    self.gate.release()
                wire.submit(t, m, n)
            partial = parser.buf_len()
            skipped = len(data) + self._rx_partial - partial - used  # bytes of no frame still took wire time
            if skipped > 0:
                wire.busy_until = max(wire.busy_until, t) + skipped * wire.byte_time
            self._rx_partial = partial

    def _serial_arrivals(self, t: float) -> None:
        """Hand the messages whose bytes have arrived by now to the uplink impairment and PX4 (lock held)."""
        wire = self._rx_wire
        assert wire is not None
        px4 = self.px4
        up = self._up
        for m, _ in wire.due(t + 0.5 * self._h + EPS_T):
            if up.passthrough:
                px4.handle(m, t)
            else:
                for payload, _tag in up.submit(t, [m]):
                    for mm in payload:
                        px4.handle(mm, t)

    def _receive(self) -> None:
        if self._serial_on:
            self._serial_receive()
            return
        datagrams = self._read(self.endpoint)
        if not datagrams:
            return
        with self.lock:
            t = self.vehicle.t
            px4 = self.px4
            up = self._up
            for d in datagrams:
                msgs = self._decode(d)
                if not msgs:
                    continue
                self._rx_messages += len(msgs)
                if self.gate.armed:
                    for m in msgs:
                        if m.get_msgId() == MSG_SET_ATTITUDE_TARGET:
                            self.gate.release()
                            break
                if up.passthrough:
                    for m in msgs:
                        px4.handle(m, t)
                else:
                    for payload, _ in up.submit(t, msgs):
                        for m in payload:
                            px4.handle(m, t)
            self._flush_replies(t)

    def _send_gcs(self, out: list[tuple[int, bytes]]) -> None:
        """Send the GCS link's messages (packed into datagrams; no impairment)."""
        g = self.gcs_endpoint
        if not out or g is None:
            return
        for _, data in self._datagrams(out):
            g.send(data)

    def _receive_gcs(self) -> None:
        """Read and handle the GCS link's datagrams at the current simulated time (never a lockstep release)."""
        datagrams = self._read(self.gcs_endpoint)
        if not datagrams:
            return
        with self.lock:
            t = self.vehicle.t
            for d in datagrams:
                msgs = self._decode(d, self._gcs_parser)
                self._rx_messages += len(msgs)
                for m in msgs:
                    self.px4.handle(m, t, "gcs")
            self._flush_replies(t)

    def _wait_any(self, timeout_s: float) -> tuple[bool, bool]:
        """Block up to timeout_s (wall) for a datagram on either link: (onboard readable, GCS readable)."""
        ep: UdpEndpoint | PtyEndpoint | None = self.endpoint if not self._serial_on else self.serial_endpoint
        assert ep is not None
        g = self.gcs_endpoint
        if g is None:
            return ep.wait_readable(timeout_s), False
        sel = ep.sock if isinstance(ep, UdpEndpoint) else ep.fd
        r, _, _ = select.select([sel, g.sock], [], [], max(0.0, timeout_s))
        return sel in r, g.sock in r

    def _instant(self, t: float) -> None:
        """Everything due at simulated time t (lock held)."""
        px4 = self.px4
        up = self._up
        serial = self._serial_on
        if serial:
            self._serial_arrivals(t)
        if up._q and up.next_release() <= t + 1e-12:
            for payload, _ in up.due(t):
                for m in payload:
                    px4.handle(m, t)
        out = px4.on_time(t)
        sync = self._send_out(t, out) if out else False
        if self.gcs_endpoint is not None:
            self._send_gcs(px4.take_outbox("gcs"))
        down = self._down
        if down._q and down.next_release() <= t + 1e-12:
            if serial:
                wire = self._tx_wire
                assert wire is not None
                for payload, tag in down.due(t):
                    wire.submit(t, payload, len(payload), tag)
            else:
                ep = self.endpoint
                assert ep is not None
                for payload, tag in down.due(t):
                    ep.send(payload)
                    if tag == MSG_ATTITUDE_QUATERNION:
                        sync = True
        if serial and self._serial_flush(t):
            sync = True
        if self.lockstep:
            if px4.aq_interval <= 0.0:
                if t >= self._next_virtual_sync - 1e-9:
                    sync = True
                    self._next_virtual_sync = t + _VIRTUAL_SYNC_S
            if sync:
                if self._sync_lost:  # the client never saw this sync point: wait one period only
                    self.gate.arm(self._base_sync_timeout(), expect_answer=False)
                else:
                    self.gate.arm(self._sync_timeout())
                self._sync_lost = False

    def _loop(self, duration_s: float | None) -> None:
        assert self.endpoint is not None or self.serial_endpoint is not None
        veh = self.vehicle
        px4 = self.px4
        hz = self.physics_hz
        h = self._h
        lockstep = self.lockstep
        gate = self.gate
        clock = self.clock
        stop = self._stop
        lock = self.lock
        self._wall_start = time.monotonic()
        self._sim_start = veh.t
        clock.reset(veh.t)
        self._next_virtual_sync = veh.t
        t_end = math.inf if duration_s is None else veh.t + float(duration_s)
        with lock:
            self._instant(veh.t)
        while not stop.is_set():
            if self._reboot_down_s is not None:
                with lock:
                    t_old = veh.t
                    self._do_reboot()
                    veh, px4 = self.vehicle, self.px4
                    t_end = t_end - t_old + veh.t
                    self._sim_start = self._sim_start - t_old + veh.t  # stats count simulated time on
            if gate.armed:  # lockstep: the clock is stopped until the client answers (or timeout)
                rem = gate.remaining()
                if rem > 0.0:
                    onboard, gcs = self._wait_any(min(rem, 0.05))
                    if gcs:
                        self._receive_gcs()
                    if onboard:
                        self._receive()
                    if gate.armed:
                        continue
            else:
                onboard, gcs = self._wait_any(0.0)
                if gcs:
                    self._receive_gcs()
                if onboard:
                    self._receive()
                    if gate.armed:
                        continue
            wait = 0.0
            with lock:
                t = veh.t
                if t >= t_end - 1e-9:
                    break
                t_next = px4.next_event_time()
                if self._up._q:
                    t_next = min(t_next, self._up.next_release())
                if self._down._q:
                    t_next = min(t_next, self._down.next_release())
                if self._serial_on:  # the serial wires' next frame out, to the nearest physics step
                    assert self._tx_wire is not None and self._rx_wire is not None
                    t_next = min(t_next, self._tx_wire.next_release() - 0.5 * h,
                                 self._rx_wire.next_release() - 0.5 * h)
                if t_end < t_next:
                    t_next = t_end
                if lockstep:
                    if px4.aq_interval <= 0.0 and self._next_virtual_sync < t_next:
                        t_next = self._next_virtual_sync
                else:
                    clock.check_lag(t)
                    if t_next > clock.target():
                        wait = min(clock.wall_until(t_next), 0.02)
                if wait <= 0.0:
                    n = math.ceil((t_next - t) * hz - 1e-6)
                    if n <= 0 and t_next > t + EPS_T:
                        n = 1  # due "now" to within a step's rounding but not yet to the autopilot: step on
                    if n > 0:
                        veh.advance(n * h)
                        self._steps += n
                    self._instant(veh.t)
            if wait > 0.0:
                self._wait_any(wait)
