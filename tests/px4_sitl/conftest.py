"""Fixtures for flights against a real PX4 v1.15 SITL (SIH quadrotor), booted by a runner script.

The runner boots PX4 headless around one command and tears it down (see docs/px4-sitl.md):

    RUNNER --px4 OUT [--wait-ready] [--keep-log FILE] [--param NAME=VALUE ...] -- CMD ARGS...

It is found through ``PX4_SITL_RUN`` (the script), else ``$PX4_SITL_OUT/run.sh``, else ``px4-sitl-run`` on
the PATH; the build through ``PX4_SITL_OUT`` (default ``~/px4-sitl``). Without either, every test here
skips with the reason. Each flight writes its summary.json, events.log, truth record, the daemon's output
and PX4's console into ``build/px4_sitl/<flight>/`` and prints a one-line figure summary; all lines are
also appended to ``build/px4_sitl/figures.jsonl`` and repeated at the end of the pytest run.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "build" / "px4_sitl"
URL = "udpin:0.0.0.0:14540"  # PX4 SITL's onboard link sends to 14540
FLIGHT_TIMEOUT_S = 420.0     # boot (~40 s) + flight + landing + teardown, with a wide margin
BUILD_CANDIDATES = ("PX4-Autopilot/build/px4_sitl_default", "build/px4_sitl_default", ".")

_FIGURE_LINES: list[str] = []


def px4_out() -> Path:
    return Path(os.environ.get("PX4_SITL_OUT", "~/px4-sitl")).expanduser()


def find_build(out: Path) -> Path | None:
    for rel in BUILD_CANDIDATES:
        b = out / rel
        if (b / "bin" / "px4").is_file() and (b / "etc").is_dir():
            return b
    return None


def find_runner(out: Path) -> Path | None:
    env = os.environ.get("PX4_SITL_RUN")
    if env:
        p = Path(env).expanduser()
        return p if p.is_file() else None
    if (out / "run.sh").is_file():
        return out / "run.sh"
    which = shutil.which("px4-sitl-run")
    return Path(which) if which else None


def offboard_cmd() -> list[str]:
    exe = Path(sys.executable).parent / "offboard"
    return [str(exe)] if exe.is_file() else [sys.executable, "-m", "offboard"]


_HELP: str | None = None


def fly_help() -> str:
    global _HELP
    if _HELP is None:
        r = subprocess.run([*offboard_cmd(), "fly", "--help"], capture_output=True, text=True, timeout=60)
        _HELP = r.stdout + r.stderr
    return _HELP


def require_options(*options: str) -> None:
    """Fail (not skip) when the daemon lacks an option these tests are written against."""
    text = fly_help()
    missing = [o for o in options if not re.search(rf"(^|[\s\[,]){re.escape(o)}\b", text)]
    if missing:
        pytest.fail(f"offboard fly has no {', '.join(missing)} (see `offboard fly --help`)", pytrace=False)


@dataclass
class Flight:
    """One `offboard fly` against a freshly booted PX4 SITL."""

    name: str
    mission: str
    params: tuple[str, ...]
    rate: float | None
    rc: int
    wall_s: float
    results: Path
    summary: dict[str, Any] | None
    events: str
    output: str
    cmd: list[str] = field(default_factory=list)

    def get(self, key: str, default: Any = None) -> Any:
        return (self.summary or {}).get(key, default)

    def event_lines(self) -> list[str]:
        return self.events.splitlines()

    def figures(self) -> dict[str, Any]:
        s = self.summary or {}
        keys = ("exit_code", "exit_name", "reason", "completed", "failsafe", "rms_position_error_m",
                "max_position_error_m", "truth_rms_position_error_m", "truth_max_position_error_m",
                "max_tilt_deg_after_takeoff", "rate_hz", "rate_hz_achieved", "stream_rates_hz",
                "delivered_rates_hz", "thrust_mismatch_absorbed_n", "loop_latency_p99_ms", "missed_period_share",
                "landing_drift_m", "truth_landing_drift_m")
        out: dict[str, Any] = {"flight": self.name, "mission": self.mission, "params": list(self.params),
                               "rate": self.rate, "rc": self.rc, "wall_s": round(self.wall_s, 1)}
        out.update({k: s.get(k) for k in keys})
        return out

    def line(self) -> str:
        s = self.summary or {}

        def cm(key: str) -> str:
            v = s.get(key)
            return f"{100 * v:.2f}" if isinstance(v, int | float) and math.isfinite(v) else "-"

        tilt = s.get("max_tilt_deg_after_takeoff")
        rates = s.get("stream_rates_hz") or s.get("delivered_rates_hz") or {}
        rates_txt = ", ".join(f"{k} {v:.0f}" for k, v in rates.items() if isinstance(v, int | float))
        extra = f" [{' '.join(self.params)}]" if self.params else ""
        rate = f" @{self.rate:g} Hz" if self.rate else ""
        return (f"{self.name}{extra}{rate}: rc {self.rc} {s.get('exit_name', '')}, RMS {cm('rms_position_error_m')} "
                f"cm, max {cm('max_position_error_m')} cm, truth RMS {cm('truth_rms_position_error_m')} cm max "
                f"{cm('truth_max_position_error_m')} cm, tilt "
                f"{f'{tilt:.2f}' if isinstance(tilt, int | float) else '-'} deg, failsafe {s.get('failsafe')}, "
                f"rate {fmt1(s.get('rate_hz_achieved'))} Hz, streams [{rates_txt}], {self.wall_s:.0f} s "
                f"({self.results.relative_to(ROOT)})")


class Px4Sitl:
    """Boots PX4 with the runner around one `offboard fly`, one flight at a time, and keeps the results."""

    def __init__(self, runner: Path, out: Path) -> None:
        self.runner = runner
        self.out = out
        self._cache: dict[tuple[Any, ...], Flight] = {}

    def fly(self, mission: str, *, params: Sequence[str] = (), rate: float | None = None, wait_ready: bool = True,
            name: str | None = None, daemon_args: Sequence[str] = ()) -> Flight:
        """Fly ``missions/<mission>.yaml`` once per distinct configuration (later calls reuse the flight)."""
        key = (mission, tuple(params), rate, wait_ready, tuple(daemon_args))
        if key in self._cache:
            return self._cache[key]
        mission_path = ROOT / "missions" / f"{mission}.yaml"
        if not mission_path.is_file():
            pytest.fail(f"no mission file {mission_path.relative_to(ROOT)}", pytrace=False)
        name = name or flight_name(mission, params, rate, wait_ready)
        results = RESULTS / name
        shutil.rmtree(results, ignore_errors=True)
        (results / "logs").mkdir(parents=True)
        runner = ["bash", str(self.runner), "--px4", str(self.out)]
        if wait_ready:
            runner.append("--wait-ready")
        runner += ["--keep-log", str(results / "px4-console.log")]
        for p in params:
            runner += ["--param", p]
        daemon = [*offboard_cmd(), "fly", str(mission_path), "--vehicle", "px4_sih_quadx", "--connect", URL,
                  "--truth", "--summary", str(results / "summary.json"), "--log", str(results / "logs"), "--quiet"]
        if rate is not None:
            daemon += ["--rate", f"{rate:g}"]
        daemon += list(daemon_args)
        cmd = [*runner, "--", *daemon]
        t0 = time.monotonic()
        rc, output = run_group(cmd, FLIGHT_TIMEOUT_S)
        wall = time.monotonic() - t0
        (results / "output.txt").write_text(" ".join(cmd) + "\n\n" + output)
        summary = None
        if (results / "summary.json").is_file():
            summary = json.loads((results / "summary.json").read_text())
        events = ""
        for log_dir in sorted((results / "logs").iterdir()):
            for f in log_dir.iterdir():
                if f.name == "events.log" or f.name.startswith("truth"):
                    shutil.copy2(f, results / f.name)
            if (log_dir / "events.log").is_file():
                events = (log_dir / "events.log").read_text()
        flight = Flight(name=name, mission=mission, params=tuple(params), rate=rate, rc=rc, wall_s=wall,
                        results=results, summary=summary, events=events, output=output, cmd=cmd)
        (results / "figures.json").write_text(json.dumps(flight.figures(), indent=2) + "\n")
        with (RESULTS / "figures.jsonl").open("a") as fh:
            fh.write(json.dumps({"time": datetime.now().isoformat(timespec="seconds"), **flight.figures()}) + "\n")
        line = flight.line()
        _FIGURE_LINES.append(line)
        print(line)
        self._cache[key] = flight
        return flight


def run_in_sitl(px4_sitl: Px4Sitl, out: Path, argv: Sequence[str], params: Sequence[str] = (),
                timeout_s: float = 600.0) -> dict[str, Any]:
    """Boot PX4 fresh (ready, its console kept in ``out``, ``params`` set) around ``argv``, a script that writes
    ``out/result.json``; its output goes to ``out/output.txt``. The result, with the runner's exit code as
    ``_rc``, or a failure naming the output."""
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    cmd = ["bash", str(px4_sitl.runner), "--px4", str(px4_sitl.out), "--wait-ready", "--keep-log",
           str(out / "px4-console.log")]
    for p in params:
        cmd += ["--param", p]
    cmd += ["--", *argv]
    rc, output = run_group(cmd, timeout_s)
    (out / "output.txt").write_text(" ".join(cmd) + "\n\n" + output)
    res_path = out / "result.json"
    if not res_path.is_file():
        pytest.fail(f"{out.name}: no result (rc {rc}); see {out / 'output.txt'}", pytrace=False)
    res = json.loads(res_path.read_text())
    res["_rc"] = rc
    return res


def fmt1(v: Any) -> str:
    return f"{v:.1f}" if isinstance(v, int | float) and math.isfinite(v) else "-"


def flight_name(mission: str, params: Sequence[str], rate: float | None, wait_ready: bool) -> str:
    parts = [mission]
    parts += [re.sub(r"[^A-Za-z0-9_.=-]", "_", p) for p in params]
    if rate is not None:
        parts.append(f"rate{rate:g}")
    if not wait_ready:
        parts.append("boot")
    return "-".join(parts)


def run_group(cmd: list[str], timeout: float) -> tuple[int, str]:
    """Run cmd in its own session; on timeout TERM it (the runner then tears PX4 down), KILL after 30 s."""
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=timeout)
        return proc.returncode, out
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)
        try:
            out, _ = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, _ = proc.communicate()
        return -1, (out or "") + f"\n[timeout after {timeout:.0f} s]"


@pytest.fixture(scope="session")
def px4_sitl() -> Iterator[Px4Sitl]:
    """The PX4 SITL runner, or a skip saying what is missing."""
    out = px4_out()
    if find_build(out) is None:
        pytest.skip(f"PX4 v1.15 SITL not built under {out} (set PX4_SITL_OUT; see docs/px4-sitl.md)")
    runner = find_runner(out)
    if runner is None:
        pytest.skip("PX4 SITL runner not found (set PX4_SITL_RUN=/path/to/run.sh; see docs/px4-sitl.md)")
    RESULTS.mkdir(parents=True, exist_ok=True)
    yield Px4Sitl(runner, out)


@pytest.fixture
def fly(px4_sitl: Px4Sitl) -> Callable[..., Flight]:
    """``fly(mission, params=(), rate=None, wait_ready=True)`` -> Flight (after checking the daemon's options)."""

    def _fly(mission: str, **kw: Any) -> Flight:
        require_options("--truth", *(["--wait-s"] if "--wait-s" in kw.get("daemon_args", ()) else []))
        return px4_sitl.fly(mission, **kw)

    return _fly


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if _FIGURE_LINES:
        terminalreporter.section("PX4 SITL figures")
        for line in _FIGURE_LINES:
            terminalreporter.write_line(line)
