"""``offboard design``: the report for a mission, the pre-arm check, and the sampled-data verdict against
the in-process simulation (offboard.simulate with the plant_emulator physics)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from offboard import mission as missions
from offboard import simulate
from offboard.design import _verdict, design_report, format_report, preflight_check
from plant_emulator.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
FIG3 = ROOT / "missions" / "paper_fig3.yaml"
CALM = {"zeta_v": {"constant": [0, 0, 0], "sines": []}, "zeta_omega": {"constant": [0, 0, 0], "sines": []}}


def hover_mission(A_t: float = -30.0, rate_hz: float = 50.0, duration: float = 10.0, **gains):
    data = yaml.safe_load(FIG3.read_text())
    data = copy.deepcopy(data)
    data["trajectory"] = {"type": "hover", "position": [0.0, 0.0, 0.0], "duration_s": duration}
    data["gains"] = {**data["gains"], "A_t": A_t, **gains}
    data["rate_hz"] = rate_hz
    return missions.parse_mission(data, source="test")


@pytest.fixture(scope="module")
def fig3():
    return missions.load(FIG3)


@pytest.fixture(scope="module")
def report(fig3):
    return design_report(fig3)


def test_report_reproduces_table1_and_names_its_C(report):
    a = report["analysis"]
    assert report["scenario"] == "paper_table1" and report["controller"] == "l1" and report["rate_hz"] == 250
    json.dumps(report, allow_nan=False)  # every figure is JSON-serialisable
    nom, true = a["norms"]["nominal"], a["norms"]["true"]
    assert nom["C_used"].startswith("C^") and true["C_used"].startswith("C (true")
    assert nom["G"]["value"] == pytest.approx(0.1366, abs=0.001)
    assert nom["HBf"]["value"] == pytest.approx(0.0365, abs=0.0005)
    assert a["error_system"]["M_H_thrust_n"] == pytest.approx(7.07, abs=0.01)  # g / kappa_v of the scenario
    assert true["G"]["value"] == pytest.approx(0.157, abs=0.001)
    c = a["condition_53"]["nominal"]
    assert -5e-4 < c["margin"] < -2e-4 and c["holds"] is False and c["rho_in_reading"] == "paper"
    assert a["condition_53"]["true"]["margin"] < -0.015
    assert a["bounds"]["nominal"]["rho"] == pytest.approx(16.572)
    poles = np.array(a["filters"]["C_v_hat"]["poles"])
    assert np.all((np.hypot(poles[:, 0], poles[:, 1]) > 26) & (np.hypot(poles[:, 0], poles[:, 1]) < 35.5))
    assert a["filters"]["C_v_hat"]["bandwidth_sigma_max_rad_s"] == pytest.approx(16.1, abs=0.1)
    assert a["sampling"]["Ts"] == pytest.approx(0.004)
    assert a["hover_sag"]["compensated"] is True  # the mission sets gains.bias_compensation
    loop = a["loop"]
    assert loop["stable"] and loop["delay_steps"] == 1 and "PID" in loop["rate_loop"]
    assert report["preflight"]["ok"]
    assert any("(53)" in w for w in report["preflight"]["warnings"])  # a warning, not a refusal


def test_terminal_table(report):
    text = format_report(report)
    for key in ("||G||_L1", "Condition (53)", "margin", "gamma_1 (65)", "C_v_hat", "bandwidth",
                "Sampled-data offboard loop", "most negative stable A_t", "Pre-arm check: PASS"):
        assert key in text, key
    assert "C^ (nominal)" in text and "C (true kappa)" in text


def test_report_without_scenario_is_nominal_only(fig3):
    r = design_report(fig3, scenario="none", rate_hz=100)
    a = r["analysis"]
    assert r["scenario"] is None and set(a["norms"]) == {"nominal"}
    assert "true" not in a["condition_53"]
    assert a["error_system"]["M_H_thrust_n"] == pytest.approx(fig3.vehicle.nominal.hover_thrust_n)
    assert a["loop"]["plant"] == "nominal model" and "first-order" in a["loop"]["rate_loop"]


def test_cli_writes_json_and_exit_codes(tmp_path, capsys):
    from offboard.cli import main

    out = tmp_path / "design.json"
    assert main(["design", str(FIG3), "--json", str(out), "--rate", "50"]) == 0
    data = json.loads(out.read_text())
    assert data["rate_hz"] == 50 and data["analysis"]["loop"]["stable"] is True
    assert "L1 design report" in capsys.readouterr().out
    # the pre-arm check would refuse: exit 1, report still printed
    assert main(["design", str(FIG3), "--rate", "50", "--delay", "2"]) == 1
    assert "REFUSE" in capsys.readouterr().out
    # a bad mission: exit 2 with the error
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nrate_hz: -5\n")
    assert main(["design", str(bad)]) == 2
    assert "offboard design" in capsys.readouterr().err


def test_preflight_rule(fig3):
    ok = preflight_check(fig3, rate_hz=50)
    assert ok.ok and not ok.reasons
    assert any("boundary" in w for w in ok.warnings)  # A_t = -30 is within 15 % of the boundary at 50 Hz
    bad = preflight_check(hover_mission(A_t=-45.0), rate_hz=50)
    assert not bad.ok and "unstable" in bad.reasons[0] and "A_t must be in" in bad.reasons[0]
    assert preflight_check(fig3, rate_hz=50, delay_steps=2).ok is False
    # a non-Hurwitz A is refused (cannot come from valid negative gains: exercised on the rule itself)
    rep = copy.deepcopy(ok.report)
    rep["analysis"]["error_system"]["A_hurwitz"] = False
    assert not _verdict(rep)["ok"]
    # the paper-literal law at 50 Hz earns a sag warning
    lit = preflight_check(fig3, rate_hz=50, controller="l1-paper")
    assert lit.ok and any("low" in w for w in lit.warnings)


def _late_oscillation(res, t_from: float = 5.0) -> tuple[float, float]:
    late = res.t > t_from
    return float(res.error[late].max()), float(res.body_rates[late, :2].std(axis=0).max())


@pytest.mark.parametrize(
    "A_t,delay,expect_stable",
    [
        (-20.0, 1, True),  # paper_fig3_50hz's choice
        (-30.0, 1, True),  # Table I at 50 Hz, one-sample delay: stable, near the boundary (-35)
        (-45.0, 1, False),
        (-30.0, 2, False),  # docs/paper-readings.md's "A_t = -30 is unstable at 50 Hz" needs two samples of delay
    ],
)
def test_sampled_data_verdict_agrees_with_simulation(A_t, delay, expect_stable):
    m = hover_mission(A_t=A_t, rate_hz=50.0)
    rep = design_report(m, "paper_table1", 50.0, inner_loop="pid", delay_steps=delay)
    loop = rep["analysis"]["loop"]
    assert loop["stable"] is expect_stable
    res = simulate.run(m, scenario="paper_table1", controller="l1", rate_hz=50.0, inner_loop="pid",
                       delay_steps=delay)
    err, rate_std = _late_oscillation(res)
    if expect_stable:
        # bounded, small: only the disturbance zeta_v of Table I moves the vehicle
        assert not res.summary["diverged"] and err < 0.08 and rate_std < 1.0
    else:
        # the linear instability grows into a limit cycle held by the body-rate clamp (6 rad/s)
        assert res.summary["diverged"] or (rate_std > 3.0 and err > 0.1)


@pytest.mark.parametrize("rate", [50.0, 125.0])
def test_predicted_hover_sag_matches_simulation(rate):
    sc = load_scenario("paper_table1", overrides=CALM)
    m = hover_mission(A_t=-20.0, rate_hz=rate, duration=12.0)
    rep = design_report(m, sc, rate, controller="l1-paper")
    sag = rep["analysis"]["hover_sag"]
    assert not sag["compensated"]
    lit = simulate.run(m, scenario=sc, controller="l1-paper", rate_hz=rate)
    assert lit.position[-1, 2] == pytest.approx(sag["static_error_m"], rel=0.01)
    comp = simulate.run(m, scenario=sc, controller="l1", rate_hz=rate)
    assert abs(comp.position[-1, 2]) < 1e-3


# ------------------------------------------------------------------------------------------------------
# PX4's rate loop (the vehicle file's FOPDT fitted to PX4 v1.15.2 SITL SIH)
# ------------------------------------------------------------------------------------------------------

HOVER = ROOT / "missions" / "hover.yaml"


def sih_hover(**gains):
    """missions/hover.yaml (SIH vehicle) with other gains; no gains given: Table I's (the old defaults)."""
    data = yaml.safe_load(HOVER.read_text())
    data["gains"] = gains
    return missions.parse_mission(data, source="test")


@pytest.mark.parametrize("rate", [250.0, 100.0])
def test_old_gains_are_refused_on_px4s_rate_loop(rate):
    """What PX4 SITL showed with Table I's gains on the SIH vehicle: a ~2 Hz limit cycle at 250 Hz (the
    body-rate failsafe tripped) and at 100 Hz. The pre-arm check of `offboard fly --connect` (no
    scenario: the vehicle file's rate loop and nominal model) refuses both."""
    old = sih_hover()
    v = preflight_check(old, "none", rate)
    assert not v.ok and "unstable" in v.reasons[0] and "A_t must be in" in v.reasons[0]
    loop = v.report["analysis"]["loop"]
    assert "FOPDT" in loop["rate_loop"] and loop["delay_steps"] == 0
    assert v.report["rate_loop_source"] == "vehicle file"
    # with the mission's scenario (the emulator's SIH twin, PX4's own rate loop) the vehicle's loop too
    rep = design_report(old, None, rate)
    assert rep["rate_loop_source"] == "vehicle file" and not rep["preflight"]["ok"]
    # the emulator's generic 1 kHz PID would have hidden it; a generic scenario is checked on its own loop
    assert preflight_check(old, None, rate, inner_loop="pid").ok
    gen = design_report(old, "paper_table1_ground", rate)
    assert gen["rate_loop_source"] == "scenario" and "PID rate loop" in gen["analysis"]["loop"]["rate_loop"]


@pytest.mark.parametrize(
    "name,rate,every",
    [(n, 250.0, 2) for n in ("hover", "square", "figure8", "gust_payload", "paper_fig3_sih")]
    + [(n, r, 1) for n in ("hover", "figure8") for r in (100.0, 50.0)],  # square/gust/fig3_sih share figure8's
)
def test_sih_missions_pass_with_margin(name, rate, every):
    m = missions.load(ROOT / "missions" / f"{name}.yaml")
    rep = design_report(m, "none", rate, position_every=every)
    loop = rep["analysis"]["loop"]
    assert rep["preflight"]["ok"] and loop["stable"] and loop["position_every"] == every
    assert not [w for w in rep["preflight"]["warnings"] if "margin" in w and "(53)" not in w]
    for ax in ("x", "y", "z"):
        k_lo, k_hi = loop["gain_margin"][ax]
        assert k_hi > 2.4 and k_lo < 0.25, ax  # at least 7.6 dB up and down
        assert loop["delay_margin_s"][ax] > 0.05, ax
    lo, hi = loop["A_t_current_interval"]
    assert lo < 2.0 * loop["A_t"]  # A_t could double before the sampled-data boundary


def test_design_cli_inner_loop_choices(tmp_path, capsys):
    from offboard.cli import main

    out = tmp_path / "d.json"
    assert main(["design", str(HOVER), "--scenario", "none", "--json", str(out), "--position-every", "2"]) == 0
    text = capsys.readouterr().out
    assert "FOPDT rate loop" in text and "gain margin" in text and "delay margin" in text
    assert "position every 2 periods" in text
    data = json.loads(out.read_text())
    assert data["analysis"]["loop"]["delay_steps"] == 0 and data["position_every"] == 2
    assert main(["design", str(HOVER), "--inner-loop", "pid"]) == 0
    assert "PID rate loop" in capsys.readouterr().out
    assert main(["design", str(FIG3), "--inner-loop", "fopdt"]) == 2  # the paper vehicle has no rate_loop
    assert "no rate_loop" in capsys.readouterr().err


def _twin_available() -> bool:
    from plant_emulator.vehicle import make_vehicle

    return type(make_vehicle(load_scenario("px4_sih_quadx"))).__name__ == "SihVehicle"


@pytest.mark.skipif(not _twin_available(), reason="plant_emulator has no SIH twin")
@pytest.mark.parametrize("old", [True, False])
def test_verdict_agrees_with_the_sih_twin(old):
    """The design check on the fitted FOPDT predicts what the SIH twin (PX4's mc_rate_control, allocation,
    SIH motors at 250 Hz) does at 250 Hz with the position at 125 Hz: Table I's gains limit-cycle with the
    rate commands at the +-4 rad/s clamp and ~30 deg of tilt (PX4: 32 deg, failsafe), the new ones hover.
    The estimator errors are fixed to a small EKF-like spec (position 1 cm, velocity 2 cm/s) so that the
    figures test the loop, not the twin's noise model; the twin's EKF2-sized attitude error (0.8 deg in
    roll) stays, and with it the hover tilts 3.0-3.6 deg (seeds 0-3) with its rate commands below
    0.5 rad/s."""
    m = sih_hover() if old else missions.load(HOVER)
    v = preflight_check(m, "none", 250.0, position_every=2)
    assert v.ok is (not old)
    sc = load_scenario("px4_sih_quadx", overrides={"sensors": {
        "enabled": True, "position_std_m": 0.01, "position_tau_s": 1.0, "velocity_std_mps": 0.02,
        "velocity_tau_s": 0.2, "attitude_std_rad": 0.002}})
    res = simulate.run(m, scenario=sc, rate_hz=250.0, position_every=2, duration=6.0, warmup_s=1.0)
    assert res.summary["vehicle_model"] == "SihVehicle"
    late = res.t > 2.0
    if old:
        assert np.abs(res.body_rates[late, :2]).max() >= 3.99 and res.tilt_deg[late].max() > 20.0
    else:
        assert res.tilt_deg[late].max() < 5.0 and res.summary["max_position_error_m"] < 0.1
        assert np.abs(res.body_rates[late, :2]).max() < 1.0  # far from the clamp


def test_vertical_gains_are_checked_on_the_down_axis():
    """gains.vertical: the z axis' loop flies its own A_x, A_v, A_t and C_v. A vertical set that the twin
    flies (Table I's C_v, A_t -30) passes; one that diverged on the twin (A_x -3, A_v -4, A_t -20 with
    Table I's C_v at half bandwidth) is refused, naming the down axis' A_t; the error system is diagonal."""
    data = yaml.safe_load(HOVER.read_text())
    data["gains"]["vertical"] = {"A_x": -2.0, "A_v": -4.0, "A_t": -30.0, "dv_num": 18280.0,
                                 "dv_den": [96.0, 3069.0, 0.0]}
    good = missions.parse_mission(data, source="test")
    rep = design_report(good, "none", 250.0, position_every=2)
    loop = rep["analysis"]["loop"]
    assert rep["preflight"]["ok"] and loop["stable"] and loop["A_t_axes"] == {"x": -8.0, "y": -8.0, "z": -30.0}
    assert loop["gain_margin"]["z"][1] > 2.4 and loop["delay_margin_s"]["z"] > 0.03
    assert "z flies A_t = -30 of gains.vertical" in format_report(rep)
    data["gains"]["vertical"] = {"A_x": -3.0, "A_v": -4.0, "A_t": -20.0, "dv_num": 2285.0,
                                 "dv_den": [48.0, 767.25, 0.0]}
    bad = preflight_check(missions.parse_mission(data, source="test"), "none", 250.0)
    assert not bad.ok and "on axis z, A_t = -20 of gains.vertical" in bad.reasons[0]
    r = simulate.run(missions.parse_mission(data, source="test"), seed=1, warmup_s=3.0, duration=15.0,
                     position_every=2)
    assert r.summary["diverged"] or r.summary["max_position_error_m"] > 0.5  # the twin agrees
