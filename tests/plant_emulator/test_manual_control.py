"""manual_control (plant_emulator.manual_control) and MANUAL_CONTROL in mavlink_receiver: stick scaling, the
source selection of COM_RC_IN_MODE, loss at COM_RC_LOSS_T, the stick gestures, and what commander makes of
the sticks (initial Position mode, RC override)."""

from __future__ import annotations

import pytest

from plant_emulator.manual_control import ACTION_ARM, ACTION_DISARM, ManualControl
from plant_emulator.mavlink_parameters import ParamStore
from plant_emulator.uorb import SOURCE_MAVLINK_0, SOURCE_RC, ManualControlSetpoint

from .conftest import ACC, RATES_ONLY, SET_MODE, Harness, Joystick, armed_offboard, climb, posctl_takeoff


def _input(t: float, source: int = SOURCE_MAVLINK_0, throttle: float = 0.0, yaw: float = 0.0) -> ManualControlSetpoint:
    return ManualControlSetpoint(throttle=throttle, yaw=yaw, data_source=source, timestamp_sample=t, timestamp=t,
                                 valid=True)


def test_manual_control_message_scaling_and_target() -> None:
    """handle_message_manual_control: pitch = x/1000, roll = y/1000, throttle = z/1000*2 - 1, yaw = r/1000;
    another system's target is ignored."""
    h = Harness()
    h.send(h.tx.manual_control_encode(7, 1000, 0, 1000, 0, 0))  # not for us
    h.run(0.25)
    assert not h.px4.manual_control.setpoint.valid
    h.send(h.tx.manual_control_encode(1, 400, -300, 750, -1000, 0))
    h.run(0.25)  # the first input is picked up at the module's 200 ms run
    sp = h.px4.manual_control.setpoint
    assert sp.valid and sp.data_source == SOURCE_MAVLINK_0 + 1  # the onboard link is instance 1 (SITL)
    assert (sp.pitch, sp.roll, sp.throttle, sp.yaw) == pytest.approx((0.4, -0.3, 0.5, -1.0))
    h.send(h.tx.manual_control_encode(0, 0, 0, 500, 0, 0))  # target 0: any system
    assert h.px4.manual_control.setpoint.throttle == pytest.approx(0.0)  # the chosen input runs the module at once


@pytest.mark.parametrize(("mode", "accepted"), [(0, False), (1, True), (2, True), (3, True), (4, False)])
def test_com_rc_in_mode_decides_whether_a_joystick_counts(mode: int, accepted: bool) -> None:
    h = Harness(params={"COM_RC_IN_MODE": mode})
    js = Joystick()
    h.run(0.5, js, 0.05)
    assert h.px4.commander.manual_control_present(h.t) is accepted
    rc = h.last("SYS_STATUS").onboard_control_sensors_present & h.px4.streams._RC
    assert bool(rc) is accepted


def test_keep_first_source_until_reboot() -> None:
    """COM_RC_IN_MODE 3: the first valid source is kept; another one is refused even after it is lost.
    Mode 2 falls back to the other source."""
    for mode, second_taken in ((3, False), (2, True)):
        p = ParamStore()
        p.set("COM_RC_IN_MODE", mode)
        mc = ManualControl(p, lambda a, t: None)
        mc.input(_input(0.0, SOURCE_MAVLINK_0 + 1), 1, 0.0)
        mc.update(0.0)
        assert mc.setpoint.valid and mc.setpoint.data_source == SOURCE_MAVLINK_0 + 1
        # the first source stops; another one (the GCS link, instance 0) sends
        for k in range(1, 20):
            t = 0.05 * k + 0.6
            mc.input(_input(t, SOURCE_MAVLINK_0), 0, t)
            mc.update(t)
        assert mc.setpoint.valid is second_taken, mode
    p = ParamStore()
    p.set("COM_RC_IN_MODE", 1)
    mc = ManualControl(p, lambda a, t: None)
    mc.input(_input(0.0, SOURCE_RC), 0, 0.0)
    mc.update(0.0)
    assert not mc.setpoint.valid  # joystick only: an RC receiver's input does not count


@pytest.mark.parametrize("loss_t", [0.5, 1.0])
def test_manual_control_lost_at_com_rc_loss_t(loss_t: float) -> None:
    """Manual control is lost at the first run of manual_control (each sample, then every 200 ms) at least
    COM_RC_LOSS_T after the last sample: it republishes the input until then and publishes it invalid then
    (``isInputValid``: ``now - timestamp_sample < COM_RC_LOSS_T``); with the default 0.5 s that is 0.6 s
    after the last MANUAL_CONTROL."""
    h = Harness(params={"COM_RC_LOSS_T": loss_t})
    js = Joystick()
    h.run(1.0, js, 0.05)
    t_last = h.px4.manual_control.setpoint.timestamp_sample
    assert h.px4.commander.manual_control_present(h.t)
    js.on = False
    h.run(t_last + loss_t - 0.01 - h.t, js, 0.05)
    assert h.px4.commander.manual_control_present(h.t)
    h.run(0.22)
    assert not h.px4.commander.manual_control_present(h.t)
    assert not h.px4.manual_control.setpoint.valid
    js.on = True
    h.run(0.25, js, 0.05)  # regained within one 200 ms run
    assert h.px4.commander.manual_control_present(h.t)


def test_stick_gestures_request_arming_and_disarming() -> None:
    """processStickArming: throttle low + yaw right (left: disarm), right stick centred, for COM_RC_ARM_HYST."""
    p = ParamStore()
    actions: list[tuple[int, float]] = []
    mc = ManualControl(p, lambda a, t: actions.append((a, t)))
    mc.input(_input(0.0, throttle=-1.0, yaw=1.0), 0, 0.0)
    mc.update(0.0)  # picked up (the module's own run), then each sample runs it
    t = 0.05
    while t < 0.9:
        mc.input(_input(t, throttle=-1.0, yaw=1.0), 0, t)
        t += 0.05
    assert actions == []
    while t < 1.2:
        mc.input(_input(t, throttle=-1.0, yaw=1.0), 0, t)
        t += 0.05
    assert [a for a, _ in actions] == [ACTION_ARM] and actions[0][1] == pytest.approx(1.0, abs=0.051)
    for _ in range(30):
        mc.input(_input(t, throttle=-1.0, yaw=-1.0), 0, t)
        t += 0.05
    assert [a for a, _ in actions] == [ACTION_ARM, ACTION_DISARM]
    p.set("MAN_ARM_GESTURE", 0)
    for _ in range(30):
        mc.input(_input(t, throttle=-1.0, yaw=1.0), 0, t)
        t += 0.05
    assert len(actions) == 2


def test_stick_gesture_arms_in_position_mode_only() -> None:
    h = Harness()
    js = Joystick(z=0, r=1000)
    h.run(0.6, js, 0.05)
    assert not h.px4.armed  # held 0.45 s since picked up
    h.run(1.0, js, 0.05)
    assert h.px4.armed and h.px4.mode == "POSCTL"
    assert "Armed by RC" in h.statustexts()
    js.set(r=-1000)
    h.run(1.2, js, 0.05)
    assert not h.px4.armed
    # in an auto mode the gesture is refused
    h.send(h.tx.command_long_encode(1, 1, SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0))
    js.set(r=1000)
    h.run(1.5, js, 0.05)
    assert not h.px4.armed
    assert "Arming denied: switch to manual mode first" in h.statustexts()


def test_first_joystick_selects_position_mode_unless_the_mode_was_set() -> None:
    h = Harness()
    h.run(0.5, Joystick(), 0.05)
    assert h.px4.mode == "POSCTL"
    h2 = Harness()
    assert h2.command(SET_MODE, 1, 4, 3) == ACC  # a mode change (to the same mode) before any joystick
    h2.run(0.5, Joystick(), 0.05)
    assert h2.px4.mode == "HOLD"


def test_sticks_take_over_from_hold_but_not_from_offboard() -> None:
    """manualControlCheck: moving sticks in an auto mode switch to Position (COM_RC_OVERRIDE bit 0); not in
    Offboard unless bit 1 is set."""
    h = Harness()
    js = Joystick()
    posctl_takeoff(h, js, 2.0)
    h.run(2.0, js, 0.05)
    assert h.command(SET_MODE, 1, 4, 3) == ACC
    h.run(0.5, js, 0.05)
    assert h.px4.mode == "HOLD"
    js.set(x=600)  # a stick moved
    h.run(0.2, js, 0.05)
    assert h.px4.mode == "POSCTL" and h.px4.user_nav == 2
    assert "Pilot took over using sticks" in h.statustexts()
    for override, taken in ((1, False), (3, True)):
        h.px4.params.set("COM_RC_OVERRIDE", override)
        js.set(x=0)
        js.also = lambda hh: hh.sat(RATES_ONLY, (0, 0, 0), 0.49)
        h.run(0.5, js, 0.02)
        assert h.command(SET_MODE, 1, 6) == ACC
        js.set(x=-700)
        h.run(0.2, js, 0.02)
        assert (h.px4.mode == "POSCTL") is taken, override
        js.also = None


def test_offboard_without_sticks_is_unaffected_by_manual_control() -> None:
    """A companion-only flight (no joystick ever): the stick-loss failsafe never triggers (manual control was
    lost at arming) and OFFBOARD flies on."""
    h = Harness()
    armed_offboard(h)
    climb(h, -2.0, 4.0)
    assert h.px4.mode == "OFFBOARD" and not h.px4.failsafe
