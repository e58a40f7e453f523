"""land_detector: PX4's multicopter land detector and the landed state (plant_emulator.land_detector)."""

from __future__ import annotations

import pytest

from plant_emulator.px4 import (
    LANDED_IN_AIR,
    LANDED_ON_GROUND,
)

from .conftest import (
    ACC,
    ARM,
    RATES_ONLY,
    TMP,
    Joystick,
    armed_offboard,
    posctl_takeoff,
)

# --------------------------------------------------------------------------------------------------
# Land detection
# --------------------------------------------------------------------------------------------------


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


def test_stick_down_landing_in_position_mode_is_detected_in_seconds(harness) -> None:
    """A pilot lands in Position mode with the throttle held at z = 250 from 2 m (PX4 SITL SIH, the same
    inputs: touchdown 6.8 s after the stick went down, the thrust wound down by the velocity integrator from
    0.41 to 0.33, ground contact 3.8 s after the touchdown, MPC_THR_MIN until landed 0.7 s later, disarmed by
    COM_DISARM_LAND 2.0 s after that). The descent asks for 0.35 m/s, above 1.1 LNDMC_Z_VEL_MAX (0.25): a
    commanded descent; with the hover thrust estimate valid the low-thrust threshold is 60 % of the way from
    MPC_THR_MIN to the hover thrust."""
    h = harness()
    js = Joystick()
    posctl_takeoff(h, js, 2.0)
    h.run(4.0, js, 0.05)
    assert h.px4.hover_thrust.valid and h.px4.landed_state == LANDED_IN_AIR
    js.z = 250
    t_down = h.t
    touchdown = contact = landed = disarmed = None
    contact_thrust: list[float] = []
    while disarmed is None and h.t < t_down + 25.0:
        h.run(0.02, js, 0.02)
        land = h.px4.land
        if touchdown is None and -h.vehicle.state.position[2] < 0.01:
            touchdown = h.t
        if contact is None and land.ground_contact:
            contact = h.t
        if contact is not None and landed is None:
            contact_thrust.append(h.px4.output.thrust01)
        if landed is None and h.px4.landed_state == LANDED_ON_GROUND:
            landed = h.t
        if not h.px4.armed:
            disarmed = h.t
    assert touchdown is not None and contact is not None and landed is not None and disarmed is not None
    assert 5.5 < touchdown - t_down < 8.5  # SITL 6.8
    assert 1.5 < contact - touchdown < 4.5  # SITL 3.8
    assert 0.5 < landed - contact < 1.1  # two stages of LNDMC_TRIG_TIME / 3 (SITL 0.69)
    assert contact_thrust[1:-1] and all(c == pytest.approx(0.12) for c in contact_thrust[1:-1])  # MPC_THR_MIN
    assert disarmed - landed == pytest.approx(2.0, abs=0.05)
    assert "Landing detected" in h.statustexts() and "Disarmed by landing" in h.statustexts()


def test_low_thrust_threshold_follows_the_hover_thrust_estimate(harness) -> None:
    """MulticopterLandDetector: ground contact needs the thrust below 30 % of the way from MPC_THR_MIN to the
    hover thrust, 60 % while the hover thrust estimate is valid (MPC_USE_HTE), and a commanded descent."""
    h = harness()
    land = h.px4.land
    p = h.px4.params
    hover = p.values["MPC_THR_HOVER"]
    lo, hi = 0.12 + 0.3 * (hover - 0.12), 0.12 + 0.6 * (hover - 0.12)
    mid = (lo + hi) / 2
    for hte_t, thrust, contact in ((-10.0, mid, False), (0.0, mid, True), (0.0, hi + 0.01, False),
                                   (-10.0, lo - 0.01, True)):
        land.ground_contact = land.maybe_landed = land.landed = False
        land._gc_since = None
        land._in_descend = False
        for k in range(100):
            land.update(0.01 * k, p, thrust, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True, True, hte_t)
        assert land.ground_contact is contact, (hte_t, thrust)
