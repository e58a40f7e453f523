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
    """l1-paper settles about 9.7 Ts metres low (docs/paper-readings.md); the compensated law does not."""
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


# ------------------------------------------------------------------------------------------------------
# PX4's rate loop: the "fopdt" inner loop, the held position, the SIH missions' targets
# ------------------------------------------------------------------------------------------------------

PX4_RATE_NOISE = (0.088, 0.033, 0.015)  # PX4 SITL SIH's body-rate std in hover (ATTITUDE_QUATERNION), rad/s


def test_fopdt_inner_loop_reproduces_the_vehicle_files_step_response():
    """A 1 rad/s roll step and a thrust step through FopdtRateLoop into the plant (as simulate.run does):
    the true roll rate reaches 63 % at L + tau and 90 % at L + tau ln 10 of the vehicle file's model."""
    from dataclasses import replace

    from plant_emulator.scenario import load_scenario
    from plant_emulator.vehicle import Vehicle

    model = mission.load_vehicle("px4_sih_quadx").rate_loop
    sc = load_scenario("paper_table1", overrides={"sensors": {"enabled": False},
                                                  "zeta_v": {"constant": [0, 0, 0], "sines": []},
                                                  "zeta_omega": {"constant": [0, 0, 0], "sines": []}})
    sc = replace(sc, rate_controller=replace(sc.rate_controller, mode="first_order", tau_s=simulate.FOLLOW_TAU_S))
    veh = Vehicle(sc, physics_hz=1000.0, rate_loop="first_order")
    h = 1e-3
    loop = simulate.FopdtRateLoop(model, h, sc.hover_thrust_n)
    loop.push(0.0, np.array([1.0, 0.0, 0.0]), sc.hover_thrust_n + 1.0)
    t, w, thrust = [], [], []
    for j in range(400):
        rates, T = loop.step(j * h)
        veh.command_rates(rates, T)
        veh.advance(h)
        t.append(veh.t)
        w.append(veh.state.body_rates[0])
        thrust.append(T)
    t, w = np.array(t), np.array(w)
    L, tau = model.fopdt_delay_s[0], model.fopdt_tau_s[0]
    assert t[np.argmax(w >= 0.632)] == pytest.approx(L + tau, abs=0.003)
    assert t[np.argmax(w >= 0.9)] == pytest.approx(L + tau * np.log(10), abs=0.004)
    assert np.all(np.abs(w[t < L]) < 1e-9)  # nothing before the dead time
    k = int(np.argmax(np.array(thrust) > sc.hover_thrust_n + 0.5))
    assert k * h == pytest.approx(model.thrust_delay_s, abs=1.5 * h)


def test_position_every_holds_position_and_velocity():
    m = mission.load("missions/hover.yaml")
    r = simulate.run(m, inner_loop="fopdt", duration=0.4, position_every=2)
    assert r.summary["position_every"] == 2 and r.summary["delay_steps"] == 0
    assert np.array_equal(r.position[0::2][:-1], r.position[1::2][: len(r.position[0::2]) - 1])
    assert not np.array_equal(r.position[1::2], r.position[2::2][: len(r.position[1::2])])
    with pytest.raises(ValueError, match="fopdt"):
        simulate.run(mission.load(FIG3), inner_loop="fopdt", duration=0.1)  # the paper vehicle has no rate_loop


def _twin_available() -> bool:
    from plant_emulator.scenario import load_scenario
    from plant_emulator.vehicle import make_vehicle

    return type(make_vehicle(load_scenario("px4_sih_quadx"))).__name__ == "SihVehicle"


# Estimator errors of the test runs, fixed here so that the figures test the gains, not a noise model
# that may change: LOW is a smaller EKF-like spec (velocity 2 cm/s over 0.2 s, integrated into the
# position as EKF2's is, with 1 s of pull-back, plus 3 mm of independent position noise; attitude 2 mrad;
# no attitude error); None keeps the scenario's own (px4_sih_quadx today: velocity 4.5/4.5/7 cm/s over
# 0.5 s integrated into the position, EKF2's attitude error and what it integrates into, fitted to PX4
# SITL's EKF2 against SIH's truth). The SIH missions take the position's derivative for the velocity up
# to 4-8 rad/s (the velocity observer), so an independent position noise of 1 cm, as an earlier spec had,
# would be differentiated into the law, which EKF2's consistent errors are not.
LOW = {"enabled": True, "position_std_m": 0.003, "position_tau_s": 1.0, "velocity_std_mps": 0.02,
       "velocity_tau_s": 0.2, "attitude_std_rad": 0.002, "tilt_error_std_rad": 0.0,
       "integrate_velocity_error": True, "position_error_tau_s": 1.0}


def _sih_scenario(case: str, sensors: dict | None = LOW):
    from plant_emulator.scenario import load_scenario

    over = {"nominal": {}, "mass1.25": {"mass_kg": 1.25, "px4_params": {"SIH_MASS": 1.25}},
            "P0.7": {"px4_params": {"MC_ROLLRATE_P": 0.105, "MC_PITCHRATE_P": 0.105}},
            "P1.3": {"px4_params": {"MC_ROLLRATE_P": 0.195, "MC_PITCHRATE_P": 0.195}}}[case]
    over = dict(over)
    if sensors is not None:
        over["sensors"] = sensors
    if not _twin_available():
        over.pop("px4_params", None)
    return load_scenario("px4_sih_quadx", overrides=over)


# the targets of PX4 SITL (docs/px4-sitl.md): hover <= 5 cm RMS, <= 10 cm max, tilt <= 3 deg; figure8 and
# paper_fig3_sih <= 10 cm RMS
TARGETS = {"hover": (0.05, 0.10, 3.0), "figure8": (0.10, None, None), "paper_fig3_sih": (0.10, None, None)}


@pytest.mark.slow
@pytest.mark.parametrize(
    "name,rate,every,inner,case",
    [
        ("hover", 250.0, 2, "fopdt", "nominal"),
        ("hover", 50.0, 1, "fopdt", "mass1.25"),
        ("hover", 250.0, 2, "twin", "nominal"),
        ("hover", 100.0, 1, "twin", "P0.7"),
        ("hover", 50.0, 1, "twin", "P1.3"),
        ("figure8", 250.0, 2, "fopdt", "nominal"),
        ("figure8", 50.0, 1, "twin", "mass1.25"),
        ("paper_fig3_sih", 250.0, 2, "twin", "P0.7"),
    ],
)
def test_sih_missions_meet_the_px4_targets(name, rate, every, inner, case):
    """The SIH missions' gains in the in-process loop with the LOW estimator errors: on the vehicle file's
    FOPDT (PX4's fitted rate loop) with PX4's body-rate noise as jitter, or on the SIH twin (PX4's
    mc_rate_control, allocation and SIH at 250 Hz, with SIH's gyro noise); the position at 125 Hz when
    flying at 250 Hz."""
    if inner == "twin" and not _twin_available():
        pytest.skip("plant_emulator has no SIH twin")
    m = mission.load(f"missions/{name}.yaml")
    # 5 s of warm-up at the first point stand for the daemon's take-off and settling (4 s + 1 s), during
    # which the adaptation absorbs an unknown mass before the mission clock starts
    r = simulate.run(m, scenario=_sih_scenario(case), rate_hz=rate, position_every=every, warmup_s=5.0,
                     inner_loop="fopdt" if inner == "fopdt" else None,
                     rate_noise_std=PX4_RATE_NOISE if inner == "fopdt" else None)
    s = r.summary
    assert not s["diverged"] and s["vehicle_model"] == ("SihVehicle" if inner == "twin" else "Vehicle")
    rms, mx, tilt = TARGETS[name]
    assert s["rms_position_error_m"] <= rms
    if mx is not None:
        assert s["max_position_error_m"] <= mx
    if tilt is not None:
        assert s["max_tilt_deg"] <= tilt
    assert s["max_body_rate_rad_s"] < 2.0  # far from the 4-5 rad/s clamp of a limit cycle


@pytest.mark.slow
@pytest.mark.skipif(not _twin_available(), reason="plant_emulator has no SIH twin")
@pytest.mark.parametrize("name,rate,every", [("hover", 250.0, 2), ("hover", 50.0, 1), ("figure8", 250.0, 2)])
def test_sih_missions_on_the_twins_own_estimator_errors(name, rate, every):
    """With px4_sih_quadx's own (larger) estimator errors, EKF2's as measured on PX4 SITL (its attitude
    error, the velocity error that integrates from it, the position drift): the error against the estimate
    is then set by what the vehicle has to chase (3-6 cm RMS in hover on the twin, 3.9-5.1 cm on PX4 SITL,
    with the tilt at 5-8 deg on both), so the PX4 targets are not asserted; what is: no limit cycle, bounded
    tilt, and the figures stay near today's (regression pins, 25 % above the values simulated with seed 0:
    hover 3.8 cm / 4.9 deg at 250 Hz, 5.9 cm / 7.1 deg at 50 Hz; figure8 6.5 cm, 7.9 before it had
    gains.reference_feedforward)."""
    m = mission.load(f"missions/{name}.yaml")
    r = simulate.run(m, scenario=_sih_scenario("nominal", sensors=None), rate_hz=rate, position_every=every,
                     warmup_s=5.0)
    s = r.summary
    pins = {("hover", 250.0): (0.038, 4.9), ("hover", 50.0): (0.059, 7.1), ("figure8", 250.0): (0.065, None)}
    rms, tilt = pins[(name, rate)]
    assert not s["diverged"] and s["max_body_rate_rad_s"] < 2.0
    assert s["rms_position_error_m"] <= 1.25 * rms
    if tilt is not None:
        assert s["max_tilt_deg"] <= 1.25 * tilt


@pytest.mark.skipif(not _twin_available(), reason="plant_emulator has no SIH twin")
def test_reference_feedforward_removes_the_figure_eights_tracking_lag():
    """figure8 sets gains.reference_feedforward. On the twin with its estimator errors off (what is left is
    tracking, not chasing the estimate), the law without it lags the path by the C^_v filter (4.6 cm RMS
    at seed 0) and the law with it follows to a few millimetres (0.34 cm)."""
    from dataclasses import replace

    m = mission.load("missions/figure8.yaml")
    assert m.gains.reference_feedforward
    quiet = _sih_scenario("nominal", sensors={"enabled": False})
    on = simulate.run(m, scenario=quiet, position_every=2, warmup_s=2.0).summary
    off = simulate.run(replace(m, gains=replace(m.gains, reference_feedforward=False)), scenario=quiet,
                       position_every=2, warmup_s=2.0).summary
    assert on["rms_position_error_m"] < 0.01 and off["rms_position_error_m"] > 0.03
    assert on["max_position_error_m"] < 0.25 * off["max_position_error_m"]
