"""``offboard design MISSION``: the L1 design report, and the pre-arm check built on it.

    offboard design MISSION [--scenario NAME|FILE|none] [--json FILE] [--rate HZ]
                    [--controller NAME] [--inner-loop vehicle|fopdt|pid|first_order] [--tau-r S]
                    [--delay N] [--position-every N] [--rho-in paper|l1|exact]

This is the edge: it reads the mission (``offboard.mission``) and the true plant
(``plant_emulator.scenario``), turns them into plain arguments and calls the pure computations of
:mod:`offboard.control.design`. It prints a table and optionally writes every figure as JSON.

Pre-arm rule (:func:`preflight_check`, called by the flight daemon before arming):

* REFUSE when A of (43) is not Hurwitz (the error system itself is unstable);
* REFUSE when the linearised sampled-data offboard loop (the law at the flight rate, the command delay,
  the rate-loop model) has a spectral radius >= 1 on any axis;
* WARN (never refuse) when the loop's gain margin is below 6 dB (k_hi < 2 or k_lo > 0.5) or its delay
  margin below 20 ms on any axis, when condition (53) fails or its margin is negative, when gamma_1 >
  gamma1_bar, when A_t is within 15 % of the sampled-data stability boundary, and when the paper-literal
  law (no bias compensation) is predicted to hang more than 5 cm low. Table I itself fails (53) by about
  3e-4 with C^ (and by 2e-2 with the true-gain C), yet flies well: (53) is sufficient, not necessary.

The rate-loop model (``inner_loop``): "vehicle" / "fopdt" is the vehicle file's ``rate_loop`` block (the
autopilot the daemon flies: for px4_sih_quadx a first order plus dead time fitted to PX4 SITL); "pid" /
"first_order" are the scenario's emulated loop. Default: the loop that will actually be flown. With no
scenario (``offboard fly --connect``: a real PX4) and with a scenario whose model is ``px4_sih`` (the
emulator's SIH twin, which runs PX4's rate loop) that is the vehicle file's loop when it has one (the
scenario still supplies the true mass, drag and thrust gain); with a generic scenario, the scenario's
emulated loop; else a first-order 25 ms loop. The fitted dead time holds the MAVLink transport, so with
it the default command delay is 0 periods (1 otherwise).

Exit codes of ``offboard design``: 0 report written and the pre-arm check passes, 1 the pre-arm check
would refuse (the report is still printed), 2 a bad mission / scenario / argument (as every offboard
command).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .control.design import (
    NORM_LABELS,
    NORM_NAMES,
    RHO_IN_READINGS,
    DesignInputs,
    HoverPlant,
    RateLoopModel,
    analyse,
    analysis_to_dict,
)
from .control.params import ControllerConfig
from .mission import law_gains

OFFBOARD_LAWS = ("l1", "l1-paper", "backstepping")
INNER_LOOP_CHOICES = ("vehicle", "fopdt", "pid", "first_order")
A_T_BOUNDARY_WARN = 0.85  # warn when |A_t| > 85 % of the sampled-data stability boundary
SAG_WARN_M = 0.05
GAIN_MARGIN_WARN = 2.0  # warn below 6 dB: k_hi < 2 or k_lo > 1/2
DELAY_MARGIN_WARN_S = 0.020  # warn when 20 ms more dead time would destabilise the loop


# ------------------------------------------------------------------------------------------------------
# Inputs from the mission and the scenario
# ------------------------------------------------------------------------------------------------------


def _controller_config(mission: Any, controller: str, rate_hz: float | None) -> ControllerConfig:
    """The mission's ControllerConfig with the gains the named law actually flies with
    (offboard.mission.law_gains, as offboard.mission.build_controller builds it)."""
    cfg = mission.controller_config(rate_hz)
    return replace(cfg, gains=law_gains(controller, cfg.gains))


def _load_scenario(mission: Any, scenario: Any):
    """None: the mission's scenario; "none": no scenario (nominal only); a name/path; or a Scenario."""
    if isinstance(scenario, str) and scenario.lower() == "none":
        return None
    if scenario is None:
        scenario = getattr(mission, "scenario", None)
        if not scenario:
            return None
    if isinstance(scenario, str | Path):
        from plant_emulator.scenario import load_scenario

        return load_scenario(str(scenario))
    return scenario


def scenario_models(sc: Any, inner_loop: str | None = None, tau_r: float | None = None) -> dict[str, Any]:
    """Plain arguments for :func:`offboard.control.design.analyse` from a plant_emulator Scenario:
    the true kappa_v, kappa_w, hover thrust, the hover plant and the rate-loop model."""
    kappa_v = float(sc.kappa_v)
    kappa_w = np.asarray(sc.kappa_omega, dtype=float).reshape(3, 3)
    drag = np.broadcast_to(np.asarray(sc.drag_n_per_mps, dtype=float), (3,)) / float(sc.mass_kg)
    act = sc.actuator
    plant = HoverPlant(
        kappa_v=kappa_v,
        hover_thrust_n=float(sc.hover_thrust_n),
        drag_per_s=tuple(float(x) for x in drag),
        motor_tau_s=float(getattr(act, "motor_tau_s", 0.0)),
        source=f"scenario {getattr(sc, 'name', '?')}",
    )
    rc = sc.rate_controller
    kind = inner_loop or rc.mode
    j_ctrl = np.asarray(getattr(rc, "inertia", None) if getattr(rc, "inertia", None) is not None
                        else np.diag(np.asarray(sc.inertia, dtype=float).reshape(-1)[:3]), dtype=float)
    if j_ctrl.shape != (3, 3):
        j_ctrl = np.diag(np.asarray(j_ctrl, dtype=float).reshape(-1)[:3])
    accel = np.diag(kappa_w @ j_ctrl)  # w' = J^-1 E J_ctrl alpha (diagonal part)
    tup = lambda v: tuple(float(x) for x in np.broadcast_to(np.asarray(v, dtype=float), (3,)))  # noqa: E731
    rate_loop = RateLoopModel(
        kind=kind,
        tau_s=float(tau_r if tau_r is not None else rc.tau_s),
        p=tup(rc.p),
        i=tup(rc.i),
        d=tup(rc.d),
        ff=tup(rc.ff),
        hz=float(rc.hz),
        d_cutoff_hz=float(rc.d_cutoff_hz),
        accel_gain=tuple(float(x) for x in accel),
        torque_tau_s=float(getattr(act, "torque_tau_s", 0.0)),
    )
    return {"kappa_v": kappa_v, "kappa_omega": kappa_w, "hover_thrust_n": float(sc.hover_thrust_n),
            "plant": plant, "rate_loop": rate_loop}


# ------------------------------------------------------------------------------------------------------
# The report
# ------------------------------------------------------------------------------------------------------


def _vehicle_rate_loop(mission: Any) -> RateLoopModel | None:
    veh = getattr(mission, "vehicle", None)
    return getattr(veh, "rate_loop", None)


def design_report(
    mission: Any,
    scenario: Any = None,
    rate_hz: float | None = None,
    *,
    controller: str | None = None,
    inner_loop: str | None = None,
    tau_r: float | None = None,
    delay_steps: int | None = None,
    rho_in_reading: str = "paper",
    position_every: int = 1,
) -> dict[str, Any]:
    """Every figure of the design report for ``mission`` as JSON-serialisable data.

    scenario: None (the mission's), "none" (nominal only: no true-gain C, the nominal model as the
    plant of the loop analysis, a first-order rate loop), a preset name / YAML path, or a Scenario.
    rate_hz: the loop rate (default the mission's). controller: the law (default the mission's).
    inner_loop: "vehicle" | "fopdt" (the vehicle file's rate_loop) | "pid" | "first_order" (the
    scenario's); default: the loop that is flown (module docstring);
    tau_r: the first-order time constant (s); delay_steps: command delay in control periods (None: 0
    with the fitted FOPDT, whose dead time holds the transport, 1 otherwise); position_every: the
    position refreshed every N periods (PX4 at 250 Hz delivers it at 125 Hz: 2).
    The result's "analysis" holds the figures; each norm, condition and bound names the C it used
    ("nominal" = C^ with kappa^, "true" = C with the true kappa); "preflight" holds the pre-arm verdict.
    """
    ctrl = controller or getattr(mission, "controller", "l1")
    cfg = _controller_config(mission, ctrl, rate_hz)
    sc = _load_scenario(mission, scenario)
    inputs = DesignInputs.from_any(getattr(mission, "design", None))
    if inner_loop is not None and inner_loop not in INNER_LOOP_CHOICES:
        raise ValueError(f"inner_loop must be one of {', '.join(INNER_LOOP_CHOICES)}, got {inner_loop!r}")
    vrl = _vehicle_rate_loop(mission)
    twin = sc is not None and getattr(sc, "model", "generic") == "px4_sih"  # the emulator's SIH twin runs PX4's loop
    use_vehicle = inner_loop in ("vehicle", "fopdt") or (inner_loop is None and vrl is not None
                                                          and (sc is None or twin))
    if use_vehicle and vrl is None:
        raise ValueError(f"--inner-loop {inner_loop}: the vehicle file has no rate_loop block")
    if use_vehicle and inner_loop == "fopdt" and vrl.kind != "fopdt":
        raise ValueError(f"--inner-loop fopdt: the vehicle file's rate_loop is {vrl.kind!r}")
    rl_vehicle = vrl if use_vehicle else None
    if rl_vehicle is not None and tau_r is not None and rl_vehicle.kind == "first_order":
        rl_vehicle = replace(rl_vehicle, tau_s=float(tau_r))
    if sc is not None:
        sm = scenario_models(sc, None if use_vehicle else inner_loop, tau_r)
        kw = dict(kappa_v_true=sm["kappa_v"], kappa_omega_true=sm["kappa_omega"],
                  hover_thrust_n=sm["hover_thrust_n"], plant=sm["plant"],
                  rate_loop=rl_vehicle if rl_vehicle is not None else sm["rate_loop"])
        sc_name = getattr(sc, "name", str(scenario))
    else:
        rl = rl_vehicle or RateLoopModel(kind=inner_loop or "first_order",
                                         tau_s=tau_r if tau_r is not None else 0.025)
        motor = rl.thrust_tau_s if rl.thrust_tau_s is not None else 0.0
        kw = dict(plant=HoverPlant.nominal(cfg.nominal, motor), rate_loop=rl)
        sc_name = None
    loop_modelled = ctrl in OFFBOARD_LAWS
    a = analyse(cfg, inputs, delay_steps=delay_steps, loop=loop_modelled, rho_in_reading=rho_in_reading,
                position_every=position_every, **kw)
    d = analysis_to_dict(a)
    if sc is not None:
        d["hover_thrust_source"] = "true hover thrust g / kappa_v of the scenario"
    if not loop_modelled:
        d["notes"].append(f"controller {ctrl!r} is not the offboard L1 law: sampled-data loop not analysed")
    report = {
        "mission": getattr(mission, "name", None),
        "scenario": sc_name,
        "controller": ctrl,
        "rate_hz": cfg.rate_hz,
        "delay_steps": a.loop.delay_steps if a.loop is not None else delay_steps,
        "rate_loop_source": "vehicle file" if rl_vehicle is not None else ("scenario" if sc is not None else "default"),
        "position_every": position_every,
        "rho_in_reading": rho_in_reading,
        "analysis": d,
    }
    report["preflight"] = _verdict(report)
    return report


# ------------------------------------------------------------------------------------------------------
# The pre-arm check
# ------------------------------------------------------------------------------------------------------


@dataclass
class PreflightVerdict:
    """ok: arming allowed; reasons: why not (empty when ok); warnings: what the user should know;
    report: the full :func:`design_report`."""

    ok: bool
    reasons: list[str]
    report: dict[str, Any]
    warnings: list[str] = field(default_factory=list)


def _vertical_At(loop: dict) -> bool:
    """True when the down axis flies an A_t of its own (gains.vertical)."""
    axes = loop.get("A_t_axes") or {}
    return "z" in axes and axes["z"] != loop["A_t"]


def _verdict(report: dict[str, Any]) -> dict[str, Any]:
    a = report["analysis"]
    reasons: list[str] = []
    warnings: list[str] = []
    if not a["error_system"]["A_hurwitz"]:
        reasons.append("A of the error system (43) is not Hurwitz: the gains do not stabilise the error dynamics")
    loop = a.get("loop")
    if loop is not None:
        if not loop["stable"]:
            rng = loop["A_t_most_negative_stable"]
            hint = f"; A_t must be in [{rng:.1f}, 0)" if rng is not None else "; no stable A_t found"
            reasons.append(
                f"the sampled-data offboard loop is unstable at {loop['rate_hz']:g} Hz with a "
                f"{loop['delay_steps']}-sample command delay (spectral radius {loop['spectral_radius']:.4f} on axis "
                f"{loop['worst_axis']}, A_t = {(loop.get('A_t_axes') or {}).get(loop['worst_axis'], loop['A_t']):g}"
                f"{' of gains.vertical' if loop['worst_axis'] == 'z' and _vertical_At(loop) else ''}){hint}"
            )
        else:
            lo = loop["A_t_current_interval"][0] if loop["A_t_current_interval"] else None
            if lo is not None and abs(loop["A_t"]) > A_T_BOUNDARY_WARN * abs(lo):
                warnings.append(
                    f"A_t = {loop['A_t']:g} is within {100 * (1 - A_T_BOUNDARY_WARN):.0f} % of the sampled-data "
                    f"stability boundary A_t = {lo:.1f} at {loop['rate_hz']:g} Hz"
                )
            for ax, (k_lo, k_hi) in (loop.get("gain_margin") or {}).items():
                if k_hi is not None and k_hi < GAIN_MARGIN_WARN:
                    warnings.append(
                        f"axis {ax}: gain margin {20 * np.log10(k_hi):.1f} dB (the loop goes unstable with the "
                        f"command x{k_hi:.2f}) at {loop['rate_hz']:g} Hz: less than 6 dB"
                    )
                if k_lo is not None and k_lo > 1.0 / GAIN_MARGIN_WARN:
                    warnings.append(
                        f"axis {ax}: lower gain margin: unstable with the command x{k_lo:.2f} at "
                        f"{loop['rate_hz']:g} Hz (less than 6 dB)"
                    )
            for ax, dm in (loop.get("delay_margin_s") or {}).items():
                if dm is not None and dm < DELAY_MARGIN_WARN_S:
                    warnings.append(
                        f"axis {ax}: delay margin {1e3 * dm:.1f} ms at {loop['rate_hz']:g} Hz: "
                        f"{1e3 * DELAY_MARGIN_WARN_S:.0f} ms more lag in the rate loop would destabilise it"
                    )
    for label, c in a["condition_53"].items():
        if not c["holds"]:
            warnings.append(
                f"condition (53) fails with {'C^ (nominal gains)' if label == 'nominal' else 'C (true gains)'}: "
                f"margin {c['margin']:+.3e} (rho_in reading {c['rho_in_reading']!r}); the L1 bounds are not "
                "guaranteed"
            )
    for label, b in a["bounds"].items():
        which = "C^" if label == "nominal" else "C"
        if b["gamma_1"] is None:
            warnings.append(
                f"(||G|| + ||H B_f||) L_rho_r = {b['loop_gain']:.4g} >= 1 with {which}: gamma_1 (65) and "
                "gamma_2 (67) are unbounded"
            )
        elif not b["gamma1_ok"]:
            warnings.append(f"gamma_1 = {b['gamma_1']:.4g} exceeds gamma1_bar with {which} (65)")
    sag = a["hover_sag"]
    if not sag["compensated"] and sag["static_error_m"] is not None and sag["static_error_m"] > SAG_WARN_M:
        warnings.append(
            f"without bias compensation the law hangs about {100 * sag['static_error_m']:.1f} cm low at "
            f"{report['rate_hz']:g} Hz (set gains.bias_compensation: true)"
        )
    return {"ok": not reasons, "reasons": reasons, "warnings": warnings}


def preflight_check(
    mission: Any,
    scenario: Any = None,
    rate_hz: float | None = None,
    *,
    controller: str | None = None,
    inner_loop: str | None = None,
    delay_steps: int | None = None,
    position_every: int = 1,
) -> PreflightVerdict:
    """The pre-arm check (rule in the module docstring): refuse on a non-Hurwitz A or an unstable
    sampled-data loop at the flight rate; warn on gain and delay margins, (53), gamma_1, A_t margin and
    hover sag. The rate loop is the vehicle file's when it has one (see :func:`design_report`)."""
    rep = design_report(mission, scenario, rate_hz, controller=controller, inner_loop=inner_loop,
                        delay_steps=delay_steps, position_every=position_every)
    v = rep["preflight"]
    return PreflightVerdict(ok=bool(v["ok"]), reasons=list(v["reasons"]), report=rep, warnings=list(v["warnings"]))


# ------------------------------------------------------------------------------------------------------
# The terminal table
# ------------------------------------------------------------------------------------------------------


def _f(x: Any, fmt: str = ".5g") -> str:
    if x is None:
        return "inf/nan"
    if isinstance(x, bool):
        return "yes" if x else "no"
    return format(float(x), fmt)


def _c(z: Any) -> str:
    re_, im = z
    return f"{re_:.4g}" if abs(im) < 1e-9 else f"{re_:.4g}{'+' if im >= 0 else '-'}{abs(im):.4g}j"


def format_report(report: dict[str, Any]) -> str:
    """A readable terminal table of :func:`design_report`."""
    a = report["analysis"]
    es = a["error_system"]
    sets = list(a["norms"].keys())
    head = {"nominal": "C^ (nominal)", "true": "C (true kappa)"}
    w = 44
    L: list[str] = []
    L.append(
        f"L1 design report: mission {report['mission']}, scenario {report['scenario'] or 'none (nominal only)'}, "
        f"controller {report['controller']}, {report['rate_hz']:g} Hz (Ts = {1000 * a['Ts_s']:.3g} ms)"
    )
    L.append(f"M_H at T = {es['M_H_thrust_n']:.4g} N ({a.get('hover_thrust_source', es['M_H_source'])})")
    ev = [complex(*z) for z in es["A_eigenvalues"]]
    re_ = [z.real for z in ev]
    L.append(
        f"A (13x13): {'Hurwitz' if es['A_hurwitz'] else 'NOT Hurwitz'}, eigenvalues from {max(re_):.4g} to "
        f"{min(re_):.4g} (real parts); A_e = diag({', '.join(f'{x:g}' for x in es['A_e_diag'])})"
    )
    if sets:
        L.append("")
        L.append(f"{'L1 norms':<{w}}" + "".join(f"{head[s]:>22}" for s in sets))
        for n in NORM_NAMES:
            cells = []
            for s in sets:
                r = a["norms"][s][n]
                cells.append(f"{r['value']:.6g} (±{r['error_estimate']:.0e})")
            L.append(f"  {NORM_LABELS[n]:<{w - 2}}" + "".join(f"{c:>22}" for c in cells))
        L.append(
            f"  {'  (impulse part only, no feed-through D)':<{w - 2}}"
            + "".join(f"{'sH ' + format(a['norms'][s]['sH']['impulse_part'], '.5g'):>22}" for s in sets)
        )
        L.append(
            f"  {'':<{w - 2}}"
            + "".join(f"{'kCHe ' + format(a['norms'][s]['kinvCHe']['impulse_part'], '.5g'):>22}" for s in sets)
        )
        L.append("")
        c0 = a["condition_53"][sets[0]]
        L.append(f"Condition (53) (rho_in reading {c0['rho_in_reading']!r})" + "")
        rows = [
            ("LHS ||G|| + ||H B_f||", lambda c: _f(c["lhs"], ".6f")),
            ("RHS (rho_r - rho_in)/(L rho_r + b)", lambda c: _f(c["rhs"], ".6f")),
            ("margin RHS - LHS", lambda c: f"{c['margin']:+.3e} {'holds' if c['holds'] else 'FAILS'}"),
        ]
        for k in RHO_IN_READINGS:
            rows.append(
                (f"  margin, rho_in {k} ({c0['by_reading'][k]['rho_in']:.4g})",
                 lambda c, k=k: f"{c['by_reading'][k]['margin']:+.3e}")
            )
        for name, fn in rows:
            L.append(f"  {name:<{w - 2}}" + "".join(f"{fn(a['condition_53'][s]):>22}" for s in sets))
        L.append("    rho_in readings: paper = ||sH - I|| rho_0 (Table I's 0.45), l1 = ||sH|| rho_0 (51),")
        L.append("                     exact = sup_t ||e^{At}||_inf rho_0")
        L.append("")
        L.append("Bounds")
        brow = [
            ("rho_in (51)", "rho_in"),
            ("rho_ur (56)", "rho_ur"),
            ("gamma_1 (65)", "gamma_1"),
            ("gamma_2 (67)", "gamma_2"),
            ("rho = rho_r + gamma1_bar (57)", "rho"),
            ("rho_u = rho_ur + gamma_2", "rho_u"),
            ("gamma_1 <= gamma1_bar", "gamma1_ok"),
        ]
        for name, key in brow:
            L.append(f"  {name:<{w - 2}}" + "".join(f"{_f(a['bounds'][s][key]):>22}" for s in sets))
    L.append("")
    L.append("Filters (poles rad/s; -3 dB bandwidth rad/s: sigma_max / per diagonal channel)")
    for k, f in a["filters"].items():
        poles = ", ".join(_c(z) for z in f["poles"])
        ch = "/".join(_f(x, ".4g") for x in f["bandwidth_per_channel_rad_s"])
        L.append(f"  {k:<8} [{f['C_used']:<7}] poles {poles}")
        bw = _f(f["bandwidth_sigma_max_rad_s"], ".4g")
        L.append(f"  {'':<8}           bandwidth {bw} (sigma_max), {ch} (channels)")
    s = a["sampling"]
    sag = a["hover_sag"]
    L.append("")
    L.append(f"Sampling at Ts = {s['Ts']:.4g} s")
    L.append(f"  diag Phi(Ts) (63)          {', '.join(f'{x:.5g}' for x in np.diag(np.array(s['Phi'])))}")
    L.append(f"  diag e^(A_e Ts)            {', '.join(f'{x:.5g}' for x in np.diag(np.array(s['expAe'])))}")
    L.append(f"  diag -Phi^-1 e^(A_e Ts)    {', '.join(f'{x:.5g}' for x in np.diag(np.array(s['gain'])))}")
    L.append(
        f"  adaptation bias 1 - e^(A_v Ts) = {s['bias_factor_v']:.5g} (first order -A_v Ts = "
        f"{s['bias_factor_v_first_order']:.5g})"
    )
    L.append(
        f"  paper-literal hover sag: sigma_vz = {sag['sigma_vz']:.4g} m/s^2, "
        f"residual {sag['residual_mps2']:.4g} m/s^2, "
        f"static error {100 * sag['static_error_m']:.2f} cm (first order {sag['coefficient_m_per_s']:.3g} Ts = "
        f"{100 * sag['first_order_m']:.2f} cm; notes' 9.7 Ts = {100 * sag['notes_estimate_m']:.2f} cm)"
    )
    L.append(
        f"  this controller: bias compensation {'ON: expected sag 0' if sag['compensated'] else 'OFF'}"
        + ("" if sag["compensated"] else f": expected sag {100 * sag['expected_m']:.2f} cm")
    )
    loop = a.get("loop")
    L.append("")
    if loop is None:
        L.append("Sampled-data offboard loop: not analysed")
    else:
        pe = loop.get("position_every", 1)
        L.append(
            f"Sampled-data offboard loop at {loop['rate_hz']:g} Hz, {loop['delay_steps']}-sample command delay"
            + (f", position every {pe} periods" if pe > 1 else "")
            + f", {loop['rate_loop']}; plant: {loop['plant']}"
        )
        gm, dm = loop.get("gain_margin") or {}, loop.get("delay_margin_s") or {}
        for ax, v in loop["axes"].items():
            rho = v["spectral_radius"]
            decay = -np.log(rho) * loop["rate_hz"] if rho > 0 else float("inf")
            top = ", ".join(_c(z) for z in v["eigenvalues"][:2])
            L.append(
                f"  axis {ax}: spectral radius {rho:.5f} {'stable' if v['stable'] else 'UNSTABLE'}"
                f" (slowest mode {'decays' if decay > 0 else 'grows'} at {abs(decay):.3g}/s; largest eigenvalues {top})"
            )
            if ax in gm:
                k_lo, k_hi = gm[ax]
                hi_s = _f(k_hi, ".3g") if k_hi is not None else ">" + format(loop["gain_search"], "g")
                lo_s = _f(k_lo, ".3g") if k_lo is not None else "<" + format(1 / loop["gain_search"], "g")
                g_s = ("none (unstable)" if not v["stable"] else
                       f"x{lo_s} .. x{hi_s}" + (f" ({20 * np.log10(k_hi):+.1f} dB)" if k_hi is not None else ""))
                d = dm.get(ax)
                d_s = ("not computed" if d is None and not v["stable"] else
                       (f"{1e3 * d:.1f} ms" if d is not None else
                        ("n/a (pid model)" if "PID" in loop["rate_loop"] and ax != "z"
                         else f"> {1e3 * loop['delay_search_s']:.0f} ms")))
                L.append(f"          gain margin (command factor) {g_s}; delay margin {d_s}")
        edge = -loop["A_t_search_abs"][0]

        def _hi(hi: float) -> str:
            return f"{hi:.2f} (search limit)" if abs(hi - edge) < 1e-12 else f"{hi:.2f}"

        iv = ", ".join(f"[{lo:.2f}, {_hi(hi)}]" for lo, hi in loop["A_t_stable_intervals"]) or "none"
        vz = f" (x, y; z flies A_t = {loop['A_t_axes']['z']:g} of gains.vertical)" if _vertical_At(loop) else ""
        verdict = "STABLE" if loop["stable"] else "UNSTABLE"
        L.append(f"  A_t = {loop['A_t']:g}: {verdict}; stable A_t intervals {iv}{vz}")
        if loop["A_t_most_negative_stable"] is not None:
            L.append(f"  most negative stable A_t: {loop['A_t_most_negative_stable']:.2f} "
                     f"(searched |A_t| in {loop['A_t_search_abs'][0]:g}..{loop['A_t_search_abs'][1]:g})")
    for n in a["notes"]:
        L.append(f"note: {n}")
    pf = report["preflight"]
    L.append("")
    L.append(f"Pre-arm check: {'PASS' if pf['ok'] else 'REFUSE'}")
    for r in pf["reasons"]:
        L.append(f"  refuse: {r}")
    for r in pf["warnings"]:
        L.append(f"  warning: {r}")
    return "\n".join(L)


# ------------------------------------------------------------------------------------------------------
# CLI
# ------------------------------------------------------------------------------------------------------


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The ``design`` sub-command's arguments (offboard/cli.py calls this)."""
    p.add_argument("mission", help="mission YAML file (or a name in missions/)")
    p.add_argument("--scenario", metavar="NAME|FILE|none",
                   help="true plant for the true-gain C and the loop model (default: the mission's; "
                        "'none': nominal only)")
    p.add_argument("--json", metavar="FILE", help="write every figure as JSON here")
    p.add_argument("--rate", type=float, metavar="HZ", help="loop rate (default: the mission's)")
    p.add_argument("--controller", choices=OFFBOARD_LAWS + ("l1-onboard", "pid"),
                   help="law (default: the mission's)")
    p.add_argument("--inner-loop", choices=INNER_LOOP_CHOICES,
                   help="rate-loop model of the loop analysis: vehicle/fopdt = the vehicle file's rate_loop, "
                        "pid/first_order = the scenario's (default: the loop that is flown: the vehicle file's "
                        "on a real PX4 or the SIH twin, else the scenario's)")
    p.add_argument("--tau-r", type=float, metavar="S", help="first-order rate-loop time constant (s)")
    p.add_argument("--delay", type=int, default=None, metavar="N",
                   help="command delay in periods (default 1; 0 with the vehicle's fitted FOPDT, whose dead time "
                        "holds the transport)")
    p.add_argument("--position-every", type=int, default=1, metavar="N",
                   help="position refreshed every N periods (PX4 at 250 Hz delivers it at 125 Hz: 2)")
    p.add_argument("--rho-in", choices=RHO_IN_READINGS, default="paper",
                   help="reading of rho_in in (53) (default: paper, reproducing Table I)")


def design_main(args: argparse.Namespace) -> int:
    from plant_emulator.scenario import ScenarioError

    from .mission import MissionError, load, resolve_mission_path

    try:
        try:
            path = resolve_mission_path(args.mission)
        except Exception:
            path = Path(args.mission)
        mission = load(path)
        if args.rate is not None and not (0 < args.rate <= 10000):
            raise ValueError(f"--rate: expected a positive rate in Hz, got {args.rate:g}")
        if args.delay is not None and args.delay < 0:
            raise ValueError(f"--delay: expected >= 0, got {args.delay}")
        if args.position_every < 1:
            raise ValueError(f"--position-every: expected >= 1, got {args.position_every}")
        rep = design_report(mission, args.scenario, args.rate, controller=args.controller,
                            inner_loop=args.inner_loop, tau_r=args.tau_r, delay_steps=args.delay,
                            rho_in_reading=args.rho_in, position_every=args.position_every)
    except (MissionError, ScenarioError, ValueError, OSError) as e:
        print(f"offboard design: {e}", file=sys.stderr)
        return 2
    print(format_report(rep))
    if args.json:
        Path(args.json).write_text(json.dumps(rep, indent=2, allow_nan=False) + "\n")
        print(f"JSON written to {args.json}", file=sys.stderr)
    return 0 if rep["preflight"]["ok"] else 1
