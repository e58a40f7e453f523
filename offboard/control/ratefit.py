"""Fit a first-order-plus-dead-time (FOPDT) model of the autopilot's body-rate loop to a recording.

The offboard law commands body rates; what the autopilot's rate loop does with them (PX4's mc_rate_control
on the filtered gyro, the control allocation, the motors) is, seen from the companion, close to

    w(t) = K / (tau s + 1) e^{-L s} w_sp(t)                       per axis (roll, pitch, yaw)

with L the dead time from the telemetry sample the command was computed from to the first visible
response (it contains the MAVLink transport both ways, the rate loop's sampling and the gyro filter) and
tau the time constant of what follows. :func:`fit_rate_loop` finds (tau, L) per axis by least squares on
a recording of rate steps: the exact response of the model to the recorded, piecewise-constant set
point, compared with the measured rate at every telemetry sample.

Timing convention. A recording row holds a telemetry sample (stamped with the vehicle's clock) and the set
point in force when the row was received. A set point that changes between rows k and k+1 was sent at a
wall time between the arrival of those two samples; in the vehicle's clock that is, on average, the
midpoint of their stamps, which is also when the daemon would have sent a command computed from sample k
(it answers each sample on arrival) plus half a period. The fit therefore places each change at the
midpoint of the two stamps (``switch="midpoint"``; ``"sample"`` puts it at the first new row's stamp).

Pure numpy/scipy: arrays in, dataclasses out; no files (the CLI is bench/fit_rate_loop.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

AXIS_NAMES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class AxisFit:
    """The FOPDT fit of one axis.

    tau_s, delay_s: time constant and dead time (s); gain: K (1 unless fitted); offset: the measured
    rate's bias (rad/s, 0 unless fitted); rms_residual: RMS of measured - model (rad/s) over the window;
    n_samples: samples used; t63_s, t90_s: the model's 63 % and 90 % times of a step, L + tau and
    L + tau ln 10 (s).
    """

    axis: str
    tau_s: float
    delay_s: float
    gain: float
    offset: float
    rms_residual: float
    n_samples: int

    @property
    def t63_s(self) -> float:
        return self.delay_s + self.tau_s

    @property
    def t90_s(self) -> float:
        return self.delay_s + self.tau_s * float(np.log(10.0))


@dataclass(frozen=True)
class RateLoopFit:
    """FOPDT fits per axis (``axes`` keyed roll / pitch / yaw, only those fitted)."""

    axes: dict[str, AxisFit]

    def tau_s(self) -> tuple[float, ...]:
        return tuple(self.axes[a].tau_s for a in AXIS_NAMES if a in self.axes)

    def delay_s(self) -> tuple[float, ...]:
        return tuple(self.axes[a].delay_s for a in AXIS_NAMES if a in self.axes)


def switch_times(t: np.ndarray, sp: np.ndarray, switch: str = "midpoint") -> tuple[np.ndarray, np.ndarray, float]:
    """The set point's change times and steps from per-sample values.

    t (n,) s increasing; sp (n,) the set point in force at each sample. Returns (c, du, u0): the change
    times (m,), the steps du (m,) = new - old and the value before the first change.
    """
    t = np.asarray(t, dtype=float)
    sp = np.asarray(sp, dtype=float)
    if t.ndim != 1 or t.shape != sp.shape or t.size < 2:
        raise ValueError("t and sp must be 1-D arrays of the same length >= 2")
    if np.any(np.diff(t) <= 0):
        raise ValueError("t must be strictly increasing")
    if switch not in ("midpoint", "sample"):
        raise ValueError(f"switch must be 'midpoint' or 'sample', got {switch!r}")
    k = np.flatnonzero(np.diff(sp) != 0.0)  # change between samples k and k+1
    c = 0.5 * (t[k] + t[k + 1]) if switch == "midpoint" else t[k + 1]
    return c, sp[k + 1] - sp[k], float(sp[0])


def fopdt_response(
    t: np.ndarray,
    sp: np.ndarray,
    tau_s: float,
    delay_s: float,
    gain: float = 1.0,
    offset: float = 0.0,
    switch: str = "midpoint",
) -> np.ndarray:
    """The exact FOPDT output at the sample times ``t`` for the piecewise-constant set point ``sp``,
    starting at rest at gain * sp[0] (+ offset):

        y(t) = K u0 + sum_j K du_j (1 - exp(-(t - c_j - L) / tau)) [t > c_j + L] + offset.
    """
    if not (tau_s > 0 and delay_s >= 0):
        raise ValueError(f"need tau_s > 0 and delay_s >= 0, got {tau_s}, {delay_s}")
    t = np.asarray(t, dtype=float)
    c, du, u0 = switch_times(t, sp, switch)
    y = np.full(t.shape, gain * u0 + offset)
    for cj, dj in zip(c, du):
        s = t - cj - delay_s
        on = s > 0
        y[on] += gain * dj * (1.0 - np.exp(-s[on] / tau_s))
    return y


def fit_axis(
    t: np.ndarray,
    sp: np.ndarray,
    meas: np.ndarray,
    axis: str = "roll",
    *,
    fit_gain: bool = False,
    fit_offset: bool = False,
    switch: str = "midpoint",
    x0: tuple[float, float] = (0.04, 0.03),
) -> AxisFit:
    """Least-squares FOPDT fit of one axis: meas ~ fopdt_response(t, sp, tau, L[, K][, b]).

    t (n,) s, sp (n,) rad/s set point in force, meas (n,) rad/s measured. The window should start settled
    (the model starts at rest on sp[0]). tau in [1 ms, 5 s], L in [0, 0.5 s], K in [0.2, 5].
    """
    t = np.asarray(t, dtype=float)
    sp = np.asarray(sp, dtype=float)
    meas = np.asarray(meas, dtype=float)
    if meas.shape != t.shape:
        raise ValueError("meas must have the shape of t")
    if not np.any(np.diff(sp) != 0):
        raise ValueError(f"axis {axis}: the set point never changes; nothing to fit")
    ok = np.isfinite(meas)
    tt, uu, yy = t, sp, meas

    def unpack(p: np.ndarray) -> tuple[float, float, float, float]:
        i = 2
        K = 1.0
        b = 0.0
        if fit_gain:
            K, i = float(p[i]), i + 1
        if fit_offset:
            b = float(p[i])
        return float(np.exp(p[0])), float(p[1]), K, b

    def resid(p: np.ndarray) -> np.ndarray:
        tau, L, K, b = unpack(p)
        return (fopdt_response(tt, uu, tau, L, K, b, switch) - yy)[ok]

    best = None
    p_lo = [np.log(1e-3), 0.0] + ([0.2] if fit_gain else []) + ([-10.0] if fit_offset else [])
    p_hi = [np.log(5.0), 0.5] + ([5.0] if fit_gain else []) + ([10.0] if fit_offset else [])
    # the cost is piecewise smooth in L (samples cross the delayed switch times): start from a few L
    for L0 in (0.5 * x0[1], x0[1], 2.0 * x0[1], 4.0 * x0[1]):
        p0 = [np.log(x0[0]), min(L0, 0.49)] + ([1.0] if fit_gain else []) + ([0.0] if fit_offset else [])
        r = least_squares(resid, p0, bounds=(p_lo, p_hi), x_scale=[1.0, 0.01] + [0.1] * (len(p0) - 2),
                          diff_step=1e-4)
        if best is None or r.cost < best.cost:
            best = r
    tau, L, K, b = unpack(best.x)
    rms = float(np.sqrt(np.mean(resid(best.x) ** 2)))
    return AxisFit(axis, tau, L, K, b, rms, int(ok.sum()))


def fit_rate_loop(
    t: np.ndarray,
    sp: np.ndarray,
    meas: np.ndarray,
    *,
    fit_gain: bool = False,
    fit_offset: bool = False,
    switch: str = "midpoint",
) -> RateLoopFit:
    """FOPDT fit per axis of a rate-step recording.

    t (n,) s; sp (n, 3) the body-rate set point in force (roll, pitch, yaw rad/s); meas (n, 3) the measured
    body rates. Every axis whose set point changes is fitted on the whole record (the other axes' steps
    only add noise to it). Give a window that starts settled; :func:`step_windows` cuts one per axis.
    """
    sp = np.asarray(sp, dtype=float)
    meas = np.asarray(meas, dtype=float)
    if sp.ndim != 2 or sp.shape[1] != 3 or meas.shape != sp.shape:
        raise ValueError("sp and meas must be (n, 3)")
    axes = {}
    for i, name in enumerate(AXIS_NAMES):
        if np.any(np.diff(sp[:, i]) != 0):
            axes[name] = fit_axis(t, sp[:, i], meas[:, i], name, fit_gain=fit_gain, fit_offset=fit_offset,
                                  switch=switch, x0=(0.3 if name == "yaw" else 0.04, 0.03))
    if not axes:
        raise ValueError("no set-point change on any axis: nothing to fit")
    return RateLoopFit(axes)


def step_windows(t: np.ndarray, sp: np.ndarray, pre_s: float = 0.1) -> dict[str, np.ndarray]:
    """Boolean masks (n,) per axis: from ``pre_s`` before the axis' first set-point change to just before
    the next axis' first change (or the end). sp (n, 3)."""
    t = np.asarray(t, dtype=float)
    sp = np.asarray(sp, dtype=float)
    first = {}
    for i, name in enumerate(AXIS_NAMES):
        k = np.flatnonzero(np.diff(sp[:, i]) != 0)
        if k.size:
            first[name] = float(t[k[0] + 1])
    order = sorted(first, key=first.get)
    out = {}
    for j, name in enumerate(order):
        end = first[order[j + 1]] - pre_s if j + 1 < len(order) else np.inf
        out[name] = (t >= first[name] - pre_s) & (t < end)
    return out


def step_response_times(
    t: np.ndarray, sp: np.ndarray, meas: np.ndarray, levels: tuple[float, ...] = (0.63, 0.9),
    switch: str = "midpoint", smooth_samples: int = 1,
) -> dict[float, float]:
    """Times (s) after the first set-point change at which ``meas`` first reaches each fraction of that
    step, read off the record itself (no model). smooth_samples > 1 averages the measurement over a
    centred window first (the recording's noise crosses a level early otherwise). NaN when never reached
    before the next change."""
    t = np.asarray(t, dtype=float)
    sp = np.asarray(sp, dtype=float)
    y = np.asarray(meas, dtype=float)
    if smooth_samples > 1:
        y = np.convolve(y, np.ones(smooth_samples) / smooth_samples, mode="same")
    c, du, u0 = switch_times(t, sp, switch)
    t0 = c[0]
    t1 = c[1] if c.size > 1 else np.inf
    y0 = u0
    out = {}
    for lev in levels:
        target = y0 + lev * du[0]
        sgn = np.sign(du[0])
        hit = np.flatnonzero((t > t0) & (t < t1) & (sgn * (y - target) >= 0))
        out[lev] = float(t[hit[0]] - t0) if hit.size else float("nan")
    return out
