"""The SIH twin's trajectory pinned against a recording of its own, unoptimized output.

``tests/data/sih_pinned.npz`` was written by the version of ``plant_emulator/simulator_sih.py`` (and
sensors, mc_rate_control, control_allocator) before its hot loop was rewritten on Python floats
(``python -m tests.plant_emulator.test_simulator_sih_pinned --record``, run once, before the change), and
recorded again when the reported accelerometer became the mean of two SIH samples (a change of behaviour:
PX4's vehicle_imu).
The drive below covers take-off from the ground, rate steps, allocator saturation, direct torques, a mass
step, wind with gusts, zeta disturbances, a PX4 parameter override, gyro/estimator noise, a landing and
motors off, and durations that are not whole ticks. Every value must agree to floating-point rounding.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from plant_emulator.scenario import scenario_from_dict
from plant_emulator.vehicle import make_vehicle

DATA = Path(__file__).resolve().parents[1] / "data" / "sih_pinned.npz"

# The px4_sih_quadx preset as it was when the recording was made (the preset itself keeps changing).
PLANT = {
    "name": "px4_sih_quadx", "seed": 0, "model": "px4_sih", "px4_params": {},
    "mass_kg": 1.0, "inertia": [0.025, 0.025, 0.030], "gravity": 9.81, "drag_n_per_mps": 1.0,
    "thrust_efficiency": 1.0, "torque_effectiveness": 1.0,
    "zeta_v": {"constant": [0.0, 0.0, 0.0], "sines": []}, "zeta_omega": {"constant": [0.0, 0.0, 0.0], "sines": []},
    "wind": {"mean_mps": [0.0, 0.0, 0.0], "gust_sigma_mps": 0.0}, "mass_changes": [],
    "actuator": {"thrust_max_n": 20.0, "thr_mdl_fac": 0.0, "motor_curve_fac": 0.0, "motor_tau_s": 0.05,
                 "torque_max_nm": [1.0, 1.0, 0.3], "torque_tau_s": 0.0},
    "sensors": {"enabled": True, "position_std_m": 0.01, "velocity_std_mps": 0.02, "position_tau_s": 1.0,
                "velocity_tau_s": 0.2, "attitude_std_rad": 0.002, "gyro_std_radps": 0.003, "accel_std_mps2": 0.05,
                "gyro_bias_radps": 0.0, "accel_bias_mps2": 0.0},
    "initial": {"position": [0.0, 0.0, 0.0], "velocity": [0.0, 0.0, 0.0], "quaternion": [1.0, 0.0, 0.0, 0.0],
                "body_rates": [0.0, 0.0, 0.0], "landed": True, "thrust_n": 0.0},
    "ground": {"enabled": True, "z": 0.0},
}

OVERRIDES = {
    "wind": {"mean_mps": [2.0, 1.0, 0.0], "gust_sigma_mps": 0.8, "gust_time_constant_s": 1.5},
    "mass_changes": [{"t_s": 1.5, "mass_kg": 1.2}],
    "zeta_v": {"constant": [0.1, 0.0, 0.0], "sines": [{"axis": 1, "amplitude": 0.3, "omega": 2.0}]},
    "zeta_omega": {"constant": [0.0, 0.05, 0.0], "sines": [{"axis": 0, "amplitude": 0.2, "omega": 5.0}]},
    "px4_params": {"MC_ROLLRATE_P": 0.12, "MC_PITCHRATE_D": 0.004},
}


def drive(case: str) -> dict[str, np.ndarray]:
    """Run one pinned case and return its histories."""
    if case == "noisy":
        sc = scenario_from_dict({**PLANT, **OVERRIDES})
        step = 0.004
    else:  # no noise, durations that are not whole ticks (the remainder carries over)
        sc = scenario_from_dict({**PLANT, **OVERRIDES, "sensors": {"enabled": False}})
        step = 0.0061
    v = make_vehicle(sc, seed=7)
    rows: dict[str, list] = {k: [] for k in ("t", "p", "v", "q", "w", "u", "torque", "landed", "m_pos", "m_vel",
                                             "m_q", "m_w", "m_f", "m_acc", "acc")}
    t = 0.0
    while t < 4.0:
        if t < 1.0:
            v.command_normalized([0.0, 0.0, 0.0], 0.62)
        elif t < 1.6:
            v.command_rates([0.8 * math.sin(6 * t), 0.5, -0.3], 12.0)
        elif t < 1.8:
            v.command_rates([6.0, -4.0, 3.0], 19.5)  # saturates the allocation
        elif t < 2.0:
            v.command_torques([0.05, -0.03, 0.01], 11.0)
        elif t < 3.0:
            v.command_rates([0.0, 0.0, 0.0], 9.0)  # descends onto the ground
        elif t < 3.5:
            v.command_normalized([0.0, 0.0, 0.0], 0.0)  # motors off on the ground
        else:
            v.command_normalized([0.1, 0.0, 0.0], 0.7)
        v.advance(step)
        t += step
        s = v.state
        m = v.measure()
        rows["t"].append(v.t)
        rows["p"].append(s.position)
        rows["v"].append(s.velocity)
        rows["q"].append(s.quaternion)
        rows["w"].append(s.body_rates)
        rows["u"].append(v.motor_outputs)
        rows["torque"].append(v.torque_nm)
        rows["landed"].append(float(v.landed))
        rows["m_pos"].append(m.position)
        rows["m_vel"].append(m.velocity)
        rows["m_q"].append(m.quaternion)
        rows["m_w"].append(m.body_rates)
        rows["m_f"].append(m.specific_force_body)
        rows["m_acc"].append(m.acceleration_ned)
        rows["acc"].append(v.true_acceleration_ned())
    return {k: np.asarray(val, dtype=float) for k, val in rows.items()}


CASES = ("noisy", "quiet")


def record(path: Path = DATA) -> None:
    out = {}
    for case in CASES:
        for k, a in drive(case).items():
            out[f"{case}/{k}"] = a
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **out)


def test_trajectory_matches_the_unoptimized_twin():
    ref = np.load(DATA)
    for case in CASES:
        got = drive(case)
        for k, a in got.items():
            want = ref[f"{case}/{k}"]
            assert a.shape == want.shape, (case, k)
            np.testing.assert_allclose(a, want, rtol=1e-9, atol=1e-9, err_msg=f"{case}/{k}")


def test_pinned_drive_covers_the_paths():
    ref = np.load(DATA)
    landed = ref["noisy/landed"]
    assert landed[:50].max() == 1.0 and landed.min() == 0.0 and landed[-200:].max() == 1.0  # take-off and landing
    assert np.max(np.abs(ref["noisy/w"])) > 2.0  # the saturating rate step moved it
    assert np.ptp(ref["quiet/t"]) > 3.9


if __name__ == "__main__":  # pragma: no cover
    if "--record" in sys.argv:
        record()
        print(f"recorded {DATA}")
