"""Soak: one long real-time flight of the daemon against the emulator, behind a flag.

    L1_SOAK_S=1800 .venv/bin/python -m pytest tests/reliability/test_soak.py -s   # 30 minutes

Skipped unless ``L1_SOAK_S`` (the mission's length in seconds) is set. The daemon (``offboard fly`` as a
process, the default 100 ms watchdog) flies the figure eight, looped for ``L1_SOAK_S`` seconds, against
the emulator (``python -m plant_emulator``, ``px4_sih_quadx``, a process of its own as PX4 SITL is) on the
wall clock. Every 10 s (shorter soaks: more often) the test samples both processes' resident memory and
CPU time (``/proc``) and the rows the daemon's flight.csv holds. It checks:

* the flight ends as a success (exit 0, landed) and no record is lost: flight.csv has one row per
  control step of the summary, each row complete;
* memory does not grow: the resident memory's trend over the mission (least squares) adds less than
  5 MB over the whole flight;
* the loop rate does not drift: on the vehicle clock, the rows of each minute of the mission are within
  1 % of 250 Hz, and the daemon's CPU share in the last quarter is at most 1.2x (+2 points) the first's.

The figures go to ``build/soak.json`` (``L1_SOAK_OUT`` overrides) and to stdout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from offboard.fly import free_udp_port
from tests.offboard.test_flight import ROOT, _env

SOAK_S = float(os.environ.get("L1_SOAK_S", "0") or 0)
pytestmark = pytest.mark.skipif(SOAK_S <= 0, reason="the soak runs only with L1_SOAK_S=<seconds> (30 min: 1800)")

RATE_HZ = 250.0
SAMPLE_S = min(10.0, max(1.0, SOAK_S / 30.0))  # 10 s for the 30-minute soak
_TICK = os.sysconf("SC_CLK_TCK")


def _rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICK  # utime + stime


def _rows(path: Path) -> int:
    try:
        with open(path, "rb") as f:
            return max(0, sum(1 for _ in f) - 1)
    except FileNotFoundError:
        return 0


def test_soak(tmp_path):
    mission = yaml.safe_load((ROOT / "missions" / "figure8.yaml").read_text())
    period = float(mission["trajectory"]["period_s"])
    mission["trajectory"]["laps"] = max(1.0, round(SOAK_S / period))
    mission["name"] = "soak"
    mpath = tmp_path / "soak.yaml"
    mpath.write_text(yaml.safe_dump(mission))
    port, emu_port = free_udp_port(), free_udp_port()
    emu = subprocess.Popen([sys.executable, "-m", "plant_emulator", "--scenario", "px4_sih_quadx", "--bind",
                            f"127.0.0.1:{emu_port}", "--peer", f"127.0.0.1:{port}", "--estimator-startup-s", "1",
                            "--seed", "7", "--quiet"], env=_env(), stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    logs, summary_path = tmp_path / "logs", tmp_path / "summary.json"
    cmd = [sys.executable, "-m", "offboard.fly", str(mpath), "--connect", f"udpin:127.0.0.1:{port}", "--log",
           str(logs), "--summary", str(summary_path), "--quiet", "--wait-s", "60"]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    samples: list[dict] = []
    t0 = time.monotonic()
    try:
        while proc.poll() is None and time.monotonic() - t0 < SOAK_S + 300.0:
            csv = next(logs.glob("*/flight.csv"), None)
            try:
                samples.append({"wall_s": time.monotonic() - t0, "rss_mb": _rss_mb(proc.pid),
                                "cpu_s": _cpu_s(proc.pid), "rows": _rows(csv) if csv else 0,
                                "emulator_rss_mb": _rss_mb(emu.pid), "emulator_cpu_s": _cpu_s(emu.pid)})
            except (FileNotFoundError, ProcessLookupError, IndexError):
                break  # it just exited
            time.sleep(SAMPLE_S)
        code = proc.wait(timeout=120)
    finally:
        for p in (proc, emu):
            if p.poll() is None:
                p.kill()
                p.wait()
    s = json.loads(summary_path.read_text())
    assert code == 0, s["reason"]
    assert s["completed"] is True and s["failsafe"] is None

    # no record lost: one complete row per control step
    csv = next(logs.glob("*/flight.csv"))
    lines = csv.read_text().splitlines()
    header = lines[0].split(",")
    rows = [ln.split(",") for ln in lines[1:]]
    assert len(rows) == s["control_steps"], (len(rows), s["control_steps"])
    assert all(len(r) == len(header) for r in rows)

    # loop rate on the vehicle clock, per minute of the mission
    i_t, i_tm = header.index("t"), header.index("t_mission")
    t_mission = np.array([float(r[i_t]) for r in rows if r[i_tm]])
    window_s = 60.0 if SOAK_S >= 180.0 else 10.0  # per minute (a short trial soak: per 10 s)
    minutes = np.floor((t_mission - t_mission[0]) / window_s)
    full = [m for m in np.unique(minutes) if m < minutes.max()]  # the last window is partial
    per_min = [float((minutes == m).sum()) / window_s for m in full]

    # memory and CPU over the mission: without the first 15 % of the samples (start-up, take-off) and the
    # last 10 % (landing)
    n = len(samples)
    mission_samples = samples[int(0.15 * n):max(int(0.15 * n) + 4, int(0.9 * n))]
    assert len(mission_samples) >= 4, samples
    w = np.array([x["wall_s"] for x in mission_samples])
    rss = np.array([x["rss_mb"] for x in mission_samples])
    slope_mb_per_s = float(np.polyfit(w, rss, 1)[0])
    growth_mb = slope_mb_per_s * SOAK_S
    q = max(2, len(mission_samples) // 4)

    def cpu_share(xs: list[dict]) -> float:
        return (xs[-1]["cpu_s"] - xs[0]["cpu_s"]) / (xs[-1]["wall_s"] - xs[0]["wall_s"])

    cpu_first, cpu_last = cpu_share(mission_samples[:q]), cpu_share(mission_samples[-q:])
    figures = {
        "soak_s": SOAK_S, "flight_time_s": s["flight_time_s"], "control_steps": s["control_steps"],
        "csv_rows": len(rows), "records_lost": s["control_steps"] - len(rows),
        "missed_period_share": s["missed_period_share"], "rms_position_error_m": s["rms_position_error_m"],
        "max_position_error_m": s["max_position_error_m"], "loop_latency_p99_ms": s["loop_latency_p99_ms"],
        "loop_latency_max_ms": s["loop_latency_max_ms"],
        "rows_per_mission_minute_hz": {"min": min(per_min), "max": max(per_min), "first": per_min[0],
                                       "last": per_min[-1]},
        "daemon_rss_mb": {"first": float(rss[0]), "last": float(rss[-1]), "max": float(rss.max()),
                          "trend_over_flight_mb": growth_mb},
        "daemon_cpu_share": {"first_quarter": cpu_first, "last_quarter": cpu_last},
        "emulator_rss_mb": {"first": mission_samples[0]["emulator_rss_mb"],
                            "last": mission_samples[-1]["emulator_rss_mb"]},
        "emulator_cpu_share": (mission_samples[-1]["emulator_cpu_s"] - mission_samples[0]["emulator_cpu_s"])
        / (mission_samples[-1]["wall_s"] - mission_samples[0]["wall_s"]),
    }
    out = Path(os.environ.get("L1_SOAK_OUT", ROOT / "build" / "soak.json"))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"figures": figures, "samples": samples}, indent=1) + "\n")
    print("\nsoak:", json.dumps(figures, indent=1))
    assert growth_mb < 5.0, figures["daemon_rss_mb"]
    assert all(abs(hz - RATE_HZ) <= 0.01 * RATE_HZ for hz in per_min), per_min
    assert cpu_last <= 1.2 * cpu_first + 0.02, (cpu_first, cpu_last)
