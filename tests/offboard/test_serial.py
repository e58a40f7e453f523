"""A serial link (a companion on TELEM2) against the emulator through a pseudo-terminal: `offboard fly --connect
PATH:BAUD` flies; at 921600 baud at the mission's rate, at 57600 baud at the rate the link carries, saying why
(PX4's budget is baud/20 B/s: the daemon thins its streams and turns PX4's unused ones off)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from offboard import fly
from offboard.session import bandwidth as bw
from plant_emulator.server import EmulatorServer
from tests.offboard.test_flight import short_mission


def _fly_serial(tmp_path: Path, baud: int, capsys) -> tuple[int, dict, str]:
    path = tmp_path / "ttyAMA0"
    srv = EmulatorServer(scenario="px4_sih_quadx", serial=str(path), serial_baud=baud, lockstep=True,
                         estimator_startup_s=1.0)
    srv.start()
    try:
        summary = tmp_path / "summary.json"
        code = fly.main([str(short_mission(tmp_path)), "--connect", f"{path}:{baud}", "--log", str(tmp_path / "logs"),
                         "--summary", str(summary), "--wait-s", "60", "--quiet",
                         "--stale-ms", "400"])  # the lenient watchdog of the mission flights (a loaded machine)
    finally:
        srv.stop()
    return code, json.loads(summary.read_text()), capsys.readouterr().err


def test_a_921600_baud_link_flies_at_the_missions_rate(tmp_path, capsys):
    code, s, err = _fly_serial(tmp_path, 921600, capsys)
    assert code == 0, s["reason"]
    # PX4's budget on TELEM2 at MAV_1_RATE 0 (46 kB/s) is just short of the full plan at 250 Hz: thinned, not slowed
    assert "flying at" not in err or "flying at 250 Hz" in err
    assert s["rate_hz_requested"] == 250.0
    assert s["stream_rates_hz"]["ATTITUDE_QUATERNION"] >= 225.0


def test_a_57600_baud_link_flies_at_the_rate_it_carries_and_says_why(tmp_path, capsys):
    code, s, err = _fly_serial(tmp_path, 57600, capsys)
    assert code == 0, s["reason"]
    m = re.search(r"the 57600-baud link \S+ carries 2880 B/s of PX4's telemetry .* flying at (\d+) Hz", err)
    assert m, err
    cap = int(m.group(1))
    assert 15 <= cap <= 30
    assert s["rate_hz_requested"] == cap
    assert s["stream_rates_hz"]["ATTITUDE_QUATERNION"] >= 0.9 * cap  # PX4 (the emulator's budget) delivers it
    assert "HIGHRES_IMU" not in s["stream_requests"] or s["stream_rates_hz"].get("HIGHRES_IMU") is None
    assert s["rms_position_error_m"] < 0.15


def test_the_thin_plan_fits_px4s_budget():
    """The rate the daemon picks for 57600 baud: its thinned streams and PX4's kept ones within baud/20."""
    budget = bw.px4_serial_budget_bytes_s(57600)

    def plan(r: float) -> dict[str, float]:
        return {"ATTITUDE_QUATERNION": r, "LOCAL_POSITION_NED": r, "EXTENDED_SYS_STATE": min(r, 5.0),
                **bw.PX4_KEPT_STREAMS, "STATUSTEXT": bw.THIN_STATUSTEXT_HZ}

    cap = bw.max_rate_for_link(57600, plan, budget_bytes_s=budget)
    assert bw.stream_bytes_per_s(plan(cap)) <= budget < bw.stream_bytes_per_s(plan(cap + 1))
    assert cap == pytest.approx(24, abs=4)
