"""PX4 SITL's SIH quadrotor with PX4's own rate loop: the twin of ``make px4_sitl sihsim_quadx``.

One step of :class:`SihVehicle` is one tick of PX4 SITL's lockstep loop (IMU_INTEG_RATE 250 Hz in
SITL, so 4 ms), in PX4's order:

1. ``simulator_sih`` (``sih.cpp``): motors ``u += dt / SIH_T_TAU (u_sp - u)`` with the actuator outputs
   of the previous tick; thrust ``-SIH_T_MAX sum(u)`` along body z; torques
   ``SIH_L_ROLL SIH_T_MAX (-u0 + u1 + u2 - u3)``, ``SIH_L_PITCH SIH_T_MAX (u0 - u1 + u2 - u3)``,
   ``SIH_Q_MAX (u0 + u1 - u2 - u3)``; drag ``-SIH_KDV (v - wind)`` and angular damping ``-SIH_KDW w``;
   forward-Euler rigid body (body rates clamped to +-6 pi); SIH's ground (below z = 0 while moving down:
   velocity and rates zeroed); gyro and accelerometer with SIH's white noise (gyro std 0.14 / 0.07 /
   0.03 rad/s, accelerometer 0.5 / 1.7 / 1.4 m/s^2, reported as the mean of two samples like vehicle_imu).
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
from .dynamics import GustProcess, SineSum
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
_F32_EPS = float(np.finfo(np.float32).eps)



def _rotate_by_rotvec(q, a0: float, a1: float, a2: float) -> list[float]:
    """q (x) quat_from_rotvec((a0, a1, a2)), normalized with w >= 0, on floats (the SIH tick's hot path)."""
    qw, qx, qy, qz = q
    ang = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    if ang < 1e-12:
        c = math.sqrt(1.0 + 0.25 * ang * ang)
        bw, bx, by, bz = 1.0 / c, 0.5 * a0 / c, 0.5 * a1 / c, 0.5 * a2 / c
    else:
        sn = math.sin(0.5 * ang) / ang
        bw, bx, by, bz = math.cos(0.5 * ang), sn * a0, sn * a1, sn * a2
    nw = qw * bw - qx * bx - qy * by - qz * bz
    nx = qw * bx + qx * bw + qy * bz - qz * by
    ny = qw * by - qx * bz + qy * bw + qz * bx
    nz = qw * bz + qx * by - qy * bx + qz * bw
    nq = math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    if nw / nq < 0:
        nq = -nq
    return [nw / nq, nx / nq, ny / nq, nz / nq]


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
        if name in _POSITIVE_PARAMS and v <= 0.0:
            # PX4 would take it and SIH would divide by it (NaN state); the twin refuses it, and the
            # parameter protocol echoes the old value
            raise ValueError(f"{name} must be > 0, got {v:g}")
        if name in _NONNEG_PARAMS and v < 0.0:
            raise ValueError(f"{name} must be >= 0, got {v:g}")
        old = self._params[name]
        self._params[name] = v
        if name.startswith("SIH_I"):
            try:
                np.linalg.cholesky(self._inertia_of(self._params))
            except np.linalg.LinAlgError:
                self._params[name] = old
                raise ValueError(f"{name} = {v:g} makes the inertia matrix not positive definite") from None
        if name in MC_RATE_PARAMS:
            self._rc.set_params({name: v})
        elif name in CA_PARAMS:
            self._ca.set_params({name: v})
        else:
            self._apply_params()

    @staticmethod
    def _inertia_of(p: dict[str, float]) -> np.ndarray:
        return np.array([[p["SIH_IXX"], p["SIH_IXY"], p["SIH_IXZ"]],
                         [p["SIH_IXY"], p["SIH_IYY"], p["SIH_IYZ"]],
                         [p["SIH_IXZ"], p["SIH_IYZ"], p["SIH_IZZ"]]])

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
        self._J = self._inertia_of(p)
        self._Jinv = 100.0 * np.linalg.inv(100.0 * self._J)  # sih.cpp guards the inverse the same way
        self._tmax = p["SIH_T_MAX"]
        self._filt_cfg = (p["IMU_GYRO_CUTOFF"], p["IMU_DGYRO_CUTOFF"])
        # the hot loop's constants as Python floats (the tick runs on floats, not small numpy arrays)
        tau = p["SIH_T_TAU"]
        self._a_mot = min(self._dt / tau, 1.0) if tau > 0 else 1.0
        self._k_roll = p["SIH_L_ROLL"] * self._tmax
        self._k_pitch = p["SIH_L_PITCH"] * self._tmax
        self._k_yaw = p["SIH_Q_MAX"]
        self._kdw = p["SIH_KDW"]
        self._fa_k = tuple(float(x) for x in -p["SIH_KDV"] * self._drag_axes)
        self._Jf = tuple(tuple(float(x) for x in row) for row in self._J)
        self._Jinvf = tuple(tuple(float(x) for x in row) for row in self._Jinv)
        if hasattr(self, "_filt"):
            self._filt = AngularVelocityFilter(self._hz, *self._filt_cfg)
            self._filt.reset(list(self._w))

    # Lifecycle -------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Back to the scenario's initial state at t = 0."""
        if seed is not None:
            self.seed = int(seed)
        sc = self.scenario
        ini = sc.initial
        ss = np.random.SeedSequence(self.seed)
        g_rng, m_rng, n_rng, e_rng = (np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(4))
        self._ekf_rng = e_rng  # the tilt-error model's own stream: the other draws stay as they were
        self._gust = GustProcess(sc.wind, self._dt, g_rng)
        self._meas_rng = m_rng
        self._noise_rng = n_rng
        # draws are taken from blocks (the same sequence as drawing 6 / 9 at a time)
        self._noise_buf: list[float] = []
        self._noise_i = 0
        self._meas_buf: list[float] = []
        self._meas_i = 0
        self._noise = bool(sc.sensors.enabled)
        sens = sc.sensors
        self._sens_f = (tuple(float(x) for x in sens.position_std_m), tuple(float(x) for x in sens.velocity_std_mps),
                        tuple(float(x) for x in sens.attitude_std_rad), float(sens.position_tau_s),
                        float(sens.velocity_tau_s))
        tstd = tuple(float(x) for x in sens.tilt_error_std_rad)
        self._tilt_f = (tstd, float(sens.tilt_error_tau_s), float(sens.velocity_error_tau_s),
                        float(sens.position_error_tau_s)) if any(x > 0.0 for x in tstd) else None
        self._pint_tau = float(sens.position_error_tau_s) if sens.integrate_velocity_error else 0.0
        self._g = float(sc.gravity)
        self._mean_wind = tuple(float(x) for x in sc.wind.mean_mps)
        self._zv = SineSum(sc.zeta_v)
        self._zw = SineSum(sc.zeta_omega)
        self._k = 0
        self._acc = 0.0
        self._p = [float(x) for x in ini.position]
        self._v = [float(x) for x in ini.velocity]
        self._q = [float(x) for x in ini.quaternion]
        self._w = [float(x) for x in ini.body_rates]
        self._vdot = [0.0, 0.0, 0.0]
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
        self._filt.reset(list(self._w))
        self._gyro_raw = list(self._w)
        self._accel = [0.0, 0.0, 0.0]
        self._accel_raw: list[float] | None = None
        self._gm_t: float | None = None
        self._gm_pos = [0.0, 0.0, 0.0]
        self._gm_vel = [0.0, 0.0, 0.0]
        self._gm_pint = [0.0, 0.0, 0.0]  # the velocity error integrated into the position (integrate_velocity_error)
        self._ekf_th = [0.0, 0.0, 0.0]  # tilt-error model: attitude error (body rotation vector), rad
        self._ekf_dv = [0.0, 0.0, 0.0]  # ... the velocity error it integrates into, m/s
        self._ekf_dp = [0.0, 0.0, 0.0]  # ... and the position error, m
        self._ekf_buf: list[float] = []
        self._ekf_i = 0
        self._ekf_k: tuple[float, ...] | None = None
        self._torque = (0.0, 0.0, 0.0)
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
        r = _floats(body_rates_sp)
        if len(r) != 3 or not all(math.isfinite(x) for x in r) or not math.isfinite(float(thrust_01)):
            raise ValueError(f"rates/thrust must be 3 finite rates and a finite thrust, got {body_rates_sp!r}, "
                             f"{thrust_01!r}")
        self._rate_sp = (r[0], r[1], r[2])
        self._thrust01 = min(max(float(thrust_01), 0.0), 1.0)
        self._direct_torque = None

    def command_torques(self, torque_nm, thrust_n: float) -> None:
        """Body torques (3,) N m bypassing the rate loop (the paper's onboard law), through the
        allocation: the normalized torque is torque / (torque per unit of normalized command)."""
        t = _floats(torque_nm)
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
        tick = self._tick
        for _ in range(n):
            tick()
        if not math.isfinite(sum(self._p) + sum(self._v) + sum(self._q)):  # NaN and inf propagate
            raise FloatingPointError(f"SIH state became non-finite at t = {self.t:.4f} s")

    def _tick(self) -> None:
        """One lockstep tick on Python floats (the same arithmetic as sih.cpp, in its order)."""
        dt = self._dt
        t = (self._k + 1) * dt
        if self._mass_changes:
            self._apply_mass_changes(t)
        # simulator_sih: read_motors (the outputs of the previous tick), forces, equations of motion
        u, usp = self._u, self._u_sp
        a = self._a_mot
        u[0] += a * (usp[0] - u[0])
        u[1] += a * (usp[1] - u[1])
        u[2] += a * (usp[2] - u[2])
        u[3] += a * (usp[3] - u[3])
        u0, u1, u2, u3 = u
        thrust = self._tmax * (u0 + u1 + u2 + u3)
        tq0 = self._k_roll * (-u0 + u1 + u2 - u3)
        tq1 = self._k_pitch * (u0 - u1 + u2 - u3)
        tq2 = self._k_yaw * (u0 + u1 - u2 - u3)
        self._torque = (tq0, tq1, tq2)
        mw = self._mean_wind
        gv = self._gust.value
        qw, qx, qy, qz = self._q
        nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
        # third column of R (body z in NED): the thrust direction
        r02 = 2 * (qx * qz + qw * qy)
        r12 = 2 * (qy * qz - qw * qx)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        m = self._mass
        vx, vy, vz = self._v
        fk = self._fa_k
        zv = self._zv(t)
        mt = -thrust
        vd0 = ((0.0 + fk[0] * (vx - (mw[0] + gv[0]))) + r02 * mt) / m + zv[0]
        vd1 = ((0.0 + fk[1] * (vy - (mw[1] + gv[1]))) + r12 * mt) / m + zv[1]
        vd2 = ((m * self._g + fk[2] * (vz - (mw[2] + gv[2]))) + r22 * mt) / m + zv[2]
        w0, w1, w2 = self._w
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self._Jf
        h0 = j00 * w0 + j01 * w1 + j02 * w2
        h1 = j10 * w0 + j11 * w1 + j12 * w2
        h2 = j20 * w0 + j21 * w1 + j22 * w2
        kdw = self._kdw
        e0 = tq0 - kdw * w0 - (w1 * h2 - w2 * h1)
        e1 = tq1 - kdw * w1 - (w2 * h0 - w0 * h2)
        e2 = tq2 - kdw * w2 - (w0 * h1 - w1 * h0)
        (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = self._Jinvf
        zw = self._zw(t)
        wd0 = (i00 * e0 + i01 * e1 + i02 * e2) + zw[0]
        wd1 = (i10 * e0 + i11 * e1 + i12 * e2) + zw[1]
        wd2 = (i20 * e0 + i21 * e1 + i22 * e2) + zw[2]
        p = self._p
        if p[2] > self._gz and (vd2 > 0.0 or vz > 0.0):
            # sih.cpp's fake ground: stop, and an accelerometer reading that stops the body in one step
            if not self._grounded:
                vd0, vd1, vd2 = -vx / dt, -vy / dt, -vz / dt
            else:
                vd0 = vd1 = vd2 = 0.0
            self._v = [0.0, 0.0, 0.0]
            self._w = [0.0, 0.0, 0.0]
            self._grounded = True
        else:
            self._p = [p[0] + vx * dt, p[1] + vy * dt, p[2] + vz * dt]
            self._v = [vx + vd0 * dt, vy + vd1 * dt, vz + vd2 * dt]
            self._q = _rotate_by_rotvec(self._q, w0 * dt, w1 * dt, w2 * dt)
            lo, hi = -_W_MAX, _W_MAX
            self._w = [min(max(w0 + wd0 * dt, lo), hi), min(max(w1 + wd1 * dt, lo), hi),
                       min(max(w2 + wd2 * dt, lo), hi)]
            self._grounded = False
        self._vdot = [vd0, vd1, vd2]
        self._k += 1
        self._gust.step()
        self._update_imu()
        self._control()

    def _update_imu(self) -> None:
        qw, qx, qy, qz = self._q
        nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
        d0, d1, d2 = self._vdot
        d2 = d2 - self._g
        # f = R' (v_dot - g e_z)
        f0 = (1 - 2 * (qy * qy + qz * qz)) * d0 + 2 * (qx * qy + qw * qz) * d1 + 2 * (qx * qz - qw * qy) * d2
        f1 = 2 * (qx * qy - qw * qz) * d0 + (1 - 2 * (qx * qx + qz * qz)) * d1 + 2 * (qy * qz + qw * qx) * d2
        f2 = 2 * (qx * qz + qw * qy) * d0 + 2 * (qy * qz - qw * qx) * d1 + (1 - 2 * (qx * qx + qy * qy)) * d2
        w = self._w
        if self._noise:
            i = self._noise_i
            if i + 6 > len(self._noise_buf):
                self._noise_buf = self._noise_rng.standard_normal(6 * 4096).tolist()
                i = 0
            n = self._noise_buf
            self._noise_i = i + 6
            gn, an = SIH_GYRO_NOISE, SIH_ACCEL_NOISE
            g = (w[0] + gn[0] * n[i], w[1] + gn[1] * n[i + 1], w[2] + gn[2] * n[i + 2])
            raw = [f0 + an[0] * n[i + 3], f1 + an[1] * n[i + 4], f2 + an[2] * n[i + 5]]
        else:
            g = (w[0], w[1], w[2])
            raw = [f0, f1, f2]
        # HIGHRES_IMU's accelerometer (vehicle_imu) is the mean of the last two SIH samples: its noise on PX4
        # SITL is SIH's divided by sqrt(2) (0.34 / 1.2 / 0.95 m/s^2 measured at rest)
        prev = self._accel_raw if self._accel_raw is not None else raw
        self._accel_raw = raw
        self._accel = [0.5 * (raw[0] + prev[0]), 0.5 * (raw[1] + prev[1]), 0.5 * (raw[2] + prev[2])]
        self._gyro_raw = g
        self._filt.update(g)

    def _control(self) -> None:
        # mc_rate_control on the new vehicle_angular_velocity, then control_allocator
        rc = self._rc
        if self._grounded and self._thrust01 <= 0.0:
            # disarmed on the ground: PX4 outputs the disarmed value, integrators reset
            rc.reset_integral()
            self._u_sp = [0.0, 0.0, 0.0, 0.0]
            return
        if self._direct_torque is not None:
            tq = self._direct_torque
        else:
            tq = rc.update(self._filt.rates, self._rate_sp, self._filt.derivative, self._dt,
                           landed=self._grounded)
        self._u_sp = self._ca.allocate(tq, self._thrust01)
        un = self._ca.unallocated
        achieved = un[0] * un[0] + un[1] * un[1] + un[2] * un[2] <= 1e-6
        sp, sn = rc.saturation_positive, rc.saturation_negative
        if achieved:
            sp[0] = sp[1] = sp[2] = sn[0] = sn[1] = sn[2] = False
        else:
            for k in range(3):
                sp[k] = un[k] > _F32_EPS
                sn[k] = un[k] < -_F32_EPS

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
        return np.array(self._torque)

    @property
    def motor_outputs(self) -> list[float]:
        """Motor states 0..1 (after SIH_T_TAU)."""
        return list(self._u)

    @property
    def wind_ned(self) -> np.ndarray:
        mw, gv = self._mean_wind, self._gust.value
        return np.array([mw[0] + gv[0], mw[1] + gv[1], mw[2] + gv[2]])

    @property
    def true_quaternion(self) -> tuple[float, float, float, float]:
        """The true attitude (w, x, y, z), body FRD -> NED, as floats (a cheap read of ``state.quaternion``)."""
        q = self._q
        return (q[0], q[1], q[2], q[3])

    @property
    def state(self) -> RigidBodyState:
        return RigidBodyState(t=self.t, position=np.array(self._p), velocity=np.array(self._v),
                              quaternion=np.array(self._q), body_rates=np.array(self._w))

    def true_acceleration_ned(self) -> np.ndarray:
        return np.zeros(3) if self._grounded else np.array(self._vdot)

    def _meas_noise(self) -> tuple[list[float], int]:
        i = self._meas_i
        if i + 9 > len(self._meas_buf):
            self._meas_buf = self._meas_rng.standard_normal(9 * 4096).tolist()
            i = 0
        self._meas_i = i + 9
        return self._meas_buf, i

    def _ekf_errors(self, dt: float | None, q: tuple[float, float, float, float]
                    ) -> tuple[list[float], list[float], list[float]]:
        """Advance the tilt-error model (scenario sensors.tilt_error_*) over dt: EKF2's attitude error, the
        velocity error it integrates into, and the position error that follows (see SensorParams)."""
        std, tau, tau_v, tau_p = self._tilt_f
        th, dv, dp = self._ekf_th, self._ekf_dv, self._ekf_dp
        i = self._ekf_i  # normals drawn in blocks (the same sequence as three at a time)
        if i + 3 > len(self._ekf_buf):
            self._ekf_buf = self._ekf_rng.standard_normal(3 * 4096).tolist()
            i = 0
        self._ekf_i = i + 3
        nz = self._ekf_buf
        if dt is None:
            th = [std[0] * nz[i], std[1] * nz[i + 1], std[2] * nz[i + 2]]  # the stationary distribution
        elif dt > 0.0:
            k = self._ekf_k
            if k is None or k[0] != dt:  # the factors of the last interval (the tick is constant)
                a = math.exp(-dt / tau)
                av, ap = math.exp(-dt / tau_v), math.exp(-dt / tau_p)
                k = self._ekf_k = (dt, a, math.sqrt(1.0 - a * a), av, tau_v * (1.0 - av), ap, tau_p * (1.0 - ap))
            _, a, c, av, bv, ap, bp = k
            th = [a * th[0] + c * std[0] * nz[i], a * th[1] + c * std[1] * nz[i + 1],
                  a * th[2] + c * std[2] * nz[i + 2]]
            e0, e1, e2 = _cross_rotated(q, th, self._accel)
            dv = [av * dv[0] + bv * e0, av * dv[1] + bv * e1, av * dv[2] + bv * e2]
            dp = [ap * dp[0] + bp * dv[0], ap * dp[1] + bp * dv[1], ap * dp[2] + bp * dv[2]]
        self._ekf_th, self._ekf_dv, self._ekf_dp = th, dv, dp
        return th, dv, dp

    def measure(self) -> Measurement:
        """What PX4 publishes at the last tick: estimator position/velocity/attitude (with the scenario's
        errors), the filtered body rates, the accelerometer and the kinematic acceleration."""
        p, v, q = self._p, self._v, self._q
        f0, f1, f2 = self._accel
        qw, qx, qy, qz = q
        nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
        acc = np.array([
            (1 - 2 * (qy * qy + qz * qz)) * f0 + 2 * (qx * qy - qw * qz) * f1 + 2 * (qx * qz + qw * qy) * f2,
            2 * (qx * qy + qw * qz) * f0 + (1 - 2 * (qx * qx + qz * qz)) * f1 + 2 * (qy * qz - qw * qx) * f2,
            2 * (qx * qz - qw * qy) * f0 + 2 * (qy * qz + qw * qx) * f1 + (1 - 2 * (qx * qx + qy * qy)) * f2
            + self._g])
        if self._noise:
            pos_std, vel_std, att_std, pos_tau, vel_tau = self._sens_f
            n, i = self._meas_noise()
            dt = None if self._gm_t is None else self.t - self._gm_t
            self._gm_pos = _gauss_markov(self._gm_pos, pos_std, pos_tau, n, i, dt)
            gv_prev = self._gm_vel
            self._gm_vel = _gauss_markov(self._gm_vel, vel_std, vel_tau, n, i + 3, dt)
            self._gm_t = self.t
            gp, gv = self._gm_pos, self._gm_vel
            if self._pint_tau > 0.0:  # EKF2's position error: its velocity error integrated, pulled back by GPS
                if dt is not None and dt > 0.0:
                    ap = math.exp(-dt / self._pint_tau)
                    bp = self._pint_tau * (1.0 - ap)
                    pi = self._gm_pint  # over dt with the mean of the interval's velocity error
                    self._gm_pint = [ap * pi[j] + bp * 0.5 * (gv_prev[j] + gv[j]) for j in range(3)]
                pi = self._gm_pint
                gp = [gp[0] + pi[0], gp[1] + pi[1], gp[2] + pi[2]]
            a0, a1, a2 = att_std[0] * n[i + 6], att_std[1] * n[i + 7], att_std[2] * n[i + 8]
            if self._tilt_f is not None:
                th, dv, dp = self._ekf_errors(dt, (qw, qx, qy, qz))
                a0, a1, a2 = a0 + th[0], a1 + th[1], a2 + th[2]
                gp = [gp[0] + dp[0], gp[1] + dp[1], gp[2] + dp[2]]
                gv = [gv[0] + dv[0], gv[1] + dv[1], gv[2] + dv[2]]
            pos = np.array([p[0] + gp[0], p[1] + gp[1], p[2] + gp[2]])
            vel = np.array([v[0] + gv[0], v[1] + gv[1], v[2] + gv[2]])
            qm = np.array(_rotate_by_rotvec(q, a0, a1, a2))
        else:
            pos, vel, qm = np.array(p), np.array(v), np.array(q)
        return Measurement(t=self.t, position=pos, velocity=vel, quaternion=qm, body_rates=np.array(self._filt.rates),
                           specific_force_body=np.array(self._accel), acceleration_ned=acc, landed=self._grounded)


def _cross_rotated(q: tuple[float, float, float, float], th: list[float], f: list[float]) -> list[float]:
    """R(q) (th x f): the NED acceleration error of integrating the body specific force f with an attitude
    that is off by the small body rotation th."""
    c0, c1, c2 = th[1] * f[2] - th[2] * f[1], th[2] * f[0] - th[0] * f[2], th[0] * f[1] - th[1] * f[0]
    qw, qx, qy, qz = q
    return [(1 - 2 * (qy * qy + qz * qz)) * c0 + 2 * (qx * qy - qw * qz) * c1 + 2 * (qx * qz + qw * qy) * c2,
            2 * (qx * qy + qw * qz) * c0 + (1 - 2 * (qx * qx + qz * qz)) * c1 + 2 * (qy * qz - qw * qx) * c2,
            2 * (qx * qz - qw * qy) * c0 + 2 * (qy * qz + qw * qx) * c1 + (1 - 2 * (qx * qx + qy * qy)) * c2]


_POSITIVE_PARAMS = frozenset({"SIH_MASS", "SIH_IXX", "SIH_IYY", "SIH_IZZ", "IMU_INTEG_RATE"})
_NONNEG_PARAMS = frozenset({"SIH_T_MAX", "SIH_Q_MAX", "SIH_L_ROLL", "SIH_L_PITCH", "SIH_KDV", "SIH_KDW", "SIH_T_TAU",
                            "IMU_GYRO_CUTOFF", "IMU_DGYRO_CUTOFF"})


def _floats(v) -> list[float]:
    """A flat list of floats from a sequence or array (fast path for lists and tuples of 3)."""
    if isinstance(v, np.ndarray) and v.dtype == np.float64 and v.shape == (3,):
        return v.tolist()
    if isinstance(v, list | tuple) and len(v) == 3:
        try:
            return [float(v[0]), float(v[1]), float(v[2])]
        except TypeError:
            pass
    return [float(x) for x in np.asarray(v, dtype=float).reshape(-1)]


def _gauss_markov(e: list[float], std: tuple[float, ...], tau: float, n: list[float], i: int, dt: float | None
                  ) -> list[float]:
    """First-order Gauss-Markov error with stationary std (white when tau <= 0), over dt since the last
    read-out (unchanged at the same instant), from the normals n[i:i + 3]."""
    if tau <= 0.0 or dt is None:
        return [std[0] * n[i], std[1] * n[i + 1], std[2] * n[i + 2]]
    if dt <= 0.0:
        return e
    a = math.exp(-dt / tau)
    c = math.sqrt(1.0 - a * a)
    return [a * e[0] + c * std[0] * n[i], a * e[1] + c * std[1] * n[i + 1], a * e[2] + c * std[2] * n[i + 2]]
