"""offboard.flightlog: the per-flight directory, the CSV (flushed within a second), events, summary."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.flightlog import (
    CSV_COLUMNS,
    LATENCY_BIN_S,
    TRUTH_COLUMNS,
    FlightLog,
    SummaryAccumulator,
    unique_dir,
)

ROOT = Path(__file__).resolve().parents[2]


def _row(t: float, **over) -> list:
    vals = {c: 0.0 for c in CSV_COLUMNS}
    vals.update(t=t, t_mission=None, phase="mission", mode="OFFBOARD", armed=True)
    vals.update(over)
    return [vals[c] for c in CSV_COLUMNS]


def test_stdlib_only():
    code = "import sys, offboard.flightlog; assert 'numpy' not in sys.modules, 'numpy imported'"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_columns_cover_the_issue():
    for c in ("t", "phase", "mode", "x", "y", "z", "vx", "qw", "ref_x", "sp_p", "thrust_n", "thrust_norm",
              "sigma_x", "sigma_y", "sigma_z", "err_m", "latency_ms", "pos_age_ms", "pos_source"):
        assert c in CSV_COLUMNS
    assert len(set(CSV_COLUMNS)) == len(CSV_COLUMNS)
    for c in ("t", "north", "east", "down", "vn", "ve", "vd", "roll_deg", "pitch_deg", "yaw_deg"):
        assert c in TRUTH_COLUMNS
    assert len(set(TRUTH_COLUMNS)) == len(TRUTH_COLUMNS)


def test_truth_csv_only_when_truth_arrives_and_flushed(tmp_path):
    with FlightLog(tmp_path, "none") as log:
        log.row(_row(0.0))
    assert not log.truth_path.exists()  # no truth sample: no truth.csv
    log = FlightLog(tmp_path, "truth", flush_interval_s=0.2)
    try:
        vals = {c: 0.5 for c in TRUTH_COLUMNS}
        vals.update(t=1.25, phase="mission", origin="arming")
        log.truth_row([vals[c] for c in TRUTH_COLUMNS])
        time.sleep(0.25)
        log.row(_row(1.3))  # the truth stream may stop: flight rows flush it too
        rows = list(csv.DictReader(log.truth_path.open()))
        assert len(rows) == 1 and list(rows[0]) == list(TRUTH_COLUMNS)
        assert rows[0]["t"] == "1.25" and rows[0]["origin"] == "arming" and rows[0]["north"] == "0.5"
    finally:
        log.close()
    log.truth_row([0.0] * len(TRUTH_COLUMNS))  # after close: ignored
    assert log.truth_rows == 1


def test_directory_csv_events_and_summary(tmp_path):
    with FlightLog(tmp_path, "paper fig3/x") as log:
        assert log.directory.parent == tmp_path and log.directory.name.endswith("paper_fig3_x")
        log.row(_row(0.004, t_mission=0.0, x=1.25, mode="AUTO.LOITER", sp_p=math.nan, ax=None))
        log.row(_row(0.008, phase="land"))
        log.event("phase land: descending", 0.008)
        log.event("no vehicle time")
        log.write_summary({"rms_position_error_m": 0.01, "failsafe": None, "arr": [1, 2]})
    rows = list(csv.DictReader((log.directory / "flight.csv").open()))
    assert len(rows) == 2 and list(rows[0]) == list(CSV_COLUMNS)
    r = rows[0]
    assert r["t"] == "0.004" and r["t_mission"] == "0" and r["x"] == "1.25" and r["armed"] == "1"
    assert r["mode"] == "AUTO.LOITER" and r["sp_p"] == "nan" and r["ax"] == ""
    ev = (log.directory / "events.log").read_text().splitlines()
    assert ev[0].endswith("t=0.008 phase land: descending") and " t=- no vehicle time" in ev[1]
    s = json.loads((log.directory / "summary.json").read_text())
    assert s == {"rms_position_error_m": 0.01, "failsafe": None, "arr": [1, 2]}
    log.row(_row(1.0))  # after close: ignored, no exception
    assert len(list(csv.DictReader((log.directory / "flight.csv").open()))) == 2


def test_unique_directories(tmp_path):
    a, b = unique_dir(tmp_path, "m"), unique_dir(tmp_path, "m")
    assert a != b and a.exists() and b.exists()


def test_csv_is_flushed_within_a_second(tmp_path):
    """A crash loses at most a second: rows reach the file while the log is still open."""
    log = FlightLog(tmp_path, "flush", flush_interval_s=1.0)
    try:
        log.row(_row(0.0))
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            log.row(_row(time.monotonic()))
            time.sleep(0.01)
            if len(log.csv_path.read_text().splitlines()) > 2:
                break
        on_disk = len(log.csv_path.read_text().splitlines())
        assert on_disk > 2, "nothing flushed after 1.5 s"
        # and the event log is line-buffered: visible at once
        log.event("hello")
        assert "hello" in log.events_path.read_text()
    finally:
        log.close()


def test_summary_figures():
    acc = SummaryAccumulator(gravity=9.81, mass_hat_kg=0.5)
    for k in range(1000):  # 250 Hz, 4 s of mission
        t = k * 0.004
        err = (0.1, 0.0, 0.0) if t < 0.5 else (0.0, 0.03 if k % 2 else 0.01, 0.0)
        acc.step(t, 1e-4 * (1 + k % 10))
        acc.mission_step(t, err, 6.0 + (k == 10), 0.3, (0.1, -0.7 if k == 5 else 0.0, 0.0),
                         (0.0, 0.0, 9.81 + 2.0), 0.01)
    acc.missed_periods = 10
    r = acc.result()
    # errors only over t >= 0.5 s: the 10 cm of the first half second do not count
    assert r["max_position_error_m"] == pytest.approx(0.03)
    assert r["rms_position_error_m"] == pytest.approx(math.sqrt((0.03**2 + 0.01**2) / 2), rel=1e-3)
    assert r["max_thrust_n"] == 7.0 and r["max_body_rate_rad_s"] == pytest.approx(0.7)
    assert r["max_sigma_v"] == pytest.approx(11.81) and r["max_z_tilde"] == pytest.approx(0.01)
    assert r["rate_hz_achieved"] == pytest.approx(250.0)
    assert r["loop_latency_p50_ms"] == pytest.approx(0.55, abs=0.06) and r["loop_latency_p99_ms"] <= 1.0
    assert r["missed_period_share"] == pytest.approx(10 / 1010)
    # sigma_z 2 m/s^2 above g: the adaptation added 2 * 0.5 = 1 N, 20 % of the nominal hover thrust
    assert r["thrust_mismatch_absorbed_mps2"] == pytest.approx(2.0)
    assert r["thrust_mismatch_absorbed_n"] == pytest.approx(1.0)
    assert r["thrust_mismatch_absorbed_fraction"] == pytest.approx(2.0 / 9.81)
    json.dumps(r)  # JSON-clean


def test_empty_summary_is_json_clean():
    r = SummaryAccumulator().result()
    assert r["rms_position_error_m"] is None and r["loop_latency_p99_ms"] is None
    json.dumps(r)


@given(st.lists(st.floats(0.0, 0.2), min_size=1, max_size=300), st.floats(0, 100))
def test_latency_histogram_percentiles(values, q):
    """The summary keeps latencies in 10 us bins (constant memory): each percentile is within a bin of the
    exact nearest-rank percentile (below 100 ms), never above the maximum, and monotone in q."""
    acc = SummaryAccumulator()
    for i, v in enumerate(values):
        acc.step(float(i), v)
    exact = float(np.percentile(values, q, method="inverted_cdf"))
    p = acc.latency_percentile_s(q)
    assert p <= max(values) and acc.latency_max_s == max(values)
    if exact < 0.1:
        assert abs(p - exact) <= LATENCY_BIN_S
    assert acc.latency_percentile_s(min(100.0, q + 1)) >= p


def test_adaptation_figures_only_for_adaptive_controllers():
    from offboard.flightlog import SummaryAccumulator

    for adaptive in (True, False):
        acc = SummaryAccumulator(gravity=9.81, mass_hat_kg=0.5625, adaptive=adaptive)
        for k in range(10):
            acc.step(k * 0.004, 1e-4)
            acc.mission_step(1.0 + k * 0.004, [0.01, 0, 0], 7.0, 0.35, [0, 0, 0], [0, 0, 12.6], 0.01)
        r = acc.result()
        if adaptive:
            assert r["thrust_mismatch_absorbed_mps2"] == pytest.approx(12.6 - 9.81)
            assert r["thrust_mismatch_absorbed_n"] == pytest.approx((12.6 - 9.81) * 0.5625)
        else:
            assert r["thrust_mismatch_absorbed_n"] is None and r["max_sigma_v"] is None
        assert r["thrust_mean_n"] == pytest.approx(7.0)


def test_max_tilt_over_the_error_window_only():
    acc = SummaryAccumulator()
    assert acc.result()["max_tilt_deg_after_takeoff"] is None
    for k in range(300):
        t = k * 0.004
        tilt = 25.0 if t < 0.5 else (7.5 if k == 200 else 3.0)  # the first half second does not count
        in_window = acc.mission_step(t, (0.01, 0.0, 0.0), 7.0, 0.35, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81), 0.0, tilt)
        assert in_window == (t >= 0.5)
    acc.mission_step(1.3, (0.0, 0.0, 0.0), 7.0, 0.35, (0.0, 0.0, 0.0), (0.0, 0.0, 9.81), 0.0, math.nan)
    assert acc.result()["max_tilt_deg_after_takeoff"] == pytest.approx(7.5)
