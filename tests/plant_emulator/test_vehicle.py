"""Vehicle: closed-form checks of the physics, rate loops, ground contact, mass changes, sensors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst

from plant_emulator.dynamics import quat_to_rotmat
from plant_emulator.scenario import load_scenario
from plant_emulator.vehicle import Measurement, RigidBodyState, Vehicle

G = 9.81
CALM = {
    "zeta_v": {"constant": [0.0, 0.0, 0.0], "sines": []},
    "zeta_omega": {"constant": [0.0, 0.0, 0.0], "sines": []},
}


def paper(**over):
    """paper_table1 without disturbances (and optional overrides)."""
    return load_scenario("paper_table1", overrides={**CALM, **over})


def airborne_sih(**over):
    """px4_sih_quadx hovering in the air at 10 m, noise off."""
    base = {"initial": {"landed": False, "position": [0.0, 0.0, -10.0], "thrust_n": "hover"},
            "sensors": {"enabled": False}}
    for k, v in over.items():
        base[k] = {**base.get(k, {}), **v} if isinstance(v, dict) and k in base else v
    return load_scenario("px4_sih_quadx", overrides=base)


# --- API basics -------------------------------------------------------------------------------------


def test_api_types_and_time_rounding():
    veh = Vehicle(load_scenario("paper_table1"))
    assert veh.t == 0.0
    st = veh.state
    assert isinstance(st, RigidBodyState)
    assert st.position.shape == (3,) and st.quaternion.shape == (4,)
    st.position[0] = 99.0  # a copy
    assert veh.state.position[0] == 0.0
    veh.advance(0.0104)
    assert veh.t == pytest.approx(0.010)
    veh.advance(0.0)  # at least one step
    assert veh.t == pytest.approx(0.011)
    m = veh.measure()
    assert isinstance(m, Measurement) and m.specific_force_body.shape == (3,)
    veh.reset()
    assert veh.t == 0.0 and np.allclose(veh.state.position, 0.0)
    with pytest.raises(ValueError):
        veh.advance(-1.0)
    with pytest.raises(ValueError):
        veh.command_rates([0.0, 0.0], 1.0)
    with pytest.raises(ValueError):
        Vehicle(load_scenario("paper_table1"), rate_loop="lqr")


# --- translational dynamics (1)-(2) -------------------------------------------------------------------


def test_free_fall_is_half_g_t_squared():
    veh = Vehicle(paper(drag_n_per_mps=0.0))
    veh.command_torques([0.0, 0.0, 0.0], 0.0)
    veh.advance(2.0)
    st = veh.state
    assert st.position[2] == pytest.approx(0.5 * G * 4.0, rel=1e-9)
    assert st.velocity[2] == pytest.approx(G * 2.0, rel=1e-9)
    assert np.allclose(st.position[:2], 0.0, atol=1e-12)
    m = veh.measure()
    assert np.allclose(m.specific_force_body, 0.0, atol=1e-9)  # free fall: accelerometer reads 0
    assert np.allclose(m.acceleration_ned, [0.0, 0.0, G], atol=1e-9)


@pytest.mark.parametrize("name", ["paper_table1", "paper_table1_kv_true"])
def test_hover_thrust_holds_position(name):
    sc = load_scenario(name, overrides=CALM)
    veh = Vehicle(sc)
    veh.command_rates([0.0, 0.0, 0.0], sc.hover_thrust_n)
    veh.advance(3.0)
    st = veh.state
    assert np.allclose(st.position, 0.0, atol=1e-9)
    assert np.allclose(st.velocity, 0.0, atol=1e-9)
    assert np.allclose(veh.true_acceleration_ned(), 0.0, atol=1e-9)
    assert np.allclose(veh.measure().specific_force_body, [0.0, 0.0, -G], atol=1e-9)


def test_thrust_gain_is_eta_over_m():
    sc = paper(drag_n_per_mps=0.0)
    veh = Vehicle(sc)
    veh.command_torques([0.0, 0.0, 0.0], 10.0)
    veh.advance(0.001)
    a = veh.true_acceleration_ned()
    assert a[2] == pytest.approx(G - sc.kappa_v * 10.0, rel=1e-12)
    assert sc.kappa_v == pytest.approx(0.78 / 0.5625)


def test_disturbances_reproduced_as_specified():
    """Thrust 0, no drag: v_dot = g e_z + zeta_v(t) whatever the attitude; the y-spin from zeta_omega
    alone (a principal axis, so no gyroscopic term) integrates in closed form."""
    sc = load_scenario("paper_table1", overrides={"drag_n_per_mps": 0.0})
    veh = Vehicle(sc)
    veh.command_torques([0.0, 0.0, 0.0], 0.0)
    for t_check in (0.5, 1.0, 2.0):
        veh.advance(t_check - veh.t)
        t = veh.t
        zv = np.array([1.0, 1 - math.sin(t) - 0.5 * math.sin(5 * t) + 0.2 * math.sin(10 * t), 0.0])
        assert np.allclose(veh.true_acceleration_ned(), [0.0, 0.0, G] + zv, atol=1e-9)
        assert np.allclose(sc.zeta_v(t), zv)
        vy = t + (math.cos(t) - 1) + 0.1 * (math.cos(5 * t) - 1) - 0.02 * (math.cos(10 * t) - 1)
        assert veh.state.velocity[1] == pytest.approx(vy, abs=1e-9)
        wy = t + 0.1 * (1 - math.cos(t)) + 0.01 * (1 - math.cos(5 * t)) - 0.002 * (1 - math.cos(10 * t))
        assert veh.state.body_rates[1] == pytest.approx(wy, abs=1e-9)
        assert abs(veh.state.body_rates[0]) < 1e-12 and abs(veh.state.body_rates[2]) < 1e-12


def test_drag_and_wind_terminal_velocity():
    wind = [3.0, -2.0, 0.5]
    sc = paper(drag_n_per_mps=[0.9, 0.45, 0.3], wind={"mean_mps": wind})
    veh = Vehicle(sc)
    veh.command_torques([0.0, 0.0, 0.0], 0.0)
    veh.advance(30.0)  # slowest time constant m/d = 1.5 s
    expected = np.array(wind) + np.array([0.0, 0.0, sc.mass_kg * G / 0.3])
    assert np.allclose(veh.state.velocity, expected, atol=1e-6)


# --- rotational dynamics (3), (5) ---------------------------------------------------------------------


def test_torque_free_spin_conserves_momentum_and_energy():
    sc = paper(inertia=[0.01, 0.02, 0.03], initial={"body_rates": [1.0, 0.05, 2.0]})
    veh = Vehicle(sc)
    veh.command_torques([0.0, 0.0, 0.0], 0.0)
    j = np.diag([0.01, 0.02, 0.03])

    def invariants():
        st = veh.state
        w = st.body_rates
        return st.rotation @ (j @ w), 0.5 * w @ j @ w

    l0, e0 = invariants()
    w_start = veh.state.body_rates.copy()
    for _ in range(20):
        veh.advance(0.25)
        l1, e1 = invariants()
        assert np.allclose(l1, l0, rtol=0, atol=1e-9 * np.linalg.norm(l0) + 1e-12)
        assert e1 == pytest.approx(e0, rel=1e-9)
        assert np.linalg.norm(veh.state.quaternion) == pytest.approx(1.0, abs=1e-14)
    # the asymmetric spin really does tumble (the body rates change)
    assert np.linalg.norm(veh.state.body_rates - w_start) > 0.01


def test_yaw_spin_kinematics():
    sc = paper(initial={"body_rates": [0.0, 0.0, 0.5]})
    veh = Vehicle(sc)
    veh.command_torques([0.0, 0.0, 0.0], sc.hover_thrust_n)
    veh.advance(2.0)
    r = veh.state.rotation
    assert math.atan2(r[1, 0], r[0, 0]) == pytest.approx(1.0, abs=1e-9)
    assert np.allclose(veh.state.position, 0.0, atol=1e-9)


def test_torque_effectiveness_matrix_applied():
    sc = paper()
    veh = Vehicle(sc)
    tau = np.array([1e-3, -2e-3, 5e-4])
    veh.command_torques(tau, sc.hover_thrust_n)
    veh.advance(0.001)
    w = veh.state.body_rates
    # after one step from rest: w ~ kappa_omega tau h (the gyroscopic term is second order)
    assert np.allclose(w, sc.kappa_omega @ tau * 1e-3, rtol=1e-4, atol=1e-12)


# --- rate loops ---------------------------------------------------------------------------------------


def test_pid_rate_loop_tracks_step():
    sc = paper()
    veh = Vehicle(sc, rate_loop="pid")
    sp = [0.5, -0.3, 0.2]
    veh.command_rates(sp, sc.hover_thrust_n)
    veh.advance(0.05)
    w_early = veh.state.body_rates
    assert np.all(np.abs(w_early) > 0.5 * np.abs(sp))  # ~40 rad/s bandwidth: mostly there in 50 ms
    veh.advance(0.45)
    assert np.allclose(veh.state.body_rates, sp, atol=0.02 * 0.5)


def test_pid_rejects_rotational_disturbance():
    sc = load_scenario("paper_table1")  # zeta_omega ~ 1 rad/s^2 on y, and E != I
    veh = Vehicle(sc)
    veh.command_rates([0.0, 0.0, 0.0], sc.hover_thrust_n)
    veh.advance(5.0)
    assert np.all(np.abs(veh.state.body_rates) < 0.02)


def test_first_order_rate_loop():
    sc = paper()
    veh = Vehicle(sc, rate_loop="first_order")
    assert veh.rate_loop == "first_order"
    sp = np.array([1.0, -0.5, 0.25])
    veh.command_rates(sp, sc.hover_thrust_n)
    veh.advance(0.02)
    assert np.allclose(veh.state.body_rates, sp * (1 - math.exp(-1.0)), rtol=1e-6)


# --- actuators ----------------------------------------------------------------------------------------


def test_motor_lag_time_constant():
    sc = airborne_sih()
    veh = Vehicle(sc)
    t0 = sc.hover_thrust_n
    assert veh.thrust_n == pytest.approx(t0)
    veh.command_rates([0.0, 0.0, 0.0], 15.0)
    for t in (0.01, 0.05, 0.1):
        veh.advance(t - veh.t)
        assert veh.thrust_n == pytest.approx(15.0 + (t0 - 15.0) * math.exp(-t / 0.05), rel=1e-9)
    veh.command_rates([0.0, 0.0, 0.0], 100.0)  # saturates at thrust_max_n
    veh.advance(1.0)
    assert veh.thrust_n == pytest.approx(20.0, rel=1e-6)


def test_command_normalized_thrust_curve():
    sc = airborne_sih(actuator={"thr_mdl_fac": 0.3, "motor_curve_fac": 0.3, "motor_tau_s": 0.0})
    veh = Vehicle(sc)
    veh.command_normalized([0.0, 0.0, 0.0], 0.6)
    veh.advance(0.001)
    assert veh.thrust_n == pytest.approx(0.6 * 20.0, rel=1e-12)  # equal factors: linear
    sc2 = airborne_sih(actuator={"thr_mdl_fac": 0.0, "motor_curve_fac": 0.5, "motor_tau_s": 0.0})
    veh2 = Vehicle(sc2)
    veh2.command_normalized([0.0, 0.0, 0.0], 0.6)
    veh2.advance(0.001)
    assert veh2.thrust_n == pytest.approx(20.0 * (0.5 * 0.36 + 0.5 * 0.6), rel=1e-12)


# --- ground contact -----------------------------------------------------------------------------------


def test_starts_landed_and_idles_on_the_ground():
    sc = load_scenario("px4_sih_quadx", overrides={"sensors": {"enabled": False}})
    veh = Vehicle(sc)
    assert veh.landed
    veh.command_rates([0.3, 0.0, 0.5], 0.2 * sc.hover_thrust_n)  # idle-ish: stays put, rates ignored
    veh.advance(2.0)
    assert veh.landed
    st = veh.state
    assert np.allclose(st.position, 0.0) and np.allclose(st.velocity, 0.0) and np.allclose(st.body_rates, 0.0)
    m = veh.measure()
    assert m.landed
    assert np.allclose(m.specific_force_body, [0.0, 0.0, -G], atol=1e-12)
    assert np.allclose(m.acceleration_ned, 0.0)


def test_landed_with_noise_reads_minus_g():
    veh = Vehicle(load_scenario("px4_sih_quadx"))
    f = np.mean([veh.measure().specific_force_body for _ in range(200)], axis=0)
    assert np.allclose(f, [0.0, 0.0, -G], atol=0.02)


def test_take_off_and_land_never_below_ground():
    sc = load_scenario("px4_sih_quadx", overrides={"sensors": {"enabled": False}})
    veh = Vehicle(sc)
    veh.command_rates([0.0, 0.0, 0.0], 14.0)
    zs = []
    for _ in range(150):
        veh.advance(0.01)
        zs.append(veh.state.position[2])
    assert not veh.landed and zs[-1] < -1.0
    veh.command_rates([0.0, 0.0, 0.0], 7.0)  # descend
    for _ in range(600):
        veh.advance(0.01)
        zs.append(veh.state.position[2])
        if veh.landed:
            break
    assert veh.landed
    assert max(zs) <= 0.0
    assert np.all(np.isfinite(zs))
    st = veh.state
    assert st.position[2] == 0.0 and np.allclose(st.velocity, 0.0)
    veh.command_rates([0.0, 0.0, 0.0], 14.0)  # and off again
    veh.advance(1.0)
    assert not veh.landed and veh.state.position[2] < -0.1


def test_hard_touchdown_tilted_stops_on_the_ground():
    sc = airborne_sih(initial={"landed": False, "position": [0.0, 0.0, -5.0], "velocity": [2.0, 0.0, 8.0],
                               "euler_deg": [20.0, -10.0, 45.0], "quaternion": None,
                               "thrust_n": 0.0})
    veh = Vehicle(sc)
    veh.command_torques([0.0, 0.0, 0.0], 0.0)
    for _ in range(200):
        veh.advance(0.01)
        assert veh.state.position[2] <= 0.0
    assert veh.landed
    st = veh.state
    r = quat_to_rotmat(st.quaternion)
    assert r[2, 2] == pytest.approx(1.0)  # levelled
    assert math.degrees(math.atan2(r[1, 0], r[0, 0])) == pytest.approx(45.0, abs=1e-6)  # heading kept
    assert np.all(np.isfinite(st.position))


# --- mass changes -------------------------------------------------------------------------------------


def test_mass_step_change():
    sc = paper(drag_n_per_mps=0.0, mass_changes=[{"t_s": 1.0, "mass_kg": 0.6}])
    veh = Vehicle(sc)
    veh.command_rates([0.0, 0.0, 0.0], sc.hover_thrust_n)
    veh.advance(1.0)
    assert veh.mass_kg == 0.45
    assert np.allclose(veh.state.velocity, 0.0, atol=1e-12)
    veh.advance(1.0)
    assert veh.mass_kg == 0.6
    a_z = G - sc.thrust_efficiency * sc.hover_thrust_n / 0.6
    assert veh.true_acceleration_ned()[2] == pytest.approx(a_z, rel=1e-9)
    assert veh.state.velocity[2] == pytest.approx(a_z * 1.0, rel=1e-6)
    veh.reset()
    assert veh.mass_kg == 0.45


def test_gusty_sih_payload_and_wind():
    sc = load_scenario("gusty_sih")
    assert sc.mass_changes == ((20.0, 1.2),)
    assert sc.mass_at(19.9) == 1.0 and sc.mass_at(20.0) == 1.2
    veh = Vehicle(sc)
    ws = []
    for _ in range(200):
        veh.advance(0.05)
        ws.append(veh.wind_ned)
    ws = np.array(ws)
    assert np.allclose(ws.mean(axis=0), [2.0, 1.0, 0.0], atol=1.0)
    assert 0.2 < ws[:, 0].std() < 2.0


# --- noise and determinism ----------------------------------------------------------------------------


def _run(seed, measure_every=1):
    sc = load_scenario("gusty_sih", overrides={"initial": {"landed": False, "position": [0, 0, -5],
                                                           "thrust_n": "hover"}})
    veh = Vehicle(sc, seed=seed)
    veh.command_rates([0.0, 0.0, 0.0], sc.hover_thrust_n)
    meas = []
    for i in range(50):
        veh.advance(0.02)
        if i % measure_every == 0:
            meas.append(veh.measure().position)
    return veh.state.position, np.array(meas)


def test_seeded_determinism():
    p1, m1 = _run(3)
    p2, m2 = _run(3)
    assert np.array_equal(p1, p2) and np.array_equal(m1, m2)
    p3, m3 = _run(4)
    assert not np.array_equal(p1, p3) and not np.array_equal(m1, m3)
    p4, _ = _run(3, measure_every=5)  # measuring less often does not change the trajectory
    assert np.array_equal(p1, p4)


def test_reset_reproduces():
    sc = load_scenario("gusty_sih")
    veh = Vehicle(sc)
    veh.command_rates([0.0, 0.0, 0.0], 12.0)
    veh.advance(1.0)
    a = (veh.state.position, veh.measure().velocity)
    veh.reset()
    veh.command_rates([0.0, 0.0, 0.0], 12.0)
    veh.advance(1.0)
    b = (veh.state.position, veh.measure().velocity)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_noise_off_equals_truth_and_noise_on_has_std():
    veh = Vehicle(load_scenario("paper_table1"))
    veh.advance(0.1)
    m, st = veh.measure(), veh.state
    assert np.array_equal(m.position, st.position) and np.array_equal(m.quaternion, st.quaternion)
    assert np.allclose(m.acceleration_ned, veh.true_acceleration_ned())
    sc = load_scenario("paper_table1_ground", overrides={"sensors": {"position_tau_s": 0.0}})  # white
    veh = Vehicle(sc)
    ps = np.array([veh.measure().position for _ in range(2000)])
    assert np.allclose(ps.std(axis=0), 0.01, rtol=0.1)
    gy = np.array([veh.measure().body_rates for _ in range(2000)])
    assert np.allclose(gy.std(axis=0), 0.003, rtol=0.1)


def test_paper_rate_at_physics_rates():
    """Sub-stepping keeps the 1 kHz rate loop when physics runs at 250 Hz, and 2 kHz physics works."""
    for hz in (250.0, 2000.0):
        sc = paper()
        veh = Vehicle(sc, physics_hz=hz)
        veh.command_rates([0.4, 0.0, 0.0], sc.hover_thrust_n)
        veh.advance(0.5)
        assert veh.t == pytest.approx(0.5)
        assert veh.state.body_rates[0] == pytest.approx(0.4, abs=0.01)


# --- more ground / presets ----------------------------------------------------------------------------


def test_lift_off_time_with_motor_lag():
    """From idle on the ground, a thrust step Tc lifts off when eta T(t) = m g: t* = -tau ln(1 - m g / Tc)."""
    sc = load_scenario("px4_sih_quadx", overrides={"sensors": {"enabled": False}})
    veh = Vehicle(sc)
    tc = 15.0
    veh.command_rates([0.0, 0.0, 0.0], tc)
    t_star = -0.05 * math.log(1.0 - sc.hover_thrust_n / tc)
    while veh.landed:
        veh.advance(0.001)
        assert veh.t < 1.0
    assert veh.t == pytest.approx(t_star, abs=0.0021)


@pytest.mark.parametrize("name", ["paper_table1", "paper_table1_kv_true", "paper_table1_ground", "px4_sih_quadx",
                                  "gusty_sih"])
def test_every_preset_flies(name):
    sc = load_scenario(name)
    veh = Vehicle(sc)
    veh.command_rates([0.0, 0.0, 0.0], 1.2 * sc.hover_thrust_n)
    veh.advance(1.0)
    st = veh.state
    assert not veh.landed and st.position[2] < 0.0
    assert all(np.all(np.isfinite(x)) for x in (st.position, st.velocity, st.quaternion, st.body_rates))
    m = veh.measure()
    assert np.all(np.isfinite(m.specific_force_body)) and m.t == veh.t


@settings(max_examples=8, deadline=None)
@given(hst.lists(hst.tuples(hst.floats(0.0, 20.0), hst.floats(-3.0, 3.0), hst.floats(0.05, 0.6)), min_size=1,
                 max_size=6))
def test_random_flights_never_go_below_ground(segments):
    sc = load_scenario("px4_sih_quadx")
    veh = Vehicle(sc)
    for thrust, roll_rate, dur in segments:
        veh.command_rates([roll_rate, 0.0, 0.0], thrust)
        for _ in range(max(1, round(dur / 0.02))):
            veh.advance(0.02)
            s = veh.state
            assert s.position[2] <= 0.0
            assert np.all(np.isfinite(s.position)) and np.all(np.isfinite(s.quaternion))


def test_gauss_markov_position_and_velocity_noise():
    """position_tau_s / velocity_tau_s > 0: the errors are first-order Gauss-Markov processes with the
    scenario's std and autocorrelation exp(-dt / tau), in simulated time."""
    from plant_emulator.scenario import load_scenario as _load
    from plant_emulator.vehicle import Vehicle as _Vehicle

    sc = _load("px4_sih_quadx", overrides={"sensors": {"position_std_m": 0.01, "position_tau_s": 0.5,
                                                         "velocity_std_mps": 0.02, "velocity_tau_s": 0.1}})
    veh = _Vehicle(sc, physics_hz=1000.0, seed=3)
    dt, n = 0.01, 20000
    ep = np.zeros((n, 3))
    ev = np.zeros((n, 3))
    for k in range(n):
        m = veh.measure()
        ep[k] = m.position - veh.state.position
        ev[k] = m.velocity - veh.state.velocity
        veh.advance(dt)
    assert np.std(ep) == pytest.approx(0.01, rel=0.15)
    assert np.std(ev) == pytest.approx(0.02, rel=0.1)
    lag = 10  # 0.1 s
    rho_p = np.mean([np.corrcoef(ep[:-lag, i], ep[lag:, i])[0, 1] for i in range(3)])
    rho_v = np.mean([np.corrcoef(ev[:-lag, i], ev[lag:, i])[0, 1] for i in range(3)])
    assert rho_p == pytest.approx(np.exp(-0.1 / 0.5), abs=0.05)
    assert rho_v == pytest.approx(np.exp(-0.1 / 0.1), abs=0.05)
    # two read-outs at the same instant agree (the error evolves with time, not with calls)
    a, b = veh.measure(), veh.measure()
    assert np.allclose(a.position, b.position) and np.allclose(a.velocity, b.velocity)
