"""How a sample reaches the plant, and how a run is classified."""

from __future__ import annotations

import numpy as np
import pytest

from offboard import mission, simulate
from offboard.campaign.runner import _merge, classify, realize
from offboard.campaign.spec import FailureRules
from plant_emulator.scenario import load_scenario, scenario_from_dict
from plant_emulator.scenario import yaml as _yaml  # the scenario module's yaml

SIH = "px4_sih_quadx"


def _base(name: str):
    from plant_emulator.scenario import PRESET_DIR

    data = _yaml.safe_load((PRESET_DIR / f"{name}.yaml").read_text())
    return load_scenario(name), data


def test_sih_sample_becomes_scenario_overrides_and_px4_params():
    base, data = _base(SIH)
    m = mission.load("missions/campaigns/hop_sih.yaml")
    v = {"mass_ratio": 1.3, "drag_ratio": 2.0, "wind_mps": 4.0, "wind_direction_deg": 90.0, "gust_sigma_mps": 1.0,
         "rate_gain_ratio": 0.7, "payload_kg": 0.2, "payload_t_s": 2.0, "rate_hz": 100.0, "latency_s": 0.02,
         "kappa_v_ratio": 1.2, "kappa_omega_ratio": 2.0, "A_t": -5.0}
    rz = realize(v, base, data, m, "simulate", warmup_s=1.0)
    sc = scenario_from_dict(_merge(data, rz.overrides), name=SIH)
    assert sc.mass_kg == pytest.approx(1.3)
    np.testing.assert_allclose(sc.drag_n_per_mps, 2.0)
    np.testing.assert_allclose(sc.wind.mean_mps, [0.0, 4.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(sc.wind.gust_sigma_mps, 1.0)
    assert sc.mass_changes == ((3.0, pytest.approx(1.5)),)  # warm-up + mission time, heavier airframe + payload
    assert sc.px4_params["MC_ROLLRATE_K"] == pytest.approx(0.7) == sc.px4_params["MC_YAWRATE_K"]
    np.testing.assert_allclose(np.diag(sc.inertia), np.diag(base.inertia) / 2.0)
    # kappa_v on the SIH twin in simulate mode: rotors and believed airframe scaled together
    assert sc.actuator.thrust_max_n == pytest.approx(24.0)
    assert rz.mission.vehicle.nominal.mass_kg == pytest.approx(1.2 * m.vehicle.nominal.mass_kg)
    assert rz.mission.gains.A_t == -5.0 and rz.rate_hz == 100.0
    assert rz.delay_steps == 1 + 2  # one period, plus 20 ms at 100 Hz
    # loopback: the daemon keeps its believed airframe (the thrust model mismatch is real there)
    assert realize({"kappa_v_ratio": 1.2}, base, data, m, "loopback", 1.0).mission.vehicle == m.vehicle


def test_generic_sample_uses_thrust_efficiency_torque_matrix_and_pid_gains():
    base, data = _base("paper_table1")
    m = mission.load("paper_fig3")
    v = {"kappa_v_ratio": 0.9, "kappa_omega_ratio": 1.5, "kappa_omega_coupling": 0.1, "rate_gain_ratio": 2.0}
    rz = realize(v, base, data, m, "simulate", 0.0)
    sc = scenario_from_dict(_merge(data, rz.overrides), name="paper_table1")
    assert sc.thrust_efficiency == pytest.approx(0.9 * base.thrust_efficiency)
    e0, e = np.asarray(base.torque_effectiveness), np.asarray(sc.torque_effectiveness)
    np.testing.assert_allclose(np.diag(e), 1.5 * np.diag(e0))
    np.testing.assert_allclose(e[0, 1] - 1.5 * e0[0, 1], 0.1 * np.mean(np.diag(e)))
    np.testing.assert_allclose(sc.rate_controller.p, 2.0 * np.asarray(base.rate_controller.p))
    assert rz.delay_steps is None and rz.mission is m
    rz = realize({"rate_tau_s": 0.05}, base, data, m, "simulate", 0.0)
    assert rz.inner_loop == "first_order" and rz.overrides["rate_controller"]["tau_s"] == 0.05


def _result(rates: np.ndarray, thrust: float = 10.0, pos: float = 0.0) -> simulate.SimResult:
    n = len(rates)
    t = np.arange(n) * 0.004
    p = np.zeros((n, 3))
    p[:, 2] = pos
    r = simulate.SimResult("l1", 250.0, t, p, np.zeros((n, 3)), np.full(n, thrust), rates, np.zeros((n, 3)),
                           np.zeros(n))
    r.summary = {"diverged": False, "rms_position_error_m": 0.01, "max_tilt_deg": 2.0}
    return r


def test_classification():
    m = mission.load("missions/campaigns/hop_sih.yaml")
    rules = FailureRules()
    n = 1000
    smooth = np.zeros((n, 3))
    smooth[:, 0] = 0.5 * np.sin(np.arange(n) * 0.01)
    assert classify(_result(smooth), m, rules)[0] == "ok"
    wobble = smooth.copy()
    wobble[:, 1] += 0.8 * (-1.0) ** np.arange(n)  # a +-0.8 rad/s oscillation at the sampling rate
    out, extra = classify(_result(wobble), m, rules)
    assert out == "unstable" and extra["hf_rate_rad_s"] == pytest.approx(0.8, rel=0.01)
    assert classify(_result(smooth, thrust=m.vehicle.nominal.thrust_max_n), m, rules)[0] == "saturation"
    assert classify(_result(smooth, pos=-10.0), m, rules)[0] == "geofence"
    r = _result(smooth)
    r.summary["diverged"] = True
    assert classify(r, m, rules)[0] == "diverged"


def test_loopback_runs_offboard_fly_with_the_sample(monkeypatch, tmp_path):
    """The loopback path without a flight: the command line and the files `offboard fly` gets."""
    import json
    import subprocess

    import yaml as _y

    from offboard.campaign import runner
    from offboard.campaign.spec import parse_campaign

    c = parse_campaign({"name": "lb", "seed": 1, "mode": "loopback", "missions": ["paper_fig3"],
                        "controllers": ["l1"], "nominal": False,
                        "parameters": {"mass_ratio": 1.1, "latency_s": 0.01, "loss": 0.05, "A_t": -20.0}}, "lb.yaml")
    task = runner.make_tasks(c)[0]
    assert task.scenario_name == "paper_table1_ground"  # fly takes off: the airborne preset's ground variant
    seen = {}

    def fake_run(cmd, **kw):
        args = dict(zip(cmd, cmd[1:]))
        seen["cmd"] = cmd
        seen["scenario"] = _y.safe_load(open(args["--scenario"]))
        seen["mission"] = _y.safe_load(open(cmd[cmd.index("fly") + 1]))
        imp = next(a for a in cmd if a.startswith("--emulator-arg=--impairment="))
        seen["impairment"] = _y.safe_load(open(imp.split("=", 2)[2]))
        with open(args["--summary"], "w") as f:
            json.dump({"completed": True, "rms_position_error_m": 0.03, "max_position_error_m": 0.07,
                       "duration_s": 25.0}, f)
        return subprocess.CompletedProcess(cmd, 0, "", "")

    monkeypatch.setattr(runner.subprocess, "run", fake_run)
    row = runner.execute(task)
    assert row["outcome"] == "ok" and row["rms_position_error_m"] == 0.03 and row["sim_s"] == 25.0
    assert seen["scenario"]["mass_kg"] == pytest.approx(1.1 * 0.45)
    assert seen["mission"]["gains"]["A_t"] == -20.0
    assert seen["impairment"] == {"uplink": {"latency_s": 0.01, "loss": 0.05},
                                  "downlink": {"latency_s": 0.01, "loss": 0.05}}
    assert "--controller" in seen["cmd"] and "l1" in seen["cmd"]
