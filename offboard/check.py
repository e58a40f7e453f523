"""``offboard check``: is this PX4 vehicle configured for rate + thrust offboard with this project?

    offboard check [--connect URL] [--vehicle NAME|FILE] [--rate HZ] [--mission MISSION]
                   [--measure-s S] [--wait-s S] [--sysid N]
                   [--scenario NAME|FILE] [--emulator process|thread] [--emulator-param NAME=VALUE ...]

It reads PX4's parameters by name (PARAM_REQUEST_READ), asks for the telemetry streams the daemon asks
for at ``--rate`` (MAV_CMD_SET_MESSAGE_INTERVAL; nothing is restored afterwards), measures what arrives
for ``--measure-s`` seconds and prints one line per item: PASS, WARN or FAIL, what was found, why it
matters and, for WARN and FAIL, what fixes it (the ``param set NAME VALUE`` to type in PX4's shell or
QGroundControl, or what else to do). It never commands the vehicle: no mode change, no arming, no
setpoint (the link refuses arming commands, and the check sends none of the others); besides the two
requests above, only the link's own 1 Hz HEARTBEAT goes out (how a ``udpin:`` link introduces itself).

Without ``--connect`` it checks the built-in emulator (started as ``offboard fly`` starts it: a
subprocess in lockstep on loopback; ``--emulator-param NAME=VALUE`` misconfigures it to see a FAIL).

The items, their thresholds and why: docs/check.md. Every check is a small pure function returning a
:class:`CheckResult`; :func:`gather` is the only part that talks to the vehicle, :func:`evaluate` turns
what it saw into the results. :func:`max_rate_for_link` (the highest control rate whose streams a serial
link carries) is pure, for ``offboard serve`` / ``fly`` to pick a rate a link can carry.

Exit codes: 0 nothing FAILs, 1 something FAILs, 2 a bad argument or file, 3 no autopilot answered.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path
from typing import Any

from .link import LinkConfig, LinkError, MavLink, NoVehicleError, mavlink
from .mission import MissionError, ThrustModel, VehicleModel, load, load_vehicle
from .session import bandwidth as _bw
from .session.bandwidth import (
    px4_serial_budget_bytes_s,
    serial_link,
    stream_bytes_per_s,
    wire_bytes_per_s,
)

__all__ = [
    "CheckReport",
    "CheckResult",
    "Level",
    "Observation",
    "daemon_streams",
    "evaluate",
    "gather",
    "max_rate_for_link",
    "px4_serial_budget_bytes_s",
    "run_check",
    "serial_link",
    "stream_bytes_per_s",
]

EXIT_OK, EXIT_FAIL, EXIT_BAD_INPUT, EXIT_NO_AUTOPILOT = 0, 1, 2, 3
DEFAULT_RATE_HZ = 250.0
DEFAULT_VEHICLE = "px4_sih_quadx"
DEFAULT_SCENARIO = "px4_sih_quadx"


class Level(StrEnum):
    PASS = "PASS"
    WARN = "WARN"
    FAIL = "FAIL"


@dataclass(frozen=True)
class CheckResult:
    """One item: its name, the verdict, what was found, why it matters, and (WARN/FAIL) the fix."""

    name: str
    level: Level
    found: str
    fix: str = ""
    why: str = ""

    def line(self) -> str:
        text = f"{self.level.value}  {self.name}: {self.found}"
        if self.why:
            text += f"; {self.why}"
        if self.fix and self.level != Level.PASS:
            text += f" -> fix: {self.fix}"
        return text


def _not_answered(name: str, why: str) -> CheckResult:
    return CheckResult(name, Level.WARN, "PX4 did not answer PARAM_REQUEST_READ (no such parameter in this build?)",
                       f"read it in PX4's shell (param show {name}) or QGroundControl", why)


def _num(v: float) -> str:
    return f"{v:.4g}"


# --------------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------------

MAV_AUTOPILOT_PX4 = 12
#: MAV_TYPEs whose SET_ATTITUDE_TARGET thrust PX4 maps to the body z axis (mavlink_receiver.cpp
#: fill_thrust): quad, hexa, octo, tri, helicopter, coaxial
THRUST_MAPPED_MAV_TYPES = frozenset({2, 13, 14, 15, 4, 3})
#: VTOL types: thrust on z only while the vehicle flies as a multicopter
VTOL_MAV_TYPES = frozenset({19, 20, 21, 22, 23, 24, 25})


def _mav_type_name(t: int) -> str:
    entry = mavlink.enums.get("MAV_TYPE", {}).get(int(t))
    return entry.name.removeprefix("MAV_TYPE_") if entry is not None else f"type {t}"


def check_autopilot(autopilot: int, system: int, armed: bool, mode: str) -> CheckResult:
    name = "autopilot"
    state = f"system {system}, {'ARMED' if armed else 'disarmed'}, mode {mode}"
    if int(autopilot) != MAV_AUTOPILOT_PX4:
        return CheckResult(name, Level.FAIL, f"heartbeat autopilot {autopilot}, not PX4 ({MAV_AUTOPILOT_PX4}); {state}",
                           "use a PX4 (v1.15) autopilot",
                           "the daemon relies on PX4 v1.15's offboard semantics (modes, failsafes, streams)")
    if armed:
        return CheckResult(name, Level.WARN, f"PX4; {state}",
                           "run the check on the ground, disarmed",
                           "the check commands nothing, but what it measures (the rates, EKF2 at rest) is "
                           "meant for the ground")
    return CheckResult(name, Level.PASS, f"PX4; {state}")


def check_mav_type(value: int | None, heartbeat_type: int) -> CheckResult:
    """MAV_TYPE decides whether SET_ATTITUDE_TARGET's thrust is used at all."""
    name = "MAV_TYPE"
    why = ("PX4 puts SET_ATTITUDE_TARGET's thrust on the body z axis only for multicopter MAV_TYPEs (GENERIC drops "
           "it silently, fixed wing, rover and submarine put it on x)")
    t = int(heartbeat_type) if value is None else int(value)
    src = "heartbeat type, the parameter was not answered" if value is None else "parameter"
    found = f"{t} ({_mav_type_name(t)}, {src})"
    if t in THRUST_MAPPED_MAV_TYPES:
        return CheckResult(name, Level.PASS, found, why=why)
    if t in VTOL_MAV_TYPES:
        return CheckResult(name, Level.WARN, found, "offboard rate control only in multicopter flight",
                           "a VTOL: PX4 puts the thrust on the body z axis only while it flies as a multicopter")
    return CheckResult(name, Level.FAIL, found,
                       "param set MAV_TYPE 2 (quadrotor; 13 hexa, 14 octo, 15 tri, as the airframe is)", why)


def check_fwdextsp(value: int | None) -> CheckResult:
    name = "MAV_FWDEXTSP"
    why = "PX4 takes SET_ATTITUDE_TARGET (the daemon's setpoints) only with MAV_FWDEXTSP 1"
    if value is None:
        return _not_answered(name, why)
    if int(value) == 1:
        return CheckResult(name, Level.PASS, "1", why=why)
    return CheckResult(name, Level.FAIL, f"{int(value)}", "param set MAV_FWDEXTSP 1", why)


OF_LOSS_MIN_S = 0.1  # commander's offboard check runs at 10 Hz: a shorter timeout trips on one late setpoint
OF_LOSS_WARN_S = 1.0  # PX4's default
OF_LOSS_FAIL_S = 2.0  # the last body rates held this long turn the vehicle over (2 rad at 1 rad/s)


def check_offboard_loss_timeout(value: float | None) -> CheckResult:
    name = "COM_OF_LOSS_T"
    why = ("after the companion's last setpoint PX4 keeps flying its body rates and thrust for this long "
           "before the offboard-loss action")
    if value is None:
        return _not_answered(name, why)
    v = float(value)
    found = f"{_num(v)} s"
    if not math.isfinite(v) or v <= 0.0:
        return CheckResult(name, Level.FAIL, found + " (offboard control is lost at once)",
                           "param set COM_OF_LOSS_T 1.0", why)
    if v < OF_LOSS_MIN_S:
        return CheckResult(name, Level.WARN, found + f" (< {OF_LOSS_MIN_S:g} s: PX4 checks at 10 Hz, one late "
                           "setpoint ends OFFBOARD)", "param set COM_OF_LOSS_T 0.5", why)
    if v > OF_LOSS_FAIL_S:
        return CheckResult(name, Level.FAIL, found + f" (> {OF_LOSS_FAIL_S:g} s: at 1 rad/s a held roll rate is "
                           f"{math.degrees(v):.0f} deg before PX4 steps in)", "param set COM_OF_LOSS_T 1.0", why)
    if v > OF_LOSS_WARN_S:
        return CheckResult(name, Level.WARN, found + f" (> {OF_LOSS_WARN_S:g} s, PX4's default: the last rates "
                           f"turn the vehicle {math.degrees(v):.0f} deg at 1 rad/s)", "param set COM_OF_LOSS_T 1.0",
                           why)
    return CheckResult(name, Level.PASS, found, why=why)


OBL_ACTIONS = {0: "Position", 1: "Altitude", 2: "Manual", 3: "Return", 4: "Land", 5: "Hold", 6: "Terminate",
               7: "Disarm"}
RC_IN_MODES = {0: "RC transmitter only", 1: "joystick only", 2: "RC or joystick, with fallback",
               3: "RC or joystick, the first kept", 4: "stick input disabled"}


def _sticks_text(rc_present: bool | None, rc_in_mode: int | None) -> str:
    if rc_in_mode is not None and int(rc_in_mode) == 4:
        return "no pilot's sticks (COM_RC_IN_MODE 4)"
    if rc_present is None:
        return "pilot's sticks unknown (no SYS_STATUS)"
    return ("a pilot's sticks present (SYS_STATUS RC_RECEIVER)" if rc_present
            else "no pilot's sticks (SYS_STATUS RC_RECEIVER not present)")


def check_offboard_loss_action(value: int | None, rc_present: bool | None, rc_in_mode: int | None) -> CheckResult:
    """COM_OBL_RC_ACT against whether a pilot's manual control is there to fly the fallback."""
    name = "COM_OBL_RC_ACT"
    why = "what PX4 flies when the companion's setpoints stop (COM_OF_LOSS_T)"
    if value is None:
        return _not_answered(name, why)
    v = int(value)
    sticks = bool(rc_present) and not (rc_in_mode is not None and int(rc_in_mode) == 4)
    found = f"{v} ({OBL_ACTIONS.get(v, 'unknown')}) with {_sticks_text(rc_present, rc_in_mode)}"
    if v not in OBL_ACTIONS:
        return CheckResult(name, Level.FAIL, found, "param set COM_OBL_RC_ACT 5", why)
    if v in (6, 7):
        return CheckResult(name, Level.FAIL, found, "param set COM_OBL_RC_ACT 5 (Hold; 4 Land)",
                           why + f": {OBL_ACTIONS[v]} stops the motors in the air, the vehicle falls")
    if v in (0, 1, 2) and not sticks:
        return CheckResult(name, Level.FAIL, found, "param set COM_OBL_RC_ACT 5 (Hold; 4 Land)",
                           why + f": {OBL_ACTIONS[v]} mode needs the pilot's sticks; without them PX4 "
                           "runs its descend task (level, drifting down at MPC_LAND_SPEED)")
    if v == 0:
        return CheckResult(name, Level.PASS, found, why=why + ": the pilot flies on in Position mode")
    if v in (1, 2):
        return CheckResult(name, Level.PASS, found, why=why + f": the pilot flies on in {OBL_ACTIONS[v]} mode "
                           "(no position hold)")
    note = " (needs a home position and GPS)" if v == 3 else ""
    return CheckResult(name, Level.PASS, found, why=why + f": {OBL_ACTIONS[v]}{note}, flown without sticks")


def check_rc_in_mode(value: int | None, rc_present: bool | None) -> CheckResult:
    """COM_RC_IN_MODE: who can take over from the companion."""
    name = "COM_RC_IN_MODE"
    why = "which stick input PX4 takes: a pilot takes over from the companion by switching mode"
    if value is None:
        return _not_answered(name, why)
    v = int(value)
    found = f"{v} ({RC_IN_MODES.get(v, 'unknown')})"
    if v not in RC_IN_MODES:
        return CheckResult(name, Level.FAIL, found, "param set COM_RC_IN_MODE 3", why)
    if v == 4:
        return CheckResult(name, Level.WARN, found,
                           "on a vehicle with a pilot: param set COM_RC_IN_MODE 0 (RC; 1 joystick, 3 either)",
                           "no pilot can take over, and `offboard serve` cannot be engaged by a pilot's switch: "
                           "fine for a companion-only bench or SITL")
    if rc_present:
        note = " (the first source is kept until reboot)" if v == 3 else ""
        return CheckResult(name, Level.PASS, found + f", a pilot's sticks present{note}", why=why)
    seen = "no SYS_STATUS" if rc_present is None else "SYS_STATUS RC_RECEIVER not present"
    which = {0: "an RC transmitter (a MAVLink joystick is ignored: 1 or 3 takes it)",
             1: "a MAVLink joystick (an RC receiver is ignored: 0 or 3 takes it)"}.get(v, "an RC transmitter or a "
                                                                                      "MAVLink joystick")
    return CheckResult(name, Level.WARN, found + f", but no pilot's sticks ({seen})",
                       f"switch on {which}; on a companion-only vehicle param set COM_RC_IN_MODE 4",
                       "PX4 reports 'No manual control input': no manual mode can be flown and no pilot can "
                       "take over")


def check_disarm_land(value: float | None) -> CheckResult:
    name = "COM_DISARM_LAND"
    why = "after a landing (the offboard-loss Land, or Hold then Land) PX4 disarms after this long"
    if value is None:
        return _not_answered(name, why)
    v = float(value)
    if v > 0.0:
        return CheckResult(name, Level.PASS, f"{_num(v)} s", why=why)
    return CheckResult(name, Level.WARN, f"{_num(v)} (auto-disarm after landing disabled)",
                       "param set COM_DISARM_LAND 2.0", why + ": the motors idle on the ground until someone "
                       "disarms")


THR_MDL_FAC_TOL = 0.01


def expected_thr_mdl_fac(model: ThrustModel) -> float:
    """THR_MDL_FAC the vehicle file's thrust model assumes: its own for px4_quadratic, 0 (linear) else."""
    return float(model.thr_mdl_fac) if model.kind == "px4_quadratic" else 0.0


def check_thr_mdl_fac(value: float | None, model: ThrustModel, vehicle: str) -> CheckResult:
    name = "THR_MDL_FAC"
    expected = expected_thr_mdl_fac(model)
    why = (f"the daemon turns newtons into PX4's normalized thrust with vehicle {vehicle}'s thrust model "
           f"({model.kind}, THR_MDL_FAC {_num(expected)})")
    if value is None:
        return _not_answered(name, why)
    v = float(value)
    if abs(v - expected) <= THR_MDL_FAC_TOL:
        return CheckResult(name, Level.PASS, _num(v), why=why)
    return CheckResult(name, Level.WARN, f"{_num(v)}, the vehicle file assumes {_num(expected)}",
                       f"param set THR_MDL_FAC {_num(expected)}, or make the vehicle file's thrust_model what "
                       "the motors are", why + ": every thrust command is off by the difference (the L1 law "
                       "absorbs it as a disturbance, the design margins do not know it)")


RATE_AXES = ("MC_ROLLRATE", "MC_PITCHRATE", "MC_YAWRATE")
RATE_GAINS = ("P", "I", "D", "FF", "K")
RATE_GAIN_PARAMS = tuple(f"{a}_{g}" for a in RATE_AXES for g in RATE_GAINS)
RATE_GAIN_TOL = 0.10


def _off(actual: float, expected: float) -> bool:
    return abs(actual - expected) > RATE_GAIN_TOL * abs(expected) + 1e-6


def _effective(params: Mapping[str, float | None], name: str) -> float | None:
    """PX4's rate controller is in the ideal form: the gain applied is K * P (I, D likewise); FF is not scaled."""
    v = params.get(name)
    if v is None:
        return None
    axis, _, gain = name.rpartition("_")
    k = params.get(f"{axis}_K") if axis in RATE_AXES and gain in ("P", "I", "D") else None
    return float(v) * (float(k) if k is not None else 1.0)


def check_rate_gains(actual: Mapping[str, float | None], expected: Mapping[str, float] | None,
                     has_rate_loop: bool) -> CheckResult:
    """The MC_*RATE_* gains (and any other parameter of the vehicle file's ``rate_loop.px4_params``)
    against the values PX4 had when the rate loop was fitted: more than 10 % off -> WARN."""
    name = "rate-loop gains"
    why = "the vehicle file's fitted rate loop (design check, simulate) holds only for the gains it was fitted at"
    if not has_rate_loop:
        return CheckResult(name, Level.WARN, "the vehicle file has no rate_loop block: nothing fitted to compare",
                           "fit PX4's rate loop (bench/fit_rate_loop.py) and add rate_loop with its px4_params", why)
    if not expected:
        return CheckResult(name, Level.WARN, "the vehicle file's rate_loop has no px4_params: cannot compare",
                           "add rate_loop.px4_params (the MC_*RATE_* gains PX4 had when the loop was fitted)", why)
    off: list[str] = []
    fixes: list[str] = []
    unanswered: list[str] = []
    for pname, want in expected.items():
        have = actual.get(pname)
        if have is None:
            unanswered.append(pname)
            continue
        a_eff, e_eff = _effective(actual, pname), _effective(expected, pname)
        if a_eff is None or e_eff is None:
            a_eff, e_eff = float(have), float(want)
        if _off(a_eff, e_eff):
            pct = f"{(a_eff / e_eff - 1) * 100:+.0f} %" if e_eff != 0 else "fitted at 0"
            eff = " effective" if pname.endswith(("_P", "_I", "_D")) and pname.rpartition("_")[0] in RATE_AXES else ""
            off.append(f"{pname} {_num(float(have))} ({eff.strip() + ' ' if eff else ''}{_num(a_eff)} against "
                       f"{_num(e_eff)}, {pct})")
            axis = pname.rpartition("_")[0]
            for p in (pname, f"{axis}_K"):
                if p in expected and actual.get(p) is not None and abs(float(actual[p]) - float(expected[p])) > 1e-6:
                    fix = f"param set {p} {_num(float(expected[p]))}"
                    if fix not in fixes:
                        fixes.append(fix)
    missing = [p for p in RATE_GAIN_PARAMS if p not in expected]
    notes = []
    if unanswered:
        notes.append(f"not answered: {', '.join(unanswered)}")
    if missing:
        notes.append(f"not in the vehicle file: {', '.join(missing)}")
    if off:
        return CheckResult(name, Level.WARN, "; ".join(off + notes), "; ".join(fixes),
                           "more than 10 % off the fit: the fitted rate loop, and so the design margins, no longer "
                           "describe this vehicle: refit it or restore the gains")
    if notes:
        return CheckResult(name, Level.WARN, f"the compared gains match; {'; '.join(notes)}",
                           "compare the rest by hand (param show MC_*RATE*)", why)
    return CheckResult(name, Level.PASS, f"{len(expected)} parameters within 10 % of the fit", why=why)


# --------------------------------------------------------------------------------------------------
# Streams and the link's bandwidth (pure)
# --------------------------------------------------------------------------------------------------

#: what ``offboard serve`` asks for on top of the link's plan (serve.py): PX4's applied thrust for the
#: law's warm-up and the pilot's intended mode
ATTITUDE_TARGET_MAX_HZ = 50.0
CURRENT_MODE_HZ = 10.0
#: sent by PX4 without being asked (onboard link defaults), read by the daemon
PX4_DEFAULT_STREAMS = {"SYS_STATUS": 5.0, "HEARTBEAT": 1.0}

_PLAN_LINK: MavLink | None = None


def requested_streams(rate_hz: float) -> dict[str, float]:
    """What the daemon (``offboard serve``) asks PX4 for at a control rate: the link's plan
    (:meth:`MavLink.stream_plan`) and serve's ATTITUDE_TARGET and CURRENT_MODE."""
    global _PLAN_LINK
    if _PLAN_LINK is None:
        _PLAN_LINK = MavLink(LinkConfig())  # never opened: only its plan is used
    plan = dict(_PLAN_LINK.stream_plan(rate_hz))
    plan["ATTITUDE_TARGET"] = min(rate_hz, ATTITUDE_TARGET_MAX_HZ)
    plan["CURRENT_MODE"] = CURRENT_MODE_HZ
    return plan


def daemon_streams(rate_hz: float) -> dict[str, float]:
    """Every stream the daemon reads at a control rate, asked for or not (Hz)."""
    return {**requested_streams(rate_hz), **PX4_DEFAULT_STREAMS}


def max_rate_for_link(baud: int, messages: Callable[[float], Mapping[str, float]] | Iterable[str] = daemon_streams,
                      **kw: Any) -> int:
    """:func:`offboard.session.bandwidth.max_rate_for_link` for the daemon's streams by default."""
    return _bw.max_rate_for_link(baud, messages, **kw)



TEL2_BAUD = 921600


def check_link_bandwidth(url: str, rate_hz: float,
                         plan: Callable[[float], Mapping[str, float]] = daemon_streams) -> CheckResult:
    """Can the link carry the daemon's streams at the rate? Serial: against the wire (baud / 10) and PX4's
    default budget (baud / 20); USB: PX4's 100 kB/s; UDP/TCP: no budget to check."""
    name = "link bandwidth"
    need = stream_bytes_per_s(plan(rate_hz))
    ser = serial_link(url)
    if ser is None:
        return CheckResult(name, Level.PASS, f"{url.partition(':')[0] or url}: a network link, no serial budget to "
                           f"check (the streams need {need / 1e3:.1f} kB/s)",
                           why="the delivered rates are the test")
    dev, baud, given = ser
    if dev.startswith("/dev/ttyACM"):
        ok = need <= 100000.0
        return CheckResult(name, Level.PASS if ok else Level.WARN,
                           f"USB ({dev}): PX4 budgets 100 kB/s whatever the baud; the streams need {need / 1e3:.1f} "
                           "kB/s", f"--rate {max_rate_for_link(baud, plan, budget_bytes_s=100000.0)}",
                           "PX4 slows every stream on a link past its budget")
    assumed = "" if given else f" (baud not in the URL: {baud} assumed)"
    wire = wire_bytes_per_s(baud)
    budget = px4_serial_budget_bytes_s(baud)
    r_wire = max_rate_for_link(baud, plan)
    r_budget = max_rate_for_link(baud, plan, budget_bytes_s=budget)
    found = (f"{baud} baud{assumed}: the streams at {rate_hz:g} Hz need {need:.0f} B/s, the wire carries {wire:.0f}, "
             f"PX4's default budget is {budget:.0f} (baud/20)")
    if need > wire:
        fix = f"fly at --rate {r_budget} ({r_wire} with param set MAV_1_RATE {wire:.0f})"
        if baud < TEL2_BAUD:
            fast = [f"param set SER_TEL2_BAUD {TEL2_BAUD} (a radio or cable that runs at {TEL2_BAUD})"]
            if need > px4_serial_budget_bytes_s(TEL2_BAUD):
                fast.append(f"param set MAV_1_RATE {wire_bytes_per_s(TEL2_BAUD):.0f}")
            fix += ", or " + " and ".join(fast)
        return CheckResult(name, Level.FAIL, found + f": a {baud}-baud radio or serial link cannot carry "
                           f"{rate_hz:g} Hz; at most {r_wire} Hz fits the wire, {r_budget} Hz PX4's budget", fix,
                           "PX4 slows every stream to share the link, the attitude among them")
    if need > budget:
        return CheckResult(name, Level.WARN, found + f": it fits the wire but not PX4's budget, which fits "
                           f"{r_budget} Hz", f"param set MAV_1_RATE {wire:.0f} (MAV_x_RATE of the companion's "
                           f"instance), or fly at --rate {r_budget}",
                           "PX4 slows every stream on a link past its budget, the attitude among them")
    return CheckResult(name, Level.PASS, found, why="PX4's other streams on this link share its budget: the "
                       "delivered rates are the test")


#: the daemon's position watchdog: max(100 ms, 5 periods); a slower position stream trips it
POSITION_MIN_HZ = 10.0
#: EKF2 publishes LOCAL_POSITION_NED at its filter rate (EKF2_PREDICT_US, 10 ms): no more is expected
EKF2_OUTPUT_HZ = 100.0
RATE_SHARE = 0.9
CURRENT_MODE_MIN_HZ = 1.0
SYS_STATUS_MIN_HZ = 1.0
ATTITUDE_TARGET_MIN_HZ = 2.0  # serve streams its shadow only while ATTITUDE_TARGET is under 0.5 s old


def _ok(x: float | None) -> bool:
    return x is not None and math.isfinite(x) and x > 0.0


def _asked(asked: float | None, ack: str | None) -> str:
    if asked is None:
        return "not asked, PX4's default"
    return f"asked {asked:g} Hz" + (f", SET_MESSAGE_INTERVAL {ack}" if ack and ack != "ACCEPTED" else "")


def check_attitude_rate(asked: float, delivered: float | None, window_s: float, ack: str | None = None) -> CheckResult:
    name = "ATTITUDE_QUATERNION"
    why = "each control step of the daemon is one attitude sample"
    if not _ok(delivered):
        return CheckResult(name, Level.FAIL, f"none in {window_s:.1f} s ({_asked(asked, ack)})",
                           "wait for EKF2 (PX4 sends attitude only once its estimator runs, ~36 s after boot on "
                           "SITL) and run again; check that the link is PX4's onboard one (MAV_1_MODE 2)", why)
    found = f"{delivered:.1f} Hz ({_asked(asked, ack)})"
    if delivered < RATE_SHARE * asked:
        share = f"{delivered:.1f} Hz ({_asked(asked, ack)}), {delivered / asked * 100:.0f} % of it"
        return CheckResult(name, Level.WARN, share, f"fly at --rate {round(delivered)} (what PX4 delivers), or lighten "
                           "the link or PX4's CPU", f"the daemon builds its controller (and the design check) for "
                           f"the delivered {delivered:.1f} Hz, not {asked:g}")
    return CheckResult(name, Level.PASS, found, why=why)


def check_position_rate(asked: float, delivered: float | None, window_s: float, ack: str | None = None,
                        name: str = "LOCAL_POSITION_NED") -> CheckResult:
    why = "the law's position and velocity; the daemon predicts them with the IMU between samples"
    if not _ok(delivered):
        return CheckResult(name, Level.FAIL, f"none in {window_s:.1f} s ({_asked(asked, ack)})",
                           "wait for EKF2 to have a position (GPS fix or another aiding source) and run again", why)
    found = f"{delivered:.1f} Hz ({_asked(asked, ack)})"
    if delivered < POSITION_MIN_HZ:
        return CheckResult(name, Level.FAIL, found, "find what holds EKF2 or the link back",
                           f"below {POSITION_MIN_HZ:g} Hz the daemon's position watchdog (100 ms) trips")
    expect = min(asked, EKF2_OUTPUT_HZ)
    if delivered < RATE_SHARE * expect:
        return CheckResult(name, Level.WARN, found + f", under {RATE_SHARE * expect:.0f} Hz",
                           "lighten the link or PX4's CPU",
                           f"EKF2 publishes at its filter rate (about {EKF2_OUTPUT_HZ:g} Hz); less means older "
                           "positions and longer predictions")
    return CheckResult(name, Level.PASS, found, why=why + f" (EKF2 publishes at its filter rate, about "
                       f"{EKF2_OUTPUT_HZ:g} Hz or more)")


LIGHTEN = "lighten the link or PX4's CPU"


def _rate_item(name: str, asked: float | None, delivered: float | None, window_s: float, ack: str | None,
               min_hz: float, why: str, *, none_fix: str, none_why: str, none_cause: str = "",
               low_fix: str = LIGHTEN, low_why: str = "", note: str = "") -> CheckResult:
    """A stream the daemon reads but can fly without: WARN when none came or below ``min_hz``, else PASS."""
    if not _ok(delivered):
        cause = f": {none_cause}" if none_cause else ""
        return CheckResult(name, Level.WARN, f"none in {window_s:.1f} s ({_asked(asked, ack)}){cause}", none_fix,
                           none_why)
    found = f"{delivered:.1f} Hz ({_asked(asked, ack)}{note})"
    if delivered < min_hz:
        return CheckResult(name, Level.WARN, found + f", under {min_hz:.1f} Hz", low_fix, low_why or why)
    return CheckResult(name, Level.PASS, found, why=why)


def check_imu_rate(asked: float, delivered: float | None, attitude_hz: float | None, window_s: float,
                   ack: str | None = None) -> CheckResult:
    """At least 90 % of the attitude's rate (or of the rate asked)."""
    why = "its specific force is the acceleration the daemon predicts the position with between samples"
    expect = min(asked, attitude_hz) if _ok(attitude_hz) else asked
    return _rate_item("HIGHRES_IMU", asked, delivered, window_s, ack, RATE_SHARE * expect, why,
                      none_fix="SET_MESSAGE_INTERVAL HIGHRES_IMU must be accepted (onboard link)",
                      none_why=why + ": without it the position is held, not predicted, between samples",
                      low_why=why + ": an older one is used")


def check_landed_state_rate(asked: float, delivered: float | None, window_s: float,
                            ack: str | None = None) -> CheckResult:
    why = "PX4's landed state: take-off and touchdown, and whether the vehicle is in the air"
    return _rate_item("EXTENDED_SYS_STATE", asked, delivered, window_s, ack, RATE_SHARE * asked, why,
                      none_fix="SET_MESSAGE_INTERVAL EXTENDED_SYS_STATE must be accepted",
                      none_why=why + ": unknown to the daemon", low_why=why + ": it arrives late")


def check_attitude_target_rate(asked: float, delivered: float | None, window_s: float,
                               ack: str | None = None) -> CheckResult:
    why = ("`offboard serve` warms its law up on the thrust PX4 applies and streams its shadow setpoints (which "
           "PX4 needs before it accepts OFFBOARD) only while this is under 0.5 s old")
    return _rate_item("ATTITUDE_TARGET", asked, delivered, window_s, ack, ATTITUDE_TARGET_MIN_HZ, why,
                      none_fix="SET_MESSAGE_INTERVAL ATTITUDE_TARGET must be accepted (PX4 sends it while its "
                               "position or attitude controller publishes a setpoint)",
                      none_why=why + ": serve cannot be engaged (`offboard fly` does not need it)")


def check_current_mode_rate(asked: float, delivered: float | None, window_s: float, ack: str | None = None,
                            mavlink1: bool = False) -> CheckResult:
    why = "`offboard serve` reads the pilot's intended mode from it (a failsafe shows as a different mode flown)"
    cause = ("PX4 talks MAVLink 1 on this link, which cannot carry message 436" if mavlink1 else
             "PX4 sends it only when built with MAVLink's development dialect (SITL is; most v1.15 hardware "
             "builds are not)")
    return _rate_item("CURRENT_MODE", asked, delivered, window_s, ack, CURRENT_MODE_MIN_HZ, why,
                      none_fix="MAVLink 2 (see that item)" if mavlink1 else
                      "nothing to set: serve works without it (a build with MAVLINK_DIALECT development sends it)",
                      none_why=why + "; without it serve falls back to HEARTBEAT's failsafe state (system_status "
                      "CRITICAL)", none_cause=cause, low_fix="lighten the link",
                      low_why=why + ": a mode change reaches serve late",
                      note="; PX4 sends it on each vehicle_status update, >= 2 Hz")


def check_sys_status_rate(delivered: float | None, window_s: float) -> CheckResult:
    why = "the pilot's sticks (RC_RECEIVER, serve's safe mode: Position with sticks, Hold without) and EKF2's health"
    fix = "PX4 sends it at 5 Hz on an onboard link (MAV_1_MODE 2)"
    return _rate_item("SYS_STATUS", None, delivered, window_s, None, SYS_STATUS_MIN_HZ, why, none_fix=fix,
                      none_why=why + ": serve assumes no sticks", low_fix=fix)


# --------------------------------------------------------------------------------------------------
# EKF2 and MAVLink 2
# --------------------------------------------------------------------------------------------------

#: ESTIMATOR_STATUS_FLAGS the daemon needs (attitude, horizontal and vertical velocity, relative
#: horizontal and absolute vertical position) and those that say the solution is bad
EKF_NEEDED_FLAGS = {1: "ATTITUDE", 2: "VELOCITY_HORIZ", 4: "VELOCITY_VERT", 8: "POS_HORIZ_REL", 32: "POS_VERT_ABS"}
EKF_BAD_FLAGS = {128: "CONST_POS_MODE", 1024: "GPS_GLITCH", 2048: "ACCEL_ERROR"}


@dataclass(frozen=True)
class EstimatorStatus:
    """ESTIMATOR_STATUS: solution flags and the innovation test ratios (< 1: the measurement is accepted)."""

    flags: int
    vel_ratio: float
    pos_horiz_ratio: float
    pos_vert_ratio: float
    mag_ratio: float


_SEVERITY = {Level.PASS: 0, Level.WARN: 1, Level.FAIL: 2}


def _worst(*levels: Level) -> Level:
    return max(levels, key=_SEVERITY.__getitem__)


def _sys_status_ekf(seen: bool, present: int, enabled: int, health: int) -> tuple[Level, str]:
    bit = mavlink.MAV_SYS_STATUS_AHRS
    if not seen:
        return Level.WARN, "no SYS_STATUS"
    if not present & bit:
        return Level.FAIL, "SYS_STATUS AHRS not present (no estimate)"
    if not (enabled & bit and health & bit):
        return Level.FAIL, "SYS_STATUS AHRS unhealthy (an estimator check fails)"
    return Level.PASS, "SYS_STATUS AHRS present, enabled, healthy"


def _estimator_ekf(est: EstimatorStatus) -> tuple[Level, str]:
    missing = [n for b, n in EKF_NEEDED_FLAGS.items() if not est.flags & b]
    bad = [n for b, n in EKF_BAD_FLAGS.items() if est.flags & b]
    head = f"ESTIMATOR_STATUS flags 0x{est.flags:x}"
    if missing or bad:
        what = "; ".join(x for x in (f"missing {', '.join(missing)}" if missing else "",
                                     f"set {', '.join(bad)}" if bad else "") if x)
        return Level.FAIL, f"{head}: {what}"
    ratios = {"vel": est.vel_ratio, "pos_horiz": est.pos_horiz_ratio, "pos_vert": est.pos_vert_ratio,
              "mag": est.mag_ratio}
    high = [f"{k} {v:.2f}" for k, v in ratios.items() if not (math.isfinite(v) and v < 1.0)]
    if high:
        return Level.WARN, f"{head} (attitude, velocity, position); test ratios >= 1: {', '.join(high)} " \
                           "(measurements rejected)"
    return Level.PASS, f"{head} (attitude, velocity, position), test ratios < 1"


def check_ekf(sys_status_seen: bool, present: int, enabled: int, health: int,
              estimator: EstimatorStatus | None) -> CheckResult:
    """EKF2's health: SYS_STATUS's AHRS bit (PX4: its local-position estimate, healthy when no estimator
    arming check fails) and, when PX4 sends it, ESTIMATOR_STATUS's flags and test ratios; the worse wins.
    Without ESTIMATOR_STATUS at most WARN: PX4 SITL showed the AHRS bit healthy before EKF2 had an attitude."""
    name = "EKF2"
    why = "the law flies on EKF2's attitude, velocity and position; PX4 refuses to arm while it is unhealthy"
    fix = ("wait for EKF2 to settle (a GPS fix; ~36 s after boot on SITL) and run again; QGroundControl's arming "
           "checks say which estimator check fails")
    sys_level, sys_text = _sys_status_ekf(sys_status_seen, present, enabled, health)
    if estimator is None:
        if sys_level == Level.FAIL:
            return CheckResult(name, Level.FAIL, sys_text, fix, why)
        if sys_level == Level.WARN:
            return CheckResult(name, Level.WARN, sys_text + " and no ESTIMATOR_STATUS: EKF2's health unknown", fix,
                               why)
        return CheckResult(name, Level.WARN, sys_text + "; no ESTIMATOR_STATUS received (PX4 sends it at 1 Hz on an "
                           "onboard link): judged on SYS_STATUS alone, whose AHRS bit PX4 SITL showed healthy "
                           "before EKF2 had an attitude", "look at EKF2 in QGroundControl (or make the link an "
                           "onboard one, MAV_1_MODE 2, which sends ESTIMATOR_STATUS)", why)
    est_level, est_text = _estimator_ekf(estimator)
    level = _worst(sys_level, est_level)
    return CheckResult(name, level, f"{sys_text}; {est_text}", fix if level != Level.PASS else "", why)


def check_mavlink2(v1_frames: int, v2_frames: int, proto_ver: int | None) -> CheckResult:
    """PX4's frames on this link (its heartbeats): MAVLink 2 carries CURRENT_MODE (id 436) and every
    message id above 255; PX4 starts a link in v1 and switches when it hears v2 (MAV_PROTO_VER 0)."""
    name = "MAVLink 2"
    why = "messages with an id above 255 (CURRENT_MODE) exist only in MAVLink 2"
    pv = "" if proto_ver is None else f", MAV_PROTO_VER {proto_ver}"
    found = f"PX4's heartbeats: {v2_frames} MAVLink 2, {v1_frames} MAVLink 1{pv}"
    if v2_frames == 0:
        return CheckResult(name, Level.WARN, found + " (PX4 talks MAVLink 1 although the companion sends 2)",
                           "param set MAV_PROTO_VER 2", why)
    if proto_ver == 1:
        return CheckResult(name, Level.WARN, found + " (MAV_PROTO_VER 1: version 1 from the next boot)",
                           "param set MAV_PROTO_VER 2", why)
    if v1_frames:
        return CheckResult(name, Level.PASS, found + " (switched to 2 on hearing the companion's MAVLink 2)", why=why)
    return CheckResult(name, Level.PASS, found, why=why)


# --------------------------------------------------------------------------------------------------
# Talking to the vehicle
# --------------------------------------------------------------------------------------------------

PARAMS_READ = ("MAV_TYPE", "MAV_FWDEXTSP", "MAV_PROTO_VER", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RC_IN_MODE",
               "COM_DISARM_LAND", "THR_MDL_FAC") + RATE_GAIN_PARAMS


@dataclass
class Observation:
    """What :func:`gather` saw on the link (all read, nothing commanded)."""

    url: str
    rate_hz: float
    measure_s: float
    system: int = 0
    autopilot: int = 0
    mav_type: int = 0
    armed: bool = False
    mode: str = ""
    params: dict[str, float | int | None] = field(default_factory=dict)
    asked: dict[str, float] = field(default_factory=dict)
    acks: dict[str, str] = field(default_factory=dict)
    delivered: dict[str, float] = field(default_factory=dict)
    sys_status_seen: bool = False
    sensors_present: int = 0
    sensors_enabled: int = 0
    sensors_health: int = 0
    rc_present: bool | None = None
    estimator: EstimatorStatus | None = None
    mavlink1_frames: int = 0
    mavlink2_frames: int = 0
    attitude_wait_s: float = 0.0


#: streams with a timestamp of their own: their rate is measured on the vehicle's clock by the link
VEHICLE_TIMED = frozenset({"ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "HIGHRES_IMU"})


class ArrivalCountingLink(MavLink):
    """The daemon's link, also counting the arrivals of every message type from the autopilot.

    The link times the streams the daemon controls with on the vehicle's clock, and the others
    (EXTENDED_SYS_STATE, ATTITUDE_TARGET, CURRENT_MODE) on the newest attitude sample's time, so not at
    all before EKF2 sends attitude, and SYS_STATUS not at all; the check needs them all, from boot on.
    Each arrival is stamped with the newest vehicle time (when there is one) and the wall clock."""

    def __init__(self, config: LinkConfig | None = None) -> None:
        super().__init__(config)
        #: type -> [count, first, last] on the vehicle's clock and on the wall clock
        self.arrivals: dict[str, tuple[list[float], list[float]]] = {}

    def _dispatch(self, msg) -> None:
        super()._dispatch(msg)
        if msg.get_msgId() < 0 or (msg.get_srcSystem(), msg.get_srcComponent()) != self.target:
            return
        vehicle, wall = self.arrivals.setdefault(msg.get_type(), ([0, 0.0, 0.0], [0, 0.0, 0.0]))
        tv = self.latest_vehicle_t
        for c, t in ((vehicle, tv), (wall, time.perf_counter())):
            if t is not None:
                if c[0] == 0:
                    c[1] = t
                c[0] += 1
                c[2] = t

    def arrival_rate_hz(self, name: str) -> float:
        """Arrivals per second since the counters were reset, on the vehicle's clock when every arrival had
        one (a lockstep simulator's clock is not the wall's), else on the wall clock; nan with fewer than 2."""
        if name not in self.arrivals:
            return math.nan
        vehicle, wall = self.arrivals[name]
        n, first, last = vehicle if vehicle[0] == wall[0] else wall
        return (n - 1) / (last - first) if n >= 2 and last > first else math.nan

    def reset_rate_counters(self) -> None:
        super().reset_rate_counters()
        self.arrivals.clear()


def _delivered(link: MavLink, name: str) -> float:
    if name in VEHICLE_TIMED or not isinstance(link, ArrivalCountingLink):
        return link.delivered_rate_hz(name)
    return link.arrival_rate_hz(name)


def _say(log: Callable[[str], None] | None, text: str) -> None:
    if log is not None:
        log(text)


def gather(link: MavLink, rate_hz: float, measure_s: float = 2.5, *, wait_s: float = 10.0,
           param_names: Iterable[str] = PARAMS_READ, param_timeout_s: float = 3.0,
           log: Callable[[str], None] | None = None, alive: Callable[[], bool] | None = None) -> Observation:
    """Wait for the autopilot's heartbeat (raises :class:`NoVehicleError` after ``wait_s``, or as soon as
    ``alive()`` says the autopilot's process has gone) and, within the same time, its first attitude
    sample; read the parameters; ask for the daemon's streams at ``rate_hz``; measure what arrives for
    ``measure_s`` seconds. The link must be open; it is left open."""
    t0 = time.perf_counter()
    link.forbid_arming = True
    while link.status.heartbeats == 0:
        if time.perf_counter() - t0 > wait_s:
            raise NoVehicleError(f"no autopilot heartbeat on {link.config.url} within {wait_s:.1f} s")
        if alive is not None and not alive():
            raise NoVehicleError(f"no autopilot heartbeat on {link.config.url}: its process has exited")
        link.poll(0.1)
    st = link.status
    obs = Observation(url=link.config.url, rate_hz=rate_hz, measure_s=measure_s)
    _say(log, f"autopilot: system {st.system}, autopilot {st.autopilot}, type {st.mav_type}, mode {st.mode}")
    while link.last_attitude_t is None and time.perf_counter() - t0 < wait_s:
        link.poll(0.05)
    obs.attitude_wait_s = time.perf_counter() - t0
    if link.last_attitude_t is None:
        _say(log, f"no attitude telemetry within {wait_s:g} s (EKF2 not up yet?): checking what there is")
    names = list(dict.fromkeys(param_names))
    _say(log, f"reading {len(names)} parameters")
    obs.params = dict(link.read_params(names, timeout_s=param_timeout_s))
    obs.asked = requested_streams(rate_hz)
    if link.position_msg != "LOCAL_POSITION_NED":
        obs.asked[link.position_msg] = obs.asked.pop("LOCAL_POSITION_NED", rate_hz)
    _say(log, "SET_MESSAGE_INTERVAL " + ", ".join(f"{n} {hz:g} Hz" for n, hz in obs.asked.items()))
    obs.acks = {n: r.name for n, r in link.request_streams(rate_hz, obs.asked).items()}
    _say(log, f"measuring the delivered rates for {measure_s:g} s")
    link.reset_rate_counters()
    # measure_s of wall time and of the vehicle's: a lockstep simulator on a loaded machine runs slower than the
    # wall (at most 4 measure_s of wall, so that a vehicle clock that stops does not hold the check)
    start = time.perf_counter()
    v0 = link.latest_vehicle_t
    end, hard_end = start + measure_s, start + 4.0 * measure_s
    while (now := time.perf_counter()) < hard_end:
        vt = link.latest_vehicle_t
        if now >= end and (v0 is None or vt is None or vt - v0 >= measure_s):
            break
        link.poll(min(0.05, max(end, now + 0.01) - now))
    obs.delivered = {n: _delivered(link, n) for n in (*obs.asked, "SYS_STATUS")}
    s = link.status
    obs.system, obs.autopilot, obs.mav_type = s.system, s.autopilot, s.mav_type
    obs.armed, obs.mode = s.armed, str(s.mode)
    obs.sys_status_seen = math.isfinite(s.sys_status_rx)
    obs.sensors_present, obs.sensors_enabled, obs.sensors_health = s.sensors_present, s.sensors_enabled, \
        s.sensors_health
    obs.rc_present = s.rc_present if obs.sys_status_seen else None
    est = link.estimator_status
    if est is not None and time.perf_counter() - est[5] < max(3.0, measure_s + 1.0):
        obs.estimator = EstimatorStatus(*est[:5])
    obs.mavlink1_frames, obs.mavlink2_frames = link.stats.mavlink1_frames, link.stats.mavlink2_frames
    return obs


def _int_or_none(v: float | int | None) -> int | None:
    return None if v is None else int(v)


def evaluate(obs: Observation, vehicle: VehicleModel) -> list[CheckResult]:
    """Every item's result from what was observed, in the order printed."""
    p = obs.params
    rc_mode = _int_or_none(p.get("COM_RC_IN_MODE"))
    out = [
        check_autopilot(obs.autopilot, obs.system, obs.armed, obs.mode),
        check_mav_type(_int_or_none(p.get("MAV_TYPE")), obs.mav_type),
        check_fwdextsp(_int_or_none(p.get("MAV_FWDEXTSP"))),
        check_offboard_loss_timeout(p.get("COM_OF_LOSS_T")),
        check_offboard_loss_action(_int_or_none(p.get("COM_OBL_RC_ACT")), obs.rc_present, rc_mode),
        check_rc_in_mode(rc_mode, obs.rc_present),
        check_disarm_land(p.get("COM_DISARM_LAND")),
        check_thr_mdl_fac(p.get("THR_MDL_FAC"), vehicle.thrust_model, vehicle.name),
        check_rate_gains(p, vehicle.rate_loop_px4_params, vehicle.rate_loop is not None),
    ]
    a, d, k, w = obs.asked, obs.delivered, obs.acks, obs.measure_s
    att = d.get("ATTITUDE_QUATERNION")
    pos = "ODOMETRY" if "ODOMETRY" in a else "LOCAL_POSITION_NED"
    v1_only = obs.mavlink2_frames == 0 and obs.mavlink1_frames > 0
    out += [
        check_attitude_rate(a["ATTITUDE_QUATERNION"], att, w, k.get("ATTITUDE_QUATERNION")),
        check_position_rate(a[pos], d.get(pos), w, k.get(pos), name=pos),
        check_imu_rate(a["HIGHRES_IMU"], d.get("HIGHRES_IMU"), att, w, k.get("HIGHRES_IMU")),
        check_landed_state_rate(a["EXTENDED_SYS_STATE"], d.get("EXTENDED_SYS_STATE"), w, k.get("EXTENDED_SYS_STATE")),
        check_attitude_target_rate(a["ATTITUDE_TARGET"], d.get("ATTITUDE_TARGET"), w, k.get("ATTITUDE_TARGET")),
        check_current_mode_rate(a["CURRENT_MODE"], d.get("CURRENT_MODE"), w, k.get("CURRENT_MODE"), v1_only),
        check_sys_status_rate(d.get("SYS_STATUS"), w),
        check_link_bandwidth(obs.url, obs.rate_hz),
        check_ekf(obs.sys_status_seen, obs.sensors_present, obs.sensors_enabled, obs.sensors_health, obs.estimator),
        check_mavlink2(obs.mavlink1_frames, obs.mavlink2_frames, _int_or_none(p.get("MAV_PROTO_VER"))),
    ]
    return out


@dataclass
class CheckReport:
    results: list[CheckResult]
    observation: Observation

    @property
    def exit_code(self) -> int:
        return EXIT_FAIL if any(r.level == Level.FAIL for r in self.results) else EXIT_OK

    def by_name(self, name: str) -> CheckResult:
        for r in self.results:
            if r.name == name:
                return r
        raise KeyError(name)

    def counts(self) -> dict[Level, int]:
        return {lv: sum(r.level == lv for r in self.results) for lv in Level}


def run_check(url: str, vehicle: VehicleModel, rate_hz: float = DEFAULT_RATE_HZ, measure_s: float = 2.5, *,
              wait_s: float = 10.0, sysid: int = 0, param_timeout_s: float = 3.0,
              log: Callable[[str], None] | None = None, alive: Callable[[], bool] | None = None) -> CheckReport:
    """Open the link, :func:`gather`, close it, :func:`evaluate`. Raises :class:`NoVehicleError` when no
    autopilot answers, :class:`LinkError` when the URL cannot be opened."""
    link = ArrivalCountingLink(LinkConfig(url=url, target_system=sysid))
    link.open()
    try:
        obs = gather(link, rate_hz, measure_s, wait_s=wait_s, param_timeout_s=param_timeout_s, log=log,
                     param_names=PARAMS_READ + tuple(vehicle.rate_loop_px4_params or ()), alive=alive)
    finally:
        link.close()
    return CheckReport(evaluate(obs, vehicle), obs)


# --------------------------------------------------------------------------------------------------
# The command
# --------------------------------------------------------------------------------------------------

EMULATOR_WAIT_S = 60.0  # the emulator's EKF2 twin starts 36 simulated s after boot, as PX4 SITL's


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``check`` sub-command's arguments (offboard/cli.py calls this)."""
    p.add_argument("--connect", metavar="URL", nargs="?", const="udpin:0.0.0.0:14540",
                   help="check the autopilot at this pymavlink URL (alone: udpin:0.0.0.0:14540, PX4 SITL's "
                        "offboard link; serial: /dev/ttyUSB0:921600); default: the built-in emulator")
    p.add_argument("--vehicle", metavar="NAME|FILE",
                   help=f"vehicle file to compare with (default: the mission's, else {DEFAULT_VEHICLE})")
    p.add_argument("--mission", metavar="MISSION", help="mission file: its rate and vehicle are the defaults")
    p.add_argument("--rate", type=float, metavar="HZ",
                   help=f"control rate to check the streams at (default: the mission's, else {DEFAULT_RATE_HZ:g})")
    p.add_argument("--measure-s", type=float, default=2.5, metavar="S",
                   help="how long to measure the delivered rates after asking for them (default 2.5 s)")
    p.add_argument("--wait-s", type=float, default=None, metavar="S",
                   help="wait this long for the autopilot's heartbeat (exit 3 without one) and its attitude "
                        f"telemetry (default 10 s; {EMULATOR_WAIT_S:g} s for the built-in emulator)")
    p.add_argument("--sysid", type=int, default=0, help="autopilot system id (default: the first heard)")
    p.add_argument("--scenario", metavar="NAME|FILE",
                   help=f"built-in emulator's plant (default: the mission's, else {DEFAULT_SCENARIO})")
    p.add_argument("--emulator", choices=("process", "thread"), default="process",
                   help="built-in emulator as a subprocess (default, as `offboard fly`) or in a thread")
    p.add_argument("--emulator-param", action="append", default=[], metavar="NAME=VALUE",
                   help="a PX4 parameter of the built-in emulator, repeatable (e.g. COM_OBL_RC_ACT=0, to see a FAIL)")


def _emulator_params(items: list[str]) -> dict[str, float]:
    out = {}
    for text in items:
        name, sep, value = text.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--emulator-param: expected NAME=VALUE, got {text!r}")
        try:
            out[name.strip().upper()] = float(value)
        except ValueError:
            raise ValueError(f"--emulator-param {name}: {value!r} is not a number") from None
    return out


def _start_emulator(args: argparse.Namespace, scenario: str, params: dict[str, float], err) -> tuple[Any, str, Path]:
    """The built-in emulator on loopback, as ``offboard fly`` starts it; returns (emulator, url, log path)."""
    from .fly import Emulator, ThreadEmulator, free_udp_port

    port = free_udp_port()
    log_path = Path(tempfile.mkstemp(prefix="offboard-check-emulator-", suffix=".log")[1])
    if args.emulator == "thread":
        em = ThreadEmulator(scenario, port, lockstep=True)
        with em.server.locked() as px4:
            for k, v in params.items():
                px4.params.set(k, v)
    else:
        extra = [f"--param={k}={v:g}" for k, v in params.items()]
        em = Emulator(scenario, port, lockstep=True, log_path=log_path, extra=extra)
    em.start()
    print(f"offboard check: built-in emulator: {' '.join(em.cmd[1:])}", file=err)
    return em, f"udpin:127.0.0.1:{port}", log_path


def check_main(args: argparse.Namespace, out=None, err=None) -> int:
    """Run ``offboard check`` with parsed arguments; returns the exit code."""
    out = out or sys.stdout
    err = err or sys.stderr

    def refuse(text: str) -> int:
        print(f"offboard check: {text}", file=err)
        return EXIT_BAD_INPUT

    try:
        mission = load(args.mission, vehicle=args.vehicle) if args.mission else None
        vehicle = mission.vehicle if mission is not None else load_vehicle(args.vehicle or DEFAULT_VEHICLE)
    except MissionError as e:
        return refuse(str(e))
    rate = float(args.rate) if args.rate is not None else (mission.rate_hz if mission is not None else DEFAULT_RATE_HZ)
    if not (math.isfinite(rate) and 1.0 <= rate <= 2000.0):
        return refuse(f"--rate: expected 1..2000 Hz, got {rate:g}")
    if not (math.isfinite(args.measure_s) and 0.2 <= args.measure_s <= 60.0):
        return refuse(f"--measure-s: expected 0.2..60 s, got {args.measure_s:g}")
    if args.wait_s is not None and not (math.isfinite(args.wait_s) and args.wait_s > 0):
        return refuse(f"--wait-s: expected a positive number of seconds, got {args.wait_s:g}")
    try:
        params = _emulator_params(args.emulator_param)
    except ValueError as e:
        return refuse(str(e))
    emulator = None
    log_path = None
    if args.connect is None:
        from plant_emulator.scenario import ScenarioError, load_scenario

        scenario = args.scenario or (mission.scenario if mission is not None else DEFAULT_SCENARIO)
        try:
            load_scenario(scenario)
        except (ScenarioError, ValueError, OSError) as e:
            return refuse(f"scenario: {e}")
        try:
            emulator, url, log_path = _start_emulator(args, scenario, params, err)
        except (KeyError, ValueError) as e:
            return refuse(f"--emulator-param: {e}")
        wait_s = args.wait_s or EMULATOR_WAIT_S
    else:
        if args.scenario or params:
            print("offboard check: --scenario and --emulator-param are for the built-in emulator; ignored with "
                  "--connect", file=err)
        url = args.connect
        wait_s = args.wait_s or 10.0
    print(f"offboard check: {url}, vehicle {vehicle.name}, streams at {rate:g} Hz", file=err)
    try:
        proc = getattr(emulator, "proc", None)
        report = run_check(url, vehicle, rate, args.measure_s, wait_s=wait_s, sysid=args.sysid,
                           log=lambda s: print(f"offboard check: {s}", file=err),
                           alive=(lambda: proc.poll() is None) if proc is not None else None)
    except NoVehicleError as e:
        print(f"offboard check: {e}", file=err)
        if emulator is not None and getattr(emulator, "proc", None) is not None and emulator.proc.poll() is not None:
            tail = log_path.read_text(errors="replace").strip().splitlines()[-3:] if log_path else []
            print(f"offboard check: the built-in emulator exited with code {emulator.proc.returncode}: "
                  f"{' | '.join(tail)}", file=err)
            return EXIT_BAD_INPUT
        return EXIT_NO_AUTOPILOT
    except LinkError as e:
        return refuse(str(e))
    finally:
        if emulator is not None:
            emulator.stop()
        if log_path is not None:
            log_path.unlink(missing_ok=True)
    for r in report.results:
        print(r.line(), file=out)
    c = report.counts()
    print(f"offboard check: {c[Level.PASS]} PASS, {c[Level.WARN]} WARN, {c[Level.FAIL]} FAIL "
          f"(exit {report.exit_code})", file=err)
    return report.exit_code


def main(argv: list[str] | None = None) -> int:
    """``python -m offboard.check ...`` (the same as ``offboard check``)."""
    ap = argparse.ArgumentParser(prog="offboard check", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    return check_main(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
