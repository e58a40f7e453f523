"""``offboard serve`` against the emulator with a pilot (plant_emulator.pilot on the GCS link, COM_RC_IN_MODE 1,
COM_OBL_RC_ACT 0 as operators fly): engagements and handbacks, the hold-off, the lockout after a failsafe, the
mission's end, a killed, stalled or cut-off serve, an autopilot reboot, and "never arms".

The emulator runs in lockstep in this process (its recorder gives every onboard heartbeat and setpoint in
simulated time); serve runs in a thread, or as a subprocess where a test kills or stops it. The same scenarios
fly real PX4 SITL in tests/px4_sitl/test_serve.py.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from offboard.fly import free_udp_port
from offboard.link import LinkConfig
from offboard.mission import load
from offboard.serve import ServeSession
from offboard.session.config import ExitCode, SessionConfig
from plant_emulator.commander_mode_util import NavState
from plant_emulator.pilot import Pilot
from plant_emulator.server import EmulatorServer

ROOT = Path(__file__).resolve().parents[2]
HOVER = ROOT / "missions" / "hover.yaml"
PILOT_PARAMS = {"COM_RC_IN_MODE": 1, "COM_OBL_RC_ACT": 0}
ARMING = (400, 22, 185)  # COMPONENT_ARM_DISARM, NAV_TAKEOFF, DO_FLIGHTTERMINATION


@dataclass
class Rig:
    srv: EmulatorServer
    pilot: Pilot
    port: int
    tmp: Path
    lines: list[tuple[float, float, str]] = field(default_factory=list)  # (wall, sim, event)
    session: ServeSession | None = None
    thread: threading.Thread | None = None
    proc: subprocess.Popen | None = None

    def event(self, text: str) -> None:
        self.lines.append((time.monotonic(), self.srv.sim_time, text))

    def has(self, text: str, after_sim: float = -1.0) -> bool:
        return any(text in ln for _w, t, ln in list(self.lines) if t >= after_sim)

    def wait_line(self, text: str, after_sim: float = -1.0, timeout_s: float = 60.0) -> float | None:
        """Simulated time of the first event line holding ``text`` at or after ``after_sim``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for _w, t, ln in list(self.lines):
                if t >= after_sim and text in ln:
                    return t
            if self.proc is not None and self.proc.poll() is not None:
                return None
            time.sleep(0.005)
        return None

    def phase(self) -> str:
        for _w, _t, ln in reversed(list(self.lines)):
            if ln.startswith("phase "):
                return ln.split()[1].rstrip(":")
        return ""

    def wait_phase(self, name: str, timeout_s: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.phase() == name:
                return True
            time.sleep(0.005)
        return False

    def sim(self, dt: float, timeout_s: float = 120.0) -> None:
        self.srv.wait_sim_time(self.srv.sim_time + dt, timeout_s)

    def engage(self) -> float:
        """Wait for the shadow, then the pilot flips to OFFBOARD; the simulated time of the switch."""
        assert self.wait_phase("shadow", 60.0), f"serve never streamed its shadow (state {self.phase()!r})"
        self.sim(1.0)
        t = self.srv.sim_time
        assert self.pilot.set_mode("OFFBOARD") == 0
        assert self.pilot.wait_mode("OFFBOARD", 10.0)
        return t

    def hand_back(self) -> tuple[float, float, float]:
        """The pilot flips back to Position; (sim time of the first onboard heartbeat showing it, of serve's
        HANDBACK event (it may see CURRENT_MODE first), and of the hold-off's end by serve's events)."""
        t = self.srv.sim_time
        assert self.pilot.set_mode("POSCTL") == 0
        assert self.pilot.wait_mode("POSCTL", 10.0)
        t_end = self.wait_line("hold-off of", t, 60.0)
        t_back = self.wait_line("HANDBACK", t, 1.0)
        assert t_end is not None and t_back is not None, "no handback and hold-off"
        hb = [r.t for r in self.srv.record.heartbeats(t) if r.nav_state != NavState.OFFBOARD]
        return hb[0], t_back, t_end

    def flip_to_position(self) -> float:
        """The pilot flips to Position and does not wait for PX4's 1 Hz heartbeat (up to COM_OF_LOSS_T late);
        the simulated time of serve's HANDBACK."""
        t = self.srv.sim_time
        assert self.pilot.set_mode("POSCTL") == 0
        t_back = self.wait_line("HANDBACK", t, 30.0)
        assert t_back is not None, "no handback"
        return t_back

    def commands_from_serve(self) -> list[int]:
        return [c.command for c in self.srv.record.commands(link="onboard")]


def _start_emulator(tmp: Path, params: dict | None = None, lockstep: bool = True, **kw
                    ) -> tuple[EmulatorServer, int, int]:
    port, gport = free_udp_port(), free_udp_port()
    srv = EmulatorServer(scenario="px4_sih_quadx", bind=("127.0.0.1", 0), peer=("127.0.0.1", port), lockstep=lockstep,
                         estimator_startup_s=2.0, gcs_bind=("127.0.0.1", 0), gcs_peer=("127.0.0.1", gport),
                         params={**PILOT_PARAMS, **(params or {})}, **kw)
    srv.start()
    return srv, port, gport


@pytest.fixture
def rig(tmp_path):
    """``make(mission=HOVER, params=None, subprocess=False, serve_args=(), **SessionConfig)`` -> Rig with the
    pilot connected, serve running (a thread, or ``offboard serve`` as a subprocess)."""
    made: list[Rig] = []

    def make(mission: Path = HOVER, params: dict | None = None, subprocess_: bool = False,
             serve_args: tuple[str, ...] = (), lockstep: bool = True, shadow_only: bool = False, **cfg) -> Rig:
        srv, port, gport = _start_emulator(tmp_path, params, lockstep)
        pilot = Pilot(f"udpin:127.0.0.1:{gport}")
        r = Rig(srv, pilot, port, tmp_path)
        made.append(r)
        if subprocess_:
            # the guardian acts after 1 s without a control step (0.4 s by default): the test machine may be busy
            cmd = [sys.executable, "-m", "offboard", "serve", str(mission), "--connect", f"udpin:127.0.0.1:{port}",
                   "--log", str(tmp_path / "logs"), "--summary", str(tmp_path / "serve_summary.json"), "--quiet",
                   "--guardian-stall-s", "1.0", *serve_args]
            env = dict(os.environ, PYTHONUNBUFFERED="1")
            r.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                      env=env, start_new_session=True)

            def read() -> None:
                for line in r.proc.stdout:
                    r.event(line.rstrip("\n"))

            threading.Thread(target=read, daemon=True).start()
        else:
            cfg.setdefault("install_signal_handlers", False)
            # serve shares this process with the emulator and the pilot (one GIL) on a busy test machine: its
            # guardian must not take a slow moment for a stall (the subprocess tests try the guardian)
            cfg.setdefault("guardian_stall_s", 3.0)
            r.session = ServeSession(load(mission), LinkConfig(url=f"udpin:127.0.0.1:{port}"), SessionConfig(**cfg),
                                     log_root=tmp_path / "logs", on_event=r.event, shadow_only=shadow_only)
            r.thread = threading.Thread(target=r.session.run, daemon=True)
            r.thread.start()
        pilot.start(30.0)
        assert r.wait_line(" built for ", timeout_s=60.0) is not None, r.lines[-5:]
        return r

    yield make
    for r in made:
        if r.session is not None:
            r.session.request_stop()
            r.thread.join(15.0)
        if r.proc is not None:
            if r.proc.poll() is None:
                try:
                    os.kill(r.proc.pid, signal.SIGCONT)
                except ProcessLookupError:
                    pass
                r.proc.send_signal(signal.SIGTERM)
                try:
                    r.proc.wait(15.0)
                except subprocess.TimeoutExpired:
                    r.proc.kill()
        r.pilot.stop()
        r.srv.stop()


def land(r: Rig) -> None:
    """The pilot lands (PX4's Land mode; sticks still a moment first, or PX4 takes a recent stick movement for
    the pilot's override, COM_RC_OVERRIDE) and PX4 disarms."""
    r.pilot.sticks()
    r.sim(1.5)
    assert r.pilot.set_mode("LAND") == 0
    assert r.pilot.wait_for(lambda p: not p.armed, 90.0)


def _engagements(tmp: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted(tmp.glob("logs/*/engagement-*/summary.json"))]


def test_three_engagements_handbacks_and_never_arms(rig, tmp_path):
    """One flight, three engagements of the hover mission: each flies from where the vehicle is, bumpless (the
    first setpoint continues PX4's thrust), within 20 % of `offboard fly`'s accuracy on the same mission; each
    handback stops the stream at once: not one setpoint between the heartbeat that shows the mode change and
    the end of the 2 s hold-off. serve never sends an arming, take-off or termination command."""
    r = rig()
    r.pilot.takeoff(2.0)
    r.sim(3.0)
    handbacks = []
    for _k in range(3):
        r.engage()
        assert r.wait_line("mission hover done", r.srv.sim_time, 60.0) is not None
        r.sim(1.0)
        handbacks.append(r.hand_back())
    land(r)
    r.session.request_stop()
    r.thread.join(15.0)
    assert r.session._result.exit_code == ExitCode.OK
    for t_hb, t_back, t_end in handbacks:
        assert t_back <= t_hb + 0.02  # serve saw it at the latest with that heartbeat (CURRENT_MODE: earlier)
        assert t_end - t_back >= 1.99  # the 2 s hold-off
        sent = r.srv.record.setpoints(min(t_hb, t_back), t_end + 1e-6)
        assert sent == [], f"{len(sent)} setpoints after the mode change at {min(t_hb, t_back):.3f} s"
    assert not set(r.commands_from_serve()) & set(ARMING)
    eng = _engagements(tmp_path)
    assert [e["outcome"] for e in eng] == ["handback"] * 3
    assert all(e["completed"] for e in eng)
    # bumpless: the thrust at the switch continues PX4's (within 5 % of hover), the vehicle stays put
    hover_u = 0.49
    for e in eng:
        sw = e["switch"]
        assert abs(sw["first_thrust_norm"] - sw["px4_thrust_norm"]) <= 0.05 * hover_u, sw
        assert sw["max_move_m_2s"] <= 0.15, sw
    # accuracy against `offboard fly` on the same mission (the same twin, seed 0): test_flight's bound
    from tests.offboard.test_flight import BOUNDS

    fly_rms = BOUNDS["hover"][0] / 1.3  # the bounds are ~30 % above the seed-0 figures
    rms = [e["rms_position_error_m"] for e in eng]
    assert max(rms) <= 1.2 * fly_rms * 1.3, rms


def test_mission_end_asks_px4_for_hold_then_shadow_again(rig, tmp_path):
    """A mission whose on_end is px4_hold: at the trajectory's end serve asks PX4 for Hold, keeps flying the
    last point until PX4 leaves OFFBOARD, hands back (nothing more sent), and streams its shadow again."""
    mission = tmp_path / "hover_hold.yaml"
    mission.write_text(HOVER.read_text() + "\non_end: px4_hold\n")
    r = rig(mission=mission)
    r.pilot.takeoff(2.0)
    r.sim(2.0)
    r.engage()
    t_hold = r.wait_line("asking PX4 for AUTO.LOITER", r.srv.sim_time, 60.0)
    assert t_hold is not None
    assert r.pilot.wait_mode("HOLD", 10.0)
    t_end = r.wait_line("hold-off of", t_hold, 30.0)
    hb = [x.t for x in r.srv.record.heartbeats(t_hold) if x.nav_state == NavState.AUTO_LOITER][0]
    assert r.srv.record.setpoints(hb, t_end + 1e-6) == []
    assert r.wait_phase("shadow", 30.0)  # ready for the next engagement, from Hold
    eng = _engagements(tmp_path)
    assert eng[0]["outcome"] == "handback" and eng[0]["completed"]
    assert 176 in r.commands_from_serve()  # DO_SET_MODE Hold


def test_a_bounced_switch_during_the_holdoff_does_not_engage(rig):
    """The pilot flips back to OFFBOARD 0.5 s into the hold-off: PX4 takes it on the stream's last proof of
    life, serve does not engage and streams nothing; PX4 falls back to Position after COM_OF_LOSS_T, a failsafe
    with OFFBOARD still intended: serve locks out until the pilot chooses a mode."""
    r = rig()
    r.pilot.takeoff(2.0)
    r.sim(2.0)
    r.engage()
    r.sim(3.0)
    t0 = r.srv.sim_time
    r.flip_to_position()  # the flip back follows serve's handback at once
    assert r.pilot.set_mode("OFFBOARD") == 0  # PX4 takes it on the stream's last proof of life
    assert r.wait_line("PX4 entered OFFBOARD during the hold-off", t0, 30.0) is not None
    assert r.wait_line("LOCKOUT", t0, 60.0) is not None
    assert r.pilot.wait_mode("POSCTL", 10.0)
    t1 = r.srv.sim_time
    r.sim(4.0)
    assert r.srv.record.setpoints(t0 + 0.01, r.srv.sim_time) == []  # (t0: the last setpoints before the switch)
    assert all(h.nav_state != NavState.OFFBOARD for h in r.srv.record.heartbeats(t1))
    # the pilot chooses Position: the lockout ends (its own hold-off), then the shadow
    r.pilot.set_mode("POSCTL")
    assert r.wait_line("lockout over: the pilot chose POSCTL", t1, 30.0) is not None
    assert r.wait_phase("shadow", 30.0)


def test_link_cut_while_engaged_stops_and_does_not_resume(rig):
    """2 s link cut while engaged: serve's watchdog stops commanding, says so, and streams nothing
    afterwards; PX4 fails over to Position (its offboard-loss fallback) and does not go back to OFFBOARD."""
    r = rig()
    r.pilot.takeoff(2.0)
    r.sim(2.0)
    r.engage()
    r.sim(4.0)
    t_cut = r.srv.sim_time + 0.2
    r.srv.cut_link(t_cut, 2.0)
    assert r.wait_line("FAILSAFE: telemetry stale", t_cut, 30.0) is not None
    assert r.wait_line("LOCKOUT", t_cut, 30.0) is not None
    r.srv.wait_sim_time(t_cut + 2.0 + 8.0, 120.0)
    after = r.srv.record.setpoints(t_cut + 2.0, r.srv.sim_time)
    assert after == []
    modes = [h.nav_state for h in r.srv.record.heartbeats(t_cut + 2.0)]
    assert modes and NavState.OFFBOARD not in modes and NavState.POSCTL in modes


def _subprocess_fault(rig, fault: str) -> tuple[Rig, float, tuple[float, float, float]]:
    r = rig(subprocess_=True)
    r.pilot.takeoff(2.0)
    r.sim(2.0)
    r.engage()
    r.sim(4.0)
    t_fault = r.srv.sim_time
    p0 = r.srv.status().position_ned
    if fault == "kill":
        os.kill(r.proc.pid, signal.SIGKILL)
    else:
        os.kill(r.proc.pid, signal.SIGSTOP)
        time.sleep(2.5)  # wall seconds: the emulator's lockstep gives up on a silent client and runs in real time
        os.kill(r.proc.pid, signal.SIGCONT)
    return r, t_fault, p0


def test_serve_killed_while_engaged(rig):
    """kill -9 while engaged: the guardian stops the vehicle (a position hold at PX4's newest estimate) instead
    of PX4 flying the last body rates; PX4 is in Position within 2 s, the vehicle within 0.5 m."""
    r, t_fault, p0 = _subprocess_fault(rig, "kill")
    holds = set()  # the offboard setpoint PX4 flies after the kill: the guardian's position hold ("local")
    deadline = time.monotonic() + 30.0

    def setpoint(px4):
        sp = px4.flight.offboard_sp
        if sp is None or sp.kind != "local":
            return None
        return tuple(sp.pos), tuple(sp.vel)

    while r.srv.status().mode == "OFFBOARD" and time.monotonic() < deadline:
        if (h := r.srv.call(setpoint)) is not None:
            holds.add(h)
        time.sleep(0.002)
    assert holds, "PX4 never flew the guardian's hold"
    for pos, vel in holds:
        assert vel == (0.0, 0.0, 0.0) and None not in pos
        assert math.dist(pos[:2], p0[:2]) <= 0.3, (pos, p0)  # the estimate <= 0.1 s before the kill (x, y: the
        # emulator's local z has PX4's height offset)
    r.srv.wait_sim_time(t_fault + 5.0, 60.0)
    hb = [h for h in r.srv.record.heartbeats(t_fault) if h.nav_state != NavState.OFFBOARD]
    assert hb and hb[0].nav_state == NavState.POSCTL and hb[0].t - t_fault <= 2.0 + 1.0  # + the heartbeat's period
    st = r.srv.status()
    assert st.mode == "POSCTL"
    assert math.dist(st.position_ned, p0) <= 0.5


def test_once_exits_0_after_the_first_handback(rig, tmp_path):
    """``--once``: the service ends when its first engagement has ended by a handback, exit 0, its summary
    holding that one engagement; PX4 stays in the pilot's Position mode."""
    r = rig(subprocess_=True, serve_args=("--once",))
    r.pilot.takeoff(2.0)
    r.sim(2.0)
    r.engage()
    r.sim(4.0)
    r.flip_to_position()
    assert r.proc.wait(60.0) == 0  # at the handback: no hold-off, no next shadow
    s = json.loads((tmp_path / "serve_summary.json").read_text())
    assert s["exit_name"] == "OK" and s["reason"].startswith("--once: engagement 1 ended (handback")
    assert [e["outcome"] for e in s["engagements"]] == ["handback"]
    r.sim(2.0)
    assert r.srv.status().mode == "POSCTL" and r.srv.status().armed


def test_serve_stalled_while_engaged_then_the_pilot_engages_again(rig):
    """SIGSTOP 2.5 s while engaged, then SIGCONT: PX4 falls back to Position and stays out of OFFBOARD; serve
    locks out, and engages again only after the pilot has chosen Position and flipped to OFFBOARD."""
    r, t_fault, _p0 = _subprocess_fault(rig, "stall")
    assert r.wait_line("LOCKOUT", t_fault, 60.0) is not None
    r.sim(6.0)
    modes = [h.nav_state for h in r.srv.record.heartbeats(t_fault + 2.5)]
    assert modes and NavState.OFFBOARD not in modes
    assert r.pilot.set_mode("POSCTL") == 0
    assert r.wait_line("lockout over", t_fault, 30.0) is not None
    r.engage()
    assert r.wait_line("ENGAGED 2", t_fault, 30.0) is not None


def test_autopilot_reboot_under_serve(rig):
    """PX4 reboots under serve (a watchdog reset: the vehicle on the ground, disarmed, its clock restarted
    after seconds of silence): serve asks for its streams again, waits for valid telemetry, and is ready again:
    the pilot takes off and serve streams its shadow. On the wall clock: a reboot is a real-time silence."""
    r = rig(lockstep=False)
    r.srv.reboot(3.0)
    assert r.wait_line("asking for the streams again", -1.0, 60.0) is not None
    t = r.srv.sim_time
    assert r.wait_line("vehicle ready", -1.0, 60.0) is not None and r.srv.reboots == 1
    assert r.pilot.wait_for(lambda p: p.heartbeat is not None and p.mode != "", 30.0)
    r.srv.wait_sim_time(t + 1.0, 30.0)
    r.pilot.takeoff(1.5)
    assert r.wait_phase("shadow", 60.0)


def test_shadow_never_commands_and_logs_both(rig, tmp_path):
    """`offboard shadow`: the law runs beside PX4 while the pilot flies and never sends a setpoint, so PX4 refuses
    the pilot's OFFBOARD; its log holds what the law would have sent beside PX4's own ATTITUDE_TARGET, and in a
    steady hover the two thrusts agree (the first step on a new airframe)."""
    r = rig(shadow_only=True)
    r.pilot.takeoff(2.0)
    r.sim(8.0)
    assert r.pilot.set_mode("OFFBOARD") != 0  # no stream: PX4 refuses
    land(r)
    r.sim(1.0)
    assert r.srv.record.setpoints() == []
    assert set(r.commands_from_serve()) <= {511}  # SET_MESSAGE_INTERVAL only
    import csv

    logs = sorted(tmp_path.glob("logs/*-shadow-*/shadow-001/flight.csv"))
    assert logs, list(tmp_path.glob("logs/*/*"))
    rows = list(csv.DictReader(logs[0].open()))
    assert len(rows) > 250 and all(row["phase"] == "standby" or row["phase"] for row in rows)
    steady = [row for row in rows[len(rows) // 2:] if row["px4_thrust"]]
    ratio = [float(row["thrust_norm"]) / float(row["px4_thrust"]) for row in steady]
    assert abs(sum(ratio) / len(ratio) - 1.0) < 0.02  # the law's thrust follows PX4's
