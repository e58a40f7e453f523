"""The SIH twin's estimator errors, measured as they are measured on PX4 SITL (docs/px4-twin.md).

Flies a mission on the twin (``offboard simulate``'s loop, the mission's law and vehicle file) and compares
what the twin reports (the "estimate") with its true state, at every control step of the mission:

- attitude error (reported minus true roll / pitch, deg): std and correlation time (1/e);
- velocity and position error per NED axis (position detrended): std and correlation time;
- how far the reported velocity integrates away from the reported position over the flight, per axis.

On PX4 v1.15.2 SITL SIH the same figures come from LOCAL_POSITION_NED / ATTITUDE_QUATERNION against
HIL_STATE_QUATERNION (``--truth``). Usage::

    python bench/twin_estimator_errors.py [--mission hover] [--seeds 0 1 2] [--duration 10]
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from offboard import simulate
from offboard.mission import load


def _tau(x: np.ndarray, dt: float) -> float:
    x = x - x.mean()
    ac = np.correlate(x, x, "full")[len(x) - 1:]
    if ac[0] <= 0.0:
        return 0.0
    ac = ac / ac[0]
    below = np.nonzero(ac < math.exp(-1.0))[0]
    return float(below[0] * dt) if below.size else float("nan")


def _roll_pitch_deg(q: np.ndarray) -> tuple[float, float]:
    w, x, y, z = q
    roll = math.degrees(math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
    pitch = math.degrees(math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))))
    return roll, pitch


def measure(mission_name: str, seed: int, duration: float | None) -> dict[str, object]:
    m = load(mission_name)
    rec: list[tuple] = []

    class Recording:
        """The twin, with every read-out recorded next to the true state."""

        def __init__(self, veh) -> None:
            self._veh = veh

        def __getattr__(self, name):
            return getattr(self._veh, name)

        def measure(self):
            meas = self._veh.measure()
            st = self._veh.state
            rec.append((meas.t, np.array(meas.position), np.array(meas.velocity), np.array(meas.quaternion),
                        np.array(st.position), np.array(st.velocity), np.array(st.quaternion)))
            return meas

    orig = simulate.make_vehicle
    if orig is None:
        raise SystemExit("needs plant_emulator's SIH twin")
    simulate.make_vehicle = lambda *a, **k: Recording(orig(*a, **k))
    try:
        res = simulate.run(m, seed=seed, duration=duration, warmup_s=2.0)
    finally:
        simulate.make_vehicle = orig
    t = np.array([r[0] for r in rec])
    keep = t >= t[0] + 2.0  # after the warm-up
    t = t[keep]
    pe, ve, qe, pt, vt, qt = (np.array([r[i] for r, k in zip(rec, keep) if k]) for i in range(1, 7))
    dt = float(np.median(np.diff(t)))
    rp_e = np.array([_roll_pitch_deg(q) for q in qe])
    rp_t = np.array([_roll_pitch_deg(q) for q in qt])
    att = rp_e - rp_t
    dv = ve - vt
    dp = pe - pt
    dp = dp - dp.mean(0)
    pint = pe[0] + np.vstack([np.zeros((1, 3)), np.cumsum(0.5 * (ve[1:] + ve[:-1]) * np.diff(t)[:, None], 0)])
    return {
        "rms_cm": 100 * res.summary["rms_position_error_m"],
        "tilt_deg": res.summary.get("max_tilt_deg"),
        "att_std_deg": att.std(0), "att_tau_s": [_tau(att[:, i], dt) for i in range(2)],
        "vel_std": dv.std(0), "vel_tau_s": [_tau(dv[:, i], dt) for i in range(3)],
        "pos_std": dp.std(0), "pos_tau_s": [_tau(dp[:, i], dt) for i in range(3)],
        "drift_end_m": (pe - pint)[-1], "duration_s": t[-1] - t[0],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mission", default="hover")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--duration", type=float, default=None, help="s of mission (default: the mission's)")
    a = ap.parse_args()
    f = lambda v: "/".join(f"{x:.3f}" for x in v)  # noqa: E731
    g = lambda v: "/".join(f"{x:.1f}" for x in v)  # noqa: E731
    print(f"twin estimator errors, mission {a.mission}: std (roll/pitch deg; x/y/z m/s or m) and 1/e times (s)")
    for s in a.seeds:
        r = measure(a.mission, s, a.duration)
        print(f"seed {s}: RMS {r['rms_cm']:.1f} cm | attitude {f(r['att_std_deg'])} deg, {g(r['att_tau_s'])} s | "
              f"velocity {f(r['vel_std'])}, {g(r['vel_tau_s'])} s | position {f(r['pos_std'])}, {g(r['pos_tau_s'])} s"
              f" | v-vs-p drift over {r['duration_s']:.0f} s {f(r['drift_end_m'])} m")


if __name__ == "__main__":
    main()
