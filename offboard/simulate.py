"""In-process closed loop: a controller flying the plant_emulator physics, no MAVLink.

The controller runs at the mission rate on the plant's measurements; offboard controllers' rate setpoints
go through a rate loop with an optional command delay, as over MAVLink; the onboard law's torques are
applied directly. The rate loop (``inner_loop``) is

* None: the scenario's own (its ``rate_controller.mode``; PX4 SITL's SIH twin when the scenario's model
  is ``px4_sih`` and plant_emulator provides it: the vehicle comes from ``plant_emulator.vehicle.make_vehicle``);
* "pid" / "first_order": the plant_emulator's generic 1 kHz PID or its first-order lag (the scenario's
  ``rate_controller`` block; also for a px4_sih scenario, whose twin is then not used);
* "fopdt": the vehicle file's ``rate_loop`` model (first order plus dead time per axis, fitted to PX4):
  each axis' body rate follows e^{-L s} / (tau s + 1) of the set point, the thrust goes through the
  model's thrust dead time and the scenario's motor lag. Its dead time is counted from the telemetry
  sample, so the default command delay is 0 periods (1 for the other loops).

PX4-like impairments: ``position_every=N`` holds the position and velocity for N control periods (PX4
delivers LOCAL_POSITION_NED at 125 Hz when 250 Hz is asked, attitude at ~240 Hz); ``rate_noise_std``
adds body-rate noise of that standard deviation (rad/s, roll/pitch/yaw): with "fopdt" a first-order
Gauss-Markov jitter (correlation ``rate_noise_tau_s``) on the rates the vehicle flies, otherwise the
rate loop's gyro noise.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from plant_emulator import jit as plant_jit
from plant_emulator.scenario import Scenario, load_scenario
from plant_emulator.vehicle import Vehicle

from .control.design import RateLoopModel
from .control.types import RateThrustSetpoint, VehicleState
from .control.velocity_observer import VelocityBiasObserver
from .mission import Mission

try:  # the factory that picks PX4 SITL's SIH twin for scenarios with model: px4_sih
    from plant_emulator.vehicle import make_vehicle
except ImportError:  # pragma: no cover - older plant_emulator
    make_vehicle = None

SUMMARY_SKIP_S = 0.5  # the summary's error figures are over t >= 0.5 s of the mission
INNER_LOOPS = ("pid", "first_order", "fopdt")
FOLLOW_TAU_S = 0.002  # "fopdt": the plant's first-order rate lag that follows the model's output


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
    tilt_deg: np.ndarray | None = None  # (n,) true tilt (angle of body z from NED z), deg
    measured_rates: np.ndarray | None = None  # (n, 3) measured body rates, rad/s
    estimated_tilt_deg: np.ndarray | None = None  # (n,) tilt of the attitude the law was given (the
    # estimate: what a flight's max_tilt_deg_after_takeoff measures on PX4), deg

    @property
    def error(self) -> np.ndarray:
        return np.linalg.norm(self.position - self.reference, axis=1)


def _state_of(meas, offset: np.ndarray, with_acceleration: bool) -> VehicleState:
    """The controller's state from a plant measurement (its fields are float arrays of the right shapes,
    so VehicleState's checks are skipped: this runs on every control step)."""
    st = VehicleState.__new__(VehicleState)
    st.t = float(meas.t)
    st.position = np.asarray(meas.position, dtype=float) - offset
    st.velocity = np.asarray(meas.velocity, dtype=float)
    st.attitude = np.asarray(meas.quaternion, dtype=float)
    st.body_rates = np.asarray(meas.body_rates, dtype=float)
    st.acceleration = np.asarray(meas.acceleration_ned, dtype=float) if with_acceleration else None
    return st


class FopdtRateLoop:
    """The "fopdt" inner loop: per axis y' = (K u(t - L) - y) / tau on the command history, stepped at the
    physics rate h (exact first-order update, dead time resolved to h), plus optional Gauss-Markov noise
    (std (3,), correlation tau_n). The thrust is the command of thrust_delay_s ago."""

    def __init__(self, model: RateLoopModel, h: float, thrust0: float, follow_tau_s: float = FOLLOW_TAU_S,
                 noise_std: tuple[float, float, float] | None = None, noise_tau_s: float = 0.008,
                 rng: np.random.Generator | None = None):
        if model.kind != "fopdt":
            raise ValueError(f"expected a 'fopdt' rate-loop model, got {model.kind!r}")
        self.h = float(h)
        tau = np.maximum(np.asarray(model.fopdt_tau_s, dtype=float) - follow_tau_s, 1e-4)
        self.alpha = 1.0 - np.exp(-self.h / tau)
        self.K = np.asarray(model.fopdt_gain, dtype=float)
        self.L = np.asarray(model.fopdt_delay_s, dtype=float)
        self.Lt = float(model.thrust_delay_s)
        self.y = np.zeros(3)
        self._times: list[float] = [-math.inf]
        self._rates: list[np.ndarray] = [np.zeros(3)]
        self._thrust: list[float] = [float(thrust0)]
        self._idx = [0, 0, 0, 0]  # per axis, and thrust
        self.noise_std = None if noise_std is None else np.asarray(noise_std, dtype=float)
        self.noise = np.zeros(3)
        self._a_n = math.exp(-self.h / noise_tau_s) if noise_tau_s > 0 else 0.0
        self._rng = rng or np.random.default_rng(0)
        if self.noise_std is not None:
            self.noise = self.noise_std * self._rng.standard_normal(3)

    def push(self, t: float, rates: np.ndarray, thrust_n: float) -> None:
        """A command issued at time t (s)."""
        self._times.append(float(t))
        self._rates.append(np.asarray(rates, dtype=float).copy())
        self._thrust.append(float(thrust_n))
        drop = min(self._idx)
        if drop > 64:  # forget what no axis can reach any more
            del self._times[:drop], self._rates[:drop], self._thrust[:drop]
            self._idx = [i - drop for i in self._idx]

    def _at(self, j: int, t_eff: float) -> int:
        i = self._idx[j]
        times = self._times
        while i + 1 < len(times) and times[i + 1] <= t_eff + 1e-9:
            i += 1
        self._idx[j] = i
        return i

    def step(self, t: float) -> tuple[np.ndarray, float]:
        """Advance over [t, t + h): returns (the rates the plant should follow, the thrust command)."""
        u = np.array([self._rates[self._at(j, t - self.L[j])][j] for j in range(3)])
        self.y = self.y + self.alpha * (self.K * u - self.y)
        if self.noise_std is not None:
            a = self._a_n
            self.noise = a * self.noise + math.sqrt(1.0 - a * a) * self.noise_std * self._rng.standard_normal(3)
            return self.y + self.noise, self._thrust[self._at(3, t - self.Lt)]
        return self.y.copy(), self._thrust[self._at(3, t - self.Lt)]


def _tilt_deg(q) -> float:
    w, x, y, z = q
    c = 1.0 - 2.0 * (x * x + y * y)  # R_33: body z . NED z (q of unit norm)
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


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
    *,
    rate_loop_model: RateLoopModel | None = None,
    position_every: int = 1,
    rate_noise_std: tuple[float, float, float] | None = None,
    rate_noise_tau_s: float = 0.008,
    jit: bool = True,
) -> SimResult:
    """Fly ``mission`` in simulation and return the histories and summary.

    scenario: a plant_emulator scenario (name, path or object); default the mission's.
    controller: l1 | l1-paper | l1-onboard | backstepping | pid; default the mission's.
    rate_hz: control rate (default the mission's; the onboard law needs >= 1000 Hz).
    inner_loop: the rate loop (module docstring): None (the scenario's, or its SIH twin), "pid",
        "first_order", or "fopdt" (``rate_loop_model``, default the mission vehicle's ``rate_loop``).
    delay_steps: whole control periods between a measurement and its command taking effect
        (default 1 for offboard controllers, as over MAVLink; 0 for the onboard law and for "fopdt",
        whose dead time is counted from the measurement).
    diverge_m: stop early (summary ``diverged: true``) when the error exceeds this.
    warmup_s: fly this long holding the trajectory's first point before the mission clock starts (as the
        daemon does after take-off), so that the adaptation has converged at t = 0. Not logged.
    A scenario that starts landed (px4_sih_quadx) is started hovering max(1 m, flight.takeoff_altitude_m)
    above its ground instead (summary ``started_airborne``): the simulation flies the mission, not the
    take-off.
    position_every: the position and velocity are refreshed every N control periods and held between.
    rate_noise_std: (3,) body-rate noise std, rad/s (roll, pitch, yaw); rate_noise_tau_s its correlation
        time with "fopdt". Not applied to the SIH twin, which has SIH's gyro noise and PX4's filters.
    jit: compile the plant's tick (the SIH twin's or the generic plant's) with numba when it is installed
        (``plant_emulator.jit``; the results are the same either way, and the switch stays on for the rest of
        the process).
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario or mission.scenario)
    started_airborne = bool(sc.initial.landed)
    if started_airborne:  # a scenario that starts on the ground: start hovering above it, as after take-off
        ini = sc.initial
        z0 = float(sc.ground.z) - max(1.0, float(mission.flight.takeoff_altitude_m))
        ini = replace(ini, landed=False, position=np.array([ini.position[0], ini.position[1], z0]),
                      velocity=np.zeros(3), body_rates=np.zeros(3), thrust_n=float(sc.hover_thrust_n))
        sc = replace(sc, initial=ini)
    name = controller or mission.controller
    rate = float(rate_hz or mission.rate_hz)
    ctrl = mission.build_controller(name, rate)
    onboard = name == "l1-onboard"
    if inner_loop is not None and inner_loop not in INNER_LOOPS:
        raise ValueError(f"inner_loop must be None or one of {INNER_LOOPS}, got {inner_loop!r}")
    if position_every < 1:
        raise ValueError(f"position_every must be >= 1, got {position_every}")
    fopdt = inner_loop == "fopdt" and not onboard
    model = None
    if fopdt:
        model = rate_loop_model or mission.vehicle.rate_loop
        if model is None or model.kind != "fopdt":
            raise ValueError(f"inner_loop 'fopdt' needs a vehicle file with a 'rate_loop: {{type: fopdt}}' block "
                             f"(vehicle {mission.vehicle.name!r} has none)")
    if delay_steps is None:
        delay_steps = 0 if (onboard or fopdt) else 1
    run_sc = sc
    if rate_noise_std is not None and not fopdt and (inner_loop is not None or getattr(sc, "model", "") != "px4_sih"):
        std = tuple(float(x) for x in rate_noise_std)
        run_sc = replace(run_sc, sensors=replace(run_sc.sensors, enabled=True, gyro_std_radps=np.array(std)))
    if fopdt:
        rc = replace(run_sc.rate_controller, mode="first_order", tau_s=FOLLOW_TAU_S)
        run_sc = replace(run_sc, rate_controller=rc)
        veh = Vehicle(run_sc, physics_hz=physics_hz, rate_loop="first_order", seed=seed)
    elif inner_loop is None and make_vehicle is not None:
        veh = make_vehicle(run_sc, physics_hz, None, seed)  # the scenario's plant: the SIH twin for px4_sih
    else:  # an explicit generic loop ("pid" / "first_order"), also for a px4_sih scenario
        veh = Vehicle(run_sc, physics_hz=physics_hz, rate_loop=inner_loop, seed=seed)
    if jit:
        plant_jit.enable()  # the plant's tick compiled (numba, when installed): the same arithmetic, faster
    Ts = 1.0 / rate
    T_end = float(duration if duration is not None else mission.trajectory.duration)
    n = int(round(T_end * rate)) + 1
    offset = np.asarray(veh.measure().position, dtype=float)

    # the histories, one entry per logged step (lists on the hot path; arrays at the end)
    t_log: list[float] = []
    pos: list[np.ndarray] = []
    ref: list[np.ndarray] = []
    thr: list[float] = []
    rates: list[np.ndarray] = []
    sig: list[np.ndarray] = []
    zt: list[np.ndarray | None] = []  # z~ per step
    tilt: list[float] = []
    tilt_est: list[float] = []
    wmeas: list[np.ndarray] = []
    hover = sc.hover_thrust_n
    queue: list[RateThrustSetpoint] = [RateThrustSetpoint(np.zeros(3), hover)] * delay_steps
    last_good = queue[0] if queue else RateThrustSetpoint(np.zeros(3), hover)
    diverged = False
    nonfinite = 0
    k_last = n - 1
    n_warm = int(round(warmup_s * rate))
    r0 = mission.trajectory.sample(0.0)
    h = 1.0 / physics_hz
    n_phys = max(1, int(round(Ts * physics_hz)))
    loop = None
    if fopdt:
        rng = np.random.default_rng(np.random.SeedSequence([0 if seed is None else int(seed), 0x5EED]))
        loop = FopdtRateLoop(model, h, hover, noise_std=rate_noise_std, noise_tau_s=rate_noise_tau_s, rng=rng)
    held = None
    vobs = VelocityBiasObserver(mission.vehicle.velocity_observer)  # as the daemon: the vehicle file's
    observe = vobs.enabled
    sample = mission.trajectory.sample
    diverge2 = diverge_m * diverge_m
    for k in range(-n_warm, n):
        t = k * Ts
        meas = veh.measure()
        fresh = True
        if position_every > 1:
            fresh = held is None or (k + n_warm) % position_every == 0
            if fresh:
                held = (np.array(meas.position), np.array(meas.velocity))
            meas = replace(meas, position=held[0], velocity=held[1])
        state = _state_of(meas, offset, use_acceleration)
        state.t = t
        if observe:
            state.velocity = vobs.update(t, state.position, state.velocity) if fresh else vobs.correct(state.velocity)
        r = sample(t) if k >= 0 else r0
        if k == -n_warm:
            ctrl.reset(state, r)
        sp = ctrl.update(state, r)
        if not sp.is_finite():
            nonfinite += 1
            sp = last_good
        last_good = sp
        if k >= 0:  # the warm-up is not logged
            d = ctrl.diagnostics
            t_log.append(t)
            pos.append(state.position)
            ref.append(r.position)
            thr.append(float(sp.thrust_n))
            rates.append(sp.body_rates)
            sig.append(d.sigma_hat)
            zt.append(d.z_tilde)  # max |z~| per step after the run
            tilt.append(veh.true_quaternion)  # as tilt angles after the loop
            tilt_est.append(state.attitude)
            wmeas.append(meas.body_rates)
            e0, e1, e2 = state.position.tolist()
            f0, f1, f2 = r.position.tolist()
            e0, e1, e2 = e0 - f0, e1 - f1, e2 - f2
            # (a NaN position fails this too; a non-finite plant state raises FloatingPointError below)
            if not e0 * e0 + e1 * e1 + e2 * e2 <= diverge2:
                diverged, k_last = True, k
                break
        queue.append(sp)
        cmd = queue.pop(0)
        try:
            if loop is not None:
                t_phys = veh.t
                loop.push(t_phys, cmd.body_rates, cmd.thrust_n)
                for j in range(n_phys):
                    w_follow, thrust = loop.step(t_phys + j * h)
                    veh.command_rates(w_follow, thrust)
                    veh.advance(h)
            else:
                _apply(veh, cmd, onboard)
                veh.advance(Ts)
        except FloatingPointError:  # the plant's state blew up: the loop diverged
            diverged, k_last = True, max(k, 0)
            break
    rows = k_last + 1  # a plant that blew up in the warm-up leaves one row of zeros

    def hist(entries: list, width: int = 0) -> np.ndarray:
        a = np.zeros((rows, width) if width else rows)
        if entries:
            a[:len(entries)] = np.array(entries[:rows], dtype=float)
        return a

    zt_max = [0.0 if z is None else max(abs(x) for x in z.tolist()) for z in zt]
    res = SimResult(name, rate, hist(t_log), hist(pos, 3), hist(ref, 3), hist(thr), hist(rates, 3), hist(sig, 3),
                    hist(zt_max), tilt_deg=hist([_tilt_deg(q) for q in tilt]), measured_rates=hist(wmeas, 3),
                    estimated_tilt_deg=hist([_tilt_deg(q.tolist()) for q in tilt_est]))
    res.summary = summarize(res, mission, sc, inner_loop or "scenario", delay_steps)
    res.summary["diverged"] = diverged
    res.summary["nonfinite_setpoints"] = nonfinite
    res.summary["position_every"] = position_every
    twin = type(veh).__name__ == "SihVehicle"
    res.summary["rate_noise_std"] = (None if rate_noise_std is None or twin
                                     else [float(x) for x in rate_noise_std])
    if twin and rate_noise_std is not None:
        res.summary["notes"] = ["rate_noise_std not applied: the SIH twin has SIH's own gyro noise"]
    if model is not None:
        res.summary["rate_loop"] = model.describe()
    res.summary["vehicle_model"] = type(veh).__name__
    res.summary["started_airborne"] = started_airborne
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
        "max_tilt_deg": fin(np.max(res.tilt_deg[mask])) if res.tilt_deg is not None and np.any(mask) else None,
        "max_estimated_tilt_deg": fin(np.max(res.estimated_tilt_deg[mask]))
        if res.estimated_tilt_deg is not None and np.any(mask) else None,
        "rms_body_rate_cmd_rad_s": fin(np.sqrt(np.mean(res.body_rates[mask, :2] ** 2)))
        if np.any(mask) else None,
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
