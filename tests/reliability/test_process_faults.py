"""Process faults: the autopilot rebooting, a second daemon, and a log that cannot be written.

* **Autopilot reboot** (``EmulatorServer.reboot``: a watchdog reset or brownout, after which PX4 SIH starts
  again from boot on the ground). In flight: the daemon's watchdog stops commanding within its 100 ms
  limit when the telemetry stops, and when the heartbeat comes back with a restarted clock it says the
  autopilot rebooted and ends (exit 5) without sending anything more. Before arming: it asks for its
  streams again (PX4 forgets SET_MESSAGE_INTERVAL) and flies the mission once the rebooted vehicle is ready.
  These run on the wall clock (a reboot is a silence in real time, which is what the daemon measures).
* **A second daemon** refuses to take over a flight in progress: on the same UDP port it refuses to bind
  (the kernel would hand it the vehicle's telemetry), and against an armed vehicle it sends nothing.
* **The log**: a log file the kernel refuses to write (``/dev/full``: ENOSPC) is found before anything is
  sent; a log that fails mid-flight is a failsafe (the safe action), not a crash.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from offboard.flightlog import FlightLog, LogWriteError
from offboard.link import LinkConfig, MavLink, RebootInfo
from offboard.programs.takeoff_land import FlySession as FlightSession
from offboard.session.config import ExitCode
from plant_emulator.px4 import NavState
from tests.offboard.test_flight import Recorder, _env, _mission_then, session, short_mission

pytestmark = pytest.mark.slow


REALTIME = {"lockstep": False, "estimator_startup_s": 1.0}  # the reboot tests: a reboot is a real-time silence


def _session(path: Path, port: int, tmp_path: Path, rec: Recorder, log: FlightLog | None = None,
             **cfg) -> FlightSession:
    cfg.setdefault("stale_limit_s", 0.4)  # a loaded test machine; the reboot's silence is seconds long
    return session(path, port, tmp_path, rec, log=log, **cfg)


# ---- the autopilot reboots --------------------------------------------------------------------------


def test_reboot_in_flight_stops_commanding_and_says_so(tmp_path, emulator):
    srv, port = emulator(**REALTIME)
    rec = Recorder()
    sent_at_reboot: list[int] = []

    def reboot() -> None:
        sent_at_reboot.append(sess.link.stats.setpoints_sent)
        srv.reboot(down_s=2.5)

    _mission_then(rec, srv, 0.5, reboot)
    sess = _session(short_mission(tmp_path, duration=10.0), port, tmp_path, rec, abort_linger_s=8.0)
    res = sess.run()
    assert res.exit_code == ExitCode.FAILSAFE, res.reason
    assert res.summary["failsafe"].startswith("telemetry stale"), res.summary["failsafe"]
    assert "then the autopilot rebooted: its heartbeat came back after" in res.reason
    assert "its clock restarted" in res.reason
    assert res.summary["link"]["reboots"] == 1 and srv.reboots == 1
    # commanding stopped at the watchdog (within a few periods of the reboot), never after
    assert res.summary["link"]["setpoints_sent"] - sent_at_reboot[0] <= 0.4 * 250 + 5
    st = srv.status()
    assert not st.armed and st.altitude_m < 0.05  # the rebooted SIH is on the ground, disarmed


def test_reboot_before_arming_asks_for_the_streams_again_and_flies(tmp_path, emulator):
    """EKF2 starts 5 s after boot, so the rebooted clock (attitude from 5 s) is behind the old one (about
    6 s when the reboot comes, 0.8 s into the pre-stream): the link sees the clock restart."""
    srv, port = emulator(**{**REALTIME, "estimator_startup_s": 5.0})
    rec = Recorder()
    done: list[bool] = []

    def reboot_once() -> None:
        if not done:
            done.append(True)
            threading.Timer(0.8, lambda: srv.reboot(down_s=2.5)).start()

    rec.on("phase prestream", reboot_once)
    res = _session(short_mission(tmp_path, duration=2.0), port, tmp_path, rec).run()
    assert res.exit_code == ExitCode.OK, res.reason
    assert rec.has("heartbeat came back after") and rec.has("asking for the streams again")
    assert rec.has("the autopilot rebooted")
    # the streams were asked for twice (before and after the reboot), and delivered at the rate asked
    assert sum("SET_MESSAGE_INTERVAL ATTITUDE_QUATERNION" in e for e in rec.events) == 2
    assert abs(res.summary["stream_rates_hz"]["ATTITUDE_QUATERNION"] - 250.0) < 25.0
    assert res.summary["link"]["reboots"] == 1


def test_an_older_timestamp_without_a_silence_is_not_a_reboot():
    """Out-of-order or forged timestamps (the fuzz corpus sends them) never reset the link's clock: only a
    heartbeat back after a silence of reboot_silence_s does."""
    link = MavLink(LinkConfig(url="udpin:127.0.0.1:0"))
    assert link._clock_restarted(0.5, 10.0) is False and link.stats.reboots == 0
    link._silence_s = 2.4  # what _on_heartbeat records when the heartbeat comes back after 2.4 s
    assert link._clock_restarted(0.5, 10.0) is True
    assert link.stats.reboots == 1 and isinstance(link.last_reboot, RebootInfo)
    assert link.last_reboot.silence_s == 2.4 and link._clock_restarted(0.1, 0.5) is False  # once per silence


# ---- a second daemon --------------------------------------------------------------------------------


def _second_daemon(tmp_path: Path, port: int) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "offboard.fly", str(short_mission(tmp_path, name="second")), "--connect",
           f"udpin:127.0.0.1:{port}", "--log", str(tmp_path / "logs2"), "--wait-s", "10"]
    return subprocess.run(cmd, env=_env(), capture_output=True, text=True, timeout=60)


def test_a_second_daemon_on_the_same_port_refuses(tmp_path, emulator):
    srv, port = emulator()
    rec = Recorder()
    results: list[subprocess.CompletedProcess] = []

    def second_then_land() -> None:  # the first flight goes on while the second daemon runs, then lands
        try:
            results.append(_second_daemon(tmp_path, port))
        finally:
            sess.request_stop()

    worker = threading.Thread(target=second_then_land)
    rec.on("phase mission", worker.start)
    sess = _session(short_mission(tmp_path, duration=60.0), port, tmp_path, rec)
    res = sess.run()
    worker.join(timeout=60)
    # the first flight was not disturbed: it flew on until asked to land, and landed
    assert res.exit_code == ExitCode.INTERRUPTED and res.reason == "interrupted by a signal: landed", res.reason
    assert res.summary["failsafe"] is None and res.summary["missed_periods"] < 25
    second = results[0]
    assert second.returncode == int(ExitCode.REFUSED) == 4, second.stdout + second.stderr
    assert f"UDP port {port} is already in use by another program" in second.stdout + second.stderr


def test_a_daemon_refuses_an_armed_vehicle_and_sends_nothing(tmp_path, emulator):
    """A flight in progress (here: PX4 armed and in Hold in the air, its controller gone) is not taken
    over: exit 4 at the first heartbeat, no stream request, no setpoint, no command."""
    srv, port = emulator()
    rec = Recorder()
    _mission_then(rec, srv, 0.2, lambda: srv.call(lambda px4: px4.request_nav(NavState.AUTO_LOITER, srv.sim_time)))
    first = _session(short_mission(tmp_path, duration=6.0), port, tmp_path, rec).run()
    assert first.exit_code == ExitCode.FAILSAFE and srv.status().armed  # left holding in the air
    rx_before = srv.call(lambda px4: dict(px4.counters))
    second = _session(short_mission(tmp_path, name="second"), port, tmp_path, Recorder()).run()
    assert second.exit_code == ExitCode.REFUSED
    assert second.reason.startswith("vehicle already armed") and "nothing sent" in second.reason
    assert second.summary["link"]["setpoints_sent"] == 0 and second.summary["link"]["commands_sent"] == 0
    time.sleep(0.3)
    rx_after = srv.call(lambda px4: dict(px4.counters))
    assert rx_after["setpoints"] == rx_before["setpoints"] and rx_after["commands"] == rx_before["commands"]
    assert srv.status().mode == "HOLD" and srv.status().armed


# ---- the log ----------------------------------------------------------------------------------------


def _log_on_dev_full(tmp_path: Path, which: str) -> Path:
    d = tmp_path / "full"
    d.mkdir()
    (d / which).symlink_to("/dev/full")
    return d


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux) for a real ENOSPC")
def test_a_full_disk_is_found_before_anything_is_sent(tmp_path):
    with pytest.raises(LogWriteError, match="No space left on device"):
        FlightLog(tmp_path, directory=_log_on_dev_full(tmp_path, "flight.csv"))


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux) for a real ENOSPC")
def test_a_log_that_fails_in_flight_is_a_failsafe(tmp_path, emulator):
    srv, port = emulator()
    rec = Recorder()
    log = FlightLog(tmp_path / "logs", "short")

    def fill_disk() -> None:  # from now on the kernel refuses the CSV's writes (ENOSPC)
        log._csv = open("/dev/full", "w", buffering=1 << 16)

    _mission_then(rec, srv, 0.3, fill_disk)
    res = _session(short_mission(tmp_path, duration=6.0), port, tmp_path, rec, log=log).run()
    assert res.exit_code == ExitCode.FAILSAFE, res.reason
    assert res.summary["failsafe"].startswith("flight log write failed"), res.summary["failsafe"]
    assert "No space left on device" in res.summary["failsafe"]
    assert srv.wait_for(lambda s: s.mode == "HOLD", timeout_s=10.0).armed
    # what was written before the fault is on disk and readable
    assert log.events_path.read_text().count("phase mission") == 1


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (Linux) for a real ENOSPC")
def test_a_log_that_fails_before_arming_is_refused_and_nothing_armed(tmp_path, emulator):
    """The disk fills during the pre-stream: nothing is armed, exit 4 with the reason (not a flight that could
    not be recorded)."""
    srv, port = emulator()
    rec = Recorder()
    log = FlightLog(tmp_path / "logs", "short")

    def fill_disk() -> None:
        log._csv = open("/dev/full", "w", buffering=16)

    rec.on("phase prestream", fill_disk)
    res = _session(short_mission(tmp_path), port, tmp_path, rec, log=log).run()
    assert res.exit_code == ExitCode.REFUSED, res.reason
    assert res.reason.startswith("flight log write failed") and res.reason.endswith("before arming; nothing flown")
    assert not rec.has("ARM -> ACCEPTED") and not srv.status().armed


def test_an_unwritable_log_directory_is_refused_before_connecting(tmp_path, capsys):
    from offboard import fly

    blocker = tmp_path / "not_a_dir"
    blocker.write_text("a file where the log directory should be\n")
    code = fly.main([str(short_mission(tmp_path)), "--connect", "udpin:127.0.0.1:9", "--log",
                     str(blocker / "logs"), "--quiet"])
    assert code == int(ExitCode.BAD_MISSION) == 2
    cap = capsys.readouterr()
    assert "cannot create the log under" in cap.out + cap.err


def test_too_little_free_space_is_refused_before_connecting(tmp_path, capsys, monkeypatch):
    """The log's file system must hold the whole flight's log (twice over): 300 kB free is refused for a
    4 s hover at 250 Hz, whose log needs (4 + 1 + 2 + 0.5 + 60 s) x 250 Hz x 600 B x 2 + 1 MB = 21.25 MB."""
    import shutil as _shutil

    from offboard import fly
    from offboard.mission import load as load_mission

    path = short_mission(tmp_path)
    assert fly.log_bytes_needed(load_mission(path), 250.0) == pytest.approx(2 * 600 * 250 * 67.5 + 1e6)
    real = _shutil.disk_usage
    monkeypatch.setattr("offboard.flightlog.shutil.disk_usage",
                        lambda p: real(p)._replace(free=300_000))
    code = fly.main([str(path), "--connect", "udpin:127.0.0.1:9", "--log", str(tmp_path / "logs"), "--quiet"])
    assert code == int(ExitCode.BAD_MISSION)
    cap = capsys.readouterr()
    out = cap.out + cap.err
    assert "only 0.3 MB free under" in out and "needs about 21.2 MB" in out
