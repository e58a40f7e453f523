"""The safety monitor's checks, each alone at its threshold (offboard/session/safety.py), the take-off check
and the ground rules of the self-armed program (offboard/programs/takeoff_land.py), and the monitor's order."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control.types import VehicleState
from offboard.link import Tick
from offboard.programs.takeoff_land import GroundRules, TakeoffCheck
from offboard.session.safety import (
    Action,
    BodyRateLimit,
    ClockGap,
    Geofence,
    HeartbeatLoss,
    LogWrite,
    NonFiniteState,
    PositionStale,
    SafetyMonitor,
    SafetyView,
    Stage,
    TelemetrySilence,
    TiltLimit,
    TrackingError,
    TrackingWarning,
)


def state(pos=(0.0, 0.0, 0.0), tilt_deg=0.0, rate=0.0) -> VehicleState:
    h = math.radians(tilt_deg) / 2
    return VehicleState(t=0.0, position=np.array(pos), velocity=np.zeros(3),
                        attitude=np.array([math.cos(h), math.sin(h), 0.0, 0.0]), body_rates=np.array([0.0, rate, 0.0]))


def tick(gap=0.004, age=0.0, s=None) -> Tick:
    return Tick(state=s if s is not None else state(), t=1.0, rx=0.0, position_age_s=age, imu_age_s=0.0, gap_s=gap)


@pytest.mark.parametrize("gap,trips", [(0.0999, False), (0.1001, True), (math.nan, False)])
def test_clock_gap(gap, trips):
    why = ClockGap(0.1).check(SafetyView(tick=tick(gap=gap)))
    assert (why is not None) == trips
    if trips:
        assert "telemetry gap of 100 ms" in why


@pytest.mark.parametrize("age,trips", [(0.0999, False), (0.1001, True), (math.inf, True)])
def test_position_stale(age, trips):
    t = tick(age=age)
    assert (PositionStale(0.1).check(SafetyView(tick=t, state=t.state)) is not None) == trips


def test_position_stale_without_a_position():
    t = Tick(state=None, t=1.0, rx=0.0, position_age_s=math.inf, imu_age_s=0.0, gap_s=0.004)
    assert "position sample" in PositionStale(0.1).check(SafetyView(tick=t, state=None))


def test_non_finite_state():
    s = state()
    assert NonFiniteState().check(SafetyView(state=s)) is None
    s.velocity = np.array([0.0, math.nan, 0.0])
    assert NonFiniteState().check(SafetyView(state=s)) == "non-finite state (NaN/inf in telemetry)"


@pytest.mark.parametrize("quiet,trips", [(0.0999, False), (0.1001, True)])
def test_telemetry_silence(quiet, trips):
    assert (TelemetrySilence(0.1).check(SafetyView(now=10.0, last_tick_rx=10.0 - quiet)) is not None) == trips


@pytest.mark.parametrize("quiet,trips", [(3.49, False), (3.51, True)])
def test_heartbeat_loss(quiet, trips):
    assert (HeartbeatLoss(3.5).check(SafetyView(now=10.0, heartbeat_rx=10.0 - quiet)) is not None) == trips


def test_log_write():
    assert LogWrite().check(SafetyView()) is None
    assert LogWrite().check(SafetyView(log_failed="flight.csv: No space left")) == \
        "flight log write failed (flight.csv: No space left)"


@pytest.mark.parametrize("tilt,trips", [(34.9, False), (35.1, True)])
def test_tilt(tilt, trips):
    assert (TiltLimit(35.0).check(SafetyView(state=state(tilt_deg=tilt))) is not None) == trips


@pytest.mark.parametrize("rate,trips", [(3.99, False), (4.01, True), (-4.01, True)])
def test_body_rate(rate, trips):
    assert (BodyRateLimit(4.0).check(SafetyView(state=state(rate=rate))) is not None) == trips


@pytest.mark.parametrize("pos,landing,trips", [
    ((2.99, 0.0, 0.0), False, False), ((3.01, 0.0, 0.0), False, True), ((0.0, -3.01, 0.0), False, True),
    ((0.0, 0.0, -2.99), False, False), ((0.0, 0.0, -3.01), False, True),  # 3 m up: the box's top
    ((0.0, 0.0, 0.99), False, False), ((0.0, 0.0, 1.01), False, True),  # 1 m below home: its floor
    ((0.0, 0.0, 1.5), True, False),  # landing: no floor (EKF2's height drifts)
])
def test_geofence_around_home(pos, landing, trips):
    g = Geofence(np.array([-3.0, -3.0, -3.0]), np.array([3.0, 3.0, 1.0]))
    home = np.array([10.0, 20.0, -1.0])
    v = SafetyView(state=state(pos=home + np.array(pos)), home=home, landing=landing)
    assert (g.check(v) is not None) == trips


@pytest.mark.parametrize("err,mission,trips", [(1.49, True, False), (1.51, True, True), (5.0, False, False)])
def test_tracking_error(err, mission, trips):
    assert (TrackingError(1.5).check(SafetyView(error_m=err, mission=mission)) is not None) == trips


def test_tracking_warning_once_per_excursion():
    w = TrackingWarning(0.5)
    seq = [0.49, 0.51, 0.6, 0.45, 0.41, 0.39, 0.55]  # warned at 0.51; re-armed below 0.4; warned again
    said = [w.check(SafetyView(error_m=e, mission=True)) is not None for e in seq]
    assert said == [False, True, False, False, False, False, True]
    assert w.action == Action.WARN


def test_monitor_runs_a_stage_in_order_and_warnings_do_not_stop():
    warned = []
    m = SafetyMonitor([TrackingWarning(0.5), TrackingError(1.0), TiltLimit(35.0)], on_warn=warned.append)
    v = SafetyView(error_m=1.2, mission=True, state=state(tilt_deg=40.0))
    trip = m.run(Stage.AFTER, v)
    assert trip.check == "tracking error" and trip.reason.startswith("limit: tracking error 1.20 m")
    assert [w.check for w in warned] == ["tracking warning"]
    assert m.run(Stage.ENVELOPE, v).check == "tilt"
    assert m.run(Stage.TICK, v) is None


def test_the_watchdog_limit_follows_the_rate():
    m = SafetyMonitor([ClockGap(0.1), PositionStale(0.1), TelemetrySilence(0.1), HeartbeatLoss(3.5)])
    m.set_stale_limit(0.25)
    assert [c.limit_s for c in m.checks] == [0.25, 0.25, 0.25, 3.5]


# ---- the self-armed program's own rules ------------------------------------------------------------------


@pytest.mark.parametrize("climbed,on_ground,fails", [
    (0.29, False, True), (0.31, False, False),  # 30 % of the 1 m take-off altitude: a vehicle hanging low
    (0.49, True, True), (0.51, True, False),  # PX4 still ON_GROUND below half of it
    (0.0, False, True),
])
def test_takeoff_check_at_its_thresholds(climbed, on_ground, fails):
    why = TakeoffCheck(altitude_m=1.0, duration_s=2.0, min_fraction=0.3).check(climbed, on_ground)
    assert (why is not None) == fails
    if fails:
        assert f"{climbed:.2f} m above the arming point" in why
        assert ("ON_GROUND" in why) == on_ground


@pytest.mark.parametrize("agl,vz,thrust_frac,down", [
    (0.5, 0.5, 1.0, False), (0.11, 0.0, 1.0, False), (0.09, 0.5, 1.0, True), (-0.14, 0.5, 1.0, True),
    (-0.16, 0.5, 1.0, False), (-1.3, 0.1, 1.0, True), (2.0, 0.5, 0.49, True), (2.0, 0.5, 0.51, False),
])
def test_ground_rules_while_landing(agl, vz, thrust_frac, down):
    g = GroundRules(hover_n=10.0)
    assert g.landing_contact(agl, vz, thrust_frac * 10.0) is down
