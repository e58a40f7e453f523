"""Loop latency of the offboard daemon in REAL-TIME mode against the emulator.

Starts ``python -m plant_emulator`` (real time, not lockstep) on free loopback ports and flies a hover
mission with the daemon's flight session at the control rate (default 250 Hz), then prints:

* loop latency p50 / p99 / max: telemetry received (the ATTITUDE_QUATERNION parsed) -> setpoint handed to
  the socket, wall clock, over every control step of the flight;
* the share of missed periods: vehicle periods without a setpoint of their own (attitude samples we
  were too late for, plus gaps in the vehicle clock), over all periods since the stream request;
* the achieved rate (setpoints per vehicle second) and the tracking figures.

    python bench/bench_loop.py [--rate 250] [--duration 10] [--vehicle px4_sih_quadx]
                               [--scenario px4_sih_quadx] [--json FILE]

Aim (issue 4): p99 <= 1 ms and < 1 % missed periods at 250 Hz. The figures depend on what else the
machine runs; the load average is printed alongside.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.flightlog import FlightLog  # noqa: E402
from offboard.fly import free_udp_port  # noqa: E402
from offboard.link import LinkConfig  # noqa: E402
from offboard.mission import load  # noqa: E402
from offboard.programs.takeoff_land import FlySession as FlightSession  # noqa: E402
from offboard.session.config import SessionConfig  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rate", type=float, default=250.0)
    ap.add_argument("--duration", type=float, default=10.0, help="hover seconds of the mission")
    ap.add_argument("--mission", default=str(ROOT / "missions" / "hover.yaml"))
    ap.add_argument("--vehicle", default="px4_sih_quadx")
    ap.add_argument("--scenario", default="px4_sih_quadx")
    ap.add_argument("--rt-priority", type=int, metavar="N",
                    help="SCHED_FIFO priority for the daemon loop and the emulator (needs CAP_SYS_NICE)")
    ap.add_argument("--json", help="write the figures here")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        data = yaml.safe_load(Path(args.mission).read_text())
        if data.get("trajectory", {}).get("type") == "hover":
            data["trajectory"]["duration_s"] = args.duration
        mpath = Path(tmp) / "bench.yaml"
        mpath.write_text(yaml.safe_dump(data))
        mission = load(mpath, vehicle=args.vehicle)
        dport, eport = free_udp_port(), free_udp_port()
        env = dict(os.environ)
        env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        chrt = ["chrt", "-f", str(args.rt_priority)] if args.rt_priority else []
        emu = subprocess.Popen(
            [*chrt, sys.executable, "-m", "plant_emulator", "--scenario", args.scenario, "--speed", "1",
             "--bind", f"127.0.0.1:{eport}", "--peer", f"127.0.0.1:{dport}", "--quiet"],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        try:
            log = FlightLog(Path(tmp) / "logs", mission.name)
            sess = FlightSession(mission, LinkConfig(url=f"udpin:127.0.0.1:{dport}"),
                                 SessionConfig(rate_hz=args.rate, rt_priority=args.rt_priority), log=log)
            t0 = time.perf_counter()
            res = sess.run()
            wall = time.perf_counter() - t0
        finally:
            emu.terminate()
            try:
                emu.wait(timeout=5)
            except subprocess.TimeoutExpired:
                emu.kill()
                emu.wait()
    s = res.summary
    load1 = os.getloadavg()[0]
    figures = {
        "exit": res.exit_code.name,
        "rate_hz": args.rate,
        "control_steps": s.get("control_steps"),
        "loop_latency_p50_ms": s.get("loop_latency_p50_ms"),
        "loop_latency_p99_ms": s.get("loop_latency_p99_ms"),
        "loop_latency_max_ms": s.get("loop_latency_max_ms"),
        "missed_periods": s.get("missed_periods"),
        "missed_period_share": s.get("missed_period_share"),
        "rate_hz_achieved": s.get("rate_hz_achieved"),
        "rms_position_error_m": s.get("rms_position_error_m"),
        "max_position_error_m": s.get("max_position_error_m"),
        "wall_s": wall,
        "load_average_1min": load1,
        "cpus": os.cpu_count(),
        "rt_priority": args.rt_priority,
    }

    def f(x, scale=1.0, fmt=".3f"):
        return format(x * scale, fmt) if isinstance(x, int | float) else "-"

    print(f"offboard daemon loop, real time, {args.rate:g} Hz, {args.vehicle} on {args.scenario} "
          f"({res.exit_code.name}: {res.reason})")
    print(f"  control steps        {s.get('control_steps')}")
    print(f"  latency p50 / p99    {f(s.get('loop_latency_p50_ms'))} / {f(s.get('loop_latency_p99_ms'))} ms "
          f"(max {f(s.get('loop_latency_max_ms'))} ms)   aim: p99 <= 1 ms")
    print(f"  missed periods       {s.get('missed_periods')} = {f(s.get('missed_period_share'), 100, '.2f')} %"
          f"   aim: < 1 %")
    print(f"  achieved rate        {f(s.get('rate_hz_achieved'), 1, '.1f')} Hz")
    print(f"  tracking RMS / max   {f(s.get('rms_position_error_m'), 100, '.2f')} / "
          f"{f(s.get('max_position_error_m'), 100, '.2f')} cm")
    prio = f", SCHED_FIFO {args.rt_priority}" if args.rt_priority else ", normal priority"
    print(f"  machine              {os.cpu_count()} CPUs, load average {load1:.2f}{prio}")
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    return 0 if res.exit_code.name == "OK" else 1


if __name__ == "__main__":
    sys.exit(main())
