"""A simulated multirotor: the rigid body of :mod:`~plant_emulator.dynamics` driven through PX4-like
actuation (:mod:`~plant_emulator.actuators`), with ground contact, wind, mass changes and sensors.

Usage::

    veh = Vehicle(load_scenario("paper_table1"), physics_hz=1000.0)
    veh.command_rates([0, 0, 0], veh.scenario.hover_thrust_n)
    veh.advance(0.02)
    m = veh.measure()

Timing: ``advance(d)`` takes ``max(1, round(d * physics_hz))`` physics steps of ``1/physics_hz``. The
rate loop runs every ``round(physics_hz / rate_controller.hz)`` steps; if the rate loop is faster
than the physics (e.g. physics 250 Hz, rate loop 1 kHz, PID mode), each physics step is split into
``round(rate_hz / physics_hz)`` RK4 sub-steps so the loop still runs at its own rate.
Commands are held (zero-order hold) until the next command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import jit
from .actuators import (
    PID_STATE_SIZE,
    RatePID,
    first_order_alpha,
    normalized_to_thrust_n,
    rate_pid_reset,
    rate_pid_reset_integral,
    rate_pid_update,
)
from .dynamics import (
    RK4_SCRATCH,
    GustProcess,
    NormalBlocks,
    RigidBody,
    ground_rest,
    gust_step,
    mass_steps_due,
    quat_from_rotvec,
    quat_multiply,
    quat_to_rotmat,
    rest_on_ground,
    rigid_body_accel,
    rigid_body_rk4,
)
from .jit import kernel, python
from .scenario import Scenario

__all__ = ["Measurement", "RigidBodyState", "Vehicle", "make_vehicle"]

_RATES, _TORQUES = 0, 1


@dataclass
class RigidBodyState:
    """True state at time t (s): position (3,) m NED, velocity (3,) m/s NED, quaternion (4,)
    (w, x, y, z) body FRD -> NED, body_rates (3,) rad/s FRD."""

    t: float
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    body_rates: np.ndarray

    @property
    def rotation(self) -> np.ndarray:
        """R (3, 3), body -> NED."""
        return quat_to_rotmat(self.quaternion)


@dataclass
class Measurement:
    """What the autopilot's estimator would report at time t (s), with the scenario's sensor noise.

    position (3,) m NED; velocity (3,) m/s NED; quaternion (4,) body -> NED; body_rates (3,) rad/s FRD
    (gyro); specific_force_body (3,) m/s^2 FRD, the accelerometer R'(v_dot - g e_z), about (0, 0, -g)
    at rest and level; acceleration_ned (3,) m/s^2, the kinematic acceleration v_dot (= R f + g e_z with
    the measured specific force f and the true R, so it carries the accelerometer noise); landed: the
    vehicle rests on the ground.
    """

    t: float
    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    body_rates: np.ndarray
    specific_force_body: np.ndarray
    acceleration_ned: np.ndarray
    landed: bool


def _vec3_floats(v, name: str) -> tuple[float, float, float]:
    if isinstance(v, np.ndarray) and v.shape == (3,) and v.dtype.kind == "f":  # the hot path: every control step
        a0, a1, a2 = v.tolist()
        if math.isfinite(a0) and math.isfinite(a1) and math.isfinite(a2):
            return float(a0), float(a1), float(a2)
    a = np.asarray(v, dtype=float).reshape(-1)
    if a.shape != (3,):
        raise ValueError(f"{name} must have 3 elements, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}")
    return float(a[0]), float(a[1]), float(a[2])


class Vehicle:
    """The simulated multirotor.

    Args:
        scenario: the true plant.
        physics_hz: RK4 step rate, Hz (step 1/physics_hz).
        rate_loop: ``None`` (the scenario's ``rate_controller.mode``), ``"pid"`` or ``"first_order"``.
        seed: random seed for gusts and sensor noise; ``None`` uses the scenario's seed. Gusts,
            measurement noise and the rate loop's gyro noise use independent streams, so calling
            :meth:`measure` more or less often never changes the trajectory.

    The physics steps are the kernel :func:`vehicle_ticks` on one state vector (offsets ``_V_*``): Python on
    lists by default, compiled by numba when :func:`plant_emulator.jit.enable` was called (the same numbers).
    """

    def __init__(self, scenario: Scenario, physics_hz: float = 1000.0, rate_loop: str | None = None,
                 seed: int | None = None) -> None:
        if not (isinstance(physics_hz, int | float) and math.isfinite(physics_hz) and physics_hz > 0):
            raise ValueError(f"physics_hz must be a positive number, got {physics_hz!r}")
        mode = scenario.rate_controller.mode if rate_loop is None else rate_loop
        if mode not in ("pid", "first_order"):
            raise ValueError(f"rate_loop must be None, 'pid' or 'first_order', got {rate_loop!r}")
        self.scenario = scenario
        self.physics_hz = float(physics_hz)
        self.rate_loop = mode
        self.seed = int(scenario.seed if seed is None else seed)
        rc = scenario.rate_controller
        if mode == "pid" and rc.hz > self.physics_hz * (1 + 1e-9):
            self._n_sub = max(1, round(rc.hz / self.physics_hz))
            self._rc_every = 1
        else:
            self._n_sub = 1
            self._rc_every = max(1, round(self.physics_hz / rc.hz))
        self._h = 1.0 / (self.physics_hz * self._n_sub)
        self._body = RigidBody(scenario)
        self._pid = RatePID(rc, scenario.actuator.torque_max_nm, self._h * self._rc_every)
        act = scenario.actuator
        self._tmax = float(act.thrust_max_n)
        self._ground = bool(scenario.ground.enabled)
        self._gz = float(scenario.ground.z)
        self._mean_wind = tuple(float(x) for x in scenario.wind.mean_mps)
        sens = scenario.sensors
        self._noise = bool(sens.enabled)
        gyro_std = tuple(float(x) for x in sens.gyro_std_radps) if self._noise else (0.0, 0.0, 0.0)
        gyro_bias = tuple(float(x) for x in sens.gyro_bias_radps) if self._noise else (0.0, 0.0, 0.0)
        self._gyro_noisy = self._noise and any(x > 0 for x in gyro_std + gyro_bias)
        motor_decay = math.exp(-self._h / act.motor_tau_s) if act.motor_tau_s > 0 else 0.0
        c = [0.0] * _C_SIZE
        c[_C_H], c[_C_RCE] = self._h, float(self._rc_every)
        c[_C_PID], c[_C_FO] = float(mode == "pid"), float(mode == "first_order")
        c[_C_TA], c[_C_MD] = first_order_alpha(self._h, act.torque_tau_s), motor_decay
        c[_C_GRD], c[_C_GZ] = float(self._ground), self._gz
        c[_C_MW:_C_MW + 3] = self._mean_wind
        c[_C_GN] = float(self._gyro_noisy and mode == "pid")
        c[_C_GSD:_C_GSD + 3], c[_C_GB:_C_GB + 3] = gyro_std, gyro_bias
        c[_C_TMX:_C_TMX + 3] = (float(x) for x in act.torque_max_nm)
        c[_C_GUST] = float(scenario.wind.has_gusts)
        self._c = c
        self._x: list[float] | np.ndarray = [0.0] * _V_SIZE
        self._jit = False
        self._args: tuple | None = None
        self.reset()

    # ---------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Back to the scenario's initial state at t = 0 (re-seeding the random streams).

        Args:
            seed: new seed; ``None`` keeps the current one.
        """
        if seed is not None:
            self.seed = int(seed)
        sc = self.scenario
        ini = sc.initial
        ss = np.random.SeedSequence(self.seed)
        g_rng, m_rng, r_rng = (np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(3))
        self._gust = GustProcess(sc.wind, self._h, g_rng)
        self._meas_rng = m_rng
        self._gm_t = None  # last read-out time of the Gauss-Markov position/velocity errors
        self._gm_pos = np.zeros(3)
        self._gm_vel = np.zeros(3)
        self._gyro_n = NormalBlocks(r_rng, 3)
        self._mass_changes = tuple(sc.mass_changes)
        self._mc_t = [float(m[0]) for m in self._mass_changes]  # the steps' times (s) and masses (kg)
        self._mc_m = [float(m[1]) for m in self._mass_changes]
        thrust0 = float(min(ini.thrust_n, self._tmax))
        x = [0.0] * _V_SIZE
        x[0:14] = [*map(float, ini.position), *map(float, ini.velocity), *map(float, ini.quaternion),
                   *map(float, ini.body_rates), thrust0]
        x[_V_LANDED] = float(bool(ini.landed))
        if ini.landed:
            rest_on_ground(x, self._gz)
        x[_V_MASS] = float(sc.mass_kg)
        x[_V_TC] = thrust0
        x[_V_GV:_V_GV + 3] = self._gust.value
        self._x = np.array(x, dtype=float) if self._jit else x
        self._apply_mass_changes(0.0)
        python(rate_pid_reset)(self._x, _V_PID)

    def _sync_mode(self) -> bool:
        """The state and constants as float64 arrays while the kernels are compiled, as lists otherwise."""
        on = jit.enabled()
        if on != self._jit:
            self._x = np.array(self._x, dtype=float) if on else self._x.tolist()
            self._jit, self._args = on, None
        return on

    def _kernel_args(self) -> tuple:
        """The tick kernel's constant arguments in the current mode's representation."""
        if self._args is None:
            conv = (lambda v: np.array(v, dtype=float)) if self._jit else (lambda v: [float(a) for a in v])
            b, g = self._body, self._gust
            self._args = (conv(self._c), conv(b.constants), conv(self._pid.constants), conv(b.zeta_v.const),
                          b.zeta_v.terms_array if self._jit else b.zeta_v.terms_list, conv(b.zeta_w.const),
                          b.zeta_w.terms_array if self._jit else b.zeta_w.terms_list, conv(g.a), conv(g.b),
                          conv(self._mc_t), conv(self._mc_m), conv([0.0] * RK4_SCRATCH))
        return self._args

    def _vals(self, a: int, b: int) -> list[float]:
        """x[a:b] as Python floats."""
        v = self._x[a:b]
        return v.tolist() if self._jit else v

    # Commands ------------------------------------------------------------------------------------
    def command_rates(self, body_rates_sp, thrust_n: float) -> None:
        """Offboard rate setpoint: (3,) rad/s FRD and collective thrust in N (clipped to
        [0, thrust_max_n]); the rate loop computes the torques. Held until the next command."""
        r = _vec3_floats(body_rates_sp, "body_rates_sp")
        x = self._x
        x[_V_TC] = self._clip_thrust(thrust_n)
        x[_V_RSP], x[_V_RSP + 1], x[_V_RSP + 2] = r
        x[_V_MODE] = _RATES

    def command_normalized(self, body_rates_sp, thrust_01: float) -> None:
        """Like :meth:`command_rates` with a normalized thrust 0..1 mapped through PX4's THR_MDL_FAC
        compensation and the rotors' true curve (:func:`~plant_emulator.actuators.normalized_to_thrust_n`)."""
        if not math.isfinite(float(thrust_01)):
            raise ValueError(f"thrust_01 must be finite, got {thrust_01!r}")
        self.command_rates(body_rates_sp, normalized_to_thrust_n(float(thrust_01), self.scenario.actuator))

    def command_torques(self, torque_nm, thrust_n: float) -> None:
        """Direct body torques (3,) N m FRD (saturated to actuator.torque_max_nm) and thrust in N;
        the rate loop is bypassed (the paper's onboard law). Held until the next command."""
        t = _vec3_floats(torque_nm, "torque_nm")
        x = self._x
        x[_V_TC] = self._clip_thrust(thrust_n)
        x[_V_TCMD], x[_V_TCMD + 1], x[_V_TCMD + 2] = t
        x[_V_MODE] = _TORQUES
        python(rate_pid_reset)(x, _V_PID)

    def _clip_thrust(self, thrust_n: float) -> float:
        x = float(thrust_n)
        if not math.isfinite(x):
            raise ValueError(f"thrust must be finite, got {thrust_n!r}")
        return min(max(x, 0.0), self._tmax)

    # Simulation ----------------------------------------------------------------------------------
    def advance(self, duration_s: float) -> None:
        """Integrate for ``max(1, round(duration_s * physics_hz))`` physics steps.

        Raises:
            ValueError: negative or non-finite duration.
            FloatingPointError: the state became non-finite (e.g. absurd commands).
        """
        d = float(duration_s)
        if not (math.isfinite(d) and d >= 0):
            raise ValueError(f"duration_s must be finite and >= 0, got {duration_s!r}")
        n = max(1, round(d * self.physics_hz)) * self._n_sub
        on = self._sync_mode()
        c, rbc, pc, zvc, zvt, zwc, zwt, ga, gb, mct, mcm, w = self._kernel_args()
        x, g, yn = self._x, self._gust, self._gyro_n
        gyro = self._c[_C_GN] != 0.0
        while n > 0:  # in runs that the blocks of normals cover (they are drawn here)
            m = min(n, g.steps_available(), yn.available() if gyro else 1 << 30)
            gn = g.normals
            gn.i, yn.i = vehicle_ticks(m, x, c, rbc, pc, zvc, zvt, zwc, zwt, ga, gb, gn.block(on), gn.i,
                                       yn.block(on), yn.i, mct, mcm, w)
            n -= m
        if not math.isfinite(sum(self._vals(0, 14))):  # NaN and inf propagate
            raise FloatingPointError(f"vehicle state became non-finite at t = {self.t:.4f} s: {self._vals(0, 14)}")

    def _apply_mass_changes(self, t: float) -> None:
        python(mass_steps_due)(t, self._mc_t, self._mc_m, self._x, _V_MASS, _V_MCI)

    # Read-out ------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulation time, s."""
        return float(self._x[_V_K]) * self._h

    @property
    def landed(self) -> bool:
        """True while resting on the ground."""
        return bool(self._x[_V_LANDED])

    @property
    def mass_kg(self) -> float:
        """Current true mass (after mass changes), kg."""
        return float(self._x[_V_MASS])

    @property
    def thrust_n(self) -> float:
        """Actual collective thrust after saturation and motor lag, N (the force is eta times this)."""
        return float(self._x[13])

    @property
    def thrust_cmd_n(self) -> float:
        """Commanded collective thrust after saturation (before the lag), N."""
        return float(self._x[_V_TC])

    @property
    def torque_nm(self) -> np.ndarray:
        """Body torque applied in the last step, (3,) N m FRD."""
        return np.array(self._vals(_V_TQ, _V_TQ + 3), dtype=float)

    @property
    def wind_ned(self) -> np.ndarray:
        """Current wind (mean + gust), (3,) m/s NED."""
        mw, gv = self._mean_wind, self._vals(_V_GV, _V_GV + 3)
        return np.array([mw[0] + gv[0], mw[1] + gv[1], mw[2] + gv[2]])

    @property
    def true_quaternion(self) -> tuple[float, float, float, float]:
        """The true attitude (w, x, y, z), body FRD -> NED, as floats (a cheap read of ``state.quaternion``)."""
        q = self._vals(6, 10)
        return (q[0], q[1], q[2], q[3])

    @property
    def state(self) -> RigidBodyState:
        """True state (copies)."""
        s = self._vals(0, 13)
        return RigidBodyState(t=self.t, position=np.array(s[0:3]), velocity=np.array(s[3:6]),
                              quaternion=np.array(s[6:10]), body_rates=np.array(s[10:13]))

    def _acceleration(self) -> tuple[float, float, float]:
        """v_dot (3 floats) m/s^2 NED at the current state and held inputs (zero while landed)."""
        if self._x[_V_LANDED] != 0.0:
            return 0.0, 0.0, 0.0
        t = self.t
        if self._mass_changes:
            self._apply_mass_changes(t)  # what the next step will use anyway
        c, rbc, _, zvc, zvt, *_, w = self._kernel_args()
        x = self._x
        mw, gv = self._mean_wind, self._vals(_V_GV, _V_GV + 3)
        return rigid_body_accel(rbc, x, 0, t, float(x[_V_MASS]), float(x[_V_TC]), mw[0] + gv[0], mw[1] + gv[1],
                                mw[2] + gv[2], zvc, zvt, w)

    def true_acceleration_ned(self) -> np.ndarray:
        """v_dot (3,) m/s^2 NED at the current state and held inputs (zero while landed)."""
        self._sync_mode()
        return np.array(self._acceleration())

    def _colored(self, attr: str, std: np.ndarray, tau: float, n: np.ndarray) -> np.ndarray:
        """White noise (tau = 0) or a first-order Gauss-Markov error with stationary std ``std``,
        advanced over the simulated time since the last read-out (unchanged at the same instant)."""
        if tau <= 0.0:
            return std * n
        e = getattr(self, attr)
        if self._gm_t is None:
            e = std * n  # start in the stationary distribution
        else:
            dt = self.t - self._gm_t
            if dt > 0.0:
                a = math.exp(-dt / tau)
                e = a * e + math.sqrt(1.0 - a * a) * std * n
        setattr(self, attr, e)
        return e

    def measure(self) -> Measurement:
        """Sensor read-out at the current time, with the scenario's seeded noise (exact when
        sensors.enabled is false)."""
        self._sync_mode()
        s = self._vals(0, 13)
        a0, a1, a2 = self._acceleration()
        qw, qx, qy, qz = s[6:10]
        g = self.scenario.gravity
        # f = R' (v_dot - g e_z), R of the normalised q (body FRD -> NED)
        n = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        w, x, y, z = qw / n, qx / n, qy / n, qz / n
        d2 = a2 - g
        f_body = np.array([
            (1 - 2 * (y * y + z * z)) * a0 + 2 * (x * y + w * z) * a1 + 2 * (x * z - w * y) * d2,
            2 * (x * y - w * z) * a0 + (1 - 2 * (x * x + z * z)) * a1 + 2 * (y * z + w * x) * d2,
            2 * (x * z + w * y) * a0 + 2 * (y * z - w * x) * a1 + (1 - 2 * (x * x + y * y)) * d2,
        ])
        pos, vel, q, rates = np.array(s[0:3]), np.array(s[3:6]), np.array(s[6:10]), np.array(s[10:13])
        acc = np.array((a0, a1, a2))
        if self._noise:
            sens = self.scenario.sensors
            nn = self._meas_rng.standard_normal(15)
            pos = pos + self._colored("_gm_pos", sens.position_std_m, sens.position_tau_s, nn[0:3])
            vel = vel + self._colored("_gm_vel", sens.velocity_std_mps, sens.velocity_tau_s, nn[3:6])
            self._gm_t = self.t
            dq = quat_from_rotvec(sens.attitude_std_rad * nn[6:9])
            qm = quat_multiply(q, dq)
            qm = qm / np.linalg.norm(qm)
            r = quat_to_rotmat(q)
            q = qm if qm[0] >= 0 else -qm
            rates = rates + sens.gyro_bias_radps + sens.gyro_std_radps * nn[9:12]
            f_body = f_body + sens.accel_bias_mps2 + sens.accel_std_mps2 * nn[12:15]
            acc = r @ f_body + np.array([0.0, 0.0, g])
        return Measurement(t=self.t, position=pos, velocity=vel, quaternion=q, body_rates=rates,
                           specific_force_body=f_body, acceleration_ned=acc, landed=self.landed)


# The tick kernel's state x (floats; flags 0.0 / 1.0) and constants c: offsets.
_V_TQ, _V_TGT, _V_PID = 14, 17, 20  # after the rigid body's 14: applied torque, its target (N m), RatePID's state
_V_LANDED, _V_K, _V_MASS, _V_MCI = 31, 32, 33, 34  # resting on the ground, steps so far, mass kg, next mass change
_V_RSP, _V_TC, _V_TCMD, _V_MODE, _V_GV = 35, 38, 39, 42, 43  # rate set point, thrust command N (saturated), torque
#   command N m, command mode (rates / torques), gust (3) m/s NED
_V_SIZE = 46
_C_H, _C_RCE, _C_PID, _C_FO, _C_TA, _C_MD, _C_GRD, _C_GZ = 0, 1, 2, 3, 4, 5, 6, 7  # step s, rate-loop decimation,
#   PID / first-order rate loop, torque-lag gain, motor-lag decay, ground contact, ground z
_C_MW, _C_GN, _C_GSD, _C_GB, _C_TMX, _C_GUST = 8, 11, 12, 15, 18, 21  # mean wind (3), gyro noise on, its std and
#   bias (3 each), torque limit (3), gusts on
_C_SIZE = 22
assert _V_PID + PID_STATE_SIZE == _V_LANDED


@kernel
def vehicle_ticks(n, x, c, rbc, pc, zvc, zvt, zwc, zwt, ga, gb, gbuf, gi, ybuf, yi, mct, mcm, w):
    """n physics steps of the generic vehicle (Vehicle's state x, constants c; the rigid body's rbc, the rate
    PID's pc; zeta_v and zeta_omega as SineSum const/terms; the gusts' a, b and normals gbuf from gi; the gyro
    noise's normals ybuf from yi; the mass steps at times mct to masses mcm; w: RK4 scratch). Per step: the mass
    steps due, the torque (the rate PID every c[_C_RCE] steps on the noisy gyro, the first-order loop's none,
    or the direct torque command, saturated), the torque lag, the resting / lift-off logic, the RK4 step
    (dynamics.rigid_body_rk4), ground contact, and the gust. Returns the next (gi, yi)."""
    h = c[_C_H]
    rce = int(c[_C_RCE])
    for _ in range(n):
        k = x[_V_K]
        t = k * h
        mass_steps_due(t, mct, mcm, x, _V_MASS, _V_MCI)
        landed = x[_V_LANDED] != 0.0
        rates = x[_V_MODE] == 0.0
        # Torques: rate loop (offboard) or direct (onboard law); saturation, then optional lag.
        if rates:
            if c[_C_PID] != 0.0:
                if int(k) % rce == 0:
                    if landed:
                        rate_pid_reset_integral(x, _V_PID)
                    if c[_C_GN] != 0.0:
                        g0 = x[10] + c[_C_GB] + c[_C_GSD] * ybuf[yi]
                        g1 = x[11] + c[_C_GB + 1] + c[_C_GSD + 1] * ybuf[yi + 1]
                        g2 = x[12] + c[_C_GB + 2] + c[_C_GSD + 2] * ybuf[yi + 2]
                        yi += 3
                    else:
                        g0, g1, g2 = x[10], x[11], x[12]
                    t0, t1, t2 = rate_pid_update(pc, x, _V_PID, x[_V_RSP], x[_V_RSP + 1], x[_V_RSP + 2], g0, g1, g2,
                                                 not landed)
                    x[_V_TGT], x[_V_TGT + 1], x[_V_TGT + 2] = t0, t1, t2
            else:
                x[_V_TGT] = x[_V_TGT + 1] = x[_V_TGT + 2] = 0.0
        else:
            for i in range(3):
                tm = c[_C_TMX + i]
                x[_V_TGT + i] = min(max(x[_V_TCMD + i], -tm), tm)
        a = c[_C_TA]
        if a >= 1.0:
            x[_V_TQ], x[_V_TQ + 1], x[_V_TQ + 2] = x[_V_TGT], x[_V_TGT + 1], x[_V_TGT + 2]
        else:
            for i in range(3):
                x[_V_TQ + i] += a * (x[_V_TGT + i] - x[_V_TQ + i])
        mass, tc = x[_V_MASS], x[_V_TC]
        wx, wy, wz = c[_C_MW] + x[_V_GV], c[_C_MW + 1] + x[_V_GV + 1], c[_C_MW + 2] + x[_V_GV + 2]
        step = True
        if landed:
            # Resting: lift off only when the net vertical force points up (NED z down: v_dot_z < 0).
            if c[_C_MD] == 0.0:
                x[13] = tc
            if rigid_body_accel(rbc, x, 0, t, mass, tc, wx, wy, wz, zvc, zvt, w)[2] < 0.0:
                x[_V_LANDED] = 0.0
            else:
                x[13] = tc + (x[13] - tc) * c[_C_MD]
                step = False
        if step:
            rigid_body_rk4(rbc, x, 0, t, h, mass, tc, x[_V_TQ], x[_V_TQ + 1], x[_V_TQ + 2], wx, wy, wz,
                           rates and c[_C_FO] != 0.0, x[_V_RSP], x[_V_RSP + 1], x[_V_RSP + 2], zvc, zvt, zwc, zwt, w)
            if c[_C_GRD] != 0.0 and x[2] >= c[_C_GZ]:
                # Contact: never below the ground; a downward (or no) vertical speed stops.
                x[2] = c[_C_GZ]
                if x[5] > 0.0:
                    x[5] = 0.0
                if rigid_body_accel(rbc, x, 0, t + h, mass, tc, wx, wy, wz, zvc, zvt, w)[2] >= 0.0:
                    ground_rest(x, c[_C_GZ])
                    x[_V_LANDED] = 1.0
                    rate_pid_reset_integral(x, _V_PID)
        x[_V_K] = k + 1.0
        if c[_C_GUST] != 0.0:
            gust_step(ga, gb, x, _V_GV, gbuf, gi)
            gi += 3
    return gi, yi


def make_vehicle(scenario: Scenario, physics_hz: float = 1000.0, rate_loop: str | None = None,
                 seed: int | None = None):
    """The simulated vehicle a scenario asks for: :class:`Vehicle` (the paper's plant with a generic
    rate loop), or PX4 SITL's SIH twin (:class:`plant_emulator.simulator_sih.SihVehicle`) when the
    scenario's ``model`` is ``px4_sih``. Both have the same interface."""
    if getattr(scenario, "model", "generic") == "px4_sih":
        from .simulator_sih import SihVehicle

        return SihVehicle(scenario, seed=seed)
    return Vehicle(scenario, physics_hz=physics_hz, rate_loop=rate_loop, seed=seed)
