"""offboard.link: PX4 mode words, state assembly, and the MAVLink edge over loopback against a scripted
PX4 stand-in (tests/offboard/fakepx4.py). Loopback only, free ports, every thread stopped."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.control.types import GRAVITY, rotmat_to_quat
from offboard.fly import free_udp_port
from offboard.link import (
    HOLD,
    LAND,
    OFFBOARD,
    AttitudeSample,
    ImuSample,
    LinkConfig,
    MavLink,
    NoVehicleError,
    PositionSample,
    PX4Mode,
    SigningConfig,
    assemble_state,
    decode_px4_custom_mode,
    encode_px4_custom_mode,
    geodetic_to_ned,
    mavlink,
    parse_mode_name,
    predict_position,
    result_name,
    state_from_samples,
)

from .fakepx4 import FakePX4

# ---- pure pieces ----------------------------------------------------------------------------------


def test_px4_custom_mode_layout():
    # PX4: {uint16 reserved; uint8 main_mode; uint8 sub_mode}
    assert decode_px4_custom_mode(6 << 16) == OFFBOARD
    assert decode_px4_custom_mode((4 << 16) | (3 << 24)) == HOLD
    assert decode_px4_custom_mode((4 << 16) | (6 << 24)) == LAND
    assert HOLD.name == "AUTO.LOITER" and LAND.name == "AUTO.LAND" and OFFBOARD.name == "OFFBOARD"
    assert encode_px4_custom_mode(HOLD) == 0x03040000
    assert parse_mode_name("Hold") == HOLD and parse_mode_name("land") == LAND
    with pytest.raises(ValueError):
        parse_mode_name("acro-ish")


@given(st.integers(0, 255), st.integers(0, 255))
def test_custom_mode_roundtrip(main, sub):
    assert decode_px4_custom_mode(encode_px4_custom_mode(PX4Mode(main, sub))) == PX4Mode(main, sub)


def test_result_names():
    assert result_name(0) == "ACCEPTED"
    assert result_name(1) == "TEMPORARILY_REJECTED"
    assert result_name(2) == "DENIED"
    assert result_name(None) == "TIMEOUT"
    assert result_name(250).startswith("RESULT_")


def _rot(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


@given(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(-3.1, 3.1))
def test_acceleration_is_rotated_specific_force_plus_gravity(roll, pitch, yaw):
    R = _rot(roll, pitch, yaw)
    q = rotmat_to_quat(R)
    a_true = np.array([0.3, -0.2, 0.5])
    f_body = R.T @ (a_true - GRAVITY * np.array([0, 0, 1.0]))  # what an accelerometer reads
    att = AttitudeSample(1.0, q, np.zeros(3), 0.0)
    pos = PositionSample(1.0, np.zeros(3), np.zeros(3), 0.0)
    imu = ImuSample(1.0, f_body, np.zeros(3), 0.0)
    s = state_from_samples(att, pos, imu)
    np.testing.assert_allclose(s.acceleration, a_true, atol=1e-9)


def test_at_rest_level_reads_zero_acceleration_and_position_is_extrapolated():
    att = AttitudeSample(2.010, np.array([1.0, 0, 0, 0]), np.array([0.1, 0.2, 0.3]), 0.0)
    pos = PositionSample(2.000, np.array([1.0, 2.0, -3.0]), np.array([1.0, 0.0, -0.5]), 0.0)
    imu = ImuSample(2.010, np.array([0.0, 0.0, -GRAVITY]), np.zeros(3), 0.0)
    s = state_from_samples(att, pos, imu)
    np.testing.assert_allclose(s.acceleration, 0.0, atol=1e-12)
    np.testing.assert_allclose(s.position, [1.01, 2.0, -3.005])
    np.testing.assert_allclose(s.body_rates, [0.1, 0.2, 0.3])
    assert s.t == pytest.approx(2.010)
    # too old to predict: used as is (the flight's watchdog decides whether it is usable at all)
    s2 = state_from_samples(att, pos, imu, predict_max_s=0.005)
    np.testing.assert_allclose(s2.position, [1.0, 2.0, -3.0])
    # no IMU sample: no acceleration, and nothing to predict with
    s3 = state_from_samples(att, pos, None)
    np.testing.assert_allclose(s3.position, [1.0, 2.0, -3.0])
    assert s3.acceleration is None


# ---- prediction between position samples ----------------------------------------------------------


def test_predict_position_is_exact_for_constant_acceleration():
    rng = np.random.default_rng(7)
    for _ in range(50):
        p0, v0, a = rng.normal(size=3) * 5, rng.normal(size=3) * 2, rng.normal(size=3) * 3
        dt = float(rng.uniform(0.0, 0.05))
        p, v = predict_position(p0, v0, a, dt)
        # the motion itself, x(t) = p0 + v0 t + a t^2 / 2, sampled at dt
        np.testing.assert_allclose(p, [p0[i] + v0[i] * dt + a[i] * dt * dt / 2 for i in range(3)], atol=1e-12)
        np.testing.assert_allclose(v, v0 + a * dt, atol=1e-12)
    p, v = predict_position([1.0, 0, 0], [0, 0, 0], [0, 0, 2.0], 0.1)
    np.testing.assert_allclose(p, [1.0, 0.0, 0.01])
    np.testing.assert_allclose(v, [0.0, 0.0, 0.2])
    assert predict_position([0, 0, 0], [1, 0, 0], [0, 0, 0], 0.0)[0].tolist() == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("bad", ["a_nan", "p_nan", "v_inf", "a_none", "dt_neg", "dt_nan"])
def test_predict_position_refuses_non_finite_input(bad):
    p0, v0, a, dt = np.zeros(3), np.ones(3), np.ones(3), 0.004
    if bad == "a_nan":
        a = np.array([0.0, math.nan, 0.0])
    elif bad == "p_nan":
        p0 = np.array([math.nan, 0.0, 0.0])
    elif bad == "v_inf":
        v0 = np.array([0.0, 0.0, math.inf])
    elif bad == "a_none":
        a = None
    elif bad == "dt_neg":
        dt = -0.001
    else:
        dt = math.nan
    assert predict_position(p0, v0, a, dt) is None


def _level_samples(t_att: float, t_pos: float, t_imu: float, acc_ned=(0.5, -1.0, 2.0)):
    """Level attitude, a position sample moving at (1, 0, -0.5) m/s, an IMU reading acc_ned (NED)."""
    att = AttitudeSample(t_att, np.array([1.0, 0, 0, 0]), np.zeros(3), 0.0)
    pos = PositionSample(t_pos, np.array([1.0, 2.0, -3.0]), np.array([1.0, 0.0, -0.5]), 0.0)
    f = np.array(acc_ned, dtype=float) - np.array([0.0, 0.0, GRAVITY])  # level: body = NED axes
    return att, pos, ImuSample(t_imu, f, np.zeros(3), 0.0)


def test_assemble_state_predicts_repeated_samples_and_labels_them():
    att, pos, imu = _level_samples(2.008, 2.000, 2.008)
    dt, a = 0.008, np.array([0.5, -1.0, 2.0])
    s, src = assemble_state(att, pos, imu, pos_new=False)
    assert src == "predicted"
    np.testing.assert_allclose(s.position, pos.position + pos.velocity * dt + a * dt * dt / 2, atol=1e-12)
    np.testing.assert_allclose(s.velocity, pos.velocity + a * dt, atol=1e-12)
    np.testing.assert_allclose(s.acceleration, a, atol=1e-12)
    assert s.t == pytest.approx(2.008)
    # the sample was never used: it is new, even though it is propagated over its own age
    s, src = assemble_state(att, pos, imu, pos_new=True)
    assert src == "new"
    np.testing.assert_allclose(s.velocity, pos.velocity + a * dt, atol=1e-12)
    # hold mode: the repeated sample as it is, and never called new
    s, src = assemble_state(att, pos, imu, mode="hold", pos_new=False)
    assert src == "held"
    np.testing.assert_array_equal(s.position, pos.position)
    np.testing.assert_array_equal(s.velocity, pos.velocity)
    assert assemble_state(att, pos, imu, mode="hold", pos_new=True)[1] == "new"
    # beyond the horizon: held (the watchdog above sees the age and acts)
    s, src = assemble_state(att, pos, imu, predict_max_s=0.005, pos_new=False)
    assert src == "held" and s.position.tolist() == pos.position.tolist()
    # no IMU sample, or a stale one: nothing to predict with
    assert assemble_state(att, pos, None, pos_new=False)[1] == "held"
    att2, pos2, imu2 = _level_samples(2.108, 2.100, 1.900)
    s, src = assemble_state(att2, pos2, imu2, pos_new=False)
    assert src == "held" and s.position.tolist() == pos2.position.tolist()
    # repeated at zero age (a late attitude sample of the position's instant): exact, nothing to propagate
    att4, pos4, imu4 = _level_samples(2.000, 2.000, 2.000)
    s, src = assemble_state(att4, pos4, imu4, pos_new=False)
    assert src == "predicted" and s.position.tolist() == pos4.position.tolist()
    # a position sample newer than the attitude sample (same instant, other rounding): used as it is
    att3, pos3, imu3 = _level_samples(2.000, 2.001, 2.000)
    s, src = assemble_state(att3, pos3, imu3, pos_new=True)
    assert src == "new" and s.position.tolist() == pos3.position.tolist()


def test_nan_acceleration_never_reaches_the_predicted_state():
    att, pos, imu = _level_samples(2.004, 2.000, 2.004)
    imu.specific_force[1] = math.nan  # (the link drops such samples on receipt; the assembly must not rely on it)
    s, src = assemble_state(att, pos, imu, pos_new=False)
    assert src == "held"
    assert np.all(np.isfinite(s.position)) and np.all(np.isfinite(s.velocity))


def test_geodetic_to_ned_flat_earth():
    lat0, lon0, alt0 = 47.397742, 8.545594, 488.0
    R = 6371000.0
    n, e, d = geodetic_to_ned(lat0 + math.degrees(3.0 / R), lon0 + math.degrees(4.0 / (R * math.cos(math.radians(
        lat0)))), alt0 + 2.5, lat0, lon0, alt0)
    assert (n, e, d) == (pytest.approx(3.0, abs=1e-9), pytest.approx(4.0, abs=1e-6), pytest.approx(-2.5))
    # integer MAVLink units: 1e-7 deg is 1.1 cm north
    n, e, d = geodetic_to_ned(47.3977421, lon0, alt0, lat0, lon0, alt0)
    assert n == pytest.approx(0.01112, abs=1e-4) and e == 0.0 and d == 0.0
    # across the antimeridian: a short step east, not 40000 km west
    _, e, _ = geodetic_to_ned(0.0, -179.99999, 0.0, 0.0, 179.99999, 0.0)
    assert e == pytest.approx(math.radians(2e-5) * R, rel=1e-6)


def test_truth_samples_are_stamped_with_vehicle_time_and_nan_dropped():
    from types import SimpleNamespace

    link = MavLink(LinkConfig(truth=True))  # not opened: the handler alone

    def msg(time_usec=0, q=(1.0, 0.0, 0.0, 0.0), lat=473977420, lon=85455940, alt=488000, v=(100, -50, 20)):
        return SimpleNamespace(time_usec=time_usec, attitude_quaternion=q, rollspeed=0.1, pitchspeed=0.0,
                               yawspeed=-0.1, lat=lat, lon=lon, alt=alt, vx=v[0], vy=v[1], vz=v[2])

    link._on_hil_state(msg())
    assert link.pop_truth() == []  # no vehicle time yet: nothing to stamp it with
    link._att = AttitudeSample(12.345, np.array([1.0, 0, 0, 0]), np.zeros(3), 0.0)
    link._on_hil_state(msg())  # PX4 SIH: time_usec = 0 -> the newest attitude time
    link._on_hil_state(msg(time_usec=12_340_000, alt=489000))  # on the boot clock -> its own time
    link._on_hil_state(msg(time_usec=1_700_000_000_000_000))  # UNIX time: not ours -> the attitude time
    link._on_hil_state(msg(q=(math.nan, 0.0, 0.0, 0.0)))
    link._on_hil_state(msg(q=(0.0, 0.0, 0.0, 0.0)))
    out = link.pop_truth()
    assert [ts.t for ts in out] == [pytest.approx(12.345), pytest.approx(12.34), pytest.approx(12.345)]
    np.testing.assert_allclose(out[0].ned, 0.0, atol=1e-12)  # the first sample is the flat-earth origin
    np.testing.assert_allclose(out[1].ned, [0.0, 0.0, -1.0], atol=1e-9)  # 1 m higher
    np.testing.assert_allclose(out[0].velocity, [1.0, -0.5, 0.2])
    assert link.stats.dropped_nonfinite == 2 and link.stats.truth_samples == 3
    assert link.pop_truth() == []


def test_link_config_validation():
    with pytest.raises(ValueError):
        LinkConfig(position_mode="extrapolate")
    with pytest.raises(ValueError):
        LinkConfig(predict_max_s=math.nan)
    with pytest.raises(ValueError):
        LinkConfig(position_source="gps")
    with pytest.raises(ValueError):
        SigningConfig(key=b"short")
    k = SigningConfig.from_text("00" * 32)
    assert k.key == bytes(32)
    assert len(SigningConfig.from_text("a passphrase").key) == 32


# ---- loopback against the scripted PX4 -------------------------------------------------------------


@pytest.fixture
def pair():
    """A link listening on a free port (udpin, like PX4 SITL's offboard link) and a scripted PX4."""
    port = free_udp_port()
    made = []

    def make(link_kw=None, **px4_kw):
        link = MavLink(LinkConfig(url=f"udpin:127.0.0.1:{port}", **(link_kw or {}))).open()
        px4 = FakePX4(port, **px4_kw)
        made.append((link, px4))
        return link, px4

    yield make
    for link, px4 in made:
        px4.stop()
        link.close()


def test_no_vehicle_times_out_quickly():
    link = MavLink(LinkConfig(url=f"udpin:127.0.0.1:{free_udp_port()}")).open()
    try:
        t0 = time.perf_counter()
        with pytest.raises(NoVehicleError):
            link.wait_heartbeat(0.3)
        assert time.perf_counter() - t0 < 1.0
        t0 = time.perf_counter()
        assert link.poll(0.05) is None  # never blocks past its timeout
        assert time.perf_counter() - t0 < 0.2
    finally:
        link.close()


def test_heartbeat_filters_by_system_and_component(pair):
    link, px4 = pair(link_kw={"target_system": 1})
    px4.inject.append("foreign_first")
    px4.start()
    st_ = link.wait_heartbeat(3.0)
    assert link.target == (1, 1)
    assert st_.mode == HOLD and not st_.armed and st_.is_px4  # the fake's, not the foreign OFFBOARD words
    assert link.stats.foreign >= 3


def test_first_autopilot_heard_wins_without_target_system(pair):
    link, px4 = pair()
    px4.inject.append("foreign_first")
    px4.start()
    link.wait_heartbeat(3.0)
    assert link.target == (2, 1)  # sysid 2's autopilot spoke first; GCS, gimbal and camera were ignored


def test_a_stranger_can_neither_redirect_nor_feed_the_link(pair):
    """udpin pins the autopilot's address at its first valid heartbeat. A stranger on another port that
    then sends garbage and forged heartbeats with the autopilot's own ids (armed, OFFBOARD) changes
    nothing: its datagrams are dropped unread, and setpoints go to the autopilot only."""
    import socket

    link, px4 = pair()
    px4.start()
    link.wait_heartbeat(3.0)
    ap = px4.conn.port.getsockname()
    assert link.autopilot_address == ("127.0.0.1", ap[1])
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    stranger.setblocking(False)
    try:
        forger = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        armed = mavlink.MAV_MODE_FLAG_SAFETY_ARMED | mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        forged = forger.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, armed,
                                         encode_px4_custom_mode(OFFBOARD), mavlink.MAV_STATE_ACTIVE).pack(forger)
        rng = np.random.default_rng(3)
        port = link.config.url.rsplit(":", 1)[1]
        for k in range(300):
            data = forged if k % 10 == 0 else rng.integers(0, 256, int(rng.integers(1, 280)), dtype=np.uint8).tobytes()
            stranger.sendto(data, ("127.0.0.1", int(port)))
        t_end = time.perf_counter() + 1.0
        while time.perf_counter() < t_end and link.stats.foreign_datagrams < 300:
            link.poll(0.05)
        assert link.stats.foreign_datagrams >= 300
        assert link.status.mode == HOLD and not link.status.armed  # the fake's, not the forger's
        assert link.autopilot_address == ("127.0.0.1", ap[1])
        n0 = len(px4.setpoints)
        for _ in range(5):
            link.send_rates_thrust((0.0, 0.0, 0.0), 0.0)
        t_end = time.perf_counter() + 1.0
        while time.perf_counter() < t_end and len(px4.setpoints) < n0 + 5:
            time.sleep(0.01)
        assert len(px4.setpoints) >= n0 + 5
        with pytest.raises(BlockingIOError):
            stranger.recvfrom(65535)  # not one datagram went to the stranger
    finally:
        stranger.close()


def test_streams_ticks_and_our_heartbeat(pair):
    link, px4 = pair()
    px4.start()
    link.wait_heartbeat(3.0)
    res = link.request_streams(250.0)
    assert all(r.accepted for r in res.values())
    ids = {mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
           mavlink.MAVLINK_MSG_ID_HIGHRES_IMU}
    assert ids <= set(px4.intervals) and all(px4.intervals[i] == pytest.approx(4000.0) for i in ids)
    assert px4.intervals[mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE] == pytest.approx(20000.0)  # 50 Hz is plenty
    ticks = []
    t_end = time.perf_counter() + 1.5
    while time.perf_counter() < t_end and len(ticks) < 200:
        tick = link.poll(0.1)
        if tick is not None:
            ticks.append(tick)
            link.send_rates_thrust((0.0, 0.0, 0.0), 0.0)  # lockstep: answer each sample
    assert len(ticks) >= 100
    gaps = [t.gap_s for t in ticks[1:]]
    assert np.median(gaps) == pytest.approx(0.004, abs=1e-3)  # vehicle clock, not ours
    last = ticks[-1]
    assert last.state is not None and last.position_age_s <= 0.004 + 1e-9
    assert np.linalg.norm(last.state.acceleration) < 1.0  # at rest on the ground: R f + g e_z ~ 0
    assert link.status.landed_state == 1
    hb = [h for h in px4.heartbeats_rx]
    assert hb and hb[0] == (mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 1, 191)
    assert link.delivered_rate_hz("ATTITUDE_QUATERNION") == pytest.approx(250.0, rel=0.02)
    assert link.rcvbuf_bytes >= 1 << 20


def test_nan_malformed_duplicate_and_foreign_samples_are_dropped(pair):
    link, px4 = pair()
    px4.start()
    link.wait_heartbeat(3.0)
    link.request_streams(250.0)
    px4.inject += ["nan_att", "nan_pos", "bad", "dup", "foreign"]
    ticks = []
    t_end = time.perf_counter() + 1.0
    while time.perf_counter() < t_end:
        tick = link.poll(0.05)
        if tick is not None:
            ticks.append(tick)
            assert tick.state is None or tick.state.is_finite()
            link.send_rates_thrust((0.0, 0.0, 0.0), 0.0)
    s = link.stats
    assert s.dropped_nonfinite >= 2 and s.bad_frames >= 1 and s.dropped_duplicate >= 1 and s.foreign >= 2
    assert len(ticks) > 50
    assert all(t.gap_s > 0 for t in ticks[1:])  # one tick per vehicle instant


def test_commands_retry_with_incrementing_confirmation(pair):
    link, px4 = pair()
    px4.start()
    link.wait_heartbeat(3.0)
    px4.ack_drop = 2
    t0 = time.perf_counter()
    res = link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 4000.0, 0, 0, 0, 0, 0)
    assert res.accepted and res.attempts == 3 and res.name == "ACCEPTED"
    assert 0.9 < time.perf_counter() - t0 < 2.0  # two 0.5 s timeouts
    confs = [c for cmd, c, _ in px4.commands if cmd == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL]
    assert confs == [0, 1, 2]
    px4.ack_drop = 100
    res = link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 4000.0, 0, 0, 0, 0, 0)
    assert res.result is None and res.name == "TIMEOUT" and res.attempts == 4  # first try + 3 retries


def test_set_mode_and_arm_wire_format(pair):
    link, px4 = pair()
    px4.start()
    link.wait_heartbeat(3.0)
    link.request_streams(250.0)
    pc = link.set_mode_async(OFFBOARD)  # no setpoint stream yet: PX4 refuses
    while not pc.done:
        link.poll(0.01)
    assert pc.result.name == "TEMPORARILY_REJECTED"
    cmd, conf, p = px4.commands[-1]
    assert cmd == mavlink.MAV_CMD_DO_SET_MODE and p[:3] == (1.0, 6.0, 0.0)
    # stream a little, then it is accepted
    t_end = time.perf_counter() + 0.3
    while time.perf_counter() < t_end:
        if link.poll(0.05) is not None:
            link.send_rates_thrust((0.0, 0.0, 0.0), 0.0)
    assert link.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3).accepted
    assert (px4.main_mode, px4.sub_mode) == (4, 3)
    px4.arm_reject = 1
    pc = link.arm_async(True)
    while not pc.done:
        link.poll(0.01)
    assert pc.result.name == "TEMPORARILY_REJECTED"
    cmd, _, p = px4.commands[-1]
    assert cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and p[0] == 1.0 and p[1] == 0.0


def test_setpoint_wire_format_and_nan_never_sent(pair):
    link, px4 = pair()
    px4.start()
    link.wait_heartbeat(3.0)
    n0 = len(px4.setpoints)
    link.send_rates_thrust((0.1, -0.2, 0.3), 0.42)
    with pytest.raises(ValueError):
        link.send_rates_thrust((math.nan, 0.0, 0.0), 0.5)
    with pytest.raises(ValueError):
        link.send_rates_thrust((0.0, 0.0, 0.0), math.inf)
    link.send_rates_thrust((0.0, 0.0, 0.0), 1.7)  # clipped to 1
    t_end = time.perf_counter() + 0.5
    while time.perf_counter() < t_end and len(px4.setpoints) < n0 + 2:
        link.poll(0.02)
    sps = px4.setpoints[n0:]
    assert len(sps) == 2
    _, mask, p, q, r, thr = sps[0]
    assert mask == 128 and (p, q, r) == pytest.approx((0.1, -0.2, 0.3)) and thr == pytest.approx(0.42)
    assert sps[1][5] == 1.0
    assert set(px4.setpoint_magic) == {0xFD}  # MAVLink 2 frames
    assert link.stats.setpoints_sent == 2


@pytest.mark.parametrize("same_key,require", [(True, True), (False, True), (False, False)])
def test_signing(pair, same_key, require):
    """The fake autopilot signs everything and acts on correctly signed frames only. With the right key
    both sides hear each other; with a wrong key and require_signed the daemon hears nothing (not even
    heartbeats); without require_signed it does not check (PX4 v1.15 signs nothing) but its own frames,
    signed with the wrong key, are refused by the autopilot."""
    key = bytes(range(32))
    cfg = SigningConfig(key=key if same_key else bytes(32), require_signed=require)
    link, px4 = pair(link_kw={"signing": cfg}, signing_key=key)
    px4.start()
    if not same_key and require:
        with pytest.raises(NoVehicleError):
            link.wait_heartbeat(1.0)
        assert link.stats.bad_frames > 0
        return
    link.wait_heartbeat(3.0)
    t_end = time.perf_counter() + 0.5
    ticks = 0
    while time.perf_counter() < t_end:
        if link.poll(0.05) is not None:
            ticks += 1
    assert ticks > 0
    link.send_heartbeat()
    time.sleep(0.2)
    link.poll(0.01)
    if same_key:
        assert link.stats.bad_frames == 0
        assert px4.heartbeats_rx  # the fake only accepts signed frames
    else:
        assert not px4.heartbeats_rx


def test_signing_key_from_file(tmp_path):
    raw = bytes(range(32))
    (tmp_path / "raw.key").write_bytes(raw)
    (tmp_path / "hex.key").write_text(raw.hex() + "\n")
    (tmp_path / "pass.key").write_text("a passphrase\n")
    assert SigningConfig.from_file(str(tmp_path / "raw.key")).key == raw
    assert SigningConfig.from_file(str(tmp_path / "hex.key")).key == raw
    import hashlib

    assert SigningConfig.from_file(str(tmp_path / "pass.key")).key == hashlib.sha256(b"a passphrase").digest()
    assert SigningConfig(key=raw, require_signed=True).accept_unsigned == frozenset({"RADIO_STATUS"})
    assert SigningConfig(key=raw).accept_unsigned is None
    with pytest.raises(ValueError, match="empty"):
        SigningConfig.from_text("")


def _ticks(link: MavLink, n: int, timeout_s: float = 3.0) -> list:
    ticks = []
    t_end = time.perf_counter() + timeout_s
    while time.perf_counter() < t_end and len(ticks) < n:
        tick = link.poll(0.1)
        if tick is not None:
            ticks.append(tick)
            link.send_rates_thrust((0.0, 0.0, 0.0), 0.0)  # lockstep: answer each sample
    return ticks


def test_slow_position_stream_repeated_samples_are_never_new(pair):
    """PX4 sends LOCAL_POSITION_NED at half the attitude rate (EKF2's filter rate): every other tick has no
    new sample; it is predicted with the IMU from the last one, labelled so, and keeps the sample's age."""
    link, px4 = pair(pos_every=2, answer_timeout_s=0.5)  # (patient lockstep: no sample superseded under load)
    px4.start()
    link.wait_heartbeat(3.0)
    link.request_streams(250.0)
    link.reset_rate_counters()
    ticks = [t for t in _ticks(link, 300) if t.state is not None]
    assert len(ticks) >= 200
    sources = [t.position_source for t in ticks]
    assert set(sources) == {"new", "predicted"}
    assert abs(sources.count("new") - sources.count("predicted")) <= 0.05 * len(sources)
    for prev, cur in zip(ticks, ticks[1:]):
        if cur.t - prev.t < 0.006:  # consecutive vehicle instants (none superseded): a new sample every other
            assert {prev.position_source, cur.position_source} == {"new", "predicted"}, (prev, cur)
        if cur.position_source == "predicted":
            # the sample's own age, vehicle clock (0 when a late attitude sample came after it in one read)
            assert cur.position_age_s in (pytest.approx(0.004, abs=1e-6), pytest.approx(0.0, abs=1e-6))
            if prev.position_source == "new" and prev.position_age_s == 0.0:
                # propagated from the sample the previous tick used as it was: p0 + v0 dt + a dt^2/2
                dt = cur.t - prev.t
                a = cur.state.acceleration
                np.testing.assert_allclose(cur.state.position, prev.state.position + prev.state.velocity * dt +
                                           0.5 * a * dt * dt, atol=1e-9)
                np.testing.assert_allclose(cur.state.velocity, prev.state.velocity + a * dt, atol=1e-9)
        else:
            assert cur.position_age_s == pytest.approx(0.0, abs=1e-6)
    assert link.delivered_rate_hz("LOCAL_POSITION_NED") == pytest.approx(125.0, rel=0.03)
    assert link.delivered_rate_hz("ATTITUDE_QUATERNION") == pytest.approx(250.0, rel=0.03)
    assert link.stats.position_predicted > 90 and link.stats.position_held == 0


def test_hold_mode_holds_repeated_samples(pair):
    link, px4 = pair(link_kw={"position_mode": "hold"}, pos_every=2, answer_timeout_s=0.5)
    px4.start()
    link.wait_heartbeat(3.0)
    link.request_streams(250.0)
    ticks = [t for t in _ticks(link, 120) if t.state is not None]
    assert len(ticks) >= 60
    for prev, cur in zip(ticks, ticks[1:]):
        assert cur.position_source in ("new", "held")
        if cur.position_source == "held":
            assert prev.position_source == "new"
            np.testing.assert_array_equal(cur.state.position, prev.state.position)


@pytest.mark.parametrize("truth", ["send", "unsupported"])
def test_truth_stream_request_and_samples(pair, truth):
    link, px4 = pair(link_kw={"truth": True}, truth=truth)
    px4.start()
    link.wait_heartbeat(3.0)
    res = link.request_streams(250.0)
    assert "HIL_STATE_QUATERNION" in res
    _ticks(link, 150)
    samples = link.pop_truth()
    if truth == "unsupported":
        assert res["HIL_STATE_QUATERNION"].name == "UNSUPPORTED"
        assert samples == [] and all(r.accepted for k, r in res.items() if k != "HIL_STATE_QUATERNION")
        return
    assert res["HIL_STATE_QUATERNION"].accepted
    assert px4.intervals[mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION] == pytest.approx(20000.0)  # 50 Hz, in us
    assert len(samples) >= 20
    for ts in samples:
        assert ts.t * 1000.0 == pytest.approx(round(ts.t * 1000.0), abs=1e-6)  # on the attitude clock (ms)
        np.testing.assert_allclose(ts.ned, 0.0, atol=0.02)  # standing still at the origin
        assert ts.lat_deg == pytest.approx(FakePX4.LAT0, abs=1e-6) and ts.q[0] == pytest.approx(1.0, abs=1e-3)
    gaps = np.diff([ts.t for ts in samples])
    assert np.median(gaps) == pytest.approx(0.020, abs=0.001)


@pytest.mark.parametrize("field,value,kept", [
    ("vx", 999.0, True), ("vx", 1001.0, False), ("x", 9.9e6, True), ("x", 1.1e7, False), ("vz", 3e38, False)])
def test_implausible_position_and_velocity_are_dropped(field, value, kept):
    """A finite float32 can be 3e38: LOCAL_POSITION_NED beyond 1000 m/s or 10,000 km is dropped (counted as
    non-finite), just inside the bounds it is taken."""
    link = MavLink(LinkConfig(url="udpin:127.0.0.1:0", target_system=1)).open()
    try:
        tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        vals = {"x": 0.0, "y": 0.0, "z": 0.0, "vx": 0.0, "vy": 0.0, "vz": 0.0, field: value}
        msg = tx.local_position_ned_encode(1000, vals["x"], vals["y"], vals["z"], vals["vx"], vals["vy"], vals["vz"])
        link.handle_datagram(bytes(msg.pack(tx)), ("127.0.0.1", 14580))
        assert (link.last_position_t is not None) == kept
        assert link.stats.dropped_nonfinite == (0 if kept else 1)
    finally:
        link.close()


def test_a_link_that_must_never_arm_refuses_to():
    """offboard serve's link (forbid_arming): COMPONENT_ARM_DISARM, NAV_TAKEOFF and DO_FLIGHTTERMINATION raise
    before anything is sent; other commands go."""
    from offboard.link import LinkError, MavLink, mavlink

    link = MavLink()
    link.forbid_arming = True
    for cmd in (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF,
                mavlink.MAV_CMD_DO_FLIGHTTERMINATION):
        with pytest.raises(LinkError, match="never arms"):
            link.command_async(cmd, 1.0)
    with pytest.raises(LinkError):
        link.arm_async(True)
    assert link.stats.commands_sent == 0
