"""The composition (plant_emulator.px4): its public names, and the vehicle's own PX4 parameters wired
through the parameter protocol (``vehicle.px4_params()`` / ``vehicle.set_px4_param``)."""

from __future__ import annotations

import struct
from typing import Any

import pytest

from plant_emulator.px4 import Px4
from plant_emulator.scenario import load_scenario
from plant_emulator.vehicle import Vehicle, make_vehicle

from .conftest import Harness, M

REAL32, INT32 = M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT32


def test_public_names_stay_importable() -> None:
    import plant_emulator.px4 as px4

    for name in ("Px4", "Px4Config", "Px4Status", "ParamStore", "NavState", "mode_name", "custom_mode_of",
                 "nav_state_from_custom_mode", "MAIN_MODE", "FrameEncoder", "crc_x25", "mavlink",
                 "LANDED_ON_GROUND", "LANDED_IN_AIR", "LANDED_TAKEOFF", "LANDED_LANDING", "MSG_ATTITUDE_QUATERNION",
                 "MSG_SET_ATTITUDE_TARGET", "attitude_rates"):
        assert hasattr(px4, name), name
    assert px4.ParamStore()["COM_OBL_RC_ACT"] == 5  # PX4's defaults (Hold on offboard loss)


class FakeVehicle:
    """A generic vehicle with two PX4 parameters of its own and a record of what was set."""

    def __init__(self, reject_above: float = 1.0) -> None:
        self._veh = Vehicle(load_scenario("px4_sih_quadx"), physics_hz=1000.0, seed=0)
        self.scenario = self._veh.scenario
        self.values: dict[str, float] = {"MC_ROLLRATE_P": 0.15, "CA_ROTOR_COUNT": 4.0, "MC_ROLL_P": 6.5}
        self.calls: list[tuple[str, float]] = []
        self.reject_above = reject_above

    def px4_params(self) -> dict[str, tuple[int, float]]:
        return {"MC_ROLLRATE_P": (REAL32, self.values["MC_ROLLRATE_P"]),
                "CA_ROTOR_COUNT": (INT32, self.values["CA_ROTOR_COUNT"]),
                "MC_ROLL_P": (REAL32, 7.0)}  # also one of the emulator's own (mc_att_control)

    def set_px4_param(self, name: str, value: float) -> None:
        if name == "MC_ROLLRATE_P" and value > self.reject_above:
            raise ValueError(f"{name} too large")
        self.calls.append((name, value))
        self.values[name] = value

    def __getattr__(self, name: str) -> Any:  # everything else: the generic vehicle
        return getattr(self._veh, name)


def _harness_with(vehicle: Any, params: dict[str, float] | None = None) -> Harness:
    return Harness(vehicle=vehicle, params=params)


def test_vehicle_params_are_registered_and_set_through_param_set() -> None:
    veh = FakeVehicle()
    n_own = len(Px4(Vehicle(load_scenario("px4_sih_quadx"), seed=0)).params)
    h = _harness_with(veh)
    px = h.px4
    assert px.vehicle_params == ("MC_ROLLRATE_P", "CA_ROTOR_COUNT", "MC_ROLL_P")
    assert len(px.params) == n_own + 2  # MC_ROLL_P was there already: not added twice
    assert px.params.type("MC_ROLLRATE_P") == REAL32 and px.params.type("CA_ROTOR_COUNT") == INT32
    assert px.params["MC_ROLLRATE_P"] == pytest.approx(0.15) and px.params["CA_ROTOR_COUNT"] == 4
    assert px.params["MC_ROLL_P"] == 6.5  # the store's value of a parameter it already had stays
    values = [r for r in h.send(h.tx.param_request_list_encode(1, 1)) if r.get_type() == "PARAM_VALUE"]
    by_name = {v.param_id: v for v in values}
    assert len(values) == values[0].param_count == n_own + 2
    assert by_name["MC_ROLLRATE_P"].param_value == pytest.approx(0.15)
    assert struct.unpack("<i", struct.pack("<f", by_name["CA_ROTOR_COUNT"].param_value))[0] == 4
    assert veh.calls == []  # registering sets nothing
    # PARAM_SET of one of them reaches the vehicle, float32 as PX4 stores it, and is echoed
    r = h.send(h.tx.param_set_encode(1, 1, b"MC_ROLLRATE_P", 0.2, REAL32))
    assert veh.calls == [("MC_ROLLRATE_P", pytest.approx(0.2))]
    assert r[0].param_id == "MC_ROLLRATE_P" and r[0].param_value == pytest.approx(0.2)
    six = struct.unpack("<f", struct.pack("<i", 6))[0]
    h.send(h.tx.param_set_encode(1, 1, b"CA_ROTOR_COUNT", six, INT32))
    assert veh.calls[-1] == ("CA_ROTOR_COUNT", 6.0) and px.params["CA_ROTOR_COUNT"] == 6
    h.send(h.tx.param_set_encode(1, 1, b"MC_ROLL_P", 5.0, REAL32))
    assert veh.calls[-1] == ("MC_ROLL_P", 5.0)
    # a value the vehicle refuses: the old value stays and is echoed
    r = h.send(h.tx.param_set_encode(1, 1, b"MC_ROLLRATE_P", 3.0, REAL32))
    assert px.params["MC_ROLLRATE_P"] == pytest.approx(0.2) and r[0].param_value == pytest.approx(0.2)
    assert veh.values["MC_ROLLRATE_P"] == pytest.approx(0.2)
    # other parameters do not go to the vehicle
    n = len(veh.calls)
    h.send(h.tx.param_set_encode(1, 1, b"COM_OF_LOSS_T", 0.5, REAL32))
    assert len(veh.calls) == n


def test_vehicle_params_from_start_up_overrides() -> None:
    veh = FakeVehicle()
    h = _harness_with(veh, params={"MC_ROLLRATE_P": 0.3, "COM_OBL_RC_ACT": 4})
    assert veh.calls == [("MC_ROLLRATE_P", 0.3)]
    assert h.px4.params["MC_ROLLRATE_P"] == pytest.approx(0.3)
    with pytest.raises(ValueError, match="too large"):
        _harness_with(FakeVehicle(), params={"MC_ROLLRATE_P": 5.0})
    with pytest.raises(KeyError):
        _harness_with(FakeVehicle(), params={"NOT_A_PARAM": 1.0})


def test_generic_vehicle_has_no_own_params() -> None:
    px = Px4(Vehicle(load_scenario("paper_table1"), seed=0))
    assert px.vehicle_params == ()
    with pytest.raises(KeyError):
        Px4(Vehicle(load_scenario("paper_table1"), seed=0), params={"MC_ROLLRATE_P": 0.2})


def test_sih_twin_rate_gain_through_the_parameter_protocol() -> None:
    """With the SIH twin (px4_sih_quadx's model), MC_ROLLRATE_P set by PARAM_SET is the twin's."""
    veh = make_vehicle(load_scenario("px4_sih_quadx"), seed=0)
    if getattr(veh, "px4_params", None) is None:
        pytest.skip("px4_sih_quadx does not build the SIH twin")
    h = _harness_with(veh, params={"MC_PITCHRATE_P": 0.12})
    assert veh.px4_params()["MC_PITCHRATE_P"][1] == pytest.approx(0.12)
    assert {"MC_ROLLRATE_P", "SIH_MASS", "IMU_GYRO_CUTOFF"} <= set(h.px4.vehicle_params)
    h.send(h.tx.param_set_encode(1, 1, b"MC_ROLLRATE_P", 0.1, REAL32))
    assert veh.px4_params()["MC_ROLLRATE_P"][1] == pytest.approx(0.1)
    r = h.send(h.tx.param_request_read_encode(1, 1, b"SIH_MASS", -1))
    assert r[0].param_value == pytest.approx(1.0)


@pytest.mark.slow
def test_the_autopilot_clock_never_stops_in_a_long_flight():
    """Regression: the autopilot's control tick was scheduled by adding dt at each tick; after 514.42 s of
    simulated time (seed 7, SIH at 250 Hz, a 30-minute soak found it) it had drifted 1e-9 s off the
    physics grid, past the event loop's tolerance, and the clock stopped there. 600 s, stepped exactly as
    the server steps (next event, whole physics steps), must keep moving."""
    import math

    from plant_emulator.px4 import Px4, Px4Config
    from plant_emulator.scenario import load_scenario
    from plant_emulator.vehicle import make_vehicle

    veh = make_vehicle(load_scenario("px4_sih_quadx"), physics_hz=1000.0, seed=7)
    hz = veh.physics_hz
    px4 = Px4(veh, config=Px4Config(estimator_startup_s=1.0, max_stream_hz=hz))
    for name, rate in (("ATTITUDE_QUATERNION", 250), ("LOCAL_POSITION_NED", 250), ("HIGHRES_IMU", 250),
                       ("EXTENDED_SYS_STATE", 50)):
        px4.set_stream_rate(name, rate)
    idle = 0
    while veh.t < 600.0:
        n = math.ceil((px4.next_event_time() - veh.t) * hz - 1e-6)
        if n > 0:
            veh.advance(n / hz)
            idle = 0
        else:
            idle += 1
            assert idle < 3, f"the clock stopped at {veh.t!r} (next event {px4.next_event_time()!r})"
        px4.on_time(veh.t)
