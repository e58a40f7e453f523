"""actuators: PX4 thrust curve (THR_MDL_FAC), rate PID details."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant_emulator.actuators import (
    RatePID,
    first_order_alpha,
    motor_command_from_rel,
    normalized_to_thrust_n,
    rel_from_motor_command,
    thrust_n_to_normalized,
)
from plant_emulator.scenario import load_scenario

unit = st.floats(min_value=0.0, max_value=1.0, allow_nan=False)


@settings(max_examples=50, deadline=None)
@given(unit, unit)
def test_thr_mdl_fac_inverse(r, fac):
    u = motor_command_from_rel(r, fac)
    assert 0.0 <= u <= 1.0
    assert rel_from_motor_command(u, fac) == pytest.approx(r, abs=1e-12)


def test_thrust_curves():
    act = load_scenario("px4_sih_quadx").actuator
    assert normalized_to_thrust_n(0.5, act) == pytest.approx(10.0)
    assert normalized_to_thrust_n(1.7, act) == pytest.approx(20.0)  # clipped
    assert normalized_to_thrust_n(-0.2, act) == 0.0
    for f in (0.0, 0.3, 1.0):
        a = load_scenario("px4_sih_quadx", overrides={"actuator": {"thr_mdl_fac": f, "motor_curve_fac": f}}).actuator
        for r in (0.0, 0.25, 0.7, 1.0):
            assert normalized_to_thrust_n(r, a) == pytest.approx(20.0 * r)  # equal factors: linear
    # PX4 assumes linear, rotors are quadratic (f_true = 1): T = T_max r^2
    a = load_scenario("px4_sih_quadx", overrides={"actuator": {"thr_mdl_fac": 0.0, "motor_curve_fac": 1.0}}).actuator
    assert normalized_to_thrust_n(0.5, a) == pytest.approx(5.0)
    assert thrust_n_to_normalized(5.0, a) == pytest.approx(0.5)
    assert motor_command_from_rel(0.25, 1.0) == pytest.approx(0.5)
    # PX4 assumes quadratic rotors (THR_MDL_FAC 1), the rotors are linear: u = sqrt(r), T = T_max sqrt(r)
    a = load_scenario("px4_sih_quadx", overrides={"actuator": {"thr_mdl_fac": 1.0, "motor_curve_fac": 0.0}}).actuator
    assert normalized_to_thrust_n(0.5, a) == pytest.approx(20.0 * 0.5 ** 0.5)
    assert thrust_n_to_normalized(20.0 * 0.5 ** 0.5, a) == pytest.approx(0.5)


def test_first_order_alpha():
    assert first_order_alpha(0.001, 0.0) == 1.0
    assert first_order_alpha(0.05, 0.05) == pytest.approx(1 - np.exp(-1))


def _pid(**rc):
    sc = load_scenario("paper_table1", overrides={"rate_controller": rc} if rc else None)
    return RatePID(sc.rate_controller, sc.actuator.torque_max_nm, 0.001), sc


def test_pid_proportional_torque_and_gyroscopic_term():
    pid, sc = _pid(i=0.0, d=0.0)
    tau = pid.update((0.1, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert np.allclose(tau, sc.inertia @ [40 * 0.1, 0, 0])
    pid.reset()
    w = np.array([1.0, -2.0, 0.5])
    tau = pid.update(tuple(w), tuple(w))  # zero error: only w x J w
    assert np.allclose(tau, np.cross(w, sc.inertia @ w))


def test_pid_integrator_clamped_and_torque_saturated():
    pid, sc = _pid(p=0.0, d=0.0, i=[100.0, 100.0, 100.0], i_limit=[2.0, 3.0, 4.0])
    for _ in range(5000):
        pid.update((1.0, 1.0, -1.0), (0.0, 0.0, 0.0))
    assert np.allclose(pid.integral, [2.0, 3.0, -4.0])
    pid.reset_integral()
    assert pid.integral == [0.0, 0.0, 0.0]
    pid2, sc2 = _pid()
    tau = pid2.update((1e4, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert tau[0] == pytest.approx(sc2.actuator.torque_max_nm[0]) and pid2.saturated


def test_pid_derivative_on_measurement_filtered():
    pid, sc = _pid(p=0.0, i=0.0, d=[0.2, 0.2, 0.0], d_cutoff_hz=30.0)
    pid.update((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    tau = pid.update((0.0, 0.0, 0.0), (0.01, 0.0, 0.0))  # rate jumps by 0.01 in 1 ms: dw/dt = 10
    a = 1 - np.exp(-2 * np.pi * 30 * 0.001)
    alpha_x = -0.2 * a * 10.0
    w = np.array([0.01, 0.0, 0.0])
    assert tau[0] == pytest.approx(sc.inertia[0, 0] * alpha_x + np.cross(w, sc.inertia @ w)[0])
