"""The stored PX4 SITL rate-step recordings and their analysis (no PX4 needed: part of the default run).

The analysis of tests/plant_emulator/fidelity.py on synthetic responses with known answers, and on the
recordings in tests/data/px4_sitl/ against the figures their README reports (re-recording changes them).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tests.plant_emulator.fidelity import (
    AQ,
    LPN,
    delivered_rates,
    format_metrics,
    hover_noise,
    load_rows,
    setpoint_changes,
    step_metrics,
)

DATA = Path(__file__).resolve().parents[1] / "data" / "px4_sitl"
COLUMNS = ["msg", "rx", "t", "phase", "sp_p", "sp_q", "sp_r", "sp_thrust", "p", "q", "r", "qw", "qx", "qy", "qz"]

# file -> (roll t63, t90), (pitch t63, t90), (yaw t63, t90), hover std (p, q, r), delivered Hz (AQ, LPN)
FIGURES = {
    "rate_steps_nominal.csv.gz": ((0.096, 0.124), (0.092, 0.132), (0.400, None), (0.083760, 0.041251, 0.017748),
                                  (184.4, 122.2)),
    "rate_steps_p070.csv.gz": ((0.096, 0.168), (0.116, 0.192), (0.388, None), (0.084553, 0.041431, 0.017256),
                               (191.7, 122.4)),
    "rate_steps_p130.csv.gz": ((0.084, 0.088), (0.072, 0.108), (0.392, None), (0.084280, 0.041509, 0.017710),
                               (216.3, 122.6)),
}


def synthetic(tau: tuple[float, float, float] = (0.05, 0.06, 0.2), noise: float = 0.0, dt: float = 0.004,
              seed: int = 0) -> list[dict[str, object]]:
    """The recorder's schedule on first-order axes (time constants tau), no delay, optional white noise."""
    rng = np.random.default_rng(seed)
    sched = [("hover", (0, 0, 0), 1.0)]
    for axis, i in (("roll", 0), ("pitch", 1)):
        for suffix, v, d in (("+", 1.0, 0.25), ("-", -1.0, 0.25), ("0", 0.0, 1.0)):
            sp = [0.0, 0.0, 0.0]
            sp[i] = v
            sched.append((axis + suffix, tuple(sp), d))
    sched += [("yaw+", (0, 0, 1.0), 0.5), ("yaw0", (0, 0, 0), 1.0), ("hover_noise", (0, 0, 0), 5.0)]
    rows: list[dict[str, object]] = []
    x = np.zeros(3)
    t = 0.0
    n = 0
    for phase, sp, dur in sched:
        for _ in range(round(dur / dt)):
            rows.append({"msg": AQ, "rx": t, "t": round(t, 3), "phase": phase, "sp_p": sp[0], "sp_q": sp[1],
                         "sp_r": sp[2], "sp_thrust": 0.5, **dict(zip("pqr", x + noise * rng.standard_normal(3)))})
            n += 1
            if n % 2 == 0:  # LOCAL_POSITION_NED at half the rate
                rows.append({"msg": LPN, "rx": t + 0.001, "t": round(t, 3), "phase": phase})
            x = np.array(sp) + (x - np.array(sp)) * np.exp(-dt / np.array(tau))
            t += dt
    return rows


def test_first_order_step_figures() -> None:
    m = step_metrics(synthetic())
    # first sample with 1 - exp(-k dt / tau) >= level: k = ceil(tau ln(1 / (1 - level)) / dt) samples
    for axis, tau in (("roll", 0.05), ("pitch", 0.06), ("yaw", 0.2)):
        s = m[axis]
        assert s["sp_from"] == 0.0 and s["sp_to"] == 1.0 and s["pre"] == pytest.approx(0.0, abs=1e-12)
        for key, level in (("t63_s", 0.63), ("t90_s", 0.90)):
            k = math.ceil(tau * math.log(1 / (1 - level)) / 0.004 - 1e-9)
            window = 0.5 if axis == "yaw" else 0.25
            want = k * 0.004 if k * 0.004 < window else None
            assert s[key] == (pytest.approx(want, abs=1e-9) if want is not None else None), (axis, key)
        assert s["peak_ratio"] <= 1.0 and s["cross_max"] == pytest.approx(0.0, abs=1e-6)
    # the reverse roll step starts where the +1 step left the rate, and is measured from there
    rev = next(s for s in m["steps"] if s["axis"] == "roll" and s["sp_to"] == -1.0)
    assert rev["pre"] == pytest.approx(1 - math.exp(-0.25 / 0.05), abs=0.02)
    assert rev["amplitude"] == pytest.approx(-1.0 - rev["pre"])
    assert len(m["steps"]) == 8 and m["hover"]["samples"] > 900
    rates = m["delivered_hz"]
    assert rates[AQ]["hz"] == pytest.approx(250.0, rel=1e-3)
    assert rates[LPN]["hz_vehicle"] == pytest.approx(125, rel=0.01)
    assert "roll +0->+1" in format_metrics(m)


def test_noise_and_schedule() -> None:
    rows = synthetic(noise=0.05)
    h = hover_noise(rows)
    assert h is not None and all(h[f"{k}_std"] == pytest.approx(0.05, rel=0.1) for k in "pqr")
    assert hover_noise(rows, t_range=(0.2, 0.9))["samples"] == 176
    sched = setpoint_changes(rows)
    assert [s["phase"] for s in sched][:3] == ["hover", "roll+", "roll-"] and sched[1]["sp_p"] == 1.0
    # rows without msg / rx (an emulator replay) still give the vehicle-time rate
    bare = [{k: v for k, v in r.items() if k not in ("msg", "rx")} for r in rows if r["msg"] == AQ]
    assert delivered_rates(bare)[AQ]["hz_vehicle"] == pytest.approx(250.0, rel=1e-3)
    assert step_metrics(bare)["roll"]["t63_s"] == step_metrics(rows)["roll"]["t63_s"]


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_recording(name: str) -> None:
    path = DATA / name
    assert path.stat().st_size <= 100_000, f"{name}: {path.stat().st_size} bytes"
    rows = load_rows(path)
    assert list(rows[0]) == COLUMNS
    m = step_metrics(rows)
    (roll, pitch, yaw, noise, hz) = FIGURES[name]
    for axis, (t63, t90) in (("roll", roll), ("pitch", pitch), ("yaw", yaw)):
        assert m[axis]["t63_s"] == pytest.approx(t63, abs=1e-9), axis
        assert m[axis]["t90_s"] == (pytest.approx(t90, abs=1e-9) if t90 is not None else None), axis
    for k, want in zip("pqr", noise):
        assert m["hover"][f"{k}_std"] == pytest.approx(want, abs=1e-6), k
    assert m["delivered_hz"][AQ]["hz"] == pytest.approx(hz[0], abs=0.05)
    assert m["delivered_hz"][LPN]["hz"] == pytest.approx(hz[1], abs=0.05)
    phases = {r["phase"] for r in rows}
    assert {"prestream", "climb", "hover", "roll+", "pitch-", "yaw0", "hover_noise", "land"} <= phases


def test_px4_position_controller_hover_recording() -> None:
    """PX4's own position controller flying the hover mission's flight plan (bench/px4_position_hover.py):
    the figures docs/results.md and missions/hover_smooth.yaml quote, recomputed from the stored recording."""
    import csv
    import gzip

    from bench.px4_position_hover import COLUMNS as POS_COLUMNS
    from bench.px4_position_hover import figures

    with gzip.open(DATA / "position_hover_px4.csv.gz", "rt", newline="") as f:
        reader = csv.reader(f)
        assert next(reader) == POS_COLUMNS
        rows = list(reader)
    fig = figures(rows)
    assert fig["rms_position_error_m"] == pytest.approx(0.2379, abs=5e-5)
    assert fig["max_position_error_m"] == pytest.approx(0.3787, abs=5e-5)
    assert fig["max_tilt_deg_after_takeoff"] == pytest.approx(2.931, abs=5e-4)
    assert fig["stream_rates_hz"]["LOCAL_POSITION_NED"] == pytest.approx(125.0, abs=0.1)
    # the mission window: 10 s of hover after the take-off leg, LOCAL_POSITION_NED at 125 Hz
    mission = [r for r in rows if r[0] == "LPN" and r[3] == "mission"]
    span = float(mission[-1][1]) - float(mission[0][1])
    assert 9.9 < span < 10.1 and len(mission) > 1200


def test_px4_position_hover_figures_on_a_synthetic_flight() -> None:
    """figures(): the 3-D error against the reference in force over the hover after its first 0.5 s, and the
    tilt of the attitude over the hover, on rows with known answers."""
    from bench.px4_position_hover import figures

    rows = []
    for k in range(1000):  # 10 s at 100 Hz: 3 cm off in x, 4 cm in z (5 cm), except one 12 cm sample at 0.2 s
        t = 0.01 * k
        dx = 0.12 if k == 20 else 0.03
        rows.append(["LPN", f"{t:.3f}", f"{t:.3f}", "mission", f"{dx}", "0", "0.04", "0", "0", "0", "0", "0", "0",
                     "", "", "", ""])
        h = math.radians(2.0 if k == 500 else 1.0) / 2  # rolled 1 deg, 2 deg once
        rows.append(["AQ", f"{t:.3f}", f"{t:.3f}", "mission", *[""] * 9, f"{math.cos(h)}", f"{math.sin(h)}", "0",
                     "0"])
    rows.insert(0, ["LPN", "0", "0", "takeoff", "5", "0", "0", "0", "0", "0", "0", "0", "0", "", "", "", ""])
    fig = figures(rows)
    assert fig["rms_position_error_m"] == pytest.approx(0.05) and fig["max_position_error_m"] == pytest.approx(0.05)
    assert fig["max_tilt_deg_after_takeoff"] == pytest.approx(2.0) and fig["stream_rates_hz"]["LOCAL_POSITION_NED"] \
        == pytest.approx(100.0, rel=1e-3)
