"""In-process closed loop: a controller flying the plant_emulator physics, no MAVLink.

The controller runs at the mission rate on the plant's measurements; offboard controllers' rate setpoints
go through the plant's rate loop (a 1 kHz PID or a first-order lag) with an optional one-sample command
delay, as over MAVLink; the onboard law's torques are applied directly.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from plant_emulator.scenario import Scenario, load_scenario
from plant_emulator.vehicle import Vehicle

from .control.types import RateThrustSetpoint, VehicleState
from .mission import Mission

SUMMARY_SKIP_S = 0.5  # the summary's error figures are over t >= 0.5 s of the mission


@dataclass
class SimResult:
    """Time histories (one row per control step) and the summary figures."""

    controller: str
    rate_hz: float
    t: np.ndarray
    position: np.ndarray  # (n, 3) measured position, m NED (mission frame)
    reference: np.ndarray  # (n, 3) x_T
    thrust_n: np.ndarray  # (n,)
    body_rates: np.ndarray  # (n, 3) commanded
    sigma_hat: np.ndarray  # (n, 3)
    z_tilde: np.ndarray  # (n,) max |z~|
    summary: dict = field(default_factory=dict)

    @property
    def error(self) -> np.ndarray:
        return np.linalg.norm(self.position - self.reference, axis=1)


def _state_of(meas, offset: np.ndarray, with_acceleration: bool) -> VehicleState:
    return VehicleState(
        t=meas.t,
        position=np.asarray(meas.position) - offset,
        velocity=meas.velocity,
        attitude=meas.quaternion,
        body_rates=meas.body_rates,
        acceleration=np.asarray(meas.acceleration_ned) if with_acceleration else None,
    )


def run(
    mission: Mission,
    scenario: str | Scenario | None = None,
    controller: str | None = None,
    rate_hz: float | None = None,
    inner_loop: str | None = None,
    delay_steps: int | None = None,
    physics_hz: float = 1000.0,
    seed: int | None = 0,
    duration: float | None = None,
    use_acceleration: bool = True,
    diverge_m: float = 20.0,
    warmup_s: float = 0.0,
) -> SimResult:
    """Fly ``mission`` in simulation and return the histories and summary.

    scenario: a plant_emulator scenario (name, path or object); default the mission's.
    controller: l1 | l1-paper | l1-onboard | backstepping | pid; default the mission's.
    rate_hz: control rate (default the mission's; the onboard law needs >= 1000 Hz).
    inner_loop: the plant's rate loop, "pid" or "first_order" (default the scenario's).
    delay_steps: whole control periods between a measurement and its command taking effect
        (default 1 for offboard controllers, as over MAVLink; 0 for the onboard law).
    diverge_m: stop early (summary ``diverged: true``) when the error exceeds this.
    warmup_s: fly this long holding the trajectory's first point before the mission clock starts (as the
        daemon does after take-off), so that the adaptation has converged at t = 0. Not logged.
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario or mission.scenario)
    name = controller or mission.controller
    rate = float(rate_hz or mission.rate_hz)
    ctrl = mission.build_controller(name, rate)
    onboard = name == "l1-onboard"
    if delay_steps is None:
        delay_steps = 0 if onboard else 1
    veh = Vehicle(sc, physics_hz=physics_hz, rate_loop=inner_loop, seed=seed)
    Ts = 1.0 / rate
    T_end = float(duration if duration is not None else mission.trajectory.duration)
    n = int(round(T_end * rate)) + 1
    offset = np.asarray(veh.measure().position, dtype=float)

    t_log = np.zeros(n)
    pos = np.zeros((n, 3))
    ref = np.zeros((n, 3))
    thr = np.zeros(n)
    rates = np.zeros((n, 3))
    sig = np.zeros((n, 3))
    zt = np.zeros(n)
    hover = sc.hover_thrust_n
    queue: list[RateThrustSetpoint] = [RateThrustSetpoint(np.zeros(3), hover)] * delay_steps
    last_good = queue[0] if queue else RateThrustSetpoint(np.zeros(3), hover)
    diverged = False
    nonfinite = 0
    k_last = n - 1
    n_warm = int(round(warmup_s * rate))
    r0 = mission.trajectory.sample(0.0)
    for k in range(-n_warm, n):
        t = k * Ts
        state = _state_of(veh.measure(), offset, use_acceleration)
        state.t = t
        r = mission.trajectory.sample(t) if k >= 0 else r0
        if k == -n_warm:
            ctrl.reset(state, r)
        sp = ctrl.update(state, r)
        if not sp.is_finite():
            nonfinite += 1
            sp = last_good
        last_good = sp
        if k >= 0:  # the warm-up is not logged
            d = ctrl.diagnostics
            t_log[k], pos[k], ref[k] = t, state.position, r.position
            thr[k], rates[k], sig[k] = sp.thrust_n, sp.body_rates, d.sigma_hat
            zt[k] = float(np.max(np.abs(d.z_tilde))) if d.z_tilde is not None else 0.0
            if np.linalg.norm(state.position - r.position) > diverge_m or not state.is_finite():
                diverged, k_last = True, k
                break
        queue.append(sp)
        _apply(veh, queue.pop(0), onboard)
        try:
            veh.advance(Ts)
        except FloatingPointError:  # the plant's state blew up: the loop diverged
            diverged, k_last = True, max(k, 0)
            break
    sl = slice(0, k_last + 1)
    res = SimResult(name, rate, t_log[sl], pos[sl], ref[sl], thr[sl], rates[sl], sig[sl], zt[sl])
    res.summary = summarize(res, mission, sc, inner_loop or "scenario", delay_steps)
    res.summary["diverged"] = diverged
    res.summary["nonfinite_setpoints"] = nonfinite
    return res


def _apply(veh: Vehicle, sp: RateThrustSetpoint, onboard: bool) -> None:
    if onboard and sp.torque_nm is not None:
        veh.command_torques(sp.torque_nm, sp.thrust_n)
    else:
        veh.command_rates(sp.body_rates, sp.thrust_n)


def summarize(res: SimResult, mission: Mission, sc: Scenario, inner_loop: str, delay_steps: int) -> dict:
    mask = res.t >= SUMMARY_SKIP_S
    e = res.error[mask] if np.any(mask) else res.error
    fin = lambda x: float(x) if math.isfinite(float(x)) else None  # noqa: E731
    return {
        "mission": mission.name,
        "scenario": sc.name,
        "controller": res.controller,
        "rate_hz": res.rate_hz,
        "inner_loop": inner_loop,
        "delay_steps": delay_steps,
        "duration_s": float(res.t[-1]) if len(res.t) else 0.0,
        "rms_position_error_m": fin(np.sqrt(np.mean(e**2))),
        "max_position_error_m": fin(np.max(e)),
        "max_thrust_n": fin(np.max(res.thrust_n)),
        "max_body_rate_rad_s": fin(np.max(np.abs(res.body_rates))),
        "max_sigma_v": fin(np.max(np.linalg.norm(res.sigma_hat, axis=1))),
        "max_z_tilde": fin(np.max(res.z_tilde)),
    }


def write_summary(summary: dict, path: str | Path) -> None:
    Path(path).write_text(json.dumps(summary, indent=2) + "\n")


def plot(results: list[SimResult], path: str | Path, title: str = "") -> None:
    """Fig. 3-style plot: x_T and each controller's x, y, z over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    labels = ("x", "y", "z")
    for i, ax in enumerate(axes):
        ax.plot(results[0].t, results[0].reference[:, i], "k--", lw=1.2, label=f"{labels[i]}_T")
        for r in results:
            ax.plot(r.t, r.position[:, i], lw=1.0, label=f"{labels[i]} {r.controller}")
        ax.set_ylabel(f"{labels[i]} [m]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    axes[0].set_title(title)
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
