"""Section IV's claims, flown in the in-process simulation (controller + plant_emulator physics)."""

import numpy as np
import pytest

from offboard import mission, simulate

FIG3 = "missions/paper_fig3.yaml"


@pytest.fixture(scope="module")
def fig3():
    return mission.load(FIG3)


@pytest.fixture(scope="module")
def onboard(fig3):
    return simulate.run(fig3, scenario="paper_table1", controller="l1-onboard", rate_hz=1000.0)


def test_onboard_law_reproduces_fig3(onboard):
    """The full onboard law (Ts = 1e-3) on Table I's plant: error <= 7 cm, RMS <= 2.5 cm (cold start)."""
    s = onboard.summary
    assert not s["diverged"] and s["nonfinite_setpoints"] == 0
    assert s["max_position_error_m"] <= 0.07
    assert s["rms_position_error_m"] <= 0.025
    # the paper reports ||u|| < 4.9 and ||sigma_v|| < 10.6 with kappa_v = 1/m; with the printed kappa_v
    # (hover 7.07 N) the thrust stays near hover and sigma_v near g kappa^/kappa = 12.6
    assert 6.5 < s["max_thrust_n"] < 9.0
    assert 12.0 < s["max_sigma_v"] < 16.0


def test_nonadaptive_baseline_is_ten_times_worse(fig3, onboard):
    nonad = simulate.run(fig3, controller="backstepping", rate_hz=250.0)
    assert nonad.summary["rms_position_error_m"] >= 10 * onboard.summary["rms_position_error_m"]
    # the notes: it deviates by 0.6-0.9 m on this manoeuvre
    assert 0.5 < nonad.summary["max_position_error_m"] < 1.2


@pytest.mark.parametrize("path, rate, bound", [(FIG3, 250.0, 0.03), ("missions/paper_fig3_50hz.yaml", 50.0, 0.035)])
def test_offboard_law_at_mavlink_rates(path, rate, bound):
    """Rate + thrust through the plant's 1 kHz PID rate loop, one-sample command delay; Table I gains at
    250 Hz, A_t = -20 at 50 Hz (paper_fig3_50hz)."""
    m = mission.load(path)
    assert m.rate_hz == rate
    r = simulate.run(m, controller="l1", inner_loop="pid", delay_steps=1)
    assert r.summary["delay_steps"] == 1 and r.summary["rate_hz"] == rate
    assert r.summary["rms_position_error_m"] <= bound
    assert r.summary["max_position_error_m"] <= 0.10


def test_paper_literal_law_hangs_low_by_the_sampling_bias(fig3):
    """l1-paper settles about 9.7 Ts metres low (NOTES-paper.md); the compensated law does not."""
    for rate in (50.0, 125.0):
        lit = simulate.run(fig3, controller="l1-paper", rate_hz=rate, duration=8.0, warmup_s=3.0)
        comp = simulate.run(fig3, controller="l1", rate_hz=rate, duration=8.0, warmup_s=3.0)
        hold = (lit.t > 0.0) & (lit.t < 1.0)  # hold phase: x_T = 0 before the first set-point change
        sag = np.mean(lit.position[hold, 2] - lit.reference[hold, 2])
        assert sag == pytest.approx(9.7 / rate, rel=0.25)
        sag_c = np.mean(comp.position[hold, 2] - comp.reference[hold, 2])
        assert abs(sag_c) < 0.2 * sag


def test_pid_baseline_flies_but_does_not_compensate(fig3):
    r = simulate.run(fig3, controller="pid", rate_hz=250.0)
    assert not r.summary["diverged"]
    assert 0.05 < r.summary["rms_position_error_m"] < 1.5


def test_nominal_plant_matches_the_reference_system(fig3):
    """A plant that matches the nominal model (no uncertainty, no disturbance). In the hold phases the
    tracking error is zero. During the manoeuvre the paper's law keeps the error of its reference system
    (52), in which sigma passes C(s) (eta_ref = C sigma_ref): the same as the nonadaptive law that knows
    sigma exactly. Adaptation adds nothing to it (within a millimetre)."""
    nominal = {
        "mass_kg": 0.5625, "inertia": [0.0048571, 0.0048571, 0.008], "drag_n_per_mps": 0.18 * 0.5625,
        "thrust_efficiency": 1.0, "torque_effectiveness": 1.0,
        "zeta_v": {"constant": [0, 0, 0], "sines": []}, "zeta_omega": {"constant": [0, 0, 0], "sines": []},
    }
    from plant_emulator.scenario import load_scenario

    sc = load_scenario("paper_table1", overrides=nominal)
    adaptive = simulate.run(fig3, scenario=sc, controller="l1-onboard", rate_hz=1000.0, duration=12.0)
    exact = simulate.run(fig3, scenario=sc, controller="backstepping", rate_hz=1000.0, duration=12.0,
                         delay_steps=0)
    assert np.max(adaptive.error[adaptive.t < 1.0]) < 1e-6
    assert np.max(np.abs(adaptive.error - exact.error)) < 1e-3
    assert adaptive.summary["max_position_error_m"] < 0.015


def test_summary_keys_and_json(fig3, tmp_path):
    r = simulate.run(fig3, controller="l1", rate_hz=100.0, duration=2.0)
    for k in ("rms_position_error_m", "max_position_error_m", "max_thrust_n", "max_body_rate_rad_s",
              "max_sigma_v", "max_z_tilde", "controller", "rate_hz"):
        assert k in r.summary
    simulate.write_summary(r.summary, tmp_path / "s.json")
    assert (tmp_path / "s.json").read_text().startswith("{")
