import copy
from pathlib import Path

import numpy as np
import pytest
import yaml

from offboard import mission
from offboard.control.backstepping import L1OffboardController, L1OnboardController
from offboard.control.baselines import PX4CascadedController
from offboard.mission import MissionError, ThrustModel

FIG3 = Path("missions/paper_fig3.yaml")
BASE = yaml.safe_load(FIG3.read_text())


def test_paper_fig3_loads_with_table1_values():
    m = mission.load(FIG3)
    assert m.name == "paper_fig3" and m.scenario == "paper_table1" and m.rate_hz == 250
    assert m.trajectory.duration == 25.0
    assert np.allclose(m.trajectory.sample(25.0).position, [2, 0, -2], atol=1e-4)
    g = m.gains
    assert (g.A_x, g.A_v, g.A_t, g.A_r, g.a_wz) == (-1, -3, -30, -60, -3)
    assert m.vehicle.nominal.mass_kg == pytest.approx(0.5625)
    assert m.design.rho_r == 16.4


def test_every_mission_file_loads():
    files = sorted(Path("missions").glob("*.yaml"))
    assert files
    for f in files:
        m = mission.load(f)
        assert m.trajectory.duration > 0


def test_controller_factory():
    m = mission.load(FIG3)
    assert isinstance(m.build_controller("l1"), L1OffboardController)
    assert m.build_controller("l1-paper").config.gains.bias_compensation is False
    assert m.build_controller("backstepping").config.gains.adaptive is False
    assert isinstance(m.build_controller("l1-onboard", 1000), L1OnboardController)
    assert isinstance(m.build_controller("pid"), PX4CascadedController)
    assert m.build_controller("l1", 50).config.rate_hz == 50
    with pytest.raises(MissionError, match="controller"):
        m.build_controller("lqr")


def _broken(path, value):
    data = copy.deepcopy(BASE)
    node = data
    for k in path[:-1]:
        node = node.setdefault(k, {})
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


@pytest.mark.parametrize(
    "path, value, field, words",
    [
        (("gains", "A_t"), 30.0, "gains.A_t", "negative"),
        (("gains", "A_v"), "fast", "gains.A_v", "number"),
        (("gains", "dv_den"), [1, 2], "gains.dv_den", "3 finite numbers"),
        (("rate_hz",), 0.0, "rate_hz", ">= 1"),
        (("controller",), "lqr", "controller", "one of"),
        (("trajectory", "type"), "spiral", "trajectory.type", "one of"),
        (("trajectory", "setpoints"), [], "trajectory.setpoints", "non-empty"),
        (("trajectory", "duration_s"), 5.0, "trajectory.duration_s", "last set-point time"),
        (("trajectory", "filter", "order"), 3, "trajectory.filter.order", ">= 5"),
        (("trajectory", "filter", "bandwith_rad_s"), 2.0, "trajectory.filter.bandwith_rad_s", "unknown field"),
        (("limits", "geofence", "max"), [10, 10, -20], "limits.geofence.max", "larger"),
        (("name",), KeyError, "name", "required"),
        (("vehicle",), "blimp", "vehicle", "no vehicle named"),
        (("estimator", "velocity_bias_bandwidth_rad_s"), 11.0, "estimator.velocity_bias_bandwidth_rad_s", "<="),
        (("estimator", "velocity_bias_vertical_bandwidth_rad_s"), -1.0,
         "estimator.velocity_bias_vertical_bandwidth_rad_s", ">="),
        (("estimator", "bandwidth"), 1.0, "estimator.bandwidth", "unknown field"),
        (("gains", "vertical", "A_t"), 5.0, "gains.vertical.A_t", "negative"),
        (("gains", "vertical", "dv_den"), [1, 2], "gains.vertical.dv_den", "3 finite numbers"),
        (("gains", "vertical", "dv_num"), 0.0, "gains.vertical.dv_num", "> 0"),
        (("gains", "vertical", "A_z"), -1.0, "gains.vertical.A_z", "unknown field"),
        (("gains", "max_tilt_deg"), 0.0, "gains.max_tilt_deg", "> 0"),
        (("gains", "max_tilt_deg"), 95.0, "gains.max_tilt_deg", "<="),
    ],
)
def test_bad_missions_name_the_field(path, value, field, words):
    with pytest.raises(MissionError) as e:
        mission.parse_mission(_broken(path, value), "test.yaml")
    assert e.value.field == field
    assert words in str(e.value)


def test_tilt_bound_is_read_and_off_by_default():
    m = mission.parse_mission(_broken(("gains", "max_tilt_deg"), 2.5), "test.yaml")
    assert m.build_controller("l1").config.gains.max_tilt_deg == 2.5
    assert mission.parse_mission(copy.deepcopy(BASE), "test.yaml").gains.max_tilt_deg is None


def test_bad_setpoint_entry_names_the_index():
    data = _broken(("trajectory", "setpoints"), [{"t": 0, "position": [0, 0, 0]}, {"t": 0, "position": [1, 1]}])
    with pytest.raises(MissionError) as e:
        mission.parse_mission(data)
    assert e.value.field == "trajectory.setpoints[1].position"


def test_broken_yaml_and_missing_file(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("name: x\ntrajectory: [unclosed\n")
    with pytest.raises(MissionError, match="not valid YAML at line"):
        mission.load(p)
    with pytest.raises(MissionError, match="cannot read"):
        mission.load(tmp_path / "nope.yaml")
    p.write_text("- just\n- a list\n")
    with pytest.raises(MissionError, match="expected a mapping"):
        mission.load(p)


def test_vehicle_files_and_override(tmp_path):
    sih = mission.load_vehicle("px4_sih_quadx")
    assert sih.nominal.mass_kg == 1.0 and sih.thrust_model.thrust_max_n == 20.0
    m = mission.load(FIG3, vehicle="px4_sih_quadx")
    assert m.vehicle.name == "px4_sih_quadx"
    assert m.controller_config().nominal.hover_thrust_n == pytest.approx(9.81)
    bad = yaml.safe_load(Path("offboard/vehicles/paper.yaml").read_text())
    bad["inertia"] = [0.01, -0.01, 0.02]
    with pytest.raises(MissionError, match="inertia"):
        mission.parse_vehicle(bad)
    bad = yaml.safe_load(Path("offboard/vehicles/paper.yaml").read_text())
    bad["thrust_max_n"] = 3.0
    with pytest.raises(MissionError, match="thrust_max_n"):
        mission.parse_vehicle(bad)


def test_thrust_models_roundtrip():
    hover = 9.81
    models = (ThrustModel("linear", 20.0), ThrustModel("px4_quadratic", 20.0, 0.3),
              ThrustModel("hover", 20.0, 0.0, 0.45))
    for tm in models:
        for t in (0.0, 2.0, 9.81, 15.0):
            u = tm.to_normalized(t, hover)
            assert 0.0 <= u <= 1.0
            assert tm.to_newtons(u, hover) == pytest.approx(t, abs=1e-9)
    assert ThrustModel("hover", hover_normalized=0.45).to_normalized(hover, hover) == pytest.approx(0.45)
    assert ThrustModel().to_normalized(float("nan"), hover) == 0.0
    assert ThrustModel().to_normalized(1e9, hover) == 1.0


def test_parametric_trajectories_parse():
    data = copy.deepcopy(BASE)
    data["trajectory"] = {"type": "circle", "radius_m": 1.5, "period_s": 6.0, "laps": 1, "z_m": -0.5}
    t = mission.parse_mission(data).trajectory
    assert t.radius == 1.5 and t.period == 6.0 and t.z == -0.5 and t.duration == pytest.approx(6.0 + 3.0)
    data["trajectory"] = {"type": "figure8", "length_m": 3.0, "width_m": 1.0, "radius_m": 1.0}
    with pytest.raises(MissionError) as e:
        mission.parse_mission(data)
    assert e.value.field == "trajectory.radius_m"  # a circle's field on a figure eight: unknown


def _refused_vehicle_fields(base: dict, block: str, cases: list[tuple[str, object, str]]) -> None:
    """Each (key, bad value, words of the error) in the vehicle file's block is refused, naming the field."""
    for key, value, words in cases:
        bad = copy.deepcopy(base)
        bad[block][key] = value
        with pytest.raises(MissionError) as e:
            mission.parse_vehicle(bad)
        assert e.value.field == f"{block}.{key}" and words in str(e.value), (key, str(e.value))


def test_vehicle_rate_loop_block():
    sih = mission.load_vehicle("px4_sih_quadx")
    rl = sih.rate_loop
    assert rl.kind == "fopdt" and rl.default_delay_steps == 0
    assert 0.04 < rl.fopdt_tau_s[0] < 0.06 and 0.3 < rl.fopdt_tau_s[2] < 0.4  # PX4's yaw loop is slow
    assert rl.thrust_tau_s == 0.05 and "rate steps" in rl.source
    assert mission.load_vehicle("paper").rate_loop is None  # no block: the scenario's loop is used
    base = yaml.safe_load(Path("offboard/vehicles/px4_sih_quadx.yaml").read_text())
    _refused_vehicle_fields(base, "rate_loop", [
        ("tau_s", [0.05, 0.0, 0.3], "time constants"),
        ("delay_s", [0.05, 0.05], "list of 3"),
        ("type", "pid", "expected one of"),
        ("bogus", 1, "unknown field"),
    ])
    fo = copy.deepcopy(base)
    fo["rate_loop"] = {"type": "first_order", "tau_s": 0.03}
    assert mission.parse_vehicle(fo).rate_loop.tau_s == 0.03


def test_vehicle_rate_loop_px4_params():
    """rate_loop.px4_params: the PX4 gains the loop was fitted at (PX4 v1.15.2's defaults for the SIH fit)."""
    sih = mission.load_vehicle("px4_sih_quadx")
    p = sih.rate_loop_px4_params
    assert p["MC_ROLLRATE_P"] == 0.15 and p["MC_PITCHRATE_I"] == 0.2 and p["MC_ROLLRATE_D"] == 0.003
    assert p["MC_YAWRATE_P"] == 0.2 and p["MC_YAWRATE_I"] == 0.1 and p["MC_YAWRATE_D"] == 0.0
    assert all(p[f"{a}_K"] == 1.0 and p[f"{a}_FF"] == 0.0 for a in ("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE"))
    assert len(p) == 15
    assert mission.load_vehicle("paper").rate_loop_px4_params is None  # no rate_loop block
    base = yaml.safe_load(Path("offboard/vehicles/px4_sih_quadx.yaml").read_text())
    without = copy.deepcopy(base)
    del without["rate_loop"]["px4_params"]
    assert mission.parse_vehicle(without).rate_loop_px4_params is None  # optional
    fo = copy.deepcopy(base)
    fo["rate_loop"] = {"type": "first_order", "tau_s": 0.03,
                       "px4_params": {"MC_ROLLRATE_P": 0.2, "IMU_GYRO_CUTOFF": 40}}
    assert mission.parse_vehicle(fo).rate_loop_px4_params == {"MC_ROLLRATE_P": 0.2, "IMU_GYRO_CUTOFF": 40.0}
    for params, field, words in [
        ({"mc_rollrate_p": 0.15}, "rate_loop.px4_params.mc_rollrate_p", "not a PX4 parameter name"),
        ({"MC_ROLLRATE_P_TOO_LONG_NAME": 0.15}, "rate_loop.px4_params.MC_ROLLRATE_P_TOO_LONG_NAME", "16 characters"),
        ({"MC_ROLLRATE_P": -0.1}, "rate_loop.px4_params.MC_ROLLRATE_P", ">= 0"),
        ({"MC_YAWRATE_FF": "fast"}, "rate_loop.px4_params.MC_YAWRATE_FF", "number"),
        ({"MC_ROLLRATE_I": float("nan")}, "rate_loop.px4_params.MC_ROLLRATE_I", "finite"),
        ({}, "rate_loop.px4_params", "empty"),
        ([0.15], "rate_loop.px4_params", "mapping"),
    ]:
        bad = copy.deepcopy(base)
        bad["rate_loop"]["px4_params"] = params
        with pytest.raises(MissionError) as e:
            mission.parse_vehicle(bad)
        assert e.value.field == field and words in str(e.value), (params, str(e.value))
    neg = copy.deepcopy(base)
    neg["rate_loop"]["px4_params"] = {"SIH_T_TAU": 0.05, "EKF2_GPS_DELAY": -1.0}  # not a rate gain: any finite number
    assert mission.parse_vehicle(neg).rate_loop_px4_params["EKF2_GPS_DELAY"] == -1.0


def test_vehicle_estimator_block():
    sih = mission.load_vehicle("px4_sih_quadx")
    assert sih.velocity_observer.enabled and sih.velocity_observer.bandwidth_rad_s == 2.0
    assert not mission.load_vehicle("paper").velocity_observer.enabled  # no block: off
    base = yaml.safe_load(Path("offboard/vehicles/px4_sih_quadx.yaml").read_text())
    _refused_vehicle_fields(base, "estimator", [
        ("velocity_bias_bandwidth_rad_s", -1.0, ">="),
        ("velocity_bias_damping", 0.0, ">"),
        ("velocity_bias_bandwidth_rad_s", "fast", "number"),
        ("bogus", 1, "unknown field"),
    ])
    off = copy.deepcopy(base)
    off["estimator"] = {"velocity_bias_bandwidth_rad_s": 0}
    assert not mission.parse_vehicle(off).velocity_observer.enabled


def test_a_mission_overrides_the_vehicle_files_observer_for_its_flight():
    """hover.yaml raises the observer to 8 rad/s for a flight that holds still; the other SIH missions keep
    the vehicle file's 2 rad/s; a key the mission leaves out keeps the vehicle's value."""
    assert mission.load("missions/hover.yaml").vehicle.velocity_observer.bandwidths.tolist() == [8.0] * 3
    assert mission.load("missions/figure8.yaml").vehicle.velocity_observer.bandwidths.tolist() == [2.0] * 3
    data = yaml.safe_load(Path("missions/figure8.yaml").read_text())
    data["estimator"] = {"velocity_bias_vertical_bandwidth_rad_s": 2.0}
    vo = mission.parse_mission(data).vehicle.velocity_observer
    assert vo.bandwidths.tolist() == [2.0, 2.0, 2.0] and vo.damping == 0.7
    data["estimator"] = {"velocity_bias_vertical_bandwidth_rad_s": 1.0}
    assert mission.parse_mission(data).vehicle.velocity_observer.bandwidths.tolist() == [2.0, 2.0, 1.0]
    data["estimator"] = {"velocity_bias_bandwidth_rad_s": 0.0}
    assert not mission.parse_mission(data).vehicle.velocity_observer.enabled


SIH_MISSIONS = ("hover", "hover_smooth", "square", "figure8", "gust_payload", "paper_fig3_sih")


@pytest.mark.parametrize("name", SIH_MISSIONS)
def test_sih_missions_fly_the_sih_vehicle_with_gains_for_px4(name):
    m = mission.load(Path("missions") / f"{name}.yaml")
    assert m.vehicle.name == "px4_sih_quadx" and m.vehicle.rate_loop is not None
    g = m.gains
    assert g.A_t == -8.0 and g.bias_compensation  # not Table I's -30 (unstable on PX4's rate loop)
    # C^_v with kappa^_v = 1/kg keeps a unit DC gain (a0 = 0) and sits below the A_t loop
    assert g.dv_den[2] == 0.0 and g.dv_num < 18280.0


def test_paper_missions_keep_table1_and_fig3_sih_keeps_fig3s_set_points():
    for name, A_t in (("paper_fig3", -30.0), ("paper_fig3_50hz", -20.0)):
        m = mission.load(Path("missions") / f"{name}.yaml")
        g = m.gains
        assert m.vehicle.name == "paper" and (g.A_x, g.A_v, g.A_t, g.dv_num) == (-1.0, -3.0, A_t, 18280.0)
    fig3 = mission.load(FIG3).trajectory
    sih = mission.load("missions/paper_fig3_sih.yaml")
    assert sih.scenario == "px4_sih_quadx" and sih.rate_hz == 250
    for t in np.linspace(0.0, 25.0, 51):
        assert np.allclose(sih.trajectory.sample(t).position, fig3.sample(t).position)
