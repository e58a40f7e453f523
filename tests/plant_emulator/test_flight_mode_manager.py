"""The built-in flight tasks and controllers: take-off and landing (plant_emulator.flight_mode_manager), offboard
position setpoints (mc_pos_control) and attitude setpoints (mc_att_control)."""

from __future__ import annotations

import math

import pytest

from plant_emulator.px4 import (
    LANDED_LANDING,
    LANDED_TAKEOFF,
)

from .conftest import (
    ACC,
    ARM,
    RATES_ONLY,
    SET_MODE,
    Harness,
    M,
    armed_offboard,
    climb,
)

# --------------------------------------------------------------------------------------------------
# Auto modes
# --------------------------------------------------------------------------------------------------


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
# Offboard setpoints
# --------------------------------------------------------------------------------------------------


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


def test_a_rate_setpoint_outside_offboard_is_ignored_at_once(harness) -> None:
    """In Hold (armed, in the air) SET_ATTITUDE_TARGET is a proof of life, not a command: at the very instant
    it arrives the rates and thrust handed to the vehicle are still Hold's (a later look would only see Hold
    overwrite it). Back in OFFBOARD the same message is in effect at once."""
    h = harness()
    armed_offboard(h)
    climb(h, -2.0, 4.0)
    assert h.command(SET_MODE, 1, 4, 3) == ACC  # AUTO.LOITER
    h.run(0.5)
    assert h.px4.mode == "HOLD"
    before = (h.px4.output.rates, h.px4.output.thrust01)
    h.sat(RATES_ONLY, (3.0, -3.0, 1.0), 1.0)
    assert (h.px4.output.rates, h.px4.output.thrust01) == before
    assert h.command(SET_MODE, 1, 6) == ACC
    h.sat(RATES_ONLY, (3.0, -3.0, 1.0), 1.0)
    assert h.px4.output.rates == (3.0, -3.0, 1.0) and h.px4.output.thrust01 == 1.0
