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

Implementation: each module's per-tick arithmetic is a kernel in that module (:func:`sih_ticks`,
:func:`imu_update`, :func:`sih_control`, :func:`sih_measure` here; ``angular_velocity_update``,
``rate_control_update``, ``allocate_into``, ``gust_step`` and ``sine_sum`` in theirs) on one state
vector (the ``_X_*`` offsets) and constant vectors. The kernels run as Python on lists (the emulator) or
compiled by numba on float arrays (:mod:`plant_emulator.jit`, which ``offboard simulate`` and the campaigns
switch on); both give the same numbers (``tests/plant_emulator/test_jit.py``).
"""

from __future__ import annotations

import math

import numpy as np

from . import jit
from .control_allocator import CA_PARAMS, ControlAllocator, allocate_into
from .control_allocator import INT_PARAMS as CA_INT_PARAMS
from .dynamics import GustProcess, NormalBlocks, SineSum, gust_step, mass_steps_due, sine_sum
from .jit import kernel
from .mc_rate_control import MC_RATE_PARAMS, RateControl, rate_control_update
from .scenario import Scenario
from .sensors import FILTER_STATE_SIZE, angular_velocity_update, filter_coefficients, filter_reset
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
        self._args = None  # the kernels' constant arguments are rebuilt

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
        if hasattr(self, "_x"):
            self._x[_X_MASS] = self._mass
        self._J = self._inertia_of(p)
        self._Jinv = 100.0 * np.linalg.inv(100.0 * self._J)  # sih.cpp guards the inverse the same way
        self._tmax = p["SIH_T_MAX"]
        self._filt_cfg = (p["IMU_GYRO_CUTOFF"], p["IMU_DGYRO_CUTOFF"])
        # the tick's constants (packed into the kernels' constant vector by _pack_consts)
        tau = p["SIH_T_TAU"]
        self._a_mot = min(self._dt / tau, 1.0) if tau > 0 else 1.0
        self._k_roll = p["SIH_L_ROLL"] * self._tmax
        self._k_pitch = p["SIH_L_PITCH"] * self._tmax
        self._k_yaw = p["SIH_Q_MAX"]
        self._kdw = p["SIH_KDW"]
        self._fa_k = tuple(float(x) for x in -p["SIH_KDV"] * self._drag_axes)
        self._Jf = tuple(tuple(float(x) for x in row) for row in self._J)
        self._Jinvf = tuple(tuple(float(x) for x in row) for row in self._Jinv)
        self._fcoef = filter_coefficients(self._hz, *self._filt_cfg)
        if hasattr(self, "_x"):  # a parameter changed while running: new filters settled at the current rates
            self._sync_mode()
            self._pack_consts()
            x = self._x
            filter_reset(self._kernel_args()[1], x, _X_FS, x[_X_W], x[_X_W + 1], x[_X_W + 2])

    # Lifecycle -------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Back to the scenario's initial state at t = 0."""
        if seed is not None:
            self.seed = int(seed)
        sc = self.scenario
        ini = sc.initial
        ss = np.random.SeedSequence(self.seed)
        g_rng, m_rng, n_rng, e_rng = (np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(4))
        self._gust = GustProcess(sc.wind, self._dt, g_rng)  # (the tilt-error model has its own stream, e_rng)
        # normals in blocks: IMU noise (6 per tick), estimator errors (9 per read-out), the tilt-error model (3)
        self._imu_n, self._meas_n, self._ekf_n = NormalBlocks(n_rng, 6), NormalBlocks(m_rng, 9), NormalBlocks(e_rng, 3)
        self._noise = bool(sc.sensors.enabled)
        sens = sc.sensors
        tstd = tuple(float(x) for x in sens.tilt_error_std_rad)
        self._tilt = any(x > 0.0 for x in tstd)
        self._g = float(sc.gravity)
        self._mean_wind = tuple(float(x) for x in sc.wind.mean_mps)
        self._zv = SineSum(sc.zeta_v)
        self._zw = SineSum(sc.zeta_omega)
        self._acc = 0.0
        self._gz = float(sc.ground.z) if sc.ground.enabled else math.inf
        mc = list(sc.mass_changes)
        self._mc = ([float(t) for t, _ in mc], [float(m) for _, m in mc])
        # the estimator-like errors' parameters (sih_measure; see the _S_* offsets)
        sv = [0.0] * _S_SIZE
        sv[_S_NOISE], sv[_S_G] = (1.0 if self._noise else 0.0), self._g
        sv[_S_POS:_S_POS + 3] = [float(x) for x in sens.position_std_m]
        sv[_S_VEL:_S_VEL + 3] = [float(x) for x in sens.velocity_std_mps]
        sv[_S_ATT:_S_ATT + 3] = [float(x) for x in sens.attitude_std_rad]
        sv[_S_PTAU], sv[_S_VTAU] = float(sens.position_tau_s), float(sens.velocity_tau_s)
        sv[_S_PINT] = float(sens.position_error_tau_s) if sens.integrate_velocity_error else 0.0
        if self._tilt:
            sv[_S_TILT] = 1.0
            sv[_S_TSTD:_S_TSTD + 3] = list(tstd)
            sv[_S_TTAU], sv[_S_TTAUV] = float(sens.tilt_error_tau_s), float(sens.velocity_error_tau_s)
            sv[_S_TTAUP] = float(sens.position_error_tau_s)
        self._s = sv
        # the SIH loop's state (see the _X_* offsets): a list for the kernels as Python, an array when compiled
        old = getattr(self, "_x", None)
        x = [0.0] * _X_SIZE
        x[_X_P:_X_P + 3] = [float(v) for v in ini.position]
        x[_X_V:_X_V + 3] = [float(v) for v in ini.velocity]
        x[_X_Q:_X_Q + 4] = [float(v) for v in ini.quaternion]
        x[_X_W:_X_W + 3] = [float(v) for v in ini.body_rates]
        x[_X_GRD] = 1.0 if ini.landed else 0.0
        u0 = 0.0 if ini.landed else min(max(ini.thrust_n / (4.0 * self._tmax), 0.0), 1.0)
        x[_X_U:_X_U + 4] = [u0] * 4
        x[_X_USP:_X_USP + 4] = [u0] * 4
        x[_X_THR] = u0
        x[_X_MASS] = self._mass
        x[_X_GV:_X_GV + 3] = self._gust.value
        if old is not None:  # the rate controller's saturation flags outlive a reset (PX4's last allocator status)
            x[_X_RCS + 3:_X_RCS + 9] = [float(v) for v in old[_X_RCS + 3:_X_RCS + 9]]
        # the estimator-like errors: Gauss-Markov position and velocity errors, the velocity error integrated
        # into the position (integrate_velocity_error), the tilt-error model's attitude error (body rotation
        # vector, rad), the velocity error it integrates into (m/s), the position error (m), the last read-out
        e = [0.0] * _E_SIZE
        e[_E_T] = math.nan
        x[_X_GYR:_X_GYR + 3] = x[_X_W:_X_W + 3]
        self._x, self._e, self._jit = x, e, False
        self._args: tuple | None = None
        on = self._sync_mode()
        self._pack_consts()
        a = self._kernel_args()
        self._mass_changes_at(0.0)
        x = self._x
        filter_reset(a[1], x, _X_FS, x[_X_W], x[_X_W + 1], x[_X_W + 2])
        self._imu_ticks_available()
        nb = self._imu_n
        nb.i = imu_update(x, a[0], a[1], nb.block(on), nb.i)

    def _pack_consts(self) -> None:
        """The tick kernel's constants (see the _C_* offsets) from the parameters and the scenario."""
        c = [0.0] * _C_SIZE
        c[_C_DT], c[_C_AMOT], c[_C_TMAX] = self._dt, self._a_mot, self._tmax
        c[_C_KR], c[_C_KP], c[_C_KY], c[_C_KDW] = self._k_roll, self._k_pitch, self._k_yaw, self._kdw
        c[_C_FK:_C_FK + 3] = list(self._fa_k)
        c[_C_J:_C_J + 9] = [float(v) for row in self._Jf for v in row]
        c[_C_JI:_C_JI + 9] = [float(v) for row in self._Jinvf for v in row]
        c[_C_G], c[_C_GZ] = self._g, self._gz
        c[_C_MW:_C_MW + 3] = list(self._mean_wind)
        c[_C_NOISE] = 1.0 if self._noise else 0.0
        c[_C_GUST] = 1.0 if self._gust.enabled else 0.0
        c[_C_GN:_C_GN + 3] = list(SIH_GYRO_NOISE)
        c[_C_AN:_C_AN + 3] = list(SIH_ACCEL_NOISE)
        c[_C_WMAX] = _W_MAX
        c[_C_EPS] = _F32_EPS
        self._c = c
        self._args = None

    def _sync_mode(self) -> bool:
        """Hold the state in the representation of the kernels' mode (plant_emulator.jit): Python lists, or
        float arrays once compiled. Returns whether compiled."""
        on = jit.enabled()
        if on != self._jit:
            self._x = np.array(self._x, dtype=float) if on else self._x.tolist()
            self._e = np.array(self._e, dtype=float) if on else self._e.tolist()
            self._jit, self._args = on, None
        return on

    def _kernel_args(self) -> tuple:
        """The kernels' constant arguments in the current mode's representation (rebuilt after a change)."""
        if self._args is None:
            conv = (lambda v: np.ascontiguousarray(v, dtype=float).copy()) if self._jit else (
                lambda v: np.asarray(v, dtype=float).tolist())
            ca, g = self._ca, self._gust
            self._args = (conv(self._c), conv(self._fcoef), conv(self._rc.gains), conv(ca.mix_rows), conv(ca.active),
                          conv(ca.eff_rows), conv(ca.eff_n), conv(self._zv.const_array),
                          self._zv.terms_array if self._jit else self._zv.terms_list, conv(self._zw.const_array),
                          self._zw.terms_array if self._jit else self._zw.terms_list, conv(g.a), conv(g.b),
                          conv(self._mc[0]), conv(self._mc[1]), conv([0.0] * ca.n), conv([0.0] * ca.n),
                          conv(self._s), conv([0.0] * 13))
        return self._args

    def _vals(self, a: int, b: int) -> list[float]:
        """x[a:b] as Python floats."""
        v = self._x[a:b]
        return v.tolist() if self._jit else v

    def _mass_changes_at(self, t: float) -> None:
        mc_t, mc_m = (np.array(self._mc[0]), np.array(self._mc[1])) if self._jit else self._mc
        if mass_steps_due(t, mc_t, mc_m, self._x, _X_MASS, _X_MCI):
            self._params["SIH_MASS"] = self._mass = float(self._x[_X_MASS])

    def _imu_ticks_available(self) -> int:
        """Ticks the block of IMU normals still covers, drawing the next block when it is used up."""
        return self._imu_n.available() if self._noise else 1 << 30

    # Commands --------------------------------------------------------------------------------------
    def command_rates(self, body_rates_sp, thrust_n: float) -> None:
        """Offboard rate setpoint (3,) rad/s FRD and collective thrust in N; PX4 gets the normalized
        thrust ``thrust_n / (4 SIH_T_MAX)`` (SIH's thrust is linear in the motor command)."""
        self.command_normalized(body_rates_sp, float(thrust_n) / (4.0 * self._tmax))

    def command_normalized(self, body_rates_sp, thrust_01: float) -> None:
        """Offboard rate setpoint with PX4's normalized thrust 0..1 (vehicle_rates_setpoint)."""
        r = _floats(body_rates_sp)
        if len(r) != 3 or not math.isfinite(r[0] + r[1] + r[2] + float(thrust_01)):
            raise ValueError(f"rates/thrust must be 3 finite rates and a finite thrust, got {body_rates_sp!r}, "
                             f"{thrust_01!r}")
        x = self._x
        x[_X_RSP], x[_X_RSP + 1], x[_X_RSP + 2] = r
        x[_X_THR] = min(max(float(thrust_01), 0.0), 1.0)
        x[_X_DIRECT] = 0.0

    def command_torques(self, torque_nm, thrust_n: float) -> None:
        """Body torques (3,) N m bypassing the rate loop (the paper's onboard law), through the
        allocation: the normalized torque is torque / (torque per unit of normalized command)."""
        t = _floats(torque_nm)
        if len(t) != 3 or not all(math.isfinite(x) for x in t) or not math.isfinite(float(thrust_n)):
            raise ValueError(f"torque/thrust must be finite, got {torque_nm!r}, {thrust_n!r}")
        per_unit = self._torque_per_unit()
        x = self._x
        x[_X_DTQ], x[_X_DTQ + 1], x[_X_DTQ + 2] = t[0] / per_unit[0], t[1] / per_unit[1], t[2] / per_unit[2]
        x[_X_DIRECT] = 1.0
        x[_X_THR] = min(max(float(thrust_n) / (4.0 * self._tmax), 0.0), 1.0)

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
        on = self._sync_mode()
        x, g, mass0 = self._x, self._gust, self._x[_X_MASS]
        (c, fcoef, rg, mix, act, effr, effn, zvc, zvt, zwc, zwt, ga, gb, mct, mcm, spw, uw) = self._kernel_args()[:17]
        while n > 0:  # in runs that the blocks of normals cover (they are drawn here)
            m = min(n, self._imu_ticks_available(), g.steps_available())
            gn, imu = g.normals, self._imu_n
            gn.i, imu.i = sih_ticks(m, x, c, fcoef, rg, mix, act, effr, effn, zvc, zvt, zwc, zwt, ga, gb,
                                    gn.block(on), gn.i, imu.block(on), imu.i, mct, mcm, spw, uw)
            n -= m
        if x[_X_MASS] != mass0:
            self._params["SIH_MASS"] = self._mass = float(x[_X_MASS])
        if not math.isfinite(sum(self._vals(_X_P, _X_W))):  # NaN and inf propagate
            raise FloatingPointError(f"SIH state became non-finite at t = {self.t:.4f} s")

    # Read-out --------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Time of the last SIH tick, s."""
        return float(self._x[_X_K]) * self._dt

    @property
    def landed(self) -> bool:
        return bool(self._x[_X_GRD])

    @property
    def mass_kg(self) -> float:
        return self._mass

    @property
    def thrust_n(self) -> float:
        """Actual collective thrust (after the motor lag), N."""
        return self._tmax * sum(self._vals(_X_U, _X_U + 4))

    @property
    def thrust_cmd_n(self) -> float:
        return 4.0 * self._tmax * float(self._x[_X_THR])

    @property
    def torque_nm(self) -> np.ndarray:
        return np.array(self._vals(_X_TQ, _X_TQ + 3))

    @property
    def motor_outputs(self) -> list[float]:
        """Motor states 0..1 (after SIH_T_TAU)."""
        return list(self._vals(_X_U, _X_U + 4))

    @property
    def wind_ned(self) -> np.ndarray:
        mw, gv = self._mean_wind, self._vals(_X_GV, _X_GV + 3)
        return np.array([mw[0] + gv[0], mw[1] + gv[1], mw[2] + gv[2]])

    @property
    def true_quaternion(self) -> tuple[float, float, float, float]:
        """The true attitude (w, x, y, z), body FRD -> NED, as floats (a cheap read of ``state.quaternion``)."""
        q = self._vals(_X_Q, _X_Q + 4)
        return (q[0], q[1], q[2], q[3])

    @property
    def state(self) -> RigidBodyState:
        x = self._vals(0, _X_VD)
        return RigidBodyState(t=self.t, position=np.array(x[_X_P:_X_P + 3]), velocity=np.array(x[_X_V:_X_V + 3]),
                              quaternion=np.array(x[_X_Q:_X_Q + 4]), body_rates=np.array(x[_X_W:_X_W + 3]))

    def true_acceleration_ned(self) -> np.ndarray:
        return np.zeros(3) if self._x[_X_GRD] != 0.0 else np.array(self._vals(_X_VD, _X_VD + 3))

    def measure(self) -> Measurement:
        """What PX4 publishes at the last tick: estimator position/velocity/attitude (with the scenario's
        errors), the filtered body rates, the accelerometer and the kinematic acceleration."""
        on = self._sync_mode()
        mn, en = self._meas_n, self._ekf_n
        if self._noise:  # the blocks of normals must cover this read-out
            mn.available()
            if self._tilt:
                en.available()
        a = self._kernel_args()
        out = a[18]
        mn.i, en.i = sih_measure(self._x, self.t, a[17], self._e, mn.block(on), mn.i, en.block(on), en.i, out)
        o = np.array(out, dtype=float)
        xs = self._vals(_X_ACC, _X_FS + 15)
        f = xs[0:3]
        w = xs[_X_FS + 12 - _X_ACC:_X_FS + 15 - _X_ACC]
        return Measurement(t=self.t, position=o[0:3], velocity=o[3:6], quaternion=o[6:10], body_rates=np.array(w),
                           specific_force_body=np.array(f), acceleration_ned=o[10:13], landed=bool(self._x[_X_GRD]))


# The tick kernel's state x (floats; flags are 0.0 / 1.0) and constants c: offsets.
_X_P, _X_V, _X_Q, _X_W, _X_VD = 0, 3, 6, 10, 13  # position, velocity, quaternion, body rates, v_dot (NED, FRD)
_X_U, _X_USP, _X_TQ = 16, 20, 24  # motor states 0..1, their set points (the allocation), body torque N m
_X_ACC, _X_ACCRAW, _X_GYR = 27, 30, 33  # accelerometer (mean of two samples), its last raw sample, raw gyro
_X_RSP, _X_DTQ = 36, 39  # offboard rate set point; normalized torque that bypasses the rate loop
_X_THR, _X_GRD, _X_HASRAW, _X_DIRECT, _X_K, _X_MASS, _X_MCI = 42, 43, 44, 45, 46, 47, 48  # thrust 0..1, grounded,
#   a raw accelerometer sample exists, direct torque, ticks so far, mass kg, next mass change
_X_FS = 49  # the gyro filters (sensors.FILTER_STATE_SIZE): rates at +12, derivative at +15
_X_UN = _X_FS + FILTER_STATE_SIZE  # the allocator's unallocated normalized torque (3)
_X_RCS = _X_UN + 3  # mc_rate_control: integrators (3), positive and negative saturation flags (3 + 3)
_X_GV = _X_RCS + 9  # the gust (3), m/s NED
_X_SIZE = _X_GV + 3
_C_DT, _C_AMOT, _C_TMAX, _C_KR, _C_KP, _C_KY, _C_KDW = 0, 1, 2, 3, 4, 5, 6
_C_FK, _C_J, _C_JI = 7, 10, 19  # drag factors (3), inertia (9, row-major) and its inverse (9)
_C_G, _C_GZ, _C_MW, _C_NOISE, _C_GUST, _C_GN, _C_AN, _C_WMAX, _C_EPS = 28, 29, 30, 33, 34, 35, 38, 41, 42
_C_SIZE = 43


@kernel
def rotvec_quat(qw, qx, qy, qz, a0, a1, a2):
    """q (x) quat_from_rotvec((a0, a1, a2)), normalized with w >= 0, as 4 floats."""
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
    return nw / nq, nx / nq, ny / nq, nz / nq


@kernel
def imu_update(x, c, fcoef, buf, i):
    """sih.cpp's gyro and accelerometer at the tick (with SIH's noise from buf[i:i + 6] when on), the
    accelerometer as vehicle_imu's mean of two samples, and the gyro through ``sensors``' filters.
    Returns the next index into buf."""
    qw, qx, qy, qz = x[_X_Q], x[_X_Q + 1], x[_X_Q + 2], x[_X_Q + 3]
    nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
    d0, d1, d2 = x[_X_VD], x[_X_VD + 1], x[_X_VD + 2]
    d2 = d2 - c[_C_G]
    # f = R' (v_dot - g e_z)
    f0 = (1 - 2 * (qy * qy + qz * qz)) * d0 + 2 * (qx * qy + qw * qz) * d1 + 2 * (qx * qz - qw * qy) * d2
    f1 = 2 * (qx * qy - qw * qz) * d0 + (1 - 2 * (qx * qx + qz * qz)) * d1 + 2 * (qy * qz + qw * qx) * d2
    f2 = 2 * (qx * qz + qw * qy) * d0 + 2 * (qy * qz - qw * qx) * d1 + (1 - 2 * (qx * qx + qy * qy)) * d2
    w0, w1, w2 = x[_X_W], x[_X_W + 1], x[_X_W + 2]
    if c[_C_NOISE] != 0.0:
        g0, g1, g2 = w0 + c[_C_GN] * buf[i], w1 + c[_C_GN + 1] * buf[i + 1], w2 + c[_C_GN + 2] * buf[i + 2]
        r0, r1, r2 = f0 + c[_C_AN] * buf[i + 3], f1 + c[_C_AN + 1] * buf[i + 4], f2 + c[_C_AN + 2] * buf[i + 5]
        i += 6
    else:
        g0, g1, g2 = w0, w1, w2
        r0, r1, r2 = f0, f1, f2
    # HIGHRES_IMU's accelerometer (vehicle_imu) is the mean of the last two SIH samples: its noise on PX4
    # SITL is SIH's divided by sqrt(2) (0.34 / 1.2 / 0.95 m/s^2 measured at rest)
    if x[_X_HASRAW] != 0.0:
        p0, p1, p2 = x[_X_ACCRAW], x[_X_ACCRAW + 1], x[_X_ACCRAW + 2]
    else:
        p0, p1, p2 = r0, r1, r2
    x[_X_ACCRAW], x[_X_ACCRAW + 1], x[_X_ACCRAW + 2] = r0, r1, r2
    x[_X_HASRAW] = 1.0
    x[_X_ACC], x[_X_ACC + 1], x[_X_ACC + 2] = 0.5 * (r0 + p0), 0.5 * (r1 + p1), 0.5 * (r2 + p2)
    x[_X_GYR], x[_X_GYR + 1], x[_X_GYR + 2] = g0, g1, g2
    angular_velocity_update(fcoef, x, _X_FS, g0, g1, g2)
    return i


@kernel
def sih_control(x, c, rgains, mix, act, eff_rows, eff_n, sp_work, u_work):
    """mc_rate_control on the new vehicle_angular_velocity (or the direct torque), then control_allocator:
    the motor set points of the next tick, and the allocator's saturation report for the rate controller."""
    if x[_X_GRD] != 0.0 and x[_X_THR] <= 0.0:
        # disarmed on the ground: PX4 outputs the disarmed value, integrators reset
        x[_X_RCS] = x[_X_RCS + 1] = x[_X_RCS + 2] = 0.0
        for j in range(4):
            x[_X_USP + j] = 0.0
        return
    if x[_X_DIRECT] != 0.0:
        tq0, tq1, tq2 = x[_X_DTQ], x[_X_DTQ + 1], x[_X_DTQ + 2]
    else:
        tq0, tq1, tq2 = rate_control_update(rgains, x, _X_RCS, x, _X_FS + 12, _X_RSP, _X_FS + 15, c[_C_DT],
                                            x[_X_GRD] != 0.0)
    allocate_into(mix, act, eff_rows, eff_n, tq0, tq1, tq2, x[_X_THR], sp_work, u_work, x, _X_UN)
    for j in range(4):
        x[_X_USP + j] = u_work[j]
    un0, un1, un2 = x[_X_UN], x[_X_UN + 1], x[_X_UN + 2]
    if un0 * un0 + un1 * un1 + un2 * un2 <= 1e-6:
        for k in range(3):
            x[_X_RCS + 3 + k] = 0.0
            x[_X_RCS + 6 + k] = 0.0
    else:
        eps = c[_C_EPS]
        for k in range(3):
            un = x[_X_UN + k]
            x[_X_RCS + 3 + k] = 1.0 if un > eps else 0.0
            x[_X_RCS + 6 + k] = 1.0 if un < -eps else 0.0


@kernel
def sih_ticks(n, x, c, fcoef, rgains, mix, act, eff_rows, eff_n, zv_c, zv_t, zw_c, zw_t, gust_a, gust_b,
              gust_buf, gust_i, imu_buf, imu_i, mc_t, mc_m, sp_work, u_work):
    """n lockstep ticks of the SIH loop (module docstring), in sih.cpp's order and arithmetic, on the state x.
    The blocks of normals (gusts: 3 per tick from gust_i when c's gust flag is set; IMU: 6 per tick from
    imu_i when its noise flag is set) must cover the n ticks. Returns the next (gust_i, imu_i). Arguments:
    float arrays (compiled) or lists (Python)."""
    dt = c[_C_DT]
    for _ in range(n):
        t = (x[_X_K] + 1.0) * dt
        mass_steps_due(t, mc_t, mc_m, x, _X_MASS, _X_MCI)
        # simulator_sih: read_motors (the outputs of the previous tick), forces, equations of motion
        a = c[_C_AMOT]
        for j in range(4):
            x[_X_U + j] += a * (x[_X_USP + j] - x[_X_U + j])
        u0, u1, u2, u3 = x[_X_U], x[_X_U + 1], x[_X_U + 2], x[_X_U + 3]
        thrust = c[_C_TMAX] * (u0 + u1 + u2 + u3)
        tq0 = c[_C_KR] * (-u0 + u1 + u2 - u3)
        tq1 = c[_C_KP] * (u0 - u1 + u2 - u3)
        tq2 = c[_C_KY] * (u0 + u1 - u2 - u3)
        x[_X_TQ], x[_X_TQ + 1], x[_X_TQ + 2] = tq0, tq1, tq2
        gv0, gv1, gv2 = x[_X_GV], x[_X_GV + 1], x[_X_GV + 2]
        qw, qx, qy, qz = x[_X_Q], x[_X_Q + 1], x[_X_Q + 2], x[_X_Q + 3]
        nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw, qx, qy, qz = qw / nq, qx / nq, qy / nq, qz / nq
        # third column of R (body z in NED): the thrust direction
        r02 = 2 * (qx * qz + qw * qy)
        r12 = 2 * (qy * qz - qw * qx)
        r22 = 1 - 2 * (qx * qx + qy * qy)
        m = x[_X_MASS]
        vx, vy, vz = x[_X_V], x[_X_V + 1], x[_X_V + 2]
        zv0, zv1, zv2 = sine_sum(zv_c, zv_t, t)
        mt = -thrust
        vd0 = ((0.0 + c[_C_FK] * (vx - (c[_C_MW] + gv0))) + r02 * mt) / m + zv0
        vd1 = ((0.0 + c[_C_FK + 1] * (vy - (c[_C_MW + 1] + gv1))) + r12 * mt) / m + zv1
        vd2 = ((m * c[_C_G] + c[_C_FK + 2] * (vz - (c[_C_MW + 2] + gv2))) + r22 * mt) / m + zv2
        w0, w1, w2 = x[_X_W], x[_X_W + 1], x[_X_W + 2]
        J = _C_J
        h0 = c[J] * w0 + c[J + 1] * w1 + c[J + 2] * w2
        h1 = c[J + 3] * w0 + c[J + 4] * w1 + c[J + 5] * w2
        h2 = c[J + 6] * w0 + c[J + 7] * w1 + c[J + 8] * w2
        kdw = c[_C_KDW]
        e0 = tq0 - kdw * w0 - (w1 * h2 - w2 * h1)
        e1 = tq1 - kdw * w1 - (w2 * h0 - w0 * h2)
        e2 = tq2 - kdw * w2 - (w0 * h1 - w1 * h0)
        zw0, zw1, zw2 = sine_sum(zw_c, zw_t, t)
        Ji = _C_JI
        wd0 = (c[Ji] * e0 + c[Ji + 1] * e1 + c[Ji + 2] * e2) + zw0
        wd1 = (c[Ji + 3] * e0 + c[Ji + 4] * e1 + c[Ji + 5] * e2) + zw1
        wd2 = (c[Ji + 6] * e0 + c[Ji + 7] * e1 + c[Ji + 8] * e2) + zw2
        if x[_X_P + 2] > c[_C_GZ] and (vd2 > 0.0 or vz > 0.0):
            # sih.cpp's fake ground: stop, and an accelerometer reading that stops the body in one step
            if x[_X_GRD] == 0.0:
                vd0, vd1, vd2 = -vx / dt, -vy / dt, -vz / dt
            else:
                vd0 = vd1 = vd2 = 0.0
            for j in range(3):
                x[_X_V + j] = 0.0
                x[_X_W + j] = 0.0
            x[_X_GRD] = 1.0
        else:
            x[_X_P] += vx * dt
            x[_X_P + 1] += vy * dt
            x[_X_P + 2] += vz * dt
            x[_X_V], x[_X_V + 1], x[_X_V + 2] = vx + vd0 * dt, vy + vd1 * dt, vz + vd2 * dt
            x[_X_Q], x[_X_Q + 1], x[_X_Q + 2], x[_X_Q + 3] = rotvec_quat(
                x[_X_Q], x[_X_Q + 1], x[_X_Q + 2], x[_X_Q + 3], w0 * dt, w1 * dt, w2 * dt)
            hi = c[_C_WMAX]
            x[_X_W] = min(max(w0 + wd0 * dt, -hi), hi)
            x[_X_W + 1] = min(max(w1 + wd1 * dt, -hi), hi)
            x[_X_W + 2] = min(max(w2 + wd2 * dt, -hi), hi)
            x[_X_GRD] = 0.0
        x[_X_VD], x[_X_VD + 1], x[_X_VD + 2] = vd0, vd1, vd2
        x[_X_K] += 1.0
        if c[_C_GUST] != 0.0:
            gust_step(gust_a, gust_b, x, _X_GV, gust_buf, gust_i)
            gust_i += 3
        imu_i = imu_update(x, c, fcoef, imu_buf, imu_i)
        sih_control(x, c, rgains, mix, act, eff_rows, eff_n, sp_work, u_work)
    return gust_i, imu_i


# sih_measure's sensor-error parameters s and state e: offsets
_S_NOISE, _S_G, _S_POS, _S_VEL, _S_ATT, _S_PTAU, _S_VTAU, _S_PINT = 0, 1, 2, 5, 8, 11, 12, 13
_S_TILT, _S_TSTD, _S_TTAU, _S_TTAUV, _S_TTAUP, _S_SIZE = 14, 15, 18, 19, 20, 21
_E_POS, _E_VEL, _E_PINT, _E_TH, _E_DV, _E_DP, _E_T, _E_SIZE = 0, 3, 6, 9, 12, 15, 18, 19  # _E_T: NaN before the first


@kernel
def _gauss_markov_into(e, j, s, k_std, tau, n, i, dt):
    """First-order Gauss-Markov error e[j:j + 3] with stationary std s[k_std:k_std + 3] (white when tau <= 0),
    over dt since the last read-out (NaN: none yet; unchanged at the same instant), from the normals n[i:i + 3]."""
    if tau <= 0.0 or math.isnan(dt):
        for k in range(3):
            e[j + k] = s[k_std + k] * n[i + k]
        return
    if dt <= 0.0:
        return
    a = math.exp(-dt / tau)
    c = math.sqrt(1.0 - a * a)
    for k in range(3):
        e[j + k] = a * e[j + k] + c * s[k_std + k] * n[i + k]


@kernel
def _ekf_errors_into(e, s, dt, qw, qx, qy, qz, f0, f1, f2, nz, i):
    """Advance the tilt-error model (scenario sensors.tilt_error_*) over dt: EKF2's attitude error e[_E_TH:],
    the velocity error it integrates into (e[_E_DV:]: R(q) (th x f) with the specific force f) and the
    position error that follows (e[_E_DP:]), from the normals nz[i:i + 3]."""
    if math.isnan(dt):  # the stationary distribution
        for k in range(3):
            e[_E_TH + k] = s[_S_TSTD + k] * nz[i + k]
    elif dt > 0.0:
        tau, tau_v, tau_p = s[_S_TTAU], s[_S_TTAUV], s[_S_TTAUP]
        a = math.exp(-dt / tau)
        av, ap = math.exp(-dt / tau_v), math.exp(-dt / tau_p)
        c, bv, bp = math.sqrt(1.0 - a * a), tau_v * (1.0 - av), tau_p * (1.0 - ap)
        for k in range(3):
            e[_E_TH + k] = a * e[_E_TH + k] + c * s[_S_TSTD + k] * nz[i + k]
        t0, t1, t2 = e[_E_TH], e[_E_TH + 1], e[_E_TH + 2]
        c0, c1, c2 = t1 * f2 - t2 * f1, t2 * f0 - t0 * f2, t0 * f1 - t1 * f0
        e0 = (1 - 2 * (qy * qy + qz * qz)) * c0 + 2 * (qx * qy - qw * qz) * c1 + 2 * (qx * qz + qw * qy) * c2
        e1 = 2 * (qx * qy + qw * qz) * c0 + (1 - 2 * (qx * qx + qz * qz)) * c1 + 2 * (qy * qz - qw * qx) * c2
        e2 = 2 * (qx * qz - qw * qy) * c0 + 2 * (qy * qz + qw * qx) * c1 + (1 - 2 * (qx * qx + qy * qy)) * c2
        e[_E_DV] = av * e[_E_DV] + bv * e0
        e[_E_DV + 1] = av * e[_E_DV + 1] + bv * e1
        e[_E_DV + 2] = av * e[_E_DV + 2] + bv * e2
        for k in range(3):
            e[_E_DP + k] = ap * e[_E_DP + k] + bp * e[_E_DV + k]


@kernel
def sih_measure(x, t, s, e, mbuf, mi, ebuf, ei, out):
    """What PX4 publishes at the tick of time t (SihVehicle.measure) into out (13,): position, velocity,
    quaternion and the kinematic acceleration R f + g e_z. With s's noise flag: the estimator-like errors
    of the scenario's ``sensors`` block (state e), from the normals mbuf[mi:mi + 9] (and ebuf[ei:ei + 3]
    with the tilt-error model). Returns the next (mi, ei)."""
    qw, qx, qy, qz = x[_X_Q], x[_X_Q + 1], x[_X_Q + 2], x[_X_Q + 3]
    f0, f1, f2 = x[_X_ACC], x[_X_ACC + 1], x[_X_ACC + 2]
    nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
    nw, nx, ny, nz = qw / nq, qx / nq, qy / nq, qz / nq
    out[10] = (1 - 2 * (ny * ny + nz * nz)) * f0 + 2 * (nx * ny - nw * nz) * f1 + 2 * (nx * nz + nw * ny) * f2
    out[11] = 2 * (nx * ny + nw * nz) * f0 + (1 - 2 * (nx * nx + nz * nz)) * f1 + 2 * (ny * nz - nw * nx) * f2
    out[12] = (2 * (nx * nz - nw * ny) * f0 + 2 * (ny * nz + nw * nx) * f1 + (1 - 2 * (nx * nx + ny * ny)) * f2
               + s[_S_G])
    if s[_S_NOISE] == 0.0:
        for k in range(6):
            out[k] = x[_X_P + k]  # position, velocity
        for k in range(4):
            out[6 + k] = x[_X_Q + k]
        return mi, ei
    dt = math.nan if math.isnan(e[_E_T]) else t - e[_E_T]
    _gauss_markov_into(e, _E_POS, s, _S_POS, s[_S_PTAU], mbuf, mi, dt)
    gv_prev0, gv_prev1, gv_prev2 = e[_E_VEL], e[_E_VEL + 1], e[_E_VEL + 2]
    _gauss_markov_into(e, _E_VEL, s, _S_VEL, s[_S_VTAU], mbuf, mi + 3, dt)
    e[_E_T] = t
    gp0, gp1, gp2 = e[_E_POS], e[_E_POS + 1], e[_E_POS + 2]
    gv0, gv1, gv2 = e[_E_VEL], e[_E_VEL + 1], e[_E_VEL + 2]
    pint_tau = s[_S_PINT]
    if pint_tau > 0.0:  # EKF2's position error: its velocity error integrated, pulled back by GPS
        if not math.isnan(dt) and dt > 0.0:
            ap = math.exp(-dt / pint_tau)
            bp = pint_tau * (1.0 - ap)
            # over dt with the mean of the interval's velocity error
            e[_E_PINT] = ap * e[_E_PINT] + bp * 0.5 * (gv_prev0 + gv0)
            e[_E_PINT + 1] = ap * e[_E_PINT + 1] + bp * 0.5 * (gv_prev1 + gv1)
            e[_E_PINT + 2] = ap * e[_E_PINT + 2] + bp * 0.5 * (gv_prev2 + gv2)
        gp0, gp1, gp2 = gp0 + e[_E_PINT], gp1 + e[_E_PINT + 1], gp2 + e[_E_PINT + 2]
    a0, a1, a2 = s[_S_ATT] * mbuf[mi + 6], s[_S_ATT + 1] * mbuf[mi + 7], s[_S_ATT + 2] * mbuf[mi + 8]
    mi += 9
    if s[_S_TILT] != 0.0:
        _ekf_errors_into(e, s, dt, nw, nx, ny, nz, f0, f1, f2, ebuf, ei)
        ei += 3
        a0, a1, a2 = a0 + e[_E_TH], a1 + e[_E_TH + 1], a2 + e[_E_TH + 2]
        gp0, gp1, gp2 = gp0 + e[_E_DP], gp1 + e[_E_DP + 1], gp2 + e[_E_DP + 2]
        gv0, gv1, gv2 = gv0 + e[_E_DV], gv1 + e[_E_DV + 1], gv2 + e[_E_DV + 2]
    out[0], out[1], out[2] = x[_X_P] + gp0, x[_X_P + 1] + gp1, x[_X_P + 2] + gp2
    out[3], out[4], out[5] = x[_X_V] + gv0, x[_X_V + 1] + gv1, x[_X_V + 2] + gv2
    out[6], out[7], out[8], out[9] = rotvec_quat(qw, qx, qy, qz, a0, a1, a2)
    return mi, ei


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
