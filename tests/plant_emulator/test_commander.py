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
    Joystick,
    M,
    armed_offboard,
    climb,
    posctl_takeoff,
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
    assert "Failsafe activated" in h.statustexts()  # failsafe/framework.cpp notifyUser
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
    """COM_OBL_RC_ACT 4: Land at once. The offboard loss is a mode fallback (Failsafe::checkModeFallback),
    added with UserTakeoverAllowed::Always: no COM_FAIL_ACT_T hold before it, unlike the other failsafes."""
    h = harness(params={"COM_OBL_RC_ACT": 4, "COM_FAIL_ACT_T": 1.0})
    armed_offboard(h)
    climb(h, -2.0, 5.0)
    h.run(1.2)
    assert h.px4.mode == "LAND" and h.px4.failsafe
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


# --------------------------------------------------------------------------------------------------
# A pilot's sticks: manual modes, arming checks, the failsafes with and without them
# --------------------------------------------------------------------------------------------------


def test_position_mode_needs_manual_control_when_armed(harness) -> None:
    """UserModeIntention::change while armed needs canRun: the manual modes need manual control (modeCheck);
    disarmed every change is accepted, but arming in POSCTL then needs the sticks."""
    h = harness()
    h.run(1.1)
    assert h.command(SET_MODE, 1, 3) == ACC  # disarmed: accepted
    assert h.command(ARM, 1) == TMP  # no manual control: cannot arm in Position
    assert h.command(SET_MODE, 1, 4, 3) == ACC
    assert h.command(ARM, 1) == ACC
    assert h.command(SET_MODE, 1, 3) == TMP
    assert "Switching to Position is currently not available" in h.statustexts()
    js = Joystick()
    h.run(0.3, js, 0.05)
    assert h.command(SET_MODE, 1, 3) == ACC and h.px4.mode == "POSCTL"
    assert h.command(SET_MODE, 1, 5) == TMP  # Acro is not emulated: it never runs


@pytest.mark.parametrize(("main", "z", "result", "text"), [
    (3, 650, TMP, "Arming denied: throttle above center"),  # POSCTL: climb rate -> throttle > 0.2 refused
    (3, 600, ACC, None),
    (2, 700, TMP, "Arming denied: throttle above center"),  # ALTCTL too
    (7, 500, TMP, "Arming denied: high throttle"),  # Stabilized: throttle must be low (< -0.8)
    (7, 50, ACC, None),
])
def test_arming_throttle_checks_in_manual_modes(harness, main: int, z: int, result: int, text: str | None) -> None:
    h = harness()
    h.run(1.1, Joystick(z=z), 0.05)
    assert h.command(SET_MODE, 1, main) == ACC
    assert h.command(ARM, 1) == result
    if text is not None:
        assert text in h.statustexts()
    else:
        assert h.px4.armed


def _hover_offboard_with_sticks(h, js) -> None:
    """Take off with the sticks in POSCTL, then stream rate setpoints (an altitude hold) and switch to OFFBOARD."""
    posctl_takeoff(h, js, 2.0)
    h.run(2.0, js, 0.05)

    def hold(hh) -> None:
        st = hh.vehicle.state
        thr = 0.49 + 0.12 * (st.position[2] + 2.0) + 0.08 * st.velocity[2]
        hh.sat(RATES_ONLY, (0, 0, 0), min(max(thr, 0.0), 1.0))
    js.also = hold
    h.run(0.5, js, 0.02)
    assert h.command(SET_MODE, 1, 6) == ACC
    h.run(1.0, js, 0.02)
    assert h.px4.mode == "OFFBOARD" and not h.px4.failsafe


def test_offboard_loss_falls_back_to_position_and_returns_when_setpoints_resume(harness) -> None:
    """COM_OBL_RC_ACT 0 with the sticks present: at COM_OF_LOSS_T the nav state becomes POSCTL while the user's
    intention stays OFFBOARD (failsafe: HEARTBEAT CRITICAL, CURRENT_MODE intended OFFBOARD); the pilot's
    centred sticks hold the vehicle; the first setpoint after the stall clears the fallback
    (ClearCondition::WhenConditionClears) and PX4 is back in OFFBOARD by itself, as on PX4 SITL."""
    h = harness(params={"COM_OBL_RC_ACT": 0})
    js = Joystick()
    _hover_offboard_with_sticks(h, js)
    hold = js.also
    js.also = None
    t_stop = h.px4.commander.last_proof_of_life
    h.run(t_stop + 0.99 - h.t, js, 0.02)
    assert h.px4.mode == "OFFBOARD"
    h.run(0.02, js, 0.02)
    assert h.px4.mode == "POSCTL" and h.px4.user_nav == NavState.OFFBOARD and h.px4.failsafe
    assert "Failsafe activated" in h.statustexts()
    z0 = h.vehicle.state.position[2]
    h.run(1.5, js, 0.05)
    assert abs(h.vehicle.state.position[2] - z0) < 0.3  # Position mode holds with the centred sticks
    hb = h.last("HEARTBEAT")
    assert hb.system_status == M.MAV_STATE_CRITICAL and (hb.custom_mode >> 16) & 0xFF == 3
    cm = h.last("CURRENT_MODE")
    assert cm.custom_mode == custom_mode_of(NavState.POSCTL) and cm.intended_custom_mode == custom_mode_of(
        NavState.OFFBOARD)
    js.also = hold
    h.run(0.02, js, 0.02)
    assert h.px4.mode == "OFFBOARD" and not h.px4.failsafe  # back at the first setpoints
    h.run(1.1, js, 0.05)
    assert h.last("HEARTBEAT").system_status == M.MAV_STATE_ACTIVE


def test_offboard_loss_fallback_without_sticks_descends(harness) -> None:
    """COM_OBL_RC_ACT 0 without manual control: the fallback still reports POSCTL (modeCanRun does not check
    manual control; the stick-loss failsafe is ignored because the sticks were missing at arming), but the
    Position task cannot activate without sticks: FlightTaskDescend lands at MPC_LAND_SPEED, level, and the
    vehicle auto-disarms after the landing."""
    h = harness(params={"COM_OBL_RC_ACT": 0})
    armed_offboard(h)
    climb(h, -2.0, 5.0)
    h.run(1.2)
    assert h.px4.mode == "POSCTL" and h.px4.failsafe and h.px4.user_nav == NavState.OFFBOARD
    h.run(1.0)
    assert h.vehicle.state.velocity[2] == pytest.approx(0.7, abs=0.1)
    assert h.last("ATTITUDE_TARGET").thrust > 0.3
    while h.px4.armed and h.t < 20.0:
        h.run(0.2)
    assert not h.px4.armed and -h.vehicle.state.position[2] < 0.05
    assert any("Disarmed by landing" in t for t in h.statustexts())


def test_offboard_loss_hold_and_return(harness) -> None:
    """COM_OBL_RC_ACT 5 (the emulator's default): Hold, and back to OFFBOARD with the setpoints."""
    h = harness()
    armed_offboard(h)
    climb(h, -2.0, 5.0)
    h.run(1.05)
    assert h.px4.mode == "HOLD" and h.px4.failsafe
    h.sat(RATES_ONLY, (0, 0, 0), 0.49)
    h.run(0.004)
    assert h.px4.mode == "OFFBOARD" and not h.px4.failsafe


def test_stick_loss_holds_then_returns_and_stays_until_a_mode_change(harness) -> None:
    """Manual control lost in POSCTL: NAV_RCL_ACT 2 (Return) after COM_FAIL_ACT_T in Hold; Return clears
    OnModeChangeOrDisarm: with the sticks back PX4 stays in Return until the pilot switches mode. PX4 SITL did
    the same."""
    h = harness(params={"COM_FAIL_ACT_T": 2.0})
    js = Joystick()
    posctl_takeoff(h, js, 2.0)
    h.run(2.0, js, 0.05)
    js.on = False
    t_last = h.px4.manual_control.setpoint.timestamp_sample
    h.run(t_last + 0.55 - h.t)
    assert h.px4.mode == "POSCTL"
    h.run(0.1)
    assert h.px4.mode == "HOLD" and h.px4.failsafe and h.px4.user_nav == NavState.POSCTL
    assert "Failsafe activated: entering Hold for 2 seconds" in h.statustexts()
    h.run(1.9)
    assert h.px4.mode == "HOLD"
    h.run(0.2)
    assert h.px4.mode == "RTL"
    js.on = True
    h.run(1.0, js, 0.05)
    assert h.px4.mode == "RTL" and h.px4.failsafe
    assert h.command(SET_MODE, 1, 3) == ACC
    assert h.px4.mode == "POSCTL" and not h.px4.failsafe


@pytest.mark.parametrize(("except_bits", "failsafe"), [(0, True), (4, False)])
def test_stick_loss_in_offboard_and_com_rcl_except(harness, except_bits: int, failsafe: bool) -> None:
    """A pilot who took off and handed over to OFFBOARD loses the sticks: the stick-loss failsafe applies in
    OFFBOARD too unless COM_RCL_EXCEPT has bit 2."""
    h = harness(params={"COM_RCL_EXCEPT": except_bits})
    js = Joystick()
    _hover_offboard_with_sticks(h, js)
    js.on = False
    h.run(1.0, js, 0.02)
    assert h.px4.failsafe is failsafe
    assert h.px4.mode == ("HOLD" if failsafe else "OFFBOARD")


def test_a_mode_switch_during_the_delayed_hold_takes_over(harness) -> None:
    """During the stick-loss failsafe's Hold delay the user may take over by a mode switch (getSelectedAction:
    AlwaysModeSwitchOnly): the action becomes a warning and the switched-to mode flies."""
    h = harness()
    js = Joystick()
    posctl_takeoff(h, js, 2.0)
    h.run(1.0, js, 0.05)
    js.on = False
    h.run(1.0)
    assert h.px4.mode == "HOLD" and h.px4.failsafe
    assert h.command(SET_MODE, 1, 4, 6) == ACC  # Land
    assert h.px4.mode == "LAND" and not h.px4.failsafe and h.px4.commander.user_takeover


@pytest.mark.parametrize("steady_s, taken_over", [(0.0, True), (1.0, False)])
def test_land_right_after_a_stick_takeoff_is_taken_over_by_the_moving_throttle(harness, steady_s: float,
                                                                              taken_over: bool) -> None:
    """Commander::manualControlCheck: a pilot who has just centred the throttle after a take-off (850 -> 500)
    and switches to LAND at once still has sticks_moving (ManualControl: the throttle's rate of change through
    MovingDiff's 0.1 s filter is still above COM_RC_STICK_OV 30 %/s), so PX4 takes over to Position ("Pilot
    took over using sticks"; PX4 SITL: LAND acknowledged at 68.79 s, the text at 68.85, POSCTL). After a
    second of steady sticks the filtered rate is far below the threshold and LAND stays."""
    h = harness()
    js = Joystick()
    posctl_takeoff(h, js, 2.0)
    h.run(0.05 + steady_s, js, 0.05)  # the centred throttle has been sent
    assert h.command(SET_MODE, 1, 4, 6) == ACC and h.px4.mode == "LAND"
    h.run(0.3, js, 0.05)
    assert (h.px4.mode == "POSCTL") is taken_over
    assert ("Pilot took over using sticks" in h.statustexts()) is taken_over
