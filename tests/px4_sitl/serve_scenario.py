"""One `offboard serve` scenario against a running PX4 (SITL booted by run.sh around this script, or the
emulator with a GCS link), flown by a simulated pilot, with the onboard link through a relay that records it.

    python tests/px4_sitl/serve_scenario.py SCENARIO --out DIR [--mission FILE] [--gcs URL] [--vehicle-port P]

Scenarios: ``engage3`` (three engagements and handbacks in one flight), ``kill`` (serve killed -9 while
engaged), ``stall`` (serve stopped 2.5 s while engaged, then continued; then the pilot engages again),
``linkcut`` (the link cut 2 s while engaged), ``mission_end`` (a mission whose on_end asks PX4 for Hold).
Every one takes off in Position mode with the pilot's sticks, and lands and disarms at the end.

It writes DIR/result.json: what the relay saw (mode changes, setpoints around each handback, the commands the
daemon sent, the truth around each switch), serve's events (stdout, stamped), its exit code and its
summary. tests/px4_sitl/test_serve.py asserts on it.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from plant_emulator.pilot import Pilot  # noqa: E402
from tests.px4_sitl.relay import Relay  # noqa: E402

OFFBOARD = (6, 0)
POSCTL = (3, 0)
HOLD = (4, 3)
R_EARTH = 6371000.0


class Serve:
    """`offboard serve` as a subprocess; its stdout lines stamped with time.monotonic()."""

    def __init__(self, mission: str, port: int, out: Path, extra: list[str]) -> None:
        exe = Path(sys.executable).parent / "offboard"
        cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "offboard"]
        self.cmd = [*cmd, "serve", mission, "--connect", f"udpin:127.0.0.1:{port}", "--log", str(out / "logs"),
                    "--summary", str(out / "serve_summary.json"), "--truth", "--quiet", *extra]
        self.lines: list[tuple[float, str]] = []
        self.proc = subprocess.Popen(self.cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     bufsize=1)
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line.rstrip("\n")))

    def wait_line(self, text: str, after: float = 0.0, timeout_s: float = 60.0) -> float | None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for t, line in list(self.lines):
                if t >= after and text in line:
                    return t
            if self.proc.poll() is not None and not any(text in ln for _, ln in self.lines):
                return None
            time.sleep(0.02)
        return None

    def phase(self) -> str:
        """serve's state from its last "phase ..." line ("" before one)."""
        for _t, line in reversed(list(self.lines)):
            if line.startswith("phase "):
                return line.split()[1].rstrip(":")
        return ""

    def wait_phase(self, name: str, timeout_s: float = 60.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.phase() == name:
                return True
            if self.proc.poll() is not None:
                return False
            time.sleep(0.02)
        return False

    def stop(self) -> int | None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._t.join(2)
        return self.proc.returncode


def ned(rec, origin) -> tuple[float, float, float]:
    lat, lon, alt = rec.truth[:3]
    lat0, lon0, alt0 = origin
    return (math.radians(lat - lat0) * R_EARTH, math.radians(lon - lon0) * R_EARTH * math.cos(math.radians(lat0)),
            -(alt - alt0))


def tilt_deg(q) -> float:
    w, x, y, z = q
    return math.degrees(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (x * x + y * y)))))


def _moves(pos: list[tuple[float, tuple[float, float, float]]], t_switch: float, before_s: float,
           after_s: float) -> tuple[float | None, float | None]:
    """The largest distance from the position at ``t_switch`` over the next ``after_s``, and over the
    ``before_s`` before it from the position at its start."""
    if not pos:
        return None, None
    p0 = min(pos, key=lambda r: abs(r[0] - t_switch))[1]
    after = [p for t, p in pos if t_switch <= t <= t_switch + after_s]
    before = [p for t, p in pos if t_switch - before_s <= t < t_switch]
    move = max((math.dist(p, p0) for p in after), default=None)
    move_before = max((math.dist(p, before[0]) for p in before), default=None) if before else None
    return move, move_before


def truth_around(relay: Relay, t_switch: float, before_s: float = 2.0, after_s: float = 2.0,
                 trace: bool = False) -> dict:
    """SIH's truth (through the relay) around a switch: the largest distance from the position at the switch
    over the next ``after_s``, and the largest tilt before and after it; the same distances for EKF2's
    estimate (LOCAL_POSITION_NED, what PX4's Position mode and the law both hold: the truth's moves also hold
    EKF2's own drift). ``trace``: the truth and the estimate at 10 Hz from 1 s before to ``after_s`` after."""
    snap = relay.snapshot()
    recs = [r for r in snap if r.name == "HIL_STATE_QUATERNION"]
    est = [(r.t, r.position) for r in snap if r.name == "LOCAL_POSITION_NED" and r.position is not None]
    if not recs:
        return {}
    origin = recs[0].truth[:3]
    after = [r for r in recs if t_switch <= r.t <= t_switch + after_s]
    before = [r for r in recs if t_switch - before_s <= r.t < t_switch]
    move, move_before = _moves([(r.t, ned(r, origin)) for r in recs], t_switch, before_s, after_s)
    est_move, est_move_before = _moves(est, t_switch, before_s, after_s)
    out = {"max_move_m": move, "max_move_before_m": move_before,
           "est_max_move_m": est_move, "est_max_move_before_m": est_move_before,
           "tilt_before_deg": max((tilt_deg(r.truth[3:]) for r in before), default=None),
           "tilt_after_deg": max((tilt_deg(r.truth[3:]) for r in after), default=None),
           "samples_after": len(after)}
    if trace:
        rows, next_t = [], t_switch - 1.0
        for r in recs:
            if r.t >= next_t and r.t <= t_switch + after_s:
                e = min(est, key=lambda x: abs(x[0] - r.t))[1] if est else None
                rows.append([round(r.t - t_switch, 3), *[round(c, 3) for c in ned(r, origin)],
                             round(tilt_deg(r.truth[3:]), 2), *([round(c, 3) for c in e] if e else [])])
                next_t = r.t + 0.1
        out["trace"] = {"columns": ["t_s", "north", "east", "down", "tilt_deg", "est_x", "est_y", "est_z"],
                        "rows": rows}
    return out


def thrust_step(relay: Relay, t_switch: float) -> dict:
    """PX4's own thrust just before the switch (ATTITUDE_TARGET) and the daemon's first setpoints after it."""
    recs = relay.snapshot()
    px4 = [r.thrust for r in recs if r.name == "ATTITUDE_TARGET" and t_switch - 0.5 <= r.t < t_switch]
    ours = [r.thrust for r in recs if r.name == "SET_ATTITUDE_TARGET" and t_switch <= r.t <= t_switch + 0.2]
    before = [r.thrust for r in recs if r.name == "SET_ATTITUDE_TARGET" and t_switch - 0.2 <= r.t < t_switch]
    return {"px4_thrust_before": px4[-1] if px4 else None, "shadow_thrust_before": before[-1] if before else None,
            "first_thrust_after": ours[0] if ours else None,
            "max_thrust_after_0_2s": max(ours) if ours else None, "min_thrust_after_0_2s": min(ours) if ours else None}


def mode_msgs(relay: Relay) -> list[dict]:
    out, last = [], None
    for r in relay.snapshot():
        if r.direction == "vehicle" and r.mode is not None and not r.dropped and (r.mode, r.intended) != last:
            last = (r.mode, r.intended)
            out.append({"t": r.t, "msg": r.name, "mode": r.mode, "intended": r.intended, "status": r.system_status})
    return out


def engage(pilot: Pilot, serve: Serve, after: float) -> float:
    """Wait for serve's shadow stream, then the pilot flips to OFFBOARD; returns the switch time."""
    if not serve.wait_phase("shadow", 60.0):
        raise RuntimeError(f"serve never streamed its shadow (its state: {serve.phase()!r})")
    time.sleep(1.0)
    t = time.monotonic()
    res = pilot.set_mode("OFFBOARD")
    if res != 0 or not pilot.wait_mode("OFFBOARD", 5.0):
        raise RuntimeError(f"PX4 refused OFFBOARD (MAV_RESULT {res})")
    return t


def handback(pilot: Pilot, relay: Relay, serve: Serve) -> dict:
    t = time.monotonic()
    res = pilot.set_mode("POSCTL")
    pilot.wait_mode("POSCTL", 5.0)
    deadline = time.monotonic() + 2.0  # the pilot's GCS link may show it before the relay has the onboard one
    while (t_msg := relay.first_mode_change(t, OFFBOARD)) is None and time.monotonic() < deadline:
        time.sleep(0.01)
    t_over = serve.wait_line("hold-off of", t, 15.0)
    out = {"t_pilot": t, "result": res, "t_mode_msg": t_msg, "t_holdoff_over": t_over}
    if t_msg is not None and t_over is not None:
        out["setpoints_first_2ms"] = relay.setpoints_between(t_msg, t_msg + 0.002)
        out["setpoints_after"] = relay.setpoints_between(t_msg + 0.002, t_over)
        out["holdoff_s"] = t_over - t_msg
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("scenario", choices=("engage3", "kill", "stall", "linkcut", "mission_end"))
    ap.add_argument("--out", required=True)
    ap.add_argument("--mission", default=str(ROOT / "missions" / "hover.yaml"))
    ap.add_argument("--gcs", default="udpin:127.0.0.1:14550")
    ap.add_argument("--vehicle-port", type=int, default=14540)
    ap.add_argument("--serve-arg", action="append", default=[])
    ap.add_argument("--engaged-s", type=float, default=16.0, help="time per engagement (join + hover + hold)")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result: dict = {"scenario": args.scenario, "mission": args.mission, "engagements": [], "errors": []}
    relay = Relay(vehicle_port=args.vehicle_port, daemon_port=0).start()
    # the daemon's port: bound by serve (udpin); pick one free
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    dport = s.getsockname()[1]
    s.close()
    relay.daemon_addr = ("127.0.0.1", dport)
    serve = Serve(args.mission, dport, out, args.serve_arg)
    pilot = Pilot(args.gcs)
    rc = None
    try:
        pilot.start(60.0)
        serve.wait_line(" built for ", 0.0, 90.0)
        pilot.takeoff(2.0)
        time.sleep(4.0)
        t0 = time.monotonic()
        sc = args.scenario
        if sc == "engage3":
            for k in range(3):
                ts = engage(pilot, serve, t0)
                time.sleep(args.engaged_s)
                hb = handback(pilot, relay, serve)
                result["engagements"].append({"k": k + 1, "t_switch": ts, **hb, "truth": truth_around(relay, ts),
                                              "thrust": thrust_step(relay, ts)})
                t0 = time.monotonic()
        elif sc in ("kill", "stall", "linkcut"):
            ts = engage(pilot, serve, t0)
            time.sleep(6.0)
            t_fault = time.monotonic()
            if sc == "kill":
                serve.proc.kill()
            elif sc == "stall":
                serve.proc.send_signal(signal.SIGSTOP)
                time.sleep(2.5)
                serve.proc.send_signal(signal.SIGCONT)
            else:
                relay.cut(2.0)
                time.sleep(2.0)
            t_after = time.monotonic()
            time.sleep(10.0)  # does PX4 go back to OFFBOARD by itself? does serve stream again?
            t_msg = relay.first_mode_change(t_fault, OFFBOARD)
            back = [m for m in mode_msgs(relay) if t_msg is not None and m["t"] > t_msg and m["mode"] == OFFBOARD]
            rec = {"t_switch": ts, "t_fault": t_fault, "t_after_fault": t_after, "t_px4_left_offboard": t_msg,
                   "px4_back_to_offboard": [m["t"] for m in back],
                   "setpoints_after_fault_end": relay.setpoints_between(t_after + 0.5, time.monotonic()),
                   "truth": truth_around(relay, t_fault, after_s=5.0, trace=True), "thrust": thrust_step(relay, ts)}
            if sc == "stall":  # the pilot engages again: Position first (the intention changes), then OFFBOARD
                pilot.set_mode("POSCTL")
                pilot.wait_mode("POSCTL", 5.0)
                t_re = time.monotonic()
                try:
                    rec["re_engaged_at"] = engage(pilot, serve, t_re)
                    time.sleep(6.0)
                    rec["re_handback"] = handback(pilot, relay, serve)
                except RuntimeError as e:
                    rec["re_engage_error"] = str(e)
            result["engagements"].append(rec)
        elif sc == "mission_end":
            ts = engage(pilot, serve, t0)
            t_end = serve.wait_line("done: asking PX4", ts, 60.0)
            t_hold = time.monotonic() if pilot.wait_mode("HOLD", 40.0) else None
            t_msg = relay.first_mode_change(ts + 1.0, OFFBOARD)
            t_over = serve.wait_line("hold-off of", ts, 20.0)
            rec = {"t_switch": ts, "t_mission_done_line": t_end, "t_pilot_saw_hold": t_hold, "t_mode_msg": t_msg,
                   "t_holdoff_over": t_over, "truth": truth_around(relay, ts), "thrust": thrust_step(relay, ts)}
            if t_msg is not None and t_over is not None:
                rec["setpoints_after"] = relay.setpoints_between(t_msg + 0.002, t_over)
            result["engagements"].append(rec)
            pilot.set_mode("POSCTL")
            pilot.wait_mode("POSCTL", 5.0)
        pilot.sticks()
        if not pilot.land(timeout_s=60.0):
            result["errors"].append("did not land")
        pilot.wait_for(lambda p: not p.armed, 20.0)
    except Exception as e:  # noqa: BLE001 - record and tear down
        result["errors"].append(f"{type(e).__name__}: {e}")
    finally:
        rc = serve.stop()
        result["serve_rc"] = rc
        result["pilot_max_stick_gap_s"] = pilot.max_stick_gap_s
        pilot.stop()
        relay.stop()
    result["modes"] = mode_msgs(relay)
    result["commands_from_serve"] = relay.commands()
    result["velocity_holds"] = relay.velocity_holds()
    result["serve_lines"] = [(t, line) for t, line in serve.lines]
    summ = out / "serve_summary.json"
    result["serve_summary"] = json.loads(summ.read_text()) if summ.is_file() else None
    (out / "result.json").write_text(json.dumps(result, indent=1, default=str) + "\n")
    return 0 if not result["errors"] else 1


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
