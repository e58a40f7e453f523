"""A payload step on PX4 SITL SIH: the airframe's mass goes from 1.0 to 1.3 kg mid-hover, by PARAM_SET SIH_MASS on
PX4's GCS link (SIH reads its parameters again when one changes, so the step applies at once).

    bash run.sh --px4 OUT --wait-ready -- python tests/px4_sitl/payload_step.py CONTROLLER --out DIR
        [--mass 1.3] [--hover-s 25] [--step-after-s 10]

CONTROLLER is ``l1`` or ``backstepping`` (``offboard fly`` on missions/hover.yaml's flight plan with a longer
hover, ``--controller`` set; the nonadaptive law is the paper's backstepping law told the nominal airframe)
or ``px4`` (PX4's own position controller on the same flight plan, ``bench/px4_position_hover.py``). The
script is the ground station: it watches PX4 on the GCS link, and ``--step-after-s`` after the flight plan's
climb and settle second (5 s after PX4 reports armed) it sends the PARAM_SET, again until PX4 echoes the new
value. Nothing of the controller knows of the step.

It writes DIR/result.json: the controller's exit code, the step's time on PX4's clock (the newest
LOCAL_POSITION_NED's time_boot_ms when the PARAM_SET went out, and when PX4 echoed it), the error against the
reference around the step, from the controller's own record (``error_series``), and the figures of
:func:`step_figures`. tests/px4_sitl/test_payload_step.py asserts on them and bench/plot_payload_step.py draws
them.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import math
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[2]
URL = "udpin:0.0.0.0:14540"  # PX4 SITL's onboard link
GCS = "udpin:127.0.0.1:14550"  # PX4 SITL's GCS link (PX4 sends there, listens on 18570)
CONTROLLERS = ("l1", "backstepping", "px4")
CLIMB_S = 4.0  # missions/hover.yaml's take-off leg, and bench/px4_position_hover.py's
SETTLE_S = 1.0
PRE_S, POST_S, RECOVER_S = 5.0, 8.0, 3.0  # the windows of step_figures


def hover_mission(out: Path, hover_s: float) -> Path:
    """missions/hover.yaml with its hover ``hover_s`` long (its gains, observer and flight plan unchanged)."""
    data = yaml.safe_load((ROOT / "missions" / "hover.yaml").read_text())
    data["name"] = "hover_payload_step"
    data["description"] = f"missions/hover.yaml with a {hover_s:g} s hover, for the payload step"
    data["trajectory"]["duration_s"] = float(hover_s)
    p = out / "mission.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def controller_cmd(controller: str, out: Path, hover_s: float) -> list[str]:
    if controller == "px4":
        return [sys.executable, str(ROOT / "bench" / "px4_position_hover.py"), URL, str(out / "px4.csv.gz"),
                "--hover-s", f"{hover_s:g}", "--quiet"]
    exe = Path(sys.executable).parent / "offboard"
    cmd = [str(exe)] if exe.is_file() else [sys.executable, "-m", "offboard"]
    return [*cmd, "fly", str(hover_mission(out, hover_s)), "--vehicle", "px4_sih_quadx", "--connect", URL,
            "--controller", controller, "--truth", "--log", str(out / "logs"), "--summary",
            str(out / "summary.json"), "--quiet"]


class Ground:
    """The GCS link: PX4's estimate at 20 Hz (SET_MESSAGE_INTERVAL) and the PARAM_SET of the step."""

    def __init__(self, url: str) -> None:
        from pymavlink import mavutil

        self.m = mavutil.mavlink
        self.conn = mavutil.mavlink_connection(url, source_system=255, source_component=190, dialect="common")
        self.lpn: Any = None
        self.armed = False
        self.param_echo: list[tuple[float, float]] = []  # (time_boot_s at receipt, value)
        self.trace: list[tuple[float, float, bool]] = []  # (time_boot_s, z, armed) of every LOCAL_POSITION_NED
        self.stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)

    def start(self, timeout_s: float = 120.0) -> None:
        hb = self.conn.wait_heartbeat(timeout=timeout_s)
        if hb is None:
            raise RuntimeError(f"no heartbeat on {GCS} within {timeout_s:g} s")
        self._thread.start()
        for _ in range(3):
            self.conn.mav.command_long_send(self.conn.target_system, 1, self.m.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                            self.m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50_000, 0, 0, 0, 0, 0)
            time.sleep(0.2)

    def _run(self) -> None:
        while not self.stop:
            msg = self.conn.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            ty = msg.get_type()
            if ty == "LOCAL_POSITION_NED":
                self.lpn = msg
                self.trace.append((round(msg.time_boot_ms / 1e3, 3), round(float(msg.z), 3), self.armed))
            elif ty == "HEARTBEAT" and msg.get_srcComponent() == 1:
                self.armed = bool(msg.base_mode & self.m.MAV_MODE_FLAG_SAFETY_ARMED)
            elif ty == "PARAM_VALUE" and msg.param_id == "SIH_MASS":
                t = self.lpn.time_boot_ms / 1e3 if self.lpn is not None else math.nan
                self.param_echo.append((t, float(msg.param_value)))

    def boot_s(self) -> float:
        return self.lpn.time_boot_ms / 1e3 if self.lpn is not None else math.nan

    def set_mass(self, kg: float, timeout_s: float = 5.0) -> tuple[float, float | None]:
        """PARAM_SET SIH_MASS (again every 0.3 s) until PX4 echoes it: (PX4's time when first sent, when echoed)."""
        t_sent = self.boot_s()
        n0 = len(self.param_echo)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.conn.mav.param_set_send(self.conn.target_system, 1, b"SIH_MASS", float(kg),
                                         self.m.MAV_PARAM_TYPE_REAL32)
            t_wait = time.monotonic() + 0.3
            while time.monotonic() < t_wait:
                for t, v in self.param_echo[n0:]:
                    if abs(v - kg) < 1e-4:
                        return t_sent, t
                time.sleep(0.01)
        return t_sent, None


def error_series(controller: str, out: Path) -> tuple[np.ndarray, np.ndarray]:
    """(PX4's time s, |position - reference| m by PX4's estimate) over the flight's hover, from the controller's
    own record: flight.csv's err_m where the mission runs (offboard fly), or the bench's LOCAL_POSITION_NED rows
    in its mission phase (the hover) against the reference it streamed."""
    ts: list[float] = []
    es: list[float] = []
    if controller == "px4":
        with gzip.open(out / "px4.csv.gz", "rt") as fh:
            for r in csv.DictReader(fh):
                if r["msg"] == "LPN" and r["phase"] == "mission" and r["ref_x"]:
                    d = [float(r[k]) - float(r["ref_" + k]) for k in ("x", "y", "z")]
                    ts.append(float(r["t"]))
                    es.append(math.sqrt(sum(c * c for c in d)))
    else:
        logs = sorted((out / "logs").glob("*/flight.csv"))
        if not logs:
            raise FileNotFoundError(f"no flight.csv under {out / 'logs'}")
        with logs[-1].open() as fh:
            for r in csv.DictReader(fh):
                if r["phase"] == "mission" and r["err_m"]:
                    ts.append(float(r["t"]))
                    es.append(float(r["err_m"]))
    return np.asarray(ts), np.asarray(es)


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2))) if e.size else math.nan


def step_figures(t: np.ndarray, e: np.ndarray, t_step: float) -> dict[str, float | None]:
    """The step's figures from an error series: the RMS over the PRE_S before the step; the peak over the POST_S
    after it, and when it came; the RMS over [RECOVER_S, POST_S] after the step against 1.5x the RMS before;
    the recovery time: when the trailing 1-s RMS is, from then on within POST_S, at most 1.5x the RMS before."""
    pre = e[(t >= t_step - PRE_S) & (t < t_step)]
    post_m = (t >= t_step) & (t <= t_step + POST_S)
    tp, ep = t[post_m], e[post_m]
    pre_rms = _rms(pre)
    out: dict[str, float | None] = {"pre_rms_m": pre_rms, "peak_m": None, "t_peak_s": None,
                                    "late_rms_m": None, "recovery_s": None}
    if tp.size == 0 or not math.isfinite(pre_rms):
        return out
    k = int(np.argmax(ep))
    out["peak_m"], out["t_peak_s"] = float(ep[k]), float(tp[k] - t_step)
    out["late_rms_m"] = _rms(e[(t >= t_step + RECOVER_S) & (t <= t_step + POST_S)])
    trail = np.array([_rms(e[(t > ti - 1.0) & (t <= ti)]) for ti in tp])
    bad = np.nonzero(trail > 1.5 * pre_rms)[0]
    if bad.size == 0:
        out["recovery_s"] = 0.0
    elif bad[-1] + 1 < tp.size:
        out["recovery_s"] = float(tp[bad[-1] + 1] - t_step)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("controller", choices=CONTROLLERS)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--mass", type=float, default=1.3, help="SIH_MASS after the step, kg (default 1.3)")
    ap.add_argument("--hover-s", type=float, default=25.0, help="the hover's length, s (default 25)")
    ap.add_argument("--step-after-s", type=float, default=10.0,
                    help="the step this long after the climb and settle (5 s after arming), s (default 10)")
    args = ap.parse_args()
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    res: dict[str, Any] = {"controller": args.controller, "mass_kg": args.mass, "errors": []}
    ground = Ground(GCS)
    ground.start()
    cmd = controller_cmd(args.controller, out, args.hover_s)
    res["cmd"] = cmd
    with (out / "controller.txt").open("w") as log:
        proc = subprocess.Popen(cmd, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 180.0
            t_armed = None
            while time.monotonic() < deadline and proc.poll() is None:
                if ground.armed:
                    t_armed = time.monotonic()
                    break
                time.sleep(0.02)
            if t_armed is None:
                res["errors"].append("the vehicle never armed")
            else:
                # EKF2's height drifts on SIH before and during the climb (up to 1.3 m), so the hover is found by
                # the flight plan's clock: the climb and the settle second after arming, then --step-after-s
                time.sleep(max(0.0, CLIMB_S + SETTLE_S + args.step_after_s - (time.monotonic() - t_armed)))
                if proc.poll() is None:
                    t_sent, t_echo = ground.set_mass(args.mass)
                    res["t_step_s"], res["t_echo_s"] = t_sent, t_echo
                    if t_echo is None:
                        res["errors"].append("PX4 did not echo SIH_MASS")
                else:
                    res["errors"].append("the controller exited before the step")
            res["rc"] = proc.wait(timeout=240.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            res["rc"] = proc.wait()
            res["errors"].append("the controller did not finish in 240 s")
        finally:
            ground.stop = True
    tr = ground.trace
    res["gcs_estimate"] = {"samples": len(tr), "first": tr[0] if tr else None, "last": tr[-1] if tr else None,
                           "min_z": min((r[1] for r in tr), default=None),
                           "armed_samples": sum(1 for r in tr if r[2])}
    if args.controller != "px4" and (out / "summary.json").is_file():
        s = json.loads((out / "summary.json").read_text())
        res["summary"] = {k: s.get(k) for k in ("exit_name", "failsafe", "rms_position_error_m",
                                                "max_position_error_m", "max_tilt_deg_after_takeoff")}
    try:
        t, e = error_series(args.controller, out)
        if "t_step_s" in res and math.isfinite(res["t_step_s"]):
            res["figures"] = step_figures(t, e, res["t_step_s"])
            w = (t >= res["t_step_s"] - PRE_S) & (t <= res["t_step_s"] + POST_S)
            res["series"] = {"t_s": [round(x - res["t_step_s"], 3) for x in t[w]],
                             "err_m": [round(float(x), 4) for x in e[w]]}
    except (OSError, KeyError, ValueError) as exc:
        res["errors"].append(f"no error series: {exc}")
    (out / "result.json").write_text(json.dumps(res, indent=1) + "\n")
    print(json.dumps({k: v for k, v in res.items() if k != "series"}))
    return 0 if not res["errors"] and res.get("rc") == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
