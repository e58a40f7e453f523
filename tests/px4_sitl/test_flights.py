"""`offboard fly` against a real PX4 v1.15 SITL (SIH quadrotor), booted headless for each flight.

Not part of the default run (marker ``px4_sitl``). Each flight takes about 40 s of PX4 boot (EKF2) and
25-60 s of flight in real time; run them one at a time:

    .venv/bin/python -m pytest -m px4_sitl tests/px4_sitl -v

Figures and logs land in ``build/px4_sitl/<flight>/`` (see conftest.py); targets are asserted on the
daemon's own figures (``rms_position_error_m``, ``max_position_error_m``: |x - x_T| of its estimate, over
t >= 0.5 s of the mission) and the SIH ground truth is recorded alongside (``--truth``).
"""

from __future__ import annotations

import math
import re
from datetime import datetime
from typing import Any

import pytest

from .conftest import Flight

pytestmark = pytest.mark.px4_sitl

RATE_P_LOW = ("MC_ROLLRATE_P=0.105", "MC_PITCHRATE_P=0.105")    # 0.7 x PX4's 0.15
RATE_P_HIGH = ("MC_ROLLRATE_P=0.195", "MC_PITCHRATE_P=0.195")   # 1.3 x
HEAVY = ("SIH_MASS=1.25",)                                       # the controller still believes 1.0 kg

# mission -> targets: rms / max position error (m), max tilt after take-off (deg), no failsafe
TARGETS: dict[str, dict[str, float | bool]] = {
    "hover": {"rms": 0.05, "max": 0.10, "tilt": 3.0, "no_failsafe": True},
    "figure8": {"rms": 0.10, "no_failsafe": True},
    "paper_fig3_sih": {"rms": 0.10, "no_failsafe": True},
    # the calm hover: PX4's own position controller's tilt on the same flight plan with at most half its error
    # (bench/px4_position_hover.py on PX4 SITL SIH: 22.1-24.8 cm RMS, 2.93-2.99 deg over four flights)
    "hover_smooth": {"rms": 0.12, "tilt": 3.0, "no_failsafe": True},
}


LANDING_DRIFT_M = 0.5  # m: the estimate's largest horizontal distance from where the descent began, until touchdown


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def check(f: Flight, targets: dict[str, float | bool], truth: bool = True) -> None:
    """Assert the flight's targets, all at once, with the figures in the message."""
    problems: list[str] = []
    if f.rc != 0:
        tail = " | ".join(ln.strip() for ln in f.output.strip().splitlines()[-4:] if "result:" not in ln)
        problems.append(f"exit {f.rc} ({f.get('exit_name')}: {f.get('reason')}; {tail})")
    if f.summary is None:
        problems.append("no summary.json")
    else:
        rms, mx = f.get("rms_position_error_m"), f.get("max_position_error_m")
        if "rms" in targets and not (_finite(rms) and rms <= targets["rms"]):
            problems.append(f"rms_position_error_m {rms} > {targets['rms']}")
        if "max" in targets and not (_finite(mx) and mx <= targets["max"]):
            problems.append(f"max_position_error_m {mx} > {targets['max']}")
        if "tilt" in targets:
            tilt = f.get("max_tilt_deg_after_takeoff")
            if not (_finite(tilt) and tilt <= targets["tilt"]):
                problems.append(f"max_tilt_deg_after_takeoff {tilt} > {targets['tilt']}")
        if targets.get("no_failsafe") and f.get("failsafe") is not None:
            problems.append(f"failsafe {f.get('failsafe')}")
        # the descent is vertical: a landing that slides sideways (a zero-rate command holding a tilt did,
        # 1.4-1.8 m in the estimate and in the truth alike) is not a landing to accept. Asserted on the
        # estimate, which is what the daemon holds: the truth's drift adds EKF2's own horizontal wander
        # over the descent (5-42 cm against the estimate's 7-27 cm on 8972e29); both are reported
        drift = f.get("landing_drift_m")
        if f.rc == 0 and not (_finite(drift) and drift <= LANDING_DRIFT_M):
            problems.append(f"landing_drift_m {drift} > {LANDING_DRIFT_M}")
        if truth:
            for key in ("truth_rms_position_error_m", "truth_max_position_error_m"):
                if not _finite(f.get(key)):
                    problems.append(f"{key} not reported ({f.get(key)})")
    assert not problems, f"{'; '.join(problems)}\n{f.line()}"


def test_hover(fly: Any) -> None:
    check(fly("hover"), TARGETS["hover"])


@pytest.mark.parametrize("params", [(), HEAVY], ids=["nominal", "mass1.25"])
def test_hover_smooth(fly: Any, params: tuple[str, ...]) -> None:
    check(fly("hover_smooth", params=params), TARGETS["hover_smooth"])


def test_figure8(fly: Any) -> None:
    check(fly("figure8"), TARGETS["figure8"])


def test_paper_fig3_sih(fly: Any) -> None:
    check(fly("paper_fig3_sih"), TARGETS["paper_fig3_sih"])


@pytest.mark.parametrize("params", [HEAVY, RATE_P_LOW, RATE_P_HIGH], ids=["mass1.25", "rateP0.7x", "rateP1.3x"])
@pytest.mark.parametrize("mission", ["hover", "paper_fig3_sih"])
def test_off_nominal(fly: Any, mission: str, params: tuple[str, ...]) -> None:
    check(fly(mission, params=params), TARGETS[mission])


@pytest.mark.parametrize("rate", [50.0, 100.0, None], ids=["50Hz", "100Hz", "250Hz"])
def test_rates(fly: Any, rate: float | None) -> None:
    """Hover at a lower control rate (None: the mission's 250 Hz, the same flight as test_hover)."""
    f = fly("hover", rate=rate)
    check(f, {}, truth=False)
    streams = f.get("stream_rates_hz")
    assert isinstance(streams, dict) and streams and all(_finite(v) and v > 0 for v in streams.values()), \
        f"stream_rates_hz not logged: {streams}\n{f.line()}"


def _wall(line: str) -> datetime | None:
    m = re.match(r"(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d(?:\.\d+)?)\s", line)
    return datetime.fromisoformat(m.group(1)) if m else None


def test_boot(fly: Any) -> None:
    """The daemon started together with PX4 (no --wait-ready) waits for the estimator, then flies."""
    f = fly("hover", wait_ready=False, daemon_args=("--wait-s", "120"))
    check(f, {}, truth=False)
    lines = f.event_lines()
    start = next((ln for ln in lines if _wall(ln)), None)
    prestream = next((ln for ln in lines if "phase prestream" in ln), None)
    assert start and prestream, f"events.log lacks the start or the prestream phase\n{f.line()}"
    waited = (_wall(prestream) - _wall(start)).total_seconds()
    before = lines[lines.index(start):lines.index(prestream)]
    said = [ln for ln in before if re.search(r"wait|ready|estimator|EKF|boot", ln, re.I)]
    print(f"boot: {waited:.1f} s from the daemon's start to the prestream; {said[:3]}")
    assert waited >= 15.0, f"the daemon reached the prestream {waited:.1f} s after starting: it did not wait"
    assert said, "events.log does not say what the daemon waited for:\n" + "\n".join(before[:20])
