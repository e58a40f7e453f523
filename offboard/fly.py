"""``offboard fly MISSION``: fly a mission on PX4 over MAVLink, or on the built-in emulator.

    offboard fly MISSION [--connect URL] [--scenario NAME|FILE] [--vehicle NAME|FILE] [--rate HZ]
                 [--controller NAME] [--log DIR] [--summary FILE.json] [--seed N] [--realtime]
                 [--wait-s S] [--position-mode predict|hold] [--truth]
                 [--signing-key HEX|PASSPHRASE | --signing-key-file FILE] [--require-signed]

Without ``--connect`` the built-in emulator (``python -m plant_emulator``) is started as a subprocess on
free loopback ports, in lockstep with the daemon (``--realtime``: on the wall clock), with the mission's
scenario (or ``--scenario``); it is shut down at the end. With ``--connect URL`` (pymavlink syntax:
``udpin:0.0.0.0:14540`` for PX4 SITL's offboard link, ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
``/dev/ttyUSB0:921600``) it flies whatever autopilot answers there.

A companion computer may start the daemon at boot with PX4, whose estimator publishes attitude only
about 36 s after boot: by default the daemon waits for the heartbeat and then for valid attitude and
position telemetry for as long as it takes, saying every 5 s what it waits for (stderr and events.log);
``--wait-s S`` bounds the whole wait (exit 3). It never asks for OFFBOARD or arms before the wait ends;
Ctrl-C during the wait exits 6.

PX4 sends LOCAL_POSITION_NED at EKF2's filter rate (about 125 Hz against 236 Hz of attitude on SITL when
250 Hz is asked): the loop runs on the attitude samples and, by default (``--position-mode predict``),
propagates the last position sample to each attitude sample's time with the IMU acceleration; flight.csv
says per row whether the position was new, predicted or held. ``--truth`` asks PX4 SIH for its ground
truth (HIL_STATE_QUATERNION), logs it to truth.csv and scores the flight against it in the summary.

A bad mission, vehicle or scenario file is reported with the field, the value and what was expected,
exit code 2, before anything is sent. Exit codes: see :class:`offboard.session.config.ExitCode`.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from .flightlog import FlightLog
from .link import LinkConfig, SigningConfig
from .mission import CONTROLLERS, Mission, MissionError, load
from .programs.takeoff_land import FlySession
from .session.config import ExitCode, SessionConfig, StatusInfo

DEFAULT_URL = "udpin:0.0.0.0:14540"
EMULATOR_WAIT_S = 60.0  # the built-in emulator answers at once: a bound, so that a broken one is not waited for


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``fly`` sub-command's arguments (offboard/cli.py calls this)."""
    p.add_argument("mission", help="mission YAML file (or a name in missions/)")
    p.add_argument("--connect", metavar="URL", nargs="?", const=DEFAULT_URL,
                   help=f"fly a real autopilot at this pymavlink URL (alone: {DEFAULT_URL}, PX4 SITL's "
                        "offboard link); default: start the built-in emulator")
    p.add_argument("--scenario", metavar="NAME|FILE",
                   help="built-in emulator's plant: preset name or scenario YAML (default: the mission's)")
    p.add_argument("--vehicle", metavar="NAME|FILE",
                   help="nominal airframe the controller believes (default: the mission's)")
    p.add_argument("--rate", type=float, metavar="HZ", help="control rate (default: the mission's)")
    p.add_argument("--controller", choices=[c for c in CONTROLLERS if c != "l1-onboard"],
                   help="default: the mission's")
    p.add_argument("--log", metavar="DIR", default="logs",
                   help="root directory of the per-flight log directories (default: ./logs)")
    p.add_argument("--summary", metavar="FILE.json", help="also write the summary JSON here")
    p.add_argument("--seed", type=int, default=0, help="built-in emulator's random seed (default 0)")
    p.add_argument("--realtime", action="store_true",
                   help="run the built-in emulator on the wall clock instead of in lockstep")
    p.add_argument("--safe-action", choices=("hold", "land"), default="hold",
                   help="what to ask PX4 for on a failsafe in the air (default: hold)")
    p.add_argument("--stale-ms", type=float, metavar="MS",
                   help="telemetry watchdog limit (default: max(100 ms, 5 control periods))")
    p.add_argument("--heartbeat-lost-s", type=float, default=3.5, metavar="S",
                   help="no autopilot heartbeat (1 Hz) for S seconds in flight: the safe action (default 3.5; a "
                        "lossy radio that drops several in a row needs more)")
    sk = p.add_mutually_exclusive_group()
    sk.add_argument("--signing-key", metavar="HEX|PASSPHRASE",
                    help="MAVLink 2 signing: sign every frame sent; 64 hex digits, or a passphrase hashed with "
                         "SHA-256. The built-in emulator gets the same key (it then acts on signed frames only)")
    sk.add_argument("--signing-key-file", metavar="FILE",
                    help="the same key from a file: 32 raw bytes, 64 hex digits or a passphrase")
    p.add_argument("--require-signed", action="store_true",
                   help="with a key: ignore telemetry that is not correctly signed (unsigned RADIO_STATUS "
                        "excepted). PX4 v1.15 signs nothing: use it with a signing vehicle or router")
    p.add_argument("--odometry", action="store_true",
                   help="take position/velocity from ODOMETRY instead of LOCAL_POSITION_NED")
    p.add_argument("--sysid", type=int, default=0, help="autopilot system id (default: first heard)")
    p.add_argument("--wait-s", "--wait", dest="wait_s", type=float, default=None, metavar="S",
                   help="bound the whole wait for the vehicle to S seconds: its heartbeat, then valid (finite, "
                        "fresh, at rest) attitude and position telemetry; exit 3 when it runs out. Default: "
                        "wait as long as it takes (PX4's EKF2 publishes attitude ~36 s after boot), with a status "
                        f"line every 5 s; with the built-in emulator {EMULATOR_WAIT_S:g} s. Nothing but neutral "
                        "setpoints is sent before the wait ends (no OFFBOARD, no arming); Ctrl-C ends it (exit 6)")
    p.add_argument("--position-mode", choices=("predict", "hold"), default="predict",
                   help="between position samples (PX4 sends LOCAL_POSITION_NED slower than attitude): predict "
                        "(default) propagates the last sample to the attitude sample's time with the IMU "
                        "acceleration (p + v dt + a dt^2/2, PX4's timestamps); hold uses it as it is. "
                        "flight.csv's pos_source says which each row got")
    p.add_argument("--truth", action="store_true",
                   help="ask PX4 SIH for its ground truth (HIL_STATE_QUATERNION at 50 Hz): truth.csv in the log "
                        "and truth_rms/max_position_error_m in the summary; a vehicle without it (a real "
                        "airframe) is noted once and flown anyway")
    p.add_argument("--rt-priority", type=int, metavar="N",
                   help="run the control loop at SCHED_FIFO priority N (Linux; needs CAP_SYS_NICE or root)")
    p.add_argument("--override-design", action="store_true",
                   help="fly even when the pre-arm design check (offboard design) refuses the mission")
    p.add_argument("--emulator", choices=("process", "thread"), default="process",
                   help="built-in emulator as a subprocess (default, like a real vehicle) or in a thread")
    p.add_argument("--emulator-arg", action="append", default=[], metavar="ARG",
                   help="extra argument for the emulator subprocess, repeatable "
                        "(e.g. --emulator-arg=--local-z-offset=1.2 --emulator-arg=--param=COM_OBL_RC_ACT=4)")
    p.add_argument("--quiet", action="store_true", help="no live status line")


LOG_ROW_BYTES = 600  # a flight.csv row is 350-450 bytes (55 columns); with margin


def log_bytes_needed(mission, rate_hz: float) -> float:
    """Disk space a flight's log needs: one row per control step over the trajectory, the pre-stream and
    take-off legs and a minute for the landing, twice over, plus 1 MB for the events."""
    f = mission.flight
    legs_s = f.prestream_s + f.takeoff_duration_s + f.settle_s + 60.0  # + the landing, generously
    seconds = float(mission.trajectory.duration) + legs_s
    return 2.0 * LOG_ROW_BYTES * float(rate_hz) * seconds + 1e6


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]
    finally:
        s.close()


def resolve_scenario(name: str) -> tuple[str, str]:
    """Validate the emulator's scenario (raises ScenarioError); returns (argument, note).

    The fly flow starts from the ground: a preset that starts in the air (``paper_table1``) is replaced
    by its ``<name>_ground`` variant when there is one.
    """
    from plant_emulator.scenario import ScenarioError, list_scenarios, load_scenario

    sc = load_scenario(name)
    if sc.ground.enabled and sc.initial.landed:
        return name, ""
    alt = f"{Path(name).stem}_ground"
    if not Path(name).suffix and alt in list_scenarios():
        return alt, f"scenario {name} starts in the air; flying its ground variant {alt}"
    raise ScenarioError("initial.landed", sc.initial.landed,
                        "a scenario that starts landed on the ground (ground.enabled: true, initial.landed: "
                        "true): `offboard fly` takes off and lands", getattr(sc, "source", None))


class Emulator:
    """The built-in emulator as a subprocess: ``python -m plant_emulator`` on loopback."""

    def __init__(self, scenario: str, peer_port: int, seed: int = 0, lockstep: bool = True,
                 log_path: Path | None = None, extra: list[str] | None = None,
                 signing_key: bytes | None = None) -> None:
        self.port = free_udp_port()
        while self.port == peer_port:
            self.port = free_udp_port()
        self.cmd = [sys.executable, "-m", "plant_emulator", "--scenario", scenario,
                    "--bind", f"127.0.0.1:{self.port}", "--peer", f"127.0.0.1:{peer_port}", "--seed", str(seed)]
        if lockstep:
            self.cmd.append("--lockstep")
        self._key = signing_key
        if signing_key is not None:  # the key goes through stdin: never on a command line or in a log
            self.cmd += ["--signing-key-file", "-"]
        self.cmd += ["--quiet", *(extra or [])]
        self.log_path = log_path
        self.proc: subprocess.Popen | None = None
        self._log_file = None

    def start(self) -> Emulator:
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[1])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
        out = subprocess.DEVNULL
        if self.log_path is not None:
            self._log_file = open(self.log_path, "w")
            out = self._log_file
        self.proc = subprocess.Popen(self.cmd, stdin=subprocess.PIPE if self._key is not None else subprocess.DEVNULL,
                                     stdout=out, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        if self._key is not None:
            assert self.proc.stdin is not None
            self.proc.stdin.write(self._key.hex().encode())
            self.proc.stdin.close()
        return self

    def stop(self) -> int | None:
        p = self.proc
        if p is None:
            return None
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=3.0)
        if self._log_file is not None:
            self._log_file.close()
        return p.returncode

    def __enter__(self) -> Emulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


class ThreadEmulator:
    """The built-in emulator in a thread of this process (``--emulator thread``)."""

    def __init__(self, scenario: str, peer_port: int, seed: int = 0, lockstep: bool = True,
                 signing_key: bytes | None = None) -> None:
        from plant_emulator.mavlink_signing import SigningKey
        from plant_emulator.server import EmulatorServer

        self.server = EmulatorServer(scenario=scenario, bind=("127.0.0.1", 0), peer=("127.0.0.1", peer_port),
                                     lockstep=lockstep, seed=seed,
                                     signing=SigningKey(signing_key) if signing_key is not None else None)
        self.port = self.server.bound_port
        self.cmd = ["EmulatorServer", f"scenario={scenario}", f"port={self.port}", f"lockstep={lockstep}",
                    f"seed={seed}"]

    def start(self) -> ThreadEmulator:
        self.server.start()
        return self

    def stop(self) -> None:
        self.server.stop()


def _emulator_module_available() -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec("plant_emulator.__main__") is not None
    except (ImportError, ValueError):
        return False


class Console:
    """A live one-line status on a terminal; plain lines otherwise."""

    def __init__(self, stream=None, quiet: bool = False) -> None:
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)()) and not quiet
        self.quiet = quiet
        self._status_len = 0
        self._next_plain = 0.0
        self._t0 = time.perf_counter()

    def _clear(self) -> None:
        if self.tty and self._status_len:
            self.stream.write("\r" + " " * self._status_len + "\r")
            self._status_len = 0

    def event(self, text: str) -> None:
        self._clear()
        self.stream.write(f"[{time.perf_counter() - self._t0:7.2f}s] {text}\n")
        self.stream.flush()

    def status(self, s: StatusInfo) -> None:
        err = f"{s.error_m * 100:5.1f} cm" if s.error_m is not None else "   -   "
        rate = f"{s.rate_hz:5.0f} Hz" if s.rate_hz is not None else "  -  Hz"
        tv = f"{s.t:7.2f}" if s.t == s.t else "   -   "
        line = (f"{s.phase:<9} {s.mode:<12} {'ARMED' if s.armed else 'disarmed':<8} t={tv}s "
                f"err={err} rate={rate} sp={s.setpoints}")
        if self.tty:
            self.stream.write("\r" + line.ljust(self._status_len))
            self._status_len = len(line)
            self.stream.flush()
        elif not self.quiet:
            now = time.perf_counter()
            if now >= self._next_plain:
                self._next_plain = now + 2.0
                self.event(line)

    def close(self) -> None:
        self._clear()


def design_check(mission: Mission, scenario: str, rate_hz: float, controller: str,
                 console: Console | None) -> list[str]:
    """offboard.design's pre-arm verdict: the reasons to refuse (empty = fly); warnings are printed."""
    try:
        from .design import preflight_check

        v = preflight_check(mission, scenario, rate_hz, controller=controller)
    except Exception as e:  # the check must never be the reason a good mission cannot fly
        if console is not None:
            console.event(f"design check not available ({type(e).__name__}: {e}); flying without it")
        return []
    if console is not None:
        for w in v.warnings:
            console.event(f"design warning: {w}")
    return list(v.reasons)


def _print_summary(console: Console, res, summary_path: Path | None) -> None:
    s = res.summary
    def cm(x):
        return f"{x * 100:.2f} cm" if isinstance(x, float) else "-"

    def ms(x):
        return f"{x:.3f} ms" if isinstance(x, float) else "-"
    rate = s.get("rate_hz_achieved") or 0.0
    console.event(
        f"result: exit {int(res.exit_code)} {res.exit_code.name}: {res.reason}; "
        f"RMS {cm(s.get('rms_position_error_m'))}, max {cm(s.get('max_position_error_m'))}, rate {rate:.1f} Hz, "
        f"latency p50 {ms(s.get('loop_latency_p50_ms'))} p99 {ms(s.get('loop_latency_p99_ms'))}, "
        f"{s.get('setpoints_sent', 0)} setpoints"
    )
    if s.get("truth_requested"):
        if s.get("truth_samples_received"):
            console.event(f"truth (HIL_STATE_QUATERNION): RMS {cm(s.get('truth_rms_position_error_m'))}, max "
                          f"{cm(s.get('truth_max_position_error_m'))} over {s.get('truth_samples') or 0} samples")
        else:
            console.event("truth (HIL_STATE_QUATERNION): none received")
    if res.log_dir:
        console.event(f"log: {res.log_dir}")
    if summary_path is not None:
        console.event(f"summary: {summary_path}")


def fly_main(args: argparse.Namespace) -> int:
    """Run ``offboard fly`` with parsed arguments; returns the exit code."""
    console = Console(quiet=args.quiet)
    # 1. everything from files is validated before anything is sent
    try:
        mission: Mission = load(args.mission, vehicle=args.vehicle)
    except MissionError as e:
        console.event(f"offboard fly: refused: {e}")
        return int(ExitCode.BAD_MISSION)
    if args.rate is not None and not (1.0 <= args.rate <= 2000.0):
        console.event(f"offboard fly: refused: --rate: expected 1..2000 Hz, got {args.rate:g}")
        return int(ExitCode.BAD_MISSION)
    scenario_arg = None
    if args.connect is None:
        from plant_emulator.scenario import ScenarioError

        try:
            scenario_arg, note = resolve_scenario(args.scenario or mission.scenario)
        except (ScenarioError, ValueError, OSError) as e:
            console.event(f"offboard fly: refused: scenario: {e}")
            return int(ExitCode.BAD_MISSION)
        if note:
            console.event(note)
    elif args.scenario:
        console.event("--scenario is ignored with --connect (the real vehicle is the plant)")
    signing = None
    if args.require_signed and not (args.signing_key or args.signing_key_file):
        console.event("offboard fly: refused: --require-signed needs --signing-key or --signing-key-file")
        return int(ExitCode.BAD_MISSION)
    if args.signing_key or args.signing_key_file:
        try:
            if args.signing_key:
                signing = SigningConfig.from_text(args.signing_key, require_signed=args.require_signed)
            else:
                signing = SigningConfig.from_file(args.signing_key_file, require_signed=args.require_signed)
        except (OSError, ValueError) as e:
            console.event(f"offboard fly: refused: signing key: {e}")
            return int(ExitCode.BAD_MISSION)
    # the pre-arm design check (issue 5): the gains must give a stable sampled-data loop at the rate
    design_scenario = scenario_arg if args.connect is None else "none"  # a real vehicle: nominal model
    controller = args.controller or mission.controller
    rate = float(args.rate or mission.rate_hz)
    reasons = design_check(mission, design_scenario, rate, controller, console)
    if reasons and not args.override_design:
        for r in reasons:
            console.event(f"offboard fly: refused by the pre-arm design check: {r}")
        console.event("(offboard design MISSION shows the figures; --override-design flies anyway)")
        return int(ExitCode.BAD_MISSION)
    for r in reasons:
        console.event(f"design check would refuse ({r}); flying anyway (--override-design)")

    def rate_check(delivered_hz: float) -> str | None:
        """Re-run the check when PX4 delivers another rate than asked (the controller is rebuilt)."""
        if args.override_design:
            return None
        why = design_check(mission, design_scenario, delivered_hz, controller, None)
        return "; ".join(why) if why else None

    wait_s = args.wait_s
    if wait_s is None and args.connect is None:
        wait_s = EMULATOR_WAIT_S
    try:
        cfg = SessionConfig(rate_hz=args.rate, controller=args.controller, safe_action=args.safe_action,
                            stale_limit_s=args.stale_ms / 1e3 if args.stale_ms else None,
                            heartbeat_lost_s=args.heartbeat_lost_s,
                            wait_s=wait_s, rate_check=rate_check, rt_priority=args.rt_priority)
    except ValueError as e:
        console.event(f"offboard fly: refused: {e}")
        return int(ExitCode.BAD_MISSION)

    # 2. the log and (without --connect) the emulator
    try:
        log = FlightLog(args.log, mission.name)
    except OSError as e:
        console.event(f"offboard fly: cannot create the log under {args.log}: {e}")
        return int(ExitCode.BAD_MISSION)
    try:
        log.check_free_space(log_bytes_needed(mission, args.rate or mission.rate_hz))
    except OSError as e:
        log.close()
        console.event(f"offboard fly: refused before connecting: {e}")
        return int(ExitCode.BAD_MISSION)
    try:
        src = Path(mission.source) if mission.source else None
        if src is not None and src.exists():
            shutil.copyfile(src, log.directory / "mission.yaml")
    except OSError:
        pass
    meta = {"connect": args.connect, "scenario": scenario_arg if args.connect is None else None,
            "emulator": args.connect is None, "lockstep": args.connect is None and not args.realtime,
            "seed": args.seed if args.connect is None else None}
    emulator = None
    if args.connect is None:
        port = free_udp_port()
        url = f"udpin:127.0.0.1:{port}"
        if args.emulator == "process" and not _emulator_module_available():
            console.event("python -m plant_emulator is not available: running the emulator in a thread")
            args.emulator = "thread"
        if args.emulator == "thread":
            emulator = ThreadEmulator(scenario_arg, port, seed=args.seed, lockstep=not args.realtime,
                                      signing_key=signing.key if signing is not None else None)
        else:
            emulator = Emulator(scenario_arg, port, seed=args.seed, lockstep=not args.realtime,
                                log_path=log.directory / "emulator.log", extra=args.emulator_arg,
                                signing_key=signing.key if signing is not None else None)
    else:
        url = args.connect
    link_cfg = LinkConfig(url=url, target_system=args.sysid, signing=signing,
                          position_source="odometry" if args.odometry else "local_position_ned",
                          position_mode=args.position_mode, truth=args.truth)
    session = FlySession(mission, link_cfg, cfg, log=log, on_event=console.event, on_status=console.status,
                            meta=meta)
    try:
        if emulator is not None:
            emulator.start()
            console.event(f"built-in emulator: {' '.join(emulator.cmd[1:])}")
        res = session.run()
    finally:
        rc = emulator.stop() if emulator is not None else None
        console.close()
    if isinstance(emulator, Emulator) and rc not in (None, 0, -signal.SIGTERM):
        console.event(f"the built-in emulator exited with code {rc}; see {emulator.log_path}")
    summary_path = None
    if args.summary:
        summary_path = Path(args.summary)
        try:
            summary_path.parent.mkdir(parents=True, exist_ok=True)
            summary_path.write_text(json.dumps(res.summary, indent=2) + "\n")
        except OSError as e:
            console.event(f"cannot write {summary_path}: {e}")
    _print_summary(console, res, summary_path)
    return int(res.exit_code)


def main(argv: list[str] | None = None) -> int:
    """``python -m offboard.fly MISSION ...`` (the same as ``offboard fly``)."""
    ap = argparse.ArgumentParser(prog="offboard fly", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    add_arguments(ap)
    args = ap.parse_args(argv)
    return fly_main(args)


if __name__ == "__main__":
    sys.exit(main())
