"""``offboard plot LOGDIR [--out FILE.png]``: draw a flight log written by ``offboard fly``, ``serve`` or
``shadow``.

A flight of ``offboard fly``: x, y, z against the reference (the paper's Fig. 3 view), the position error,
commanded thrust, commanded and measured body rates, sigma^_v and the predictor error, over the log's time.

An engagement of ``offboard serve`` (``engagement-NNN/``, rows in phase ``shadow`` before the pilot's switch
and ``engaged`` after it, ``holdoff`` after a handback) or a ``shadow-NNN/`` log: the same position panels,
and the law's output beside PX4's own (ATTITUDE_TARGET: ``px4_thrust``, ``px4_sp_p/q/r``): the normalized
thrust and each body-rate setpoint. The phases are shaded and the switch to OFFBOARD is marked.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

EXIT_BAD_INPUT = 2
#: the phases of ``offboard serve`` and ``shadow`` (offboard.session.engagement); a log with any of them
#: is drawn as an engagement
SERVE_PHASES = ("shadow", "engaged", "holdoff")
#: background of each serve phase in the engagement view (engaged: none)
_PHASE_SHADE = {"holdoff": ("0.85", "hold-off"), "shadow": ("#cfe3f5", "shadow")}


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


def is_serve_log(c: dict[str, np.ndarray]) -> bool:
    """True for a log of ``offboard serve`` or ``shadow``: a row in one of :data:`SERVE_PHASES`."""
    phase = c.get("phase")
    return phase is not None and bool(np.isin(phase.astype(str), SERVE_PHASES).any())


def switch_time(c: dict[str, np.ndarray]) -> float | None:
    """Vehicle time of the first ``engaged`` row after a ``shadow`` one (the pilot's switch), else None."""
    phase = c["phase"].astype(str)
    engaged = np.flatnonzero(phase == "engaged")
    if engaged.size == 0 or not (phase[: engaged[0]] == "shadow").any():
        return None
    return float(c["t"][engaged[0]])


def _title(logdir: str | Path) -> str:
    title = Path(logdir).name
    summ = Path(logdir) / "summary.json"
    if summ.exists():
        s = json.loads(summ.read_text())
        mission = s.get("mission")
        if isinstance(mission, str) and mission not in title:
            title = f"{mission} {title}"
        rms = s.get("rms_position_error_m")
        title += f"  ({s.get('controller', '')}, RMS {rms * 100:.1f} cm)" if isinstance(rms, float) else ""
    return title


def _position_panels(ax, t: np.ndarray, c: dict[str, np.ndarray]) -> None:
    """x, y, z against the reference in ax[0..2], the error in cm in ax[3]."""
    for a, k in zip(ax[:3], "xyz"):
        a.plot(t, c[f"ref_{k}"], "k--", lw=1.1, label=f"{k}_T")
        a.plot(t, c[k], lw=1.0, label=k)
        a.set_ylabel(f"{k} [m]")
        a.legend(fontsize=7, loc="best")
    ax[3].plot(t, c["err_m"] * 100)
    ax[3].set_ylabel("|error| [cm]")


def _flight_panels(ax, t: np.ndarray, c: dict[str, np.ndarray]) -> None:
    """The right column of an ``offboard fly`` log: thrust, rates, sigma^_v, the predictor error."""
    ax[0].plot(t, c["thrust_n"])
    ax[0].set_ylabel("thrust [N]")
    for k, m in zip(("sp_p", "sp_q", "sp_r"), ("p", "q", "r")):
        ax[1].plot(t, c[k], lw=0.9, label=f"{m} cmd")
        ax[1].plot(t, c[m], lw=0.6, alpha=0.6, label=m)
    ax[1].set_ylabel("body rates [rad/s]")
    ax[1].legend(fontsize=6, ncol=3)
    for k in ("sigma_x", "sigma_y", "sigma_z"):
        ax[2].plot(t, c[k], lw=0.9, label=k)
    ax[2].set_ylabel("sigma^_v [m/s^2]")
    ax[2].legend(fontsize=7)
    ax[3].plot(t, c.get("z_tilde", np.zeros_like(t)))
    ax[3].set_ylabel("max |z~|")


def _serve_panels(ax, t: np.ndarray, c: dict[str, np.ndarray], t_switch: float | None) -> None:
    """The right column of a serve or shadow log: the law's thrust and rate setpoints beside PX4's. PX4's
    ATTITUDE_TARGET in OFFBOARD carries the companion's rates but its last Position-mode thrust (frozen:
    docs/px4-facts.md), so its thrust is drawn dotted after the switch."""
    nan = np.full_like(t, np.nan)
    after = c["t"] >= t_switch if t_switch is not None else np.zeros(len(t), dtype=bool)
    px4 = c.get("px4_thrust", nan)
    ax[0].plot(t, c["thrust_norm"], lw=1.0, label="law thrust_norm")
    ax[0].plot(t, np.where(after, np.nan, px4), lw=1.0, color="tab:orange", label="PX4 px4_thrust")
    if after.any():
        ax[0].plot(t, np.where(after, px4, np.nan), ":", lw=1.0, color="tab:orange",
                   label="PX4 in OFFBOARD (frozen)")
    ax[0].set_ylabel("thrust [0..1]")
    ax[0].legend(fontsize=6, loc="upper left", ncol=3, framealpha=0.8)
    for a, m in zip(ax[1:], "pqr"):
        a.plot(t, c[f"sp_{m}"], lw=0.9, label=f"law sp_{m}")
        a.plot(t, c.get(f"px4_sp_{m}", nan), lw=0.9, alpha=0.8, label=f"PX4 px4_sp_{m}")
        a.set_ylabel(f"{m} setpoint [rad/s]")
        a.legend(fontsize=7, loc="best")


def _mark_phases(ax, t: np.ndarray, c: dict[str, np.ndarray], t_switch: float | None) -> list:
    """Shade the hold-off and shadow rows and draw the switch to OFFBOARD on every panel of ``ax``;
    returns the legend handles that name them."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    phase = c["phase"].astype(str)
    starts = np.flatnonzero(np.r_[True, phase[1:] != phase[:-1]])
    ends = np.r_[starts[1:], len(phase)] - 1
    handles: dict[str, object] = {}
    for i, j in zip(starts, ends):
        shade = _PHASE_SHADE.get(phase[i])
        if shade is None:
            continue
        handles.setdefault(phase[i], Patch(color=shade[0], alpha=0.6, label=shade[1]))
        for a in ax.flat:
            a.axvspan(t[i], t[j], color=shade[0], alpha=0.6, lw=0)
    out = [handles[p] for p in SERVE_PHASES if p in handles]
    if t_switch is not None:
        for a in ax.flat:
            a.axvline(t_switch - c["t"][0], color="tab:red", lw=1.0)
        out.append(Line2D([], [], color="tab:red", lw=1.0, label="switch to OFFBOARD"))
    return out


def plot_log(logdir: str | Path, out: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = read_log(logdir)
    serve = is_serve_log(c)
    t = c["t"] - c["t"][0]
    fig, ax = plt.subplots(4, 2, figsize=(11, 9), sharex=True)
    if serve:
        t_switch = switch_time(c)
        marks = _mark_phases(ax, t, c, t_switch)
        _position_panels(ax[:, 0], t, c)
        _serve_panels(ax[:, 1], t, c, t_switch)
    else:
        _position_panels(ax[:, 0], t, c)
        _flight_panels(ax[:, 1], t, c)
    for a in ax.flat:
        a.grid(True, alpha=0.3)
    xlabel = "t [s] since the log's first row" if serve else "t [s]"
    ax[3, 0].set_xlabel(xlabel)
    ax[3, 1].set_xlabel(xlabel)
    fig.suptitle(_title(logdir), fontsize=10)
    if serve:
        fig.legend(handles=marks, loc="upper center", bbox_to_anchor=(0.5, 0.965), ncol=len(marks), fontsize=8,
                   frameon=False)
        fig.tight_layout(rect=(0, 0, 1, 0.95))
    else:
        fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("logdir", help="a log directory holding flight.csv (offboard fly; serve engagement-NNN, shadow-NNN)")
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
