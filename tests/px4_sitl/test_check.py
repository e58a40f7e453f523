"""`offboard check` against a real PX4 v1.15 SITL (SIH quadrotor), booted headless for each configuration,
misconfigured with the runner's ``--param`` (PARAM_SET after boot, echoed before the check starts).

Not part of the default run (marker ``px4_sitl``); five boots, about 3 minutes:

    .venv/bin/python -m pytest -m px4_sitl tests/px4_sitl/test_check.py -v

The SITL build's saved parameters have COM_RC_IN_MODE 4 and COM_OBL_RC_ACT 5 (no RC); its onboard link is
UDP (no serial budget to fail). Each run's output lands in ``build/px4_sitl/check-<name>/output.txt``.
"""

from __future__ import annotations

import re
import shutil
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass

import pytest

from .conftest import RESULTS, URL, Px4Sitl, offboard_cmd, run_group

pytestmark = pytest.mark.px4_sitl

CHECK_TIMEOUT_S = 240.0  # boot (~40 s) + the check (~5 s) + teardown, with a wide margin
LINE = re.compile(r"^(PASS|WARN|FAIL)  ([^:]+): (.*)$")


@dataclass
class CheckRun:
    """One `offboard check` against a freshly booted PX4 SITL."""

    name: str
    params: tuple[str, ...]
    rc: int
    output: str
    wall_s: float

    @property
    def items(self) -> dict[str, tuple[str, str]]:
        """item name -> (level, the rest of its line)."""
        out = {}
        for ln in self.output.splitlines():
            m = LINE.match(ln)
            if m:
                out[m.group(2)] = (m.group(1), m.group(3))
        return out

    def item(self, name: str) -> tuple[str, str]:
        items = self.items
        assert name in items, f"no {name} line in:\n{self.output}"
        return items[name]

    def result_lines(self) -> list[str]:
        return [ln for ln in self.output.splitlines() if LINE.match(ln)]


_RUNS: dict[tuple, CheckRun] = {}

#: runs the command after it with a pilot's joystick on PX4 SITL's GCS link (plant_emulator.pilot: MANUAL_CONTROL
#: at 20 Hz, sticks centred) for 3 s of the vehicle's time first, so that SYS_STATUS reports it
WITH_PILOT = """
import subprocess, sys
from plant_emulator.pilot import Pilot
with Pilot("udpin:127.0.0.1:14550") as pilot:
    pilot.sticks()
    pilot.wait_vehicle_time(3.0)
    sys.exit(subprocess.call(sys.argv[1:]))
"""


def check_on_sitl(sitl: Px4Sitl, name: str, params: Sequence[str] = (), args: Sequence[str] = (),
                  wait_ready: bool = True, pilot: bool = False) -> CheckRun:
    key = (name, tuple(params), tuple(args), wait_ready, pilot)
    if key in _RUNS:
        return _RUNS[key]
    results = RESULTS / f"check-{name}"
    shutil.rmtree(results, ignore_errors=True)
    results.mkdir(parents=True)
    cmd = ["bash", str(sitl.runner), "--px4", str(sitl.out)]
    if wait_ready:
        cmd.append("--wait-ready")
    cmd += ["--keep-log", str(results / "px4-console.log")]
    for p in params:
        cmd += ["--param", p]
    cmd += ["--", *([sys.executable, "-c", WITH_PILOT] if pilot else []), *offboard_cmd(), "check", "--connect", URL,
            "--vehicle", "px4_sih_quadx", *args]
    t0 = time.monotonic()
    rc, output = run_group(cmd, CHECK_TIMEOUT_S)
    run = CheckRun(name, tuple(params), rc, output, time.monotonic() - t0)
    (results / "output.txt").write_text(" ".join(cmd) + "\n\n" + output)
    print(f"\n--- offboard check on PX4 SITL: {name} {' '.join(params)} (rc {rc}, {run.wall_s:.0f} s)")
    for ln in run.result_lines():
        print(ln)
    _RUNS[key] = run
    return run


def _is(run: CheckRun, name: str, level: str, *words: str) -> None:
    got, text = run.item(name)
    assert got == level, f"{name}: {got} {text}"
    for w in words:
        assert w in text, f"{name}: {w!r} not in {text!r}"


def test_sitl_as_saved_passes(px4_sitl):
    """The build's saved parameters (no RC: COM_RC_IN_MODE 4, COM_OBL_RC_ACT 5): nothing FAILs."""
    run = check_on_sitl(px4_sitl, "saved")
    assert run.rc == 0, run.output
    assert len(run.result_lines()) == 19
    for name in ("autopilot", "MAV_TYPE", "MAV_FWDEXTSP", "COM_OF_LOSS_T", "COM_DISARM_LAND", "THR_MDL_FAC",
                 "rate-loop gains", "LOCAL_POSITION_NED", "HIGHRES_IMU", "EXTENDED_SYS_STATE", "ATTITUDE_TARGET",
                 "SYS_STATUS", "link bandwidth"):
        assert run.item(name)[0] == "PASS", (name, run.item(name))
    _is(run, "COM_OBL_RC_ACT", "PASS", "5 (Hold)")
    _is(run, "COM_RC_IN_MODE", "WARN", "4 (stick input disabled)", "param set COM_RC_IN_MODE 0")
    _is(run, "CURRENT_MODE", "PASS")  # SITL is built with the development dialect
    _is(run, "EKF2", "PASS", "ESTIMATOR_STATUS flags", "test ratios < 1")  # PX4 sends ESTIMATOR_STATUS at 1 Hz
    _is(run, "MAVLink 2", "PASS", "0 MAVLink 1", "MAV_PROTO_VER 2")
    assert run.item("ATTITUDE_QUATERNION")[0] in ("PASS", "WARN")  # 185-245 Hz of 250, with the machine's load


def test_sitl_misconfigured_parameters_fail(px4_sitl):
    run = check_on_sitl(px4_sitl, "misconfigured", params=(
        "MAV_TYPE=0", "MAV_FWDEXTSP=0", "COM_OF_LOSS_T=0", "COM_OBL_RC_ACT=0", "THR_MDL_FAC=0.3",
        "MC_ROLLRATE_P=0.2", "MC_YAWRATE_K=0.5", "COM_DISARM_LAND=-1"))
    assert run.rc == 1, run.output
    _is(run, "MAV_TYPE", "FAIL", "0 (GENERIC", "-> fix: param set MAV_TYPE 2")
    _is(run, "MAV_FWDEXTSP", "FAIL", "-> fix: param set MAV_FWDEXTSP 1")
    _is(run, "COM_OF_LOSS_T", "FAIL", "0 s", "-> fix: param set COM_OF_LOSS_T 1.0")
    _is(run, "COM_OBL_RC_ACT", "FAIL", "0 (Position)", "descend", "-> fix: param set COM_OBL_RC_ACT 5")
    _is(run, "THR_MDL_FAC", "WARN", "0.3", "-> fix: param set THR_MDL_FAC 0")
    _is(run, "rate-loop gains", "WARN", "MC_ROLLRATE_P 0.2", "MC_YAWRATE_I", "refit it or restore the gains",
        "param set MC_ROLLRATE_P 0.15", "param set MC_YAWRATE_K 1")
    _is(run, "COM_DISARM_LAND", "WARN", "-> fix: param set COM_DISARM_LAND 2.0")
    assert run.item("ATTITUDE_QUATERNION")[0] != "FAIL"  # measured all the same


def test_sitl_mavlink1_terminate_and_a_fast_rate(px4_sitl):
    """MAV_PROTO_VER 1 (PX4 switches the link to MAVLink 1 at once and never back), offboard loss ->
    Terminate, a long COM_OF_LOSS_T, joystick-only sticks without a joystick, a pitch feed-forward, and
    400 Hz asked (PX4 SITL delivers its IMU rate, ~250 Hz, at most)."""
    run = check_on_sitl(px4_sitl, "mavlink1", params=(
        "MAV_PROTO_VER=1", "COM_OF_LOSS_T=1.5", "COM_OBL_RC_ACT=6", "COM_RC_IN_MODE=1", "MC_PITCHRATE_FF=0.05"),
        args=("--rate", "400"))
    assert run.rc == 1, run.output
    _is(run, "MAVLink 2", "WARN", "0 MAVLink 2", "MAV_PROTO_VER 1", "-> fix: param set MAV_PROTO_VER 2")
    _is(run, "CURRENT_MODE", "WARN", "none", "MAVLink 1")
    _is(run, "COM_OBL_RC_ACT", "FAIL", "6 (Terminate)", "falls", "-> fix: param set COM_OBL_RC_ACT 5")
    _is(run, "COM_OF_LOSS_T", "WARN", "1.5 s", "-> fix: param set COM_OF_LOSS_T 1.0")
    _is(run, "COM_RC_IN_MODE", "WARN", "joystick only", "no pilot's sticks", "param set COM_RC_IN_MODE 4")
    _is(run, "rate-loop gains", "WARN", "MC_PITCHRATE_FF 0.05", "-> fix: param set MC_PITCHRATE_FF 0")
    _is(run, "ATTITUDE_QUATERNION", "WARN", "asked 400 Hz", "-> fix: fly at --rate ")


def test_sitl_with_a_pilots_joystick(px4_sitl):
    """A pilot's MAVLink joystick on the GCS link with COM_RC_IN_MODE 1: SYS_STATUS's RC_RECEIVER is present,
    and PX4's default offboard-loss action, Position, is what operators fly."""
    run = check_on_sitl(px4_sitl, "pilot", params=("COM_RC_IN_MODE=1", "COM_OBL_RC_ACT=0"), pilot=True)
    assert run.rc == 0, run.output
    _is(run, "COM_OBL_RC_ACT", "PASS", "0 (Position) with a pilot's sticks present")
    _is(run, "COM_RC_IN_MODE", "PASS", "1 (joystick only), a pilot's sticks present")


def test_sitl_before_ekf2_is_up(px4_sitl):
    """Checked as soon as PX4 answers (no --wait-ready): no attitude yet, and ESTIMATOR_STATUS says EKF2 has
    no attitude and no horizontal position (SYS_STATUS's AHRS bit already says healthy)."""
    run = check_on_sitl(px4_sitl, "boot", args=("--wait-s", "8"), wait_ready=False)
    assert run.rc == 1, run.output
    _is(run, "ATTITUDE_QUATERNION", "FAIL", "none", "wait for EKF2")
    _is(run, "EKF2", "FAIL", "ESTIMATOR_STATUS flags", "missing ATTITUDE")
    _is(run, "SYS_STATUS", "PASS")
    _is(run, "MAV_FWDEXTSP", "PASS")  # the parameters are answered from boot on
