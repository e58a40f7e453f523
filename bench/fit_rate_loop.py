"""Fit the vehicle file's ``rate_loop`` block (first order plus dead time per axis) to a rate-step recording.

    python bench/fit_rate_loop.py RECORDING.csv[.gz] [--fit-gain] [--fit-offset] [--json FILE]

The recording is a CSV with columns t (s, the vehicle's clock), phase, sp_p, sp_q, sp_r (the body-rate set
point in force at each row, rad/s), p, q, r (the measured body rates, rad/s), as written by a rate-step
script that streams SET_ATTITUDE_TARGET (type_mask 128) at the control rate and records every
ATTITUDE_QUATERNION (tests/data/rate_steps_px4_sih.csv.gz is one). Rows whose phase starts with "step" or
"settle" (plus 0.1 s before each axis' first step) are used; without a phase column, every row.

Prints, per axis, the fitted tau and dead time, the model's 63 % / 90 % times next to the ones read off the
recording, and the YAML block to paste into offboard/vehicles/NAME.yaml.
"""

from __future__ import annotations

import argparse
import csv
import gzip
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from offboard.control.ratefit import AXIS_NAMES, fit_axis, step_response_times, step_windows  # noqa: E402


def read_recording(path: str | Path) -> dict[str, np.ndarray]:
    """The columns of a rate-step CSV (optionally gzipped) as arrays; ``phase`` as strings."""
    p = Path(path)
    opener = gzip.open if p.suffix == ".gz" else open
    with opener(p, "rt", newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        raise ValueError(f"{p}: no rows")
    out: dict[str, np.ndarray] = {}
    for k in rows[0]:
        vals = [r[k] for r in rows]
        out[k] = np.array(vals) if k == "phase" else np.array([float(v) for v in vals])
    return out


def fit_recording(rec: dict[str, np.ndarray], fit_gain: bool = False, fit_offset: bool = False,
                  smooth_samples: int = 3) -> dict[str, dict[str, float]]:
    """Per axis: the FOPDT fit on the axis' own window and the recording's 63 % / 90 % times."""
    t = rec["t"]
    sp = np.column_stack([rec["sp_p"], rec["sp_q"], rec["sp_r"]])
    meas = np.column_stack([rec["p"], rec["q"], rec["r"]])
    use = np.ones(t.shape, bool)
    if "phase" in rec:
        ph = rec["phase"]
        use = np.array([str(x).startswith(("step", "settle")) for x in ph])
        use |= np.concatenate([use[1:], [False]])  # keep the settled row before the first step
    windows = step_windows(t, sp)
    out = {}
    for i, name in enumerate(AXIS_NAMES):
        if name not in windows:
            continue
        m = windows[name] & (use | (t < t[use].min()))
        f = fit_axis(t[m], sp[m, i], meas[m, i], name, fit_gain=fit_gain, fit_offset=fit_offset,
                     x0=(0.3 if name == "yaw" else 0.04, 0.03))
        rt = step_response_times(t[m], sp[m, i], meas[m, i], smooth_samples=smooth_samples)
        out[name] = {"tau_s": f.tau_s, "delay_s": f.delay_s, "gain": f.gain, "offset": f.offset,
                     "rms_residual": f.rms_residual, "n_samples": f.n_samples,
                     "t63_model_s": f.t63_s, "t90_model_s": f.t90_s,
                     "t63_recorded_s": rt[0.63], "t90_recorded_s": rt[0.9]}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording")
    ap.add_argument("--fit-gain", action="store_true", help="fit the DC gain K too (default K = 1)")
    ap.add_argument("--fit-offset", action="store_true", help="fit a constant rate bias too")
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args(argv)
    res = fit_recording(read_recording(a.recording), a.fit_gain, a.fit_offset)
    ms = lambda x: "   n/a" if not np.isfinite(x) else f"{1e3 * x:6.1f}"  # noqa: E731
    print(f"{'axis':<6}{'tau ms':>8}{'dead ms':>9}{'K':>6}{'rms':>8}   63 % model/rec ms   90 % model/rec ms")
    for k, v in res.items():
        print(f"{k:<6}{ms(v['tau_s']):>8}{ms(v['delay_s']):>9}{v['gain']:6.2f}{v['rms_residual']:8.4f}"
              f"   {ms(v['t63_model_s'])} / {ms(v['t63_recorded_s'])}      {ms(v['t90_model_s'])} / "
              f"{ms(v['t90_recorded_s'])}")
    ax = [n for n in AXIS_NAMES if n in res]
    if len(ax) == 3:
        r4 = lambda key: ", ".join(f"{res[n][key]:.4f}" for n in AXIS_NAMES)  # noqa: E731
        print("\nrate_loop:")
        print("  type: fopdt")
        print(f"  tau_s: [{r4('tau_s')}]      # roll, pitch, yaw")
        print(f"  delay_s: [{r4('delay_s')}]    # from the telemetry sample, MAVLink transport included")
        if a.fit_gain:
            print(f"  gain: [{r4('gain')}]")
        print(f"  source: fitted by bench/fit_rate_loop.py from {Path(a.recording).name}")
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
