"""PX4's mavlink streams (``src/modules/mavlink/mavlink_stream.cpp``, ``streams/*.hpp``, the onboard
mode's stream list in ``mavlink_main.cpp``, and ``set_message_interval`` / ``request_message`` of
``mavlink_receiver.cpp``): the stream scheduler and the message builders.

Default rates of the onboard link (``mavlink start -m onboard``), Hz: HEARTBEAT 1, SYS_STATUS 5,
EXTENDED_SYS_STATE 5, BATTERY_STATUS 0.5, TIMESYNC 10, ALTITUDE 10, ATTITUDE_TARGET 10,
GLOBAL_POSITION_INT 50, ODOMETRY 30, LOCAL_POSITION_NED 30, ATTITUDE 100, HIGHRES_IMU 50,
ATTITUDE_QUATERNION 50, HOME_POSITION off (sent on arming and on request). PX4 v1.15.2 SITL delivered
98 / 49.5 / 49 / 49 / 29.5 / 29.5 / 10 / 5 / 5 / 1 Hz of ATTITUDE / HIGHRES_IMU / ATTITUDE_QUATERNION /
GLOBAL_POSITION_INT / LOCAL_POSITION_NED / ODOMETRY / ATTITUDE_TARGET / EXTENDED_SYS_STATE / SYS_STATUS
/ HEARTBEAT: the nominal rates less its scheduler's jitter, which the emulator does not model.

Scheduling (``MavlinkStream::update``): a stream is due one interval after its last send. A stream tied
to a uORB topic (:attr:`Stream.topic`: vehicle_attitude for ATTITUDE and ATTITUDE_QUATERNION,
vehicle_local_position for LOCAL_POSITION_NED and ALTITUDE, vehicle_global_position, vehicle_odometry,
sensor_combined for HIGHRES_IMU) sends only a sample it has not sent yet (``Subscription::update``): when
due before its topic updated, it waits for the update and sends then. So no stream is faster than its
topic, and none is sent before the estimator publishes (:mod:`plant_emulator.estimator`). The message
carries the topic's sample and its timestamp (time_boot_ms / time_usec of the publication). Streams are
sent at multiples of ``min(control period, fastest stream interval)``, the emulated mavlink loop; the
mean rate is exact.

SET_MESSAGE_INTERVAL: HEARTBEAT cannot be changed, unknown ids fail, < 0 disables, 0 restores the
default, > 0 sets the interval (at most the physics rate). REQUEST_MESSAGE sends a stream's message once
(DENIED while its topic has never been published) and AUTOPILOT_VERSION.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .commander import NAV_INFO, Commander
from .estimator import Ekf2
from .land_detector import LandDetector
from .mathlib import euler, qrot_inv
from .mavlink_main import ACCEPTED, DENIED, NAN, MavlinkOutput, mavlink
from .mavlink_parameters import ParamStore
from .mc_att_control import RateSetpointOutput
from .uorb import Sample, Topic

__all__ = ["MavlinkStreams", "Stream"]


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


class MavlinkStreams:
    """The streams of one MAVLink instance (see the module docstring)."""

    def __init__(self, out: MavlinkOutput, params: ParamStore, commander: Commander, land: LandDetector,
                 output: RateSetpointOutput, ekf: Ekf2, now: Callable[[], float], *, loop_dt: float,
                 max_stream_hz: float, ground_z: float, local_z_offset_m: float, origin: tuple[float, float, float],
                 flight_sw_version: tuple[int, int, int]) -> None:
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
        streams = [
            S("HEARTBEAT", M.MAVLINK_MSG_ID_HEARTBEAT, 1.0, self._b_heartbeat),
            S("SYS_STATUS", M.MAVLINK_MSG_ID_SYS_STATUS, 5.0, self._b_sys_status),
            S("EXTENDED_SYS_STATE", M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0, self._b_extended_sys_state),
            S("BATTERY_STATUS", M.MAVLINK_MSG_ID_BATTERY_STATUS, 0.5, self._b_battery_status),
            S("TIMESYNC", M.MAVLINK_MSG_ID_TIMESYNC, 10.0, self._b_timesync),
            S("ALTITUDE", M.MAVLINK_MSG_ID_ALTITUDE, 10.0, self._b_altitude, lpos),
            S("ATTITUDE_TARGET", M.MAVLINK_MSG_ID_ATTITUDE_TARGET, 10.0, self._b_attitude_target),
            S("GLOBAL_POSITION_INT", M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50.0, self._b_global_position_int, gpos),
            S("ODOMETRY", M.MAVLINK_MSG_ID_ODOMETRY, 30.0, self._b_odometry, odom),
            S("LOCAL_POSITION_NED", M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 30.0, self._b_local_position_ned, lpos),
            S("ATTITUDE", M.MAVLINK_MSG_ID_ATTITUDE, 100.0, self._b_attitude, att),
            S("HIGHRES_IMU", M.MAVLINK_MSG_ID_HIGHRES_IMU, 50.0, self._b_highres_imu, imu),
            S("HOME_POSITION", M.MAVLINK_MSG_ID_HOME_POSITION, 0.0, self._b_home_position),
            # last: the lockstep sync message closes its instant
            S("ATTITUDE_QUATERNION", M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0, self._b_attitude_quaternion, att),
        ]
        for s in streams:
            s.interval = 1.0 / s.default_hz if s.default_hz > 0 else 0.0
            s.next_due = 0.0
        self.streams = streams
        self.by_id = {s.msgid: s for s in streams}
        self._aq_stream = self.by_id[mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION]

    # ---------------------------------------------------------------------------------------------
    # Scheduler
    # ---------------------------------------------------------------------------------------------
    @property
    def aq_interval(self) -> float:
        """Current ATTITUDE_QUATERNION interval (s; 0 = disabled): the lockstep sync period."""
        return self._aq_stream.interval

    def _recompute_next_stream(self) -> None:
        """Next stream emission time, on the grid of the emulated MAVLink loop: streams are sent at
        multiples of ``min(control period, fastest stream interval)`` (PX4's mavlink thread also
        quantizes the streams to its loop; the mean rate is exact). A stream whose topic has no new
        sample is next eligible at the topic's next publication."""
        nt = math.inf
        fastest = self.dt_ctrl
        next_pub = self.ekf.next_publication
        for s in self.streams:
            iv = s.interval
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
                self._recompute_next_stream()
                return
        raise KeyError(name_or_id)

    def set_message_interval(self, msgid: int, interval_us: float) -> bool:
        """PX4's set_message_interval: HEARTBEAT cannot be changed, unknown ids fail, < 0 disables,
        0 (or NaN) restores the default, > 0 sets the interval (capped at the physics rate)."""
        if msgid == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return False
        s = self.by_id.get(msgid)
        if s is None:
            return False
        if interval_us < -0.00001:
            s.interval = 0.0
        elif interval_us > 0.00001:
            s.interval = max(interval_us * 1e-6, 1.0 / self.max_stream_hz)
        else:
            s.interval = 1.0 / s.default_hz if s.default_hz > 0 else 0.0
        s.next_due = self.now()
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
            iv = s.interval
            if iv <= 0.0 or te < s.next_due:
                continue
            tp = s.topic
            if tp is not None:
                gen = tp.generation
                if gen == s.sent_generation:
                    continue  # due, but no new sample: wait for the topic's update
                s.sent_generation = gen
            nd = s.next_due + iv
            s.next_due = nd if nd > te else t + iv
            if supp is not None and supp(s.name, t):
                continue
            data = s.build(t, None if tp is None else tp.sample)
            if data is not None:
                out.append((s.msgid, data))
        self._recompute_next_stream()

    # ---------------------------------------------------------------------------------------------
    # Builders
    # ---------------------------------------------------------------------------------------------
    def _pack(self, msg: Any) -> bytes:
        return self.enc.pack(msg)

    def _b_heartbeat(self, t: float, m: Sample | None) -> bytes:
        cmd = self.commander
        nav = cmd.nav_state
        main, sub, flags, _ = NAV_INFO.get(nav, (0, 0, 0, ""))
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | flags
        if cmd.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            state = mavlink.MAV_STATE_CRITICAL if cmd.failsafe else mavlink.MAV_STATE_ACTIVE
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

    def _b_sys_status(self, t: float, m: Sample | None) -> bytes:
        health = self._SENSORS
        if not self.ekf.position_valid(t):
            health &= ~(mavlink.MAV_SYS_STATUS_AHRS | mavlink.MAV_SYS_STATUS_SENSOR_GPS
                        | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
        elif not self.commander.armed and not self.commander.prearm_ok(t):
            health &= ~mavlink.MAV_SYS_STATUS_PREARM_CHECK
        return self._pack(self.mav.sys_status_encode(self._SENSORS, self._SENSORS, health, 150, 16200, -1, 100,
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

    def _b_attitude_target(self, t: float, m: Sample | None) -> bytes:
        o = self.output
        r = o.rates
        q = o.q
        return self.enc.fast(mavlink.MAVLink_attitude_target_message, int(t * 1000) & 0xFFFFFFFF, q[0], q[1], q[2],
                             q[3], r[0], r[1], r[2], o.thrust01, o.type_mask & 0xFF)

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
        """Send HOME_POSITION now (commander sets home on arming)."""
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
