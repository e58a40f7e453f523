"""plant_emulator.jit: the SIH twin's tick and read-out give the same numbers compiled (numba) and as Python."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from plant_emulator import jit
from plant_emulator.scenario import load_scenario
from plant_emulator.vehicle import make_vehicle
from tests.plant_emulator.test_simulator_sih_pinned import CASES, drive

pytestmark = pytest.mark.skipif(not jit.available(), reason="numba is not installed")


def _sih_flight() -> dict[str, np.ndarray]:
    """The px4_sih_quadx scenario (its EKF2 error model: tilt error, integrated velocity error) with wind and
    gusts, flown for 6 s on rate commands, read out at every 4 ms tick."""
    sc = load_scenario("px4_sih_quadx", overrides={"wind": {"mean_mps": [3.0, -1.0, 0.0], "gust_sigma_mps": 1.0}})
    sc = replace(sc, initial=replace(sc.initial, landed=False, position=np.array([0.0, 0.0, -1.5]),
                                     thrust_n=sc.hover_thrust_n))
    v = make_vehicle(sc, seed=3)
    rows: dict[str, list] = {"p": [], "q": [], "m_pos": [], "m_vel": [], "m_q": [], "m_w": [], "m_acc": []}
    for k in range(1500):
        t = 0.004 * k
        v.command_rates([0.4 * np.sin(3 * t), 0.3 * np.cos(2 * t), 0.1], sc.hover_thrust_n * (1 + 0.1 * np.sin(t)))
        v.advance(0.004)
        s, m = v.state, v.measure()
        for key, val in (("p", s.position), ("q", s.quaternion), ("m_pos", m.position), ("m_vel", m.velocity),
                         ("m_q", m.quaternion), ("m_w", m.body_rates), ("m_acc", m.acceleration_ned)):
            rows[key].append(val)
    return {k: np.asarray(val) for k, val in rows.items()}


def _both(fn):
    was = jit.enabled()
    try:
        jit.disable()
        py = fn()
        assert jit.enable()
        compiled = fn()
    finally:
        if not was:
            jit.disable()
    return py, compiled


@pytest.mark.parametrize("case", CASES)
def test_pinned_drive_is_bit_identical_compiled(case):
    py, compiled = _both(lambda: drive(case))
    for k in py:
        assert np.array_equal(py[k], compiled[k]), k


def test_sih_scenario_with_its_estimator_errors_is_bit_identical_compiled():
    py, compiled = _both(_sih_flight)
    assert np.ptp(py["m_pos"][:, 0] - py["p"][:, 0]) > 1e-3  # the estimator errors are on
    for k in py:
        assert np.array_equal(py[k], compiled[k]), k


def test_enable_rebinds_and_disable_restores():
    from plant_emulator import simulator_sih

    was = jit.enabled()
    try:
        jit.disable()
        assert callable(simulator_sih.sih_ticks) and not hasattr(simulator_sih.sih_ticks, "py_func")
        assert jit.enable() and jit.enabled()
        assert simulator_sih.sih_ticks.py_func.__name__ == "sih_ticks"  # a numba dispatcher
        jit.disable()
        assert not jit.enabled() and not hasattr(simulator_sih.sih_ticks, "py_func")
    finally:
        if was:
            jit.enable()


@pytest.mark.filterwarnings("error::PendingDeprecationWarning")  # numba's warning when it is handed Python lists
def test_module_classes_work_and_agree_compiled():
    """The PX4 modules' own classes (used alone) give the same output with the kernels compiled, and hand the
    compiled kernels arrays, not Python lists."""
    from plant_emulator.control_allocator import ControlAllocator
    from plant_emulator.dynamics import GustProcess
    from plant_emulator.mc_rate_control import RateControl
    from plant_emulator.scenario import WindParams
    from plant_emulator.sensors import AngularVelocityFilter

    def run():
        ca, rc, f = ControlAllocator(), RateControl(), AngularVelocityFilter(250.0)
        g = GustProcess(WindParams(np.zeros(3), np.full(3, 0.8), np.full(3, 1.5)), 0.004,
                        np.random.default_rng(2))
        out = []
        for k in range(50):
            w = [0.3 * np.sin(0.1 * k), 0.1, -0.2]
            f.update(w)
            tq = rc.update(f.rates, (1.0, -0.5, 0.2), f.derivative, 0.004, False)
            u = ca.allocate(tq, 0.6)
            g.step()
            out.append([*tq, *u, *ca.unallocated, *f.rates, *f.derivative, *g.value, *rc.integral])
        return np.array(out)

    py, compiled = _both(run)
    assert np.array_equal(py, compiled)
    assert np.ptp(py[:, 0]) > 0.0 and np.ptp(py[:, -4]) > 0.0  # the drive moved the torque and the gusts


def _generic_flight(name: str, rate_loop: str | None, overrides: dict) -> dict[str, np.ndarray]:
    """The generic plant (vehicle.Vehicle) from the ground: take-off on rate commands, a torque-command leg
    (the paper's onboard law's path), a thrust cut to the ground and a second take-off, read out every 4 ms."""
    sc = load_scenario(name, overrides=overrides)
    v = make_vehicle(sc, physics_hz=1000.0, rate_loop=rate_loop, seed=5)
    hover = sc.hover_thrust_n
    rows: dict[str, list] = {"s": [], "m_pos": [], "m_q": [], "m_w": [], "m_acc": [], "m_f": [], "misc": []}
    for k in range(1300):
        t = 0.004 * k
        if 300 <= k < 400:
            v.command_torques([0.002 * np.sin(5 * t), -0.001, 0.0005], hover * 1.05)
        elif 600 <= k < 1000:
            v.command_rates([0.0, 0.0, 0.0], 0.2 * hover)  # down to the ground, rests there
        else:
            v.command_rates([0.4 * np.sin(3 * t), 0.3 * np.cos(2 * t), 0.1], hover * (1.15 + 0.1 * np.sin(t)))
        v.advance(0.004)
        s, m = v.state, v.measure()
        rows["s"].append([*s.position, *s.velocity, *s.quaternion, *s.body_rates])
        for key, val in (("m_pos", m.position), ("m_q", m.quaternion), ("m_w", m.body_rates),
                         ("m_acc", m.acceleration_ned), ("m_f", m.specific_force_body)):
            rows[key].append(val)
        rows["misc"].append([v.t, v.thrust_n, v.mass_kg, float(v.landed), *v.torque_nm, *v.wind_ned])
    return {k: np.asarray(val) for k, val in rows.items()}


@pytest.mark.parametrize("name, rate_loop, overrides", [
    ("gusty_sih", None, {"actuator": {"torque_tau_s": 0.01}}),  # gusts, a mass step, sensor and gyro noise, ground
    ("paper_table1_ground", None, {"actuator": {"motor_tau_s": 0.02}}),  # zeta sines, no motor lag -> lag
    ("paper_table1_ground", "first_order", {}),
])
def test_generic_vehicle_is_bit_identical_compiled(name, rate_loop, overrides):
    py, compiled = _both(lambda: _generic_flight(name, rate_loop, overrides))
    misc = py["misc"]
    assert misc[:, 3].max() == 1.0 and misc[:, 3].min() == 0.0  # it rested on the ground and flew
    for k in py:
        assert np.array_equal(py[k], compiled[k]), k


@pytest.mark.filterwarnings("error::PendingDeprecationWarning")  # numba's warning when it is handed Python lists
def test_generic_plant_classes_work_and_agree_compiled():
    """RigidBody and RatePID used alone (as tests and tools do) give the same output while the kernels are compiled
    in the process, and hand the compiled kernels arrays."""
    from plant_emulator.actuators import RatePID
    from plant_emulator.dynamics import RigidBody

    sc = load_scenario("paper_table1")  # zeta_v and zeta_omega are sine sums

    def run():
        body = RigidBody(sc)
        pid = RatePID(sc.rate_controller, sc.actuator.torque_max_nm, 0.001)
        s = [0.0] * 14
        s[6], s[13] = 1.0, sc.hover_thrust_n
        out = []
        for k in range(200):
            tq = pid.update((0.3 * np.sin(0.05 * k), -0.1, 0.05), s[10:13])
            body.torque, body.thrust_cmd = tq, sc.hover_thrust_n * 1.02
            s = body.step(0.001 * k, s, 0.001)
            out.append([*s, *tq, *pid.integral, *body.derivative(0.001 * k, s)])
        return np.array(out)

    py, compiled = _both(run)
    assert np.array_equal(py, compiled)
    assert np.ptp(py[:, 10]) > 0.0  # the drive moved the roll rate
