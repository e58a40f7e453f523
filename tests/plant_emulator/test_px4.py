"""PX4 behaviour of the emulator, driven without sockets (plant_emulator.px4 + a Vehicle)."""

from __future__ import annotations

import math
import struct

import pytest

from plant_emulator.px4 import (
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
    FrameEncoder,
    NavState,
    ParamStore,
    custom_mode_of,
    mavlink,
    mode_name,
    nav_state_from_custom_mode,
)

from .conftest import IGNORE_ALL, RATES_ONLY, Harness

M = mavlink
ACC, TMP, DEN, UNS, FAIL = (M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED, M.MAV_RESULT_DENIED,
                            M.MAV_RESULT_UNSUPPORTED, M.MAV_RESULT_FAILED)
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = M.MAV_CMD_DO_SET_MODE
NAN = float("nan")


def stream(h: Harness) -> None:
    """A proof-of-life rate setpoint with zero thrust."""
    h.sat(RATES_ONLY, (0, 0, 0), 0.0)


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


# --------------------------------------------------------------------------------------------------
# Identity and heartbeat
# --------------------------------------------------------------------------------------------------


def test_custom_mode_layout() -> None:
    assert custom_mode_of(NavState.OFFBOARD) == 6 << 16
    assert custom_mode_of(NavState.AUTO_LOITER) == (4 << 16) | (3 << 24)
    assert custom_mode_of(NavState.AUTO_LAND) == (4 << 16) | (6 << 24)
    assert custom_mode_of(NavState.AUTO_TAKEOFF) == (4 << 16) | (2 << 24)
    assert custom_mode_of(NavState.POSCTL) == 3 << 16
    for nav in (NavState.OFFBOARD, NavState.AUTO_LOITER, NavState.AUTO_LAND, NavState.AUTO_RTL, NavState.MANUAL):
        assert nav_state_from_custom_mode(custom_mode_of(nav)) == nav
    assert mode_name(NavState.AUTO_LOITER) == "HOLD"


def test_heartbeat_content(harness) -> None:
    h = harness()
    hb = h.last("HEARTBEAT")
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_STANDBY
    assert hb.custom_mode == (4 << 16) | (3 << 24)  # boots in Hold
    assert hb.mavlink_version == 3
    armed_offboard(h)
    h.run(1.01, stream)
    hb = h.last("HEARTBEAT")
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_ACTIVE
    assert (hb.custom_mode >> 16) & 0xFF == 6 and hb.custom_mode >> 24 == 0
    assert hb.base_mode & M.MAV_MODE_FLAG_AUTO_ENABLED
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


def test_sensors_at_rest(harness) -> None:
    h = harness()
    h.run(1.2)
    imu = h.last("HIGHRES_IMU")
    assert imu.zacc == pytest.approx(-9.81, abs=0.3)
    assert abs(imu.xacc) < 0.3 and abs(imu.yacc) < 0.3
    assert imu.fields_updated & 0b111111 == 0b111111  # acc + gyro
    lp = h.last("LOCAL_POSITION_NED")
    assert abs(lp.z) < 0.1
    att = h.last("ATTITUDE_QUATERNION")
    assert att.q1 == pytest.approx(1.0, abs=1e-3)
    ess = h.last("EXTENDED_SYS_STATE")
    assert ess.landed_state == LANDED_ON_GROUND
    # a local z offset like SITL's
    h2 = harness(local_z_offset_m=1.0)
    h2.run(1.2)
    assert h2.last("LOCAL_POSITION_NED").z == pytest.approx(1.0, abs=0.1)


def test_position_streams_wait_for_the_estimator(harness) -> None:
    h = harness(ready_delay_s=1.0)
    h.run(0.9)
    assert not h.of_type("LOCAL_POSITION_NED")
    assert h.of_type("ATTITUDE_QUATERNION")
    h.run(0.3)
    assert h.of_type("LOCAL_POSITION_NED")


# --------------------------------------------------------------------------------------------------
# Arming
# --------------------------------------------------------------------------------------------------


def test_arming_rejected_until_ready_then_accepted(harness) -> None:
    h = harness(ready_delay_s=1.0)
    h.run(0.5)
    assert h.command(ARM, 1) == TMP
    assert any(b"Arming denied" in m.text.encode() for m in h.of_type("STATUSTEXT"))
    h.run(0.6)
    assert h.command(ARM, 1) == ACC
    assert h.px4.armed
    assert h.command(ARM, 1) == ACC  # already armed: not changed, accepted
    assert h.command(ARM, 0) == ACC  # on the ground: disarm is fine
    assert not h.px4.armed
    assert h.command(ARM, 0) == ACC  # already disarmed


def test_disarm_refused_in_flight_unless_forced(harness) -> None:
    h = harness()
    armed_offboard(h)
    climb(h, -3.0, 5.0)
    assert h.px4.landed_state == LANDED_IN_AIR
    assert h.command(ARM, 0) == TMP
    assert any("not landed" in m.text for m in h.of_type("STATUSTEXT"))
    assert h.px4.armed
    assert h.command(ARM, 0, 2989) == TMP  # the force-ARM magic does not force a disarm
    assert h.command(ARM, 0, 21196) == ACC
    assert not h.px4.armed


def test_arm_with_nan_params_and_bad_param1(harness) -> None:
    h = harness()
    h.run(1.1)
    assert h.command(ARM, 1, NAN, NAN, NAN, NAN, NAN, NAN) == ACC  # MAVSDK leaves unset params NaN
    assert h.command(ARM, 0, NAN, NAN, NAN, NAN, NAN, NAN) == ACC
    # PX4: "Unsupported ARM_DISARM param" and no ack at all
    assert h.command(ARM, NAN) is None
    assert h.command(ARM, 0.5 + 1.5) is None
    assert not h.px4.armed


def test_auto_disarm_preflight(harness) -> None:
    h = harness()
    h.run(1.1)
    assert h.command(ARM, 1) == ACC
    h.run(9.5)
    assert h.px4.armed
    h.run(0.6)
    assert not h.px4.armed
    assert any("preflight" in m.text for m in h.of_type("STATUSTEXT"))


def test_auto_disarm_preflight_parameter(harness) -> None:
    h = harness(params={"COM_DISARM_PRFLT": 3.0})
    h.run(1.1)
    assert h.command(ARM, 1) == ACC
    h.run(3.1)
    assert not h.px4.armed


# --------------------------------------------------------------------------------------------------
# Modes
# --------------------------------------------------------------------------------------------------


def test_offboard_needs_a_fresh_stream_when_armed(harness) -> None:
    h = harness()
    h.run(1.1)
    assert h.command(ARM, 1) == ACC  # in Hold, on the ground
    assert h.command(SET_MODE, 1, 6) == TMP  # no setpoints yet
    assert h.px4.mode == "HOLD"
    h.run(0.3, stream)
    assert h.command(SET_MODE, 1, 6) == ACC
    assert h.px4.mode == "OFFBOARD"


def test_offboard_disarmed_is_accepted_but_arming_needs_the_stream(harness) -> None:
    # UserModeIntention::change allows every mode change while disarmed
    h = harness()
    h.run(1.1)
    assert h.command(SET_MODE, 1, 6) == ACC
    assert h.px4.mode == "OFFBOARD"
    assert h.command(ARM, 1) == TMP
    h.run(0.2, stream)
    assert h.command(ARM, 1) == ACC


def test_stream_older_than_com_of_loss_t_is_not_fresh(harness) -> None:
    h = harness()
    h.run(1.1, stream)
    assert h.command(ARM, 1) == ACC
    h.run(1.05)  # stream stopped for longer than COM_OF_LOSS_T = 1 s
    assert h.command(SET_MODE, 1, 6) == TMP
    h.sat(RATES_ONLY, (0, 0, 0), 0.0)
    assert h.command(SET_MODE, 1, 6) == ACC


def test_set_mode_param_semantics(harness) -> None:
    h = harness()
    h.run(1.1)
    # the packed custom_mode word in param2 is wrong: PX4 casts it to uint8 (0) -> accepted, no change
    assert h.command(SET_MODE, 1, 6 << 16) == ACC
    assert h.px4.mode == "HOLD"
    # unknown main mode: accepted without effect (Commander leaves desired_nav_state unset)
    assert h.command(SET_MODE, 1, 9) == ACC
    assert h.px4.mode == "HOLD"
    # unknown AUTO sub mode: TEMPORARILY_REJECTED
    assert h.command(SET_MODE, 1, 4, 7) == TMP
    # AUTO without sub mode -> mission; disarmed: accepted, but arming then refused (no mission)
    assert h.command(SET_MODE, 1, 4, 0) == ACC
    assert h.px4.mode == "MISSION"
    assert h.command(ARM, 1) == TMP
    assert h.command(SET_MODE, 1, 4, 3, NAN, NAN, NAN, NAN) == ACC
    assert h.px4.mode == "HOLD"
    # armed, manual modes cannot run without RC
    assert h.command(ARM, 1) == ACC
    for main in (1, 2, 3, 5, 7):
        assert h.command(SET_MODE, 1, main) == TMP
    assert h.px4.mode == "HOLD"
    # base mode only (no custom flag): MANUAL_INPUT|STABILIZE -> STAB, rejected while armed
    assert h.command(SET_MODE, M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED) == TMP


def test_set_mode_message(harness) -> None:
    h = harness()
    h.run(1.1)
    replies = h.send(h.tx.set_mode_encode(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (6 << 24)))
    assert [r.result for r in replies if r.get_type() == "COMMAND_ACK" and r.command == SET_MODE] == [ACC]
    assert h.px4.mode == "LAND"
    h.send(h.tx.set_mode_encode(7, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (3 << 24)))  # other system
    assert h.px4.mode == "LAND"


def test_unknown_command_and_targets(harness) -> None:
    h = harness()
    h.run(1.1)
    assert h.command(M.MAV_CMD_DO_SET_SERVO, 1, 1500) == UNS
    assert h.command(31000) == UNS
    # addressed to another system / component: ignored, no ack (PX4 >= 1.14)
    assert h.command(ARM, 1, target=(2, 1)) is None
    assert h.command(ARM, 1, target=(1, 5)) is None
    assert not h.px4.armed
    # broadcast target_system 0 is not accepted for ordinary commands ...
    assert h.command(ARM, 1, target=(0, 0)) is None
    # ... but it is for REQUEST_AUTOPILOT_CAPABILITIES
    replies = h.send(h.tx.command_long_encode(0, 0, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 0, 1, 0, 0, 0, 0, 0, 0))
    assert any(r.get_type() == "AUTOPILOT_VERSION" for r in replies)
    # target_component 0 (all) is fine
    assert h.command(ARM, 1, target=(1, 0)) == ACC


def test_command_int(harness) -> None:
    h = harness()
    h.run(1.1)
    h.send(h.tx.command_int_encode(1, 1, 0, SET_MODE, 0, 0, 1, 4, 6, 0, 0, 0, 0))
    assert h.px4.mode == "LAND"
    replies = h.send(h.tx.command_int_encode(1, 1, 0, ARM, 0, 0, 1, 0, 0, 0, 0x7FF80000, 0x7FF80000, 0))
    assert [r.result for r in replies if r.get_type() == "COMMAND_ACK"] == [DEN]  # NaN sent as int


# --------------------------------------------------------------------------------------------------
# SET_ATTITUDE_TARGET
# --------------------------------------------------------------------------------------------------


def test_rates_are_applied_only_in_offboard(harness) -> None:
    h = harness()
    h.run(1.1)
    assert h.command(ARM, 1) == ACC  # Hold on the ground: idle
    h.sat(RATES_ONLY, (0.5, 0.0, 0.0), 0.8)
    h.run(0.1)
    assert h.vehicle.thrust_cmd_n == pytest.approx(0.0)
    assert h.px4.offboard_available(h.t)  # but it is a proof of life
    assert h.command(SET_MODE, 1, 6) == ACC
    h.sat(RATES_ONLY, (0.0, 0.0, 0.0), 0.8)
    assert h.vehicle.thrust_cmd_n == pytest.approx(0.8 * 20.0, rel=1e-3)  # SIH: 4 x 5 N, linear


def test_type_mask_semantics(harness) -> None:
    h = harness()
    armed_offboard(h)
    h.sat(RATES_ONLY, (0, 0, 0), 0.3)
    assert h.px4._thrust01 == pytest.approx(0.3)
    pol = h.px4._last_pol
    h.run(0.05)
    # THROTTLE_IGNORE in rate mode: ignored (newer PX4), not even a proof of life
    h.sat(RATES_ONLY | M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE, (0, 0, 0), 0.9)
    assert h.px4._thrust01 == pytest.approx(0.3)
    assert h.px4._last_pol == pol
    # roll rate ignored and attitude ignored: neither mode -> nothing
    h.sat(RATES_ONLY | M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE, (0, 0, 0), 0.9)
    assert h.px4._thrust01 == pytest.approx(0.3) and h.px4._last_pol == pol
    h.sat(IGNORE_ALL, (0, 0, 0), 0.9)
    assert h.px4._last_pol == pol
    # yaw rate ignored: still rate mode, yaw holds the measured rate
    h.sat(RATES_ONLY | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE, (0.1, 0.2, 5.0), 0.4)
    assert h.px4._thrust01 == pytest.approx(0.4)
    assert h.px4._rates_cmd[:2] == pytest.approx((0.1, 0.2))
    assert abs(h.px4._rates_cmd[2]) < 0.1
    # NaN in a used field: the setpoint is ignored (the previous one stays)
    h.sat(RATES_ONLY, (NAN, 0, 0), 0.9)
    h.sat(RATES_ONLY, (0, 0, 0), NAN)
    assert h.px4._thrust01 == pytest.approx(0.4)
    # thrust is clipped to 0..1
    h.sat(RATES_ONLY, (0, 0, 0), 1.7)
    assert h.px4._thrust01 == 1.0
    # wrong target: ignored; target 0 (broadcast) accepted for setpoints
    h.sat(RATES_ONLY, (0, 0, 0), 0.2, target=(3, 1))
    assert h.px4._thrust01 == 1.0
    h.sat(RATES_ONLY, (0, 0, 0), 0.2, target=(0, 0))
    assert h.px4._thrust01 == pytest.approx(0.2)


def test_attitude_mode_wins_when_bit_128_is_clear(harness) -> None:
    h = harness()
    armed_offboard(h)
    roll = 0.2
    q = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)

    def att(hh: Harness) -> None:
        hh.sat(0, (3.0, 3.0, 3.0), 0.55, q=q)  # rates given too: attitude wins
    h.run(2.0, att, 0.004)
    st = h.vehicle.state
    w, x, y, z = st.quaternion
    est_roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    assert est_roll == pytest.approx(roll, abs=0.03)
    assert max(abs(c) for c in st.body_rates) < 0.3


def test_fwdextsp_and_generic_type(harness) -> None:
    h = harness(params={"MAV_FWDEXTSP": 0})
    h.run(1.1, stream)
    assert not h.px4.offboard_available(h.t)
    h2 = harness(params={"MAV_TYPE": 0})
    armed_offboard(h2)
    h2.sat(RATES_ONLY, (0, 0, 0), 0.8)
    assert h2.px4._thrust01 == 0.0  # MAV_TYPE_GENERIC drops the thrust
    assert h2.last("HEARTBEAT").type == 0


def test_position_target_local_ned(harness) -> None:
    h = harness()
    h.run(1.1)

    def pos(hh: Harness) -> None:
        hh.send(hh.tx.set_position_target_local_ned_encode(0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000,
                                                           1.0, -1.0, -2.0, 0, 0, 0, 0, 0, 0, 0, 0))
    h.run(0.2, pos)
    assert h.command(SET_MODE, 1, 6) == ACC
    assert h.command(ARM, 1) == ACC
    h.run(10.0, pos)
    p = h.vehicle.state.position
    assert p == pytest.approx([1.0, -1.0, -2.0], abs=0.15)


# --------------------------------------------------------------------------------------------------
# Failsafes, landing, take-off
# --------------------------------------------------------------------------------------------------


def test_offboard_loss_holds_position(harness) -> None:
    h = harness()
    armed_offboard(h)
    climb(h, -3.0, 6.0)
    p0 = h.vehicle.state.position.copy()
    h.run(0.9)
    assert h.px4.mode == "OFFBOARD"  # last setpoint still in effect until COM_OF_LOSS_T
    h.run(0.2)
    assert h.px4.mode == "HOLD" and h.px4.failsafe
    assert any("offboard" in m.text for m in h.of_type("STATUSTEXT"))
    assert h.last("HEARTBEAT").system_status in (M.MAV_STATE_ACTIVE, M.MAV_STATE_CRITICAL)
    h.run(5.0)
    p1 = h.vehicle.state.position
    assert abs(p1[2] - p0[2]) < 0.6 and math.hypot(p1[0] - p0[0], p1[1] - p0[1]) < 0.6
    assert h.last("HEARTBEAT").system_status == M.MAV_STATE_CRITICAL
    assert h.px4.armed and h.px4.landed_state == LANDED_IN_AIR
    # proof of life again + a mode change back to OFFBOARD clears the failsafe
    h.run(0.2, lambda hh: hh.sat(RATES_ONLY, (0, 0, 0), 0.49))
    assert h.command(SET_MODE, 1, 6) == ACC
    assert h.px4.mode == "OFFBOARD" and not h.px4.failsafe


def test_offboard_loss_land_option_and_auto_disarm(harness) -> None:
    h = harness(params={"COM_OBL_RC_ACT": 4, "COM_FAIL_ACT_T": 1.0})
    armed_offboard(h)
    climb(h, -2.0, 5.0)
    h.run(1.2)
    assert h.px4.mode == "HOLD"  # COM_FAIL_ACT_T: hold first
    h.run(1.0)
    assert h.px4.mode == "LAND"
    h.run(1.0)
    assert h.px4.landed_state == LANDED_LANDING
    vz = h.vehicle.state.velocity[2]
    assert vz == pytest.approx(0.7, abs=0.25)
    t_land = h.t
    while h.px4.landed_state != LANDED_ON_GROUND and h.t < t_land + 8.0:
        h.run(0.1)
    assert h.px4.landed_state == LANDED_ON_GROUND
    assert h.px4.armed  # COM_DISARM_LAND = 2 s after the landing
    h.run(1.8)
    assert h.px4.armed
    h.run(0.4)
    assert not h.px4.armed
    assert any("landing" in m.text for m in h.of_type("STATUSTEXT"))


def test_land_detection_delay_after_thrust_cut(harness) -> None:
    h = harness()
    armed_offboard(h)
    h.run(0.5, lambda hh: hh.sat(RATES_ONLY, (0, 0, 0), 0.3))  # on the ground, not enough to lift
    assert h.px4.landed_state == LANDED_IN_AIR  # PX4's land detector: thrust above "low" -> not landed
    assert h.command(ARM, 0) == TMP
    t_cut = h.t
    while h.px4.landed_state != LANDED_ON_GROUND and h.t < t_cut + 5:
        h.run(0.02, lambda hh: hh.sat(RATES_ONLY, (0, 0, 0), 0.0))
    delay = h.t - t_cut
    assert 0.8 <= delay <= 1.6
    assert h.command(ARM, 0) == ACC


def test_takeoff_and_land_commands(harness) -> None:
    h = harness()
    h.run(1.1)
    assert h.command(M.MAV_CMD_NAV_TAKEOFF) == ACC
    assert h.px4.mode == "TAKEOFF"
    assert h.command(ARM, 1) == ACC
    h.run(1.0)
    assert h.px4.landed_state == LANDED_TAKEOFF
    h.run(5.0)
    assert h.px4.mode == "HOLD"
    alt = -h.vehicle.state.position[2]
    assert alt == pytest.approx(2.5, abs=0.3)
    assert h.command(M.MAV_CMD_NAV_LAND) == ACC
    h.run(1.0)
    assert h.px4.landed_state == LANDED_LANDING
    h.run(10.0)
    assert not h.px4.armed
    assert -h.vehicle.state.position[2] < 0.05


# --------------------------------------------------------------------------------------------------
# Parameters, TIMESYNC, messages on request, stream intervals
# --------------------------------------------------------------------------------------------------


def test_param_store_bytewise_int() -> None:
    ps = ParamStore()
    wire = ps.wire_value("COM_OBL_RC_ACT")
    assert struct.unpack("<i", struct.pack("<f", wire))[0] == 5
    ps.set_from_wire("COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 4))[0])
    assert ps["COM_OBL_RC_ACT"] == 4
    ps.set_from_wire("COM_OF_LOSS_T", 0.5)
    assert ps["COM_OF_LOSS_T"] == 0.5
    with pytest.raises(KeyError):
        ps.set("NOPE", 1)


def test_param_protocol(harness) -> None:
    h = harness()
    hover = h.px4.params["MPC_THR_HOVER"]
    assert hover == pytest.approx(0.4905, abs=1e-3)  # 9.81 N of 20 N, linear curve
    replies = h.send(h.tx.param_request_list_encode(1, 1))
    values = [r for r in replies if r.get_type() == "PARAM_VALUE"]
    assert len(values) == len(h.px4.params) == values[0].param_count
    assert sorted(v.param_index for v in values) == list(range(len(values)))
    by_name = {v.param_id: v for v in values}
    assert {"COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_DISARM_LAND", "COM_DISARM_PRFLT", "MPC_THR_HOVER",
            "THR_MDL_FAC", "MAV_FWDEXTSP", "MAV_TYPE", "SYS_AUTOSTART"} <= set(by_name)
    assert by_name["COM_OBL_RC_ACT"].param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", by_name["MAV_TYPE"].param_value))[0] == 2
    assert by_name["COM_OF_LOSS_T"].param_type == M.MAV_PARAM_TYPE_REAL32
    # read by name and by index
    r = h.send(h.tx.param_request_read_encode(1, 1, b"COM_DISARM_LAND", -1))
    assert r[0].param_value == pytest.approx(2.0)
    idx = r[0].param_index
    r = h.send(h.tx.param_request_read_encode(1, 1, b"", idx))
    assert r[0].param_id == "COM_DISARM_LAND"
    # set: echoed, used
    r = h.send(h.tx.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.5, M.MAV_PARAM_TYPE_REAL32))
    assert r[0].get_type() == "PARAM_VALUE" and r[0].param_value == 0.5
    assert h.px4.params["COM_OF_LOSS_T"] == 0.5
    four = struct.unpack("<f", struct.pack("<i", 4))[0]
    r = h.send(h.tx.param_set_encode(1, 1, b"COM_OBL_RC_ACT", four, M.MAV_PARAM_TYPE_INT32))
    assert h.px4.params["COM_OBL_RC_ACT"] == 4
    # NaN float: refused, old value echoed
    r = h.send(h.tx.param_set_encode(1, 1, b"COM_OF_LOSS_T", NAN, M.MAV_PARAM_TYPE_REAL32))
    assert r[0].param_value == 0.5
    # unknown name: no PARAM_VALUE, a STATUSTEXT
    r = h.send(h.tx.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32))
    assert [x.get_type() for x in r] == ["STATUSTEXT"]
    # wrong system: ignored
    assert h.send(h.tx.param_request_list_encode(9, 1)) == []
    r = h.send(h.tx.param_request_read_encode(1, 1, b"_HASH_CHECK", -1))
    assert r[0].param_id == "_HASH_CHECK" and r[0].param_type == M.MAV_PARAM_TYPE_UINT32


def test_timesync_and_ping(harness) -> None:
    h = harness()
    h.run(0.5)
    r = h.send(h.tx.timesync_encode(0, 987654321))
    assert r[0].get_type() == "TIMESYNC" and r[0].ts1 == 987654321
    assert r[0].tc1 == pytest.approx(h.t * 1e9, abs=1e6)
    assert h.send(h.tx.timesync_encode(5, 1)) == []  # a reply to our own request: nothing to answer
    r = h.send(h.tx.ping_encode(42, 7, 0, 0))
    assert r[0].get_type() == "PING" and r[0].seq == 7 and r[0].target_system == 255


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
    assert r[0].get_type() == "HOME_POSITION" and abs(r[0].z) < 0.1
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


def test_sensor_dropout_hook() -> None:
    h = Harness()
    h.px4.stream_suppressed = lambda name, t: name == "LOCAL_POSITION_NED" and 2.0 <= t < 3.0
    h.run(4.0)
    times = [m.time_boot_ms / 1000 for m in h.of_type("LOCAL_POSITION_NED")]
    assert not [t for t in times if 2.0 <= t < 3.0]
    assert [t for t in times if t > 3.0] and [t for t in times if 1.0 < t < 2.0]


def test_empty_mission_plan(harness) -> None:
    h = harness()
    r = h.send(h.tx.mission_request_list_encode(1, 1, 0))
    assert r[0].get_type() == "MISSION_COUNT" and r[0].count == 0 and r[0].target_system == 255
    r = h.send(h.tx.mission_count_encode(1, 1, 3, 0))
    assert r[0].get_type() == "MISSION_ACK" and r[0].type == M.MAV_MISSION_UNSUPPORTED
    r = h.send(h.tx.mission_clear_all_encode(1, 1, 0))
    assert r[0].type == M.MAV_MISSION_ACCEPTED
