"""mavlink streams: HEARTBEAT, framing, stream content, intervals and messages on request
(plant_emulator.mavlink_streams)."""

from __future__ import annotations

import pytest

from plant_emulator.px4 import (
    LANDED_ON_GROUND,
    FrameEncoder,
    mavlink,
)

from .conftest import (
    ACC,
    ARM,
    DEN,
    FAIL,
    NAN,
    Harness,
    M,
    armed_offboard,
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
