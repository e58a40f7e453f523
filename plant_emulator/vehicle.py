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

from .actuators import RatePID, first_order_alpha, normalized_to_thrust_n
from .dynamics import GustProcess, RigidBody, quat_from_rotvec, quat_multiply, quat_to_rotmat, rest_on_ground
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
        self._body.first_order_rates = mode == "first_order"
        self._pid = RatePID(rc, scenario.actuator.torque_max_nm, self._h * self._rc_every)
        act = scenario.actuator
        self._tmax = float(act.thrust_max_n)
        self._torque_max = tuple(float(x) for x in act.torque_max_nm)
        self._torque_alpha = first_order_alpha(self._h, act.torque_tau_s)
        self._motor_decay = math.exp(-self._h / act.motor_tau_s) if act.motor_tau_s > 0 else 0.0
        self._ground = bool(scenario.ground.enabled)
        self._gz = float(scenario.ground.z)
        self._mean_wind = tuple(float(x) for x in scenario.wind.mean_mps)
        sens = scenario.sensors
        self._noise = bool(sens.enabled)
        self._gyro_std = tuple(float(x) for x in sens.gyro_std_radps) if self._noise else (0.0, 0.0, 0.0)
        self._gyro_bias = tuple(float(x) for x in sens.gyro_bias_radps) if self._noise else (0.0, 0.0, 0.0)
        self._gyro_noisy = self._noise and any(x > 0 for x in self._gyro_std + self._gyro_bias)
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
        self._loop_rng = r_rng
        self._loop_buf: list[float] = []
        self._loop_i = 0
        self._k = 0
        self._t = 0.0
        s = [*map(float, ini.position), *map(float, ini.velocity), *map(float, ini.quaternion),
             *map(float, ini.body_rates), float(min(ini.thrust_n, self._tmax))]
        self._s = s
        self._landed = bool(ini.landed)
        if self._landed:
            rest_on_ground(s, self._gz)
        self._mass_changes = list(sc.mass_changes)
        self._body.mass = float(sc.mass_kg)
        self._apply_mass_changes(0.0)
        self._pid.reset()
        self._cmd_mode = _RATES
        self._rate_sp = (0.0, 0.0, 0.0)
        self._thrust_cmd = float(min(ini.thrust_n, self._tmax))
        self._torque_cmd = (0.0, 0.0, 0.0)
        self._torque = [0.0, 0.0, 0.0]  # applied (after saturation and lag)
        self._torque_target = (0.0, 0.0, 0.0)

    # Commands ------------------------------------------------------------------------------------
    def command_rates(self, body_rates_sp, thrust_n: float) -> None:
        """Offboard rate setpoint: (3,) rad/s FRD and collective thrust in N (clipped to
        [0, thrust_max_n]); the rate loop computes the torques. Held until the next command."""
        self._rate_sp = _vec3_floats(body_rates_sp, "body_rates_sp")
        self._thrust_cmd = self._clip_thrust(thrust_n)
        self._cmd_mode = _RATES

    def command_normalized(self, body_rates_sp, thrust_01: float) -> None:
        """Like :meth:`command_rates` with a normalized thrust 0..1 mapped through PX4's THR_MDL_FAC
        compensation and the rotors' true curve (:func:`~plant_emulator.actuators.normalized_to_thrust_n`)."""
        if not math.isfinite(float(thrust_01)):
            raise ValueError(f"thrust_01 must be finite, got {thrust_01!r}")
        self._rate_sp = _vec3_floats(body_rates_sp, "body_rates_sp")
        self._thrust_cmd = self._clip_thrust(normalized_to_thrust_n(float(thrust_01), self.scenario.actuator))
        self._cmd_mode = _RATES

    def command_torques(self, torque_nm, thrust_n: float) -> None:
        """Direct body torques (3,) N m FRD (saturated to actuator.torque_max_nm) and thrust in N;
        the rate loop is bypassed (the paper's onboard law). Held until the next command."""
        self._torque_cmd = _vec3_floats(torque_nm, "torque_nm")
        self._thrust_cmd = self._clip_thrust(thrust_n)
        self._cmd_mode = _TORQUES
        self._pid.reset()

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
        step = self._step
        for _ in range(n):
            step()
        if not all(math.isfinite(x) for x in self._s):
            raise FloatingPointError(f"vehicle state became non-finite at t = {self.t:.4f} s: {self._s}")

    def _apply_mass_changes(self, t: float) -> None:
        mc = self._mass_changes
        while mc and t >= mc[0][0] - 1e-9:
            self._body.mass = float(mc.pop(0)[1])

    def _gyro(self, s: list[float]) -> tuple[float, float, float]:
        if not self._gyro_noisy:
            return s[10], s[11], s[12]
        i = self._loop_i
        if i + 3 > len(self._loop_buf):
            self._loop_buf = self._loop_rng.standard_normal(3 * 4096).tolist()
            i = 0
        b = self._loop_buf
        self._loop_i = i + 3
        sd, bias = self._gyro_std, self._gyro_bias
        return (s[10] + bias[0] + sd[0] * b[i], s[11] + bias[1] + sd[1] * b[i + 1],
                s[12] + bias[2] + sd[2] * b[i + 2])

    def _step(self) -> None:
        body = self._body
        h = self._h
        k = self._k
        t = k * h
        s = self._s
        if self._mass_changes:
            self._apply_mass_changes(t)
        # Torques: rate loop (offboard) or direct (onboard law); saturation, then optional lag.
        if self._cmd_mode == _RATES:
            if self.rate_loop == "pid":
                if k % self._rc_every == 0:
                    if self._landed:
                        self._pid.reset_integral()
                    self._torque_target = self._pid.update(self._rate_sp, self._gyro(s),
                                                           integrate=not self._landed)
            else:
                self._torque_target = (0.0, 0.0, 0.0)
        else:
            tm = self._torque_max
            c = self._torque_cmd
            self._torque_target = tuple(min(max(c[i], -tm[i]), tm[i]) for i in range(3))
        tq = self._torque
        tgt = self._torque_target
        a = self._torque_alpha
        if a >= 1.0:
            tq[0], tq[1], tq[2] = tgt
        else:
            tq[0] += a * (tgt[0] - tq[0])
            tq[1] += a * (tgt[1] - tq[1])
            tq[2] += a * (tgt[2] - tq[2])
        body.torque = tq
        body.thrust_cmd = self._thrust_cmd
        body.first_order_rates = self.rate_loop == "first_order" and self._cmd_mode == _RATES
        body.rate_sp = self._rate_sp
        mw = self._mean_wind
        gv = self._gust.value
        body.wind = [mw[0] + gv[0], mw[1] + gv[1], mw[2] + gv[2]]

        if self._landed:
            # Resting: lift off only when the net vertical force points up (NED z down: v_dot_z < 0).
            if self._motor_decay == 0.0:
                s[13] = self._thrust_cmd
            if body.acceleration(t, s)[2] < 0.0:
                self._landed = False
            else:
                s[13] = self._thrust_cmd + (s[13] - self._thrust_cmd) * self._motor_decay
                self._k = k + 1
                self._gust.step()
                return

        s = body.step(t, s, h)
        if self._ground and s[2] >= self._gz:
            # Contact: never below the ground; a downward (or no) vertical speed stops.
            s[2] = self._gz
            if s[5] > 0.0:
                s[5] = 0.0
            if body.acceleration(t + h, s)[2] >= 0.0:
                rest_on_ground(s, self._gz)
                self._landed = True
                self._pid.reset_integral()
        self._s = s
        self._k = k + 1
        self._gust.step()

    # Read-out ------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulation time, s."""
        return self._k * self._h

    @property
    def landed(self) -> bool:
        """True while resting on the ground."""
        return self._landed

    @property
    def mass_kg(self) -> float:
        """Current true mass (after mass changes), kg."""
        return self._body.mass

    @property
    def thrust_n(self) -> float:
        """Actual collective thrust after saturation and motor lag, N (the force is eta times this)."""
        return self._s[13]

    @property
    def thrust_cmd_n(self) -> float:
        """Commanded collective thrust after saturation (before the lag), N."""
        return self._thrust_cmd

    @property
    def torque_nm(self) -> np.ndarray:
        """Body torque applied in the last step, (3,) N m FRD."""
        return np.array(self._torque, dtype=float)

    @property
    def wind_ned(self) -> np.ndarray:
        """Current wind (mean + gust), (3,) m/s NED."""
        mw, gv = self._mean_wind, self._gust.value
        return np.array([mw[0] + gv[0], mw[1] + gv[1], mw[2] + gv[2]])

    @property
    def true_quaternion(self) -> tuple[float, float, float, float]:
        """The true attitude (w, x, y, z), body FRD -> NED, as floats (a cheap read of ``state.quaternion``)."""
        s = self._s
        return (s[6], s[7], s[8], s[9])

    @property
    def state(self) -> RigidBodyState:
        """True state (copies)."""
        s = self._s
        return RigidBodyState(t=self.t, position=np.array(s[0:3]), velocity=np.array(s[3:6]),
                              quaternion=np.array(s[6:10]), body_rates=np.array(s[10:13]))

    def true_acceleration_ned(self) -> np.ndarray:
        """v_dot (3,) m/s^2 NED at the current state and held inputs (zero while landed)."""
        if self._landed:
            return np.zeros(3)
        t = self.t
        if self._mass_changes:
            self._apply_mass_changes(t)  # what the next step will use anyway
        body = self._body
        body.thrust_cmd = self._thrust_cmd
        mw, gv = self._mean_wind, self._gust.value
        body.wind = [mw[0] + gv[0], mw[1] + gv[1], mw[2] + gv[2]]
        return np.array(body.acceleration(t, self._s))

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
        s = self._s
        pos = np.array(s[0:3])
        vel = np.array(s[3:6])
        q = np.array(s[6:10])
        rates = np.array(s[10:13])
        acc = self.true_acceleration_ned()
        r = quat_to_rotmat(q)
        g = self.scenario.gravity
        f_body = r.T @ (acc - np.array([0.0, 0.0, g]))
        if self._noise:
            sens = self.scenario.sensors
            n = self._meas_rng.standard_normal(15)
            pos = pos + self._colored("_gm_pos", sens.position_std_m, sens.position_tau_s, n[0:3])
            vel = vel + self._colored("_gm_vel", sens.velocity_std_mps, sens.velocity_tau_s, n[3:6])
            self._gm_t = self.t
            dq = quat_from_rotvec(sens.attitude_std_rad * n[6:9])
            qm = quat_multiply(q, dq)
            qm = qm / np.linalg.norm(qm)
            q = qm if qm[0] >= 0 else -qm
            rates = rates + sens.gyro_bias_radps + sens.gyro_std_radps * n[9:12]
            f_body = f_body + sens.accel_bias_mps2 + sens.accel_std_mps2 * n[12:15]
            acc = r @ f_body + np.array([0.0, 0.0, g])
        return Measurement(t=self.t, position=pos, velocity=vel, quaternion=q, body_rates=rates,
                           specific_force_body=f_body, acceleration_ned=acc, landed=self._landed)


def make_vehicle(scenario: Scenario, physics_hz: float = 1000.0, rate_loop: str | None = None,
                 seed: int | None = None):
    """The simulated vehicle a scenario asks for: :class:`Vehicle` (the paper's plant with a generic
    rate loop), or PX4 SITL's SIH twin (:class:`plant_emulator.simulator_sih.SihVehicle`) when the
    scenario's ``model`` is ``px4_sih``. Both have the same interface."""
    if getattr(scenario, "model", "generic") == "px4_sih":
        from .simulator_sih import SihVehicle

        return SihVehicle(scenario, seed=seed)
    return Vehicle(scenario, physics_hz=physics_hz, rate_loop=rate_loop, seed=seed)
