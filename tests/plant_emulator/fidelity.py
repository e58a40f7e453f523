"""Analysis helpers for rate-step recordings (PX4 SITL's, or the emulator's replaying the same setpoints).

A recording is a list of rows (mappings; values are strings from a CSV or numbers) with the columns of
``bench/px4_rate_steps.py``: ``msg`` (``ATTITUDE_QUATERNION`` or ``LOCAL_POSITION_NED``; rows without a
``msg`` count as ATTITUDE_QUATERNION), ``rx`` (receive time, wall s), ``t`` (vehicle time, s), ``phase``,
``sp_p, sp_q, sp_r`` (commanded body rates, rad/s FRD), ``sp_thrust`` (0..1), ``p, q, r`` (measured body
rates, rad/s) and ``qw, qx, qy, qz``. Only ``t``, ``sp_*`` and ``p, q, r`` are needed for the step figures.

Definitions (``step_metrics``):

- a *step* is a change of ``sp_p``, ``sp_q`` or ``sp_r`` between consecutive attitude rows; its instant
  ``t0`` is the time of the first row recorded with the new setpoint (``bench/px4_rate_steps.py`` sends it
  when it starts labelling rows with it), and it lasts until the next change of any axis' setpoint or of
  the phase, at most ``max_window_s`` (1 s);
- the *pre-step value* ``pre`` is the mean measured rate over the ``pre_window_s`` (0.1 s) before ``t0``
  (at least the last row: a single sample would carry the gyro noise, 0.02-0.09 rad/s in PX4 SITL); the
  step *amplitude* is ``sp_to - pre``, so that the response is measured from where the rate actually was;
- ``t63_s`` / ``t90_s``: from ``t0`` to the first row within the step whose ``(rate - pre) / amplitude``
  reaches 0.63 / 0.90 (None if it never does);
- ``peak``: the measured rate furthest in the step's direction within the step, at ``t_peak_s`` after
  ``t0``; ``peak_ratio`` = ``(peak - pre) / amplitude`` (above 1: overshoot); ``peak_ratio_smooth``: the
  same on a centred 5-sample moving mean of the rate (PX4 SITL's gyro noise is 0.02-0.09 rad/s);
- ``cross_max``: the largest |rate| of the other two axes within the step (coupling);
- ``roll``, ``pitch``, ``yaw``: the first step of that axis (from rest, 0 -> +1 rad/s in the protocol).

``hover_noise`` gives the mean and standard deviation of p, q, r over the ``hover_noise`` phase (after
its first second); ``delivered_rates`` gives, per stream, messages per second of receive time and of
vehicle time, and the median interval.
"""

from __future__ import annotations

import csv
import gzip
import io
import json
import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

AQ = "ATTITUDE_QUATERNION"
LPN = "LOCAL_POSITION_NED"
AXES = (("roll", "p"), ("pitch", "q"), ("yaw", "r"))
Row = Mapping[str, Any]


def load_rows(path: str | Path) -> list[dict[str, str]]:
    """Rows of a recording CSV (gzipped when the name ends in ``.gz``)."""
    p = Path(path)
    data = gzip.decompress(p.read_bytes()) if p.suffix == ".gz" else p.read_bytes()
    return list(csv.DictReader(io.StringIO(data.decode())))


def attitude_rows(rows: Iterable[Row]) -> list[Row]:
    """The ATTITUDE_QUATERNION rows (rows without a ``msg`` column count as such), in order."""
    return [r for r in rows if r.get("msg", AQ) in (AQ, "", None)]


def _col(rows: Sequence[Row], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows], dtype=float)


def _opt(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def step_events(rows: Sequence[Row]) -> list[dict[str, Any]]:
    """Setpoint changes of the body-rate axes: index of the first row with the new value, axis, from, to."""
    att = attitude_rows(rows)
    events: list[dict[str, Any]] = []
    for axis, key in AXES:
        sp = _col(att, "sp_" + key)
        for i in np.flatnonzero(np.diff(sp) != 0.0) + 1:
            events.append({"index": int(i), "axis": axis, "from": float(sp[i - 1]), "to": float(sp[i])})
    events.sort(key=lambda e: (e["index"], e["axis"]))
    return events


def _step_figures(att: Sequence[Row], t: np.ndarray, rates: dict[str, np.ndarray], ev: dict[str, Any],
                  end: int, pre_window_s: float) -> dict[str, Any]:
    i0 = ev["index"]
    key = dict(AXES)[ev["axis"]]
    x = rates[key]
    t0 = float(t[i0])
    i_pre = min(int(np.searchsorted(t, t0 - pre_window_s - 1e-9, side="left")), i0 - 1)
    pre = float(np.mean(x[i_pre:i0]))
    amp = ev["to"] - pre
    seg = slice(i0, max(end, i0 + 1))
    xs, ts = x[seg], np.round(t[seg] - t0, 6)  # the recorded times have 1 ms resolution
    out: dict[str, Any] = {"axis": ev["axis"], "phase": str(att[i0].get("phase", "")), "t0": t0,
                           "sp_from": ev["from"], "sp_to": ev["to"], "pre": pre, "amplitude": float(amp),
                           "duration_s": round(float(t[end] - t0), 6) if end < len(t) else float(ts[-1])}
    if amp == 0.0:
        out.update(t63_s=None, t90_s=None, peak=None, peak_ratio=None, t_peak_s=None, peak_ratio_smooth=None)
    else:
        frac = (xs - pre) / amp
        for name, level in (("t63_s", 0.63), ("t90_s", 0.90)):
            hit = np.flatnonzero(frac >= level)
            out[name] = float(ts[hit[0]]) if hit.size else None
        k = int(np.argmax(frac))
        out.update(peak=float(xs[k]), peak_ratio=float(frac[k]), t_peak_s=float(ts[k]))
        # the same on a centred 5-sample moving mean (less sensitive to the gyro noise); edges use what exists
        lo, hi = max(0, i0 - 2), min(len(x), (end if end > i0 else i0 + 1) + 2)
        sm = np.convolve(x[lo:hi], np.ones(5) / 5.0, mode="same")[i0 - lo:i0 - lo + len(xs)]
        out["peak_ratio_smooth"] = float(np.max((sm - pre) / amp))
    others = [rates[k2][seg] for _, k2 in AXES if k2 != key]
    out["cross_max"] = float(max(np.max(np.abs(o)) for o in others))
    return out


def step_responses(rows: Sequence[Row], max_window_s: float = 1.0, pre_window_s: float = 0.1) -> list[dict[str, Any]]:
    """Figures of every body-rate step, in time order (see the module's definitions)."""
    att = attitude_rows(rows)
    if len(att) < 2:
        return []
    t = _col(att, "t")
    rates = {k: _col(att, k) for _, k in AXES}
    events = step_events(att)
    # a step lasts until the next change of any axis' setpoint or of the phase, at most max_window_s
    phases = [r.get("phase", "") for r in att]
    bounds = {e["index"] for e in events} | {i for i in range(1, len(att)) if phases[i] != phases[i - 1]}
    change_idx = sorted(bounds)
    out = []
    for ev in events:
        later = [i for i in change_idx if i > ev["index"]]
        end = later[0] if later else len(att)
        end = min(end, int(np.searchsorted(t, t[ev["index"]] + max_window_s, side="right")))
        out.append(_step_figures(att, t, rates, ev, end, pre_window_s))
    return out


def hover_noise(rows: Sequence[Row], phase: str = "hover_noise", skip_s: float = 1.0,
                t_range: tuple[float, float] | None = None) -> dict[str, Any] | None:
    """Mean and standard deviation (ddof 1) of p, q, r in hover: over ``phase`` after its first ``skip_s``
    seconds, or over ``t_range`` (vehicle time) when given. None if there are fewer than 10 samples."""
    att = attitude_rows(rows)
    if t_range is None:
        att = [r for r in att if r.get("phase") == phase]
        if not att:
            return None
        t_start = float(att[0]["t"]) + skip_s
        t_range = (t_start, math.inf)
    sel = [r for r in att if t_range[0] <= float(r["t"]) <= t_range[1]]
    if len(sel) < 10:
        return None
    t = _col(sel, "t")
    out: dict[str, Any] = {"samples": len(sel), "duration_s": float(t[-1] - t[0])}
    for _, k in AXES:
        x = _col(sel, k)
        out[f"{k}_mean"] = float(np.mean(x))
        out[f"{k}_std"] = float(np.std(x, ddof=1))
    return out


def delivered_rates(rows: Sequence[Row]) -> dict[str, dict[str, Any]]:
    """Per stream (``msg``): messages per second of receive time (``hz``, when ``rx`` is recorded) and of
    vehicle time (``hz_vehicle``), the median interval in vehicle time and the count."""
    by_msg: dict[str, list[Row]] = {}
    for r in rows:
        by_msg.setdefault(str(r.get("msg") or AQ), []).append(r)
    out: dict[str, dict[str, Any]] = {}
    for name, rs in sorted(by_msg.items()):
        n = len(rs)
        if n < 2:
            continue
        t = _col(rs, "t")
        d: dict[str, Any] = {"count": n}
        if all(str(r.get("rx", "")) not in ("", "None") for r in rs):
            rx = _col(rs, "rx")
            d["hz"] = _opt((n - 1) / (rx[-1] - rx[0])) if rx[-1] > rx[0] else None
        span = float(t[-1] - t[0])
        d["hz_vehicle"] = _opt((n - 1) / span) if span > 0 else None
        dt = np.diff(t)
        d["median_interval_ms"] = float(np.median(dt) * 1e3)
        d["repeated_timestamps"] = int(np.sum(dt == 0.0))
        out[name] = d
    return out


def step_metrics(rows: Sequence[Row]) -> dict[str, Any]:
    """Every figure of a recording: the steps (``steps``, and ``roll``/``pitch``/``yaw`` for each axis'
    first step), ``hover`` (``hover_noise``, or None) and ``delivered_hz`` (``delivered_rates``)."""
    rows = list(rows)
    steps = step_responses(rows)
    out: dict[str, Any] = {"steps": steps}
    for axis, _ in AXES:
        out[axis] = next((s for s in steps if s["axis"] == axis), None)
    out["hover"] = hover_noise(rows)
    out["delivered_hz"] = delivered_rates(rows)
    return out


def setpoint_changes(rows: Sequence[Row]) -> list[dict[str, Any]]:
    """The setpoint schedule of a recording, for a replay: (t, phase, sp_p, sp_q, sp_r, sp_thrust) at each
    attitude row where the setpoint or the phase changes."""
    out: list[dict[str, Any]] = []
    prev: tuple[Any, ...] | None = None
    for r in attitude_rows(rows):
        cur = (r.get("phase", ""), float(r["sp_p"]), float(r["sp_q"]), float(r["sp_r"]), float(r["sp_thrust"]))
        if cur != prev:
            out.append({"t": float(r["t"]), "phase": cur[0], "sp_p": cur[1], "sp_q": cur[2], "sp_r": cur[3],
                        "sp_thrust": cur[4]})
            prev = cur
    return out


def _fmt(x: float | None, scale: float = 1.0, digits: int = 3) -> str:
    return "-" if x is None else f"{x * scale:.{digits}f}"


def format_metrics(m: Mapping[str, Any]) -> str:
    """A short human-readable table of ``step_metrics``' figures."""
    lines = ["step               t63 [ms]  t90 [ms]  peak [rad/s]  peak ratio  (smoothed)  t_peak [ms]  cross max"]
    for s in m["steps"]:
        label = f"{s['axis']} {s['sp_from']:+g}->{s['sp_to']:+g}"
        lines.append(f"{label:<18} {_fmt(s['t63_s'], 1e3, 1):>8}  {_fmt(s['t90_s'], 1e3, 1):>8}  "
                     f"{_fmt(s['peak']):>12}  {_fmt(s['peak_ratio']):>10}  {_fmt(s['peak_ratio_smooth']):>10}  "
                     f"{_fmt(s['t_peak_s'], 1e3, 1):>11}  "
                     f"{_fmt(s['cross_max']):>9}")
    h = m.get("hover")
    if h:
        lines.append(f"hover ({h['samples']} samples, {h['duration_s']:.1f} s): std p {h['p_std']:.5f}, "
                     f"q {h['q_std']:.5f}, r {h['r_std']:.5f} rad/s")
    for name, d in m.get("delivered_hz", {}).items():
        lines.append(f"{name}: {_fmt(d.get('hz'), 1, 1)} Hz received, {_fmt(d.get('hz_vehicle'), 1, 1)} Hz in "
                     f"vehicle time, median interval {d['median_interval_ms']:.1f} ms, {d['count']} messages")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m tests.plant_emulator.fidelity FILE.csv[.gz] ... [--json]``: print each file's figures."""
    args = sys.argv[1:] if argv is None else argv
    as_json = "--json" in args
    for path in (a for a in args if a != "--json"):
        m = step_metrics(load_rows(path))
        print(f"== {path}")
        print(json.dumps(m, indent=2) if as_json else format_metrics(m))
    return 0


if __name__ == "__main__":
    sys.exit(main())
