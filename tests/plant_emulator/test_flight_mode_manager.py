"""The built-in flight tasks and controllers: take-off and landing (plant_emulator.flight_mode_manager), offboard
position setpoints (mc_pos_control) and attitude setpoints (mc_att_control)."""

from __future__ import annotations

import math

import pytest

from plant_emulator.mc_pos_control import IDLE_THRUST, TakeoffState
from plant_emulator.px4 import (
    LANDED_LANDING,
    LANDED_ON_GROUND,
    LANDED_TAKEOFF,
)

from .conftest import (
    ACC,
    ARM,
    RATES_ONLY,
    SET_MODE,
    Harness,
    Joystick,
    M,
    armed_offboard,
    climb,
    posctl_takeoff,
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


# --------------------------------------------------------------------------------------------------
# Manual modes flown from the sticks
# --------------------------------------------------------------------------------------------------


def test_posctl_takeoff_idles_until_spooled_up_then_ramps_and_hovers(harness) -> None:
    """A pilot's take-off: armed with the throttle down the motors idle (TakeoffHandling: zero thrust, level);
    the throttle up before COM_SPOOLUP_TIME does nothing; after it the thrust ramps (MPC_TKO_RAMP_T) and the
    vehicle lifts off about 1.9 s after the stick went up (PX4 SITL, z = 850 from 1.5 s after arming: 0.20 m up
    2.5 s later, 0.84 m/s; here 0.27 m, 0.73 m/s); with the sticks centred it hovers on the spot."""
    h = harness()
    js = Joystick(z=0)
    h.run(1.1, js, 0.05)
    assert h.px4.mode == "POSCTL" and h.command(ARM, 1) == ACC
    js.z = 850
    h.run(0.9, js, 0.05)  # still spooling up
    assert h.px4.output.thrust01 == IDLE_THRUST and h.px4.flight.takeoff.state == TakeoffState.SPOOLUP
    assert h.px4.landed_state == LANDED_ON_GROUND
    h.run(0.2, js, 0.05)
    assert h.px4.flight.takeoff.state == TakeoffState.RAMPUP
    t_up = h.t
    h.run(1.5, js, 0.05)
    assert -h.vehicle.state.position[2] < 0.01  # the ramp has not lifted it yet
    h.run(t_up + 2.5 - h.t, js, 0.05)
    assert -h.vehicle.state.position[2] == pytest.approx(0.25, abs=0.15)
    while -h.vehicle.state.position[2] < 1.7:
        h.run(0.05, js, 0.05)
    js.z = 500
    h.run(3.0, js, 0.05)
    lock = h.px4.flight.task.pos_sp
    assert all(math.isfinite(c) for c in lock)  # the position and the altitude are locked
    dev = []
    for _ in range(30):
        h.run(0.1, js, 0.05)
        dev.append(math.dist(h.vehicle.state.position, lock))
    # within a few cm of the lock: the cascade on this vehicle wanders 2-4 cm (std) in Hold as well, and the
    # altitude lock (where the jerk-limited stop ended) is a few cm from where the vehicle stopped
    assert max(dev) < 0.15 and (sum(d * d for d in dev) / len(dev)) ** 0.5 < 0.10
    # ATTITUDE_TARGET: mc_pos_control's attitude setpoint and the normalized thrust the vehicle gets
    at = h.last("ATTITUDE_TARGET")
    assert at.type_mask == 0
    assert at.thrust == pytest.approx(h.px4.output.thrust01, abs=0.02) and at.thrust == pytest.approx(0.49, abs=0.03)
    assert at.time_boot_ms == pytest.approx(h.t * 1000, abs=110)


@pytest.mark.parametrize("pos_mode", [4, 0])
def test_posctl_sticks_give_speed_and_centred_sticks_lock_the_position(harness, pos_mode: int) -> None:
    """Full pitch stick: the speed settles at MPC_VEL_MANUAL (MPC_POS_MODE 4: the acceleration sticks against
    their drag; 0: the velocity directly); centred sticks brake and lock the position (4: where the velocity
    setpoint reached zero, 0: below MPC_HOLD_MAX_XY), and the vehicle comes back to the lock as the velocity
    integral that held it against the drag unwinds (MPC_XY_VEL_I_ACC)."""
    h = harness(params={"MPC_POS_MODE": pos_mode, "MPC_VEL_MANUAL": 3.0})
    js = Joystick()
    posctl_takeoff(h, js, 2.0)
    h.run(2.0, js, 0.05)
    js.x = 1000
    h.run(6.0, js, 0.05)
    assert h.px4.flight.task.vel_sp[0] == pytest.approx(3.0, abs=0.05)  # the stick's speed, north (heading 0)
    v = h.vehicle.state.velocity
    assert 2.2 < v[0] < 3.2 and abs(v[1]) < 0.2  # the velocity loop's integral is still removing the drag
    js.x = 0
    h.run(3.0, js, 0.05)
    lock = list(h.px4.flight.task.pos_sp)
    assert math.isfinite(lock[0]) and math.isfinite(lock[1])  # braked and locked
    assert math.hypot(*h.vehicle.state.velocity[:2]) < 0.3
    d1 = math.hypot(h.vehicle.state.position[0] - lock[0], h.vehicle.state.position[1] - lock[1])
    h.run(4.0, js, 0.05)
    d2 = math.hypot(h.vehicle.state.position[0] - lock[0], h.vehicle.state.position[1] - lock[1])
    assert d2 < d1 < 1.0 and h.px4.flight.task.pos_sp[:2] == lock[:2]


def test_throttle_gives_climb_and_sink_rates(harness) -> None:
    """FlightTaskManualAltitude: full throttle climbs at MPC_Z_VEL_MAX_UP, the bottom sinks at MPC_Z_VEL_MAX_DN
    (expo and deadzone in between: z = 550 is still inside MPC_HOLD_DZ and holds)."""
    h = harness(params={"MPC_Z_VEL_MAX_UP": 2.0})
    js = Joystick()
    posctl_takeoff(h, js, 2.0)
    h.run(1.0, js, 0.05)
    js.z = 1000
    h.run(2.5, js, 0.05)
    assert h.px4.flight.task.vel_sp[2] == pytest.approx(-2.0, abs=1e-6)
    assert h.vehicle.state.velocity[2] == pytest.approx(-2.0, abs=0.3)
    js.z = 0
    h.run(2.5, js, 0.05)
    assert h.px4.flight.task.vel_sp[2] == pytest.approx(1.5, abs=1e-6)
    assert h.vehicle.state.velocity[2] == pytest.approx(1.5, abs=0.3)
    js.z = 550
    h.run(2.0, js, 0.05)
    assert abs(h.px4.flight.task.vel_sp[2]) < 1e-9 and math.isfinite(h.px4.flight.task.pos_sp[2])  # deadzone
    z0 = h.vehicle.state.position[2]
    h.run(1.0, js, 0.05)
    assert abs(h.vehicle.state.position[2] - z0) < 0.1


def test_altitude_mode_holds_height_and_tilts_with_the_sticks(harness) -> None:
    """ALTCTL: the height is held, the sticks tilt (an acceleration up to g tan(MPC_MAN_TILT_MAX))."""
    h = harness()
    js = Joystick()
    posctl_takeoff(h, js, 2.0)
    h.run(2.0, js, 0.05)
    assert h.command(SET_MODE, 1, 2) == ACC and h.px4.mode == "ALTCTL"
    z0 = h.vehicle.state.position[2]
    js.y = 300
    h.run(2.0, js, 0.05)
    assert h.vehicle.state.velocity[1] > 1.0
    assert abs(h.vehicle.state.position[2] - z0) < 0.3


def test_stabilized_mode_throttle_and_attitude_from_the_sticks(harness) -> None:
    """STABILIZED: the centred throttle is MPC_THR_HOVER (MPC_THR_CURVE 0), the roll stick tilts to
    MPC_MAN_TILT_MAX at full deflection."""
    h = harness()
    js = Joystick()
    posctl_takeoff(h, js, 3.0)
    h.run(2.0, js, 0.05)
    assert h.command(SET_MODE, 1, 7) == ACC and h.px4.mode == "STABILIZED"
    h.run(0.5, js, 0.05)
    assert h.px4.output.thrust01 == pytest.approx(h.px4.params["MPC_THR_HOVER"], abs=1e-6)
    js.y = 500
    h.run(1.0, js, 0.05)
    w, x, y, z = h.vehicle.state.quaternion
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    assert math.degrees(roll) == pytest.approx(0.5 * 35.0, abs=2.0)
