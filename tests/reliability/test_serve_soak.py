"""Soak of ``offboard serve``: shadow, engagements and handbacks for a long time in real time, behind a flag.

    L1_SERVE_SOAK_S=1800 .venv/bin/python -m pytest tests/reliability/test_serve_soak.py -s   # 30 minutes

Skipped unless ``L1_SERVE_SOAK_S`` is set. The emulator (``python -m plant_emulator``, ``px4_sih_quadx``, its
GCS link on, on the wall clock) and serve (``offboard serve missions/hover.yaml``, the default 100 ms
watchdog, its guardian) run as processes of their own; the simulated pilot (this process) takes off in
Position mode and then, for ``L1_SERVE_SOAK_S`` seconds, engages (OFFBOARD) for the hover and its hold,
hands back (Position) and waits for the shadow again, over and over. Every 10 s the test samples serve's
resident memory and CPU time (``/proc``). It checks:

* serve exits 0 on SIGTERM; every engagement ended in a handback, flew its mission to the end, and logged
  one complete row per engaged control step (nothing lost);
* memory does not grow: the resident memory's trend (least squares, without the first 10 % of samples)
  adds less than 5 MB over the soak; the CPU share of the last quarter is at most 1.2x (+2 points) the first's.

The figures go to ``build/serve_soak.json`` (``L1_SERVE_SOAK_OUT`` overrides) and to stdout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from offboard.fly import free_udp_port
from plant_emulator.pilot import Pilot
from tests.offboard.test_flight import ROOT, _env
from tests.reliability.test_soak import _cpu_s, _rss_mb

SOAK_S = float(os.environ.get("L1_SERVE_SOAK_S", "0") or 0)
pytestmark = pytest.mark.skipif(SOAK_S <= 0, reason="the serve soak runs only with L1_SERVE_SOAK_S=<seconds>")
SAMPLE_S = min(10.0, max(1.0, SOAK_S / 30.0))


def test_serve_soak(tmp_path):
    port, emu_port, gcs_bind, gcs_peer = (free_udp_port() for _ in range(4))
    emu = subprocess.Popen([sys.executable, "-m", "plant_emulator", "--scenario", "px4_sih_quadx", "--bind",
                            f"127.0.0.1:{emu_port}", "--peer", f"127.0.0.1:{port}", "--gcs-bind",
                            f"127.0.0.1:{gcs_bind}", "--gcs-peer", f"127.0.0.1:{gcs_peer}", "--estimator-startup-s",
                            "1", "--param", "COM_RC_IN_MODE=1", "--param", "COM_OBL_RC_ACT=0", "--seed", "11",
                            "--quiet"], env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    logs = tmp_path / "logs"
    serve = subprocess.Popen([sys.executable, "-m", "offboard", "serve", str(ROOT / "missions" / "hover.yaml"),
                              "--connect", f"udpin:127.0.0.1:{port}", "--log", str(logs), "--summary",
                              str(tmp_path / "serve_summary.json"), "--quiet"], env={**_env(), "PYTHONUNBUFFERED": "1"},
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(ln.rstrip("\n") for ln in serve.stdout), daemon=True).start()

    def phase() -> str:
        for ln in reversed(list(lines)):
            if ln.startswith("phase "):
                return ln.split()[1].rstrip(":")
        return ""

    def wait(pred, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if pred():
                return True
            time.sleep(0.05)
        return False

    samples: list[dict] = []
    stop_sampling = threading.Event()

    def sample() -> None:
        t0 = time.monotonic()
        while not stop_sampling.is_set() and serve.poll() is None:
            try:
                samples.append({"wall_s": time.monotonic() - t0, "rss_mb": _rss_mb(serve.pid),
                                "cpu_s": _cpu_s(serve.pid)})
            except (FileNotFoundError, ProcessLookupError, IndexError):
                break
            stop_sampling.wait(SAMPLE_S)

    pilot = Pilot(f"udpin:127.0.0.1:{gcs_peer}")
    engaged = 0
    code = None
    try:
        pilot.start(60.0)
        assert wait(lambda: any(" built for " in ln for ln in lines), 120.0), lines[-5:]
        pilot.takeoff(2.0)
        threading.Thread(target=sample, daemon=True).start()
        t_end = time.monotonic() + SOAK_S
        while time.monotonic() < t_end:
            assert wait(lambda: phase() == "shadow", 60.0), lines[-5:]
            time.sleep(2.0)
            assert pilot.set_mode("OFFBOARD") == 0 and pilot.wait_mode("OFFBOARD", 10.0)
            engaged += 1
            n = sum("mission hover done" in ln for ln in lines)
            assert wait(lambda n=n: sum("mission hover done" in ln for ln in lines) > n, 60.0), lines[-5:]
            time.sleep(1.0)
            assert pilot.set_mode("POSCTL") == 0 and pilot.wait_mode("POSCTL", 10.0)
        stop_sampling.set()
        pilot.sticks()
        time.sleep(1.5)
        pilot.set_mode("LAND")
        wait(lambda: not pilot.armed, 90.0)
        serve.terminate()
        code = serve.wait(30.0)
    finally:
        stop_sampling.set()
        pilot.stop()
        for p in (serve, emu):
            if p.poll() is None:
                p.kill()
                p.wait()
    summary = json.loads((tmp_path / "serve_summary.json").read_text())
    assert code == 0, summary["reason"]
    eng = summary["engagements"]
    assert len(eng) == engaged and all(e["outcome"] == "handback" and e["completed"] for e in eng), eng[-3:]
    lost = 0
    for d in sorted(logs.glob("*/engagement-*")):
        s = json.loads((d / "summary.json").read_text())
        rows = (d / "flight.csv").read_text().splitlines()
        header = rows[0].split(",")
        body = [r.split(",") for r in rows[1:]]
        assert all(len(r) == len(header) for r in body)
        engaged_rows = sum(1 for r in body if r[header.index("phase")] == "engaged")
        lost += s["control_steps"] - engaged_rows
    s = samples[max(1, len(samples) // 10):]
    w = np.array([x["wall_s"] for x in s])
    rss = np.array([x["rss_mb"] for x in s])
    growth_mb = float(np.polyfit(w, rss, 1)[0]) * SOAK_S
    q = max(2, len(s) // 4)

    def share(xs: list[dict]) -> float:
        return (xs[-1]["cpu_s"] - xs[0]["cpu_s"]) / (xs[-1]["wall_s"] - xs[0]["wall_s"])

    figures = {"soak_s": SOAK_S, "engagements": len(eng), "records_lost": lost,
               "rms_position_error_m": {"min": min(e["rms_position_error_m"] for e in eng),
                                        "max": max(e["rms_position_error_m"] for e in eng)},
               "serve_rss_mb": {"first": float(rss[0]), "last": float(rss[-1]), "max": float(rss.max()),
                                "trend_over_soak_mb": growth_mb},
               "serve_cpu_share": {"first_quarter": share(s[:q]), "last_quarter": share(s[-q:])},
               "setpoints_sent": summary["setpoints_sent"], "commands_sent": summary["commands_sent"]}
    out = Path(os.environ.get("L1_SERVE_SOAK_OUT", ROOT / "build" / "serve_soak.json"))
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"figures": figures, "samples": samples}, indent=1) + "\n")
    print("\nserve soak:", json.dumps(figures, indent=1))
    assert lost == 0
    assert growth_mb < 5.0, figures["serve_rss_mb"]
    assert figures["serve_cpu_share"]["last_quarter"] <= 1.2 * figures["serve_cpu_share"]["first_quarter"] + 0.02
