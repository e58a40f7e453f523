"""Scenario loading and validation: presets, Table I values, field-named errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml

from plant_emulator.scenario import Scenario, ScenarioError, list_scenarios, load_scenario, scenario_from_dict

PRESETS = {"paper_table1", "paper_table1_kv_true", "paper_table1_ground", "px4_sih_quadx", "gusty_sih"}
MINIMAL = {"mass_kg": 1.0, "inertia": [0.01, 0.01, 0.02]}


def test_list_scenarios_has_all_presets():
    assert PRESETS <= set(list_scenarios())


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_loads(name):
    sc = load_scenario(name)
    assert isinstance(sc, Scenario)
    assert sc.name == name and sc.description
    assert sc.inertia.shape == (3, 3) and sc.torque_effectiveness.shape == (3, 3)
    assert 0 < sc.hover_thrust_n < sc.actuator.thrust_max_n
    with pytest.raises(dataclasses.FrozenInstanceError):
        sc.mass_kg = 2.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        sc.inertia[0, 0] = 1.0  # read-only arrays


def test_paper_table1_values():
    sc = load_scenario("paper_table1")
    assert sc.mass_kg == 0.45 and sc.gravity == 9.81
    assert np.allclose(sc.inertia, np.diag([6.8e-3, 6.8e-3, 11.2e-3]))
    assert np.allclose(sc.drag_n_per_mps / sc.mass_kg, 0.36)
    assert sc.kappa_v == pytest.approx(0.78 / 0.5625)
    assert sc.hover_thrust_n == pytest.approx(7.0745, abs=1e-3)
    r = np.array([[0.75, 0, 0.42], [0, 0.74, 0.04], [0.01, 0, 0.80]])
    kappa_hat = 1.4 / np.diag(sc.inertia)  # J_hat = J / 1.4
    assert np.allclose(sc.kappa_omega, r * kappa_hat[:, None])
    t = 0.7
    assert np.allclose(sc.zeta_v(t), [1, 1 - np.sin(t) - 0.5 * np.sin(5 * t) + 0.2 * np.sin(10 * t), 0])
    assert np.allclose(sc.zeta_omega(t), [0, 1 + 0.1 * np.sin(t) + 0.05 * np.sin(5 * t) - 0.02 * np.sin(10 * t), 0])
    assert not sc.ground.enabled and not sc.initial.landed and not sc.sensors.enabled
    assert sc.rate_controller.mode == "pid"
    assert np.allclose(sc.rate_controller.inertia, sc.inertia)  # the rate loop's J defaults to the truth
    assert sc.initial.thrust_n == pytest.approx(sc.hover_thrust_n)


def test_other_presets():
    kv = load_scenario("paper_table1_kv_true")
    assert kv.kappa_v == pytest.approx(1 / 0.45) and kv.hover_thrust_n == pytest.approx(4.4145)
    gr = load_scenario("paper_table1_ground")
    assert gr.ground.enabled and gr.initial.landed and gr.sensors.enabled
    sih = load_scenario("px4_sih_quadx")
    assert sih.mass_kg == 1.0 and sih.actuator.thrust_max_n == 20.0 and sih.actuator.motor_tau_s == 0.05
    assert np.allclose(sih.inertia, np.diag([0.025, 0.025, 0.030]))
    assert np.allclose(sih.torque_effectiveness, np.eye(3)) and sih.zeta_v.is_zero
    assert sih.initial.landed and sih.ground.enabled and sih.sensors.enabled
    gust = load_scenario("gusty_sih")
    assert np.allclose(gust.wind.mean_mps, [2, 1, 0]) and np.allclose(gust.wind.gust_sigma_mps, 0.8)
    assert gust.mass_changes == ((20.0, 1.2),)


def test_load_by_path_and_overrides(tmp_path):
    p = tmp_path / "mine.yaml"
    p.write_text(yaml.safe_dump({**MINIMAL, "description": "test"}))
    sc = load_scenario(str(p))
    assert sc.name == "mine" and sc.mass_kg == 1.0 and sc.gravity == 9.81
    assert np.allclose(sc.torque_effectiveness, np.eye(3)) and sc.zeta_v.is_zero
    sc2 = load_scenario(p, overrides={"mass_kg": 1.5, "actuator": {"thrust_max_n": 30.0}})
    assert sc2.mass_kg == 1.5 and sc2.actuator.thrust_max_n == 30.0 and sc2.actuator.thr_mdl_fac == 0.0


def test_missing_preset_lists_available():
    with pytest.raises(ScenarioError) as ei:
        load_scenario("paper_tabel1")
    msg = str(ei.value)
    for name in PRESETS:
        assert name in msg
    with pytest.raises(ScenarioError):
        load_scenario("/nonexistent/dir/x.yaml")


def _err(data) -> ScenarioError:
    with pytest.raises(ScenarioError) as ei:
        scenario_from_dict(data)
    return ei.value


@pytest.mark.parametrize(
    ("patch", "field", "fragment"),
    [
        ({"mass_kg": -1.0}, "mass_kg", "> 0"),
        ({"mass_kg": "heavy"}, "mass_kg", "a number"),
        ({"inertia": [0.01, -0.01, 0.02]}, "inertia", "positive definite"),
        ({"inertia": [[0.01, 0.001, 0], [0, 0.01, 0], [0, 0, 0.02]]}, "inertia", "symmetric"),
        ({"actuator": {"thrust_mx_n": 20.0}}, "actuator.thrust_mx_n", "thrust_max_n"),
        ({"actuator": {"thrust_max_n": 5.0}}, "actuator.thrust_max_n", "hover thrust"),
        ({"actuator": {"thr_mdl_fac": 1.5}}, "actuator.thr_mdl_fac", "<= 1"),
        ({"actuator": {"torque_max_nm": [1.0, 1.0]}}, "actuator.torque_max_nm", "3 numbers"),
        ({"zeta_v": {"sines": [{"axis": 3, "amplitude": 1.0, "omega": 1.0}]}}, "zeta_v.sines[0].axis", "0, 1 or 2"),
        ({"zeta_omega": {"sines": [{"axis": 0, "amplitude": 1.0}]}}, "zeta_omega.sines[0].omega", "required"),
        ({"zeta_v": {"constnat": [1, 0, 0]}}, "zeta_v.constnat", "constant"),
        ({"rate_controller": {"mode": "lqr"}}, "rate_controller.mode", "'pid'"),
        ({"rate_controller": {"p": [40, 40]}}, "rate_controller.p", "3 numbers"),
        ({"sensors": {"enabled": "yes"}}, "sensors.enabled", "true or false"),
        ({"wind": {"gust_time_constant_s": 0.0}}, "wind.gust_time_constant_s", "> 0"),
        ({"wind": {"gust_time_constant_s": 1.0, "gust_length_scale_m": 10.0}}, "wind.gust_length_scale_m",
         "not both"),
        ({"mass_changes": [{"t_s": 5.0, "mass_kg": 0.0}]}, "mass_changes[0].mass_kg", "> 0"),
        ({"mass_changes": [{"t_s": 5.0, "mass_kg": 5.0}]}, "actuator.thrust_max_n", "mass 5"),
        ({"initial": {"landed": True}}, "initial.landed", "ground.enabled"),
        ({"initial": {"position": [0, 0, 1.0]}, "ground": {"enabled": True}}, "initial.position", "underground"),
        ({"initial": {"landed": True, "position": [0, 0, -1.0]}, "ground": {"enabled": True}},
         "initial.position", "ground.z"),
        ({"initial": {"quaternion": [0, 0, 0, 0]}}, "initial.quaternion", "non-zero"),
        ({"ground": {"z_m": 0.0}}, "ground.z_m", "'z'"),
        ({"gravity": float("nan")}, "gravity", ">= 0"),
        ({"seed": -3}, "seed", "integer >= 0"),
        ({"mass": 1.0}, "mass", "mass_kg"),
    ],
)
def test_scenario_errors_name_the_field(patch, field, fragment):
    e = _err({**MINIMAL, **patch})
    assert e.field == field
    assert fragment in str(e)
    assert field in str(e)


def test_required_fields_and_non_mapping(tmp_path):
    assert _err({"inertia": [0.01, 0.01, 0.02]}).field == "mass_kg"
    assert _err({"mass_kg": 1.0}).field == "inertia"
    assert _err({**MINIMAL, "actuator": [1, 2]}).field == "actuator"
    bad = tmp_path / "bad.yaml"
    bad.write_text("mass_kg: [1, 2\n")
    with pytest.raises(ScenarioError) as ei:
        load_scenario(bad)
    assert ei.value.field == "<file>"
    lst = tmp_path / "list.yaml"
    lst.write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError):
        load_scenario(lst)
    typo = tmp_path / "typo.yaml"
    typo.write_text(yaml.safe_dump({**MINIMAL, "actuator": {"thrust_max_n": 20.0, "motor_tau": 0.05}}))
    with pytest.raises(ScenarioError, match=r"actuator\.motor_tau.*did you mean 'motor_tau_s'") as ei:
        load_scenario(typo)
    assert str(typo) in str(ei.value)


def test_alternative_forms():
    sc = scenario_from_dict({
        **MINIMAL,
        "torque_effectiveness": [1.0, 0.9, 0.8],
        "drag_n_per_mps": [0.1, 0.2, 0.3],
        "mass_changes": [[10.0, 1.1], {"t_s": 5.0, "mass_kg": 0.9}],
        "wind": {"mean_mps": [3.0, 4.0, 0.0], "gust_sigma_mps": [1.0, 1.0, 0.5], "gust_length_scale_m": 50.0},
        "initial": {"euler_deg": [0.0, 0.0, 90.0]},
    })
    assert np.allclose(sc.torque_effectiveness, np.diag([1.0, 0.9, 0.8]))
    assert sc.mass_changes == ((5.0, 0.9), (10.0, 1.1))  # sorted
    assert np.allclose(sc.wind.gust_time_constant_s, 50.0 / 5.0)  # tau = L / |mean wind|
    assert np.allclose(sc.initial.quaternion, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert sc.mass_at(0.0) == 1.0 and sc.mass_at(7.0) == 0.9 and sc.mass_at(11.0) == 1.1
    assert sc.hover_thrust_at(2.0) == pytest.approx(2 * 9.81)
