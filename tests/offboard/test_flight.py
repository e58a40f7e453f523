"""The flight session against the plant emulator in lockstep, on loopback.

* every mission in missions/ flown by ``offboard fly`` with the built-in emulator (a subprocess), with
  its summary figures checked;
* against the scripted PX4 stand-in (tests/offboard/fakepx4.py): an autopilot that boots (attitude, then
  position, only after a while) with LOCAL_POSITION_NED at half the attitude rate and SIH ground truth:
  the daemon waits, never asks for OFFBOARD before the telemetry is valid, predicts the position between
  samples and scores the flight against the truth; the wait's bound (exit 3) and a signal (exit 6);
* failures: telemetry loss (link cut) and position dropout -> the daemon's safe action (Hold); the daemon
  killed -> the emulator's offboard-loss failsafe (Hold); PX4 refusing to arm in OFFBOARD without a
  setpoint stream -> exit 4; PX4 leaving OFFBOARD by itself -> the daemon stops and never fights; a
  geofence breach -> Hold; SIGINT mid-flight -> a controlled landing (exit 6), a second signal -> Hold;
  no vehicle -> exit 3; a bad mission file -> exit 2 with nothing sent.

Only 127.0.0.1, free ports; every subprocess and emulator thread is stopped in a finally/fixture.
The mission flights run with a lenient watchdog (--stale-ms 400) so that a loaded CI machine that
descheduled a process for a moment does not turn a figure check into a failsafe; the watchdog itself is
tested at its default (100 ms) below.
"""

from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from offboard import fly
from offboard.control.level import leveling_rates
from offboard.control.types import VehicleState
from offboard.flightlog import FlightLog
from offboard.fly import free_udp_port
from offboard.link import LinkConfig
from offboard.mission import load
from offboard.programs.takeoff_land import FlySession as FlightSession
from offboard.session.config import ExitCode, SessionConfig
from offboard.session.safety import SafetyView, Stage
from plant_emulator.mathlib import qmul
from plant_emulator.px4 import NavState

from .fakepx4 import FakePX4

ROOT = Path(__file__).resolve().parents[2]
MISSIONS = sorted((ROOT / "missions").glob("*.yaml"))

# (rms, max) bounds in metres over the mission (t >= 0.5 s), lockstep, emulator sensor noise on
# RMS / max position error against the estimate. paper_fig3 (Table I's plant): the paper's figure. The SIH
# missions fly PX4's twin, whose estimate carries EKF2-sized errors (measured on PX4 SITL, docs/px4-twin.md):
# these bounds are regression pins, ~30 % above the seed-0 figures of this revision (hover 3.2 / 5.8 cm,
# square 5.6 / 11.1, figure8 5.3 / 10.2 (6.4 / 13.3 before gains.reference_feedforward), paper_fig3_sih
# 5.6 / 11.8, gust_payload 5.5 / 11.7); PX4 SITL flew hover 3.9-4.7 and paper_fig3_sih 6.3-7.6 cm RMS on
# it (a3cba5a), figure8 7.3-8.1 with the feedforward (1fc5009).
BOUNDS = {
    "paper_fig3": (0.030, 0.070),  # the issue: <= 3 cm RMS, <= 7 cm max (seed 0: 2.7 / 6.1 cm)
    "hover": (0.042, 0.076),
    "hover_smooth": (0.080, 0.140),  # seed 0: 6.6 / 11.5 cm
    "square": (0.073, 0.145),
    "figure8": (0.070, 0.135),
    "paper_fig3_sih": (0.073, 0.154),
    "gust_payload": (0.072, 0.152),
}
DEFAULT_BOUNDS = (0.080, 0.200)
# the failure tests' short hover: what it checks is behaviour; the twin's estimate errors set its accuracy
SHORT_RMS_MAX = 0.15
HOVER_GAINS = yaml.safe_load((ROOT / "missions" / "hover.yaml").read_text())["gains"]



def run_fly(tmp_path: Path, *argv: str) -> tuple[int, dict | None]:
    summary = tmp_path / "summary.json"
    code = fly.main([*argv, "--log", str(tmp_path / "logs"), "--summary", str(summary), "--quiet"])
    return code, (json.loads(summary.read_text()) if summary.exists() else None)


def short_mission(tmp_path: Path, name: str = "short", extra: str = "", duration: float = 4.0) -> Path:
    """A quick hover on the SIH airframe for the failure tests."""
    p = tmp_path / f"{name}.yaml"
    p.write_text(f"""
name: {name}
vehicle: px4_sih_quadx
scenario: px4_sih_quadx
rate_hz: 250
gains: {json.dumps(HOVER_GAINS)}
trajectory: {{type: hover, position: [0.0, 0.0, 0.0], duration_s: {duration}}}
{extra}
flight: {{takeoff_altitude_m: 1.0, takeoff_duration_s: 2.0, settle_s: 0.5, land_speed_m_s: 0.8, prestream_s: 1.0}}
""")
    return p


class Recorder:
    """Collects events; optionally runs a callback when an event containing a text appears."""

    def __init__(self) -> None:
        self.events: list[str] = []
        self.hooks: list[tuple[str, object]] = []

    def on(self, text: str, fn) -> None:
        self.hooks.append((text, fn))

    def __call__(self, line: str) -> None:
        self.events.append(line)
        for text, fn in list(self.hooks):
            if text in line:
                self.hooks.remove((text, fn))
                fn()

    def has(self, text: str) -> bool:
        return any(text in e for e in self.events)


def session(mission_path: Path, port: int, tmp_path: Path, rec: Recorder, link_kw: dict | None = None,
            log: FlightLog | None = None, **cfg) -> FlightSession:
    m = load(mission_path)
    log = log if log is not None else FlightLog(tmp_path / "logs", m.name)
    cfg.setdefault("wait_s", 60.0)  # a broken test vehicle must not be waited for forever
    return FlightSession(m, LinkConfig(url=f"udpin:127.0.0.1:{port}", **(link_kw or {})),
                         SessionConfig(install_signal_handlers=False, **cfg), log=log, on_event=rec)


# ---- pure pieces -----------------------------------------------------------------------------------


@pytest.mark.parametrize("tilt_deg,rate,why", [
    (34.9, 3.99, ""),
    (35.1, 0.0, "tilt 35.1 deg > limits.max_tilt_deg 35"),
    (0.0, 4.01, "body rate 4.01 rad/s > limits.max_body_rate_rad_s 4"),
    (0.0, -4.01, "body rate 4.01 rad/s > limits.max_body_rate_rad_s 4"),
])
def test_tilt_and_body_rate_limits_at_their_thresholds(tilt_deg, rate, why):
    """missions/hover.yaml's limits (35 deg, 4 rad/s), just below and just above, with the exact reason:
    the session's envelope checks, run as the session runs them."""
    sess = FlightSession(load(ROOT / "missions" / "hover.yaml"), LinkConfig(),
                         SessionConfig(install_signal_handlers=False))
    h = math.radians(tilt_deg) / 2.0
    st = VehicleState(t=0.0, position=np.zeros(3), velocity=np.zeros(3),
                      attitude=np.array([math.cos(h), math.sin(h), 0.0, 0.0]), body_rates=np.array([0.0, rate, 0.0]))
    view = SafetyView(state=st, home=np.zeros(3))
    trip = sess.monitor.run(Stage.ENVELOPE, view)
    assert (trip.reason if trip else "") == (f"limit: {why}" if why else "")


def test_truth_tracking_error_interpolates_the_reference_over_its_window():
    from offboard.session.truth import truth_tracking_error

    ref_t = [1.0 + 0.004 * k for k in range(501)]  # the control ticks of a 2 s window, reference x = t
    ref_p = [(t, 0.0, -1.0) for t in ref_t]
    truth_t = [0.9 + 0.02 * k for k in range(120)]  # 50 Hz, starting before and ending after the window
    truth_p = [(t + 0.03, 0.04, -1.0) for t in truth_t]  # 3 cm ahead in x, 4 cm off in y: 5 cm everywhere
    truth_p[60] = (float("nan"), 0.0, 0.0)  # a bad sample is skipped, not propagated
    rms, mx, n = truth_tracking_error(truth_t, truth_p, ref_t, ref_p)
    inside = [t for t in truth_t if 1.0 <= t <= 3.0]
    assert n == len(inside) - 1  # the window's samples, less the NaN one
    assert rms == pytest.approx(0.05, abs=1e-9) and mx == pytest.approx(0.05, abs=1e-9)
    # between ticks the reference is interpolated (x = t exactly), not held
    rms, _, n = truth_tracking_error([1.002], [(1.002, 0.0, -1.0)], ref_t, ref_p)
    assert n == 1 and rms == pytest.approx(0.0, abs=1e-12)
    assert truth_tracking_error([], [], ref_t, ref_p) == (None, None, 0)
    assert truth_tracking_error([5.0], [(0.0, 0.0, 0.0)], ref_t, ref_p) == (None, None, 0)  # outside the window


@pytest.mark.parametrize("agl,vz,thrust_frac,down", [
    (0.5, 0.5, 1.0, False),  # descending, well above the ground
    (0.11, 0.0, 1.0, False),  # stopped, but above the ground band
    (0.09, 0.5, 1.0, True),  # in the band: touchdown is due, the impact must not reach the rates
    (-0.14, 0.5, 1.0, True),
    (-0.16, 0.5, 1.0, False),  # below the band and descending: the estimate drifted, the law flies on
    (-1.3, 0.5, 1.0, False),  # (the PX4 SITL flight that ran into the geofence on zero rates)
    (-1.3, 0.1, 1.0, True),  # stopped below the band: down, wherever the estimate says
    (2.0, 0.5, 0.4, True),  # the law asks for less than half the hover thrust: pushing a grounded vehicle
])
def test_ground_contact_while_landing(agl, vz, thrust_frac, down):
    """When the landing stops flying the position law and only levels the vehicle (SessionConfig's
    land_level_* defaults: the band 10 cm above to 15 cm below the arming height, 0.2 m/s, half the hover)."""
    sess = FlightSession(load(ROOT / "missions" / "hover.yaml"), LinkConfig(),
                         SessionConfig(install_signal_handlers=False))
    sess.home, sess.origin = np.zeros(3), np.array([0.0, 0.0, -1.0])  # mission frame: home at z = +1
    st = VehicleState(t=0.0, position=np.array([0.0, 0.0, 1.0 - agl]), velocity=np.array([0.0, 0.0, vz]),
                      attitude=np.array([1.0, 0.0, 0.0, 0.0]), body_rates=np.zeros(3))
    assert sess._ground_contact(st, thrust_frac * sess.hover_n) is down


def test_takeoff_levels_until_the_thrust_can_lift_the_vehicle():
    """Take-off: levelling rates while the law's thrust is below the nominal hover thrust
    (takeoff_level_thrust_fraction 1.0), the law's from the first tick it reaches it, for good: a thrust that
    dips again in the air does not hand the vehicle back to the levelling law."""
    sess = FlightSession(load(ROOT / "missions" / "hover.yaml"), LinkConfig(),
                         SessionConfig(install_signal_handlers=False))
    sess.ground.reset_liftoff()
    h = sess.hover_n
    assert sess.ground.before_liftoff(0.5 * h) is True
    assert sess.ground.before_liftoff(0.999 * h) is True
    assert sess.ground.before_liftoff(1.0 * h) is False
    assert sess.ground.before_liftoff(0.3 * h) is False


def test_leveling_rates_remove_the_tilt():
    """offboard.control.level: the rates turn the vehicle back towards level (roll right -> negative p,
    pitch up -> negative q), k times the tilt for small angles, clamped; zero when level or when the
    quaternion is not finite."""
    k, h = 4.0, math.radians(5.0) / 2
    p, q, r = leveling_rates([math.cos(h), math.sin(h), 0.0, 0.0], k, 4.0)  # rolled 5 deg right
    assert p == pytest.approx(-k * math.sin(math.radians(5.0))) and q == pytest.approx(0.0, abs=1e-12) and r == 0.0
    p, q, _ = leveling_rates([math.cos(h), 0.0, math.sin(h), 0.0], k, 4.0)  # pitched 5 deg up
    assert q == pytest.approx(-k * math.sin(math.radians(5.0))) and p == pytest.approx(0.0, abs=1e-12)
    # yawed 90 deg, then rolled: the body-frame answer is still a roll back
    q_yr = qmul((math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)), (math.cos(h), math.sin(h), 0.0, 0.0))
    p, q, _ = leveling_rates(q_yr, k, 4.0)
    assert p == pytest.approx(-k * math.sin(math.radians(5.0))) and q == pytest.approx(0.0, abs=1e-12)
    h60 = math.radians(60.0) / 2
    assert leveling_rates([math.cos(h60), math.sin(h60), 0.0, 0.0], k, 2.0)[0] == -2.0  # clamped
    assert leveling_rates([1.0, 0.0, 0.0, 0.0], k, 4.0) == (0.0, 0.0, 0.0)
    assert leveling_rates([math.nan, 0.0, 0.0, 0.0], k, 4.0) == (0.0, 0.0, 0.0)
    assert leveling_rates([0.0, 0.0, 0.0, 0.0], k, 4.0) == (0.0, 0.0, 0.0)


def test_euler_angles_of_the_truth_quaternion():
    from offboard.session.truth import euler_deg

    half = math.radians(30.0) / 2
    assert euler_deg((math.cos(half), math.sin(half), 0.0, 0.0)) == pytest.approx((30.0, 0.0, 0.0))
    assert euler_deg((math.cos(half), 0.0, math.sin(half), 0.0)) == pytest.approx((0.0, 30.0, 0.0))
    assert euler_deg((math.cos(half), 0.0, 0.0, -math.sin(half))) == pytest.approx((0.0, 0.0, -30.0))


# ---- every mission ---------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("path", MISSIONS, ids=[p.stem for p in MISSIONS])
def test_fly_every_mission(tmp_path, path):
    code, s = run_fly(tmp_path, str(path), "--stale-ms", "400")
    info = json.dumps({k: v for k, v in (s or {}).items() if k not in ("link", "phase_times_s")})
    assert code == 0, info
    assert s["completed"] is True and s["failsafe"] is None and s["exit_name"] == "OK"
    rms_max, max_max = BOUNDS.get(path.stem, DEFAULT_BOUNDS)
    assert s["rms_position_error_m"] <= rms_max, info
    assert s["max_position_error_m"] <= max_max, info
    # every control key of offboard simulate is there, plus the flight's own
    for k in ("max_thrust_n", "max_body_rate_rad_s", "max_sigma_v", "max_z_tilde", "controller", "rate_hz",
              "rate_hz_achieved", "setpoints_sent", "loop_latency_p50_ms", "loop_latency_p99_ms",
              "thrust_mismatch_absorbed_mps2", "thrust_mismatch_absorbed_n"):
        assert s[k] is not None, k
    m = load(path)
    assert s["max_thrust_n"] <= m.vehicle.nominal.thrust_max_n + 1e-9
    assert s["max_body_rate_rad_s"] <= m.limits.max_body_rate_rad_s + 1e-9
    # lockstep: every vehicle period either got its setpoint or is counted as missed
    assert s["missed_period_share"] < 0.5, info
    span = s["control_steps"] + s["missed_periods"]
    assert s["rate_hz_achieved"] * span / s["control_steps"] == pytest.approx(s["rate_hz"], rel=0.05), info
    logdir = Path(s["log_dir"]) if s.get("log_dir") else next((tmp_path / "logs").iterdir())
    assert (logdir / "flight.csv").exists() and (logdir / "summary.json").exists()
    # the descent is vertical: it does not slide sideways (the twin's estimate and its EKF2-like errors)
    assert s["landing_drift_m"] is not None and s["landing_drift_m"] < 0.3, s["landing_drift_m"]
    # the landing is gentle: no large roll/pitch-rate command while descending, and at the ground (the
    # estimate 10 cm above to 15 cm below the arming height, or stopped below it, or the thrust below half
    # the hover) only levelling rates
    with (logdir / "flight.csv").open() as f:
        rows = list(csv.DictReader(f))
    land = [r for r in rows if r["phase"] == "land"]
    assert land
    rates = [max(abs(float(r["sp_p"])), abs(float(r["sp_q"]))) for r in land]
    assert max(rates) < 2.5, max(rates)
    home_z = m.flight.takeoff_altitude_m  # the mission frame's origin is home raised by this
    hover_n = m.vehicle.nominal.hover_thrust_n
    # (clear of the thresholds, 10 cm, 0.2 m/s, 0.5 hover, by the log's 6 digits)
    def vz(r):  # the velocity the session used: the autopilot's less the observer's bias
        return float(r["vz"]) - (float(r["vbias_z"]) if r["vbias_z"] else 0.0)
    down = [r for r in land if -0.149 < home_z - float(r["z"]) < 0.099
            or (home_z - float(r["z"]) < 0.099 and abs(vz(r)) < 0.199) or float(r["thrust_n"]) < 0.499 * hover_n]
    assert down
    # the take-off stands on the ground until the law's thrust first reaches the hover thrust: levelling rates
    # until then, the law's own from that tick on
    takeoff = [r for r in rows if r["phase"] == "takeoff"]
    first = next(i for i, r in enumerate(takeoff) if float(r["thrust_n"]) >= hover_n)  # 0: gust_payload's
    # adaptation asks for more than hover from the first tick
    for r in down + takeoff[:first]:
        level = leveling_rates([float(r[k]) for k in ("qw", "qx", "qy", "qz")], SessionConfig().land_level_gain_per_s,
                               m.limits.max_body_rate_rad_s)
        assert (float(r["sp_p"]), float(r["sp_q"]), float(r["sp_r"])) == pytest.approx(level, abs=1e-4)


def test_payload_is_absorbed_by_the_adaptation(tmp_path):
    """gust_payload: the controller believes 1.0 kg; in the wind and with the 0.2 kg payload the L1
    adaptation must add thrust (sigma_z above g), which the summary reports."""
    code, s = run_fly(tmp_path, str(ROOT / "missions" / "gust_payload.yaml"), "--stale-ms", "400")
    assert code == 0
    assert s["thrust_mismatch_absorbed_n"] > 0.3
    assert s["thrust_mean_n"] > 10.0  # above the nominal 9.81 N hover


def test_sitl_like_ground_offset_and_lossy_link(tmp_path):
    """LOCAL_POSITION_NED z is +1.2 m on the ground (as PX4 SITL shows) and the downlink loses 2 % and
    duplicates 2 % of its datagrams: the flight is relative to the arming position and still lands."""
    imp = tmp_path / "imp.yaml"
    imp.write_text("downlink: {loss: 0.02, duplicate: 0.02}\nseed: 3\n")
    code, s = run_fly(tmp_path, str(short_mission(tmp_path)), "--stale-ms", "400",
                      "--emulator-arg=--local-z-offset=1.2", f"--emulator-arg=--impairment={imp}")
    assert code == 0, s["reason"]
    assert s["home_ned"][2] == pytest.approx(1.2, abs=0.1)
    assert s["origin_ned"][2] == pytest.approx(0.2, abs=0.1)
    assert s["link"]["dropped_duplicate"] > 0
    assert s["missed_periods"] > 0 and s["rms_position_error_m"] < SHORT_RMS_MAX


def test_signed_flight_against_the_signing_emulator(tmp_path):
    """--signing-key + --require-signed: the built-in emulator gets the same key (through its stdin, never
    on a command line), both sides sign everything and act on correctly signed frames only, and the
    mission flies. The key is in no log."""
    code, s = run_fly(tmp_path, str(short_mission(tmp_path)), "--stale-ms", "400",
                      "--signing-key", "a test passphrase", "--require-signed")
    assert code == 0, s["reason"]
    assert s["link"]["bad_frames"] == 0
    logdir = Path(s["log_dir"])
    for f in logdir.iterdir():
        assert b"a test passphrase" not in f.read_bytes(), f
    other = tmp_path / "nokey"
    other.mkdir()
    code, _ = run_fly(other, str(short_mission(other)), "--require-signed")
    assert code == 2  # --require-signed without a key: refused before anything is sent


def test_odometry_as_position_source_and_truth_request(tmp_path):
    """ODOMETRY instead of LOCAL_POSITION_NED; --truth against a vehicle that may not send
    HIL_STATE_QUATERNION: noted once at most, never a reason not to fly."""
    code, s = run_fly(tmp_path, str(short_mission(tmp_path)), "--stale-ms", "400", "--odometry", "--truth")
    assert code == 0, s["reason"]
    assert "ODOMETRY" in s["delivered_rates_hz"] and "LOCAL_POSITION_NED" not in s["delivered_rates_hz"]
    assert s["rms_position_error_m"] < SHORT_RMS_MAX
    rates = s["stream_rates_hz"]  # every requested stream, measured during the pre-stream
    assert set(rates) == {"ATTITUDE_QUATERNION", "ODOMETRY", "HIGHRES_IMU", "EXTENDED_SYS_STATE",
                          "HIL_STATE_QUATERNION"}
    for k in ("ATTITUDE_QUATERNION", "HIGHRES_IMU"):
        assert rates[k] == pytest.approx(250.0, rel=0.05), rates
    assert rates["ODOMETRY"] == pytest.approx(125.0, rel=0.05), rates  # EKF2's filter-update rate, as on PX4
    assert rates["EXTENDED_SYS_STATE"] == pytest.approx(50.0, rel=0.1), rates
    ev = (Path(s["log_dir"]) / "events.log").read_text()
    assert "delivered rates: ATTITUDE_QUATERNION" in ev and "HIGHRES_IMU" in ev.split("delivered rates:")[1]
    assert s["truth_requested"] is True
    if not s["truth_samples_received"]:  # (the emulator may or may not emulate SIH's truth stream)
        assert ev.count("truth: ") == 1
        assert s["truth_rms_position_error_m"] is None and s["truth_samples"] is None
        assert not (Path(s["log_dir"]) / "truth.csv").exists()
    else:
        assert s["truth_samples"] > 0 and s["truth_rms_position_error_m"] < 0.1


# ---- refusals ---------------------------------------------------------------------------------------


def test_bad_mission_file_exit_2_and_nothing_sent(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: bad\nrate_hz: fast\ntrajectory: {type: hover, duration_s: 3}\n")
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(0.3)
    port = listener.getsockname()[1]
    try:
        code = fly.main([str(bad), "--connect", f"udpout:127.0.0.1:{port}", "--log", str(tmp_path), "--quiet"])
        assert code == int(ExitCode.BAD_MISSION) == 2
        err = capsys.readouterr().err
        assert "rate_hz" in err and "'fast'" in err and "expected a number" in err
        with pytest.raises(socket.timeout):
            listener.recvfrom(1024)  # not a single byte went out
    finally:
        listener.close()
    # a bad vehicle and an unknown scenario are refused the same way
    assert fly.main([str(short_mission(tmp_path)), "--vehicle", "no_such_airframe", "--quiet"]) == 2
    assert fly.main([str(short_mission(tmp_path)), "--scenario", "no_such_plant", "--quiet"]) == 2


def test_design_check_refuses_unstable_gains(tmp_path, capsys):
    """The pre-arm design check: A_t = -60 at 50 Hz gives an unstable sampled-data loop -> exit 2, nothing
    flown (offboard design shows A_t must be in about [-35, 0) there)."""
    m = short_mission(tmp_path, "unstable", "gains: {A_t: -60.0}").read_text().replace("rate_hz: 250", "rate_hz: 50")
    path = tmp_path / "unstable.yaml"
    path.write_text(m)
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", 0))
    listener.settimeout(0.3)
    try:
        port = listener.getsockname()[1]
        assert fly.main([str(path), "--connect", f"udpout:127.0.0.1:{port}", "--log", str(tmp_path), "--quiet"]) == 2
        assert "sampled-data offboard loop is unstable" in capsys.readouterr().err
        with pytest.raises(socket.timeout):
            listener.recvfrom(1024)
    finally:
        listener.close()


def test_no_vehicle_exit_3(tmp_path):
    t0 = time.perf_counter()
    code, s = run_fly(tmp_path, str(short_mission(tmp_path)), "--connect", f"udpin:127.0.0.1:{free_udp_port()}",
                      "--wait-s", "0.5")
    assert code == int(ExitCode.NO_VEHICLE) == 3
    assert "no autopilot heartbeat" in s["reason"] and "within 0.5 s" in s["reason"]
    assert time.perf_counter() - t0 < 5.0


# ---- a booting PX4, slow position stream, ground truth (scripted PX4 stand-in) ------------------------

MODE_AND_ARM = (176, 400)  # MAV_CMD_DO_SET_MODE, MAV_CMD_COMPONENT_ARM_DISARM


def exact_sih(tmp_path: Path) -> str:
    """The SIH scenario with its sensor errors switched off: the estimate is the truth (to the MAVLink
    integers' resolution), so that a test can compare the truth figures with the estimate's."""
    import yaml

    data = yaml.safe_load((ROOT / "plant_emulator" / "scenarios" / "px4_sih_quadx.yaml").read_text())
    data["sensors"]["enabled"] = False
    data["name"] = "px4_sih_quadx_exact"
    path = tmp_path / "px4_sih_quadx_exact.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


@pytest.fixture
def fake():
    made = []

    def make(**kw) -> tuple[FakePX4, int]:
        port = free_udp_port()
        px4 = FakePX4(port, **kw)
        made.append(px4)
        return px4, port

    yield make
    for px4 in made:
        px4.stop()


def test_booting_px4_with_slow_position_stream_and_sih_truth(tmp_path, fake):
    """PX4 answers heartbeats at once but publishes attitude only after 1 s and position after 3 s (EKF2
    booting), LOCAL_POSITION_NED at 125 Hz against 250 Hz of attitude, and SIH's HIL_STATE_QUATERNION.
    The daemon waits (saying so), asks for OFFBOARD only once the telemetry is valid, flies on the
    attitude samples with the position predicted in between, and scores the flight against the truth."""
    px4, port = fake(pos_every=2, boot_att_s=1.0, boot_pos_s=3.0, truth="send", answer_timeout_s=0.5,
                     scenario=exact_sih(tmp_path))
    rec = Recorder()
    sess = session(short_mission(tmp_path), port, tmp_path, rec, link_kw={"truth": True}, wait_status_period_s=0.1,
                   stale_limit_s=0.4)
    threading.Timer(0.2, px4.start).start()  # its first heartbeat once the link listens
    res = sess.run()
    s = res.summary
    assert res.exit_code == ExitCode.OK, (res.reason, rec.events[-10:])
    # the wait: said what it waited for, and nothing but setpoints went out before the position was valid
    assert rec.has("waiting for attitude telemetry (ATTITUDE_QUATERNION")
    assert rec.has("waiting for valid telemetry (no LOCAL_POSITION_NED")
    assert px4.first_att_t == pytest.approx(1.0, abs=0.01)
    mode_arm_t = [t for (cmd, _, _), t in zip(px4.commands, px4.command_t) if cmd in MODE_AND_ARM]
    assert mode_arm_t and min(mode_arm_t) >= 3.0 + 0.3  # position valid (3 s) for the preflight's 0.3 s
    assert s["wait_time_s"] > 0.5
    # delivered rates of every requested stream; the slower position is a note, not a refusal
    rates = s["stream_rates_hz"]
    assert rates["ATTITUDE_QUATERNION"] == pytest.approx(250.0, rel=0.03)
    assert rates["LOCAL_POSITION_NED"] == pytest.approx(125.0, rel=0.03)
    assert rates["HIGHRES_IMU"] == pytest.approx(250.0, rel=0.03)
    assert rates["HIL_STATE_QUATERNION"] == pytest.approx(50.0, rel=0.05)
    assert rec.has("note: LOCAL_POSITION_NED comes at 125 Hz, slower than ATTITUDE_QUATERNION")
    assert s["rate_hz"] == 250.0 and s["rms_position_error_m"] < 0.15  # (tracking quality: test_fly_every_mission)
    # half the closed-loop steps had no new position sample: predicted, and logged as such
    n = s["pos_source_counts"]
    # (held: a late attitude sample read after the next position sample, when the machine is loaded)
    assert n["held"] <= 0.01 * n["new"] and n["new"] > 500 and abs(n["new"] - n["predicted"]) <= 0.03 * n["new"]
    logdir = Path(res.log_dir)
    with (logdir / "flight.csv").open() as f:
        all_rows = list(csv.DictReader(f))
    # each position sample (its vehicle time: t - pos_age) is "new" once, and only at its first use
    seen: set[int] = set()
    for r in all_rows:
        if not r["pos_source"]:
            continue
        sample_ms = round(float(r["t"]) * 1000.0 - float(r["pos_age_ms"]))
        assert (r["pos_source"] == "new") == (sample_ms not in seen), r
        seen.add(sample_ms)
    rows = [r for r in all_rows if r["phase"] == "takeoff"]
    checked = 0
    for prev, cur in zip(rows, rows[1:]):
        if prev["pos_source"] == "new" and float(prev["pos_age_ms"]) == 0.0 and cur["pos_source"] == "predicted":
            assert float(cur["pos_age_ms"]) == pytest.approx(4.0)
            dt = float(cur["t"]) - float(prev["t"])
            for k in "xyz":  # p = p0 + v0 dt + a dt^2 / 2 (the climb moves it by up to ~3 mm per tick)
                want = float(prev[k]) + float(prev["v" + k]) * dt + 0.5 * float(cur["a" + k]) * dt * dt
                assert float(cur[k]) == pytest.approx(want, abs=2e-5)
            checked += 1
    assert checked > 100
    # ground truth: truth.csv, and the error over the mission window (3.5 s at 50 Hz)
    with (logdir / "truth.csv").open() as f:
        truth = list(csv.DictReader(f))
    assert {r["origin"] for r in truth} == {"first", "arming"}
    assert all(float(r["down"]) == 0.0 for r in truth if r["origin"] == "first")  # standing still
    hover = [float(r["down"]) for r in truth if r["phase"] == "mission"]
    assert len(hover) > 150 and sum(hover) / len(hover) == pytest.approx(-1.0, abs=0.2)  # 1 m above arming
    assert s["truth_samples"] == pytest.approx(175, abs=3)
    # the same window and frame as the estimate's figures: with exact sensors they differ only by the truth's
    # resolution (1e-7 deg = 1.1 cm north) and its 50 Hz sampling, not by a frame offset (1 m of take-off)
    assert 0.0 < s["truth_rms_position_error_m"] < 0.15
    assert s["truth_rms_position_error_m"] == pytest.approx(s["rms_position_error_m"], abs=0.01)
    assert s["truth_max_position_error_m"] == pytest.approx(s["max_position_error_m"], abs=0.015)
    # the tilt of the daemon's attitude estimate over the same window, as flight.csv has it
    tilts = [math.degrees(math.acos(min(1.0, 1.0 - 2.0 * (float(r["qx"]) ** 2 + float(r["qy"]) ** 2))))
             for r in all_rows if r["phase"] == "mission" and float(r["t_mission"]) >= 0.5]
    assert len(tilts) > 800 and s["max_tilt_deg_after_takeoff"] == pytest.approx(max(tilts), abs=0.01)


def test_slower_attitude_rebuilds_the_controller_hold_mode_and_no_truth(tmp_path, fake):
    """PX4 delivers 200 Hz of attitude (asked 250) and 100 Hz of position; --position-mode hold; the
    vehicle answers UNSUPPORTED to HIL_STATE_QUATERNION: rebuilt for 200 Hz (after the design re-check),
    the repeated samples held, the missing truth noted once, and the flight flown."""
    px4, port = fake(rate_hz=200.0, pos_every=2, truth="unsupported", answer_timeout_s=0.5)
    rec = Recorder()
    checked_rates = []
    sess = session(short_mission(tmp_path), port, tmp_path, rec, link_kw={"truth": True, "position_mode": "hold"},
                   stale_limit_s=0.4, rate_check=lambda hz: checked_rates.append(hz))
    threading.Timer(0.2, px4.start).start()  # its first heartbeat once the link listens
    res = sess.run()
    s = res.summary
    assert res.exit_code == ExitCode.OK, (res.reason, rec.events[-10:])
    assert checked_rates == [200.0] and s["rate_hz"] == 200.0
    assert s["stream_rates_hz"]["LOCAL_POSITION_NED"] == pytest.approx(100.0, rel=0.03)
    assert s["stream_rates_hz"]["HIL_STATE_QUATERNION"] is None
    assert s["stream_requests"]["HIL_STATE_QUATERNION"] == "UNSUPPORTED"
    assert s["stream_requests"]["LOCAL_POSITION_NED"] == "ACCEPTED"
    n = s["pos_source_counts"]
    assert n["predicted"] == 0 and n["held"] > 300 and abs(n["new"] - n["held"]) <= 0.03 * n["new"]
    assert rec.has("holds the last position sample between samples")
    assert sum("truth: PX4 answered UNSUPPORTED" in e for e in rec.events) == 1
    assert sum(e.startswith("truth: ") for e in rec.events) == 1
    assert s["truth_rms_position_error_m"] is None and s["truth_samples"] is None
    assert not (Path(res.log_dir) / "truth.csv").exists()


@pytest.mark.parametrize("imu_hz,rebuilt", [(229, False), (221, True)])
def test_rate_rebuild_and_refusal_at_the_10_percent_tolerance(tmp_path, emulator, imu_hz, rebuilt):
    """EKF2 publishing vehicle_attitude at imu_hz caps the 250 Hz asked: at 229 Hz (91.6 %, within the 10 %
    tolerance) the controller stays at 250 Hz and the design is not re-checked; at 221 Hz (88.4 %) it is
    rebuilt for 221 Hz after the design re-check, which here refuses: exit 4 with its reason, before
    OFFBOARD is asked for."""
    data = yaml.safe_load((ROOT / "plant_emulator" / "scenarios" / "px4_sih_quadx.yaml").read_text())
    data["estimator"]["imu_hz"] = float(imu_hz)
    data["name"] = "px4_sih_quadx_slow_attitude"
    path = tmp_path / "slow_attitude.yaml"
    path.write_text(yaml.safe_dump(data))
    srv, port = emulator(scenario=str(path))
    rec = Recorder()
    checked: list[float] = []

    def refuse(hz: float) -> str:
        checked.append(hz)
        return "(test) the design check refuses it"

    sess = session(short_mission(tmp_path), port, tmp_path, rec, stale_limit_s=0.4, rate_check=refuse)
    rec.on("phase offboard", sess.request_stop)  # the decision is made by then: end before arming
    res = sess.run()
    if rebuilt:
        assert len(checked) == 1 and checked[0] in (221.0, 222.0)  # the delivered rate, rounded
        hz = int(checked[0])
        assert res.exit_code == ExitCode.REFUSED
        assert res.reason == (f"PX4 delivers {hz} Hz and the pre-arm design check refuses that rate: (test) the "
                              "design check refuses it")
        assert rec.has(f"controller built for the delivered {hz} Hz instead of 250 Hz")
        assert not rec.has("phase offboard") and not srv.status().armed
    else:
        assert checked == [] and not rec.has("controller built for")
        assert res.exit_code == ExitCode.INTERRUPTED and res.summary["rate_hz"] == 250.0
    assert res.summary["stream_rates_hz"]["ATTITUDE_QUATERNION"] == pytest.approx(imu_hz, abs=1.0)


@pytest.mark.parametrize("missing", ["attitude", "position"])
def test_wait_bound_exit_3_and_nothing_requested(tmp_path, fake, missing):
    boot = {"boot_att_s": 1e6} if missing == "attitude" else {"boot_pos_s": 1e6}
    px4, port = fake(**boot)
    rec = Recorder()
    sess = session(short_mission(tmp_path), port, tmp_path, rec, wait_s=1.5, wait_status_period_s=0.4)
    threading.Timer(0.2, px4.start).start()  # its first heartbeat once the link listens
    t0 = time.perf_counter()
    res = sess.run()
    assert res.exit_code == ExitCode.NO_VEHICLE
    assert 1.4 < time.perf_counter() - t0 < 4.0
    assert "within 1.5 s (--wait-s)" in res.reason
    assert ("attitude telemetry" if missing == "attitude" else "no LOCAL_POSITION_NED") in res.reason
    assert rec.has("waiting for ") and rec.has("so far of 1.5 s (--wait-s)")
    assert not [c for c, _, _ in px4.commands if c in MODE_AND_ARM]  # never asked for OFFBOARD, never armed
    assert not px4.armed


def test_signal_during_the_wait_exits_6(tmp_path, fake):
    px4, port = fake(boot_att_s=1e6)
    rec = Recorder()
    sess = session(short_mission(tmp_path), port, tmp_path, rec, wait_s=None)  # no bound: waits for ever
    threading.Timer(0.2, px4.start).start()
    threading.Timer(1.0, sess.request_stop).start()
    res = sess.run()
    assert res.exit_code == ExitCode.INTERRUPTED
    assert "interrupted while waiting for attitude telemetry" in res.reason
    assert not [c for c, _, _ in px4.commands if c in MODE_AND_ARM]


def test_daemon_waits_for_a_silent_autopilot_until_ctrl_c(tmp_path):
    """--connect with nobody there: no bound by default (a companion started with PX4 at boot), and
    Ctrl-C (SIGINT) ends the wait cleanly with exit 6."""
    logs, summary = tmp_path / "logs", tmp_path / "s.json"
    cmd = [sys.executable, "-m", "offboard.fly", str(short_mission(tmp_path)), "--connect",
           f"udpin:127.0.0.1:{free_udp_port()}", "--log", str(logs), "--summary", str(summary), "--quiet",
           "--override-design"]  # (the design check is not what this test is about)
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_event(logs, "waiting for the vehicle (no bound", proc, timeout_s=30.0)
        time.sleep(0.5)
        assert proc.poll() is None  # still waiting
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == int(ExitCode.INTERRUPTED) == 6
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    s = json.loads(summary.read_text())
    assert s["reason"].startswith("interrupted while waiting for the autopilot's heartbeat")


def test_px4_refuses_without_setpoint_stream_exit_4(tmp_path, emulator):
    srv, port = emulator()
    rec = Recorder()
    sess = session(short_mission(tmp_path), port, tmp_path, rec, prestream=False, arm_timeout_s=2.0)
    res = sess.run()
    assert res.exit_code == ExitCode.REFUSED
    assert "arm" in res.reason.lower() or "offboard" in res.reason.lower()
    assert rec.has("TEMPORARILY_REJECTED") or rec.has("DENIED")
    assert not srv.status().armed


# ---- failsafes in the air ----------------------------------------------------------------------------


def _after_sim(srv, delay_s: float, fn) -> None:
    """Call ``fn`` once the emulator's clock has run ``delay_s`` simulated seconds past now (from a thread).
    In lockstep the flight runs as fast as the machine allows (10-20x real time here), so a wall-clock delay
    would land anywhere in a 2-3 s flight, or after it on a fast machine."""
    t0 = srv.sim_time

    def wait() -> None:
        give_up = time.monotonic() + 60.0
        while srv.sim_time < t0 + delay_s and time.monotonic() < give_up:
            time.sleep(0.001)
        fn()

    threading.Thread(target=wait, daemon=True).start()


def _mission_then(rec: Recorder, srv, delay_s: float, fn) -> None:
    """``fn`` ``delay_s`` simulated seconds into the mission phase."""
    rec.on("phase mission", lambda: _after_sim(srv, delay_s, fn))


@pytest.mark.parametrize("safe_action", ["hold", "land"])
def test_telemetry_loss_triggers_the_safe_action(tmp_path, emulator, safe_action):
    """A 2 s link cut mid-mission, both sides' safe actions: the daemon's watchdog stops commanding and asks
    PX4 for the safe mode, Hold by default and Land with --safe-action land (asked again when the link is
    back: the requests of the cut got no answer); the emulator's own offboard-loss failsafe fires after
    COM_OF_LOSS_T (1 s) without setpoints. The report says what tripped and what PX4 answered."""
    srv, port = emulator()
    rec = Recorder()
    failsafe_seen = threading.Event()
    done = threading.Event()

    def watch() -> None:  # PX4's side, from the emulator's own status
        while not done.wait(0.01):
            if srv.status().failsafe:
                failsafe_seen.set()

    _mission_then(rec, srv, 0.2, lambda: srv.cut_link(srv.sim_time, 2.0))
    threading.Thread(target=watch, daemon=True).start()
    try:
        res = session(short_mission(tmp_path, duration=6.0), port, tmp_path, rec, safe_action=safe_action).run()
    finally:
        done.set()
    assert res.exit_code == ExitCode.FAILSAFE
    assert "stale" in res.summary["failsafe"] or "gap" in res.summary["failsafe"]
    px4_mode, mode = ("AUTO.LOITER", "HOLD") if safe_action == "hold" else ("AUTO.LAND", "LAND")
    assert rec.has(f"asking PX4 for {px4_mode}")
    assert failsafe_seen.is_set()  # PX4's offboard-loss failsafe fired during the cut
    assert re.search(rf"\(PX4 -> {px4_mode}: ACCEPTED\)$", res.reason), res.reason
    st = srv.wait_for(lambda s: s.mode == mode, timeout_s=10.0)
    assert st.armed and st.altitude_m > 0.4  # holding (or starting to land) in the air, not falling
    # not a single setpoint after the trip: the log stops there
    rows = (Path(res.log_dir) / "flight.csv").read_text().splitlines()
    assert rows[-1].split(",")[2] == "mission"


def test_a_failsafe_while_landing_asks_for_land(tmp_path, emulator):
    """A link cut during the descent: with the default safe action (Hold) the daemon still asks PX4 for
    Land, the safe action of a vehicle already on its way down."""
    srv, port = emulator()
    rec = Recorder()
    rec.on("phase land", lambda: _after_sim(srv, 0.3, lambda: srv.cut_link(srv.sim_time, 1.5)))
    res = session(short_mission(tmp_path, duration=2.0), port, tmp_path, rec).run()
    assert res.exit_code == ExitCode.FAILSAFE
    assert res.summary["failsafe"].startswith("telemetry "), res.summary["failsafe"]
    assert rec.has("asking PX4 for AUTO.LAND") and not rec.has("asking PX4 for AUTO.LOITER")


@pytest.mark.parametrize("cut_s,trips", [(0.05, False), (0.25, True)])
def test_the_stale_watchdog_at_its_default_limit(tmp_path, emulator, cut_s, trips):
    """The default watchdog limit is max(100 ms, 5 periods) = 100 ms at 250 Hz, on the vehicle clock (a gap
    between samples) and on the wall clock (silence): a 50 ms outage passes, a 250 ms one stops the flight
    with the watchdog's reason and Hold. (Below/above with a margin for a loaded test machine; the other
    link tests use 1-1.5 s outages.)"""
    srv, port = emulator()
    rec = Recorder()
    _mission_then(rec, srv, 0.3, lambda: srv.cut_link(srv.sim_time, cut_s))
    sess = session(short_mission(tmp_path, duration=3.0), port, tmp_path, rec)
    assert sess.stale_limit == pytest.approx(0.1)
    res = sess.run()
    if trips:
        assert res.exit_code == ExitCode.FAILSAFE
        assert re.match(r"telemetry (gap of \d+ ms \(vehicle clock; limit 100 ms\)|stale: no attitude sample for "
                        r"\d+ ms \(limit 100 ms\))", res.summary["failsafe"]), res.summary["failsafe"]
        assert srv.wait_for(lambda s: s.mode == "HOLD", timeout_s=10.0).armed
    else:
        assert res.exit_code == ExitCode.OK, res.reason


@pytest.mark.parametrize("drop_s,trips", [(0.05, False), (0.25, True)])
def test_the_vehicle_clock_gap_check_alone(tmp_path, emulator, drop_s, trips):
    """ATTITUDE_QUATERNION stops for drop_s of vehicle time while the rest flows: in lockstep the emulator
    then runs on without waiting (no sync point), so the gap passes in a few wall-clock milliseconds and
    only the vehicle-clock gap check can see it: 50 ms passes, 250 ms stops the flight with its reason."""
    srv, port = emulator()
    rec = Recorder()
    _mission_then(rec, srv, 0.3, lambda: srv.drop_stream("ATTITUDE_QUATERNION", srv.sim_time, drop_s))
    res = session(short_mission(tmp_path, duration=3.0), port, tmp_path, rec).run()
    if trips:
        assert res.exit_code == ExitCode.FAILSAFE
        # the 250 ms drop seen as a gap of at least about that (down to two of the stream's 4 ms samples less:
        # 252 ms on an idle machine, 248 in a CI run under load)
        assert re.fullmatch(r"telemetry gap of 2(4[2-9]|[5-9]\d) ms \(vehicle clock; limit 100 ms\)",
                            res.summary["failsafe"]), res.summary["failsafe"]
    else:
        assert res.exit_code == ExitCode.OK, res.reason


def test_the_silence_watchdog_alone(tmp_path, emulator):
    """The link goes down for good mid-mission: no sample ever comes back to show a gap, so only the
    wall-clock silence watchdog can stop commanding, at its 100 ms limit."""
    srv, port = emulator()
    rec = Recorder()
    _mission_then(rec, srv, 0.3, lambda: srv.cut_link(srv.sim_time, 1e6))
    t0 = time.perf_counter()
    res = session(short_mission(tmp_path, duration=3.0), port, tmp_path, rec).run()
    assert res.exit_code == ExitCode.FAILSAFE
    assert re.fullmatch(r"telemetry stale: no attitude sample for 1[0-4]\d ms \(limit 100 ms\)",
                        res.summary["failsafe"]), res.summary["failsafe"]
    assert time.perf_counter() - t0 < 60.0


@pytest.mark.parametrize("silent_s,trips", [(1.0, False), (5.0, True)])
def test_heartbeat_loss_at_its_default_limit(tmp_path, emulator, silent_s, trips):
    """PX4's heartbeat stops while the telemetry goes on (SessionConfig.heartbeat_lost_s = 3.5 s, wall
    clock, so the emulator runs in real time here). Heartbeats come at 1 Hz, so a 1 s drop removes one and
    leaves 2 s between two of them, which passes; a 5 s drop (6 s between two) stops the flight with the
    exact reason. The watchdog is at 400 ms: real time on a loaded test machine."""
    srv, port = emulator(lockstep=False, estimator_startup_s=1.0)
    rec = Recorder()
    _mission_then(rec, srv, 0.3, lambda: srv.drop_stream("HEARTBEAT", srv.sim_time, silent_s))
    # the 1 s drop ends 1.3 s into the mission; 3.5 s after the last heartbeat before it has passed by 4.3 s
    res = session(short_mission(tmp_path, duration=7.0 if trips else 4.5), port, tmp_path, rec,
                  stale_limit_s=0.4).run()
    if trips:
        assert res.exit_code == ExitCode.FAILSAFE
        assert re.fullmatch(r"no heartbeat for 3\.[5-9] s", res.summary["failsafe"]), res.summary["failsafe"]
    else:
        assert res.exit_code == ExitCode.OK, res.reason


def test_disarmed_in_the_air_stops_commanding(tmp_path, emulator):
    """PX4 disarms mid-flight (a kill switch, a failsafe: here a forced disarm): the daemon stops, exit 5,
    with the reason, and sends no setpoint after it."""
    srv, port = emulator()
    rec = Recorder()
    _mission_then(rec, srv, 0.5, lambda: srv.call(lambda px4: px4.commander.disarm(srv.sim_time, forced=True)))
    res = session(short_mission(tmp_path, duration=6.0), port, tmp_path, rec).run()
    assert res.exit_code == ExitCode.FAILSAFE
    assert res.summary["failsafe"] == "vehicle disarmed in the air (kill switch or PX4 failsafe)"
    assert not srv.status().armed


def test_position_dropout_triggers_hold(tmp_path, emulator):
    srv, port = emulator()
    rec = Recorder()
    _mission_then(rec, srv, 0.2, lambda: srv.drop_stream("LOCAL_POSITION_NED", srv.sim_time, 1.0))
    res = session(short_mission(tmp_path, duration=6.0), port, tmp_path, rec).run()
    assert res.exit_code == ExitCode.FAILSAFE
    assert "position sample" in res.summary["failsafe"]
    st = srv.wait_for(lambda s: s.mode == "HOLD", timeout_s=10.0)
    assert st.armed


def test_geofence_breach_triggers_hold(tmp_path, emulator):
    """The mission (1 m up) is inside the fence (1.2 m up); mid-mission the estimate jumps 0.5 m up (an EKF
    reset), which puts the vehicle outside it: stop commanding, Hold."""
    srv, port = emulator()
    rec = Recorder()
    _mission_then(rec, srv, 0.3, lambda: srv.call(lambda px4: setattr(px4.streams, "local_z_offset_m", -0.5)))
    extra = "limits: {geofence: {min: [-3.0, -3.0, -1.2], max: [3.0, 3.0, 1.0]}}"
    res = session(short_mission(tmp_path, "fence", extra), port, tmp_path, rec).run()
    assert res.exit_code == ExitCode.FAILSAFE
    assert "geofence" in res.summary["failsafe"]
    assert srv.wait_for(lambda s: s.mode == "HOLD", timeout_s=5.0).armed


@pytest.mark.parametrize("drift_m", [0.8, -0.8])
def test_estimated_height_drift_does_not_stop_the_landing(tmp_path, emulator, drift_m):
    """EKF2's height drifts by up to a metre over a PX4 SITL flight. Here the reported z jumps by drift_m
    during the mission (the vehicle moves to hold the estimate), so that on the ground the estimate is 0.8 m
    below the arming height (beyond the fence's 0.5 m floor) or 0.8 m above it. The landing ends on the
    stopped descent or PX4's land detector (above: both), not on a geofence failsafe or the landing
    deadline, and does not slide sideways."""
    srv, port = emulator()
    rec = Recorder()

    def drift() -> None:
        srv.call(lambda px4: setattr(px4.streams, "local_z_offset_m", drift_m))

    _mission_then(rec, srv, 0.5, drift)
    extra = "limits: {geofence: {min: [-3.0, -3.0, -3.0], max: [3.0, 3.0, 0.5]}}"
    res = session(short_mission(tmp_path, "drift", extra, duration=5.0), port, tmp_path, rec).run()
    assert res.exit_code == ExitCode.OK, res.reason
    touchdown = next(e for e in rec.events if "phase touchdown" in e)
    if drift_m > 0:  # the descent's reference (3 m below the arming height) goes on past the ground: stopped
        assert "stopped on the ground" in touchdown or "ON_GROUND" in touchdown, touchdown
    else:
        assert "ON_GROUND" in touchdown and "away from the arming height" in touchdown, touchdown
    assert res.summary["failsafe"] is None
    assert res.summary["landing_drift_m"] < 0.3, res.summary["landing_drift_m"]
    assert not srv.status().armed


@pytest.mark.parametrize("ground_back_s,disarm_land_s,outcome", [
    (14.5, 0.0, "ON_GROUND"), (15.5, 0.0, "timeout"), (math.inf, 2.0, "PX4 disarmed")])
def test_landing_timeout_at_its_default_limit(tmp_path, emulator, ground_back_s, disarm_land_s, outcome):
    """No touchdown is seen: the estimate is 0.8 m above the truth (EKF2's height drift), so the vehicle
    on the ground looks 0.8 m up, and PX4's EXTENDED_SYS_STATE (ON_GROUND) stops from the start of the
    descent. With PX4's auto-disarm off (COM_DISARM_LAND 0), ON_GROUND comes back ``ground_back_s`` after
    the descent's reference ends: 0.5 s before the default 15 s landing limit the daemon lands and
    disarms; 0.5 s after it, it has asked PX4 for LAND, with the reason. With PX4's default (2 s), PX4
    disarms by itself on the ground first, which is a landing, not a disarm in the air."""
    srv, port = emulator(params={"COM_DISARM_LAND": disarm_land_s})
    rec = Recorder()
    _mission_then(rec, srv, 0.5, lambda: srv.call(lambda px4: setattr(px4.streams, "local_z_offset_m", -0.8)))
    sess_box: list[FlightSession] = []

    def no_ground() -> None:
        dur = sess_box[0]._ref_traj.duration
        srv.drop_stream("EXTENDED_SYS_STATE", srv.sim_time, min(dur + ground_back_s, 600.0))

    rec.on("phase land", no_ground)
    extra = "limits: {geofence: {min: [-3.0, -3.0, -3.0], max: [3.0, 3.0, 0.5]}}"
    sess = session(short_mission(tmp_path, "landto", extra, duration=3.0), port, tmp_path, rec)
    sess_box.append(sess)
    res = sess.run()
    if outcome == "ON_GROUND":
        assert res.exit_code == ExitCode.OK, res.reason
        assert "ON_GROUND" in next(e for e in rec.events if "phase touchdown" in e)
    elif outcome == "PX4 disarmed":
        assert res.exit_code == ExitCode.OK and res.summary["failsafe"] is None, res.reason
        assert rec.has("PX4 disarmed by itself while the descent was stopped on the ground")
    else:
        assert res.exit_code == ExitCode.FAILSAFE, res.reason
        assert re.fullmatch(r"no touchdown within the expected landing time \(the descent's \d+\.\d s \+ 15 s\)",
                            res.summary["failsafe"]), res.summary["failsafe"]
        assert rec.has("asking PX4 for AUTO.LAND")


@pytest.mark.parametrize("jump_m,limit_m,warn_m,outcome", [
    (0.9, 0.6, 0.45, "abort"),  # above the limit: stopped, the exact reason
    (0.5, 1.0, 0.3, "warn"),  # above the warning, below the limit: said once, flown to the end
    (0.0, 1.0, 0.45, "quiet"),  # the twin's own hover (errors ~0.1-0.3 m): neither
])
def test_tracking_error_limit_and_warning(tmp_path, emulator, jump_m, limit_m, warn_m, outcome):
    """The estimate jumps by jump_m (z) mid-mission: the tracking error crosses the warning and/or the
    limit at once."""
    srv, port = emulator()
    rec = Recorder()
    if jump_m:
        _mission_then(rec, srv, 0.5, lambda: srv.call(lambda px4: setattr(px4.streams, "local_z_offset_m", jump_m)))
    extra = f"limits: {{max_position_error_m: {limit_m}, warn_position_error_m: {warn_m}}}"
    res = session(short_mission(tmp_path, "track", extra, duration=5.0), port, tmp_path, rec).run()
    warned = [e for e in rec.events if "WARNING: tracking error" in e]
    if outcome == "abort":
        assert res.exit_code == ExitCode.FAILSAFE and res.summary["completed"] is False
        assert re.search(r"limit: tracking error 0\.[6-9]\d m > limits\.max_position_error_m 0\.6",
                         res.summary["failsafe"]), res.summary["failsafe"]
        assert srv.wait_for(lambda s: s.mode == "HOLD", timeout_s=5.0).armed
    else:
        assert res.exit_code == ExitCode.OK, res.reason
        assert len(warned) == (1 if outcome == "warn" else 0), warned


def test_a_take_off_that_does_not_happen_ends_disarmed_on_the_ground(tmp_path, emulator):
    """Rotors of 2 N (SIH_T_MAX; the vehicle file says 5 N) cannot lift the 1 kg airframe: at the end of
    the climb the daemon cuts the thrust and disarms, exit 5 with the reason; no mission is flown."""
    srv, port = emulator(params={"SIH_T_MAX": 2.0})
    rec = Recorder()
    res = session(short_mission(tmp_path, "heavy"), port, tmp_path, rec).run()
    assert res.exit_code == ExitCode.FAILSAFE, res.reason
    assert res.summary["completed"] is False
    assert re.match(r"take-off did not happen: -?0\.[0-2]\d m above the arming point after the 2 s climb to 1 m",
                    res.summary["failsafe"]), res.summary["failsafe"]  # the estimate's own error: +-0.2 m
    assert not rec.has("phase mission")
    assert rec.has("phase disarm") and not srv.status().armed
    assert srv.status().altitude_m < 0.05


def test_a_take_off_that_climbs_a_little_and_hangs_ends_disarmed(tmp_path, emulator):
    """A vehicle too heavy for its rotors (SIH_MASS 1.87 kg: the hover needs 18.3 of the law's 19 N) climbs about
    20 cm and hangs there, in the air (PX4 says IN_AIR, not ON_GROUND): the take-off check's share of the altitude
    (30 % of 1 m) is what stops it, not PX4's land detector; thrust to zero and disarm, exit 5."""
    srv, port = emulator(params={"SIH_MASS": 1.87})
    rec = Recorder()
    res = session(short_mission(tmp_path, "hangs"), port, tmp_path, rec).run()
    assert res.exit_code == ExitCode.FAILSAFE, res.reason
    m = re.match(r"take-off did not happen: (0\.\d\d) m above the arming point after the 2 s climb to 1 m$",
                 res.summary["failsafe"])
    assert m and 0.1 <= float(m.group(1)) < 0.3, res.summary["failsafe"]  # in the air, below 30 %: no ON_GROUND
    assert not rec.has("phase mission")
    assert rec.has("phase disarm") and not srv.status().armed


def test_px4_leaving_offboard_stops_commanding_and_never_fights(tmp_path, emulator):
    srv, port = emulator()
    rec = Recorder()
    _mission_then(rec, srv, 0.3, lambda: srv.call(lambda px4: px4.request_nav(NavState.AUTO_LOITER, srv.sim_time)))
    res = session(short_mission(tmp_path, duration=8.0), port, tmp_path, rec).run()
    assert res.exit_code == ExitCode.FAILSAFE
    assert "left OFFBOARD" in res.reason and "AUTO.LOITER" in res.reason
    assert not rec.has("asking PX4 for")  # no mode request of our own
    assert srv.status().mode == "HOLD"


def test_second_signal_asks_for_hold(tmp_path, emulator):
    srv, port = emulator()
    rec = Recorder()
    sess = session(short_mission(tmp_path, duration=8.0), port, tmp_path, rec)
    _mission_then(rec, srv, 0.3, sess.request_stop)
    rec.on("phase land", lambda: _after_sim(srv, 0.3, sess.request_stop))
    res = sess.run()
    assert res.exit_code == ExitCode.INTERRUPTED
    assert "second signal" in res.reason
    assert srv.wait_for(lambda s: s.mode == "HOLD", timeout_s=5.0).armed


# ---- process-level: signals and a killed daemon ------------------------------------------------------


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return env


def _wait_event(logs: Path, text: str, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for ev in logs.glob("*/events.log"):
            if text in ev.read_text():
                return
        if proc.poll() is not None:
            raise AssertionError(f"daemon exited ({proc.returncode}) before {text!r}")
        time.sleep(0.05)
    raise AssertionError(f"no {text!r} within {timeout_s} s")


def test_sigint_mid_flight_lands(tmp_path):
    logs = tmp_path / "logs"
    summary = tmp_path / "s.json"
    cmd = [sys.executable, "-m", "offboard.fly", str(short_mission(tmp_path, duration=8.0)), "--log", str(logs),
           "--summary", str(summary), "--quiet", "--stale-ms", "400"]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_event(logs, "phase mission", proc)
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == int(ExitCode.INTERRUPTED) == 6
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    s = json.loads(summary.read_text())
    assert s["reason"] == "interrupted by a signal: landed" and s["completed"] is False
    ev = next(logs.glob("*/events.log")).read_text()
    assert "controlled landing" in ev and "phase touchdown" in ev and "DISARM -> ACCEPTED" in ev


def test_killed_daemon_leaves_the_emulator_in_hold(tmp_path, emulator):
    """kill -9 in flight (real time, as on a vehicle): PX4's offboard-loss failsafe holds the vehicle, and
    the flight log on disk is readable up to the last flush (the daemon flushes every second)."""
    srv, port = emulator(lockstep=False, estimator_startup_s=1.0)
    logs = tmp_path / "logs"
    cmd = [sys.executable, "-m", "offboard.fly", str(short_mission(tmp_path, duration=30.0)), "--connect",
           f"udpin:127.0.0.1:{port}", "--log", str(logs), "--quiet", "--stale-ms", "400"]
    proc = subprocess.Popen(cmd, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        srv.wait_for(lambda s: s.mode == "OFFBOARD" and s.armed and s.altitude_m > 0.8, timeout_s=60.0)
        time.sleep(2.0)  # some of the mission
        proc.kill()
        proc.wait(timeout=10)
        t_kill = srv.sim_time
        st = srv.wait_for(lambda s: s.mode == "HOLD", timeout_s=10.0)
        assert st.failsafe and st.armed and st.altitude_m > 0.5
        assert st.offboard_age_s >= 0.95 and st.t - t_kill < 2.5  # after COM_OF_LOSS_T = 1 s without setpoints
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    flight = next(logs.glob("*/flight.csv"))
    lines = flight.read_text().splitlines()
    header = lines[0].split(",")
    rows = [ln.split(",") for ln in lines[1:]]
    complete = [r for r in rows if len(r) == len(header)]
    assert len(rows) - len(complete) <= 1  # at most the line being written when it died is cut short
    t_last = float(complete[-1][header.index("t")])
    assert t_kill - t_last < 1.5, (t_kill, t_last)  # the last second or so, not more, is lost
    assert "phase mission" in next(logs.glob("*/events.log")).read_text()
