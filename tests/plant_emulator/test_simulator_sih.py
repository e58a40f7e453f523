"""The SIH twin (simulator_sih + sensors + mc_rate_control + control_allocator) against hand calculations
and against recordings of real PX4 v1.15.2 SITL SIH (tests/data/px4_sitl/, see its README).

The fidelity tests replay the recorded setpoint schedule into the twin and compare the same figures
(tests/plant_emulator/fidelity.py) with the recording's: rate-step times to 63 % and 90 % (mean of each
axis' full-size steps) within 20 %,
hover body-rate noise within a factor of 1.5 — nominal, and with MC_ROLLRATE_P / MC_PITCHRATE_P at 0.7x
and 1.3x.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from plant_emulator.control_allocator import CA_PARAMS, ControlAllocator, normalized_mix, rotor_effectiveness
from plant_emulator.mc_rate_control import RateControl
from plant_emulator.scenario import load_scenario
from plant_emulator.sensors import AlphaFilter, LowPassFilter2p
from plant_emulator.simulator_sih import SihVehicle
from plant_emulator.vehicle import make_vehicle

from .fidelity import load_rows, setpoint_changes, step_metrics

DATA = Path(__file__).resolve().parents[1] / "data" / "px4_sitl"


def _twin(**px4_params) -> SihVehicle:
    sc = load_scenario("px4_sih_quadx", overrides={"px4_params": px4_params} if px4_params else None)
    v = make_vehicle(sc, seed=0)
    assert isinstance(v, SihVehicle)
    return v


# --- pieces against hand calculations ------------------------------------------------------------


def test_quad_x_mix_is_pxs_normalized_pseudo_inverse():
    mix = normalized_mix(rotor_effectiveness(CA_PARAMS))
    h = 1.0 / math.sqrt(2.0)
    # roll: rotors 1, 2 (left side, py < 0) up; pitch: front rotors 0, 2 up... with FRD signs
    np.testing.assert_allclose(mix[:, 0], [-h, h, h, -h], atol=1e-9)
    np.testing.assert_allclose(mix[:, 1], [h, -h, h, -h], atol=1e-9)
    np.testing.assert_allclose(mix[:, 2], [1, 1, -1, -1], atol=1e-9)
    np.testing.assert_allclose(mix[:, 5], [-1, -1, -1, -1], atol=1e-9)


def test_allocation_hover_and_saturation():
    ca = ControlAllocator()
    assert ca.allocate((0.0, 0.0, 0.0), 0.49) == pytest.approx([0.49] * 4)
    u = ca.allocate((0.1, 0.0, 0.0), 0.5)
    assert u == pytest.approx([0.5 - 0.0707107, 0.5 + 0.0707107, 0.5 + 0.0707107, 0.5 - 0.0707107], abs=1e-6)
    assert ca.unallocated == pytest.approx([0, 0, 0], abs=1e-9)
    # full thrust + roll: motors clip at 1, thrust is reduced first (airmode off), roll is kept
    u = ca.allocate((0.5, 0.0, 0.0), 1.0)
    assert max(u) <= 1.0 and min(u) >= 0.0
    assert (u[1] - u[0]) == pytest.approx(2 * 0.5 / math.sqrt(2), abs=1e-6)
    # yaw beyond what the motors can give is reported as unallocated
    u = ca.allocate((0.0, 0.0, 2.0), 0.5)
    assert ca.unallocated[2] > 0.5


def test_sih_torque_per_normalized_unit():
    v = _twin()
    # roll: L_ROLL T_MAX * 4 * 0.707 = 0.2 * 5 * 2.828; yaw: Q_MAX * 4 * 1
    assert v._torque_per_unit() == pytest.approx((0.2 * 5 * 4 / math.sqrt(2), 0.2 * 5 * 4 / math.sqrt(2), 0.4))


def test_lowpass_2p_gain_at_dc_and_cutoff():
    fs, fc = 250.0, 40.0
    f = LowPassFilter2p(fs, fc)
    n = np.arange(4000)
    for freq, want in ((0.0, 1.0), (fc, 1 / math.sqrt(2))):
        f = LowPassFilter2p(fs, fc)
        x = np.cos(2 * math.pi * freq * n / fs)
        y = np.array([f.apply(float(v)) for v in x])
        amp = np.sqrt(2 * np.mean(y[2000:] ** 2)) if freq else y[-1]
        assert amp == pytest.approx(want, rel=0.02)
    a = AlphaFilter(250.0, 30.0)
    assert a.alpha == pytest.approx(0.004 / (0.004 + 1 / (2 * math.pi * 30)))


def test_rate_control_is_pxs_pid_in_normalized_torque():
    rc = RateControl()
    out = rc.update([0.0, 0.0, 0.0], (1.0, 0.0, 0.5), [2.0, 0.0, 0.0], 0.004, landed=False)
    assert out[0] == pytest.approx(0.15 * 1.0 - 0.003 * 2.0)
    assert out[2] == pytest.approx(0.2 * 0.5)
    assert rc.integral[0] == pytest.approx(0.2 * 1.0 * 0.004 * (1 - (1 / math.radians(400)) ** 2))
    rc.set_params({"MC_ROLLRATE_K": 2.0})
    out = rc.update([0.0, 0.0, 0.0], (1.0, 0.0, 0.0), [0.0, 0.0, 0.0], 0.004, landed=True)
    assert out[0] == pytest.approx(0.30 + rc.integral[0])
    with pytest.raises(KeyError):
        rc.set_params({"MC_ROLLRATE_X": 1.0})


def test_hover_thrust_is_weight_over_four_t_max():
    v = _twin()
    v.command_normalized([0, 0, 0], 0.55)
    v.advance(1.0)
    assert not v.landed and v.state.velocity[2] < -0.3
    v.command_normalized([0, 0, 0], 9.81 / 20.0)
    v.advance(5.0)  # drag 1 N/(m/s) on 1 kg: the climb decays with tau = 1 s
    assert abs(v.state.velocity[2]) < 0.05


def test_set_px4_param_changes_the_rate_loop_and_unknown_names_fail():
    def t63(v: SihVehicle) -> float:
        v.command_normalized([0, 0, 0], 0.6)
        v.advance(1.0)
        v.command_normalized([0, 1.0, 0], 0.5)
        for i in range(200):
            v.advance(0.004)
            if v.state.body_rates[1] >= 0.63:
                return (i + 1) * 0.004
        return math.inf

    slow = _twin()
    slow.set_px4_param("MC_PITCHRATE_P", 0.105)
    fast = _twin(MC_PITCHRATE_P=0.195)
    assert t63(fast) < t63(_twin()) < t63(slow)
    with pytest.raises(KeyError):
        slow.set_px4_param("NOT_A_PARAM", 1.0)
    assert fast.px4_params()["MC_PITCHRATE_P"] == (9, pytest.approx(0.195))
    assert fast.px4_params()["CA_ROTOR_COUNT"][0] == 6  # INT32


def test_heavier_sih_mass_hovers_higher_thrust():
    v = _twin(SIH_MASS=1.25)
    v.command_normalized([0, 0, 0], 0.49)
    v.advance(1.0)
    assert v.landed  # 0.49 lifts 1 kg, not 1.25 kg


# --- fidelity against PX4 SITL recordings -------------------------------------------------------


def replay(rows, **px4_params) -> list[dict]:
    """Drive the twin with the recording's setpoint schedule (same vehicle-time instants) and record
    rows with the same columns at every SIH tick."""
    sched = setpoint_changes(rows)
    v = _twin(**px4_params)
    t_start = sched[0]["t"]
    out = []
    for k, s in enumerate(sched):
        t_end = sched[k + 1]["t"] if k + 1 < len(sched) else s["t"] + 1.0
        v.command_normalized([s["sp_p"], s["sp_q"], s["sp_r"]], s["sp_thrust"])
        while v.t < t_end - t_start - 1e-9:
            v.advance(0.004)
            w = v.measure().body_rates
            out.append({"t": v.t + t_start, "phase": s["phase"], "sp_p": s["sp_p"], "sp_q": s["sp_q"],
                        "sp_r": s["sp_r"], "sp_thrust": s["sp_thrust"], "p": w[0], "q": w[1], "r": w[2]})
    return out


def _mean_time(metrics: dict, axis: str, key: str) -> float | None:
    """Mean of a step time over the axis' full-size steps (|amplitude| >= 0.9 rad/s: 0 -> +1 and +1 -> -1).

    One crossing is not a stable figure: with SIH's gyro noise (0.08 rad/s after the 40 Hz filter on
    roll) PX4's own identical roll steps differ by 20 ms at 90 % (nominal recording: 124 and 148 ms).
    """
    vals = [s[key] for s in metrics["steps"] if s["axis"] == axis and abs(s["amplitude"]) >= 0.9]
    if not vals or any(v is None for v in vals):
        return None
    return float(np.mean(vals))


CASES = [("rate_steps_nominal.csv.gz", {}),
         ("rate_steps_p070.csv.gz", {"MC_ROLLRATE_P": 0.105, "MC_PITCHRATE_P": 0.105}),
         ("rate_steps_p130.csv.gz", {"MC_ROLLRATE_P": 0.195, "MC_PITCHRATE_P": 0.195})]


@pytest.mark.parametrize("name,params", CASES, ids=["nominal", "P0.7", "P1.3"])
def test_rate_steps_match_px4_sitl(name, params):
    path = DATA / name
    if not path.exists():
        pytest.skip(f"no recording {path.name}")
    rows = load_rows(path)
    px4 = step_metrics(rows)
    twin = step_metrics(replay(rows, **params))
    for axis in ("roll", "pitch", "yaw"):
        for key in ("t63_s", "t90_s"):
            want, got = _mean_time(px4, axis, key), _mean_time(twin, axis, key)
            if want is None:
                continue
            assert got is not None, (axis, key)
            assert got == pytest.approx(want, rel=0.20), (axis, key, want, got)
    if px4["hover"] is not None:
        for k in ("p_std", "q_std", "r_std"):
            ratio = twin["hover"][k] / px4["hover"][k]
            assert 1 / 1.5 <= ratio <= 1.5, (k, px4["hover"][k], twin["hover"][k])


def _hf_inconsistency(t: np.ndarray, p: np.ndarray, v: np.ndarray, lo_hz: float = 2.0, hi_hz: float = 20.0
                      ) -> np.ndarray:
    """Std per axis (3,) of dp/dt - v between lo_hz and hi_hz: how far an estimate's position and velocity
    disagree at high frequency, where a filter such as EKF2 keeps them consistent (m/s)."""
    dt = np.diff(t)
    d = np.diff(p, axis=0) / dt[:, None] - 0.5 * (v[1:] + v[:-1])
    out = []
    for a in range(3):
        x = d[:, a] - d[:, a].mean()
        spec = np.fft.rfft(x)
        fr = np.fft.rfftfreq(len(x), float(np.median(dt)))
        spec[(fr < lo_hz) | (fr > hi_hz)] = 0.0
        out.append(float(np.fft.irfft(spec, len(x)).std()))
    return np.array(out)


def _twin_estimate(sensors: dict | None = None, seed: int = 0, seconds: float = 10.0):
    """The twin hovering (open loop, hover thrust, zero rates) for `seconds`, its estimate read at 125 Hz."""
    over: dict = {"initial": {"landed": False, "position": [0.0, 0.0, -1.0]}}
    if sensors:
        over["sensors"] = sensors
    sc = load_scenario("px4_sih_quadx", overrides=over)
    veh = make_vehicle(sc, 1000.0, None, seed)
    rows = []
    for _ in range(int(round(seconds / 0.008))):
        veh.command_rates(np.zeros(3), float(sc.hover_thrust_n))
        veh.advance(0.008)
        m = veh.measure()
        rows.append((m.t, *m.position, *m.velocity))
    a = np.array(rows)
    return a[:, 0], a[:, 1:4], a[:, 4:7]


def test_the_twins_estimate_is_consistent_like_ekf2s():
    """EKF2's position is its velocity integrated (one filter), so the two agree at high frequency
    (tests/data/px4_sitl/hover_estimate.csv.gz: 2.6 / 3.2 / 0.5 cm/s between 2 and 20 Hz); the twin's
    estimate is within a factor of 4 of that per axis. With the position and velocity errors independent
    (integrate_velocity_error off, the 3 cm position noise of the twin's earlier spec), it is 10-100x off:
    the law's velocity observer would differentiate a noise that PX4 does not have."""
    rec = np.loadtxt(DATA / "hover_estimate.csv.gz", delimiter=",", skiprows=1)
    px4 = _hf_inconsistency(rec[:, 0], rec[:, 1:4], rec[:, 4:7])
    assert np.all((px4 > 0.002) & (px4 < 0.05)), px4
    for seed in (0, 1):
        twin = _hf_inconsistency(*_twin_estimate(seed=seed))
        assert np.all((twin < 4.0 * px4) & (twin > px4 / 4.0)), (twin, px4)
    old = _hf_inconsistency(*_twin_estimate({"integrate_velocity_error": False, "position_std_m": [0.03, 0.03, 0.08],
                                             "velocity_std_mps": 0.04}))
    assert np.all(old > 4.0 * px4), (old, px4)
