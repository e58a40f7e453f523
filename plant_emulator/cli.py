"""``plant-emulator``: run the PX4-like MAVLink plant emulator from the command line.

    plant-emulator [--scenario NAME|FILE] [--lockstep | --speed X] [--bind HOST:PORT] [--peer HOST:PORT]
                   [--seed N] [--physics-hz N] [--param NAME=VALUE ...] [--duration S]
                   [--impairment FILE.yaml] [--estimator-startup-s S] [--local-z-offset M]
                   [--signing-key HEX|PASSPHRASE | --signing-key-file FILE]
                   [--gcs-bind HOST:PORT [--gcs-peer HOST:PORT|none]]
                   [--serial PATH [--baud N]] [--data-rate B] [--quiet]

Defaults mimic PX4 SITL's onboard link: bound on 127.0.0.1:14580, sending to 127.0.0.1:14540 until a
client is heard, then to the first client for good (PX4's latch: at once for a localhost partner, after
3 s otherwise). Prints a one-line live status (mode, armed, landed state, altitude, simulated
time, real-time factor): rewritten in place on a terminal, one plain line per second otherwise.
Ctrl-C or SIGTERM stops it cleanly (exit code 0).

``--gcs-bind`` adds PX4 SITL's second MAVLink instance, the GCS link (SITL: ``--gcs-bind 127.0.0.1:18570
--gcs-peer 127.0.0.1:14550``; the peer defaults to 127.0.0.1:14550): a ground station or a pilot's joystick
(MANUAL_CONTROL, taken as the sticks with the default COM_RC_IN_MODE 1) connects there, e.g.
``plant_emulator.pilot.Pilot("udpin:127.0.0.1:14550")``.

``--serial /tmp/ttyAMA0`` puts the onboard link on a serial port instead of UDP: a pseudo-terminal whose slave
gets a symlink at PATH (a stale symlink is replaced), for ``offboard fly --connect serial:/tmp/ttyAMA0:921600``
or pymavlink's ``mavlink_connection("/tmp/ttyAMA0", baud=921600)``; the wire carries at most ``--baud`` / 10 bytes
a second each way (default 921600, TELEM2's SER_TEL2_BAUD), in simulated time. ``--data-rate`` is the onboard
link's PX4 data rate (MAV_x_RATE, B/s) its streams share, slowed by one factor as PX4's ``update_rate_mult``
does; default: unlimited on UDP (SITL's -r 4000000), baud / 20 on the serial link (PX4 with MAV_x_RATE 0).

``--estimator-startup-s`` overrides the scenario's EKF2 start-up (``px4_sih_quadx``: 36 s as on PX4 SITL,
during which there is no attitude or position telemetry and arming is refused); ``--param`` also sets
the vehicle's own PX4 parameters (the SIH twin's MC_ROLLRATE_P, SIH_MASS, ...).
"""

from __future__ import annotations

import argparse
import gc
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from .scenario import ScenarioError, list_scenarios
from .wire import Impairment, parse_hostport

_LANDED = {0: "undefined", 1: "on-ground", 2: "in-air", 3: "takeoff", 4: "landing"}


def _parse_param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    try:
        return name.strip().upper(), float(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{name}: value {value!r} is not a number") from exc


def _nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from exc
    if not (v >= 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from exc
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _positive_float(text: str) -> float:
    v = _nonneg_float(text)
    if v <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return v


def _hostport(text: str) -> tuple[str, int]:
    try:
        return parse_hostport(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="plant-emulator", description="PX4-like quadrotor on MAVLink (UDP).")
    ap.add_argument("--scenario", default="px4_sih_quadx",
                    help="preset name or YAML file (default px4_sih_quadx; --list-scenarios)")
    ap.add_argument("--list-scenarios", action="store_true", help="print the preset names and exit")
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--lockstep", action="store_true",
                      help="lockstep: the clock stops after each ATTITUDE_QUATERNION until a SET_ATTITUDE_TARGET")
    mode.add_argument("--speed", type=float, default=1.0, help="real-time speed factor (default 1)")
    ap.add_argument("--lockstep-timeout", type=float, default=0.5, metavar="S",
                    help="lockstep: wall seconds to wait for an engaged client's setpoint (default 0.5)")
    ap.add_argument("--bind", type=_hostport, default=("127.0.0.1", 14580), metavar="HOST:PORT",
                    help="local UDP address (default 127.0.0.1:14580)")
    ap.add_argument("--peer", default="127.0.0.1:14540", metavar="HOST:PORT",
                    help="where to send until a client sends to us (default 127.0.0.1:14540; 'none': wait)")
    ap.add_argument("--seed", type=int, default=0, help="random seed (sensor noise, gusts, link impairment)")
    ap.add_argument("--physics-hz", type=float, default=1000.0,
                    help="physics rate, Hz (default 1000; the SIH twin runs at its IMU_INTEG_RATE)")
    ap.add_argument("--param", type=_parse_param, action="append", default=[], metavar="NAME=VALUE",
                    help="PX4 parameter override, repeatable (e.g. COM_OBL_RC_ACT=4)")
    ap.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S simulated seconds")
    ap.add_argument("--impairment", type=Path, default=None, metavar="FILE",
                    help="YAML file with uplink/downlink/cuts/sensor_dropouts (see plant_emulator.wire)")
    ap.add_argument("--estimator-startup-s", "--ready-delay", dest="estimator_startup_s", type=_nonneg_float,
                    default=None, metavar="S",
                    help="EKF2 start-up, simulated s: no attitude/position telemetry and no arming before it "
                         "(default: the scenario's estimator.startup_s, 36 for px4_sih_quadx)")
    ap.add_argument("--local-z-offset", type=float, default=0.0, metavar="M",
                    help="offset added to reported local z (PX4 SITL shows about +1 m; default 0)")
    sk = ap.add_mutually_exclusive_group()
    sk.add_argument("--signing-key", metavar="HEX|PASSPHRASE",
                    help="MAVLink 2 signing: act only on correctly signed frames (replays refused by their "
                         "timestamp; unsigned RADIO_STATUS excepted) and sign every frame sent. 64 hex digits, "
                         "or a passphrase (its SHA-256)")
    sk.add_argument("--signing-key-file", type=Path, metavar="FILE",
                    help="the same key from a file: 32 raw bytes, 64 hex digits or a passphrase "
                         "('-': read it from stdin)")
    ap.add_argument("--gcs-bind", type=_hostport, default=None, metavar="HOST:PORT",
                    help="run the GCS link too, bound here (PX4 SITL: 127.0.0.1:18570); default: no GCS link")
    ap.add_argument("--gcs-peer", default="127.0.0.1:14550", metavar="HOST:PORT",
                    help="where the GCS link sends until a GCS is heard (default 127.0.0.1:14550; 'none': wait)")
    ap.add_argument("--serial", default=None, metavar="PATH",
                    help="the onboard link on a pseudo-terminal (a serial port) instead of UDP; a symlink to its "
                         "slave is put at PATH, e.g. /tmp/ttyAMA0 (--bind and --peer are then unused)")
    ap.add_argument("--baud", type=_positive_int, default=921600, metavar="N",
                    help="the serial link's baud rate: at most N/10 bytes a second each way (default 921600)")
    ap.add_argument("--data-rate", type=_positive_float, default=None, metavar="B",
                    help="the onboard link's data rate (PX4's MAV_x_RATE, B/s) its streams share; default: "
                         "unlimited on UDP, baud/20 on --serial")
    ap.add_argument("--status-hz", type=float, default=4.0, help="status line refresh rate on a terminal")
    ap.add_argument("--quiet", action="store_true", help="no status output")
    return ap


def _status_line(srv: Any) -> str:
    st = srv.status()
    stats = srv.stats()
    return (f"t={st.t:8.2f}s  {st.mode:<9} {'ARMED   ' if st.armed else 'disarmed'} "
            f"{_LANDED.get(st.landed_state, '?'):<9} alt={st.altitude_m:7.2f}m  "
            f"{'FAILSAFE ' if st.failsafe else ''}{'sticks ' if st.manual_control else ''}"
            f"{'' if st.ready else 'EKF2 starting '}rtf={stats.rtf:5.1f}x")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``plant-emulator`` and ``python -m plant_emulator``. Returns the exit code."""
    ap = build_parser()
    a = ap.parse_args(argv)
    if a.list_scenarios:
        print("\n".join(list_scenarios()))
        return 0
    peer = None if str(a.peer).lower() in ("none", "") else _hostport(a.peer)
    gcs_peer = None if str(a.gcs_peer).lower() in ("none", "") else _hostport(a.gcs_peer)
    impairment = None
    if a.impairment is not None:
        try:
            impairment = Impairment.from_dict(yaml.safe_load(a.impairment.read_text()) or {})
        except (OSError, ValueError, KeyError, TypeError, yaml.YAMLError) as exc:
            print(f"plant-emulator: bad impairment file {a.impairment}: {exc}", file=sys.stderr)
            return 2
    from .mavlink_signing import SigningKey
    from .server import EmulatorServer

    signing = None
    try:
        if a.signing_key:
            signing = SigningKey.from_text(a.signing_key)
        elif a.signing_key_file is not None and str(a.signing_key_file) == "-":  # from stdin (offboard fly)
            signing = SigningKey.from_text(sys.stdin.read(4096))
        elif a.signing_key_file is not None:
            signing = SigningKey.from_file(a.signing_key_file)
    except (OSError, ValueError) as exc:
        print(f"plant-emulator: bad signing key: {exc}", file=sys.stderr)
        return 2
    try:
        srv = EmulatorServer(scenario=a.scenario, bind=a.bind, peer=peer, lockstep=a.lockstep, speed=a.speed,
                             seed=a.seed, physics_hz=a.physics_hz, impairment=impairment, params=dict(a.param),
                             estimator_startup_s=a.estimator_startup_s, local_z_offset_m=a.local_z_offset,
                             lockstep_engaged_timeout_s=a.lockstep_timeout, signing=signing,
                             gcs_bind=a.gcs_bind, gcs_peer=gcs_peer if a.gcs_bind is not None else None,
                             serial=a.serial, serial_baud=a.baud, onboard_data_rate=a.data_rate)
        srv.open()
    except ScenarioError as exc:
        print(f"plant-emulator: {exc}", file=sys.stderr)
        return 2
    except KeyError as exc:
        print(f"plant-emulator: unknown parameter {exc}", file=sys.stderr)
        return 2
    except (ValueError, OSError) as exc:
        print(f"plant-emulator: {exc}", file=sys.stderr)
        return 2

    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not the main thread
            pass
    tty = sys.stdout.isatty()
    if not a.quiet:
        ep = srv.endpoint
        head = (f"plant-emulator: scenario {srv.scenario.name}, {'lockstep' if a.lockstep else f'speed {a.speed:g}x'}, "
                f"physics {srv.physics_hz:g} Hz, ")
        rate = srv.onboard_data_rate
        budget = f", data rate {rate:g} B/s" if rate is not None else ""
        if a.serial is not None:
            print(head + f"serial {a.serial} -> {srv.serial_path} at {a.baud} baud{budget}", flush=True)
        else:
            print(head + f"listening on {ep.bound_address[0]}:{ep.bound_port}, "  # type: ignore[union-attr]
                  f"sending to {peer[0] + ':' + str(peer[1]) if peer else 'the first client'}{budget}", flush=True)
        gep = srv.gcs_endpoint
        if gep is not None:
            print(f"plant-emulator: GCS link listening on {gep.bound_address[0]}:{gep.bound_port}, sending to "
                  f"{gcs_peer[0] + ':' + str(gcs_peer[1]) if gcs_peer else 'the first GCS'}", flush=True)
    code = 0
    # the startup's objects (numpy, scipy, numba, the scenario) out of the garbage collector's full passes: on
    # the wall clock a full pass over them paused the loop 60-70 ms (the recorder's note: plant_emulator/recorder.py)
    gc.collect()
    gc.freeze()
    srv.start(a.duration)
    try:
        period = 1.0 / max(a.status_hz, 0.1) if tty else 1.0
        next_print = time.monotonic()
        while not stop.is_set():
            if srv.error is not None:
                print(f"\nplant-emulator: stopped by an error: {srv.error!r}", file=sys.stderr)
                code = 1
                break
            if not srv.running:
                break
            if a.duration is not None and srv.sim_time >= a.duration - 1e-9:
                break
            now = time.monotonic()
            if not a.quiet and now >= next_print:
                line = _status_line(srv)
                if tty:
                    sys.stdout.write("\r" + line + "\x1b[K")
                    sys.stdout.flush()
                else:
                    print(line, flush=True)
                next_print = now + period
            stop.wait(0.02)
    except KeyboardInterrupt:
        pass
    finally:
        srv.stop()
        for sig, h in old.items():
            signal.signal(sig, h)
        if not a.quiet:
            if tty:
                sys.stdout.write("\n")
            print(f"plant-emulator: stopped at t={srv.sim_time:.2f}s", flush=True)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
