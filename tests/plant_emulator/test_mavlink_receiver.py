"""mavlink_receiver: command dispatch and target checks, SET_ATTITUDE_TARGET's type_mask rules, TIMESYNC, PING and
the empty mission plan (plant_emulator.mavlink_receiver, mavlink_mission)."""

from __future__ import annotations

import pytest

from .conftest import (
    ACC,
    ARM,
    DEN,
    IGNORE_ALL,
    NAN,
    RATES_ONLY,
    SET_MODE,
    UNS,
    M,
    armed_offboard,
    stream,
)

# --------------------------------------------------------------------------------------------------
# Commands
# --------------------------------------------------------------------------------------------------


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
    assert h.vehicle.thrust_cmd_n == pytest.approx(0.001 * 20.0)  # Hold's idle: PositionControl's least thrust
    assert h.px4.offboard_available(h.t)  # but it is a proof of life
    assert h.command(SET_MODE, 1, 6) == ACC
    h.sat(RATES_ONLY, (0.0, 0.0, 0.0), 0.8)
    assert h.vehicle.thrust_cmd_n == pytest.approx(0.8 * 20.0, rel=1e-3)  # SIH: 4 x 5 N, linear


def test_type_mask_semantics(harness) -> None:
    h = harness()
    armed_offboard(h)
    h.sat(RATES_ONLY, (0, 0, 0), 0.3)
    assert h.px4.output.thrust01 == pytest.approx(0.3)
    pol = h.px4.commander.last_proof_of_life
    h.run(0.05)
    # THROTTLE_IGNORE in rate mode: ignored (newer PX4), not even a proof of life
    h.sat(RATES_ONLY | M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE, (0, 0, 0), 0.9)
    assert h.px4.output.thrust01 == pytest.approx(0.3)
    assert h.px4.commander.last_proof_of_life == pol
    # roll rate ignored and attitude ignored: neither mode -> nothing
    h.sat(RATES_ONLY | M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE, (0, 0, 0), 0.9)
    assert h.px4.output.thrust01 == pytest.approx(0.3) and h.px4.commander.last_proof_of_life == pol
    h.sat(IGNORE_ALL, (0, 0, 0), 0.9)
    assert h.px4.commander.last_proof_of_life == pol
    # yaw rate ignored: still rate mode, yaw holds the measured rate
    h.sat(RATES_ONLY | M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE, (0.1, 0.2, 5.0), 0.4)
    assert h.px4.output.thrust01 == pytest.approx(0.4)
    assert h.px4.output.rates[:2] == pytest.approx((0.1, 0.2))
    assert abs(h.px4.output.rates[2]) < 0.1
    # NaN in a used field: the setpoint is ignored (the previous one stays)
    h.sat(RATES_ONLY, (NAN, 0, 0), 0.9)
    h.sat(RATES_ONLY, (0, 0, 0), NAN)
    assert h.px4.output.thrust01 == pytest.approx(0.4)
    # thrust is clipped to 0..1
    h.sat(RATES_ONLY, (0, 0, 0), 1.7)
    assert h.px4.output.thrust01 == 1.0
    # wrong target: ignored; target 0 (broadcast) accepted for setpoints
    h.sat(RATES_ONLY, (0, 0, 0), 0.2, target=(3, 1))
    assert h.px4.output.thrust01 == 1.0
    h.sat(RATES_ONLY, (0, 0, 0), 0.2, target=(0, 0))
    assert h.px4.output.thrust01 == pytest.approx(0.2)


def test_fwdextsp_and_generic_type(harness) -> None:
    h = harness(params={"MAV_FWDEXTSP": 0})
    h.run(1.1, stream)
    assert not h.px4.offboard_available(h.t)
    h2 = harness(params={"MAV_TYPE": 0})
    armed_offboard(h2)
    h2.sat(RATES_ONLY, (0, 0, 0), 0.8)
    assert h2.px4.output.thrust01 == 0.0  # MAV_TYPE_GENERIC drops the thrust
    assert h2.last("HEARTBEAT").type == 0


# --------------------------------------------------------------------------------------------------
# TIMESYNC, PING, mission
# --------------------------------------------------------------------------------------------------


def test_timesync_and_ping(harness) -> None:
    h = harness()
    h.run(0.5)
    r = h.send(h.tx.timesync_encode(0, 987654321))
    assert r[0].get_type() == "TIMESYNC" and r[0].ts1 == 987654321
    assert r[0].tc1 == pytest.approx(h.t * 1e9, abs=1e6)
    assert h.send(h.tx.timesync_encode(5, 1)) == []  # a reply to our own request: nothing to answer
    r = h.send(h.tx.ping_encode(42, 7, 0, 0))
    assert r[0].get_type() == "PING" and r[0].seq == 7 and r[0].target_system == 255


def test_empty_mission_plan(harness) -> None:
    h = harness()
    r = h.send(h.tx.mission_request_list_encode(1, 1, 0))
    assert r[0].get_type() == "MISSION_COUNT" and r[0].count == 0 and r[0].target_system == 255
    r = h.send(h.tx.mission_count_encode(1, 1, 3, 0))
    assert r[0].get_type() == "MISSION_ACK" and r[0].type == M.MAV_MISSION_UNSUPPORTED
    r = h.send(h.tx.mission_clear_all_encode(1, 1, 0))
    assert r[0].type == M.MAV_MISSION_ACCEPTED
