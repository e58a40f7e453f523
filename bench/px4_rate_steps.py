"""Record PX4's body-rate step responses in rate + thrust offboard, for the emulator's fidelity tests.

    python bench/px4_rate_steps.py URL OUT.csv[.gz] [--rate 250] [--hover-s 10] [--wait-s 60] [--quiet]

URL is a pymavlink connection string (PX4 SITL's onboard link: ``udpin:0.0.0.0:14540``). The protocol:

1. wait for the autopilot's HEARTBEAT and its first ATTITUDE_QUATERNION (``--wait-s``: a booting PX4 sends
   attitude only once its estimator runs), ask for ATTITUDE_QUATERNION and LOCAL_POSITION_NED at ``--rate``
   with MAV_CMD_SET_MESSAGE_INTERVAL;
2. stream SET_ATTITUDE_TARGET (type_mask 128: body rates + thrust) at ``--rate`` on the wall clock, from
   here to the end: 2 s of zero rates and zero thrust, then DO_SET_MODE OFFBOARD (param1 1, param2 6),
   then arm (retried while PX4 refuses, up to 30 s);
3. climb at thrust 0.62 for 1.5 s, hover at 0.5 for 1.5 s;
4. per axis: roll and pitch +1 rad/s for 0.25 s, -1 rad/s for 0.25 s, 0 for 1 s; yaw +1 rad/s for 0.5 s,
   0 for 1 s (thrust 0.5 throughout);
5. ``--hover-s`` seconds of zero rates at thrust 0.5 (phase ``hover_noise``: the rate noise in hover);
6. Hold (DO_SET_MODE param2 4 AUTO, param3 3 LOITER), then MAV_CMD_NAV_LAND; recording stops 1 s later,
   and the script waits (without recording) for PX4 to land and disarm.

Every ATTITUDE_QUATERNION becomes a row ``msg=ATTITUDE_QUATERNION``: ``rx`` (receive time, wall s since the
recording started), ``t`` (time_boot_ms / 1e3), ``phase``, the setpoint last sent (``sp_p, sp_q, sp_r``
rad/s, ``sp_thrust`` 0..1; a phase's setpoint is sent the moment it starts, so a row labelled with it was
received after it left), the measured rates ``p, q, r`` (rad/s FRD, 4 decimals) and the attitude ``qw, qx,
qy, qz``. Every LOCAL_POSITION_NED becomes a row ``msg=LOCAL_POSITION_NED`` with ``rx``, ``t`` and ``phase``
only, so that the delivered rate of each stream can be computed. A name ending in ``.gz`` is gzipped. At the
end the figures of ``tests/plant_emulator/fidelity.py`` (times to 63 % / 90 %, peaks, hover noise, delivered
rates) are printed.

Exit codes: 0 recorded, 1 PX4 refused a command (OFFBOARD, arming) or the link failed, 3 no vehicle.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import io
import json
import math
import os
import select
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

M = mavutil.mavlink
AQ = "ATTITUDE_QUATERNION"
LPN = "LOCAL_POSITION_NED"
MSG_IDS = {AQ: M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, LPN: M.MAVLINK_MSG_ID_LOCAL_POSITION_NED}
COLUMNS = ["msg", "rx", "t", "phase", "sp_p", "sp_q", "sp_r", "sp_thrust", "p", "q", "r", "qw", "qx", "qy", "qz"]
RATES_ONLY = 128  # ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE: body rates + thrust
PX4_MAIN_OFFBOARD = 6


class RecorderError(RuntimeError):
    """PX4 refused a command or the link went quiet."""


class Recorder:
    """One MAVLink link: receives and records telemetry, streams the current setpoint at a fixed rate and
    sends a heartbeat every second while any of its ``run_*`` methods runs."""

    def __init__(self, url: str, rate_hz: float, quiet: bool = False) -> None:
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=M.MAV_COMP_ID_ONBOARD_COMPUTER)
        self.rate_hz = rate_hz
        self.period = 1.0 / rate_hz
        self.quiet = quiet
        self.target = (1, 1)
        self.rows: list[list[str]] = []
        self.recording = False
        self.phase = "connect"
        self.sp = (0.0, 0.0, 0.0, 0.0)  # p, q, r, thrust
        self.streaming = False
        self.t_ref = time.monotonic()
        self.next_sp = 0.0
        self.next_hb = 0.0
        self.last: dict[str, Any] = {}
        self.acks: list[Any] = []
        self.statustexts: list[str] = []
        self.sent_setpoints = 0

    # -- plumbing -------------------------------------------------------------------------------------------
    def say(self, text: str) -> None:
        if not self.quiet:
            print(f"[{time.monotonic() - self.t_ref:7.2f}s] {text}", file=sys.stderr, flush=True)

    def _fd(self) -> int | None:
        fd = getattr(self.conn, "fd", None)
        if fd is None:
            port = getattr(self.conn, "port", None)
            fd = port.fileno() if port is not None and hasattr(port, "fileno") else None
        return fd

    def _send_due(self, now: float) -> None:
        if now >= self.next_hb:
            self.conn.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                         M.MAV_STATE_ACTIVE)
            self.next_hb = now + 1.0
        if self.streaming and now >= self.next_sp:
            self._send_setpoint(now, int(self.last[AQ].time_boot_ms) if AQ in self.last else 0)
            self.sent_setpoints += 1
            # a fixed schedule; after a stall (a busy machine) restart it rather than sending a burst
            self.next_sp = self.next_sp + self.period if now - self.next_sp < self.period else now + self.period

    def _send_setpoint(self, now: float, time_boot_ms: int) -> None:
        """The setpoint in force: SET_ATTITUDE_TARGET with body rates + thrust (a subclass may send another)."""
        p, q, r, thrust = self.sp
        self.conn.mav.set_attitude_target_send(time_boot_ms, self.target[0], self.target[1], RATES_ONLY,
                                               [1.0, 0.0, 0.0, 0.0], p, q, r, thrust)

    def _handle(self, msg: Any, rx: float) -> None:
        ty = msg.get_type()
        if ty == "BAD_DATA":
            return
        if ty == "HEARTBEAT":
            if msg.get_srcComponent() != M.MAV_COMP_ID_AUTOPILOT1 or msg.type == M.MAV_TYPE_GCS:
                return
            self.target = (msg.get_srcSystem(), msg.get_srcComponent())
        elif ty == "COMMAND_ACK":
            self.acks.append(msg)
        elif ty == "STATUSTEXT":
            text = str(msg.text).rstrip("\x00")
            self.statustexts.append(text)
            self.say(f"PX4: {text}")
        self.last[ty] = msg
        if not self.recording:
            return
        if ty == AQ:
            p, q, r, thrust = self.sp
            self.rows.append([AQ, f"{rx:.3f}", f"{msg.time_boot_ms / 1e3:.3f}", self.phase,
                              f"{p:g}", f"{q:g}", f"{r:g}", f"{thrust:g}",
                              f"{msg.rollspeed:.4f}", f"{msg.pitchspeed:.4f}", f"{msg.yawspeed:.4f}",
                              f"{msg.q1:.4f}", f"{msg.q2:.4f}", f"{msg.q3:.4f}", f"{msg.q4:.4f}"])
        elif ty == LPN:
            self.rows.append([LPN, f"{rx:.3f}", f"{msg.time_boot_ms / 1e3:.3f}", self.phase] + [""] * 11)

    def pump(self, until: float) -> None:
        """Handle the link until the monotonic time ``until``."""
        fd = self._fd()
        while True:
            now = time.monotonic()
            self._send_due(now)
            if now >= until:
                return
            wake = min(until, self.next_hb, self.next_sp if self.streaming else until)
            if fd is not None:
                select.select([fd], [], [], max(0.0, wake - now))
            while True:
                msg = self.conn.recv_msg()
                if msg is None:
                    break
                self._handle(msg, time.monotonic() - self.t_ref)
            if fd is None:
                time.sleep(0.0005)

    def pump_until(self, pred: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() >= deadline:
                return False
            self.pump(min(deadline, time.monotonic() + 0.01))
        return True

    def command(self, cmd: int, *params: float, timeout: float = 0.5, retries: int = 3) -> int | None:
        """COMMAND_LONG, retried on a missing COMMAND_ACK; returns the result (None: never acknowledged)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        for attempt in range(retries + 1):
            mark = len(self.acks)
            self.conn.mav.command_long_send(self.target[0], self.target[1], cmd, attempt, *p)
            ok = self.pump_until(lambda m=mark: any(a.command == cmd for a in self.acks[m:]), timeout)
            if ok:
                ack = next(a for a in self.acks[mark:] if a.command == cmd)
                if ack.result != M.MAV_RESULT_IN_PROGRESS:
                    return int(ack.result)
        return None

    # -- the protocol ---------------------------------------------------------------------------------------
    def connect(self, wait_s: float, need: tuple[str, ...] = (AQ,), stream_hz: float | None = None) -> None:
        """Wait for the autopilot's HEARTBEAT and the messages ``need``, then ask for ATTITUDE_QUATERNION and
        LOCAL_POSITION_NED at ``stream_hz`` (default: the setpoint rate)."""
        hz = self.rate_hz if stream_hz is None else stream_hz
        names = ("HEARTBEAT", *need)
        what = ", ".join(names[:-1]) + " and " + names[-1]
        self.say(f"waiting up to {wait_s:g} s for the autopilot's {what}")
        if not self.pump_until(lambda: "HEARTBEAT" in self.last and all(m in self.last for m in need), wait_s):
            raise TimeoutError(f"no {what} from the autopilot")
        self.say(f"autopilot {self.target[0]}/{self.target[1]}")
        for name, msgid in MSG_IDS.items():
            res = self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, 1e6 / hz)
            self.say(f"SET_MESSAGE_INTERVAL {name} {hz:g} Hz -> {result_name(res)}")
            if res != M.MAV_RESULT_ACCEPTED:
                raise RecorderError(f"SET_MESSAGE_INTERVAL {name} refused: {result_name(res)}")

    def hold_phase(self, phase: str, duration: float, sp: tuple[float, float, float, float]) -> None:
        """Send sp at once (so that rows labelled with it were received after it left), then keep streaming it."""
        self.phase, self.sp = phase, sp
        if self.streaming:
            self.next_sp = time.monotonic()
        self.pump(time.monotonic() + duration)

    def fly(self, hover_s: float) -> None:
        self.rows.clear()
        self.t_ref = time.monotonic()
        self.recording = True
        self.streaming = True
        self.next_sp = time.monotonic()
        self.hold_phase("prestream", 2.0, (0.0, 0.0, 0.0, 0.0))
        self.offboard_and_arm()
        self.hold_phase("climb", 1.5, (0.0, 0.0, 0.0, 0.62))
        self.hold_phase("hover", 1.5, (0.0, 0.0, 0.0, 0.5))
        self.check_offboard()
        for axis, i in (("roll", 0), ("pitch", 1)):
            for suffix, value, duration in (("+", 1.0, 0.25), ("-", -1.0, 0.25), ("0", 0.0, 1.0)):
                rates = [0.0, 0.0, 0.0]
                rates[i] = value
                self.hold_phase(axis + suffix, duration, (rates[0], rates[1], rates[2], 0.5))
        self.hold_phase("yaw+", 0.5, (0.0, 0.0, 1.0, 0.5))
        self.hold_phase("yaw0", 1.0, (0.0, 0.0, 0.0, 0.5))
        if hover_s > 0:
            self.hold_phase("hover_noise", hover_s, (0.0, 0.0, 0.0, 0.5))
        self.phase = "hold"
        res = self.command(M.MAV_CMD_DO_SET_MODE, 1, 4, 3)
        self.say(f"DO_SET_MODE Hold -> {result_name(res)}")
        self.land()

    def offboard_and_arm(self) -> None:
        """DO_SET_MODE OFFBOARD (phase ``offboard``), then arm (phase ``arm``), retried while PX4 refuses, for
        up to 30 s. The setpoint stream must already run (PX4 needs it before it accepts OFFBOARD)."""
        self.phase = "offboard"
        res = self.command(M.MAV_CMD_DO_SET_MODE, 1, PX4_MAIN_OFFBOARD)
        self.say(f"DO_SET_MODE OFFBOARD -> {result_name(res)}")
        if res != M.MAV_RESULT_ACCEPTED:
            raise RecorderError(f"OFFBOARD refused: {result_name(res)}")
        self.phase = "arm"
        deadline = time.monotonic() + 30.0
        while True:
            res = self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            if res == M.MAV_RESULT_ACCEPTED:
                break
            if time.monotonic() > deadline:
                raise RecorderError(f"arming refused for 30 s: {result_name(res)}")
            self.say(f"arm -> {result_name(res)}; retrying")
            self.pump(time.monotonic() + 0.5)
        self.say("armed")

    def check_offboard(self) -> None:
        """Raise if the last HEARTBEAT says PX4 has left OFFBOARD."""
        hb = self.last.get("HEARTBEAT")
        if hb is not None and ((hb.custom_mode >> 16) & 0xFF) != PX4_MAIN_OFFBOARD:
            raise RecorderError(f"PX4 left OFFBOARD (custom_mode {hb.custom_mode:#x})")

    def land(self) -> None:
        """Stop streaming, MAV_CMD_NAV_LAND (phase ``land``), record 1 s more, stop recording."""
        self.streaming = False
        self.phase = "land"
        res = self.command(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        self.say(f"NAV_LAND -> {result_name(res)}")
        self.pump(time.monotonic() + 1.0)
        self.recording = False

    def wait_disarmed(self, timeout: float) -> bool:
        def disarmed() -> bool:
            hb = self.last.get("HEARTBEAT")
            return hb is not None and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        ok = self.pump_until(disarmed, timeout)
        self.say("landed and disarmed" if ok else f"still armed after {timeout:g} s")
        return ok


def result_name(res: int | None) -> str:
    if res is None:
        return "no COMMAND_ACK"
    entry = M.enums["MAV_RESULT"].get(res)
    return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(res)


def write_rows(path: Path, rows: list[list[str]], columns: list[str] = COLUMNS) -> None:
    """A CSV of ``columns`` and ``rows``, gzipped (reproducibly: no time stamp) if the name ends in .gz."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    w.writerows(rows)
    data = buf.getvalue().encode()
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".gz":
        path.write_bytes(gzip.compress(data, compresslevel=9, mtime=0))
    else:
        path.write_bytes(data)


def record(rec: Recorder, prog: str, out: Path, connect: Callable[[], None], fly: Callable[[], None],
           disarm_timeout_s: float, columns: list[str] = COLUMNS) -> int:
    """Connect, fly, wait for the disarm and write the rows whatever happened; progress and errors on
    stderr under ``prog``. Returns the exit code: 0 flown, 1 PX4 refused a command or the link failed,
    3 no vehicle."""
    try:
        connect()
    except TimeoutError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 3
    except RecorderError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 1
    code = 0
    try:
        fly()
        rec.wait_disarmed(disarm_timeout_s)
    except (RecorderError, OSError) as e:
        print(f"{prog}: {e}", file=sys.stderr)
        code = 1
    finally:
        rec.streaming = False
        write_rows(out, rec.rows, columns)
        print(f"{prog}: {len(rec.rows)} rows, {rec.sent_setpoints} setpoints -> {out}", file=sys.stderr)
    return code


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("url", help="pymavlink connection string, e.g. udpin:0.0.0.0:14540")
    ap.add_argument("out", type=Path, help="CSV to write (gzipped if it ends in .gz)")
    ap.add_argument("--rate", type=float, default=250.0, help="telemetry and setpoint rate, Hz (default 250)")
    ap.add_argument("--hover-s", type=float, default=10.0, help="zero-rate hover after the steps, s (default 10)")
    ap.add_argument("--wait-s", type=float, default=60.0, help="wait for the autopilot, s (default 60)")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    args = ap.parse_args(argv)

    rec = Recorder(args.url, args.rate, quiet=args.quiet)
    code = record(rec, "px4_rate_steps", args.out, lambda: rec.connect(args.wait_s), lambda: rec.fly(args.hover_s),
                  30.0)
    if code == 0:
        sys.path.insert(0, str(ROOT))
        from tests.plant_emulator.fidelity import load_rows, step_metrics

        print(json.dumps(step_metrics(load_rows(args.out)), indent=2))
    return code


if __name__ == "__main__":
    sys.exit(main())
