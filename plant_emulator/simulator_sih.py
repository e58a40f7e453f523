"""PX4 SITL's SIH quadrotor with PX4's own rate loop: the twin of ``make px4_sitl sihsim_quadx``.

One step of :class:`SihVehicle` is one tick of PX4 SITL's lockstep loop (IMU_INTEG_RATE 250 Hz in
SITL, so 4 ms), in PX4's order:

1. ``simulator_sih`` (``sih.cpp``): motors ``u += dt / SIH_T_TAU (u_sp - u)`` with the actuator outputs
   of the previous tick; thrust ``-SIH_T_MAX sum(u)`` along body z; torques
   ``SIH_L_ROLL SIH_T_MAX (-u0 + u1 + u2 - u3)``, ``SIH_L_PITCH SIH_T_MAX (u0 - u1 + u2 - u3)``,
   ``SIH_Q_MAX (u0 + u1 - u2 - u3)``; drag ``-SIH_KDV (v - wind)`` and angular damping ``-SIH_KDW w``;
   forward-Euler rigid body (body rates clamped to +-6 pi); SIH's ground (below z = 0 while moving down:
   velocity and rates zeroed); gyro and accelerometer with SIH's white noise (gyro std 0.14 / 0.07 /
   0.03 rad/s, accelerometer 0.5 / 1.7 / 1.4 m/s^2).
2. ``sensors`` (:mod:`plant_emulator.sensors`): IMU_GYRO_CUTOFF / IMU_DGYRO_CUTOFF filters.
3. ``mc_rate_control`` (:mod:`plant_emulator.mc_rate_control`): the normalized-torque PID.
4. ``control_allocator`` (:mod:`plant_emulator.control_allocator`): motor commands for the next tick.

The vehicle's parameters are PX4's (SIH_*, MC_*, IMU_*, CA_*): :meth:`px4_params` lists them with their
values and :meth:`set_px4_param` changes one as PX4's parameter update does. The scenario's truth
(mass, inertia, drag, 4 x SIH_T_MAX = actuator.thrust_max_n, SIH_T_TAU = actuator.motor_tau_s) is
written into those parameters at construction, then ``px4_params`` of the scenario override them.
Position, velocity and attitude carry the scenario's estimator-like errors (``sensors`` block);
the reported body rates are the filtered gyro, as PX4's ATTITUDE_QUATERNION reports them.

Interface: the same as :class:`plant_emulator.vehicle.Vehicle`. :meth:`advance` takes any duration;
the SIH loop runs whole ticks and :attr:`t` is the time of the last tick.
"""

from __future__ import annotations

import math

import numpy as np

from .control_allocator import CA_PARAMS, ControlAllocator
from .control_allocator import INT_PARAMS as CA_INT_PARAMS
from .dynamics import GustProcess, SineSum, quat_from_rotvec, quat_multiply, quat_to_rotmat
from .mc_rate_control import MC_RATE_PARAMS, RateControl
from .scenario import Scenario
from .sensors import AngularVelocityFilter
from .vehicle import Measurement, RigidBodyState

__all__ = ["PX4_PARAM_DEFAULTS", "SIH_PARAMS", "SihVehicle"]

# simulator_sih (sih_params.c) and sensors (imu_gyro_parameters.c, imu_parameters.c) defaults, PX4 v1.15.
SIH_PARAMS: dict[str, float] = {
    "SIH_MASS": 1.0, "SIH_IXX": 0.025, "SIH_IYY": 0.025, "SIH_IZZ": 0.030,
    "SIH_IXY": 0.0, "SIH_IXZ": 0.0, "SIH_IYZ": 0.0,
    "SIH_T_MAX": 5.0, "SIH_Q_MAX": 0.1, "SIH_L_ROLL": 0.2, "SIH_L_PITCH": 0.2,
    "SIH_KDV": 1.0, "SIH_KDW": 0.025, "SIH_T_TAU": 0.05,
}
IMU_PARAMS: dict[str, float] = {"IMU_GYRO_CUTOFF": 40.0, "IMU_DGYRO_CUTOFF": 30.0, "IMU_INTEG_RATE": 250}
PX4_PARAM_DEFAULTS: dict[str, float] = {**SIH_PARAMS, **IMU_PARAMS, **MC_RATE_PARAMS, **CA_PARAMS}
_INT_PARAMS = frozenset(("IMU_INTEG_RATE", *CA_INT_PARAMS))
_MAV_PARAM_TYPE_INT32 = 6
_MAV_PARAM_TYPE_REAL32 = 9

# SIH's sensor noise (sih.cpp reconstruct_sensors_signals), 1-sigma white per sample.
SIH_GYRO_NOISE = (0.14, 0.07, 0.03)   # rad/s
SIH_ACCEL_NOISE = (0.5, 1.7, 1.4)     # m/s^2
_W_MAX = 6.0 * math.pi


class SihVehicle:
    """PX4 SITL SIH quadrotor X with PX4's rate controller and allocation (see the module docstring).

    Args:
        scenario: the truth (``model: px4_sih``).
        seed: seed of the noise and gusts (``None``: the scenario's).
    """

    def __init__(self, scenario: Scenario, seed: int | None = None, physics_hz: float | None = None) -> None:
        self.scenario = scenario
        self.seed = int(scenario.seed if seed is None else seed)
        p = dict(PX4_PARAM_DEFAULTS)
        j = np.asarray(scenario.inertia, dtype=float)
        drag = np.asarray(scenario.drag_n_per_mps, dtype=float)
        p.update(SIH_MASS=float(scenario.mass_kg), SIH_IXX=j[0, 0], SIH_IYY=j[1, 1], SIH_IZZ=j[2, 2],
                 SIH_IXY=j[0, 1], SIH_IXZ=j[0, 2], SIH_IYZ=j[1, 2], SIH_KDV=float(drag[0]),
                 SIH_T_MAX=float(scenario.actuator.thrust_max_n) / 4.0,
                 SIH_T_TAU=float(scenario.actuator.motor_tau_s))
        overrides = dict(getattr(scenario, "px4_params", {}) or {})
        for name in overrides:
            if name not in PX4_PARAM_DEFAULTS:
                raise ValueError(f"px4_params.{name}: not a parameter of the SIH twin "
                                 f"(known: {', '.join(sorted(PX4_PARAM_DEFAULTS))})")
        p.update({k: float(v) for k, v in overrides.items()})
        self._params = p
        self._drag_axes = drag / drag[0] if drag[0] > 0 else np.ones(3)  # SIH is isotropic; keep the shape
        self._rc = RateControl({k: p[k] for k in MC_RATE_PARAMS})
        self._ca = ControlAllocator({k: p[k] for k in CA_PARAMS})
        self._apply_params()
        self.physics_hz = self._hz
        self.rate_loop = "px4"
        self.reset()

    # Parameters ----------------------------------------------------------------------------------
    def px4_params(self) -> dict[str, tuple[int, float]]:
        """PX4 name -> (MAV_PARAM_TYPE, current value) of every parameter this twin imitates."""
        return {k: (_MAV_PARAM_TYPE_INT32 if k in _INT_PARAMS else _MAV_PARAM_TYPE_REAL32, float(v))
                for k, v in self._params.items()}

    def set_px4_param(self, name: str, value: float) -> None:
        """Change one parameter, as PX4's parameter_update does for the module that owns it.

        Raises:
            KeyError: not a parameter of this twin. ValueError: not a finite number.
        """
        if name not in self._params:
            raise KeyError(name)
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {value!r}")
        self._params[name] = v
        if name in MC_RATE_PARAMS:
            self._rc.set_params({name: v})
        elif name in CA_PARAMS:
            self._ca.set_params({name: v})
        else:
            self._apply_params()

    def _apply_params(self) -> None:
        p = self._params
        rate = int(round(p["IMU_INTEG_RATE"]))
        # sih.cpp lockstep_loop: interval 1e6 / min(IMU_GYRO_RATEMAX = 400, IMU_INTEG_RATE), 500..5000 us
        interval_us = min(max(round(1e6 / max(1, min(400, rate))), 500), 5000)
        new_dt = interval_us * 1e-6
        if getattr(self, "_dt", None) not in (None, new_dt):
            raise ValueError("IMU_INTEG_RATE cannot change while the simulation runs")
        self._dt = new_dt
        self._hz = 1.0 / self._dt
        self._mass = p["SIH_MASS"]
        self._J = np.array([[p["SIH_IXX"], p["SIH_IXY"], p["SIH_IXZ"]],
                            [p["SIH_IXY"], p["SIH_IYY"], p["SIH_IYZ"]],
                            [p["SIH_IXZ"], p["SIH_IYZ"], p["SIH_IZZ"]]])
        self._Jinv = 100.0 * np.linalg.inv(100.0 * self._J)  # sih.cpp guards the inverse the same way
        self._tmax = p["SIH_T_MAX"]
        self._filt_cfg = (p["IMU_GYRO_CUTOFF"], p["IMU_DGYRO_CUTOFF"])
        if hasattr(self, "_filt"):
            self._filt = AngularVelocityFilter(self._hz, *self._filt_cfg)
            self._filt.reset(self._w.tolist())

    # Lifecycle -------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Back to the scenario's initial state at t = 0."""
        if seed is not None:
            self.seed = int(seed)
        sc = self.scenario
        ini = sc.initial
        ss = np.random.SeedSequence(self.seed)
        g_rng, m_rng, n_rng = (np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(3))
        self._gust = GustProcess(sc.wind, self._dt, g_rng)
        self._meas_rng = m_rng
        self._noise_rng = n_rng
        self._noise = bool(sc.sensors.enabled)
        self._zv = SineSum(sc.zeta_v)
        self._zw = SineSum(sc.zeta_omega)
        self._k = 0
        self._acc = 0.0
        self._p = np.array(ini.position, dtype=float)
        self._v = np.array(ini.velocity, dtype=float)
        self._q = np.array(ini.quaternion, dtype=float)
        self._w = np.array(ini.body_rates, dtype=float)
        self._vdot = np.zeros(3)
        self._gz = float(sc.ground.z) if sc.ground.enabled else math.inf
        self._grounded = bool(ini.landed)
        u0 = 0.0 if ini.landed else min(max(ini.thrust_n / (4.0 * self._tmax), 0.0), 1.0)
        self._u = [u0] * 4
        self._u_sp = [u0] * 4
        self._rate_sp = (0.0, 0.0, 0.0)
        self._thrust01 = u0
        self._direct_torque: tuple[float, float, float] | None = None
        self._mass_changes = list(sc.mass_changes)
        self._apply_mass_changes(0.0)
        self._rc.reset_integral()
        self._filt = AngularVelocityFilter(self._hz, *self._filt_cfg)
        self._filt.reset(self._w.tolist())
        self._gyro_raw = self._w.copy()
        self._accel = np.zeros(3)
        self._gm_t: float | None = None
        self._gm_pos = np.zeros(3)
        self._gm_vel = np.zeros(3)
        self._torque = np.zeros(3)
        self._update_imu()

    def _apply_mass_changes(self, t: float) -> None:
        while self._mass_changes and t >= self._mass_changes[0][0] - 1e-9:
            self._params["SIH_MASS"] = self._mass = float(self._mass_changes.pop(0)[1])

    # Commands --------------------------------------------------------------------------------------
    def command_rates(self, body_rates_sp, thrust_n: float) -> None:
        """Offboard rate setpoint (3,) rad/s FRD and collective thrust in N; PX4 gets the normalized
        thrust ``thrust_n / (4 SIH_T_MAX)`` (SIH's thrust is linear in the motor command)."""
        self.command_normalized(body_rates_sp, float(thrust_n) / (4.0 * self._tmax))

    def command_normalized(self, body_rates_sp, thrust_01: float) -> None:
        """Offboard rate setpoint with PX4's normalized thrust 0..1 (vehicle_rates_setpoint)."""
        r = [float(x) for x in np.asarray(body_rates_sp, dtype=float).reshape(-1)]
        if len(r) != 3 or not all(math.isfinite(x) for x in r) or not math.isfinite(float(thrust_01)):
            raise ValueError(f"rates/thrust must be 3 finite rates and a finite thrust, got {body_rates_sp!r}, "
                             f"{thrust_01!r}")
        self._rate_sp = (r[0], r[1], r[2])
        self._thrust01 = min(max(float(thrust_01), 0.0), 1.0)
        self._direct_torque = None

    def command_torques(self, torque_nm, thrust_n: float) -> None:
        """Body torques (3,) N m bypassing the rate loop (the paper's onboard law), through the
        allocation: the normalized torque is torque / (torque per unit of normalized command)."""
        t = [float(x) for x in np.asarray(torque_nm, dtype=float).reshape(-1)]
        if len(t) != 3 or not all(math.isfinite(x) for x in t) or not math.isfinite(float(thrust_n)):
            raise ValueError(f"torque/thrust must be finite, got {torque_nm!r}, {thrust_n!r}")
        per_unit = self._torque_per_unit()
        self._direct_torque = (t[0] / per_unit[0], t[1] / per_unit[1], t[2] / per_unit[2])
        self._thrust01 = min(max(float(thrust_n) / (4.0 * self._tmax), 0.0), 1.0)

    def _torque_per_unit(self) -> tuple[float, float, float]:
        p = self._params
        tm = self._tmax
        rows = ((-1, 1, 1, -1), (1, -1, 1, -1), (1, 1, -1, -1))
        scale = (p["SIH_L_ROLL"] * tm, p["SIH_L_PITCH"] * tm, p["SIH_Q_MAX"])
        m = self._ca.mix
        return tuple(scale[k] * sum(rows[k][i] * m[i, k] for i in range(4)) for k in range(3))  # type: ignore

    # Simulation ------------------------------------------------------------------------------------
    def advance(self, duration_s: float) -> None:
        """Run the SIH loop for ``duration_s`` (ticks of 1 / IMU_INTEG_RATE; a remainder carries over).

        Raises:
            ValueError: negative or non-finite duration. FloatingPointError: non-finite state.
        """
        d = float(duration_s)
        if not (math.isfinite(d) and d >= 0):
            raise ValueError(f"duration_s must be finite and >= 0, got {duration_s!r}")
        self._acc += d
        n = int(math.floor(self._acc / self._dt + 1e-6))
        self._acc = max(0.0, self._acc - n * self._dt)
        for _ in range(n):
            self._tick()
        if not (np.all(np.isfinite(self._p)) and np.all(np.isfinite(self._v)) and np.all(np.isfinite(self._q))):
            raise FloatingPointError(f"SIH state became non-finite at t = {self.t:.4f} s")

    def _tick(self) -> None:
        dt = self._dt
        p = self._params
        t = (self._k + 1) * dt
        if self._mass_changes:
            self._apply_mass_changes(t)
        # simulator_sih: read_motors (the outputs of the previous tick), forces, equations of motion
        u, usp = self._u, self._u_sp
        a = dt / p["SIH_T_TAU"] if p["SIH_T_TAU"] > 0 else 1.0
        for i in range(4):
            u[i] += min(a, 1.0) * (usp[i] - u[i])
        tm = self._tmax
        thrust = tm * (u[0] + u[1] + u[2] + u[3])
        torque = np.array([p["SIH_L_ROLL"] * tm * (-u[0] + u[1] + u[2] - u[3]),
                           p["SIH_L_PITCH"] * tm * (u[0] - u[1] + u[2] - u[3]),
                           p["SIH_Q_MAX"] * (u[0] + u[1] - u[2] - u[3])])
        self._torque = torque
        mw = self.scenario.wind.mean_mps
        gv = self._gust.value
        wind = np.array([mw[0] + gv[0], mw[1] + gv[1], mw[2] + gv[2]])
        r = quat_to_rotmat(self._q)
        g = self.scenario.gravity
        fa = -p["SIH_KDV"] * self._drag_axes * (self._v - wind)
        vdot = (np.array([0.0, 0.0, self._mass * g]) + fa + r @ np.array([0.0, 0.0, -thrust])) / self._mass
        vdot = vdot + np.asarray(self._zv(t), dtype=float)
        w = self._w
        wdot = self._Jinv @ (torque - p["SIH_KDW"] * w - np.cross(w, self._J @ w))
        wdot = wdot + np.asarray(self._zw(t), dtype=float)
        if self._p[2] > self._gz and (vdot[2] > 0.0 or self._v[2] > 0.0):
            # sih.cpp's fake ground: stop, and an accelerometer reading that stops the body in one step
            vdot = -self._v / dt if not self._grounded else np.zeros(3)
            self._v = np.zeros(3)
            self._w = np.zeros(3)
            self._grounded = True
        else:
            self._p = self._p + self._v * dt
            self._v = self._v + vdot * dt
            self._q = quat_multiply(self._q, quat_from_rotvec(w * dt))
            self._q = self._q / np.linalg.norm(self._q)
            if self._q[0] < 0:
                self._q = -self._q
            self._w = np.clip(w + wdot * dt, -_W_MAX, _W_MAX)
            self._grounded = False
        self._vdot = vdot
        self._k += 1
        self._gust.step()
        self._update_imu()
        self._control()

    def _update_imu(self) -> None:
        r = quat_to_rotmat(self._q)
        f = r.T @ (self._vdot - np.array([0.0, 0.0, self.scenario.gravity]))
        if self._noise:
            n = self._noise_rng.standard_normal(6)
            self._gyro_raw = self._w + np.array(SIH_GYRO_NOISE) * n[0:3]
            self._accel = f + np.array(SIH_ACCEL_NOISE) * n[3:6]
        else:
            self._gyro_raw = self._w.copy()
            self._accel = f
        self._filt.update(tuple(self._gyro_raw.tolist()))

    def _control(self) -> None:
        # mc_rate_control on the new vehicle_angular_velocity, then control_allocator
        motors_off = self._grounded and self._thrust01 <= 0.0
        if motors_off:  # disarmed on the ground: PX4 outputs the disarmed value, integrators reset
            self._rc.reset_integral()
            self._u_sp = [0.0, 0.0, 0.0, 0.0]
            return
        if self._direct_torque is not None:
            tq = self._direct_torque
        else:
            tq = self._rc.update(self._filt.rates, self._rate_sp, self._filt.derivative, self._dt,
                                 landed=self._grounded)
        self._u_sp = self._ca.allocate(tq, self._thrust01)
        un = self._ca.unallocated
        achieved = un[0] * un[0] + un[1] * un[1] + un[2] * un[2] <= 1e-6
        eps = float(np.finfo(np.float32).eps)
        for k in range(3):
            self._rc.saturation_positive[k] = not achieved and un[k] > eps
            self._rc.saturation_negative[k] = not achieved and un[k] < -eps

    # Read-out --------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Time of the last SIH tick, s."""
        return self._k * self._dt

    @property
    def landed(self) -> bool:
        return self._grounded

    @property
    def mass_kg(self) -> float:
        return self._mass

    @property
    def thrust_n(self) -> float:
        """Actual collective thrust (after the motor lag), N."""
        return self._tmax * sum(self._u)

    @property
    def thrust_cmd_n(self) -> float:
        return 4.0 * self._tmax * self._thrust01

    @property
    def torque_nm(self) -> np.ndarray:
        return self._torque.copy()

    @property
    def motor_outputs(self) -> list[float]:
        """Motor states 0..1 (after SIH_T_TAU)."""
        return list(self._u)

    @property
    def wind_ned(self) -> np.ndarray:
        mw, gv = self.scenario.wind.mean_mps, self._gust.value
        return np.array([mw[0] + gv[0], mw[1] + gv[1], mw[2] + gv[2]])

    @property
    def state(self) -> RigidBodyState:
        return RigidBodyState(t=self.t, position=self._p.copy(), velocity=self._v.copy(),
                              quaternion=self._q.copy(), body_rates=self._w.copy())

    def true_acceleration_ned(self) -> np.ndarray:
        return np.zeros(3) if self._grounded else self._vdot.copy()

    def _gauss_markov(self, e: np.ndarray, std: np.ndarray, tau: float, n: np.ndarray, dt: float | None
                      ) -> np.ndarray:
        if tau <= 0.0 or dt is None:
            return std * n
        if dt <= 0.0:
            return e
        a = math.exp(-dt / tau)
        return a * e + math.sqrt(1.0 - a * a) * std * n

    def measure(self) -> Measurement:
        """What PX4 publishes at the last tick: estimator position/velocity/attitude (with the scenario's
        errors), the filtered body rates, the accelerometer and the kinematic acceleration."""
        pos, vel, q = self._p.copy(), self._v.copy(), self._q.copy()
        rates = np.array(self._filt.rates)
        f = self._accel.copy()
        r = quat_to_rotmat(self._q)
        acc = r @ f + np.array([0.0, 0.0, self.scenario.gravity])
        if self._noise:
            sens = self.scenario.sensors
            n = self._meas_rng.standard_normal(9)
            dt = None if self._gm_t is None else self.t - self._gm_t
            self._gm_pos = self._gauss_markov(self._gm_pos, sens.position_std_m, sens.position_tau_s, n[0:3], dt)
            self._gm_vel = self._gauss_markov(self._gm_vel, sens.velocity_std_mps, sens.velocity_tau_s, n[3:6], dt)
            self._gm_t = self.t
            pos = pos + self._gm_pos
            vel = vel + self._gm_vel
            qm = quat_multiply(q, quat_from_rotvec(sens.attitude_std_rad * n[6:9]))
            qm = qm / np.linalg.norm(qm)
            q = qm if qm[0] >= 0 else -qm
        return Measurement(t=self.t, position=pos, velocity=vel, quaternion=q, body_rates=rates,
                           specific_force_body=f, acceleration_ned=acc, landed=self._grounded)
