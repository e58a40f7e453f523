"""commander: nav states and custom_mode, arming and its refusals, mode changes, the offboard-loss failsafe and
auto-disarm (plant_emulator.commander), driven without sockets."""

from __future__ import annotations

import math

import pytest

from plant_emulator.px4 import (
    LANDED_IN_AIR,
    LANDED_LANDING,
    LANDED_ON_GROUND,
    NavState,
    custom_mode_of,
    mode_name,
    nav_state_from_custom_mode,
)

from .conftest import (
    ACC,
    ARM,
    NAN,
    RATES_ONLY,
    SET_MODE,
    TMP,
    M,
    armed_offboard,
    climb,
    stream,
)

# --------------------------------------------------------------------------------------------------
# Nav states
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


# --------------------------------------------------------------------------------------------------
# Arming
# --------------------------------------------------------------------------------------------------


def test_arming_rejected_until_ready_then_accepted(harness) -> None:
    h = harness(estimator_startup_s=1.0)
    h.run(0.5)
    assert h.command(ARM, 1) == TMP
    # PX4 v1.15's Commander::arm text for a failed HealthAndArmingChecks::canArm (EKF2 not ready yet), in the
    # 50 characters a STATUSTEXT carries
    assert [m.text for m in h.of_type("STATUSTEXT") if m.text.startswith("Arming")] == \
        ["Arming denied: Resolve system health failures first"[:50]]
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


# --------------------------------------------------------------------------------------------------
# Failsafes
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
