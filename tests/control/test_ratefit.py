"""The FOPDT fit of the autopilot's rate loop (offboard.control.ratefit).

tests/data/rate_steps_px4_sih.csv.gz is our recording of PX4's body-rate loop: PX4 v1.15.2 SITL (upstream
4817c06, px4_sitl_default) with its built-in SIH quadrotor (airframe 10040, sihsim_quadx), default
parameters, flown from a pymavlink script on the onboard link. The script streamed SET_ATTITUDE_TARGET at
250 Hz with type_mask 128 (body rates + thrust), asked for ATTITUDE_QUATERNION at 250 Hz, took OFFBOARD,
armed, climbed and hovered at thrust 0.5, then stepped the roll rate to +1 rad/s for 0.25 s, -1 rad/s for
0.25 s and 0 for 1 s, the same on pitch, then yaw +1 rad/s for 0.5 s and 0 for 1 s. Each row is one
ATTITUDE_QUATERNION (t = its time_boot_ms in s, the measured p, q, r and the quaternion) with the set point
in force when it was received. The file keeps the last 0.5 s of hover and the step phases only.

The expected 63 % / 90 % times are read off the recording itself (a 3-sample centred average: the
recorded rate noise, 0.08 rad/s with 4 ms correlation, crosses the 90 % level up to 35 ms early otherwise),
independently of the fit.
"""

from __future__ import annotations

import csv
import gzip
from pathlib import Path

import numpy as np
import pytest

from offboard.control.ratefit import (
    AXIS_NAMES,
    fit_axis,
    fit_rate_loop,
    fopdt_response,
    step_response_times,
    step_windows,
    switch_times,
)
from offboard.mission import load_vehicle

DATA = Path(__file__).resolve().parents[1] / "data" / "rate_steps_px4_sih.csv.gz"


def _recording():
    with gzip.open(DATA, "rt", newline="") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    sp = np.array([[float(r[k]) for k in ("sp_p", "sp_q", "sp_r")] for r in rows])
    meas = np.array([[float(r[k]) for k in ("p", "q", "r")] for r in rows])
    return t, sp, meas


@pytest.fixture(scope="module")
def fits():
    t, sp, meas = _recording()
    win = step_windows(t, sp)
    out = {}
    for i, name in enumerate(AXIS_NAMES):
        m = win[name]
        f = fit_axis(t[m], sp[m, i], meas[m, i], name, x0=(0.3 if name == "yaw" else 0.04, 0.03))
        rec = step_response_times(t[m], sp[m, i], meas[m, i], smooth_samples=3)
        out[name] = (f, rec)
    return out


def test_recording_slice_is_small_and_complete():
    assert DATA.stat().st_size < 60_000
    t, sp, meas = _recording()
    assert np.all(np.diff(t) > 0)
    assert set(step_windows(t, sp)) == set(AXIS_NAMES)
    # the steps of the protocol: +1, -1, 0 on roll and pitch; +1, 0 on yaw
    for i, steps in enumerate(([1, -2, 1], [1, -2, 1], [1, -1])):
        _, du, u0 = switch_times(t, sp[:, i])
        assert u0 == 0.0 and du.tolist() == steps


@pytest.mark.parametrize("axis", ["roll", "pitch"])
def test_fit_reproduces_the_recorded_63_and_90_percent_times(fits, axis):
    f, rec = fits[axis]
    # PX4's roll/pitch loop: ~100 ms to 63 %, ~150 ms to 90 % (3x the emulator's 1 kHz PID)
    assert 0.09 < rec[0.63] < 0.11 and 0.14 < rec[0.9] < 0.165
    assert f.t63_s == pytest.approx(rec[0.63], rel=0.2)
    assert f.t90_s == pytest.approx(rec[0.9], rel=0.2)
    assert f.gain == 1.0 and f.rms_residual < 0.1  # the residual is the recording's rate noise


def test_fit_reproduces_the_yaw_63_percent_time(fits):
    f, rec = fits["yaw"]
    assert 0.35 < rec[0.63] < 0.45
    assert np.isnan(rec[0.9])  # the 0.5 s yaw step never reaches 90 % of 1 rad/s
    assert f.t63_s == pytest.approx(rec[0.63], rel=0.2)
    assert f.tau_s > 5 * fits["roll"][0].tau_s  # PX4's yaw loop is much slower (MC_YAWRATE_P 0.2, no D)


def test_vehicle_file_holds_the_fit(fits):
    """Regression pin: offboard/vehicles/px4_sih_quadx.yaml carries these fitted numbers."""
    rl = load_vehicle("px4_sih_quadx").rate_loop
    assert rl is not None and rl.kind == "fopdt"
    for i, name in enumerate(AXIS_NAMES):
        f, _ = fits[name]
        assert rl.fopdt_tau_s[i] == pytest.approx(f.tau_s, abs=5e-4), name
        assert rl.fopdt_delay_s[i] == pytest.approx(f.delay_s, abs=5e-4), name


def test_fit_rate_loop_on_the_whole_record_agrees_with_the_windows(fits):
    t, sp, meas = _recording()
    whole = fit_rate_loop(t, sp, meas)
    assert set(whole.axes) == set(AXIS_NAMES)
    for name in ("roll", "pitch"):
        assert whole.axes[name].t63_s == pytest.approx(fits[name][0].t63_s, rel=0.05)
    assert len(whole.tau_s()) == len(whole.delay_s()) == 3


def test_fopdt_response_is_the_exact_solution():
    """Against a fine forward-Euler integration of y' = (K u(t - L) - y) / tau."""
    t = np.arange(0.0, 1.0, 0.004)
    sp = np.where(t < 0.1, 0.0, np.where(t < 0.4, 1.0, -0.5))
    tau, L, K = 0.05, 0.037, 1.1
    y = fopdt_response(t, sp, tau, L, K)
    c, du, u0 = switch_times(t, sp)
    h = 1e-5
    tf = np.arange(0.0, 1.0, h)
    u = u0 + sum(d * (tf - L >= cj) for cj, d in zip(c, du))
    yf = np.zeros_like(tf)
    for k in range(1, tf.size):
        yf[k] = yf[k - 1] + h * (K * u[k - 1] - yf[k - 1]) / tau
    assert np.max(np.abs(y - np.interp(t, tf, yf))) < 1e-3


def test_fit_recovers_known_parameters_from_noisy_irregular_samples():
    rng = np.random.default_rng(3)
    dt = np.where(rng.random(700) < 0.05, 0.008, 0.004)  # PX4's stream drops a sample now and then
    t = np.cumsum(dt)
    sp = np.zeros_like(t)
    sp[(t > 0.3) & (t < 0.55)] = 1.0
    sp[(t >= 0.55) & (t < 0.8)] = -1.0
    y = fopdt_response(t, sp, 0.045, 0.05) + 0.05 * rng.standard_normal(t.size)
    f = fit_axis(t, sp, y)
    assert f.tau_s == pytest.approx(0.045, rel=0.1)
    assert f.delay_s == pytest.approx(0.05, abs=0.004)
    fg = fit_axis(t, sp, 1.2 * y, fit_gain=True)
    assert fg.gain == pytest.approx(1.2, rel=0.05)


def test_bad_inputs():
    t = np.arange(10) * 0.004
    with pytest.raises(ValueError, match="never changes"):
        fit_axis(t, np.zeros(10), np.zeros(10))
    with pytest.raises(ValueError, match="increasing"):
        switch_times(t[::-1], np.arange(10.0))
    with pytest.raises(ValueError, match="nothing to fit"):
        fit_rate_loop(t, np.zeros((10, 3)), np.zeros((10, 3)))
