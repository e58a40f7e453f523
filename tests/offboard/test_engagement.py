"""offboard serve's engagement state machine, alone (offboard/session/engagement.py): every transition and
each rule at its edge, from what PX4 reports."""

from __future__ import annotations

import pytest

from offboard.link import HOLD, OFFBOARD, POSCTL, PX4Mode
from offboard.session.engagement import Engagement, ServeState, VehicleView

ALTCTL = PX4Mode(2, 0)


def view(mode=POSCTL, armed=True, in_air=True, failsafe=False, intended=None, t=0.0) -> VehicleView:
    return VehicleView(armed=armed, in_air=in_air, mode=mode, failsafe=failsafe, intended=intended, t=t)


def machine(state=ServeState.STANDBY) -> Engagement:
    e = Engagement(holdoff_s=2.0)
    e.connected()
    assert e.state == ServeState.STANDBY
    if state == ServeState.SHADOW:
        e.update(view())
    elif state == ServeState.ENGAGED:
        e.update(view())
        e.update(view(OFFBOARD))
    assert e.state == state
    return e


def test_wait_until_connected_and_nothing_streamed_on_the_ground():
    e = Engagement()
    assert e.update(view()) is None and e.state == ServeState.WAIT
    e.connected()
    assert e.update(view(armed=False, in_air=False)) is None and e.state == ServeState.STANDBY
    assert e.update(view(armed=True, in_air=False)) is None  # armed on the ground: no shadow (serve never takes off)
    assert e.update(view(), ready=False) is None  # not ready (no controller, no applied thrust): not yet
    assert e.update(view()).new == ServeState.SHADOW


def test_shadow_engages_on_offboard_and_counts_engagements():
    e = machine(ServeState.SHADOW)
    tr = e.update(view(OFFBOARD))
    assert tr.new == ServeState.ENGAGED and e.engagements == 1
    assert e.update(view(OFFBOARD)) is None


@pytest.mark.parametrize("intended,failsafe,outcome", [
    (POSCTL, False, ServeState.HOLDOFF),  # the pilot's switch (CURRENT_MODE)
    (None, False, ServeState.HOLDOFF),  # the pilot's switch (no CURRENT_MODE: no failsafe in the heartbeat)
    (OFFBOARD, True, ServeState.LOCKOUT),  # PX4's offboard-loss fallback: the intention is still OFFBOARD
    (None, True, ServeState.LOCKOUT),  # ... seen in the heartbeat only (system_status CRITICAL)
    (OFFBOARD, False, ServeState.LOCKOUT),  # CURRENT_MODE wins over the heartbeat
])
def test_leaving_offboard_hands_back_or_locks_out(intended, failsafe, outcome):
    e = machine(ServeState.ENGAGED)
    assert e.update(view(POSCTL, intended=intended, failsafe=failsafe, t=10.0)).new == outcome


def test_holdoff_lasts_its_time_then_shadow_again():
    e = machine(ServeState.ENGAGED)
    e.update(view(POSCTL, t=10.0))
    assert e.state == ServeState.HOLDOFF
    assert e.update(view(POSCTL, t=11.99)) is None
    assert e.update(view(OFFBOARD, t=11.5)) is None  # a bounced switch inside the hold-off: not engaged
    assert e.update(view(POSCTL, t=12.0)).new == ServeState.STANDBY
    assert e.update(view(POSCTL, t=12.01)).new == ServeState.SHADOW


def test_holdoff_ending_in_a_failsafe_locks_out():
    """PX4 took the bounced switch on our last setpoint's proof of life, then fell back: never stream into it."""
    e = machine(ServeState.ENGAGED)
    e.update(view(POSCTL, t=10.0))
    e.update(view(POSCTL, failsafe=True, intended=OFFBOARD, t=12.0))
    assert e.state == ServeState.STANDBY
    assert e.update(view(POSCTL, failsafe=True, intended=OFFBOARD, t=12.1)).new == ServeState.LOCKOUT


def test_lockout_after_a_failsafe_ends_with_the_pilots_choice():
    e = machine(ServeState.ENGAGED)
    e.update(view(POSCTL, failsafe=True, intended=OFFBOARD, t=5.0))
    assert e.state == ServeState.LOCKOUT
    assert e.update(view(POSCTL, failsafe=True, intended=OFFBOARD, t=9.0)) is None  # PX4's fallback: stay
    assert e.update(view(OFFBOARD, intended=OFFBOARD, t=9.5)) is None  # PX4 back in OFFBOARD by itself: hands off
    tr = e.update(view(POSCTL, intended=POSCTL, t=10.0))  # the pilot selected Position
    assert tr.new == ServeState.HOLDOFF and "POSCTL" in tr.reason
    assert e.update(view(POSCTL, t=12.0)).new == ServeState.STANDBY


def test_lockout_without_current_mode_ends_when_the_failsafe_flag_clears():
    e = machine(ServeState.ENGAGED)
    e.update(view(POSCTL, failsafe=True))
    assert e.state == ServeState.LOCKOUT
    assert e.update(view(POSCTL, failsafe=True, t=3.0)) is None
    assert e.update(view(POSCTL, failsafe=False, t=4.0)).new == ServeState.HOLDOFF


def test_our_own_safe_mode_request_is_not_the_pilots_choice():
    """serve asked for Position itself (a limit tripped): that mode does not end the lockout; another does."""
    e = machine(ServeState.ENGAGED)
    e.lockout("limit: tilt", requested=POSCTL)
    assert e.update(view(OFFBOARD, intended=OFFBOARD, t=1.0)) is None  # not processed yet
    assert e.update(view(POSCTL, intended=POSCTL, t=1.1)) is None  # our request took effect
    assert e.update(view(POSCTL, intended=POSCTL, t=5.0)) is None
    assert e.update(view(ALTCTL, intended=ALTCTL, t=6.0)).new == ServeState.HOLDOFF


def test_a_request_that_did_not_take_effect_is_forgotten():
    e = machine(ServeState.ENGAGED)
    e.lockout("telemetry stale", requested=POSCTL)
    e.forget_request()  # PX4's own failsafe came first (the request was cancelled)
    assert e.update(view(POSCTL, failsafe=True, intended=OFFBOARD, t=1.0)) is None
    assert e.update(view(POSCTL, intended=POSCTL, t=2.0)).new == ServeState.HOLDOFF


def test_lockout_ends_when_landed_and_disarmed():
    e = machine(ServeState.ENGAGED)
    e.lockout("link cut", requested=HOLD)
    assert e.update(view(HOLD, intended=HOLD, t=1.0)) is None
    assert e.update(view(HOLD, armed=False, in_air=False, t=20.0)).new == ServeState.STANDBY


@pytest.mark.parametrize("v,why", [
    (view(OFFBOARD), "not ours"),  # another controller flies OFFBOARD: never take it over
    (view(POSCTL, failsafe=True, intended=OFFBOARD), "failsafe"),  # a fallback with OFFBOARD intended
])
def test_standby_never_streams_into_an_offboard_intention(v, why):
    e = machine()
    tr = e.update(v)
    assert tr.new == ServeState.LOCKOUT and why in tr.reason


def test_shadow_stops_when_landed_disarmed_or_not_ready():
    e = machine(ServeState.SHADOW)
    assert e.update(view(in_air=False)).new == ServeState.STANDBY
    e.update(view())
    assert e.update(view(), ready=False).new == ServeState.STANDBY
    e.update(view())
    assert e.update(view(armed=False, in_air=False)).new == ServeState.STANDBY


def test_engaged_vehicle_disarmed():
    e = machine(ServeState.ENGAGED)
    assert e.update(view(OFFBOARD, armed=False)).new == ServeState.STANDBY


def test_lost_telemetry_waits_again_and_forgets_the_lockout():
    e = machine(ServeState.ENGAGED)
    e.lockout("x", requested=POSCTL)
    assert e.lost("autopilot rebooted").new == ServeState.WAIT
    assert e.lost("again") is None
    e.connected()
    assert e.update(view()).new == ServeState.SHADOW


# ---- what the machine reads: serve.vehicle_view ----------------------------------------------------------


def _status(hb_mode, hb_rx, cm=None, cm_rx=-1e9, intended=None, system_status=4):
    from offboard.link import LandedState, VehicleStatus

    return VehicleStatus(mode=hb_mode, armed=True, heartbeat_rx=hb_rx, system_status=system_status,
                         current_mode=cm, intended_mode=intended, current_mode_rx=cm_rx,
                         landed_state=LandedState.IN_AIR, ext_state_rx=hb_rx)


def test_view_takes_the_newer_of_heartbeat_and_current_mode():
    from offboard.serve import vehicle_view

    # CURRENT_MODE newer: its mode and intention
    v = vehicle_view(_status(OFFBOARD, 10.0, POSCTL, 10.2, OFFBOARD), now=10.3, t=0.0)
    assert v.mode == POSCTL and v.offboard_intended and v.in_air
    # a heartbeat newer than a CURRENT_MODE that showed another mode: that intention is stale, the
    # heartbeat's failsafe state decides (the pilot's switch, not a failsafe)
    v = vehicle_view(_status(POSCTL, 10.5, OFFBOARD, 10.2, OFFBOARD), now=10.6, t=0.0)
    assert v.mode == POSCTL and v.intended is None and not v.offboard_intended
    v = vehicle_view(_status(POSCTL, 10.5, OFFBOARD, 10.2, OFFBOARD, system_status=5), now=10.6, t=0.0)
    assert v.offboard_intended  # ... CRITICAL: a failsafe
    # a heartbeat newer but agreeing: the intention stands
    v = vehicle_view(_status(POSCTL, 10.5, POSCTL, 10.2, OFFBOARD), now=10.6, t=0.0)
    assert v.offboard_intended
    # CURRENT_MODE too old: the heartbeat alone
    v = vehicle_view(_status(POSCTL, 20.5, POSCTL, 10.2, OFFBOARD), now=20.6, t=0.0)
    assert v.intended is None and not v.offboard_intended
