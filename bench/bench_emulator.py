"""Lockstep real-time factor of the MAVLink plant emulator (a script that prints numbers, not a test).

Setup: physics at 1 kHz (``--physics-hz``), ATTITUDE_QUATERNION, HIGHRES_IMU and LOCAL_POSITION_NED at
250 Hz (``--rate``), the other PX4 onboard streams at their defaults. The emulator runs in its own
process (``python -m plant_emulator --lockstep``); a minimal pymavlink client in this process parses
every datagram and answers each ATTITUDE_QUATERNION with one SET_ATTITUDE_TARGET (body rates + thrust
from a P altitude hold), after arming in OFFBOARD. The factor is simulated time over wall time,
measured from the client's view (time_boot_ms of the ATTITUDE_QUATERNION stream).

    python bench/bench_emulator.py [--seconds 60] [--rate 250] [--physics-hz 1000] [--in-process]

``--in-process`` runs the server in a thread of this process instead (client and server then share
the GIL, which roughly halves the figure).
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import subprocess
import sys
import time
from pathlib import Path

os.environ["MAVLINK20"] = "1"

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (Linux /proc), s."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


#: PX4's other onboard streams (left at their default rates unless --only-control-streams)
OTHER_STREAMS = (30, 33, 331, 141, 83, 111, 1, 245, 147)  # ATTITUDE, GLOBAL_POSITION_INT, ODOMETRY, ALTITUDE,
#: ATTITUDE_TARGET, TIMESYNC, SYS_STATUS, EXTENDED_SYS_STATE, BATTERY_STATUS


def run(seconds: float, rate: float, physics_hz: float, in_process: bool,
        connect: int | None = None, pin: bool = False, only_control: bool = False) -> dict[str, float]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    my_port = sock.getsockname()[1]
    server = None
    proc = None
    if connect is not None:
        emu_port = connect
    elif in_process:
        from plant_emulator.server import EmulatorServer

        server = EmulatorServer(bind=("127.0.0.1", 0), peer=("127.0.0.1", my_port), lockstep=True,
                                physics_hz=physics_hz).start()
        emu_port = server.bound_port
    else:
        emu_port = free_port()
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        pin = pin and len(cpus) >= 1

        def child_affinity() -> None:
            if pin:
                os.sched_setaffinity(0, {cpus[0]})

        proc = subprocess.Popen(
            [sys.executable, "-m", "plant_emulator", "--lockstep", "--bind", f"127.0.0.1:{emu_port}",
             "--peer", f"127.0.0.1:{my_port}", "--physics-hz", str(physics_hz), "--quiet"],
            cwd=str(ROOT), stdout=subprocess.DEVNULL, preexec_fn=child_affinity)
        if pin:
            os.sched_setaffinity(0, {cpus[0]})
    dest = ("127.0.0.1", emu_port)
    tx = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    rx = mavlink.MAVLink(None)

    def send(msg) -> None:
        sock.sendto(msg.pack(tx), dest)

    interval_us = 1e6 / rate
    counts: dict[str, int] = {}
    t_sim = 0.0
    z = 0.0
    armed = False
    offboard = False
    last_setup = last_arm = -10.0
    start_wall = start_sim = None
    end_sim = None
    deadline = time.monotonic() + seconds * 2 + 60
    try:
        while time.monotonic() < deadline:
            r, _, _ = select.select([sock], [], [], 0.2)
            if not r:
                send(tx.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
                continue
            while True:
                try:
                    data, _ = sock.recvfrom(65535)
                except BlockingIOError:
                    break
                for msg in rx.parse_buffer(data) or []:
                    ty = msg.get_type()
                    counts[ty] = counts.get(ty, 0) + 1
                    if ty == "LOCAL_POSITION_NED":
                        z = msg.z
                    elif ty == "HEARTBEAT":
                        armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                        offboard = (msg.custom_mode >> 16) & 0xFF == 6
                    elif ty == "ATTITUDE_QUATERNION":
                        t_sim = msg.time_boot_ms / 1000.0
                        if counts.get("LOCAL_POSITION_NED", 0) < 200 and t_sim - last_setup > 0.5:
                            for mid in (31, 105, 32):  # ask for the streams until they come at the rate
                                send(tx.command_long_encode(1, 1, 511, 0, mid, interval_us, 0, 0, 0, 0, 0))
                            if only_control:
                                for mid in OTHER_STREAMS:
                                    send(tx.command_long_encode(1, 1, 511, 0, mid, -1, 0, 0, 0, 0, 0))
                            last_setup = t_sim
                        if not (armed and offboard) and t_sim - last_arm > 1.0:
                            send(tx.command_long_encode(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0))
                            send(tx.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
                            last_arm = t_sim
                        # P altitude hold at 2 m (thrust 0.49 hovers the SIH quad)
                        thrust = min(max(0.49 + 0.15 * (z + 2.0), 0.0), 1.0) if armed else 0.0
                        send(tx.set_attitude_target_encode(msg.time_boot_ms, 1, 1, 128, [1, 0, 0, 0], 0, 0, 0,
                                                           thrust))
                        if armed and start_wall is None and -z > 1.0:
                            start_wall, start_sim = time.monotonic(), t_sim
                            cpu0 = time.process_time()
                            srv_cpu0 = _cpu_seconds(proc.pid) if proc is not None else float("nan")
                            counts = {}
                        if start_wall is not None and t_sim - start_sim >= seconds:
                            end_sim = t_sim
                            client_cpu = time.process_time() - cpu0
                            srv_cpu = (_cpu_seconds(proc.pid) if proc is not None else float("nan")) - srv_cpu0
                            raise StopIteration
    except StopIteration:
        pass
    finally:
        wall = time.monotonic() - start_wall if start_wall else float("nan")
        if server is not None:
            server.stop()
        if proc is not None:
            proc.terminate()
            proc.wait(10)
        sock.close()
    if end_sim is None:
        raise RuntimeError("benchmark did not complete (is the emulator running?)")
    sim = end_sim - start_sim
    res = {"sim_s": sim, "wall_s": wall, "rtf": sim / wall, "altitude_m": -z,
           "client_cpu_ms_per_sim_s": client_cpu / sim * 1e3, "server_cpu_ms_per_sim_s": srv_cpu / sim * 1e3}
    for k in ("ATTITUDE_QUATERNION", "HIGHRES_IMU", "LOCAL_POSITION_NED"):
        res[k + "_hz"] = counts.get(k, 0) / sim
    res["datagrams_per_wall_s"] = sum(counts.values()) / wall
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds to measure (default 60)")
    ap.add_argument("--rate", type=float, default=250.0, help="telemetry / control rate, Hz (default 250)")
    ap.add_argument("--physics-hz", type=float, default=1000.0, help="physics rate, Hz (default 1000)")
    ap.add_argument("--in-process", action="store_true", help="run the server in a thread of this process")
    ap.add_argument("--connect", type=int, default=None, metavar="PORT",
                    help="use an emulator already listening on 127.0.0.1:PORT (e.g. one run under a profiler)")
    ap.add_argument("--no-pin", action="store_true",
                    help="do not pin the emulator and the client to the same CPU (Linux; pinning avoids "
                         "cross-CPU wake-ups, which cost ~100 us each on small VMs)")
    ap.add_argument("--only-control-streams", action="store_true",
                    help="disable PX4's other default streams (ATTITUDE, GLOBAL_POSITION_INT, ODOMETRY, ...)")
    a = ap.parse_args()
    r = run(a.seconds, a.rate, a.physics_hz, a.in_process, a.connect, not a.no_pin, a.only_control_streams)
    print(f"lockstep, physics {a.physics_hz:g} Hz, telemetry/control {a.rate:g} Hz, "
          f"{'in-process' if a.in_process else 'separate process'}"
          f"{', pinned to one CPU' if not a.no_pin and not a.in_process else ''}"
          f"{', other streams off' if a.only_control_streams else ', other PX4 streams at their defaults'}")
    print(f"  simulated {r['sim_s']:.1f} s in {r['wall_s']:.2f} s wall  ->  real-time factor {r['rtf']:.1f}x")
    print(f"  delivered (per simulated s): ATTITUDE_QUATERNION {r['ATTITUDE_QUATERNION_hz']:.1f} Hz, "
          f"HIGHRES_IMU {r['HIGHRES_IMU_hz']:.1f} Hz, LOCAL_POSITION_NED {r['LOCAL_POSITION_NED_hz']:.1f} Hz")
    print(f"  client parsed {r['datagrams_per_wall_s']:.0f} messages per wall second; "
          f"hover altitude {r['altitude_m']:.2f} m")
    print(f"  CPU per simulated second: emulator {r['server_cpu_ms_per_sim_s']:.1f} ms, "
          f"client {r['client_cpu_ms_per_sim_s']:.1f} ms")


if __name__ == "__main__":
    main()
