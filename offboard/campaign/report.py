"""The campaign report: statistics, the issue's criteria, worst cases and plots, from the results file only.

``write_report(out_dir)`` reads ``results.parquet`` (and the journal) and ``campaign.json`` and writes
``report.md``, ``summary.json`` and the PNG plots into ``out_dir``; it can be re-run at any time
(``offboard campaign CAMPAIGN --out DIR --report-only``), e.g. after new gains landed and the
campaign was flown again.

Statistics treat a hard failure (unstable, diverged, geofence, infeasible, failsafe, error) as an infinite
error: a percentile that reaches into them is reported as "fail" rather than as the small error a run had
before it diverged. Runs that saturated or exceeded the daemon's tilt limit keep their measured error and
count in the failure rate.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .results import load_rows
from .runner import FAILURES, HARD_FAILURES
from .spec import PARAMETERS

BASELINES = ("backstepping", "pid")
ADAPTIVE = "l1"
META = "campaign.json"

PLOTS = (  # (file, parameter columns tried in order, x label)
    ("error_vs_mass_ratio.png", ("p_mass_ratio",), "true mass / nominal"),
    ("error_vs_wind.png", ("p_wind_mps",), "mean wind speed [m/s]"),
    ("error_vs_rate_loop.png", ("p_rate_gain_ratio", "p_rate_tau_s"), "autopilot rate-loop gain / nominal"),
    ("error_vs_control_rate.png", ("rate_hz",), "control rate [Hz]"),
    ("error_vs_kappa_v.png", ("p_kappa_v_ratio",), "thrust gain kappa_v / believed"),
    ("error_vs_gusts.png", ("p_gust_sigma_mps",), "gust sigma [m/s]"),
)


def _rms(r: dict) -> float:
    """A run's RMS error; infinite for a hard failure (runner.HARD_FAILURES) or no figure."""
    v = r.get("rms_position_error_m")
    return math.inf if r.get("outcome") in HARD_FAILURES or v is None else float(v)


def _max_err(r: dict) -> float:
    v = r.get("max_position_error_m")
    return math.inf if r.get("outcome") in HARD_FAILURES or v is None else float(v)


def _pct(x: Sequence[float], q: float) -> float:
    if not len(x):
        return math.nan
    a = np.sort(np.asarray(x, dtype=float))
    # the order statistic (no interpolation across an infinite failure)
    k = min(len(a) - 1, max(0, int(math.ceil(q / 100.0 * len(a))) - 1))
    return float(a[k])


def _f(x: float | None, fmt: str = ".3f") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if math.isinf(x):
        return "fail"
    return format(x, fmt)


def controller_stats(rows: list[dict]) -> dict[str, Any]:
    """Distribution figures of one controller's runs (nominal sample excluded)."""
    runs = [r for r in rows if not r["nominal"]]
    rms = [_rms(r) for r in runs]
    mx = [_max_err(r) for r in runs]
    ok = [x for x in rms if math.isfinite(x)]
    counts = {o: sum(1 for r in runs if r["outcome"] == o) for o in FAILURES}
    n = len(runs)
    return {
        "runs": n,
        "ok": n - sum(counts.values()),
        "failure_rate": (sum(counts.values()) / n) if n else math.nan,
        "hard_failure_rate": (sum(counts[o] for o in HARD_FAILURES) / n) if n else math.nan,
        "failures": {k: v for k, v in counts.items() if v},
        "rms_median": _pct(rms, 50), "rms_p95": _pct(rms, 95), "rms_max": max(rms) if rms else math.nan,
        "rms_mean_ok": float(np.mean(ok)) if ok else math.nan,
        "max_err_median": _pct(mx, 50), "max_err_p95": _pct(mx, 95),
    }


def criteria(rows: list[dict], factor: float = 2.0, share: float = 0.95) -> list[dict[str, Any]]:
    """The issue's criteria per mission: the L1 law within ``factor`` x its nominal RMS over >= ``share`` of
    the runs, and better than each baseline on the median and the 95th percentile (failures = inf)."""
    out = []
    for mission in sorted({r["mission"] for r in rows}):
        mr = [r for r in rows if r["mission"] == mission]
        l1 = [r for r in mr if r["controller"] == ADAPTIVE]
        if not l1:
            continue
        nom = next((r for r in l1 if r["nominal"]), None)
        nominal_rms = _rms(nom) if nom else math.nan
        runs = [r for r in l1 if not r["nominal"]]
        feasible = [r for r in runs if r["outcome"] != "infeasible"]
        within = [r for r in runs if _rms(r) <= factor * nominal_rms]
        c: dict[str, Any] = {
            "mission": mission, "nominal_rms_m": nominal_rms, "factor": factor, "share_required": share,
            "runs": len(runs), "within": len(within),
            "share_within": len(within) / len(runs) if runs else math.nan,
            "share_within_feasible": (sum(1 for r in feasible if _rms(r) <= factor * nominal_rms) / len(feasible)
                                      if feasible else math.nan),
            "infeasible": len(runs) - len(feasible),
        }
        c["holds_2x"] = bool(runs) and c["share_within"] >= share
        st = controller_stats(l1)
        c["l1_median"], c["l1_p95"] = st["rms_median"], st["rms_p95"]
        c["baselines"] = {}
        better = True
        for b in BASELINES:
            br = [r for r in mr if r["controller"] == b]
            if not br:
                continue
            bs = controller_stats(br)
            med_ok = st["rms_median"] < bs["rms_median"]
            p95_ok = st["rms_p95"] < bs["rms_p95"]
            c["baselines"][b] = {"median": bs["rms_median"], "p95": bs["rms_p95"], "median_better": bool(med_ok),
                                 "p95_better": bool(p95_ok)}
            better = better and med_ok and p95_ok
        c["holds_better"] = better if c["baselines"] else None
        c["failing_runs"] = sorted((r for r in runs if _rms(r) > factor * nominal_rms), key=_rms, reverse=True)
        out.append(c)
    return out


def param_columns(rows: list[dict]) -> list[str]:
    cols = []
    for p in PARAMETERS:
        k = f"p_{p}"
        vals = {r.get(k) for r in rows if r.get(k) is not None}
        if len(vals) > 1:
            cols.append(k)
    if "p_rate_hz" not in cols and len({r.get("rate_hz") for r in rows if r.get("rate_hz") is not None}) > 1:
        cols.append("rate_hz")
    return cols


THRUST_DEMAND = "thrust_demand"  # derived: mass_ratio / kappa_v_ratio


def with_thrust_demand(runs: list[dict], cols: list[str]) -> tuple[list[dict], list[str]]:
    """Where both the mass and kappa_v vary, each run with its ``thrust_demand`` = mass_ratio /
    kappa_v_ratio (the hover throttle over the nominal one: what is left of the rotors' margin), and the
    column added after the parameters'; otherwise the inputs unchanged."""
    if not {"p_mass_ratio", "p_kappa_v_ratio"} <= set(cols):
        return runs, cols
    out = []
    for r in runs:
        m, k = r.get("p_mass_ratio"), r.get("p_kappa_v_ratio")
        out.append({**r, THRUST_DEMAND: m / k if m is not None and k else None})
    return out, [*cols, THRUST_DEMAND]


def where_it_fails(failing: list[dict], runs: list[dict], cols: list[str], bins: int = 4) -> list[str]:
    """For each varied parameter (and the derived thrust demand, :func:`with_thrust_demand`), the share of
    runs failing the 2x criterion per quantile bin."""
    lines = []
    fail_ids = {r["run_id"] for r in failing}
    runs, cols = with_thrust_demand(runs, cols)
    for k in cols:
        vals = np.array([r.get(k) if r.get(k) is not None else np.nan for r in runs], dtype=float)
        if np.all(np.isnan(vals)):
            continue
        uniq = np.unique(vals[~np.isnan(vals)])
        edges = uniq if len(uniq) <= bins else np.quantile(vals[~np.isnan(vals)], np.linspace(0, 1, bins + 1))
        cells = []
        if len(uniq) <= bins:
            for u in uniq:
                sel = [r for r, v in zip(runs, vals) if v == u]
                f = sum(1 for r in sel if r["run_id"] in fail_ids)
                cells.append(f"{u:g}: {f}/{len(sel)}")
        else:
            for i in range(bins):
                lo, hi = edges[i], edges[i + 1]
                sel = [r for r, v in zip(runs, vals) if (lo <= v <= hi if i == bins - 1 else lo <= v < hi)]
                f = sum(1 for r in sel if r["run_id"] in fail_ids)
                cells.append(f"[{lo:.3g}, {hi:.3g}]: {f}/{len(sel)}")
        label = "thrust_demand (mass_ratio / kappa_v_ratio)" if k == THRUST_DEMAND else k.removeprefix("p_")
        lines.append(f"| {label} | " + " · ".join(cells) + " |")
    return lines


def _params_of(r: dict, cols: list[str]) -> str:
    parts = []
    for k in cols:
        v = r.get(k)
        if v is not None:
            parts.append(f"{k.removeprefix('p_')}={v:.3g}")
    return ", ".join(parts)


# -- plots -----------------------------------------------------------------------------------------
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _colors(controllers: list[str]) -> dict[str, str]:
    base = {"l1": "tab:blue", "l1-paper": "tab:cyan", "backstepping": "tab:orange", "pid": "tab:green"}
    return {c: base.get(c, f"C{i}") for i, c in enumerate(controllers)}


def plot_error_vs(rows: list[dict], col: str, xlabel: str, path: Path, title: str) -> bool:
    pts = [r for r in rows if r.get(col) is not None and not r["nominal"]]
    if len({r[col] for r in pts}) < 2:
        return False
    plt = _plt()
    ctrls = sorted({r["controller"] for r in pts}, key=lambda c: (c != ADAPTIVE, c))
    colors = _colors(ctrls)
    finite = [_rms(r) for r in pts if math.isfinite(_rms(r))]
    ceiling = (max(finite) * 2.0) if finite else 1.0
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    n_ctrl = len(ctrls)
    xs_all = sorted({r[col] for r in pts})
    span = (xs_all[-1] - xs_all[0]) or 1.0
    for j, c in enumerate(ctrls):
        rs = [r for r in pts if r["controller"] == c]
        jitter = (j - (n_ctrl - 1) / 2) * 0.012 * span if len(xs_all) <= 8 else 0.0
        x_ok = [r[col] + jitter for r in rs if math.isfinite(_rms(r))]
        y_ok = [_rms(r) for r in rs if math.isfinite(_rms(r))]
        x_f = [r[col] + jitter for r in rs if not math.isfinite(_rms(r))]
        axes[0].scatter(x_ok, y_ok, s=12, alpha=0.6, color=colors[c], label=f"{c} ({len(x_f)} failed)")
        if x_f:
            axes[0].scatter(x_f, [ceiling] * len(x_f), s=30, marker="x", color=colors[c])
        mx = [_max_err(r) for r in rs if math.isfinite(_rms(r))]
        axes[1].scatter(x_ok, mx, s=12, alpha=0.6, color=colors[c], label=c)
    axes[0].axhline(ceiling, color="k", lw=0.5, ls=":")
    axes[0].set_yscale("log")
    axes[1].set_yscale("log")
    axes[0].set_ylabel("RMS position error [m] (x: failed run)")
    axes[1].set_ylabel("max position error [m]")
    for ax in axes:
        ax.set_xlabel(xlabel)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def plot_distributions(rows: list[dict], path: Path, title: str) -> bool:
    pts = [r for r in rows if not r["nominal"]]
    if not pts:
        return False
    plt = _plt()
    ctrls = sorted({r["controller"] for r in pts}, key=lambda c: (c != ADAPTIVE, c))
    colors = _colors(ctrls)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.0))
    for c in ctrls:
        rs = [r for r in pts if r["controller"] == c]
        for ax, key in ((axes[0], "rms_position_error_m"), (axes[1], "max_position_error_m")):
            f = _rms if key == "rms_position_error_m" else _max_err
            v = np.sort([f(r) for r in rs])
            y = np.arange(1, len(v) + 1) / len(v)
            fin = np.isfinite(v)
            ax.step(v[fin], y[fin], where="post", color=colors[c], label=f"{c} (fail {np.sum(~fin)}/{len(v)})")
    for ax, lab in ((axes[0], "RMS position error [m]"), (axes[1], "max position error [m]")):
        ax.set_xscale("log")
        ax.set_xlabel(lab)
        ax.set_ylabel("share of runs (ECDF; failures never reach 1)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def predicted_stability(mission_ref: dict, scenario_data: dict | None, rates: list[float]) -> dict[float, list]:
    """offboard design's stable A_t intervals of the L1 law at each control rate."""
    import copy

    from plant_emulator.scenario import scenario_from_dict

    from ..design import design_report
    from ..mission import parse_mission

    m = parse_mission(copy.deepcopy(mission_ref["data"]), mission_ref["path"])
    sc = scenario_from_dict(copy.deepcopy(scenario_data), name="base") if scenario_data else None
    out = {}
    for rate in rates:
        try:
            rep = design_report(m, sc if sc is not None else None, float(rate), controller=ADAPTIVE)
            out[float(rate)] = [tuple(iv) for iv in rep["analysis"]["loop"]["A_t_stable_intervals"]]
        except Exception as e:  # the plot says so instead of failing the report
            out[float(rate)] = [("error", str(e))]
    return out


def plot_stability(rows: list[dict], predicted: dict[float, list], path: Path, title: str) -> bool:
    pts = [r for r in rows if r["controller"] == ADAPTIVE and r.get("p_A_t") is not None and r.get("rate_hz")]
    if len({r["rate_hz"] for r in pts}) < 1 or len({r["p_A_t"] for r in pts}) < 2:
        return False
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 5))
    rates = sorted({r["rate_hz"] for r in pts})
    for k, rate in enumerate(rates):
        for iv in predicted.get(float(rate), []):
            if iv and iv[0] == "error":
                continue
            lo, hi = iv  # A_t in [lo, hi] (negative): |A_t| in [-hi, -lo]
            ax.plot([rate, rate], [-hi, -lo], color="tab:green", lw=9, alpha=0.25,
                    solid_capstyle="butt", label="offboard design: stable A_t" if k == 0 else None)
    groups = {"stable in simulation (ok)": ("ok",),
              "unstable, limit cycle or diverged": ("unstable", "diverged", "saturation", "limits", "geofence")}
    for (lab, outs), mk, col in zip(groups.items(), ("o", "x"), ("tab:blue", "tab:red")):
        g = [r for r in pts if r["outcome"] in outs]
        ax.scatter([r["rate_hz"] for r in g], [-r["p_A_t"] for r in g], marker=mk, color=col, s=28, label=lab)
    ax.set_xscale("log")
    ax.set_yscale("log")
    mags = [-r["p_A_t"] for r in pts]
    ax.set_ylim(min(mags) / 2.0, max(mags) * 2.0)
    from matplotlib.ticker import NullFormatter

    ax.set_xticks(rates)
    ax.set_xticklabels([f"{x:g}" for x in rates])
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xlabel("control rate [Hz]")
    ax.set_ylabel("-A_t [1/s] (the law's attitude gain, magnitude)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


# -- the report ------------------------------------------------------------------------------------
def throughput(meta: dict, rows: list[dict]) -> dict[str, Any]:
    sim = sum(float(r["sim_s"] or 0.0) for r in rows)
    cpu = sum(float(r["cpu_s"] or 0.0) for r in rows)
    sessions = meta.get("sessions", [])
    out = {"sim_s": sim, "cpu_s": cpu, "sim_s_per_cpu_s": sim / cpu if cpu > 0 else math.nan, "sessions": []}
    for s in sessions:
        w = s.get("wall_s") or 0.0
        n = max(1, int(s.get("workers") or 1))
        out["sessions"].append({**s, "sim_s_per_wall_s_per_core": (s.get("sim_s", 0.0) / w / n) if w > 0 else None})
    return out


def _rev(git: dict | None) -> str:
    if not git:
        return "not in git"
    if git.get("untracked") or not git.get("commit"):
        return f"not committed yet (tree at {str(git.get('head') or '?')[:10]})"
    return f"commit {git['commit'][:10]}" + (" + uncommitted changes" if git.get("dirty") else "")


def write_report(out_dir: str | Path, stability: bool = True) -> Path:
    """Write report.md, summary.json and the plots into out_dir from its results. Returns report.md."""
    d = Path(out_dir)
    meta = json.loads((d / META).read_text()) if (d / META).exists() else {}
    rows = load_rows(d)
    name = meta.get("name", d.name)
    factor = float(meta.get("criteria", {}).get("rms_factor", 2.0))
    share = float(meta.get("criteria", {}).get("share", 0.95))
    lines = [f"# Campaign `{name}`", ""]
    if meta.get("description"):
        lines += [meta["description"], ""]
    n_total = meta.get("n_runs")
    lines += [f"Runs stored: {len(rows)}" + (f" of {n_total}" if n_total else "") + f" · mode: {meta.get('mode', '?')}"
              + f" · seed: {meta.get('seed', '?')} · results: `results.parquet` (one row per run)", ""]
    if n_total and len(rows) < n_total:
        lines += [f"**Incomplete:** {n_total - len(rows)} runs have not been flown (`--resume` continues).", ""]
    lines += ["Missions (revision flown):", ""]
    for m in meta.get("missions", []):
        rev = _rev(m.get("git"))
        lines.append(f"- `{m['key']}`: {m['path']} (sha256 {m['sha256'][:12]}, {rev})")
    for key, pl in (meta.get("plants") or {}).items():
        lines.append(f"- plant of `{key}`: scenario `{pl['name']}` (sha256 {pl['sha256'][:12]}, {_rev(pl.get('git'))})")
    lines.append("")
    summary: dict[str, Any] = {"name": name, "runs": len(rows), "controllers": {}, "criteria": []}
    cols = param_columns(rows)
    plots: list[tuple[str, str]] = []
    for mission in sorted({r["mission"] for r in rows}):
        mr = [r for r in rows if r["mission"] == mission]
        lines += [f"## Mission `{mission}`", "",
                  "| controller | runs | ok | failure rate | hard failures | failures by kind | RMS median | RMS p95 | "
                  "RMS max | max-err median | max-err p95 | nominal RMS |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        ctrls = sorted({r["controller"] for r in mr}, key=lambda c: (c != ADAPTIVE, c))
        for c in ctrls:
            cr = [r for r in mr if r["controller"] == c]
            st = controller_stats(cr)
            nom = next((r for r in cr if r["nominal"]), None)
            summary["controllers"][f"{mission}/{c}"] = {**st, "nominal_rms": _rms(nom) if nom else None}
            fails = ", ".join(f"{k} {v}" for k, v in st["failures"].items()) or "-"
            lines.append(f"| {c} | {st['runs']} | {st['ok']} | {100 * st['failure_rate']:.1f} % | "
                         f"{100 * st['hard_failure_rate']:.1f} % | {fails} | "
                         f"{_f(st['rms_median'])} | {_f(st['rms_p95'])} | {_f(st['rms_max'])} | "
                         f"{_f(st['max_err_median'])} | {_f(st['max_err_p95'])} | {_f(_rms(nom)) if nom else '-'} |")
        lines += ["", "RMS and max error in m over t >= 0.5 s of the mission. Failure rate: every outcome but ok; "
                  "hard failures (unstable, diverged, geofence, infeasible, error) count as an infinite error "
                  "(\"fail\" where a percentile reaches into them); saturation (thrust or rate command at a bound "
                  "for > 5 % of the mission) and limits (tilt above the mission's max_tilt_deg, where the daemon "
                  "would stop) keep their measured error.", ""]
        for c in criteria(mr, factor, share):
            summary["criteria"].append({k: v for k, v in c.items() if k != "failing_runs"})
            ok2 = "HOLDS" if c["holds_2x"] else "FAILS"
            lines += ["### Criteria (L1 law)", "",
                      f"- RMS within {factor:g}x its nominal value ({_f(c['nominal_rms_m'], '.4f')} m) over at least "
                      f"{100 * share:.0f} % of the runs: **{ok2}** — {c['within']}/{c['runs']} = "
                      f"{100 * c['share_within']:.1f} % (over the {c['runs'] - c['infeasible']} feasible runs: "
                      f"{100 * c['share_within_feasible']:.1f} %; {c['infeasible']} samples cannot hover at all)."]
            for b, bv in c["baselines"].items():
                lines.append(f"- better than `{b}` on the median ({_f(c['l1_median'])} vs {_f(bv['median'])} m: "
                             f"**{'HOLDS' if bv['median_better'] else 'FAILS'}**) and on the 95th percentile "
                             f"({_f(c['l1_p95'])} vs {_f(bv['p95'])} m: "
                             f"**{'HOLDS' if bv['p95_better'] else 'FAILS'}**)")
            lines.append("")
            if c["failing_runs"]:
                runs = [r for r in mr if r["controller"] == ADAPTIVE and not r["nominal"]]
                wl = where_it_fails(c["failing_runs"], runs, cols)
                if wl:
                    lines += ["Where the 2x criterion fails (L1 runs outside it / runs, per parameter bin):", "",
                              "| parameter | failing / runs per bin |", "|---|---|", *wl, ""]
        lines += ["### Worst cases", ""]
        for c in ctrls:
            cr = sorted((r for r in mr if r["controller"] == c and not r["nominal"]), key=_rms, reverse=True)[:5]
            if not cr:
                continue
            lines.append(f"`{c}`:")
            lines.append("")
            for r in cr:
                rms = r["rms_position_error_m"]
                lines.append(f"- {r['run_id']}: {r['outcome']}, RMS {_f(rms) if rms is not None else '-'} m — "
                             f"{_params_of(r, cols) or 'nominal'}"
                             + (f" ({r['message'][:120]})" if r["message"] else ""))
            lines.append("")
        title = f"{name}: {mission}"
        for fname, keys, xl in PLOTS:
            key = next((k for k in keys if any(r.get(k) is not None for r in mr)), None)
            if key is None:
                continue
            xl2 = "rate-loop time constant [s]" if key == "p_rate_tau_s" else xl
            fn = f"{mission}_{fname}"
            if plot_error_vs(mr, key, xl2, d / fn, title):
                plots.append((fn, f"error against {xl2} ({mission})"))
        fn = f"{mission}_error_distribution.png"
        if plot_distributions(mr, d / fn, title):
            plots.append((fn, f"distribution of RMS and max error per controller ({mission})"))
        if stability and any(r.get("p_A_t") is not None for r in mr):
            mref = next((m for m in meta.get("missions", []) if m["key"] == mission), None)
            rates = sorted({r["rate_hz"] for r in mr if r.get("rate_hz")})
            pred = predicted_stability(mref, (meta.get("scenarios") or {}).get(mission), rates) if mref else {}
            summary.setdefault("predicted_stable_A_t", {})[mission] = {str(k): v for k, v in pred.items()}
            fn = f"{mission}_stability_At_rate.png"
            if plot_stability(mr, pred, d / fn, f"{title}: L1 law, A_t x control rate"):
                plots.append((fn, f"stability region over A_t x control rate vs offboard design ({mission})"))
    tp = throughput(meta, rows)
    summary["throughput"] = tp
    lines += ["## Throughput", "",
              f"Simulated {tp['sim_s']:.0f} flight-s in {tp['cpu_s']:.0f} CPU-s of the runs: "
              f"**{tp['sim_s_per_cpu_s']:.1f} sim-s per CPU-s** (per core, the runs' own thread time).", ""]
    if tp["sessions"]:
        lines += ["| session | executor | workers | runs | sim-s | wall-s | sim-s / wall-s / core |",
                  "|---|---|---|---|---|---|---|"]
        for s in tp["sessions"]:
            v = s.get("sim_s_per_wall_s_per_core")
            lines.append(f"| {s.get('started', '?')} | {s.get('executor', '?')} | {s.get('workers', '?')} | "
                         f"{s.get('runs', 0)} | {s.get('sim_s', 0):.0f} | {s.get('wall_s', 0):.0f} | "
                         f"{_f(v, '.1f') if v is not None else '-'} |")
        lines.append("")
    if plots:
        lines += ["## Plots", ""]
        for fn, cap in plots:
            lines += [f"### {cap}", "", f"![{cap}]({fn})", ""]
    (d / "summary.json").write_text(json.dumps(_finite(summary), indent=2, default=_json_default) + "\n")
    (d / "report.md").write_text("\n".join(lines) + "\n")
    return d / "report.md"


def _finite(o: Any) -> Any:
    """JSON has no infinity: failed-run statistics become null."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {str(k): _finite(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_finite(v) for v in o]
    return o


def _json_default(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, np.generic):
        return o.item()
    return str(o)
