"""One campaign run: a sample of the uncertainty set realized on the plant, flown, classified, as a row.

:func:`execute` is what the executors ship to a worker (a process of the local pool or a Dask worker): a
:class:`RunTask` carries everything the run needs (the mission's and the scenario's parsed YAML, the
sample's values and seed), so a worker needs the package installed but none of the campaign's files.

How each parameter reaches the plant (``model`` generic: the paper's plant, px4_sih: the SIH twin) is
documented in docs/campaigns.md; in short: masses, drag, wind, gusts and payload steps are scenario
overrides; the rate loop's gain is MC_*RATE_K (SIH) or the PID's P, I, D (generic); latency and rate-loop
dead time add whole control periods of command delay (simulate) or link latency (loopback); kappa_v is
the scenario's thrust efficiency (generic) and, on the SIH twin in simulate mode, where the rotors take
newtons, the equivalent thrust-model mismatch: rotors and believed airframe scaled together.
"""

from __future__ import annotations

import copy
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from plant_emulator.scenario import PRESET_DIR, Scenario, ScenarioError, load_scenario, scenario_from_dict

from .. import mission as mission_mod
from .. import simulate
from .spec import NOMINAL_SAMPLE, PARAMETERS, Campaign, CampaignError, FailureRules, MissionRef, RunSpec

OUTCOMES = ("ok", "unstable", "diverged", "geofence", "saturation", "limits", "infeasible", "failsafe", "error")
FAILURES = tuple(o for o in OUTCOMES if o != "ok")
# runs whose error figures mean nothing (the flight did not happen or did not stay under control); the
# statistics count them as an infinite error. "saturation" and "limits" runs keep their measured error:
# the law kept tracking, but the actuators or the daemon's failsafe envelope (tilt) were exceeded.
HARD_FAILURES = ("unstable", "diverged", "geofence", "infeasible", "failsafe", "error")
FIGURES = ("rms_position_error_m", "max_position_error_m", "final_position_error_m", "max_thrust_n",
           "max_body_rate_rad_s", "max_tilt_deg", "max_sigma_v", "thrust_sat_share", "rate_sat_share",
           "hf_rate_rad_s", "duration_s", "sim_s", "cpu_s", "wall_s")


@dataclass(frozen=True)
class RunTask:
    """Everything one run needs, picklable and free of file paths the worker would have to read."""

    spec: RunSpec
    campaign: str
    mode: str
    mission: MissionRef
    scenario_name: str
    scenario_data: dict
    duration_s: float | None
    warmup_s: float
    diverge_m: float
    physics_hz: float
    failure: FailureRules


# -- tasks ---------------------------------------------------------------------------------------------
def scenario_path(name_or_path: str, base_dir: Path | None = None) -> Path:
    p = Path(name_or_path)
    if not (p.suffix or "/" in name_or_path):
        return PRESET_DIR / f"{name_or_path}.yaml"
    if base_dir is not None and not p.is_absolute() and not p.exists():
        return base_dir / p
    return p


def scenario_source(name_or_path: str, base_dir: Path | None = None) -> tuple[str, dict]:
    """(name, parsed YAML) of a scenario preset name or YAML path."""
    p = scenario_path(name_or_path, base_dir)
    load_scenario(p)  # validates, and names the field when the file is wrong
    return p.stem, yaml.safe_load(p.read_text()) or {}


def make_tasks(c: Campaign) -> list[RunTask]:
    """The campaign's runs as tasks; checks that every parameter applies to each mission's plant.

    Raises:
        CampaignError: a parameter that the mission's plant model cannot take, naming it.
    """
    base_dir = Path(c.source).resolve().parent if c.source else None
    scen: dict[str, tuple[str, dict]] = {}
    for i, m in enumerate(c.missions):
        try:
            ms = mission_mod.parse_mission(copy.deepcopy(m.data), m.path)
        except mission_mod.MissionError as e:
            raise CampaignError(f"missions[{i}]", f"mission {m.key} is not valid: {e}", c.source) from e
        name = c.scenario or ms.scenario
        try:
            scen[m.key] = scenario_source(name, base_dir)
            if c.mode == "loopback" and not (scen[m.key][1].get("initial") or {}).get("landed", False):
                # `offboard fly` takes off and lands: an airborne preset flies its _ground variant, as fly does
                ground = PRESET_DIR / f"{scen[m.key][0]}_ground.yaml"
                if not ground.is_file():
                    raise CampaignError("mode", f"loopback flights take off from the ground, but mission {m.key}'s "
                                        f"scenario {scen[m.key][0]} starts in the air and has no _ground variant",
                                        c.source)
                scen[m.key] = scenario_source(str(ground))
        except ScenarioError as e:
            raise CampaignError("scenario", f"mission {m.key}: {e}", c.source) from e
        model = scen[m.key][1].get("model", "generic")
        for p in c.parameters:
            if model not in PARAMETERS[p].models:
                raise CampaignError(f"parameters.{p}", f"does not apply to mission {m.key}'s plant "
                                    f"{scen[m.key][0]} (model {model}); it needs model "
                                    f"{' or '.join(PARAMETERS[p].models)}", c.source)
    missions = {m.key: m for m in c.missions}
    return [RunTask(spec=r, campaign=c.name, mode=c.mode, mission=missions[r.mission],
                    scenario_name=scen[r.mission][0], scenario_data=scen[r.mission][1], duration_s=c.duration_s,
                    warmup_s=c.warmup_s, diverge_m=c.diverge_m, physics_hz=c.physics_hz, failure=c.failure)
            for r in c.runs()]


# -- realizing a sample --------------------------------------------------------------------------------
@dataclass
class Realized:
    """A sample turned into a plant, a mission and simulate.run arguments."""

    overrides: dict
    mission: mission_mod.Mission
    rate_hz: float
    delay_steps: int | None
    inner_loop: str | None
    px4_params: dict[str, float]
    latency_s: float
    loss: float


def _nominal(values: Mapping[str, float], name: str, default: float) -> float:
    v = values.get(name)
    return float(default if v is None else v)


def realize(values: Mapping[str, float], base: Scenario, base_data: Mapping[str, Any], mission: mission_mod.Mission,
            mode: str, warmup_s: float) -> Realized:
    """Scenario overrides, the mission as flown and the loop arguments for one sample."""
    model = getattr(base, "model", "generic")
    sih = model == "px4_sih"
    ov: dict[str, Any] = {}
    m = mission
    mass = float(base.mass_kg) * _nominal(values, "mass_ratio", 1.0)
    if "mass_ratio" in values:
        ov["mass_kg"] = mass
        r = values["mass_ratio"]
        ov["mass_changes"] = [{"t_s": t, "mass_kg": mk * r} for t, mk in base.mass_changes]
    kv = _nominal(values, "kappa_v_ratio", 1.0)
    if "kappa_v_ratio" in values:
        if sih:
            # rotors kv x stronger than the airframe believes. In simulate mode the rotors take newtons,
            # so the mismatch is the believed airframe scaled with them (the law is homogeneous in m^).
            ov.setdefault("actuator", {})["thrust_max_n"] = float(base.actuator.thrust_max_n) * kv
            if mode == "simulate":
                nom = m.vehicle.nominal
                nom = replace(nom, mass_kg=nom.mass_kg * kv, thrust_min_n=nom.thrust_min_n * kv,
                              thrust_max_n=nom.thrust_max_n * kv)
                m = m.with_vehicle(replace(m.vehicle, nominal=nom))
        else:
            ov["thrust_efficiency"] = float(base.thrust_efficiency) * kv
    if "kappa_omega_ratio" in values or "kappa_omega_coupling" in values:
        k = _nominal(values, "kappa_omega_ratio", 1.0)
        if sih:
            ov["inertia"] = (np.asarray(base.inertia, dtype=float) / k).tolist()
        else:
            e = np.asarray(base.torque_effectiveness, dtype=float) * k
            c = _nominal(values, "kappa_omega_coupling", 0.0)
            e = e + c * float(np.mean(np.diag(e))) * (np.ones((3, 3)) - np.eye(3))
            ov["torque_effectiveness"] = e.tolist()
    if "drag_ratio" in values:
        ov["drag_n_per_mps"] = (np.broadcast_to(np.asarray(base.drag_n_per_mps, dtype=float), (3,))
                                * values["drag_ratio"]).tolist()
    if "wind_mps" in values or "wind_direction_deg" in values or "gust_sigma_mps" in values:
        w = ov.setdefault("wind", {})
        if "wind_mps" in values or "wind_direction_deg" in values:
            speed = _nominal(values, "wind_mps", 0.0)
            d = math.radians(_nominal(values, "wind_direction_deg", 0.0))
            w["mean_mps"] = [speed * math.cos(d), speed * math.sin(d), 0.0]
        if "gust_sigma_mps" in values:
            w["gust_sigma_mps"] = values["gust_sigma_mps"]
    if values.get("payload_kg"):
        t_mission = _nominal(values, "payload_t_s", 0.5 * float(m.trajectory.duration))
        steps = [{"t_s": t, "mass_kg": mk} for t, mk in base.mass_changes]
        if "mass_changes" in ov:
            steps = ov["mass_changes"]
        steps.append({"t_s": warmup_s + t_mission, "mass_kg": mass + values["payload_kg"]})
        ov["mass_changes"] = sorted(steps, key=lambda s: s["t_s"])
    inner = None
    px4: dict[str, float] = {}
    if "rate_gain_ratio" in values:
        g = values["rate_gain_ratio"]
        if sih:
            bp = dict(base.px4_params)
            for ax in ("MC_ROLLRATE_K", "MC_PITCHRATE_K", "MC_YAWRATE_K"):
                px4[ax] = bp.get(ax, 1.0) * g
        else:
            rc = base.rate_controller
            ov["rate_controller"] = {"p": (np.asarray(rc.p) * g).tolist(), "i": (np.asarray(rc.i) * g).tolist(),
                                     "d": (np.asarray(rc.d) * g).tolist()}
    if "rate_tau_s" in values:
        ov.setdefault("rate_controller", {}).update(mode="first_order", tau_s=values["rate_tau_s"])
        inner = "first_order"
    if px4:
        ov["px4_params"] = {**dict(base_data.get("px4_params") or {}), **px4}
    if "A_t" in values:
        m = replace(m, gains=replace(m.gains, A_t=float(values["A_t"])))
    rate = _nominal(values, "rate_hz", float(m.rate_hz))
    latency = _nominal(values, "latency_s", 0.0)
    dead = _nominal(values, "rate_dead_time_s", 0.0)
    extra = int(round((dead + (latency if mode == "simulate" else 0.0)) * rate))
    delay = 1 + extra if extra > 0 else None
    return Realized(overrides=ov, mission=m, rate_hz=rate, delay_steps=delay, inner_loop=inner, px4_params=px4,
                    latency_s=latency, loss=_nominal(values, "loss", 0.0))


def _merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(dict(base))
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


# -- classification ------------------------------------------------------------------------------------
def classify(res: simulate.SimResult, m: mission_mod.Mission, rules: FailureRules) -> tuple[str, dict[str, float]]:
    """(outcome, extra figures) of an in-process run (docs/campaigns.md, "Outcomes")."""
    s = res.summary
    mask = res.t >= simulate.SUMMARY_SKIP_S
    if not np.any(mask):
        mask = np.ones_like(res.t, dtype=bool)
    w = res.body_rates[mask, :2]
    hf = float(np.max(np.sqrt(np.mean(np.diff(w, n=2, axis=0) ** 2, axis=0))) / 4.0) if len(w) > 3 else 0.0
    nom = m.vehicle.nominal
    thr = res.thrust_n[mask]
    span = nom.thrust_max_n - nom.thrust_min_n
    thrust_sat = float(np.mean((thr >= nom.thrust_max_n - 1e-3 * span) | (thr <= nom.thrust_min_n + 1e-3 * span)))
    rmax = min(m.gains.max_body_rate, m.limits.max_body_rate_rad_s)
    rate_sat = float(np.mean(np.any(np.abs(res.body_rates[mask]) >= 0.999 * rmax, axis=1)))
    err = res.error
    extra = {"hf_rate_rad_s": hf, "thrust_sat_share": thrust_sat, "rate_sat_share": rate_sat,
             "final_position_error_m": float(err[-1]) if len(err) else math.nan}
    arm = res.position + np.array([0.0, 0.0, -float(m.flight.takeoff_altitude_m)])  # arming-point frame
    outside = bool(np.any(arm < m.limits.geofence_min) or np.any(arm > m.limits.geofence_max))
    if hf > rules.hf_rate_rad_s or rate_sat > rules.limit_cycle_share:
        return "unstable", extra
    if s.get("diverged") or s.get("rms_position_error_m") is None:
        return "diverged", extra
    if outside:
        return "geofence", extra
    if max(thrust_sat, rate_sat) > rules.saturation_share:
        return "saturation", extra
    tilt = s.get("max_tilt_deg")
    if tilt is not None and tilt > m.limits.max_tilt_deg:
        return "limits", extra
    return "ok", extra


# -- one run -------------------------------------------------------------------------------------------
_MISSIONS: dict[str, mission_mod.Mission] = {}
_SCENARIOS: dict[str, Scenario] = {}


def _mission(ref: MissionRef) -> mission_mod.Mission:
    m = _MISSIONS.get(ref.sha256)
    if m is None:
        m = _MISSIONS[ref.sha256] = mission_mod.parse_mission(copy.deepcopy(ref.data), ref.path)
    return m


def _base_scenario(name: str, data: dict) -> Scenario:
    key = json.dumps(data, sort_keys=True, default=str)
    sc = _SCENARIOS.get(key)
    if sc is None:
        sc = _SCENARIOS[key] = scenario_from_dict(copy.deepcopy(data), name=name, source=name)
    return sc


def base_row(task: RunTask) -> dict[str, Any]:
    r = task.spec
    row: dict[str, Any] = {
        "run_id": r.run_id, "index": r.index, "campaign": task.campaign, "mission": r.mission,
        "mission_sha256": task.mission.sha256[:12], "sample": r.sample, "nominal": r.sample == NOMINAL_SAMPLE,
        "controller": r.controller, "mode": task.mode, "scenario": task.scenario_name, "seed": r.seed,
    }
    for name in PARAMETERS:
        row[f"p_{name}"] = r.values.get(name)
    return row


def execute(task: RunTask) -> dict[str, Any]:
    """Fly one run and return its row (never raises: a failure is a row with outcome "error")."""
    row = base_row(task)
    row.update({k: None for k in FIGURES})
    row.update(outcome="error", message="", rate_hz=None, delay_steps=None,
               worker=f"{socket.gethostname()}:{os.getpid()}")
    t0, c0 = time.perf_counter(), time.thread_time()
    try:
        m = _mission(task.mission)
        base = _base_scenario(task.scenario_name, task.scenario_data)
        rz = realize(task.spec.values, base, task.scenario_data, m, task.mode, task.warmup_s)
        row["rate_hz"] = rz.rate_hz
        row["delay_steps"] = rz.delay_steps if rz.delay_steps is not None else 1
        try:
            sc = scenario_from_dict(_merge(task.scenario_data, rz.overrides), name=task.scenario_name,
                                    source=task.scenario_name)
        except ScenarioError as e:
            row.update(outcome="infeasible", message=str(e))
            return row
        if task.mode == "loopback":
            _loopback(task, rz, row)
        else:
            res = simulate.run(rz.mission, scenario=sc, controller=task.spec.controller, rate_hz=rz.rate_hz,
                               inner_loop=rz.inner_loop, delay_steps=rz.delay_steps, physics_hz=task.physics_hz,
                               seed=task.spec.seed, duration=task.duration_s, diverge_m=task.diverge_m,
                               warmup_s=task.warmup_s)
            s = res.summary
            outcome, extra = classify(res, rz.mission, task.failure)
            for k in ("rms_position_error_m", "max_position_error_m", "max_thrust_n", "max_body_rate_rad_s",
                      "max_tilt_deg", "max_sigma_v", "duration_s"):
                row[k] = s.get(k)
            row.update(extra)
            row["sim_s"] = task.warmup_s + float(s.get("duration_s") or 0.0)
            row["outcome"] = outcome
    except Exception as e:  # a run that cannot be flown is a result, not the campaign's end
        row.update(outcome="error", message=f"{type(e).__name__}: {e} | "
                   + traceback.format_exc(limit=3).strip().splitlines()[-1][:300])
    finally:
        row["wall_s"] = time.perf_counter() - t0
        row["cpu_s"] = time.thread_time() - c0
    return row


# -- loopback ------------------------------------------------------------------------------------------
def _loopback(task: RunTask, rz: Realized, row: dict[str, Any]) -> None:
    """A full MAVLink flight of the run against the built-in emulator (``offboard fly``, lockstep)."""
    with tempfile.TemporaryDirectory(prefix="campaign-run-") as tmp:
        d = Path(tmp)
        mdata = copy.deepcopy(task.mission.data)
        if "A_t" in task.spec.values:
            mdata.setdefault("gains", {})["A_t"] = float(task.spec.values["A_t"])
        if task.duration_s is not None:
            mdata["trajectory"]["duration_s"] = min(float(mdata["trajectory"].get("duration_s", 1e9)),
                                                    task.duration_s)
        (d / "mission.yaml").write_text(yaml.safe_dump(mdata))
        sdata = _merge(task.scenario_data, rz.overrides)
        (d / "scenario.yaml").write_text(yaml.safe_dump(sdata))
        cmd = [sys.executable, "-m", "offboard", "fly", str(d / "mission.yaml"), "--scenario", str(d / "scenario.yaml"),
               "--controller", task.spec.controller, "--rate", f"{rz.rate_hz:g}", "--seed", str(task.spec.seed % 2**31),
               "--summary", str(d / "summary.json"), "--log", str(d / "logs"), "--quiet"]
        if rz.latency_s > 0 or rz.loss > 0:
            link = {"latency_s": rz.latency_s, "loss": rz.loss}
            (d / "impairment.yaml").write_text(yaml.safe_dump({"uplink": link, "downlink": link}))
            cmd.append(f"--emulator-arg=--impairment={d / 'impairment.yaml'}")
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
        summ = json.loads((d / "summary.json").read_text()) if (d / "summary.json").exists() else {}
    for k in ("rms_position_error_m", "max_position_error_m", "max_thrust_n", "max_body_rate_rad_s", "max_tilt_deg",
              "max_sigma_v", "duration_s"):
        row[k] = summ.get(k)
    row["sim_s"] = float(summ.get("duration_s") or 0.0)
    if proc.returncode == 0 and summ.get("completed", True):
        row["outcome"] = "ok"
    elif proc.returncode == 5:
        row["outcome"] = "failsafe"
        row["message"] = str(summ.get("failsafe") or proc.stderr.strip().splitlines()[-1:])
    else:
        row["outcome"] = "error"
        row["message"] = f"offboard fly exit {proc.returncode}: " + " ".join(proc.stderr.strip().splitlines()[-2:])
