"""Fly `missions/hover.yaml`'s flight plan with PX4's own position controller, for comparison with the daemon.

    python bench/px4_position_hover.py URL OUT.csv[.gz] [--rate 50] [--hover-s 10] [--wait-s 120] [--quiet]

URL is a pymavlink connection string (PX4 SITL's onboard link: ``udpin:0.0.0.0:14540``). The flight plan is
the daemon's for the hover mission (``flight`` block of missions/hover.yaml): a C^4 climb of 1 m in 4 s from the
arming point (``offboard.control.trajectory.smooth_move``), 1 s of settling, ``--hover-s`` s holding the point,
then PX4's own landing (MAV_CMD_NAV_LAND). The setpoints are SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED,
position + velocity + acceleration, yaw held at the arming yaw, yaw rate ignored) streamed at ``--rate`` on the
wall clock, so PX4's mc_pos_control (MPC_* gains, MPC_TILTMAX_AIR), mc_att_control and mc_rate_control fly it.

Recorded: every LOCAL_POSITION_NED (``msg=LPN``: position, velocity and the reference in force) and every
ATTITUDE_QUATERNION (``msg=AQ``: quaternion), with the phase. At the end the figures the daemon's summary gives
for the same flight are printed as JSON, over the same window (the hover after its first 0.5 s):
``rms_position_error_m`` / ``max_position_error_m`` (3-D, estimate against the reference) and
``max_tilt_deg_after_takeoff`` (the estimate's tilt), plus the delivered stream rates.

Exit codes: 0 flown, 1 PX4 refused a command (OFFBOARD, arming) or the link failed, 3 no vehicle.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymavlink import mavutil  # noqa: E402

from bench.px4_rate_steps import AQ, LPN, Recorder, record  # noqa: E402
from offboard.control.trajectory import smooth_move  # noqa: E402

M = mavutil.mavlink
COLUMNS = ["msg", "rx", "t", "phase", "x", "y", "z", "vx", "vy", "vz", "ref_x", "ref_y", "ref_z", "qw", "qx", "qy",
           "qz"]
# SET_POSITION_TARGET_LOCAL_NED type_mask: position, velocity and acceleration used; yaw used, yaw rate ignored
TYPE_MASK_PVA_YAW = M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
CLIMB_M, CLIMB_S, SETTLE_S, SKIP_S = 1.0, 4.0, 1.0, 0.5  # missions/hover.yaml's flight block; the summary's skip


class PositionRecorder(Recorder):
    """The rate-step recorder's link, streaming a position reference instead of rates + thrust."""

    def __init__(self, url: str, rate_hz: float, quiet: bool = False) -> None:
        super().__init__(url, rate_hz, quiet)
        self.ref_fn = None  # (wall s) -> (p, v, a) NED, set by fly_hover before the stream starts
        self.ref_now: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.yaw = 0.0

    def _send_setpoint(self, now: float, time_boot_ms: int) -> None:
        p, v, a = self.ref_now = self.ref_fn(now)
        self.conn.mav.set_position_target_local_ned_send(
            time_boot_ms, self.target[0], self.target[1], M.MAV_FRAME_LOCAL_NED, TYPE_MASK_PVA_YAW,
            *(float(c) for c in p), *(float(c) for c in v), *(float(c) for c in a), self.yaw, 0.0)

    def _handle(self, msg: Any, rx: float) -> None:
        ty = msg.get_type()
        if ty in ("HEARTBEAT", "COMMAND_ACK", "STATUSTEXT", "BAD_DATA"):
            super()._handle(msg, rx)
            return
        self.last[ty] = msg
        if not self.recording:
            return
        ref = ["", "", ""] if self.ref_now is None else [f"{c:.4f}" for c in self.ref_now[0]]
        if ty == LPN:
            self.rows.append(["LPN", f"{rx:.3f}", f"{msg.time_boot_ms / 1e3:.3f}", self.phase,
                              *(f"{getattr(msg, k):.4f}" for k in ("x", "y", "z", "vx", "vy", "vz")), *ref,
                              "", "", "", ""])
        elif ty == AQ:
            self.rows.append(["AQ", f"{rx:.3f}", f"{msg.time_boot_ms / 1e3:.3f}", self.phase, *[""] * 9,
                              *(f"{getattr(msg, k):.5f}" for k in ("q1", "q2", "q3", "q4"))])

    def fly_hover(self, hover_s: float) -> None:
        lpn, aq = self.last[LPN], self.last[AQ]
        home = np.array([lpn.x, lpn.y, lpn.z], dtype=float)
        qw, qx, qy, qz = aq.q1, aq.q2, aq.q3, aq.q4
        self.yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        top = home + np.array([0.0, 0.0, -CLIMB_M])
        climb = smooth_move(home, top, CLIMB_S)
        t_climb: list[float] = []

        def ref(now: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            if not t_climb:
                return home, np.zeros(3), np.zeros(3)
            if now - t_climb[0] >= CLIMB_S:
                return top, np.zeros(3), np.zeros(3)
            r = climb.sample(now - t_climb[0])
            return r.position, r.velocity, r.acceleration

        self.rows.clear()
        self.t_ref = time.monotonic()
        self.recording = True
        self.ref_fn = ref
        self.streaming = True
        self.next_sp = time.monotonic()
        self.phase = "prestream"
        self.pump(time.monotonic() + 1.5)
        self.offboard_and_arm()
        self.say("climbing")
        t_climb.append(time.monotonic())
        self.phase = "takeoff"
        self.pump(t_climb[0] + CLIMB_S + SETTLE_S)
        self.phase = "mission"
        self.pump(time.monotonic() + hover_s)
        self.check_offboard()
        self.land()


def figures(rows: list[list[str]]) -> dict[str, Any]:
    """The daemon's summary figures for the recorded hover (see the module docstring)."""
    col = {k: i for i, k in enumerate(COLUMNS)}
    lp = [r for r in rows if r[0] == "LPN" and r[col["phase"]] == "mission" and r[col["ref_x"]]]
    aq = [r for r in rows if r[0] == "AQ" and r[col["phase"]] == "mission"]
    out: dict[str, Any] = {}
    if lp:
        t0 = float(lp[0][col["rx"]])
        e = np.array([[float(r[col[k]]) - float(r[col["ref_" + k]]) for k in "xyz"] for r in lp
                      if float(r[col["rx"]]) - t0 >= SKIP_S])
        n = np.linalg.norm(e, axis=1)
        out["rms_position_error_m"] = float(np.sqrt(np.mean(n * n)))
        out["max_position_error_m"] = float(n.max())
        out["rms_position_error_per_axis_m"] = np.sqrt(np.mean(e * e, axis=0)).round(4).tolist()
    if aq:
        q = np.array([[float(r[col[k]]) for k in ("qx", "qy")] for r in aq])
        cos_tilt = np.clip(1.0 - 2.0 * (q[:, 0] ** 2 + q[:, 1] ** 2), -1.0, 1.0)
        tilt = np.degrees(np.arccos(cos_tilt))
        out["max_tilt_deg_after_takeoff"] = float(tilt.max())
        out["mean_tilt_deg"] = float(tilt.mean())
    for name, rs in (("LOCAL_POSITION_NED", lp), ("ATTITUDE_QUATERNION", aq)):
        if len(rs) > 1:
            ts = [float(r[col["t"]]) for r in rs]
            out.setdefault("stream_rates_hz", {})[name] = round((len(ts) - 1) / (ts[-1] - ts[0]), 1)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("url", help="pymavlink connection string, e.g. udpin:0.0.0.0:14540")
    ap.add_argument("out", type=Path, help="CSV to write (gzipped if it ends in .gz)")
    ap.add_argument("--rate", type=float, default=50.0, help="setpoint rate, Hz (default 50)")
    ap.add_argument("--hover-s", type=float, default=10.0, help="hover after the climb and settling, s (default 10)")
    ap.add_argument("--wait-s", type=float, default=120.0, help="wait for the autopilot, s (default 120)")
    ap.add_argument("--quiet", action="store_true", help="no progress on stderr")
    args = ap.parse_args(argv)

    rec = PositionRecorder(args.url, args.rate, quiet=args.quiet)
    code = record(rec, "px4_position_hover", args.out,
                  lambda: rec.connect(args.wait_s, need=(AQ, LPN), stream_hz=250.0),
                  lambda: rec.fly_hover(args.hover_s), 40.0, COLUMNS)
    if code != 3:  # something was flown (or tried): its figures
        print(json.dumps(figures(rec.rows), indent=2))
    return code


if __name__ == "__main__":
    sys.exit(main())
