"""``offboard plot LOGDIR [--out FILE.png]``: draw a flight log written by ``offboard fly``.

Panels: x, y, z against the reference (the paper's Fig. 3 view, over the mission time), the position
error, commanded thrust, commanded and measured body rates, and sigma^_v.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

EXIT_BAD_INPUT = 2


def read_log(logdir: str | Path) -> dict[str, np.ndarray]:
    """Columns of ``flight.csv`` as float arrays (text columns kept as object arrays)."""
    path = Path(logdir)
    if path.is_dir():
        path = path / "flight.csv"
    if not path.exists():
        raise FileNotFoundError(f"no flight log at {path}")
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path} has no rows")
    cols: dict[str, np.ndarray] = {}
    for key in rows[0]:
        vals = [r.get(key, "") for r in rows]
        try:
            cols[key] = np.array([float(v) if v not in ("", None) else np.nan for v in vals])
        except ValueError:
            cols[key] = np.array(vals, dtype=object)
    return cols


def plot_log(logdir: str | Path, out: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = read_log(logdir)
    title = Path(logdir).name
    summ = Path(logdir) / "summary.json"
    if summ.exists():
        s = json.loads(summ.read_text())
        rms = s.get("rms_position_error_m")
        title += f"  ({s.get('controller', '')}, RMS {rms * 100:.1f} cm)" if isinstance(rms, float) else ""
    t = c["t"] - c["t"][0]
    fig, ax = plt.subplots(4, 2, figsize=(11, 9), sharex=True)
    for i, k in enumerate("xyz"):
        a = ax[i, 0]
        a.plot(t, c[f"ref_{k}"], "k--", lw=1.1, label=f"{k}_T")
        a.plot(t, c[k], lw=1.0, label=k)
        a.set_ylabel(f"{k} [m]")
        a.legend(fontsize=7, loc="best")
    ax[3, 0].plot(t, c["err_m"] * 100)
    ax[3, 0].set_ylabel("|error| [cm]")
    ax[0, 1].plot(t, c["thrust_n"])
    ax[0, 1].set_ylabel("thrust [N]")
    for k, m in zip(("sp_p", "sp_q", "sp_r"), ("p", "q", "r")):
        ax[1, 1].plot(t, c[k], lw=0.9, label=f"{m} cmd")
        ax[1, 1].plot(t, c[m], lw=0.6, alpha=0.6, label=m)
    ax[1, 1].set_ylabel("body rates [rad/s]")
    ax[1, 1].legend(fontsize=6, ncol=3)
    for k in ("sigma_x", "sigma_y", "sigma_z"):
        ax[2, 1].plot(t, c[k], lw=0.9, label=k)
    ax[2, 1].set_ylabel("sigma^_v [m/s^2]")
    ax[2, 1].legend(fontsize=7)
    ax[3, 1].plot(t, c.get("z_tilde", np.zeros_like(t)))
    ax[3, 1].set_ylabel("max |z~|")
    for a in ax.flat:
        a.grid(True, alpha=0.3)
    ax[3, 0].set_xlabel("t [s]")
    ax[3, 1].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logdir", help="a flight log directory (holds flight.csv)")
    p.add_argument("--out", metavar="FILE.png", help="image to write (default LOGDIR/flight.png)")


def plot_main(args: argparse.Namespace) -> int:
    out = args.out or str(Path(args.logdir) / "flight.png")
    try:
        path = plot_log(args.logdir, out)
    except (OSError, ValueError, KeyError) as e:
        print(f"offboard plot: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"plot written to {path}")
    return 0
