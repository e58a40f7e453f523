"""Per-flight logs: a CSV of every control step, an event log and the summary JSON (stdlib only).

Layout of one flight's directory (``<root>/<YYYYmmdd-HHMMSS>-<mission>[-N]/``):

``flight.csv``
    One row per control step (see :data:`CSV_COLUMNS`), flushed at least every ``flush_interval_s``
    (1 s) so that a crash loses at most a second. Times are the vehicle's clock. Positions are NED
    metres in the *mission frame*: the origin is the arming position raised by the take-off altitude,
    so the reference columns are the mission's own coordinates (``ref_*``), and ``err_m`` is
    ``|position - reference|``. Empty cells mean "not available" (e.g. no IMU sample, no setpoint sent).
``truth.csv``
    Only with ``offboard fly --truth`` and when PX4 sends HIL_STATE_QUATERNION (SIH's ground truth): one
    row per truth sample (see :data:`TRUTH_COLUMNS`), flushed like ``flight.csv``. ``north/east/down`` are
    metres relative to the true position at arming (``origin`` = ``arming``); rows written before arming
    are relative to the first truth sample (``origin`` = ``first``), the vehicle standing still.
``events.log``
    One line per event (phase changes, commands and their results, PX4 status texts, failsafes):
    ``<wall ISO time> t=<vehicle s> <text>``, flushed on every line.
``summary.json``
    Written at the end by :meth:`FlightLog.write_summary` (see :class:`SummaryAccumulator`).
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

LATENCY_BIN_S = 1e-5  # the summary's latency histogram: 10 us bins ...
LATENCY_BINS = 10_000  # ... up to 100 ms (longer ones share the last bin; the maximum is kept exactly)
SUMMARY_SKIP_S = 0.5  # error figures over t >= 0.5 s of the mission, as in offboard.simulate

CSV_COLUMNS: tuple[str, ...] = (
    "t",  # vehicle time, s
    "t_mission",  # s since the mission trajectory started (empty outside the mission phase)
    "phase",  # prestream | takeoff | mission | land | touchdown | ...
    "mode",  # PX4 mode name from the heartbeat (e.g. OFFBOARD, AUTO.LOITER)
    "armed",  # 0 / 1
    "x", "y", "z",  # m NED, mission frame
    "vx", "vy", "vz",  # m/s NED
    "qw", "qx", "qy", "qz",  # attitude body FRD -> NED
    "p", "q", "r",  # measured body rates rad/s FRD
    "ax", "ay", "az",  # m/s^2 NED from HIGHRES_IMU (R f + g e_z)
    "ref_x", "ref_y", "ref_z",  # reference position, mission frame
    "ref_vx", "ref_vy", "ref_vz",  # reference velocity
    "sp_p", "sp_q", "sp_r",  # commanded body rates rad/s FRD
    "thrust_n",  # commanded collective thrust, N
    "thrust_norm",  # the same through the vehicle's thrust model, 0..1 (what went on the wire)
    "sigma_x", "sigma_y", "sigma_z",  # sigma_hat_v, m/s^2
    "z_tilde",  # max |z~| of the predictor
    "err_m",  # |position - reference|
    "latency_ms",  # telemetry received -> setpoint sent, wall clock
    "pos_age_ms",  # age of the position sample at this step, vehicle clock
    "pos_source",  # new (sample not used before) | predicted (last sample propagated with the IMU) | held
    "vbias_x", "vbias_y", "vbias_z",  # the velocity observer's bias b^, m/s (vx - vbias is what the law used)
    "px4_sp_p", "px4_sp_q", "px4_sp_r",  # PX4's own rate setpoint (ATTITUDE_TARGET), rad/s: serve and shadow only
    "px4_thrust",  # PX4's own normalized collective thrust (ATTITUDE_TARGET) in Position mode, 0..1
)  # fmt: skip

TRUTH_COLUMNS: tuple[str, ...] = (
    "t",  # vehicle time the sample is stamped with, s (PX4 SIH sends time_usec = 0: the newest vehicle time)
    "phase",
    "origin",  # first: relative to the first truth sample (before arming) | arming: to the arming point
    "north", "east", "down",  # m, true position (flat earth from lat/lon/alt) relative to the origin
    "vn", "ve", "vd",  # m/s NED, true velocity
    "roll_deg", "pitch_deg", "yaw_deg",  # true attitude (ZYX Euler angles of the quaternion)
    "p", "q", "r",  # true body rates, rad/s FRD
)  # fmt: skip


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return f"{v:.6g}"
    return str(v).replace(",", ";")


def unique_dir(root: Path, name: str) -> Path:
    """``root/<timestamp>-<name>``, suffixed ``-2``, ``-3``... if it exists; created."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in name) or "flight"
    base = root / f"{stamp}-{safe}"
    p, k = base, 1
    while True:
        try:
            p.mkdir(parents=True, exist_ok=False)
            return p
        except FileExistsError:
            k += 1
            p = base.with_name(f"{base.name}-{k}")


class LogWriteError(OSError):
    """The flight log cannot be written (no space, read-only or missing directory)."""


class EventLog:
    """A service's own ``events.log`` (``offboard serve``: its engagements have their own flight logs
    beside it) and its ``summary.json``. Writes never raise after the constructor; :attr:`failed` says why."""

    def __init__(self, directory: str | os.PathLike) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.path = self.directory / "events.log"
        self.failed: str | None = None
        try:
            self._f = open(self.path, "a", buffering=1)
        except OSError as e:
            raise LogWriteError(e.errno, f"cannot write {self.path}: {e.strerror or e}") from e
        self.closed = False

    def event(self, text: str, t_vehicle: float | None = None) -> None:
        if self.closed:
            return
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S") + f".{int(time.time() * 1000) % 1000:03d}"
        tv = f"{t_vehicle:.3f}" if t_vehicle is not None and math.isfinite(t_vehicle) else "-"
        try:
            self._f.write(f"{stamp} t={tv} {text}\n")
        except OSError as e:
            if self.failed is None:
                self.failed = f"events.log: {e.strerror or e}"

    def write_summary(self, summary: dict) -> Path:
        path = self.directory / "summary.json"
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
        os.replace(tmp, path)
        return path

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self._f.close()
        except OSError:
            pass


class FlightLog:
    """Writes one flight's directory. Use as a context manager; safe to use after a failure.

    The files are created, and their headers written through to the disk (flush + fsync), in the
    constructor, so a directory that cannot be written or a full disk is a :class:`LogWriteError` before
    anything flies. A write that fails later (the disk filled up) raises nothing: :attr:`failed` says why
    (the first error), writing stops, and the flight session turns it into its safe action.
    """

    def __init__(self, root: str | os.PathLike, name: str = "flight", flush_interval_s: float = 1.0,
                 directory: str | os.PathLike | None = None) -> None:
        self.directory = Path(directory) if directory is not None else unique_dir(Path(root), name)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.directory / "flight.csv"
        self.truth_path = self.directory / "truth.csv"
        self.events_path = self.directory / "events.log"
        self.summary_path = self.directory / "summary.json"
        self.flush_interval_s = flush_interval_s
        self.failed: str | None = None
        self._csv = self._events = None
        try:
            self._csv = open(self.csv_path, "w", buffering=1 << 16, newline="")
            self._csv.write(",".join(CSV_COLUMNS) + "\n")
            self._events = open(self.events_path, "w", buffering=1)
            for f in (self._csv, self._events):
                f.flush()
                os.fsync(f.fileno())
        except OSError as e:
            for f in (self._csv, self._events):
                if f is not None:
                    try:
                        f.close()
                    except OSError:
                        pass
            raise LogWriteError(e.errno, f"cannot write the flight log in {self.directory}: {e.strerror or e}") from e
        self._last_flush = time.monotonic()
        self._truth = None  # truth.csv, opened at the first truth row
        self._truth_failed = False
        self._truth_flush = time.monotonic()
        self.rows = 0
        self.truth_rows = 0
        self.closed = False

    def _fail(self, what: str, e: OSError) -> None:
        if self.failed is None:
            self.failed = f"{what}: {e.strerror or e}"

    def row(self, values: Sequence) -> None:
        """One control step; ``values`` in :data:`CSV_COLUMNS` order (``None`` = empty cell)."""
        if self.closed or self.failed:
            return
        try:
            self._csv.write(",".join(map(_fmt, values)) + "\n")
            self.rows += 1
            now = time.monotonic()
            if now - self._last_flush >= self.flush_interval_s:
                self._csv.flush()
                if self._truth is not None:  # truth rows stop when the stream does: flush them with ours
                    self._truth.flush()
                    self._truth_flush = now
                self._last_flush = now
        except OSError as e:
            self._fail(self.csv_path.name, e)

    def truth_row(self, values: Sequence) -> None:
        """One ground-truth sample; ``values`` in :data:`TRUTH_COLUMNS` order. Opens truth.csv at the first."""
        if self.closed or self._truth_failed:
            return
        if self._truth is None:
            try:
                self._truth = open(self.truth_path, "w", buffering=1 << 14, newline="")
            except OSError:
                self._truth_failed = True  # the flight goes on without it
                return
            self._truth.write(",".join(TRUTH_COLUMNS) + "\n")
        try:
            self._truth.write(",".join(map(_fmt, values)) + "\n")
            self.truth_rows += 1
            now = time.monotonic()
            if now - self._truth_flush >= self.flush_interval_s:
                self._truth.flush()
                self._truth_flush = now
        except OSError:
            self._truth_failed = True  # the truth is a by-product: the flight goes on without it

    def flush(self) -> None:
        if not self.closed and not self.failed:
            try:
                self._csv.flush()
                self._events.flush()
                if self._truth is not None:
                    self._truth.flush()
            except OSError as e:
                self._fail("flush", e)
            self._last_flush = time.monotonic()

    def event(self, text: str, t_vehicle: float | None = None) -> None:
        if self.closed:
            return
        stamp = time.strftime("%Y-%m-%dT%H:%M:%S") + f".{int(time.time() * 1000) % 1000:03d}"
        tv = f"{t_vehicle:.3f}" if t_vehicle is not None and math.isfinite(t_vehicle) else "-"
        try:
            self._events.write(f"{stamp} t={tv} {text}\n")
        except OSError as e:
            self._fail(self.events_path.name, e)

    def check_free_space(self, need_bytes: float) -> None:
        """:class:`LogWriteError` if the log's file system has less than ``need_bytes`` free."""
        free = shutil.disk_usage(self.directory).free
        if free < need_bytes:
            raise LogWriteError(errno.ENOSPC, f"only {free / 1e6:.1f} MB free under {self.directory}; this "
                                f"flight's log needs about {need_bytes / 1e6:.1f} MB")

    def write_summary(self, summary: dict) -> Path:
        tmp = self.summary_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(summary, indent=2, default=_json_default) + "\n")
        os.replace(tmp, self.summary_path)
        return self.summary_path

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        for f in (self._csv, self._events, self._truth):
            if f is None:
                continue
            try:
                f.flush()
                os.fsync(f.fileno())
            except OSError:
                pass
            try:
                f.close()
            except OSError:  # a buffer the full disk still refuses
                pass

    def __enter__(self) -> FlightLog:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _json_default(o):
    if hasattr(o, "tolist"):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    return str(o)


def _norm(v: Iterable[float]) -> float:
    return math.sqrt(sum(x * x for x in v))


def _clean(x: float | None) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass
class SummaryAccumulator:
    """Accumulates the summary figures step by step, in constant memory (a flight of any length): the
    latencies go into a histogram of 10 us bins up to 100 ms (percentiles to within a bin; the maximum
    exact).

    The control-core keys (``rms_position_error_m``, ``max_position_error_m`` over ``t_mission >= 0.5 s``;
    ``max_thrust_n``, ``max_body_rate_rad_s``, ``max_sigma_v`` (largest |sigma_hat|), ``max_z_tilde`` over
    the mission) match ``offboard simulate``'s. The thrust-mismatch figures say how much the adaptation
    absorbed: in hover sigma_hat_z balances kappa_hat T, so ``mean(sigma_hat_z) - g`` (m/s^2) is the
    acceleration the nominal thrust model got wrong, ``* m_hat`` the newtons, and the ratio to g the
    fraction of the nominal hover thrust. They are None (and so is ``max_sigma_v``) for a controller that
    does not adapt (``adaptive`` False: pid, backstepping), whose sigma means nothing of the kind.
    """

    gravity: float = 9.81
    mass_hat_kg: float = 1.0
    adaptive: bool = True
    skip_s: float = SUMMARY_SKIP_S
    n_err: int = 0
    sum_err2: float = 0.0
    max_err: float = 0.0
    n_mission: int = 0
    max_thrust_n: float = 0.0
    max_body_rate: float = 0.0
    max_sigma: float = 0.0
    max_z_tilde: float = 0.0
    sum_sigma_z: float = 0.0
    sum_thrust_norm: float = 0.0
    sum_thrust_n: float = 0.0
    latency_counts: list[int] = field(default_factory=lambda: [0] * (LATENCY_BINS + 1))
    latency_n: int = 0
    latency_max_s: float = 0.0
    t_first: float | None = None
    t_last: float | None = None
    steps: int = 0  # control steps with a setpoint sent (all phases)
    missed_periods: int = 0
    max_tilt_deg: float = 0.0  # over the same mission window as the error figures
    n_tilt: int = 0

    def step(self, t: float, latency_s: float | None) -> None:
        """Any control step that sent a setpoint (all phases): rate and latency figures."""
        if self.t_first is None:
            self.t_first = t
        self.t_last = t
        self.steps += 1
        if latency_s is not None and math.isfinite(latency_s):
            k = min(max(int(latency_s / LATENCY_BIN_S), 0), LATENCY_BINS)
            self.latency_counts[k] += 1
            self.latency_n += 1
            self.latency_max_s = max(self.latency_max_s, latency_s)

    def latency_percentile_s(self, q: float) -> float | None:
        """The q-th percentile (0..100) of the latencies: the middle of its bin, at most the maximum."""
        if not self.latency_n:
            return None
        want = max(1, math.ceil(self.latency_n * q / 100.0))
        seen = 0
        for k, c in enumerate(self.latency_counts):
            seen += c
            if seen >= want:
                return min((k + 0.5) * LATENCY_BIN_S, self.latency_max_s)
        return self.latency_max_s

    def mission_step(self, t_mission: float, error: Sequence[float], thrust_n: float, thrust_norm: float,
                     body_rates: Sequence[float], sigma_hat: Sequence[float], z_tilde: float,
                     tilt_deg: float | None = None) -> bool:
        """A step of the mission phase: tracking and controller figures. ``tilt_deg``: the daemon's own
        attitude estimate's tilt. Returns whether the step is in the error window (``t_mission >= skip_s``).
        """
        self.n_mission += 1
        self.max_thrust_n = max(self.max_thrust_n, float(thrust_n))
        self.max_body_rate = max(self.max_body_rate, max(abs(float(w)) for w in body_rates))
        self.max_sigma = max(self.max_sigma, _norm(sigma_hat))
        self.max_z_tilde = max(self.max_z_tilde, abs(float(z_tilde)))
        self.sum_sigma_z += float(sigma_hat[2])
        self.sum_thrust_norm += float(thrust_norm)
        self.sum_thrust_n += float(thrust_n)
        if t_mission >= self.skip_s:
            e = _norm(error)
            self.n_err += 1
            self.sum_err2 += e * e
            self.max_err = max(self.max_err, e)
            if tilt_deg is not None and math.isfinite(tilt_deg):
                self.n_tilt += 1
                self.max_tilt_deg = max(self.max_tilt_deg, float(tilt_deg))
            return True
        return False

    def result(self) -> dict:
        lat = self.latency_n > 0
        span = (self.t_last - self.t_first) if self.t_first is not None and self.t_last is not None else 0.0
        rate = (self.steps - 1) / span if span > 0 and self.steps > 1 else None
        out = {
            "rms_position_error_m": _clean(math.sqrt(self.sum_err2 / self.n_err)) if self.n_err else None,
            "max_position_error_m": _clean(self.max_err) if self.n_err else None,
            "max_thrust_n": _clean(self.max_thrust_n) if self.n_mission else None,
            "max_body_rate_rad_s": _clean(self.max_body_rate) if self.n_mission else None,
            "max_sigma_v": _clean(self.max_sigma) if self.n_mission and self.adaptive else None,
            "max_z_tilde": _clean(self.max_z_tilde) if self.n_mission else None,
            "rate_hz_achieved": _clean(rate),
            "loop_latency_p50_ms": _clean(self.latency_percentile_s(50) * 1e3) if lat else None,
            "loop_latency_p99_ms": _clean(self.latency_percentile_s(99) * 1e3) if lat else None,
            "loop_latency_max_ms": _clean(self.latency_max_s * 1e3) if lat else None,
            "control_steps": self.steps,
            "missed_periods": self.missed_periods,
            "missed_period_share": (self.missed_periods / (self.steps + self.missed_periods))
            if (self.steps + self.missed_periods) else None,
            "mission_steps": self.n_mission,
            "max_tilt_deg_after_takeoff": _clean(self.max_tilt_deg) if self.n_tilt else None,
        }
        if self.n_mission:
            mean_sz = self.sum_sigma_z / self.n_mission
            absorbed = mean_sz - self.gravity
            out.update({
                "sigma_z_mean_mps2": _clean(mean_sz) if self.adaptive else None,
                "thrust_mismatch_absorbed_mps2": _clean(absorbed) if self.adaptive else None,
                "thrust_mismatch_absorbed_n": _clean(absorbed * self.mass_hat_kg) if self.adaptive else None,
                "thrust_mismatch_absorbed_fraction": _clean(absorbed / self.gravity) if self.adaptive else None,
                "thrust_mean_n": _clean(self.sum_thrust_n / self.n_mission),
                "thrust_normalized_mean": _clean(self.sum_thrust_norm / self.n_mission),
            })
        return out
