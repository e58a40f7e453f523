"""`offboard serve` on real PX4 v1.15.2 SITL (SIH quadrotor) with a simulated pilot on PX4's GCS link
(COM_RC_IN_MODE 1, COM_OBL_RC_ACT 0: offboard loss -> Position, as operators fly with sticks).

Each scenario boots PX4 once and runs tests/px4_sitl/serve_scenario.py inside the runner: the pilot takes off
in Position mode, serve (a subprocess, with --truth) listens behind a relay that records the onboard link and
can cut it. The results land in build/px4_sitl/serve-<scenario>/result.json; their figures are printed.

What must hold: engagement is bumpless (the thrust continues PX4's within 5 % of hover; the switch adds no
motion beyond 5 cm to what PX4's own Position mode did in the 2 s before it, by EKF2's estimate, and no tilt
beyond 3 deg to PX4's, or to the mission's own hover tilt for `hover`, which tilts more than PX4 anyway);
a handback stops the stream at once (no setpoint from the first message that shows the mode change to the
end of the 2 s hold-off); three engagements in one flight, each within 20 % of `offboard fly`'s accuracy on
the same mission; serve killed -9 while engaged: PX4 in Position within 2 s, the vehicle within 0.5 m until then;
serve stalled 2.5 s: PX4 falls back to Position and stays out of OFFBOARD until the pilot engages again; a
2 s link cut: serve stops, says so, does not resume; the mission's end asks PX4 for Hold; serve never sends
an arming, take-off or termination command.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

import pytest

from .conftest import RESULTS, ROOT, Px4Sitl, run_in_sitl

pytestmark = pytest.mark.px4_sitl

PILOT_PARAMS = ("COM_RC_IN_MODE=1", "COM_OBL_RC_ACT=0")
SCENARIO = Path(__file__).with_name("serve_scenario.py")
HOVER_U = 0.49  # SIH's hover thrust, normalized
NEVER = {400, 22, 185}  # COMPONENT_ARM_DISARM, NAV_TAKEOFF, DO_FLIGHTTERMINATION
_CACHE: dict[tuple, dict] = {}


def scenario(px4_sitl: Px4Sitl, name: str, mission: str = "hover", serve_args: tuple[str, ...] = ()) -> dict:
    key = (name, mission, serve_args)
    if key in _CACHE:
        return _CACHE[key]
    argv = [sys.executable, str(SCENARIO), name, "--out", str(RESULTS / f"serve-{name}-{mission}"), "--mission",
            str(ROOT / "missions" / f"{mission}.yaml"), *[f"--serve-arg={a}" for a in serve_args]]
    res = run_in_sitl(px4_sitl, RESULTS / f"serve-{name}-{mission}", argv, PILOT_PARAMS)
    figures = {k: v for k, v in res.items() if k in ("errors", "serve_rc", "commands_from_serve")}
    figures["engagements"] = [{k: v for k, v in e.items() if not k.startswith("t_")} for e in res["engagements"]]
    print(f"\nserve-{name}-{mission}: {json.dumps(figures, default=str)}")
    _CACHE[key] = res
    return res


def _clean(res: dict) -> None:
    assert res["errors"] == [], res["errors"]
    assert not set(res["commands_from_serve"]) & NEVER, res["commands_from_serve"]


def _bumpless(e: dict[str, Any], tilt_floor_deg: float = 0.0) -> None:
    """The thrust continues PX4's (5 % of hover); over the 2 s after the switch the vehicle moves at most 5 cm
    more than PX4's Position mode moved it in the 2 s before, by EKF2's estimate (what both fly on: SIH's truth
    moves with EKF2's own drift as well, 0.1-0.3 m/s at times, printed beside); it tilts at most 3 deg more
    than before, or than ``tilt_floor_deg`` (the mission's own hover tilt, where it tilts more than PX4)."""
    th, tr = e["thrust"], e["truth"]
    assert abs(th["first_thrust_after"] - th["px4_thrust_before"]) <= 0.05 * HOVER_U, th
    assert tr["tilt_after_deg"] <= max(tr["tilt_before_deg"], tilt_floor_deg) + 3.0, tr
    assert tr["est_max_move_m"] <= tr["est_max_move_before_m"] + 0.05, tr


@pytest.mark.parametrize("mission", ["hover", "hover_smooth"])
def test_three_engagements_bumpless_handbacks(px4_sitl, fly, mission):
    res = scenario(px4_sitl, "engage3", mission)
    _clean(res)
    assert res["serve_rc"] == 0
    eng = res["engagements"]
    assert len(eng) == 3
    ref = fly(mission)
    # `hover` chases EKF2's wander and tilts more than PX4 does in any hover (docs/results.md): its switch is
    # held to that tilt; `hover_smooth` tilts like PX4 and is held to the tilt before the switch
    floor = (ref.get("max_tilt_deg_after_takeoff") or 0.0) if mission == "hover" else 0.0
    for e in eng:
        tr = e["truth"]
        print(f"{mission} engagement {e['k']}: moved {100 * tr['est_max_move_m']:.1f} cm by the estimate (PX4 "
              f"before: {100 * tr['est_max_move_before_m']:.1f}), {100 * tr['max_move_m']:.1f} cm by SIH's truth "
              f"({100 * tr['max_move_before_m']:.1f}); tilt {tr['tilt_after_deg']:.1f} deg "
              f"({tr['tilt_before_deg']:.1f}; the mission's hover {floor:.1f})")
        _bumpless(e, floor)
        assert e["setpoints_after"] == 0, e  # from 2 ms after the message that shows it to the hold-off's end
        assert e["holdoff_s"] >= 1.9, e
    summary = res["serve_summary"]
    outcomes = [x["outcome"] for x in summary["engagements"]]
    assert outcomes == ["handback"] * 3
    # accuracy against `offboard fly` on the same mission, same SITL
    ref_rms = ref.get("rms_position_error_m")
    rms = [x["rms_position_error_m"] for x in summary["engagements"]]
    print(f"{mission}: engaged RMS {[round(100 * r, 2) for r in rms]} cm, fly {100 * ref_rms:.2f} cm")
    assert all(r <= 1.2 * ref_rms for r in rms), (rms, ref_rms)


def test_serve_killed_while_engaged(px4_sitl):
    res = scenario(px4_sitl, "kill")
    _clean(res)
    e = res["engagements"][0]
    assert e["t_px4_left_offboard"] - e["t_fault"] <= 2.0, e
    assert e["px4_back_to_offboard"] == []
    # the guardian's part: until PX4's Position mode has the vehicle. Over the next seconds Position mode itself
    # drifts with EKF2's velocity bias on SIH (0.2-0.3 m/s at times; docs/results.md), printed, not asserted
    until = e["t_px4_left_offboard"] - e["t_fault"]
    rows = e["truth"]["trace"]["rows"]
    r0 = min(rows, key=lambda r: abs(r[0]))
    move = max(math.dist(r[1:4], r0[1:4]) for r in rows if 0.0 <= r[0] <= until)
    print(f"kill: PX4 in Position {until:.2f} s after; moved {100 * move:.1f} cm until then, "
          f"{100 * e['truth']['max_move_m']:.1f} cm in 5 s")
    assert move <= 0.5, (move, e["truth"]["max_move_m"])
    assert any(m["mode"] == [3, 0] for m in res["modes"] if m["t"] > e["t_fault"])


def test_serve_stalled_while_engaged(px4_sitl):
    res = scenario(px4_sitl, "stall")
    _clean(res)
    e = res["engagements"][0]
    assert e["t_px4_left_offboard"] is not None
    assert e["px4_back_to_offboard"] == [], "PX4 went back to OFFBOARD by itself"
    assert e["setpoints_after_fault_end"] == 0
    assert any("LOCKOUT" in line for _t, line in res["serve_lines"])
    assert e.get("re_engaged_at") is not None, e.get("re_engage_error")  # the pilot engages again
    assert e["re_handback"]["setpoints_after"] == 0


def test_link_cut_while_engaged(px4_sitl):
    res = scenario(px4_sitl, "linkcut")
    _clean(res)
    e = res["engagements"][0]
    lines = [line for _t, line in res["serve_lines"]]
    assert any(ln.startswith("FAILSAFE: telemetry stale") for ln in lines)
    assert any("LOCKOUT" in ln for ln in lines)
    assert e["setpoints_after_fault_end"] == 0
    assert e["px4_back_to_offboard"] == []
    assert e["t_px4_left_offboard"] is not None


def test_mission_end_asks_px4_for_hold(px4_sitl):
    res = scenario(px4_sitl, "mission_end", serve_args=("--on-end", "px4_hold"))
    _clean(res)
    e = res["engagements"][0]
    assert e["t_pilot_saw_hold"] is not None
    assert e["setpoints_after"] == 0
    assert 176 in res["commands_from_serve"]  # DO_SET_MODE Hold
    assert res["serve_summary"]["engagements"][0]["completed"]
