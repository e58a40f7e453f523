"""The daemon's MAVLink edge: the only module on the daemon side that imports pymavlink.

It is deliberately thin. It opens a connection by URL (as pymavlink spells them), finds the autopilot
by its heartbeat, asks for telemetry streams, turns telemetry into :class:`VehicleState` dataclasses on
the vehicle's clock, and sends commands (with COMMAND_ACK handling and retries) and
SET_ATTITUDE_TARGET body-rate + normalized-thrust setpoints. Everything above it sees SI units and PX4
frames (NED world, FRD body, quaternion ``(w, x, y, z)`` body -> NED).

URLs: ``udpin:0.0.0.0:14540`` (PX4 SITL's offboard link; listens, sends nothing until the vehicle has
sent), ``udpout:HOST:PORT``, ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``, serial ``/dev/ttyUSB0:921600``
(or ``/dev/ttyUSB0`` with the baud rate given separately).

The control tick is the arrival of a new ATTITUDE_QUATERNION: :meth:`MavLink.poll` returns a
:class:`Tick` for it, with the state assembled from the newest position/velocity and IMU samples and
their ages in vehicle time, so that the caller can refuse stale data. Receiving never blocks without a
timeout; a malformed frame or a sample with NaN/inf in a field that is used is dropped and counted.

PX4 delivers LOCAL_POSITION_NED at EKF2's filter-update rate (about 125 Hz on SITL when 250 Hz is asked)
while ATTITUDE_QUATERNION comes at the IMU rate, so about half the ticks have no new position sample.
Each tick says which it was (:attr:`Tick.position_source`): ``new`` (a sample not used before),
``predicted`` (the last sample propagated to the attitude sample's time with the IMU acceleration,
:func:`predict_position`, on PX4's timestamps) or ``held`` (the last sample as it is: ``position_mode
"hold"``, no fresh IMU sample, or older than the prediction horizon). A repeated sample is never reported
as new, and :attr:`Tick.position_age_s` is always the age of the sample itself, so that the watchdog
above still sees how old the measurement is.

With ``LinkConfig(truth=True)`` the link also asks for HIL_STATE_QUATERNION (PX4 SIH's ground truth) and
keeps its samples (:class:`TruthSample`, :meth:`MavLink.pop_truth`), stamped with the newest vehicle
time received (PX4 sends ``time_usec`` = 0) and converted to NED metres by :func:`geodetic_to_ned`.
"""

from __future__ import annotations

import errno
import math
import os
import select
import socket
import stat
import struct
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

os.environ["MAVLINK20"] = "1"  # must precede the pymavlink import (MAVLink 2 framing)

from pymavlink import mavutil  # noqa: E402

from .control.types import GRAVITY, VehicleState, quat_to_rotmat  # noqa: E402

if getattr(mavutil.mavlink, "WIRE_PROTOCOL_VERSION", "1.0") != "2.0":  # imported earlier without MAVLINK20
    mavutil.set_dialect(mavutil.current_dialect)

mavlink = mavutil.mavlink

__all__ = [
    "CommandResult",
    "LandedState",
    "LinkConfig",
    "LinkBusyError",
    "LinkError",
    "LinkStats",
    "MavLink",
    "NoVehicleError",
    "RebootInfo",
    "PX4Mode",
    "PendingCommand",
    "SigningConfig",
    "Tick",
    "TruthSample",
    "VehicleStatus",
    "assemble_state",
    "decode_px4_custom_mode",
    "encode_px4_custom_mode",
    "geodetic_to_ned",
    "is_serial_url",
    "predict_position",
    "result_name",
    "state_from_samples",
]


# --------------------------------------------------------------------------------------------------
# PX4 modes and MAVLink enums
# --------------------------------------------------------------------------------------------------

MAIN_MODE_NAMES = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
    8: "RATTITUDE",
    9: "SIMPLE",
    10: "TERMINATION",
}
AUTO_SUB_MODE_NAMES = {
    1: "READY",
    2: "TAKEOFF",
    3: "LOITER",
    4: "MISSION",
    5: "RTL",
    6: "LAND",
    7: "RTGS",
    8: "FOLLOW_TARGET",
    9: "PRECLAND",
    10: "VTOL_TAKEOFF",
}


@dataclass(frozen=True)
class PX4Mode:
    """A PX4 flight mode: main mode and sub mode (sub mode only meaningful for AUTO)."""

    main: int
    sub: int = 0

    @property
    def name(self) -> str:
        main = MAIN_MODE_NAMES.get(self.main, f"MAIN{self.main}")
        if self.main == 4:
            return f"{main}.{AUTO_SUB_MODE_NAMES.get(self.sub, f'SUB{self.sub}')}"
        return main

    def __str__(self) -> str:
        return self.name


OFFBOARD = PX4Mode(6, 0)
HOLD = PX4Mode(4, 3)  # AUTO / LOITER
LAND = PX4Mode(4, 6)  # AUTO / LAND
POSCTL = PX4Mode(3, 0)


def decode_px4_custom_mode(custom_mode: int) -> PX4Mode:
    """PX4's HEARTBEAT custom_mode ``{uint16 reserved; uint8 main_mode; uint8 sub_mode}``."""
    custom_mode = int(custom_mode) & 0xFFFFFFFF
    return PX4Mode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def encode_px4_custom_mode(mode: PX4Mode) -> int:
    """Inverse of :func:`decode_px4_custom_mode`."""
    return ((mode.main & 0xFF) << 16) | ((mode.sub & 0xFF) << 24)


class LandedState(IntEnum):
    """MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


def result_name(result: int | None) -> str:
    """MAV_RESULT code -> name without prefix (``None`` -> ``"TIMEOUT"``)."""
    if result is None:
        return "TIMEOUT"
    entry = mavlink.enums.get("MAV_RESULT", {}).get(int(result))
    if entry is None:
        return f"RESULT_{int(result)}"
    return entry.name.removeprefix("MAV_RESULT_")


def command_name(command: int) -> str:
    entry = mavlink.enums.get("MAV_CMD", {}).get(int(command))
    return entry.name if entry is not None else f"MAV_CMD_{int(command)}"


# --------------------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------------------


class LinkError(RuntimeError):
    """The link could not be opened or used."""


class NoVehicleError(LinkError):
    """No autopilot heartbeat within the timeout."""


class LinkBusyError(LinkError):
    """The UDP port to listen on is already bound by another program (a second daemon?)."""


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 message signing.

    key: the 32-byte secret. link_id: our link id (0..255). sign_outgoing: sign what we send.
    require_signed: act only on frames whose signature is right and whose timestamp is newer than its
    stream's last one (replays refused); unsigned RADIO_STATUS (which radios inject) excepted. Without it,
    incoming frames are not checked: PX4 v1.15 signs nothing (it has no MAVLink signing), so a signing
    daemon must still hear its unsigned telemetry.
    """

    key: bytes
    link_id: int = 0
    sign_outgoing: bool = True
    require_signed: bool = False

    def __post_init__(self) -> None:
        if len(self.key) != 32:
            raise ValueError(f"signing key must be 32 bytes, got {len(self.key)}")
        if not 0 <= int(self.link_id) <= 255:
            raise ValueError(f"signing link_id must be 0..255, got {self.link_id}")

    @property
    def accept_unsigned(self) -> frozenset[str] | None:
        """Message names accepted unsigned; None: everything (incoming not checked)."""
        return frozenset({"RADIO_STATUS"}) if self.require_signed else None

    @staticmethod
    def from_file(path: str, **kw) -> SigningConfig:
        """A key file: exactly 32 raw bytes, or text (64 hex digits or a passphrase)."""
        with open(path, "rb") as f:
            data = f.read(4097)
        if len(data) == 32:
            return SigningConfig(key=data, **kw)
        if len(data) > 4096:
            raise ValueError(f"{path}: too large for a key file")
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError as e:
            raise ValueError(f"{path}: neither 32 raw bytes nor text ({len(data)} bytes)") from e
        return SigningConfig.from_text(text, **kw)

    @staticmethod
    def from_text(text: str, **kw) -> SigningConfig:
        """A key from 64 hex digits, or else the SHA-256 of a passphrase (MAVProxy's convention)."""
        text = text.strip()
        if not text:
            raise ValueError("empty signing key")
        try:
            key = bytes.fromhex(text)
            if len(key) == 32:
                return SigningConfig(key=key, **kw)
        except ValueError:
            pass
        import hashlib

        return SigningConfig(key=hashlib.sha256(text.encode()).digest(), **kw)


@dataclass(frozen=True)
class LinkConfig:
    """How to reach the autopilot and who we are on the link.

    url: pymavlink connection string. baud: for serial URLs without ``:BAUD``.
    source_system / source_component: our IDs (companion computer: the vehicle's system id and
        MAV_COMP_ID_ONBOARD_COMPUTER = 191).
    target_system: the autopilot's system id, 0 = the first autopilot heartbeat heard.
    target_component: the autopilot's component id (MAV_COMP_ID_AUTOPILOT1 = 1).
    command_timeout_s / command_retries: per-attempt ACK timeout and retries after the first attempt.
    rcvbuf_bytes: socket receive buffer asked for (the kernel may cap it).
    gravity: g used in acceleration = R f + g e_z.
    position_source: ``"local_position_ned"`` or ``"odometry"``.
    position_mode: ``"predict"`` (default): between position samples, propagate the last one to the
        attitude sample's time with the IMU acceleration; ``"hold"``: use the last sample as it is.
    predict_max_s: prediction horizon (vehicle clock); an older sample is held, not predicted (the
        flight session sets it to its watchdog limit, past which it stops commanding anyway).
    truth: also ask for HIL_STATE_QUATERNION (PX4 SIH ground truth) at ``truth_rate_hz``.
    reboot_silence_s: a vehicle clock that went back (an older time_boot_ms) is taken for an autopilot
        reboot only after a heartbeat silence of at least this long, at the first sample since; otherwise
        an older timestamp is dropped like any out-of-order sample.
    """

    url: str = "udpin:0.0.0.0:14540"
    baud: int = 921600
    source_system: int = 1
    source_component: int = 191
    target_system: int = 0
    target_component: int = 1
    heartbeat_period_s: float = 1.0
    command_timeout_s: float = 0.5
    command_retries: int = 3
    rcvbuf_bytes: int = 4 * 1024 * 1024
    gravity: float = GRAVITY
    position_source: str = "local_position_ned"
    position_mode: str = "predict"
    predict_max_s: float = 0.1
    truth: bool = False
    truth_rate_hz: float = 50.0
    signing: SigningConfig | None = None
    reboot_silence_s: float = 2.0

    def __post_init__(self) -> None:
        if self.position_source not in ("local_position_ned", "odometry"):
            raise ValueError(
                f"position_source must be local_position_ned or odometry, got {self.position_source!r}"
            )
        if self.position_mode not in POSITION_MODES:
            raise ValueError(f"position_mode must be one of {POSITION_MODES}, got {self.position_mode!r}")
        if not (math.isfinite(self.predict_max_s) and self.predict_max_s >= 0.0):
            raise ValueError(f"predict_max_s must be a finite number >= 0, got {self.predict_max_s!r}")
        if not (math.isfinite(self.truth_rate_hz) and self.truth_rate_hz > 0.0):
            raise ValueError(f"truth_rate_hz must be a finite number > 0, got {self.truth_rate_hz!r}")


POSITION_MODES = ("predict", "hold")


# --------------------------------------------------------------------------------------------------
# Telemetry samples and state assembly (pure; tested without sockets)
# --------------------------------------------------------------------------------------------------


@dataclass
class AttitudeSample:
    t: float  # s, vehicle clock
    q: np.ndarray  # (w, x, y, z) body FRD -> NED
    rates: np.ndarray  # rad/s FRD
    rx: float  # perf_counter() at reception


@dataclass
class PositionSample:
    t: float
    position: np.ndarray  # m NED
    velocity: np.ndarray  # m/s NED
    rx: float


@dataclass
class ImuSample:
    t: float
    specific_force: np.ndarray  # m/s^2 body FRD (about -g on z at rest)
    gyro: np.ndarray  # rad/s
    rx: float


@dataclass
class AttitudeTargetSample:
    """One ATTITUDE_TARGET: what PX4's own controllers ask for (streams/ATTITUDE_TARGET.hpp).

    In Position mode (mc_pos_control): q is its attitude setpoint, the rates mc_att_control's output, and
    thrust the normalized collective thrust (0..1) handed to the control allocator. In body-rate OFFBOARD
    nothing publishes an attitude setpoint: q and thrust are stale (those of the last manual mode) and only
    the rates follow the offboard setpoints. t: its time_boot_ms (s; the attitude setpoint's own stamp).
    """

    t: float
    q: np.ndarray
    rates: np.ndarray
    thrust: float
    rx: float


@dataclass
class TruthSample:
    """One HIL_STATE_QUATERNION (PX4 SIH's ground truth), in SI units.

    t: vehicle time (s) it is stamped with: its own ``time_usec`` when that is on the attitude clock, else
    (PX4 SIH sends 0) the newest vehicle time received. ned: m, flat-earth around the first truth sample
    (:func:`geodetic_to_ned`). velocity: m/s NED. q: (w, x, y, z). rates: rad/s FRD. lat/lon deg, alt m AMSL.
    """

    t: float
    ned: np.ndarray
    velocity: np.ndarray
    q: np.ndarray
    rates: np.ndarray
    lat_deg: float
    lon_deg: float
    alt_m: float
    rx: float


EARTH_RADIUS_M = 6371000.0


def geodetic_to_ned(lat_deg: float, lon_deg: float, alt_m: float, lat0_deg: float, lon0_deg: float,
                    alt0_m: float, radius_m: float = EARTH_RADIUS_M) -> tuple[float, float, float]:
    """Flat-earth NED metres of (lat, lon, alt) around (lat0, lon0, alt0): north = dlat R, east =
    dlon R cos(lat0), down = -(alt - alt0); dlon is wrapped to [-180, 180) deg. Good for the metres a
    flight covers (the error grows with the square of the distance)."""
    dlat = math.radians(lat_deg - lat0_deg)
    dlon = math.radians((lon_deg - lon0_deg + 180.0) % 360.0 - 180.0)
    return dlat * radius_m, dlon * radius_m * math.cos(math.radians(lat0_deg)), -(alt_m - alt0_m)


def predict_position(p0: np.ndarray, v0: np.ndarray, a: np.ndarray | None,
                     dt: float) -> tuple[np.ndarray, np.ndarray] | None:
    """Constant-acceleration propagation of a position/velocity sample over ``dt`` seconds:
    ``p = p0 + v0 dt + a dt^2 / 2``, ``v = v0 + a dt`` (NED, SI). Pure.

    Returns ``None`` (do not predict) when ``a`` is missing, ``dt`` is negative, or any input is not
    finite: a NaN never reaches the prediction's output.
    """
    if a is None or not (math.isfinite(dt) and dt >= 0.0):
        return None
    # plain floats: a few microseconds on the telemetry -> setpoint path (numpy on 3-vectors costs ~3x)
    p = p0.tolist() if isinstance(p0, np.ndarray) else [float(c) for c in p0]
    v = v0.tolist() if isinstance(v0, np.ndarray) else [float(c) for c in v0]
    acc = a.tolist() if isinstance(a, np.ndarray) else [float(c) for c in a]
    # one NaN/inf anywhere makes the sum non-finite (so do absurd magnitudes near 1e308)
    if not math.isfinite(sum(p) + sum(v) + sum(acc)):
        return None
    h = 0.5 * dt * dt
    return (np.array([p[0] + v[0] * dt + acc[0] * h, p[1] + v[1] * dt + acc[1] * h, p[2] + v[2] * dt + acc[2] * h]),
            np.array([v[0] + acc[0] * dt, v[1] + acc[1] * dt, v[2] + acc[2] * dt]))


def assemble_state(
    att: AttitudeSample,
    pos: PositionSample,
    imu: ImuSample | None,
    gravity: float = GRAVITY,
    predict_max_s: float = 0.1,
    mode: str = "predict",
    pos_new: bool = True,
    imu_age_s: float | None = None,
) -> tuple[VehicleState, str]:
    """The controller's state at the attitude sample's time, and where its position came from.

    The acceleration is the body specific force rotated to NED plus gravity, ``a = R f + g e_z``
    (``None`` without an IMU sample). ``mode "predict"``: a position sample not newer than the attitude
    sample (and at most ``predict_max_s`` older, vehicle clock) is propagated to the attitude sample's time with
    that acceleration (:func:`predict_position`), when the IMU sample is itself no older than
    ``predict_max_s``. The source is ``"new"`` for a sample not used before (``pos_new``; propagated over
    its own age too, typically 0-1 ms), ``"predicted"`` for a repeated one that was propagated, and
    ``"held"`` for a repeated one used as it is (``mode "hold"``, no fresh IMU sample, too old, or newer
    than the attitude sample: one read can deliver a late attitude sample after the next position sample).
    """
    acc = None
    if imu is not None:
        R = quat_to_rotmat(att.q)
        acc = R @ imu.specific_force
        acc[2] += gravity
    position, velocity = pos.position, pos.velocity
    predicted = False
    age = att.t - pos.t
    if mode == "predict" and 0.0 <= age <= predict_max_s and acc is not None:
        ia = (att.t - imu.t) if imu_age_s is None else imu_age_s
        if abs(ia) <= predict_max_s:
            pv = predict_position(position, velocity, acc, age)
            if pv is not None:
                position, velocity = pv
                predicted = True
    source = "new" if pos_new else ("predicted" if predicted else "held")
    state = VehicleState(
        t=att.t,
        position=position,
        velocity=velocity,
        attitude=att.q,
        body_rates=att.rates,
        acceleration=acc,
    )
    return state, source


def state_from_samples(
    att: AttitudeSample,
    pos: PositionSample,
    imu: ImuSample | None,
    gravity: float = GRAVITY,
    predict_max_s: float = 0.1,
    mode: str = "predict",
) -> VehicleState:
    """:func:`assemble_state` without the source label."""
    return assemble_state(att, pos, imu, gravity, predict_max_s, mode)[0]


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


# Plausibility bounds on telemetry (a finite float32 can still be 3e38): far beyond any multicopter, so
# that only corrupt or forged values are dropped (counted as dropped_nonfinite, as NaNs are)
MAX_POSITION_M = 1.0e7  # local frame: 10,000 km
MAX_SPEED_M_S = 1.0e3
MAX_BODY_RATE_RAD_S = 100.0  # PX4's gyros saturate at 2000 deg/s = 35 rad/s
MAX_SPECIFIC_FORCE_M_S2 = 1.0e3  # IMUs saturate at 16-32 g


def _plausible(values, bound: float) -> bool:
    return all(math.isfinite(v) and abs(v) <= bound for v in values)


# --------------------------------------------------------------------------------------------------
# Status, ticks, commands
# --------------------------------------------------------------------------------------------------


@dataclass
class VehicleStatus:
    """What the heartbeat and EXTENDED_SYS_STATE say (updated as they arrive)."""

    system: int = 0
    component: int = 0
    autopilot: int = 0
    mav_type: int = 0
    base_mode: int = 0
    custom_mode: int = 0
    system_status: int = 0
    mode: PX4Mode = PX4Mode(0, 0)
    armed: bool = False
    landed_state: LandedState = LandedState.UNDEFINED
    heartbeat_rx: float = -math.inf  # perf_counter of the last heartbeat
    heartbeats: int = 0
    ext_state_rx: float = -math.inf
    heartbeat_seq: int = 0  # increments per heartbeat, to tell "a heartbeat newer than X"
    # CURRENT_MODE (PX4 builds with the development dialect, SITL among them): the mode flown and the user's
    # intended mode (vehicle_status.nav_state_user_intention), which differ while a failsafe overrides it
    current_mode: PX4Mode | None = None
    intended_mode: PX4Mode | None = None
    current_mode_rx: float = -math.inf
    current_mode_seq: int = 0
    # SYS_STATUS: onboard_control_sensors_present / _enabled / _health bit fields (MAV_SYS_STATUS_SENSOR)
    sensors_present: int = 0
    sensors_enabled: int = 0
    sensors_health: int = 0
    sys_status_rx: float = -math.inf

    @property
    def is_px4(self) -> bool:
        return self.autopilot == mavlink.MAV_AUTOPILOT_PX4

    @property
    def failsafe(self) -> bool:
        """PX4's HEARTBEAT system_status is MAV_STATE_CRITICAL while armed with a failsafe action in effect
        (streams/HEARTBEAT.hpp: ``armed ? (failsafe ? CRITICAL : ACTIVE)``; a pilot's own mode change ends it)."""
        return self.armed and self.system_status == mavlink.MAV_STATE_CRITICAL

    @property
    def rc_present(self) -> bool:
        """A pilot's manual control (an RC receiver or a MAVLink joystick) is alive: SYS_STATUS's
        RC_RECEIVER bit present and healthy (PX4 sets it from manual_control_setpoint; up to ~2 s late)."""
        bit = mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        return bool(self.sensors_present & bit) and bool(self.sensors_health & bit)

    def sensor_ok(self, bit: int) -> bool:
        return bool(self.sensors_present & bit) and bool(self.sensors_enabled & bit) and bool(self.sensors_health & bit)


@dataclass(frozen=True)
class RebootInfo:
    """An autopilot reboot seen on the link: the heartbeat silence before it (s, wall clock), the
    vehicle clock before and after (s) and when it was seen (perf_counter)."""

    silence_s: float
    clock_before_s: float
    clock_after_s: float
    rx: float


@dataclass
class Tick:
    """A new attitude sample: one control period.

    state: the assembled state, or ``None`` when no position sample has arrived yet.
    t: vehicle time (s) of the attitude sample. rx: perf_counter() when it was read.
    position_age_s / imu_age_s: vehicle-time age of the samples used (inf when missing).
    gap_s: vehicle time since the previous tick (nan for the first).
    superseded: older attitude samples dropped in the same read (we were behind).
    position_source: ``new`` (a position sample not used by an earlier tick), ``predicted`` (a repeated
        sample propagated with the IMU), ``held`` (a repeated sample as it is) or ``none`` (no sample).
    """

    state: VehicleState | None
    t: float
    rx: float
    position_age_s: float
    imu_age_s: float
    gap_s: float
    superseded: int = 0
    position_source: str = "none"


@dataclass
class CommandResult:
    """Outcome of a command: the last COMMAND_ACK result (``None`` = no ACK after all retries)."""

    command: int
    result: int | None
    attempts: int
    result_param2: int = 0
    elapsed_s: float = 0.0

    @property
    def accepted(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED

    @property
    def name(self) -> str:
        return result_name(self.result)

    def describe(self) -> str:
        return f"{command_name(self.command)} -> {self.name} after {self.attempts} attempt(s)"


@dataclass
class PendingCommand:
    """A COMMAND_LONG in flight; :meth:`MavLink.poll` advances it (ACKs, timeouts, retries)."""

    command: int
    params: tuple[float, ...]
    timeout_s: float
    retries: int
    attempts: int = 0
    sent_at: float = 0.0
    started_at: float = 0.0
    result: CommandResult | None = None
    in_progress: bool = False

    @property
    def done(self) -> bool:
        return self.result is not None


@dataclass
class LinkStats:
    """Counters (all since the link was opened)."""

    messages: int = 0
    bad_frames: int = 0
    dropped_nonfinite: int = 0  # NaN, inf or beyond the plausibility bounds (MAX_POSITION_M, ...)
    dropped_duplicate: int = 0
    foreign: int = 0  # messages from other systems/components
    foreign_datagrams: int = 0  # UDP datagrams from another address than the autopilot's, dropped unread
    ticks: int = 0
    superseded: int = 0
    setpoints_sent: int = 0
    commands_sent: int = 0
    statustexts: int = 0
    position_new: int = 0  # ticks by position source
    position_predicted: int = 0
    position_held: int = 0
    truth_samples: int = 0
    mavlink1_frames: int = 0  # autopilot heartbeats in MAVLink 1 framing (0xFE): PX4 links start v1 until they hear v2
    mavlink2_frames: int = 0  # ... in MAVLink 2 framing (0xFD)
    reboots: int = 0  # vehicle clock restarts after a heartbeat silence (see LinkConfig.reboot_silence_s)
    heartbeat_returns: int = 0  # heartbeats back after a silence of at least LinkConfig.reboot_silence_s


# --------------------------------------------------------------------------------------------------
# The link
# --------------------------------------------------------------------------------------------------

_ARMING_COMMANDS = frozenset({mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF,
                              mavlink.MAV_CMD_NAV_TAKEOFF_LOCAL, mavlink.MAV_CMD_DO_FLIGHTTERMINATION})


def _check_udp_port_free(url: str) -> None:
    """Refuse a ``udpin:``/``udp:`` port that another program already listens on.

    pymavlink binds its listening socket with SO_REUSEADDR, and Linux then lets a second such socket bind
    the same port and hands each unicast datagram to one of them only (the last bound). A second daemon
    would so take the vehicle's telemetry away from the one flying it. A probe bound without
    SO_REUSEADDR fails on a port already in use, which this turns into :class:`LinkBusyError`."""
    kind, _, rest = url.partition(":")
    if kind not in ("udpin", "udp"):
        return
    host, _, port = rest.rpartition(":")
    try:
        addr = (host or "0.0.0.0", int(port))
    except ValueError:
        return  # pymavlink reports the malformed URL
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind(addr)
    except OSError as e:
        if e.errno == errno.EADDRINUSE:
            raise LinkBusyError(
                f"cannot open {url!r}: UDP port {addr[1]} is already in use by another program (another "
                "offboard daemon?). Refusing to share it: the vehicle's telemetry would go to one of the two "
                "only") from e
        raise LinkError(f"cannot open {url!r}: {e}") from e
    finally:
        probe.close()


def is_serial_url(url: str) -> bool:
    """A serial URL: ``/dev/...``, ``COMn``, ``serial:PATH``, or the path of a character device (a pseudo-terminal's
    link), with or without ``:BAUD``."""
    if url.startswith(("udp", "tcp")):
        return False
    u = url.removeprefix("serial:")
    if url.startswith("serial:") or u.startswith("/dev/") or u.upper().startswith("COM"):
        return True
    dev, _, b = u.rpartition(":")
    try:
        return stat.S_ISCHR(os.stat(dev if dev and b.isdigit() else u).st_mode)
    except (OSError, ValueError):
        return False


def _split_serial(url: str, baud: int) -> tuple[str, int]:
    """``/dev/ttyUSB0:921600`` -> (device, baud)."""
    if ":" in url:
        dev, _, b = url.rpartition(":")
        if b.isdigit():
            return dev, int(b)
    return url, baud


class MavLink:
    """A MAVLink connection to one PX4 autopilot, seen from the companion computer.

    Use as a context manager. ``poll(timeout)`` is the only receive path: it reads what is available
    (never blocking longer than the timeout), updates telemetry and status, advances pending commands
    and sends our 1 Hz heartbeat, and returns a :class:`Tick` when a new attitude sample arrived.
    """

    TICK_MSG = "ATTITUDE_QUATERNION"

    def __init__(
        self, config: LinkConfig | None = None, on_statustext: Callable[[int, str], None] | None = None
    ) -> None:
        self.config = config or LinkConfig()
        self.on_statustext = on_statustext
        self.stats = LinkStats()
        self.status = VehicleStatus()
        self.statustext: deque[tuple[int, str]] = deque(maxlen=50)
        self._conn = None
        self._fd: int | None = None
        self._sysid = self.config.target_system
        self._compid = self.config.target_component
        self._att: AttitudeSample | None = None
        self._pos: PositionSample | None = None
        self._imu: ImuSample | None = None
        self._last_tick_t: float | None = None
        self._pending: list[PendingCommand] = []
        self._next_heartbeat = 0.0
        self._boot = time.perf_counter()
        self._rx_counts: dict[str, int] = {}
        self._rx_first: dict[str, float] = {}  # vehicle time of first sample, for delivered-rate estimate
        self._rx_last: dict[str, float] = {}
        self._pos_used_t: float | None = None  # vehicle time of the position sample the last tick used
        #: prediction horizon (s, vehicle clock); the flight session sets it to its watchdog limit
        self.predict_max_s = float(self.config.predict_max_s)
        self._truth: deque[TruthSample] = deque(maxlen=100_000)
        #: the newest ATTITUDE_TARGET (what PX4's own controllers ask for; None before one)
        self.attitude_target: AttitudeTargetSample | None = None
        #: PARAM_VALUE answers by name (decoded: INT32 parameters arrive bit-cast in the float field)
        self.params: dict[str, float | int] = {}
        self.param_types: dict[str, int] = {}
        #: the newest ESTIMATOR_STATUS: (flags, vel_ratio, pos_horiz_ratio, pos_vert_ratio, mag_ratio, rx)
        self.estimator_status: tuple[int, float, float, float, float, float] | None = None
        self._truth_origin: tuple[float, float, float] | None = None
        q = mavlink
        self._handlers = {
            q.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            q.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._on_attitude,
            q.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._on_local_position,
            q.MAVLINK_MSG_ID_ODOMETRY: self._on_odometry,
            q.MAVLINK_MSG_ID_HIGHRES_IMU: self._on_imu,
            q.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._on_ext_state,
            q.MAVLINK_MSG_ID_COMMAND_ACK: self._on_command_ack,
            q.MAVLINK_MSG_ID_STATUSTEXT: self._on_statustext,
            q.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: self._on_hil_state,
            q.MAVLINK_MSG_ID_ATTITUDE_TARGET: self._on_attitude_target,
            q.MAVLINK_MSG_ID_CURRENT_MODE: self._on_current_mode,
            q.MAVLINK_MSG_ID_SYS_STATUS: self._on_sys_status,
            q.MAVLINK_MSG_ID_PARAM_VALUE: self._on_param_value,
            q.MAVLINK_MSG_ID_ESTIMATOR_STATUS: self._on_estimator_status,
        }
        self._new_tick: list[AttitudeSample] = []
        self._udp = False
        # UDP: the autopilot's (host, port), pinned at its first valid heartbeat (see _read_udp)
        self.autopilot_address: tuple[str, int] | None = None
        #: a program that must never arm, take off or disarm (``offboard serve``) sets this: such commands raise
        self.forbid_arming = False
        self._silence_s: float | None = None  # the heartbeat came back after this silence (s), clock not seen yet
        self.last_reboot: RebootInfo | None = None
        self.last_silence_s = 0.0  # the last heartbeat silence of at least reboot_silence_s, s

    # ---- lifecycle ---------------------------------------------------------------------------

    def open(self) -> MavLink:
        """Open the connection (binds/connects; sends nothing yet)."""
        cfg = self.config
        url = cfg.url
        try:
            if is_serial_url(url):
                dev, baud = _split_serial(url.removeprefix("serial:"), cfg.baud)
                conn = mavutil.mavlink_connection(
                    dev,
                    baud=baud,
                    source_system=cfg.source_system,
                    source_component=cfg.source_component,
                    autoreconnect=True,
                )
            else:
                _check_udp_port_free(url)
                conn = mavutil.mavlink_connection(
                    url, source_system=cfg.source_system, source_component=cfg.source_component
                )
        except LinkError:
            raise
        except (OSError, ValueError) as e:
            raise LinkError(f"cannot open {url!r}: {e}") from e
        self._conn = conn
        sock = getattr(conn, "port", None)
        if isinstance(sock, socket.socket):
            try:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(cfg.rcvbuf_bytes))
            except OSError:
                pass
        self._fd = getattr(conn, "fd", None)
        self._udp = isinstance(conn, mavutil.mavudp)
        if cfg.signing is not None:
            self._setup_signing(cfg.signing)
        return self

    def _setup_signing(self, sc: SigningConfig) -> None:
        accept = sc.accept_unsigned
        if accept is None:

            def allow(_mav, _msg_id) -> bool:
                return True
        else:
            ids = {
                getattr(mavlink, f"MAVLINK_MSG_ID_{n}")
                for n in accept
                if hasattr(mavlink, f"MAVLINK_MSG_ID_{n}")
            }

            def allow(_mav, msg_id) -> bool:
                return msg_id in ids

        self._conn.setup_signing(
            sc.key, sign_outgoing=sc.sign_outgoing, allow_unsigned_callback=allow, link_id=sc.link_id
        )

    def close(self) -> None:
        if self._conn is not None:
            try:
                self._conn.close()
            except OSError:
                pass
            self._conn = None

    def __enter__(self) -> MavLink:
        if self._conn is None:
            self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def rcvbuf_bytes(self) -> int:
        sock = getattr(self._conn, "port", None)
        if isinstance(sock, socket.socket):
            return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        return 0

    @property
    def target(self) -> tuple[int, int]:
        return self._sysid, self._compid

    # ---- receive -----------------------------------------------------------------------------

    def _read_available(self) -> int:
        """Parse everything that is readable now (non-blocking). Returns messages handled.

        UDP is parsed per datagram (PX4 packs whole frames into a datagram, never splits one), so a
        malformed or truncated datagram is dropped on its own instead of swallowing the next one, as a
        byte-stream parser would. TCP and serial links are byte streams and parsed as such.
        """
        conn = self._conn
        if self._udp:
            return self._read_udp(conn)
        n = 0
        while True:
            try:
                msg = conn.recv_msg()
            except (mavlink.MAVError, struct.error, ValueError, IndexError, TypeError):
                self.stats.bad_frames += 1
                continue
            except OSError:
                break
            if msg is None:
                break
            n += 1
            self._dispatch(msg)
        return n

    def _read_udp(self, conn) -> int:
        """Read the waiting datagrams ourselves (pymavlink's recv() would make every sender a client of a
        ``udpin`` link, to which our setpoints then also go). Until the autopilot is heard, every datagram
        is parsed; its first valid heartbeat from the configured system and component pins its address
        (:attr:`autopilot_address`), and from then on datagrams from any other address are dropped unread
        (``stats.foreign_datagrams``) and we send to the autopilot's address only."""
        sock = conn.port
        n = 0
        while True:
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ECONNREFUSED after an ICMP port-unreachable (udpout, nobody there yet)
                break
            sender = (addr[0], int(addr[1]))
            pinned = self.autopilot_address
            if pinned is not None and sender != pinned:
                self.stats.foreign_datagrams += 1
                continue
            if not data:
                continue
            n += self.handle_datagram(data, sender)
        return n

    def handle_datagram(self, data: bytes, sender: tuple[str, int] | None = None) -> int:
        """Parse one UDP datagram as a unit and act on what it holds (the receive path after the socket;
        fuzzed directly by tests/reliability). Returns the messages dispatched. Never raises on bad
        bytes: they are counted in ``stats.bad_frames``."""
        conn = self._conn
        mav = conn.mav
        try:
            msgs = mav.parse_buffer(data) or ()
        except (mavlink.MAVError, struct.error, ValueError, IndexError, TypeError):
            msgs = ()
            self.stats.bad_frames += 1
        if mav.buf_len() > 0:  # a truncated frame: do not let it eat the next datagram
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink.HEADER_LEN_V1 + 2
            mav.have_prefix_error = False
            self.stats.bad_frames += 1
        n = 0
        for msg in msgs:
            n += 1
            self._dispatch(msg)
            if sender is not None and self.autopilot_address is None and self._is_our_autopilot_heartbeat(msg):
                self._pin_autopilot(conn, sender)
        return n

    def _is_our_autopilot_heartbeat(self, msg) -> bool:
        return (msg.get_msgId() == mavlink.MAVLINK_MSG_ID_HEARTBEAT and self._sysid != 0
                and (msg.get_srcSystem(), msg.get_srcComponent()) == (self._sysid, self._compid)
                and self._is_autopilot_heartbeat(msg))

    def _pin_autopilot(self, conn, address: tuple[str, int]) -> None:
        self.autopilot_address = address
        if getattr(conn, "udp_server", False):  # udpin: send to the autopilot only
            conn.clients = {address}
            conn.clients_last_alive = {address: time.time()}
            conn.last_address = address

    def _dispatch(self, msg) -> None:
        msg_id = msg.get_msgId()
        if msg_id < 0:  # BAD_DATA / unknown
            self.stats.bad_frames += 1
            return
        self.stats.messages += 1
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT and self._sysid == 0:
            if self._is_autopilot_heartbeat(msg):
                self._sysid = src[0]
        if src != (self._sysid, self._compid):
            self.stats.foreign += 1
            return
        handler = self._handlers.get(msg_id)
        if handler is not None:
            try:
                handler(msg)
            except (ValueError, TypeError, AttributeError, IndexError):
                self.stats.dropped_nonfinite += 1

    def _is_autopilot_heartbeat(self, msg) -> bool:
        if msg.get_srcComponent() != self._compid:
            return False
        if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID:
            return False
        return msg.type not in (
            mavlink.MAV_TYPE_GCS,
            mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
            mavlink.MAV_TYPE_GIMBAL,
            mavlink.MAV_TYPE_ADSB,
        )

    def _count_rx(self, name: str, t: float) -> None:
        c = self._rx_counts.get(name, 0)
        if c == 0:
            self._rx_first[name] = t
        self._rx_counts[name] = c + 1
        self._rx_last[name] = t

    def _on_heartbeat(self, msg) -> None:
        if not self._is_autopilot_heartbeat(msg):
            return
        try:  # the frame's first byte: 0xFD MAVLink 2, 0xFE MAVLink 1
            if msg.get_msgbuf()[0] == 0xFE:
                self.stats.mavlink1_frames += 1
            else:
                self.stats.mavlink2_frames += 1
        except (AttributeError, IndexError, TypeError):
            pass
        s = self.status
        s.system, s.component = msg.get_srcSystem(), msg.get_srcComponent()
        s.autopilot, s.mav_type = msg.autopilot, msg.type
        s.base_mode, s.custom_mode, s.system_status = msg.base_mode, msg.custom_mode, msg.system_status
        s.mode = decode_px4_custom_mode(msg.custom_mode)
        s.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        now = time.perf_counter()
        if s.heartbeats > 0 and now - s.heartbeat_rx >= self.config.reboot_silence_s:
            self._silence_s = now - s.heartbeat_rx  # back after a silence: a restarted clock is a reboot
            self.stats.heartbeat_returns += 1
            self.last_silence_s = self._silence_s
        s.heartbeat_rx = now
        if s.heartbeats == 0:
            self._next_heartbeat = 0.0  # introduce ourselves at once (udpin could not send before)
        s.heartbeats += 1
        s.heartbeat_seq += 1

    def _on_ext_state(self, msg) -> None:
        try:
            self.status.landed_state = LandedState(int(msg.landed_state))
        except ValueError:
            self.status.landed_state = LandedState.UNDEFINED
        self.status.ext_state_rx = time.perf_counter()
        tv = self.latest_vehicle_t
        if tv is not None:  # no timestamp of its own: count it on the newest vehicle time
            self._count_rx("EXTENDED_SYS_STATE", tv)

    def _on_attitude(self, msg) -> None:
        q = (msg.q1, msg.q2, msg.q3, msg.q4)
        w = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if not _finite(*q) or not _plausible(w, MAX_BODY_RATE_RAD_S) or \
                not (0.5 < math.sqrt(sum(c * c for c in q)) < 1.5):
            self.stats.dropped_nonfinite += 1
            return
        t = msg.time_boot_ms * 1e-3
        last = self._att.t if self._att is not None else None
        if self._new_tick:
            last = self._new_tick[-1].t
        if last is not None and t <= last and not self._clock_restarted(t, last):
            self.stats.dropped_duplicate += 1
            return
        self._silence_s = None  # the clock runs on: whatever the silence was, not a reboot
        qa = np.array(q, dtype=float)
        sample = AttitudeSample(
            t=t, q=qa / np.linalg.norm(qa), rates=np.array(w, dtype=float), rx=time.perf_counter()
        )
        self._new_tick.append(sample)
        self._count_rx(self.TICK_MSG, t)

    def _clock_restarted(self, t: float, last: float) -> bool:
        """A sample stamped ``t`` older than ``last``: the autopilot rebooted if its heartbeat came back
        after a silence (:attr:`LinkConfig.reboot_silence_s`) and this is the first sample since.
        Then every sample of the old clock is forgotten (nothing of the old boot is used again), the
        stream-rate counters restart, ``stats.reboots`` counts it and :attr:`last_reboot` says what
        happened; True. Otherwise False (an out-of-order or forged timestamp, dropped by the caller)."""
        if self._silence_s is None:
            return False
        self.stats.reboots += 1
        self.last_reboot = RebootInfo(silence_s=self._silence_s, clock_before_s=last, clock_after_s=t,
                                      rx=time.perf_counter())
        self._silence_s = None
        self._att = None
        self._pos = None
        self._imu = None
        self._new_tick = []
        self._last_tick_t = None
        self.reset_rate_counters()
        return True

    def _accept_position(self, t: float, p, v, name: str) -> None:
        if self._pos is not None and t <= self._pos.t and not self._clock_restarted(t, self._pos.t):
            self.stats.dropped_duplicate += 1
            return
        self._pos = PositionSample(
            t=t, position=np.array(p, dtype=float), velocity=np.array(v, dtype=float), rx=time.perf_counter()
        )
        self._count_rx(name, t)

    def _on_local_position(self, msg) -> None:
        if self.config.position_source != "local_position_ned":
            return
        vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        if not _plausible(vals[:3], MAX_POSITION_M) or not _plausible(vals[3:], MAX_SPEED_M_S):
            self.stats.dropped_nonfinite += 1
            return
        self._accept_position(msg.time_boot_ms * 1e-3, vals[:3], vals[3:], "LOCAL_POSITION_NED")

    def _on_odometry(self, msg) -> None:
        if self.config.position_source != "odometry":
            return
        vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        q = tuple(msg.q)
        if not _plausible(vals[:3], MAX_POSITION_M) or not _plausible(vals[3:], MAX_SPEED_M_S):
            self.stats.dropped_nonfinite += 1
            return
        v = np.array(vals[3:], dtype=float)
        if msg.child_frame_id in (mavlink.MAV_FRAME_BODY_FRD, mavlink.MAV_FRAME_BODY_NED):
            if not _finite(*q):
                self.stats.dropped_nonfinite += 1
                return
            v = quat_to_rotmat(q) @ v
        self._accept_position(msg.time_usec * 1e-6, vals[:3], v, "ODOMETRY")

    def _on_imu(self, msg) -> None:
        f = (msg.xacc, msg.yacc, msg.zacc)
        g = (msg.xgyro, msg.ygyro, msg.zgyro)
        if not _plausible(f, MAX_SPECIFIC_FORCE_M_S2):
            self.stats.dropped_nonfinite += 1
            return
        t = msg.time_usec * 1e-6
        if self._imu is not None and t <= self._imu.t and not self._clock_restarted(t, self._imu.t):
            self.stats.dropped_duplicate += 1
            return
        self._imu = ImuSample(
            t=t,
            specific_force=np.array(f, dtype=float),
            gyro=np.array(g, dtype=float),
            rx=time.perf_counter(),
        )
        self._count_rx("HIGHRES_IMU", t)

    def _on_hil_state(self, msg) -> None:
        """HIL_STATE_QUATERNION: PX4 SIH's ground truth (lat/lon 1e-7 deg, alt mm, velocity cm/s)."""
        q = tuple(float(c) for c in msg.attitude_quaternion)
        w = (msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        vel = (msg.vx * 1e-2, msg.vy * 1e-2, msg.vz * 1e-2)
        if not _finite(*q, *w, lat, lon, alt, *vel) or not (0.5 < math.sqrt(sum(c * c for c in q)) < 1.5) \
                or abs(lat) > 90.0:
            self.stats.dropped_nonfinite += 1
            return
        tv = self.latest_vehicle_t
        t_own = msg.time_usec * 1e-6
        if msg.time_usec > 0 and tv is not None and abs(t_own - tv) < 1.0:
            t = t_own  # stamped on the vehicle's boot clock: use it
        elif tv is not None:
            t = tv  # PX4 SIH: time_usec = 0; the newest vehicle time received is within a period of it
        else:
            return  # no vehicle time yet: nothing to stamp it with
        if self._truth_origin is None:
            self._truth_origin = (lat, lon, alt)
        ned = geodetic_to_ned(lat, lon, alt, *self._truth_origin)
        qa = np.array(q, dtype=float)
        self._truth.append(TruthSample(t=t, ned=np.array(ned), velocity=np.array(vel, dtype=float),
                                       q=qa / np.linalg.norm(qa), rates=np.array(w, dtype=float),
                                       lat_deg=lat, lon_deg=lon, alt_m=alt, rx=time.perf_counter()))
        self.stats.truth_samples += 1
        self._count_rx("HIL_STATE_QUATERNION", t)

    def _on_attitude_target(self, msg) -> None:
        q = tuple(float(c) for c in msg.q)
        w = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        thrust = float(msg.thrust)
        if not math.isfinite(thrust) or not 0.0 <= thrust <= 1.0 or not _finite(*q):
            self.stats.dropped_nonfinite += 1
            return
        rates = np.array([float(c) if math.isfinite(c) else 0.0 for c in w])  # PX4 sends NaN for an ignored axis
        self.attitude_target = AttitudeTargetSample(t=msg.time_boot_ms * 1e-3, q=np.array(q), rates=rates,
                                                    thrust=thrust, rx=time.perf_counter())
        tv = self.latest_vehicle_t
        if tv is not None:  # its own stamp is the setpoint's, stale in OFFBOARD: count it on the newest time
            self._count_rx("ATTITUDE_TARGET", tv)

    def _on_current_mode(self, msg) -> None:
        s = self.status
        s.current_mode = decode_px4_custom_mode(msg.custom_mode)
        s.intended_mode = decode_px4_custom_mode(msg.intended_custom_mode)
        s.current_mode_rx = time.perf_counter()
        s.current_mode_seq += 1
        tv = self.latest_vehicle_t
        if tv is not None:
            self._count_rx("CURRENT_MODE", tv)

    def _on_sys_status(self, msg) -> None:
        s = self.status
        s.sensors_present = int(msg.onboard_control_sensors_present)
        s.sensors_enabled = int(msg.onboard_control_sensors_enabled)
        s.sensors_health = int(msg.onboard_control_sensors_health)
        s.sys_status_rx = time.perf_counter()

    def _on_param_value(self, msg) -> None:
        name = msg.param_id
        if isinstance(name, bytes):
            name = name.decode("ascii", "replace")
        name = str(name).rstrip("\x00")
        ptype = int(msg.param_type)
        value: float | int = float(msg.param_value)
        if ptype in (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32, mavlink.MAV_PARAM_TYPE_INT8,
                     mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_UINT16):
            # PX4 copies the integer's bytes into the float field (mavlink_parameters.cpp send_param)
            value = struct.unpack("<i", struct.pack("<f", float(msg.param_value)))[0]
        self.params[name] = value
        self.param_types[name] = ptype

    def _on_estimator_status(self, msg) -> None:
        self.estimator_status = (int(msg.flags), float(msg.vel_ratio), float(msg.pos_horiz_ratio),
                                 float(msg.pos_vert_ratio), float(msg.mag_ratio), time.perf_counter())

    def request_param(self, name: str) -> None:
        """PARAM_REQUEST_READ by name (param_index -1); the answer lands in :attr:`params`. PX4 answers on
        the same link, only when target_system is its own id, and not at all for an unknown name."""
        sysid, compid = self.target
        try:
            self._conn.mav.param_request_read_send(sysid, compid, name.encode("ascii")[:16], -1)
        except OSError:
            pass

    def read_params(self, names: Sequence[str], timeout_s: float = 3.0, retries: int = 2,
                    on_tick: Callable[[Tick], None] | None = None) -> dict[str, float | int | None]:
        """Read parameters by name (blocking, polling the link): value per name, None when PX4 did not
        answer (an unknown name gets no answer) within the attempts."""
        want = [n for n in names]
        for name in want:
            self.params.pop(name, None)
        for _attempt in range(retries + 1):
            missing = [n for n in want if n not in self.params]
            if not missing:
                break
            for n in missing:
                self.request_param(n)
            deadline = time.perf_counter() + timeout_s / (retries + 1)
            while time.perf_counter() < deadline and any(n not in self.params for n in want):
                tick = self.poll(0.02)
                if tick is not None and on_tick is not None:
                    on_tick(tick)
        return {n: self.params.get(n) for n in want}

    def pop_truth(self) -> list[TruthSample]:
        """The truth samples received since the last call (oldest first)."""
        out = list(self._truth)
        self._truth.clear()
        return out

    @property
    def latest_vehicle_t(self) -> float | None:
        """Newest vehicle time received (attitude samples, including ones not yet returned as a tick)."""
        if self._new_tick:
            return self._new_tick[-1].t
        return self._att.t if self._att is not None else None

    def _on_statustext(self, msg) -> None:
        text = msg.text
        if isinstance(text, bytes):
            text = text.decode("utf-8", "replace")
        text = str(text).rstrip("\x00")
        self.statustext.append((int(msg.severity), text))
        self.stats.statustexts += 1
        if self.on_statustext is not None:
            self.on_statustext(int(msg.severity), text)

    def _on_command_ack(self, msg) -> None:
        tgt_sys = getattr(msg, "target_system", 0)
        if tgt_sys not in (0, self.config.source_system):
            return
        tgt_comp = getattr(msg, "target_component", 0)
        if tgt_comp not in (0, self.config.source_component):
            return
        for pc in self._pending:
            if pc.command == msg.command and not pc.done:
                now = time.perf_counter()
                if msg.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    pc.in_progress = True
                    pc.sent_at = now  # extend the deadline while the vehicle works on it
                    return
                pc.result = CommandResult(
                    pc.command,
                    int(msg.result),
                    pc.attempts,
                    int(getattr(msg, "result_param2", 0) or 0),
                    now - pc.started_at,
                )
                return

    def _service(self) -> None:
        """Heartbeat out and command retries (wall clock)."""
        now = time.perf_counter()
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + self.config.heartbeat_period_s
            self.send_heartbeat()
        if self._pending:
            for pc in self._pending:
                if pc.done:
                    continue
                if now - pc.sent_at >= pc.timeout_s:
                    if pc.attempts > pc.retries:
                        pc.result = CommandResult(pc.command, None, pc.attempts, 0, now - pc.started_at)
                    else:
                        self._send_command(pc)
            self._pending = [pc for pc in self._pending if not pc.done]

    def poll(self, timeout_s: float) -> Tick | None:
        """Wait up to ``timeout_s`` for a new attitude sample, handling everything else that arrives.

        Returns a :class:`Tick` as soon as one is available (after draining what is already readable,
        so that the other samples of the same instant are included), else ``None`` at the timeout.
        """
        if self._conn is None:
            raise LinkError("link is not open")
        deadline = time.perf_counter() + max(0.0, timeout_s)
        while True:
            self._read_available()
            self._service()
            if self._new_tick:
                return self._make_tick()
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                return None
            wait = min(remaining, max(0.0, self._next_heartbeat - time.perf_counter()), 0.05)
            if self._pending:
                wait = min(wait, 0.01)
            if self._fd is not None:
                try:
                    select.select([self._fd], [], [], wait)
                except (OSError, ValueError):
                    time.sleep(wait)
            else:
                time.sleep(min(wait, 0.001))

    def _make_tick(self) -> Tick:
        samples = self._new_tick
        att = samples[-1]
        superseded = len(samples) - 1
        self._new_tick = []
        self._att = att
        gap = att.t - self._last_tick_t if self._last_tick_t is not None else math.nan
        self._last_tick_t = att.t
        self.stats.ticks += 1
        self.stats.superseded += superseded
        pos, imu = self._pos, self._imu
        pos_age = att.t - pos.t if pos is not None else math.inf
        imu_age = math.inf
        if imu is not None:
            imu_age = att.t - imu.t
            if abs(imu_age) > 3600.0:  # IMU stamped on another clock (UNIX time): fall back to wall age
                imu_age = att.rx - imu.rx
        state = None
        source = "none"
        if pos is not None:
            pos_new = self._pos_used_t is None or pos.t > self._pos_used_t
            self._pos_used_t = pos.t
            state, source = assemble_state(
                att,
                pos,
                imu if math.isfinite(imu_age) else None,
                self.config.gravity,
                self.predict_max_s,
                self.config.position_mode,
                pos_new,
                imu_age,
            )
            st = self.stats
            if source == "new":
                st.position_new += 1
            elif source == "predicted":
                st.position_predicted += 1
            else:
                st.position_held += 1
        return Tick(
            state=state,
            t=att.t,
            rx=att.rx,
            position_age_s=pos_age,
            imu_age_s=imu_age,
            gap_s=gap,
            superseded=superseded,
            position_source=source,
        )

    def wait_heartbeat(self, timeout_s: float = 10.0) -> VehicleStatus:
        """Block (polling) until the autopilot's heartbeat; raises :class:`NoVehicleError`."""
        deadline = time.perf_counter() + timeout_s
        while self.status.heartbeats == 0:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                raise NoVehicleError(f"no autopilot heartbeat on {self.config.url} within {timeout_s:.1f} s")
            self.poll(min(remaining, 0.1))
        return self.status

    def delivered_rate_hz(self, name: str) -> float:
        """Delivered rate of a stream in vehicle time (samples / span), nan if < 2 samples."""
        c = self._rx_counts.get(name, 0)
        if c < 2:
            return math.nan
        span = self._rx_last[name] - self._rx_first[name]
        return (c - 1) / span if span > 0 else math.nan

    def reset_rate_counters(self) -> None:
        self._rx_counts.clear()
        self._rx_first.clear()
        self._rx_last.clear()

    @property
    def last_attitude_t(self) -> float | None:
        return self._att.t if self._att is not None else None

    @property
    def last_position_t(self) -> float | None:
        """Vehicle time of the newest position/velocity sample (None if none yet)."""
        return self._pos.t if self._pos is not None else None

    @property
    def last_rx(self) -> float:
        """perf_counter() of the newest attitude sample (-inf if none)."""
        return self._att.rx if self._att is not None else -math.inf

    # ---- send --------------------------------------------------------------------------------

    def _time_boot_ms(self) -> int:
        return int((time.perf_counter() - self._boot) * 1000.0) & 0xFFFFFFFF

    def send_heartbeat(self) -> None:
        """Our heartbeat: an onboard controller, not an autopilot."""
        try:
            self._conn.mav.heartbeat_send(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavlink.MAV_STATE_ACTIVE,
            )
        except OSError:
            pass

    def raw_fd(self) -> int | None:
        """The link's file descriptor: the UDP socket (whose address the autopilot latched) or the serial port;
        None for other kinds (TCP) or a closed link. ``offboard serve``'s guardian writes through a duplicate."""
        conn = self._conn
        if conn is None:
            return None
        if self._udp:
            return conn.port.fileno()
        if is_serial_url(self.config.url):
            fd = getattr(conn, "fd", None)
            return fd if isinstance(fd, int) else None
        return None

    def hold_frames(self, position: Sequence[float] | None = None, n: int = 4) -> list[bytes]:
        """``n`` encoded SET_POSITION_TARGET_LOCAL_NED frames (successive sequence numbers) in MAV_FRAME_LOCAL_NED
        with zero velocity and zero yaw rate: with ``position`` (PX4's local frame, m) a position hold there with
        zero velocity feed-forward, else a zero-velocity hold. PX4's mc_pos_control stops the vehicle with no
        telemetry needed; a position hold does not drift with EKF2's velocity bias as a velocity hold does (on
        PX4 SITL SIH the bias is 0.1-0.3 m/s, and the vehicle drifts at it). Not sent here: the guardian sends
        them if serve dies or stalls while engaged. Raises ValueError for a non-finite position."""
        mav = self._conn.mav
        sysid, compid = self.target
        if position is None:
            mask = 1 | 2 | 4 | 64 | 128 | 256 | 1024  # position, acceleration, yaw ignored
            x = y = z = 0.0
        else:
            x, y, z = (float(c) for c in position)
            if not _finite(x, y, z):
                raise ValueError("non-finite hold position")
            mask = 64 | 128 | 256 | 1024  # acceleration and yaw ignored: position, velocity, yaw rate used
        seq0 = mav.seq
        out = []
        for k in range(n):
            mav.seq = (seq0 + k) % 256
            msg = mav.set_position_target_local_ned_encode(0, sysid, compid, mavlink.MAV_FRAME_LOCAL_NED, mask,
                                                           x, y, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            out.append(bytes(msg.pack(mav)))
        mav.seq = seq0
        return out

    def send_rates_thrust(
        self, body_rates: Sequence[float], thrust: float, ignore_yaw_rate: bool = False
    ) -> float:
        """SET_ATTITUDE_TARGET: body rates (rad/s, FRD) and normalized collective thrust 0..1.

        type_mask 128 (ignore attitude; rates and thrust used), or 128|4 to leave yaw rate to PX4.
        Returns perf_counter() taken when the encoded setpoint is handed to the socket (on loopback the
        kernel may run the receiver inside ``sendto``; that time is the peer's, not our loop's). Raises
        ``ValueError`` for non-finite values: a NaN is never put on the wire.
        """
        r0, r1, r2 = (float(body_rates[0]), float(body_rates[1]), float(body_rates[2]))
        thrust = float(thrust)
        if not _finite(r0, r1, r2, thrust):
            raise ValueError("non-finite setpoint")
        thrust = min(1.0, max(0.0, thrust))
        mask = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
        if ignore_yaw_rate:
            mask |= mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
        mav = self._conn.mav
        # (thrust_body, a MAVLink 2 extension, is not in pymavlink's dialect; PX4 ignores it in rate mode)
        msg = mav.set_attitude_target_encode(
            self._time_boot_ms(), self._sysid, self._compid, mask, (1.0, 0.0, 0.0, 0.0), r0, r1, r2, thrust
        )
        t_sent = time.perf_counter()
        try:
            mav.send(msg)
        except OSError:
            pass
        self.stats.setpoints_sent += 1
        return t_sent

    def _send_command(self, pc: PendingCommand) -> None:
        p = list(pc.params) + [0.0] * (7 - len(pc.params))
        try:
            self._conn.mav.command_long_send(
                self._sysid, self._compid, pc.command, min(pc.attempts, 255), *p[:7]
            )
        except OSError:
            pass
        pc.attempts += 1
        pc.sent_at = time.perf_counter()
        self.stats.commands_sent += 1

    def command_async(
        self, command: int, *params: float, timeout_s: float | None = None, retries: int | None = None
    ) -> PendingCommand:
        """Send COMMAND_LONG now and track its ACK; :meth:`poll` retries it (confirmation 0, 1, 2, ...)."""
        if self.forbid_arming and int(command) in _ARMING_COMMANDS:
            raise LinkError(f"{command_name(command)} refused: this program never arms, takes off or disarms")
        pc = PendingCommand(
            command=int(command),
            params=tuple(float(x) for x in params),
            timeout_s=self.config.command_timeout_s if timeout_s is None else timeout_s,
            retries=self.config.command_retries if retries is None else retries,
        )
        pc.started_at = time.perf_counter()
        self._pending = [p for p in self._pending if p.command != pc.command]  # a newer one replaces it
        self._pending.append(pc)
        self._send_command(pc)
        return pc

    def command(
        self,
        command: int,
        *params: float,
        timeout_s: float | None = None,
        retries: int | None = None,
        on_tick: Callable[[Tick], None] | None = None,
    ) -> CommandResult:
        """Send a command and wait for its final ACK (or the retries to run out).

        ``on_tick`` is called for every tick that arrives meanwhile (to keep a setpoint stream alive).
        """
        pc = self.command_async(command, *params, timeout_s=timeout_s, retries=retries)
        while not pc.done:
            tick = self.poll(0.01)
            if tick is not None and on_tick is not None:
                on_tick(tick)
        assert pc.result is not None
        return pc.result

    # ---- convenience commands ----------------------------------------------------------------

    def set_message_interval_async(self, message: str, rate_hz: float) -> PendingCommand:
        msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{message}")
        interval_us = 1e6 / rate_hz if rate_hz > 0 else -1.0
        return self.command_async(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us, 0, 0, 0, 0, 0)

    #: EXTENDED_SYS_STATE carries only the landed state: the control rate would waste parsing time
    LANDED_STATE_MAX_HZ = 50.0

    TRUTH_MSG = "HIL_STATE_QUATERNION"

    @property
    def position_msg(self) -> str:
        return "ODOMETRY" if self.config.position_source == "odometry" else "LOCAL_POSITION_NED"

    #: a link too thin for the control rate (a radio): no IMU (the position is held between samples, which
    #: then come at the control rate anyway), the landed state at 5 Hz (``offboard.session.core._fit_link``)
    thin = False

    def stream_plan(self, rate_hz: float) -> dict[str, float]:
        """What the daemon asks for: attitude, position/velocity and IMU at the control rate, landed state
        at min(rate, 50 Hz), and (``truth``) HIL_STATE_QUATERNION at ``truth_rate_hz``, last. On a thin
        link (:attr:`thin`): no IMU, the landed state at min(rate, 5 Hz)."""
        if self.thin:
            plan = {"ATTITUDE_QUATERNION": rate_hz, self.position_msg: rate_hz,
                    "EXTENDED_SYS_STATE": min(rate_hz, 5.0)}
            if self.config.truth:
                plan[self.TRUTH_MSG] = min(self.config.truth_rate_hz, rate_hz)
            return plan
        plan = {"ATTITUDE_QUATERNION": rate_hz, self.position_msg: rate_hz, "HIGHRES_IMU": rate_hz,
                "EXTENDED_SYS_STATE": min(rate_hz, self.LANDED_STATE_MAX_HZ)}
        if self.config.truth:
            plan[self.TRUTH_MSG] = self.config.truth_rate_hz
        return plan

    def request_streams(
        self,
        rate_hz: float,
        messages: Iterable[str] | dict[str, float] | None = None,
        on_tick: Callable[[Tick], None] | None = None,
    ) -> dict[str, CommandResult]:
        """MAV_CMD_SET_MESSAGE_INTERVAL (param1 message id, param2 interval in us) for each telemetry
        message the daemon uses, one after the other (``messages``: names at ``rate_hz``, or a
        name -> rate mapping; default :meth:`stream_plan`)."""
        if messages is None:
            plan = self.stream_plan(rate_hz)
        elif isinstance(messages, dict):
            plan = dict(messages)
        else:
            plan = {name: rate_hz for name in messages}
        out = {}
        for name, hz in plan.items():
            msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            out[name] = self.command(
                mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz, 0, 0, 0, 0, 0, on_tick=on_tick
            )
        return out

    def set_mode_async(self, mode: PX4Mode) -> PendingCommand:
        """MAV_CMD_DO_SET_MODE: param1 = 1 (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), param2 main, param3 sub."""
        return self.command_async(
            mavlink.MAV_CMD_DO_SET_MODE,
            float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
            float(mode.main),
            float(mode.sub),
            0,
            0,
            0,
            0,
        )

    def arm_async(self, arm: bool = True, force: bool = False) -> PendingCommand:
        """MAV_CMD_COMPONENT_ARM_DISARM (param2 = 21196 forces; on PX4 it only forces a disarm)."""
        return self.command_async(
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
            1.0 if arm else 0.0,
            21196.0 if force else 0.0,
            0,
            0,
            0,
            0,
            0,
        )

    def arm(self, arm: bool = True, force: bool = False) -> CommandResult:
        """Blocking :meth:`arm_async` (polls the link while waiting for the ACK)."""
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0, 21196.0 if force else 0.0,
                            0, 0, 0, 0, 0)

    def cancel_commands(self) -> None:
        self._pending = []

    @property
    def pending_commands(self) -> list[PendingCommand]:
        return list(self._pending)


def parse_mode_name(name: str) -> PX4Mode:
    """``hold``/``loiter``, ``land``, ``offboard``, ``posctl``: PX4 modes by name (case-insensitive)."""
    table = {
        "hold": HOLD,
        "loiter": HOLD,
        "land": LAND,
        "offboard": OFFBOARD,
        "posctl": POSCTL,
        "position": POSCTL,
    }
    try:
        return table[name.strip().lower()]
    except KeyError:
        raise ValueError(f"unknown mode {name!r}; expected one of {sorted(table)}") from None


def heartbeat_age_s(status: VehicleStatus) -> float:
    return time.perf_counter() - status.heartbeat_rx
