"""PX4's mavlink streams (``src/modules/mavlink/mavlink_stream.cpp``, ``streams/*.hpp``, the stream lists of
``Mavlink::configure_streams_to_default`` in ``mavlink_main.cpp``, and ``set_message_interval`` /
``request_message`` of ``mavlink_receiver.cpp``): the stream scheduler and the message builders, one set per
MAVLink instance (link).

Default rates of the onboard link (``mavlink start -m onboard``), Hz: HEARTBEAT 1, SYS_STATUS 5,
EXTENDED_SYS_STATE 5, BATTERY_STATUS 0.5, TIMESYNC 10, ALTITUDE 10, ATTITUDE_TARGET 10,
GLOBAL_POSITION_INT 50, ODOMETRY 30, LOCAL_POSITION_NED 30, ATTITUDE 100, HIGHRES_IMU 50,
ATTITUDE_QUATERNION 50, CURRENT_MODE 0.5, HOME_POSITION off (sent on arming and on request). PX4 v1.15.2
SITL delivered 98 / 49.5 / 49 / 49 / 29.5 / 29.5 / 10 / 5 / 5 / 1 Hz of ATTITUDE / HIGHRES_IMU /
ATTITUDE_QUATERNION / GLOBAL_POSITION_INT / LOCAL_POSITION_NED / ODOMETRY / ATTITUDE_TARGET /
EXTENDED_SYS_STATE / SYS_STATUS / HEARTBEAT: the nominal rates less its scheduler's jitter, which the
emulator does not model.

The GCS link (``mavlink start -u 18570 -r 4000000`` in SITL's ``px4-rc.mavlink``: MAVLINK_MODE_NORMAL) has
the normal mode's rates, Hz: HEARTBEAT 1, SYS_STATUS 1, EXTENDED_SYS_STATE 1, BATTERY_STATUS 0.5, ALTITUDE 1,
ATTITUDE 15, ATTITUDE_QUATERNION 10, ATTITUDE_TARGET 2, GLOBAL_POSITION_INT 5, LOCAL_POSITION_NED 1,
HOME_POSITION 0.5, CURRENT_MODE 0.5 (TIMESYNC, HIGHRES_IMU and ODOMETRY off); SITL's start script then sets
ATTITUDE, ATTITUDE_QUATERNION, ATTITUDE_TARGET, GLOBAL_POSITION_INT and LOCAL_POSITION_NED to 50 Hz
(``mavlink stream -r 50 -s ... -u 18570``; :data:`SITL_GCS_STREAM_RATES`), which the emulator applies by
default as PX4 SITL does.

Scheduling (``MavlinkStream::update``): a stream is due one interval after its last send. A stream tied
to a uORB topic (:attr:`Stream.topic`: vehicle_attitude for ATTITUDE and ATTITUDE_QUATERNION,
vehicle_local_position for LOCAL_POSITION_NED and ALTITUDE, vehicle_global_position, vehicle_odometry,
sensor_combined for HIGHRES_IMU) sends only a sample it has not sent yet (``Subscription::update``): when
due before its topic updated, it waits for the update and sends then. So no stream is faster than its
topic, and none is sent before the estimator publishes (:mod:`plant_emulator.estimator`). The message
carries the topic's sample and its timestamp (time_boot_ms / time_usec of the publication). Streams are
sent at multiples of ``min(control period, fastest stream interval)``, the emulated mavlink loop; the
mean rate is exact. A stream whose ``send()`` has nothing new (ATTITUDE_TARGET, CURRENT_MODE) tries again
at the next loop.

Content as PX4 v1.15.2 sends it:

* HEARTBEAT (``streams/HEARTBEAT.hpp``): base_mode from vehicle_control_mode (MANUAL_INPUT for manual
  modes, STABILIZE for attitude control, AUTO | STABILIZE | GUIDED for auto modes; OFFBOARD with rate
  setpoints has none), custom_mode of the reported nav state; system_status armed: CRITICAL during a
  failsafe else ACTIVE; disarmed: STANDBY when the pre-flight checks pass else UNINIT; TERMINATION:
  FLIGHT_TERMINATION.
* CURRENT_MODE (id 436, the development dialect PX4 builds with; ``streams/CURRENT_MODE.hpp``): custom_mode of
  the nav state, intended_custom_mode of the user's intention (they differ during a failsafe),
  standard_mode; sent when vehicle_status was published (at 2 Hz and on each change).
* SYS_STATUS (``streams/SYS_STATUS.hpp`` from commander's health report): PREARM_CHECK health while the
  current mode can arm; RC_RECEIVER (a MAVLink joystick counts as the remote control) enabled always,
  present and healthy while manual control is present (``rcAndDataLinkCheck``, ``modeCheck``).
* ATTITUDE_TARGET (``streams/ATTITUDE_TARGET.hpp``): sent when vehicle_attitude_setpoint was published since
  the last send: q = its q_d, thrust = |thrust_body|, time_boot_ms = its timestamp, the body rates of the
  latest vehicle_rates_setpoint, type_mask 0. When vehicle_attitude_setpoint has not been published for
  500 ms (OFFBOARD with rate setpoints: nothing publishes it), it is sent when vehicle_rates_setpoint was
  published, still with the last attitude setpoint's q, thrust and time: the rates are current, the thrust
  is not; in the first 500 ms nothing is sent.

SET_MESSAGE_INTERVAL: HEARTBEAT cannot be changed, unknown ids fail, < 0 disables, 0 restores the
default, > 0 sets the interval (at most the physics rate); param3 > 0 sets the link's data rate (B/s), PX4's
quirk. REQUEST_MESSAGE sends a stream's message once (DENIED while its topic has never been published) and
AUTOPILOT_VERSION.

The data-rate budget (``Mavlink::update_rate_mult``, ``MavlinkStream::update``): a link has a data rate
(PX4's ``_datarate``: ``mavlink start -r``, MAV_x_RATE; 0 there means baud / 20 on a serial port; SITL's UDP
links have -r 4000000, which the emulator takes as unlimited). When the configured streams would need more,
every stream but the const-rate ones (HEARTBEAT) is slowed by one factor::

    rate_mult = (data_rate - const streams' B/s) / (other streams' B/s), within [0.05, 1]

with each stream's B/s its size (PX4's ``get_size()``, the full payload + 12 bytes: :data:`PX4_STREAM_SIZES`)
over its configured interval; a stream then runs at ``interval / rate_mult``. PX4 counts every configured
stream whose topic is advertised, also those the emulator does not build: on the onboard link those of PX4
v1.15.2 SITL SIH (:data:`ONBOARD_UNEMULATED_BUDGET`, STATUSTEXT's 20 Hz of 66 B among them) are counted at
their default rates and never sent. PX4's other factor, from TX errors or RADIO_STATUS, is not emulated.
Measured on SITL's 14280 link (-r 4000, onboard): 0.1452 by default (ATTITUDE 14.5 of 100 Hz); ATTITUDE_QUATERNION,
LOCAL_POSITION_NED and HIGHRES_IMU at 250 Hz: 0.0627; with the data rate 2880 B/s (57600 baud / 20) and those
at 250 Hz: 0.05, the floor (12.5 Hz each, 3.3 kB/s on the wire); the formula over ``mavlink status streams``
gives the same four factors.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from .commander import NAV_INFO, Commander, NavState
from .commander_mode_util import base_mode_flags, custom_mode_of, standard_mode
from .estimator import Ekf2
from .land_detector import LandDetector
from .mathlib import euler, qrot_inv
from .mavlink_main import ACCEPTED, DENIED, NAN, MavlinkOutput, mavlink
from .mavlink_parameters import ParamStore
from .mc_att_control import RateSetpointOutput
from .uorb import Sample, Topic

__all__ = ["MSG_CURRENT_MODE", "NORMAL_STREAM_RATES", "ONBOARD_STREAM_RATES", "ONBOARD_UNEMULATED_BUDGET",
           "PX4_STREAM_SIZES", "SITL_GCS_STREAM_RATES", "MavlinkStreams", "Stream", "rate_mult"]

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import development as _development  # noqa: E402

#: CURRENT_MODE (development.xml, id 436): not in pymavlink's common dialect
_CURRENT_MODE_CLS = _development.MAVLink_current_mode_message
MSG_CURRENT_MODE = int(_CURRENT_MODE_CLS.id)

#: default rates (Hz) of ``mavlink start -m onboard`` (configure_streams_to_default, MAVLINK_MODE_ONBOARD),
#: the streams the emulator builds; 0: available but off
ONBOARD_STREAM_RATES: dict[str, float] = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "EXTENDED_SYS_STATE": 5.0, "BATTERY_STATUS": 0.5, "TIMESYNC": 10.0,
    "ALTITUDE": 10.0, "ATTITUDE_TARGET": 10.0, "GLOBAL_POSITION_INT": 50.0, "ODOMETRY": 30.0,
    "LOCAL_POSITION_NED": 30.0, "ATTITUDE": 100.0, "HIGHRES_IMU": 50.0, "HOME_POSITION": 0.0, "CURRENT_MODE": 0.5,
    "ATTITUDE_QUATERNION": 50.0}
#: default rates (Hz) of MAVLINK_MODE_NORMAL (a GCS link)
NORMAL_STREAM_RATES: dict[str, float] = {
    "HEARTBEAT": 1.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "BATTERY_STATUS": 0.5, "TIMESYNC": 0.0,
    "ALTITUDE": 1.0, "ATTITUDE_TARGET": 2.0, "GLOBAL_POSITION_INT": 5.0, "ODOMETRY": 0.0, "LOCAL_POSITION_NED": 1.0,
    "ATTITUDE": 15.0, "HIGHRES_IMU": 0.0, "HOME_POSITION": 0.5, "CURRENT_MODE": 0.5, "ATTITUDE_QUATERNION": 10.0}
#: what PX4 SITL's ``init.d-posix/px4-rc.mavlink`` sets on its GCS link after starting it (``mavlink stream -r 50
#: -s NAME -u 18570``; POSITION_TARGET_LOCAL_NED, SERVO_OUTPUT_RAW_0, RC_CHANNELS, OPTICAL_FLOW_RAD are not emulated)
SITL_GCS_STREAM_RATES: dict[str, float] = {
    "LOCAL_POSITION_NED": 50.0, "GLOBAL_POSITION_INT": 50.0, "ATTITUDE": 50.0, "ATTITUDE_QUATERNION": 50.0,
    "ATTITUDE_TARGET": 50.0}

#: PX4's ``get_size()`` of the emulated streams (payload length of PX4's MAVLink headers + 12 bytes), as PX4
#: v1.15.2 SITL SIH's ``mavlink status streams`` printed them (TIMESYNC has PX4's 18-byte payload, 2 more than
#: pymavlink's)
PX4_STREAM_SIZES: dict[str, int] = {
    "HEARTBEAT": 21, "SYS_STATUS": 55, "EXTENDED_SYS_STATE": 14, "BATTERY_STATUS": 66, "TIMESYNC": 30,
    "ALTITUDE": 44, "ATTITUDE_TARGET": 49, "CURRENT_MODE": 21, "GLOBAL_POSITION_INT": 40, "ODOMETRY": 245,
    "LOCAL_POSITION_NED": 40, "ATTITUDE": 40, "HIGHRES_IMU": 75, "HOME_POSITION": 72, "ATTITUDE_QUATERNION": 60}
#: streams of ``const_rate()`` (never slowed by the budget): HEARTBEAT (and PING, ADSB_VEHICLE, CAMERA_TRIGGER, ...)
CONST_RATE_STREAMS = frozenset({"HEARTBEAT"})
#: the onboard mode's streams the emulator does not build but PX4 v1.15.2 SITL SIH counts in its data-rate budget:
#: (name, default Hz, size B, const rate), every one configured by configure_streams_to_default with a topic
#: advertised there (``mavlink status streams`` on SITL's 14280 link); the budget counts them, nothing sends them
ONBOARD_UNEMULATED_BUDGET: tuple[tuple[str, float, int, bool], ...] = (
    ("STATUSTEXT", 20.0, 66, False), ("DISTANCE_SENSOR", 10.0, 51, False), ("ESTIMATOR_STATUS", 1.0, 54, False),
    ("GPS_GLOBAL_ORIGIN", 1.0, 32, False), ("OPEN_DRONE_ID_LOCATION", 1.0, 71, False),
    ("OPEN_DRONE_ID_SYSTEM", 1.0, 66, False), ("PING", 1.0, 26, True), ("POSITION_TARGET_GLOBAL_INT", 10.0, 63, False),
    ("POSITION_TARGET_LOCAL_NED", 10.0, 63, False), ("SCALED_PRESSURE", 1.0, 28, False),
    ("SERVO_OUTPUT_RAW_0", 10.0, 49, False), ("SYSTEM_TIME", 1.0, 24, False),
    ("TIME_ESTIMATE_TO_TARGET", 1.0, 32, False), ("VFR_HUD", 10.0, 32, False),
    ("VIBRATION", 0.5, 44, False), ("LINK_NODE_STATUS", 1.0, 48, False))
#: the least rate multiplier (Mavlink::update_rate_mult: "so that something is always sent")
MIN_RATE_MULT = 0.05


def rate_mult(data_rate_bytes_s: float | None, streams: list[tuple[float, int, bool]]) -> float:
    """``Mavlink::update_rate_mult`` for a link without flow control: the factor every non-const stream's rate
    is multiplied by, from the link's data rate (B/s; None: unlimited) and the configured streams as (interval
    s, size B, const rate). ``(data_rate - const streams' B/s) / other streams' B/s``, within [0.05, 1]."""
    if data_rate_bytes_s is None:
        return 1.0
    rate = const = 0.0
    for iv, size, is_const in streams:
        if iv > 0.0 and size > 0:
            if is_const:
                const += size / iv
            else:
                rate += size / iv
    if rate <= 0.0:
        return 1.0
    return min(1.0, max(MIN_RATE_MULT, (float(data_rate_bytes_s) - const) / rate))


@dataclass
class Stream:
    """One stream: its message, default rate, builder ``build(t, sample)`` (the topic's sample, None
    for a stream without topic), interval (s; 0 = disabled), next due time, and the topic it is tied
    to with the generation of the sample it sent last."""

    name: str
    msgid: int
    default_hz: float
    build: Callable[[float, Any], bytes | None]
    topic: Topic | None = None
    interval: float = 0.0
    next_due: float = 0.0
    sent_generation: int = 0
    #: ``send()`` may have nothing to send: then it tries again at the next loop (the interval not spent)
    retry: bool = False
    #: PX4's ``get_size()``: the message's full payload + MAVLINK_NUM_NON_PAYLOAD_BYTES (12), what the link's
    #: data-rate budget counts per message
    size: int = 0
    #: ``const_rate()``: not slowed by the data-rate budget (HEARTBEAT)
    const: bool = False
    #: the interval in effect: ``interval / rate_mult`` (``interval`` for a const-rate stream; 0 = disabled)
    eff: float = 0.0


def _requested_interval(interval_us: float, default_s: float, min_s: float = 0.0) -> float:
    """SET_MESSAGE_INTERVAL's param2 (us) as a stream's interval in s (0: off): < 0 off, 0 (or NaN) the default,
    > 0 that interval, not below ``min_s``."""
    if interval_us < -0.00001:
        return 0.0
    if interval_us > 0.00001:
        return max(interval_us * 1e-6, min_s)
    return default_s


class MavlinkStreams:
    """The streams of one MAVLink instance (see the module docstring).

    ``rates``: the default stream rates (Hz) by name (:data:`ONBOARD_STREAM_RATES` when None);
    ``on_heartbeat``: ``f(t, nav_state, custom_mode, base_mode, system_status)`` for each HEARTBEAT built
    (the recorder)."""

    def __init__(self, out: MavlinkOutput, params: ParamStore, commander: Commander, land: LandDetector,
                 output: RateSetpointOutput, ekf: Ekf2, now: Callable[[], float], *, loop_dt: float,
                 max_stream_hz: float, ground_z: float, local_z_offset_m: float, origin: tuple[float, float, float],
                 flight_sw_version: tuple[int, int, int], rates: Mapping[str, float] | None = None,
                 on_heartbeat: Callable[[float, int, int, int, int], None] | None = None,
                 data_rate_bytes_s: float | None = None,
                 budget_extra: tuple[tuple[str, float, int, bool], ...] = ()) -> None:
        self.out = out
        self.mav = out.mav
        self.enc = out.enc
        self.params = params
        self.commander = commander
        self.land = land
        self.output = output
        self.ekf = ekf
        self.now = now
        self.dt_ctrl = loop_dt
        self.max_stream_hz = float(max_stream_hz)
        self.ground_z = ground_z
        self.local_z_offset_m = local_z_offset_m
        self.origin_lat_deg, self.origin_lon_deg, self.origin_alt_m = origin
        self.flight_sw_version = flight_sw_version
        self.suppressed: Callable[[str, float], bool] | None = None
        self.on_heartbeat = on_heartbeat
        self.default_rates = dict(ONBOARD_STREAM_RATES if rates is None else rates)
        # the ATTITUDE_TARGET stream's subscriptions and CURRENT_MODE's vehicle_status subscription
        self._at_att_gen = 0
        self._at_rates_gen = 0
        self._at_last_att_t = 0.0
        self._cm_status_gen = 0
        #: the link's data rate, B/s (PX4's _datarate: MAV_x_RATE, baud / 20 on serial when 0); None: unlimited
        self.data_rate_bytes_s: float | None = None if data_rate_bytes_s is None else float(data_rate_bytes_s)
        #: PX4's streams the emulator does not build, counted in the budget at their default rates
        self.budget_extra = tuple(budget_extra)
        #: Mavlink::_rate_mult: every non-const stream runs at interval / rate_mult
        self.rate_mult = 1.0
        self._build_streams()
        self.next_stream_t = 0.0
        self._loop_dt = self.dt_ctrl
        self._recompute_next_stream()

    def _build_streams(self) -> None:
        S = Stream
        M = mavlink
        e = self.ekf
        att, lpos, gpos, odom, imu = (e.vehicle_attitude, e.vehicle_local_position, e.vehicle_global_position,
                                      e.vehicle_odometry, e.sensor_combined)
        r = self.default_rates
        streams = [
            S("HEARTBEAT", M.MAVLINK_MSG_ID_HEARTBEAT, r["HEARTBEAT"], self._b_heartbeat),
            S("SYS_STATUS", M.MAVLINK_MSG_ID_SYS_STATUS, r["SYS_STATUS"], self._b_sys_status),
            S("EXTENDED_SYS_STATE", M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, r["EXTENDED_SYS_STATE"],
              self._b_extended_sys_state),
            S("BATTERY_STATUS", M.MAVLINK_MSG_ID_BATTERY_STATUS, r["BATTERY_STATUS"], self._b_battery_status),
            S("TIMESYNC", M.MAVLINK_MSG_ID_TIMESYNC, r["TIMESYNC"], self._b_timesync),
            S("ALTITUDE", M.MAVLINK_MSG_ID_ALTITUDE, r["ALTITUDE"], self._b_altitude, lpos),
            S("ATTITUDE_TARGET", M.MAVLINK_MSG_ID_ATTITUDE_TARGET, r["ATTITUDE_TARGET"], self._b_attitude_target,
              retry=True),
            S("CURRENT_MODE", MSG_CURRENT_MODE, r["CURRENT_MODE"], self._b_current_mode, retry=True),
            S("GLOBAL_POSITION_INT", M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, r["GLOBAL_POSITION_INT"],
              self._b_global_position_int, gpos),
            S("ODOMETRY", M.MAVLINK_MSG_ID_ODOMETRY, r["ODOMETRY"], self._b_odometry, odom),
            S("LOCAL_POSITION_NED", M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, r["LOCAL_POSITION_NED"],
              self._b_local_position_ned, lpos),
            S("ATTITUDE", M.MAVLINK_MSG_ID_ATTITUDE, r["ATTITUDE"], self._b_attitude, att),
            S("HIGHRES_IMU", M.MAVLINK_MSG_ID_HIGHRES_IMU, r["HIGHRES_IMU"], self._b_highres_imu, imu),
            S("HOME_POSITION", M.MAVLINK_MSG_ID_HOME_POSITION, r["HOME_POSITION"], self._b_home_position),
            # last: the lockstep sync message closes its instant
            S("ATTITUDE_QUATERNION", M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, r["ATTITUDE_QUATERNION"],
              self._b_attitude_quaternion, att),
        ]
        for s in streams:
            s.interval = 1.0 / s.default_hz if s.default_hz > 0 else 0.0
            s.next_due = 0.0
            s.size = PX4_STREAM_SIZES.get(s.name, 0)
            s.const = s.name in CONST_RATE_STREAMS
        self.streams = streams
        self.by_id = {s.msgid: s for s in streams}
        self._aq_stream = self.by_id[mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION]
        #: the unemulated streams' configured intervals (s; 0: off), by message id: SET_MESSAGE_INTERVAL changes
        #: them as it does any of PX4's configured streams, and so the budget (PX4 sends them, the emulator not)
        #: (a stream without a message id in pymavlink's dialect keeps its default: nobody can ask for it)
        self._extra_intervals: dict[int | str, tuple[float, float, int, bool]] = {}
        for name, hz, size, const in self.budget_extra:
            if hz > 0:
                key = getattr(mavlink, f"MAVLINK_MSG_ID_{name.removesuffix('_0')}", name)
                self._extra_intervals[key] = (1.0 / hz, 1.0 / hz, size, const)
        self._rebuild_extra_budget()
        self._update_rate_mult()

    # ---------------------------------------------------------------------------------------------
    # The data-rate budget (Mavlink::update_rate_mult, MavlinkStream::update)
    # ---------------------------------------------------------------------------------------------
    def _rebuild_extra_budget(self) -> None:
        self._extra_budget = [(iv, size, const) for iv, _d, size, const in self._extra_intervals.values() if iv > 0]

    def _update_rate_mult(self) -> None:
        """The rate multiplier from the configured intervals and sizes (PX4 recomputes it every loop; here on
        every change of an interval or of the data rate, the only inputs), and each stream's interval in effect."""
        m = 1.0
        if self.data_rate_bytes_s is not None:
            m = rate_mult(self.data_rate_bytes_s,
                          [(s.interval, s.size, s.const) for s in self.streams] + self._extra_budget)
        self.rate_mult = m
        for s in self.streams:
            s.eff = s.interval if (s.const or s.interval <= 0.0) else s.interval / m

    def set_data_rate(self, bytes_s: float | None) -> None:
        """Mavlink::set_data_rate (B/s; None: unlimited): the budget changes at once."""
        self.data_rate_bytes_s = None if bytes_s is None else float(bytes_s)
        self._update_rate_mult()
        self._recompute_next_stream()

    def budget_bytes_s(self) -> float:
        """The bytes per second the configured streams (and the unemulated ones of the budget) would need at their
        intervals in effect."""
        need = sum(s.size / s.eff for s in self.streams if s.eff > 0.0)
        for iv, size, const in self._extra_budget:
            need += size / (iv if const else iv / self.rate_mult)
        return need

    # ---------------------------------------------------------------------------------------------
    # Scheduler
    # ---------------------------------------------------------------------------------------------
    @property
    def aq_interval(self) -> float:
        """ATTITUDE_QUATERNION's interval in effect (s; 0 = disabled): the lockstep sync period."""
        return self._aq_stream.eff

    def _recompute_next_stream(self) -> None:
        """Next stream emission time, on the grid of the emulated MAVLink loop: streams are sent at
        multiples of ``min(control period, fastest stream interval)`` (PX4's mavlink thread also
        quantizes the streams to its loop; the mean rate is exact). A stream whose topic has no new
        sample is next eligible at the topic's next publication."""
        nt = math.inf
        fastest = self.dt_ctrl
        next_pub = self.ekf.next_publication
        for s in self.streams:
            iv = s.eff
            if iv > 0:
                due = s.next_due
                tp = s.topic
                if tp is not None and tp.generation == s.sent_generation:
                    due = max(due, next_pub(tp))
                if due < nt:
                    nt = due
                if iv < fastest:
                    fastest = iv
        self._loop_dt = fastest
        if nt != math.inf:
            nt = math.ceil(nt / fastest - 1e-6) * fastest
        self.next_stream_t = nt

    def stream_interval(self, name_or_id: str | int) -> float:
        """Current interval (s) of a stream by name or message id (0 = disabled)."""
        for s in self.streams:
            if s.name == name_or_id or s.msgid == name_or_id:
                return s.interval
        raise KeyError(name_or_id)

    def set_stream_rate(self, name_or_id: str | int, hz: float) -> None:
        """Set a stream's rate directly (Hz; 0 disables; capped at max_stream_hz)."""
        for s in self.streams:
            if s.name == name_or_id or s.msgid == name_or_id:
                hz = min(float(hz), self.max_stream_hz)
                s.interval = 1.0 / hz if hz > 0 else 0.0
                s.next_due = self.now()
                self._update_rate_mult()
                self._recompute_next_stream()
                return
        raise KeyError(name_or_id)

    def set_message_interval(self, msgid: int, interval_us: float, data_rate: int = 0) -> bool:
        """PX4's set_message_interval: HEARTBEAT cannot be changed, unknown ids fail, < 0 disables,
        0 (or NaN) restores the default, > 0 sets the interval (capped at the physics rate). A ``data_rate``
        (param3, an int) > 0 becomes the link's data rate in B/s first, as PX4 does (unknown ids too)."""
        if msgid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return False
        if data_rate > 0:
            self.set_data_rate(float(data_rate))
        s = self.by_id.get(msgid)
        if s is None:
            extra = self._extra_intervals.get(msgid)
            if extra is None:
                return False
            _iv, default, size, const = extra  # a stream PX4 has and the emulator only counts: its budget changes
            self._extra_intervals[msgid] = (_requested_interval(interval_us, default), default, size, const)
            self._rebuild_extra_budget()
        else:
            default = 1.0 / s.default_hz if s.default_hz > 0 else 0.0
            s.interval = _requested_interval(interval_us, default, 1.0 / self.max_stream_hz)
            s.next_due = self.now()
        self._update_rate_mult()
        self._recompute_next_stream()
        return True

    def message_interval_us(self, msgid: int) -> int:
        """GET_MESSAGE_INTERVAL's answer: the interval in us, -1 if the stream is off or unknown."""
        st = self.by_id.get(msgid)
        return -1 if st is None or st.interval <= 0 else int(round(st.interval * 1e6))

    def request_message(self, msgid: int, t: float) -> int:
        """MAV_CMD_REQUEST_MESSAGE: send the message once now (ACCEPTED) or DENIED if unavailable."""
        if msgid == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self.out.send(self._autopilot_version())
            return ACCEPTED
        s = self.by_id.get(msgid)
        if s is None:
            return DENIED
        if s.topic is not None and s.topic.generation == 0:
            return DENIED  # not published yet (estimator starting)
        if msgid == mavlink.MAVLINK_MSG_ID_HOME_POSITION and self.commander.home is None:
            return DENIED
        data = s.build(t, None if s.topic is None else s.topic.sample)
        if data is None:
            return DENIED
        self.out.outbox.append((s.msgid, data))
        return ACCEPTED

    def emit(self, t: float, out: list[tuple[int, bytes]]) -> None:
        """Append the streams due at t to out."""
        supp = self.suppressed
        te = t + 1e-6 * self._loop_dt
        for s in self.streams:
            iv = s.eff
            if iv <= 0.0 or te < s.next_due:
                continue
            tp = s.topic
            if tp is not None:
                gen = tp.generation
                if gen == s.sent_generation:
                    continue  # due, but no new sample: wait for the topic's update
                s.sent_generation = gen
            nd = s.next_due + iv
            prev_due = s.next_due
            s.next_due = nd if nd > te else t + iv
            if supp is not None and supp(s.name, t):
                continue
            data = s.build(t, None if tp is None else tp.sample)
            if data is not None:
                out.append((s.msgid, data))
            elif s.retry:  # nothing new: try again at the next loop
                s.next_due = max(prev_due, t + self._loop_dt)
        self._recompute_next_stream()

    # ---------------------------------------------------------------------------------------------
    # Builders
    # ---------------------------------------------------------------------------------------------
    def _pack(self, msg: Any) -> bytes:
        return self.enc.pack(msg)

    def _b_heartbeat(self, t: float, m: Sample | None) -> bytes:
        cmd = self.commander
        nav = cmd.nav_state
        main, sub, _, _ = NAV_INFO.get(nav, (0, 0, 0, ""))
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | base_mode_flags(nav, cmd.offboard_kind)
        if cmd.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            state = mavlink.MAV_STATE_CRITICAL if cmd.failsafe else mavlink.MAV_STATE_ACTIVE
        elif cmd.prearm_ok(t):
            state = mavlink.MAV_STATE_STANDBY
        else:
            state = mavlink.MAV_STATE_UNINIT
        if nav == NavState.TERMINATION:
            state = mavlink.MAV_STATE_FLIGHT_TERMINATION
        mav_type = int(self.params.get("MAV_TYPE", 2)) & 0xFF
        custom = (main << 16) | (sub << 24)
        if self.on_heartbeat is not None:
            self.on_heartbeat(t, nav, custom, base, state)
        return self.enc.fast(mavlink.MAVLink_heartbeat_message, custom, mav_type, mavlink.MAV_AUTOPILOT_PX4, base,
                             state, 3)

    def _b_current_mode(self, t: float, m: Sample | None) -> bytes | None:
        """CURRENT_MODE: sent when vehicle_status was published since the last send."""
        cmd = self.commander
        gen = cmd.status_generation
        if gen == self._cm_status_gen:
            return None
        self._cm_status_gen = gen
        nav = cmd.nav_state
        return self.enc.fast(_CURRENT_MODE_CLS, custom_mode_of(nav), custom_mode_of(cmd.user_nav),
                             standard_mode(nav))

    _SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
                | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                | mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_LOGGING | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
                | mavlink.MAV_SYS_STATUS_PREARM_CHECK)

    _RC = mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER

    def _b_sys_status(self, t: float, m: Sample | None) -> bytes:
        cmd = self.commander
        present = enabled = self._SENSORS | self._RC
        health = self._SENSORS
        if not self.ekf.position_valid(t):
            health &= ~(mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_GPS
                        | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
        elif not (cmd.prearm_ok(t) if not cmd.armed else cmd.can_run(cmd.nav_state, t)):
            health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
        if cmd.manual_control_present(t):
            health |= self._RC
        else:
            present &= ~self._RC  # enabled stays: "required, but missing"
        return self._pack(self.mav.sys_status_encode(present, enabled, health, 150, 16200, -1, 100,
                                                     0, 0, 0, 0, 0, 0))

    def _b_extended_sys_state(self, t: float, m: Sample | None) -> bytes:
        return self._pack(self.mav.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED,
                                                             self.land.landed_state))

    def _b_battery_status(self, t: float, m: Sample | None) -> bytes:
        cells = [4050, 4050, 4050, 4050, 65535, 65535, 65535, 65535, 65535, 65535]
        return self._pack(self.mav.battery_status_encode(0, mavlink.MAV_BATTERY_FUNCTION_ALL,
                                                         mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells, -1, -1, -1, 100))

    def _b_timesync(self, t: float, m: Sample | None) -> bytes:
        return self.enc.fast(mavlink.MAVLink_timesync_message, 0, int(round(t * 1e9)))

    def _local_z(self, z: float) -> float:
        return z + self.local_z_offset_m

    def _b_altitude(self, t: float, m: Sample) -> bytes:
        z = m.pos[2]
        amsl = self.origin_alt_m - z
        home = self.commander.home
        rel = (home[2] - z) if home is not None else -self._local_z(z)
        return self.enc.fast(mavlink.MAVLink_altitude_message, int(m.t * 1e6), amsl, amsl, -self._local_z(z), rel,
                             NAN, NAN)

    def _b_attitude_target(self, t: float, m: Sample | None) -> bytes | None:
        """ATTITUDE_TARGET as streams/ATTITUDE_TARGET.hpp (module docstring)."""
        o = self.output
        att, rates = o.att_sp, o.rates_sp
        if att.generation != self._at_att_gen:
            self._at_att_gen = att.generation
            self._at_last_att_t = att.msg.t if att.msg is not None else 0.0
        elif t - self._at_last_att_t <= 0.5 or rates.generation == self._at_rates_gen:
            return None
        self._at_rates_gen = rates.generation
        a = att.msg
        q, thrust, t_ms = (a.q_d, a.thrust, int(a.t * 1000)) if a is not None else ((0.0, 0.0, 0.0, 0.0), 0.0, 0)
        r = rates.msg.rates if rates.msg is not None else (0.0, 0.0, 0.0)
        return self.enc.fast(mavlink.MAVLink_attitude_target_message, t_ms & 0xFFFFFFFF, q[0], q[1], q[2], q[3],
                             r[0], r[1], r[2], thrust, 0)

    def _latlon(self, x: float, y: float) -> tuple[int, int]:
        lat0 = self.origin_lat_deg
        lat = lat0 + math.degrees(x / 6371000.0)
        lon = self.origin_lon_deg + math.degrees(y / (6371000.0 * math.cos(math.radians(lat0))))
        return _i32(lat * 1e7), _i32(lon * 1e7)

    def _b_global_position_int(self, t: float, m: Sample) -> bytes:
        x, y, z = m.pos
        lat, lon = self._latlon(x, y)
        alt_mm = _i32((self.origin_alt_m - z) * 1000)
        home = self.commander.home
        home_z = home[2] if home is not None else self.ground_z
        rel_mm = _i32((home_z - z) * 1000)
        yaw = euler(m.q)[2]
        hdg = int(round(math.degrees(yaw) % 360.0 * 100)) % 36000
        vx, vy, vz = (max(-32768, min(32767, int(round(c * 100)))) for c in m.vel)
        return self.enc.fast(mavlink.MAVLink_global_position_int_message, int(m.t * 1000) & 0xFFFFFFFF, lat, lon,
                             alt_mm, rel_mm, vx, vy, vz, hdg)

    _NAN21 = [NAN] * 21

    def _b_odometry(self, t: float, m: Sample) -> bytes:
        x, y, z = m.pos
        vb = qrot_inv(m.q, m.vel)  # PX4 sends the velocity in the body frame (child_frame_id BODY_FRD)
        w = m.rates
        q = m.q
        return self.enc.fast(mavlink.MAVLink_odometry_message, int(m.t * 1e6), x, y, self._local_z(z), q[0], q[1], q[2],
                             q[3], vb[0], vb[1], vb[2], w[0], w[1], w[2], *self._NAN21, *self._NAN21,
                             mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD, 0,
                             mavlink.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)

    def _b_local_position_ned(self, t: float, m: Sample) -> bytes:
        x, y, z = m.pos
        vx, vy, vz = m.vel
        return self.enc.fast(mavlink.MAVLink_local_position_ned_message, int(m.t * 1000) & 0xFFFFFFFF, x, y,
                             self._local_z(z), vx, vy, vz)

    def _b_attitude(self, t: float, m: Sample) -> bytes:
        roll, pitch, yaw = euler(m.q)
        w = m.rates
        return self.enc.fast(mavlink.MAVLink_attitude_message, int(m.t * 1000) & 0xFFFFFFFF, roll, pitch, yaw, w[0],
                             w[1], w[2])

    _MAG_NED = (0.216, 0.0096, 0.428)  # Gauss, roughly Zurich (SITL's origin)
    _IMU_FIELDS = 0b1_1011_1111_1111  # acc, gyro, mag, abs pressure, pressure alt, temperature

    def _b_highres_imu(self, t: float, m: Sample) -> bytes:
        f = m.f_body
        w = m.rates
        mag = qrot_inv(m.q, self._MAG_NED)
        alt = self.origin_alt_m - m.pos[2]
        press = 1013.25 * max(0.0, 1.0 - 2.25577e-5 * alt) ** 5.25588  # real even 44 km up or beyond
        return self.enc.fast(mavlink.MAVLink_highres_imu_message, int(m.t * 1e6), f[0], f[1], f[2], w[0], w[1], w[2],
                             mag[0], mag[1], mag[2], press, 0.0, alt, 25.0, self._IMU_FIELDS, 0)

    def _b_home_position(self, t: float, m: Sample | None) -> bytes | None:
        home = self.commander.home
        if home is None:
            return None
        x, y, z = home
        lat, lon = self._latlon(x, y)
        alt_mm = _i32((self.origin_alt_m - z) * 1000)
        hy = self.commander.home_yaw
        q = [math.cos(hy / 2), 0.0, 0.0, math.sin(hy / 2)]
        return self._pack(self.mav.home_position_encode(lat, lon, alt_mm, x, y, self._local_z(z), q, 0.0, 0.0, 0.0,
                                                        int(t * 1e6)))

    def send_home(self, t: float) -> None:
        """Send HOME_POSITION now on this link (commander sets home on arming)."""
        data = self._b_home_position(t, None)
        if data is not None:
            self.out.outbox.append((mavlink.MAVLINK_MSG_ID_HOME_POSITION, data))

    def _b_attitude_quaternion(self, t: float, m: Sample) -> bytes:
        q = m.q
        w = m.rates
        return self.enc.fast(mavlink.MAVLink_attitude_quaternion_message, int(m.t * 1000) & 0xFFFFFFFF, q[0], q[1],
                             q[2], q[3], w[0], w[1], w[2], 0.0, 0.0, 0.0, 0.0)

    def _autopilot_version(self) -> Any:
        M = mavlink
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
        ma, mi, pa = self.flight_sw_version
        sw = (ma << 24) | (mi << 16) | (pa << 8) | 255  # FIRMWARE_VERSION_TYPE_OFFICIAL
        uid = 0x4E4D455F58345850  # "PX4_EMN"
        return self.mav.autopilot_version_encode(caps, sw, 0, 0, 0, bytes(8), bytes(8), bytes(8), 0x26AC, 0x11, uid,
                                                 bytes(18))


def _i32(v: float) -> int:
    """A scaled value as an int32 field: rounded, clamped to the field's range (a vehicle flown off the map
    by absurd setpoints must not break the stream), 0 when not finite."""
    if not math.isfinite(v):
        return 0
    return max(-2147483648, min(2147483647, int(round(v))))
