"""mavlink streams: HEARTBEAT, framing, stream content, intervals and messages on request
(plant_emulator.mavlink_streams)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from plant_emulator.mavlink_streams import ONBOARD_UNEMULATED_BUDGET, PX4_STREAM_SIZES, rate_mult
from plant_emulator.px4 import (
    LANDED_ON_GROUND,
    FrameEncoder,
    mavlink,
)
from plant_emulator.server import EmulatorServer

from .conftest import (
    ACC,
    ARM,
    DEN,
    FAIL,
    NAN,
    RATES_ONLY,
    SET_MODE,
    Harness,
    Joystick,
    M,
    SerialClient,
    armed_offboard,
    posctl_takeoff,
    stream,
)


def position_tolerance(h: Harness) -> float:
    """4 sigma of the scenario's position error (EKF-like, drifting) plus 2 cm."""
    return 4.0 * float(max(h.vehicle.scenario.sensors.position_std_m)) + 0.02

# --------------------------------------------------------------------------------------------------
# Identity and heartbeat
# --------------------------------------------------------------------------------------------------


def test_heartbeat_content(harness) -> None:
    h = harness()
    hb = h.last("HEARTBEAT")
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_UNINIT  # the pre-flight checks fail while EKF2 starts
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # boots in Hold
    # Hold: vehicle_control_mode auto -> AUTO | STABILIZE | GUIDED
    assert hb.base_mode & 0x7F == (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_AUTO_ENABLED
                                   | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED)
    assert hb.mavlink_version == 3
    h.run(1.01)
    assert h.last("HEARTBEAT").system_status == M.MAV_STATE_STANDBY
    armed_offboard(h)
    h.run(1.01, stream)
    hb = h.last("HEARTBEAT")
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_ACTIVE
    assert (hb.custom_mode >> 16) & 0xFF == 6 and hb.custom_mode >> 24 == 0
    # OFFBOARD with rate setpoints: no attitude, position or auto control -> no mode flag at all
    assert hb.base_mode == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED
    # frames carry increasing sequence numbers
    seqs = [m.get_seq() for m in h.out[-20:]]
    assert len(set(seqs)) > 10


def test_fast_encoder_matches_pymavlink() -> None:
    a = FrameEncoder(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    b = FrameEncoder(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    cases = [
        (M.MAVLink_attitude_quaternion_message, (1234, 0.9, 0.1, -0.2, 0.3, 0.01, -0.02, 0.0, 0.0, 0.0, 0.0, 0.0)),
        (M.MAVLink_local_position_ned_message, (99, 1.0, -2.0, 0.0, 0.0, 0.0, 0.0)),
        (M.MAVLink_heartbeat_message, (6 << 16, 2, 12, 157, 4, 3)),
        (M.MAVLink_timesync_message, (0, 123456789)),
    ]
    for cls, vals in cases:
        fast = a.fast(cls, *vals)
        fields = dict(zip(cls.ordered_fieldnames, vals))
        if cls is M.MAVLink_attitude_quaternion_message:
            fields = dict(zip(cls.ordered_fieldnames[:8], vals[:8]))
            fields["repr_offset_q"] = list(vals[8:])
        slow = b.pack(cls(**fields))
        assert fast == slow
    # every stream of a live autopilot parses back with a valid CRC
    h = Harness()
    h.run(1.5)
    names = {m.get_type() for m in h.out}
    assert {"HEARTBEAT", "ATTITUDE", "ATTITUDE_QUATERNION", "HIGHRES_IMU", "LOCAL_POSITION_NED", "ODOMETRY",
            "GLOBAL_POSITION_INT", "ALTITUDE", "ATTITUDE_TARGET", "TIMESYNC", "SYS_STATUS",
            "EXTENDED_SYS_STATE"} <= names
    assert not [m for m in h.out if m.get_type() == "BAD_DATA"]


# --------------------------------------------------------------------------------------------------
# Stream content
# --------------------------------------------------------------------------------------------------


def test_sensors_at_rest(harness) -> None:
    h = harness()
    h.run(1.2)
    imu = h.last("HIGHRES_IMU")
    assert imu.zacc == pytest.approx(-9.81, abs=0.3)
    assert abs(imu.xacc) < 0.3 and abs(imu.yacc) < 0.3
    assert imu.fields_updated & 0b111111 == 0b111111  # acc + gyro
    lp = h.last("LOCAL_POSITION_NED")
    assert abs(lp.z) < position_tolerance(h)
    att = h.last("ATTITUDE_QUATERNION")
    assert att.q1 == pytest.approx(1.0, abs=1e-3)
    ess = h.last("EXTENDED_SYS_STATE")
    assert ess.landed_state == LANDED_ON_GROUND
    # a local z offset like SITL's
    h2 = harness(local_z_offset_m=1.0)
    h2.run(1.2)
    assert h2.last("LOCAL_POSITION_NED").z == pytest.approx(1.0, abs=position_tolerance(h2))


def test_sensor_dropout_hook() -> None:
    h = Harness()
    h.px4.stream_suppressed = lambda name, t: name == "LOCAL_POSITION_NED" and 2.0 <= t < 3.0
    h.run(4.0)
    times = [m.time_boot_ms / 1000 for m in h.of_type("LOCAL_POSITION_NED")]
    assert not [t for t in times if 2.0 <= t < 3.0]
    assert [t for t in times if t > 3.0] and [t for t in times if 1.0 < t < 2.0]


# --------------------------------------------------------------------------------------------------
# Intervals and requests
# --------------------------------------------------------------------------------------------------


def test_request_message_and_autopilot_version(harness) -> None:
    h = harness()
    r = h.send(h.tx.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 148, NAN, NAN, NAN, NAN, NAN, NAN))
    types = [x.get_type() for x in r]
    assert types == ["AUTOPILOT_VERSION", "COMMAND_ACK"] and r[1].result == ACC
    av = r[0]
    for cap in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
                M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT, M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_INT):
        assert av.capabilities & cap
    assert not av.capabilities & M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert av.flight_sw_version >> 8 == (1 << 16) | (15 << 8) | 2
    # HOME_POSITION: not before the estimator is ready, then yes
    assert h.command(M.MAV_CMD_REQUEST_MESSAGE, 242) == DEN
    h.run(1.1)
    assert h.command(ARM, 1) == ACC  # sets home
    r = h.send(h.tx.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 242, 0, 0, 0, 0, 0, 0))
    assert r[0].get_type() == "HOME_POSITION" and abs(r[0].z) < position_tolerance(h)
    assert h.command(M.MAV_CMD_REQUEST_MESSAGE, 30) == ACC  # any stream, once
    assert h.command(M.MAV_CMD_REQUEST_MESSAGE, 9999) == DEN
    assert h.command(M.MAV_CMD_REQUEST_MESSAGE, NAN) == DEN
    assert h.command(M.MAV_CMD_GET_HOME_POSITION) == ACC


def test_set_message_interval_rules(harness) -> None:
    h = harness()
    px = h.px4
    assert px.stream_interval("ATTITUDE") == pytest.approx(0.01)
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 4000) == ACC
    assert px.stream_interval(31) == pytest.approx(0.004)
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 100) == ACC  # capped at the physics rate
    assert px.stream_interval(31) == pytest.approx(0.001)
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 31, -1) == ACC
    assert px.stream_interval(31) == 0.0
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 0) == ACC
    assert px.stream_interval(31) == pytest.approx(0.02)
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 31, NAN) == ACC  # NaN -> default, like PX4
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 1000) == FAIL  # HEARTBEAT cannot be changed
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == FAIL
    r = h.send(h.tx.command_long_encode(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, 30, 0, 0, 0, 0, 0, 0))
    assert r[0].get_type() == "MESSAGE_INTERVAL" and r[0].interval_us == 10000


# --------------------------------------------------------------------------------------------------
# ATTITUDE_TARGET, CURRENT_MODE, SYS_STATUS's RC bits, the GCS link's streams
# --------------------------------------------------------------------------------------------------


def test_attitude_target_in_offboard_rate_mode_is_stale_as_on_px4(harness) -> None:
    """ATTITUDE_TARGET.hpp: in OFFBOARD with rate setpoints nothing publishes vehicle_attitude_setpoint: the
    stream sends nothing for 500 ms, then with each new rate setpoint the current body rates but the last
    attitude setpoint's q, thrust and time (measured on PX4 SITL: POSCTL's 0.48 and its time for seconds)."""
    h = harness()
    js = Joystick()
    posctl_takeoff(h, js, 2.0)
    h.run(2.0, js, 0.05)
    at = h.last("ATTITUDE_TARGET")
    hover_thrust = at.thrust
    assert at.thrust == pytest.approx(h.px4.output.thrust01, abs=0.02)  # POSCTL: the thrust the vehicle gets

    def rates(hh) -> None:
        hh.sat(RATES_ONLY, (0.05, -0.02, 0.01), 0.6)
    js.also = rates
    h.run(0.3, js, 0.02)
    assert h.command(SET_MODE, 1, 6) == ACC
    t_switch = h.t
    n0 = len(h.of_type("ATTITUDE_TARGET"))
    h.run(0.45, js, 0.02)
    assert len(h.of_type("ATTITUDE_TARGET")) <= n0 + 1  # at most the one of the switch instant
    h.run(0.3, js, 0.02)
    at = h.last("ATTITUDE_TARGET")
    assert at.time_boot_ms <= t_switch * 1000 + 5  # the stale attitude setpoint's time
    assert at.thrust == pytest.approx(hover_thrust, abs=0.03) and at.thrust != pytest.approx(0.6, abs=0.01)
    assert (at.body_roll_rate, at.body_pitch_rate, at.body_yaw_rate) == pytest.approx((0.05, -0.02, 0.01))
    assert h.px4.output.thrust01 == pytest.approx(0.6)  # what the vehicle gets
    assert at.type_mask == 0


def test_attitude_target_disarmed_and_in_offboard_from_the_ground(harness) -> None:
    """Disarmed in Hold mc_pos_control still publishes its ground setpoint (level at the heading, the least
    thrust 0.001): ATTITUDE_TARGET at the stream's 10 Hz. A companion's OFFBOARD rate mode entered from there
    keeps showing that setpoint's thrust and time (PX4 SITL: 0.001 and the time of the switch)."""
    h = harness()
    h.run(2.0)
    at = h.last("ATTITUDE_TARGET")
    assert at.thrust == pytest.approx(0.001) and at.q[0] == pytest.approx(1.0, abs=1e-3)
    assert len([m for m in h.of_type("ATTITUDE_TARGET") if m.time_boot_ms >= 1000]) == pytest.approx(10, abs=1)
    armed_offboard(h)
    t_switch = h.t
    h.run(1.0, lambda hh: hh.sat(RATES_ONLY, (0, 0, 0), 0.3), 0.02)
    at = h.last("ATTITUDE_TARGET")
    assert at.thrust == pytest.approx(0.001) and at.time_boot_ms <= t_switch * 1000


def test_attitude_target_in_offboard_attitude_mode_carries_the_setpoint(harness) -> None:
    h = harness()
    armed_offboard(h)
    roll = 0.1
    q = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
    h.run(0.5, lambda hh: hh.sat(7, (0, 0, 0), 0.3, q=q), 0.02)
    at = h.last("ATTITUDE_TARGET")
    assert at.thrust == pytest.approx(0.3) and list(at.q) == pytest.approx(list(q), abs=1e-6)
    assert at.time_boot_ms == pytest.approx(h.t * 1000, abs=110)


def test_current_mode_and_heartbeat_show_the_intention_and_the_failsafe(harness) -> None:
    """CURRENT_MODE (0.5 Hz on both links, on vehicle_status publications): custom_mode of the nav state,
    intended_custom_mode of the user's intention."""
    h = harness()
    h.run(4.1)
    assert len(h.of_type("CURRENT_MODE")) == pytest.approx(2, abs=1)
    cm = h.last("CURRENT_MODE")
    assert cm.custom_mode == cm.intended_custom_mode == (4 << 16) | (3 << 24) and cm.standard_mode == 0
    assert h.command(M.MAV_CMD_NAV_LAND) == ACC
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 436, 100000) == ACC
    h.run(0.3)
    assert h.last("CURRENT_MODE").standard_mode == 8  # LAND


def test_sys_status_rc_receiver_bits_follow_manual_control(harness) -> None:
    """SYS_STATUS RC_RECEIVER (a MAVLink joystick is the remote control): enabled always; present and healthy
    only with manual control (PX4 SITL: present 0 / enabled 1 / health 0 without sticks, 1 / 1 / 1 with)."""
    h = harness()
    h.run(1.2)
    rc = M.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    s = h.last("SYS_STATUS")
    assert (s.onboard_control_sensors_present & rc, s.onboard_control_sensors_enabled & rc,
            s.onboard_control_sensors_health & rc) == (0, rc, 0)
    assert s.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK  # Hold can arm
    js = Joystick()
    h.run(0.5, js, 0.05)
    s = h.last("SYS_STATUS")
    assert s.onboard_control_sensors_present & rc and s.onboard_control_sensors_health & rc
    js.on = False
    h.run(1.0, js, 0.05)
    s = h.last("SYS_STATUS")
    assert not s.onboard_control_sensors_present & rc and not s.onboard_control_sensors_health & rc
    # POSCTL (selected by the joystick) cannot arm without it: no PREARM_CHECK, HEARTBEAT UNINIT
    assert h.px4.mode == "POSCTL" and not s.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
    h.run(1.0)
    assert h.last("HEARTBEAT").system_status == M.MAV_STATE_UNINIT


def test_gcs_link_streams_are_the_normal_modes_with_sitl_rates(harness) -> None:
    """The GCS link: normal mode's defaults with SITL's 50 Hz attitude / position / ATTITUDE_TARGET (PX4 SITL
    measured 50.3 Hz ATTITUDE, ATTITUDE_QUATERNION, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, 50.5
    ATTITUDE_TARGET, 1 Hz SYS_STATUS, EXTENDED_SYS_STATE, ALTITUDE, HEARTBEAT, 0.5 Hz CURRENT_MODE,
    HOME_POSITION, BATTERY_STATUS), its own sequence numbers; SET_MESSAGE_INTERVAL and commands on it are
    answered on it and leave the onboard link's streams alone."""
    h = harness(gcs_link=True)
    h.run(1.5)
    t0 = 2.0
    h.run(t0 + 4.0 - h.t)
    counts: dict[str, int] = {}
    for m in h.gcs_out:
        tb = getattr(m, "time_boot_ms", None)
        if tb is None or t0 * 1000 <= tb < (t0 + 4.0) * 1000:
            counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
    for name, hz in (("ATTITUDE", 50), ("ATTITUDE_QUATERNION", 50), ("GLOBAL_POSITION_INT", 50),
                     ("LOCAL_POSITION_NED", 50), ("ATTITUDE_TARGET", 50)):
        assert counts[name] / 4.0 == pytest.approx(hz, rel=0.05), name
    assert "HIGHRES_IMU" not in counts and "ODOMETRY" not in counts and "TIMESYNC" not in counts
    n = {k: len(h.of_type(k, "gcs")) for k in ("SYS_STATUS", "HEARTBEAT", "CURRENT_MODE", "EXTENDED_SYS_STATE")}
    assert n["SYS_STATUS"] == pytest.approx(6, abs=1) and n["HEARTBEAT"] == pytest.approx(6, abs=1)
    assert n["CURRENT_MODE"] == pytest.approx(3, abs=1) and n["EXTENDED_SYS_STATE"] == pytest.approx(6, abs=1)
    seqs = [m.get_seq() for m in h.gcs_out[-30:]]
    assert all((b - a) % 256 == 1 for a, b in zip(seqs, seqs[1:]))  # one counter per link
    # SET_MESSAGE_INTERVAL on the GCS link: acked there, only its own stream changes
    mark = len(h.out)
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_TIMESYNC, 20000, link="gcs") == ACC
    assert not [m for m in h.out[mark:] if m.get_type() == "COMMAND_ACK"]
    assert h.px4.links["gcs"].streams.stream_interval("TIMESYNC") == pytest.approx(0.02)
    assert h.px4.stream_interval("TIMESYNC") == pytest.approx(0.1)
    h.run(1.0)
    assert len([m for m in h.gcs_out if m.get_type() == "TIMESYNC"]) == pytest.approx(50, abs=2)
    # commanders' texts go out on both links
    assert h.command(ARM, 1, link="gcs") == ACC
    assert "Armed by external command\t" in [m.text for m in h.of_type("STATUSTEXT", "gcs")]
    assert "Armed by external command\t" in [m.text for m in h.of_type("STATUSTEXT")]


# --------------------------------------------------------------------------------------------------
# The data-rate budget (Mavlink::update_rate_mult)
# --------------------------------------------------------------------------------------------------

_AQ, _LPN, _IMU = (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                   M.MAVLINK_MSG_ID_HIGHRES_IMU)


def px4_rate_mult(h: Harness, data_rate: float) -> float:
    """PX4's formula written out over the link's configured streams and the unemulated ones PX4 also counts."""
    const = rate = 0.0
    for st in h.px4.streams.streams:
        if st.interval > 0:
            if st.name == "HEARTBEAT":
                const += PX4_STREAM_SIZES[st.name] / st.interval
            else:
                rate += PX4_STREAM_SIZES[st.name] / st.interval
    for _, hz, size, is_const in ONBOARD_UNEMULATED_BUDGET:
        if is_const:
            const += size * hz
        else:
            rate += size * hz
    return min(1.0, max(0.05, (data_rate - const) / rate))


def test_rate_mult_is_px4s_and_matches_sitl(harness) -> None:
    """On PX4 v1.15.2 SITL's 14280 link (-r 4000, onboard) ``mavlink status streams`` showed the factor 0.1452 by
    default and 0.0627 with ATTITUDE_QUATERNION, LOCAL_POSITION_NED and HIGHRES_IMU at 250 Hz; with the data rate
    2880 B/s (SET_MESSAGE_INTERVAL's param3, PX4's quirk) 0.05 (the floor) and 0.1040 back at the defaults. The
    emulator counts 36 B/s less (its HOME_POSITION stream is off): within 0.2 %."""
    h = harness(onboard_data_rate_bytes_s=4000)
    s = h.px4.streams
    assert s.rate_mult == pytest.approx(px4_rate_mult(h, 4000), rel=1e-9) == pytest.approx(0.1452, rel=0.003)
    assert s.stream_interval("ATTITUDE") == pytest.approx(0.01)  # GET_MESSAGE_INTERVAL: the configured interval
    assert s.streams[[x.name for x in s.streams].index("ATTITUDE")].eff == pytest.approx(0.01 / s.rate_mult)
    for mid in (_AQ, _LPN, _IMU):
        assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 4000) == ACC
    assert s.rate_mult == pytest.approx(px4_rate_mult(h, 4000)) == pytest.approx(0.0627, rel=0.003)
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, _AQ, 4000, 2880) == ACC  # param3: the data rate
    assert s.data_rate_bytes_s == 2880 and s.rate_mult == 0.05 and 1.0 / h.px4.aq_interval == pytest.approx(12.5)
    for mid in (_AQ, _LPN, _IMU):
        assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 0) == ACC
    assert s.rate_mult == pytest.approx(0.1040, rel=0.003)
    assert rate_mult(None, [(0.001, 100, False)]) == 1.0 and rate_mult(1e9, [(0.001, 100, False)]) == 1.0
    assert h.px4.links["onboard"].streams is s and harness().px4.streams.rate_mult == 1.0  # UDP: unlimited


def test_a_57600_baud_serial_link_gives_px4s_slower_rates(tmp_path: Path) -> None:
    """A client asks for ATTITUDE_QUATERNION, LOCAL_POSITION_NED and HIGHRES_IMU at 250 Hz on a 57600-baud serial
    link (data rate 2880 B/s, PX4's baud / 20): PX4's factor is 0.05, the floor, so each comes at 12.5 Hz and
    ATTITUDE at 5 Hz (PX4 SITL at 2880 B/s: 12.3, 12.4, 12.4 and 4.9 Hz, measured over 10 s), and the wire never
    carries more than 5760 B/s. Rates from the messages' own timestamps, over 20 s of simulated time."""
    path = str(tmp_path / "ttyAMA0")
    # a client that never answers: each lockstep sync point would wait one (slowed) AQ period of wall time
    srv = EmulatorServer(serial=path, serial_baud=57600, lockstep=True, estimator_startup_s=1.0,
                         lockstep_timeout_s=0.002)
    srv.start()
    cli = SerialClient(path)
    stamps: dict[str, list[float]] = {"ATTITUDE_QUATERNION": [], "LOCAL_POSITION_NED": [], "HIGHRES_IMU": [],
                                      "ATTITUDE": []}

    def on_message(c: SerialClient, m: object) -> None:
        ty = m.get_type()  # type: ignore[attr-defined]
        if ty in stamps:
            t = m.time_usec * 1e-6 if ty == "HIGHRES_IMU" else m.time_boot_ms * 1e-3  # type: ignore[attr-defined]
            stamps[ty].append(t)

    try:
        assert srv.onboard_data_rate == 2880
        cli.heartbeat()
        assert cli.pump_until(lambda c: "ATTITUDE_QUATERNION" in c.last, 10.0)
        for mid in (_AQ, _LPN, _IMU):
            assert cli.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 4000) == ACC
        assert srv.px4.streams.rate_mult == 0.05
        cli.pump_for_sim(1.0)
        cli.on_message = on_message
        t0 = cli.sim_t
        cli.pump_for_sim(20.0, timeout=60.0)
        t1 = cli.sim_t
        for name, want in (("ATTITUDE_QUATERNION", 12.5), ("LOCAL_POSITION_NED", 12.5), ("HIGHRES_IMU", 12.5),
                           ("ATTITUDE", 5.0)):
            ts = [t for t in stamps[name] if t0 + 0.5 <= t <= t1 - 0.5]
            hz = (len(ts) - 1) / (ts[-1] - ts[0])
            assert hz == pytest.approx(want, rel=0.03), name
        st = srv.stats()
        assert st.serial_tx_bytes <= 5760 * srv.sim_time and st.serial_tx_dropped == 0
        hist = list(srv._tx_wire.history)  # type: ignore[union-attr]
        k = 0
        for i, (e, _) in enumerate(hist):
            while hist[k][0] <= e - 1.0:
                k += 1
            assert sum(n for _, n in hist[k:i + 1]) <= 5760 + 280  # a frame straddling the window
    finally:
        srv.stop()
        cli.close()
    assert srv.error is None
