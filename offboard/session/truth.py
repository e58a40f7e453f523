"""PX4 SIH's ground truth (HIL_STATE_QUATERNION) beside the estimate: its frame, its log rows and the
tracking error it gives (``--truth``)."""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable

import numpy as np

__all__ = ["SidewaysDrift", "TruthRecorder", "euler_deg", "truth_tracking_error"]


class SidewaysDrift:
    """How far a descent went sideways: the largest horizontal distance (m) of the positions added from the
    first one (None before any)."""

    def __init__(self) -> None:
        self._start: tuple[float, float] | None = None
        self.max_m: float | None = None

    def add(self, x: float, y: float) -> None:
        if self._start is None:
            self._start, self.max_m = (x, y), 0.0
        else:
            self.max_m = max(self.max_m, math.hypot(x - self._start[0], y - self._start[1]))


def euler_deg(q) -> tuple[float, float, float]:
    """Roll, pitch, yaw (ZYX Euler angles, deg) of a (w, x, y, z) body -> NED quaternion."""
    w, x, y, z = (float(c) for c in q)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw)


def truth_tracking_error(truth_t, truth_p, ref_t, ref_p) -> tuple[float | None, float | None, int]:
    """RMS and max of |truth - reference| over the truth samples inside the reference's time span, the
    reference (at its own times, e.g. the control ticks) linearly interpolated at the truth times. Pure.
    Returns (rms, max, samples used); (None, None, 0) when no truth sample falls in the span. Non-finite
    samples are skipped."""
    if len(ref_t) == 0 or len(truth_t) == 0:
        return None, None, 0
    rt = np.asarray(ref_t, dtype=float)
    rp = np.asarray(ref_p, dtype=float).reshape(-1, 3)
    tt = np.asarray(truth_t, dtype=float)
    tp = np.asarray(truth_p, dtype=float).reshape(-1, 3)
    order = np.argsort(rt, kind="stable")
    rt, rp = rt[order], rp[order]
    inside = (tt >= rt[0]) & (tt <= rt[-1]) & np.all(np.isfinite(tp), axis=1) & np.isfinite(tt)
    if not np.any(inside):
        return None, None, 0
    tt, tp = tt[inside], tp[inside]
    ref = np.column_stack([np.interp(tt, rt, rp[:, i]) for i in range(3)])
    e = np.linalg.norm(tp - ref, axis=1)
    return float(np.sqrt(np.mean(e * e))), float(np.max(e)), int(len(e))


def _clean(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


class TruthRecorder:
    """The truth samples of one flight (or engagement), in the mission frame once its origin is set.

    ``set_home`` fixes the truth's frame at the true position of the moment the flight's frame is fixed
    (arming for ``fly``, the engagement for ``serve``); ``z_up`` is how far the mission origin is above that
    point (the take-off altitude for ``fly``, 0 for ``serve``). Samples before it are logged relative to
    the first truth sample. ``add_reference`` keeps the reference over the error window, to score it.
    """

    def __init__(self, requested: bool, event: Callable[[str], None]) -> None:
        self.requested = bool(requested)
        self._event = event
        self._note_done = False
        self.last = None  # newest TruthSample
        self.home: np.ndarray | None = None
        self.z_up = 0.0
        self.received = 0
        self.t = array("d")
        self.p = array("d")
        self.ref_t = array("d")
        self.ref_p = array("d")
        self.land_drift = SidewaysDrift()

    def note(self, why: str) -> None:
        """Say once that the flight goes on without the truth."""
        if self._note_done:
            return
        self._note_done = True
        self._event(f"truth: {why}; flying on without ground truth (truth_* summary keys null unless it "
                    "arrives later)")

    def set_home(self, z_up: float, what: str = "arming point") -> None:
        if self.last is not None:
            self.home = np.array(self.last.ned, dtype=float)
            self.z_up = float(z_up)
            self._event(f"truth: {what} at {np.round(self.home, 3).tolist()} m from the first truth sample (lat "
                        f"{self.last.lat_deg:.7f}, lon {self.last.lon_deg:.7f}, alt {self.last.alt_m:.3f} m)")
        elif self.requested:
            self.note(f"no HIL_STATE_QUATERNION before the {what}: no truth frame, truth errors not computed")

    def add(self, ts, phase: str, log, landing: bool) -> None:
        """One truth sample: kept in the mission frame (once the home is set) and logged."""
        self.received += 1
        self.last = ts
        home = self.home
        rel = ts.ned - home if home is not None else ts.ned
        if home is not None:
            self.t.append(ts.t)
            self.p.extend((float(rel[0]), float(rel[1]), float(rel[2]) + self.z_up))
            if landing:
                self.land_drift.add(float(rel[0]), float(rel[1]))
        if log is not None:
            roll, pitch, yaw = euler_deg(ts.q)
            log.truth_row([ts.t, phase, "arming" if home is not None else "first", *rel.tolist(),
                           *ts.velocity.tolist(), roll, pitch, yaw, *ts.rates.tolist()])

    def add_reference(self, t: float, rp) -> None:
        self.ref_t.append(t)
        self.ref_p.extend((float(rp[0]), float(rp[1]), float(rp[2])))

    def summary(self) -> dict:
        """Tracking error against the truth over the window of ``rms_position_error_m``."""
        out: dict = {"truth_requested": self.requested, "truth_samples_received": self.received,
                     "truth_rms_position_error_m": None, "truth_max_position_error_m": None,
                     "truth_samples": None}
        if not self.received:
            return out
        rms, mx, n = truth_tracking_error(self.t, self.p, self.ref_t, self.ref_p)
        out.update(truth_rms_position_error_m=_clean(rms), truth_max_position_error_m=_clean(mx), truth_samples=n)
        return out
