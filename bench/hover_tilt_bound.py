"""How little tilt a hover could have needed: a lower bound from a flight's own estimator errors.

The daemon holds PX4's *estimate* on the set point, so the vehicle has to chase the estimate's wander
(e = estimate - truth), and the tilt it reports is the estimated one, which carries EKF2's own attitude
error (delta = estimated - true roll / pitch). Given a flight flown with ``--truth`` this script computes,
per horizontal axis, over the mission (t >= 0.5 s):

- the estimate's wander (std of e, detrended) and the attitude error (mean, std, max);
- a non-causal lower bound: the smallest possible maximum estimated tilt of any true trajectory that
  keeps |estimate - set point| <= E on that axis for the whole window, knowing e and delta in advance
  (a linear programme over the 50 Hz truth samples: estimated tilt = true acceleration / g + delta).
  No causal controller can do better; the gap to the flown tilt is what a better law could still win;
- what the flight did: RMS / max error per axis and the maximum estimated tilt.

Usage::

    python bench/hover_tilt_bound.py LOGDIR [LOGDIR ...] [--errors 0.10 0.05]

LOGDIR: a flight's log folder (``offboard fly ... --truth --log DIR`` writes DIR/<stamp>-<mission>/ with
flight.csv and truth.csv). Small-angle and yaw ~ 0 assumed (true of the shipped hover).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from scipy import sparse
from scipy.optimize import linprog

from offboard.plotlog import read_log
from offboard.session.truth import euler_deg

G = 9.81
FS = 50.0  # Hz: HIL_STATE_QUATERNION's rate, the truth's


def tilt_bound(e: np.ndarray, delta: np.ndarray, sign: float, e_max: float, fs: float = FS) -> float:
    """min over p of max_k |sign * p''_k / g + delta_k| s.t. |p_k + e_k| <= e_max (rad; set point 0).

    e, delta: (n,) estimate error (m) and attitude error (rad) at rate fs; sign: +1 when a positive
    angle accelerates the axis positively (roll -> east), -1 otherwise (pitch -> north).
    """
    n = len(e)
    h = 1.0 / fs
    d2 = sparse.diags([np.ones(n - 2), -2 * np.ones(n - 2), np.ones(n - 2)], [0, 1, 2], shape=(n - 2, n)) / h**2
    col = -np.ones((n - 2, 1))
    a_ub = sparse.vstack([sparse.hstack([sign * d2 / G, col]), sparse.hstack([-sign * d2 / G, col])]).tocsc()
    b_ub = np.concatenate([-delta[1:-1], delta[1:-1]])
    c = np.zeros(n + 1)
    c[-1] = 1.0
    bounds = [(-ei - e_max, -ei + e_max) for ei in e] + [(0.0, None)]
    r = linprog(c, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs")
    return float(r.x[-1]) if r.success else math.nan


def analyse(logdir: Path, errors: list[float]) -> None:
    fl = read_log(logdir / "flight.csv")
    tr = read_log(logdir / "truth.csv")
    m = (fl["phase"] == "mission") & (fl["t_mission"] >= 0.5)
    t = fl["t"][m]
    tt = tr["t"]
    k = (tt >= t.min()) & (tt <= t.max())
    ti = tt[k]
    eul = np.radians([euler_deg(q) for q in zip(fl["qw"][m], fl["qx"][m], fl["qy"][m], fl["qz"][m])])
    roll, pitch = eul[:, 0], eul[:, 1]
    tilt = np.degrees(np.arccos(np.clip(1 - 2 * (fl["qx"][m] ** 2 + fl["qy"][m] ** 2), -1.0, 1.0)))
    print(f"{logdir}: {len(ti)} truth samples over {t.max() - t.min():.1f} s; flown max estimated tilt "
          f"{tilt.max():.2f} deg")
    for axis, truth_key, angle, true_angle, sign in (
            ("x", "north", pitch, "pitch_deg", -1.0), ("y", "east", roll, "roll_deg", +1.0)):
        err = fl[axis][m] - fl[f"ref_{axis}"][m]
        e = np.interp(ti, t, fl[axis][m]) - tr[truth_key][k]
        e = e - e.mean()  # the frames' offset is arbitrary
        delta = np.interp(ti, t, angle) - np.radians(tr[true_angle][k])
        bounds = ", ".join(f"|err| <= {em * 100:.0f} cm: {math.degrees(tilt_bound(e, delta, sign, em)):.2f} deg"
                           for em in errors)
        print(f"  {axis}: flown RMS {100 * np.sqrt(np.mean(err**2)):.1f} / max {100 * np.abs(err).max():.1f} cm; "
              f"estimate wander {100 * e.std():.1f} cm std; attitude error mean {math.degrees(delta.mean()):+.2f} "
              f"std {math.degrees(delta.std()):.2f} max {math.degrees(np.abs(delta).max()):.2f} deg; "
              f"least possible max tilt (non-causal) {bounds}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logdirs", nargs="+", type=Path)
    ap.add_argument("--errors", nargs="+", type=float, default=[0.10, 0.05], help="error bounds E (m)")
    a = ap.parse_args()
    for d in a.logdirs:
        flights = [d] if (d / "flight.csv").exists() else sorted(p.parent for p in d.glob("*/flight.csv"))
        for f in flights:
            if not (f / "truth.csv").exists():
                print(f"{f}: no truth.csv (fly with --truth)")
                continue
            analyse(f, a.errors)


if __name__ == "__main__":
    main()
