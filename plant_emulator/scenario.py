"""The true plant of a simulation run, as validated data ("the truth" the controller must not know).

A scenario is a YAML file (presets live in ``plant_emulator/scenarios/NAME.yaml``) describing the
airframe, the actuators, PX4's rate loop, the disturbances, wind, ground, sensors and initial state.
Every field is checked on load; a bad or unknown key raises :class:`ScenarioError` naming the field
path (``actuator.thrust_max_n``), the value found and what was expected.

Conventions: NED world, FRD body, SI units, quaternions (w, x, y, z) rotating body vectors into NED.
The model is the paper's (1)-(5) with thrust vector ``-T R e_z`` (see docs/paper-readings.md):

    v_dot = -diag(drag)(v - w)/m + g e_z + (eta/m)(-T R e_z) + zeta_v(t)     (2)
    w_dot = J^-1 (J w x w) + J^-1 E tau + zeta_omega(t)                      (5)

so the true gains are ``kappa_v = eta/m`` and ``kappa_omega = J^-1 E``.

This module imports nothing from the rest of the package (and never anything from ``offboard``).
"""

from __future__ import annotations

import copy
import difflib
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

__all__ = [
    "ActuatorParams",
    "Disturbance",
    "EstimatorParams",
    "GroundParams",
    "InitialState",
    "RateControllerParams",
    "Scenario",
    "ScenarioError",
    "SensorParams",
    "Sine",
    "WindParams",
    "list_scenarios",
    "load_scenario",
    "scenario_from_dict",
    "PRESET_DIR",
]

PRESET_DIR = Path(__file__).resolve().parent / "scenarios"
_MISSING = object()


class ScenarioError(ValueError):
    """A scenario field is missing, malformed, out of range or unknown.

    Attributes:
        field: dotted path of the offending field, e.g. ``"actuator.thrust_max_n"``.
        value: the value found (``None`` when missing).
        expected: what would have been accepted.
    """

    def __init__(self, field: str, value: Any, expected: str, source: str | None = None) -> None:
        self.field = field
        self.value = value
        self.expected = expected
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field}: got {value!r}, expected {expected}")


# --------------------------------------------------------------------------------------------------
# Data classes (all frozen; arrays are made read-only)
# --------------------------------------------------------------------------------------------------


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Sine:
    """One term ``amplitude * sin(omega * t + phase)`` on ``axis`` (0, 1, 2) of a disturbance."""

    axis: int
    amplitude: float
    omega: float  # rad/s
    phase: float = 0.0  # rad


@dataclass(frozen=True, eq=False)
class Disturbance:
    """A time-varying disturbance ``constant + sum_k A_k sin(omega_k t + phase_k) e_{axis_k}``.

    constant: (3,) in the signal's unit (m/s^2 for zeta_v, rad/s^2 for zeta_omega).
    sines: the sinusoidal terms.
    """

    constant: np.ndarray
    sines: tuple[Sine, ...] = ()

    def __call__(self, t: float) -> np.ndarray:
        """Value at time t (s), (3,)."""
        out = np.array(self.constant, dtype=float)
        for s in self.sines:
            out[s.axis] += s.amplitude * math.sin(s.omega * t + s.phase)
        return out

    @property
    def is_zero(self) -> bool:
        return not self.sines and not np.any(self.constant)


@dataclass(frozen=True, eq=False)
class WindParams:
    """Wind ``w(t) = mean + gust(t)`` (NED, m/s) entering the drag term of (2).

    mean_mps: (3,) constant mean wind, NED.
    gust_sigma_mps: (3,) standard deviation of the gust of each axis (0: no gusts).
    gust_time_constant_s: (3,) correlation time of the first-order Gauss-Markov gust filter
        ``g[k+1] = a g[k] + sigma sqrt(1 - a^2) n[k]``, ``a = exp(-h/tau)`` (Dryden-like, tau = L/V).
    """

    mean_mps: np.ndarray
    gust_sigma_mps: np.ndarray
    gust_time_constant_s: np.ndarray

    @property
    def has_gusts(self) -> bool:
        return bool(np.any(self.gust_sigma_mps > 0))


@dataclass(frozen=True, eq=False)
class ActuatorParams:
    """Rotors and mixer as seen from the collective thrust and the body torques.

    thrust_max_n: collective thrust at full throttle (N); commanded thrust saturates to [0, this].
    thr_mdl_fac: PX4's THR_MDL_FAC f_px4, used to turn a normalized thrust r into a motor command u
        by solving ``r = f_px4 u^2 + (1 - f_px4) u``.
    motor_curve_fac: the rotors' true curve f_true: thrust = thrust_max_n (f_true u^2 + (1 - f_true) u).
    motor_tau_s: first-order motor (thrust) time constant, s (0: instantaneous).
    torque_max_nm: (3,) per-axis torque saturation, N m.
    torque_tau_s: first-order time constant of the torques, s (0: instantaneous).
    """

    thrust_max_n: float
    thr_mdl_fac: float
    motor_curve_fac: float
    motor_tau_s: float
    torque_max_nm: np.ndarray
    torque_tau_s: float


@dataclass(frozen=True, eq=False)
class RateControllerParams:
    """PX4's body-rate loop (used in offboard rate mode).

    mode: ``"pid"`` (PX4-like angular-acceleration PID) or ``"first_order"`` (ideal: w tracks the
        setpoint with time constant tau_s, w_dot = (w_sp - w)/tau_s, ignoring (5)'s dynamics).
    hz: loop rate, Hz.
    p (1/s), i (1/s^2), d (s), ff (1/s): (3,) gains of alpha = P e + I int(e) - D dw/dt + FF w_sp.
    i_limit: (3,) clamp of the integral term, rad/s^2 (anti-windup).
    d_cutoff_hz: low-pass cutoff of the rate derivative (PX4 IMU_DGYRO_CUTOFF), Hz; 0: unfiltered.
    inertia: (3, 3) the inertia the loop believes (tau = J_ctrl alpha + w x J_ctrl w), kg m^2.
    tau_s: time constant of the ``first_order`` mode, s.
    """

    mode: str
    hz: float
    p: np.ndarray
    i: np.ndarray
    d: np.ndarray
    ff: np.ndarray
    i_limit: np.ndarray
    d_cutoff_hz: float
    inertia: np.ndarray
    tau_s: float


@dataclass(frozen=True, eq=False)
class SensorParams:
    """Gaussian measurement noise (1-sigma, per axis) and constant biases.

    enabled: False -> measurements equal the truth (stds and biases ignored).
    position_std_m, velocity_std_mps, attitude_std_rad (small rotation vector), gyro_std_radps,
    accel_std_mps2: (3,) each. gyro_bias_radps, accel_bias_mps2: (3,) constant biases (body FRD).
    position_tau_s, velocity_tau_s: correlation times of the position and velocity errors. 0 makes them
    white (a new draw per read-out); > 0 makes them first-order Gauss-Markov processes in simulated time
    with the given std, as the output of an estimator such as PX4's EKF2, whose errors drift slowly rather
    than jump from sample to sample.
    The rate loop sees the same gyro noise and bias.
    tilt_error_std_rad (3,), tilt_error_tau_s, velocity_error_tau_s, position_error_tau_s: the SIH twin's
    model of EKF2's attitude error and what it does (``model: px4_sih`` only; std 0 = off). The reported
    attitude is off by a Gauss-Markov rotation (body frame, roll/pitch/yaw std and correlation time); the
    estimator integrates the accelerometer with that attitude, so its velocity takes the error
    ``dv' = R (dtheta x f) - dv / velocity_error_tau_s`` (GPS pulls it back) and its position
    ``dp' = dv - dp / position_error_tau_s``. Meanwhile the vehicle, flown on the wrong attitude, really
    drifts. These errors come on top of the position/velocity Gauss-Markov errors above.
    integrate_velocity_error (SIH twin only): the Gauss-Markov velocity error also integrates into the
    position, ``p_e' = v_e - p_e / position_error_tau_s``, as in one filter whose position and velocity
    agree at high frequency (EKF2), rather than as two independent errors; ``position_std_m`` then adds an
    independent part on top.
    """

    enabled: bool
    position_std_m: np.ndarray
    velocity_std_mps: np.ndarray
    attitude_std_rad: np.ndarray
    gyro_std_radps: np.ndarray
    accel_std_mps2: np.ndarray
    gyro_bias_radps: np.ndarray
    accel_bias_mps2: np.ndarray
    position_tau_s: float = 0.0
    velocity_tau_s: float = 0.0
    tilt_error_std_rad: np.ndarray = field(default_factory=lambda: _ro(np.zeros(3)))
    tilt_error_tau_s: float = 1.0
    velocity_error_tau_s: float = 1.0
    position_error_tau_s: float = 1.0
    integrate_velocity_error: bool = False


@dataclass(frozen=True, eq=False)
class InitialState:
    """State at t = 0. position (m), velocity (m/s) NED; quaternion (w, x, y, z); body_rates rad/s;
    landed: resting on the ground; thrust_n: initial actual (and commanded) thrust, N."""

    position: np.ndarray
    velocity: np.ndarray
    quaternion: np.ndarray
    body_rates: np.ndarray
    landed: bool
    thrust_n: float


@dataclass(frozen=True)
class GroundParams:
    """Flat ground at NED z = ``z`` (m). Below ground means position z > ground z (NED z is down)."""

    enabled: bool
    z: float


@dataclass(frozen=True)
class EstimatorParams:
    """Timing of PX4 EKF2's outputs (``plant_emulator.estimator``), not the vehicle's truth.

    startup_s: EKF2's start-up, s: no attitude / position telemetry and no arming before it (PX4 v1.15
        SITL SIH: 35-38 s). attitude_startup_s: an earlier attitude start, s (None: startup_s).
    imu_hz: IMU_INTEG_RATE, Hz (vehicle_attitude's rate). position_every_n_imu: the filter update
        (vehicle_local_position) every n IMU samples (None: from EKF2_PREDICT_US, 2 at 250 Hz).
    """

    startup_s: float = 1.0
    attitude_startup_s: float | None = None
    imu_hz: float = 250.0
    position_every_n_imu: int | None = None


@dataclass(frozen=True, eq=False)
class Scenario:
    """The true plant, validated. See the module docstring for the model and the YAML presets.

    mass_kg: initial mass m, kg. inertia: (3, 3) J, kg m^2. gravity: g, m/s^2.
    drag_n_per_mps: (3,) linear drag force coefficients, force = -diag(drag)(v - wind), N/(m/s).
    thrust_efficiency: eta, force = eta * thrust along -R e_z.
    torque_effectiveness: (3, 3) E, body torque acting = E tau.
    zeta_v (m/s^2), zeta_omega (rad/s^2): the disturbances of (2) and (5).
    mass_changes: ((t_s, mass_kg), ...) sorted by time: the mass steps at t_s (payload pick-up/drop).
    """

    name: str
    description: str
    seed: int
    mass_kg: float
    inertia: np.ndarray
    gravity: float
    drag_n_per_mps: np.ndarray
    thrust_efficiency: float
    torque_effectiveness: np.ndarray
    zeta_v: Disturbance
    zeta_omega: Disturbance
    wind: WindParams
    mass_changes: tuple[tuple[float, float], ...]
    actuator: ActuatorParams
    rate_controller: RateControllerParams
    sensors: SensorParams
    initial: InitialState
    ground: GroundParams
    source: str | None = None
    model: str = "generic"
    px4_params: Mapping[str, float] = field(default_factory=dict)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)

    @property
    def kappa_v(self) -> float:
        """True thrust gain eta/m of (2), 1/kg (initial mass)."""
        return self.thrust_efficiency / self.mass_kg

    @property
    def kappa_omega(self) -> np.ndarray:
        """True torque gain J^-1 E of (5), (3, 3), 1/(kg m^2)."""
        return np.linalg.solve(self.inertia, self.torque_effectiveness)

    @property
    def hover_thrust_n(self) -> float:
        """Commanded thrust (N) that balances gravity at the initial mass: g / kappa_v."""
        return self.gravity / self.kappa_v

    def hover_thrust_at(self, mass_kg: float) -> float:
        """Hover thrust (N) at another mass."""
        return self.gravity * mass_kg / self.thrust_efficiency

    def mass_at(self, t: float) -> float:
        """The true mass (kg) at time t (s), after the mass changes up to t."""
        m = self.mass_kg
        for ts, mk in self.mass_changes:
            if t >= ts:
                m = mk
        return m


# --------------------------------------------------------------------------------------------------
# Field reader with path-named errors
# --------------------------------------------------------------------------------------------------


def _fmt_num(x: float) -> str:
    return f"{x:g}"


class _Fields:
    """Reads typed fields from one YAML mapping, tracking which keys were used."""

    def __init__(self, data: Any, path: str, source: str | None) -> None:
        self.path = path
        self.source = source
        if data is None:
            data = {}
        if not isinstance(data, Mapping):
            raise ScenarioError(path or "<root>", data, "a mapping of keys to values", source)
        for k in data:
            if not isinstance(k, str):
                raise ScenarioError(self.p(str(k)), k, "string keys", source)
        self.data: dict[str, Any] = dict(data)
        self.used: set[str] = set()

    def p(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def err(self, key: str, value: Any, expected: str) -> ScenarioError:
        return ScenarioError(self.p(key), value, expected, self.source)

    def has(self, key: str) -> bool:
        return key in self.data and self.data[key] is not None

    def raw(self, key: str, default: Any = _MISSING) -> Any:
        self.used.add(key)
        if key not in self.data or self.data[key] is None:
            if default is _MISSING:
                raise self.err(key, None, "a value (this field is required)")
            return default
        return self.data[key]

    def sub(self, key: str) -> _Fields:
        return _Fields(self.raw(key, {}), self.p(key), self.source)

    @staticmethod
    def _is_num(v: Any) -> bool:
        return isinstance(v, int | float) and not isinstance(v, bool)

    def _check_range(self, key: str, shown: Any, x: float, lo: float | None, hi: float | None,
                     lo_open: bool, what: str) -> None:
        ok = math.isfinite(x)
        if ok and lo is not None:
            ok = x > lo if lo_open else x >= lo
        if ok and hi is not None:
            ok = x <= hi
        if not ok:
            rng = []
            if lo is not None:
                rng.append(f"{'>' if lo_open else '>='} {_fmt_num(lo)}")
            if hi is not None:
                rng.append(f"<= {_fmt_num(hi)}")
            raise self.err(key, shown, f"{what}{' ' + ' and '.join(rng) if rng else ' (finite)'}")

    def num(self, key: str, default: Any = _MISSING, *, lo: float | None = None, hi: float | None = None,
            lo_open: bool = False) -> float:
        v = self.raw(key, default)
        if not self._is_num(v):
            raise self.err(key, v, "a number")
        x = float(v)
        self._check_range(key, v, x, lo, hi, lo_open, "a number")
        return x

    def integer(self, key: str, default: Any = _MISSING, *, lo: int | None = None) -> int:
        v = self.raw(key, default)
        if not isinstance(v, int) or isinstance(v, bool) or (lo is not None and v < lo):
            raise self.err(key, v, "an integer" + (f" >= {lo}" if lo is not None else ""))
        return int(v)

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.err(key, v, "true or false")
        return v

    def text(self, key: str, default: Any = _MISSING, choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str) or (choices is not None and v not in choices):
            raise self.err(key, v, "one of " + ", ".join(repr(c) for c in choices) if choices else "a string")
        return v

    def vec(self, key: str, default: Any = _MISSING, *, n: int = 3, scalar_ok: bool = True,
            lo: float | None = None, hi: float | None = None, lo_open: bool = False) -> np.ndarray:
        """A length-n vector; a scalar is broadcast when scalar_ok."""
        v = self.raw(key, default)
        if scalar_ok and self._is_num(v):
            vals = [float(v)] * n
        elif isinstance(v, list | tuple | np.ndarray) and len(v) == n and all(self._is_num(e) for e in v):
            vals = [float(e) for e in v]
        else:
            exp = f"a list of {n} numbers" + (" or a number" if scalar_ok else "")
            raise self.err(key, v, exp)
        for x in vals:
            self._check_range(key, v, x, lo, hi, lo_open, f"{n} numbers, each")
        return np.array(vals)

    def mat3(self, key: str, default: Any = _MISSING) -> np.ndarray:
        """A 3x3 matrix: a number (times I), 3 numbers (diagonal), 3x3 nested list, or
        ``{scale: s, matrix: <any of those>}``."""
        v = self.raw(key, default)
        scale = 1.0
        if isinstance(v, Mapping):
            sub = _Fields(v, self.p(key), self.source)
            scale = sub.num("scale", 1.0)
            m = sub.mat3("matrix")
            sub.finish()
            return scale * m
        if self._is_num(v):
            m = float(v) * np.eye(3)
        elif isinstance(v, list | tuple) and len(v) == 3 and all(self._is_num(e) for e in v):
            m = np.diag([float(e) for e in v])
        elif (isinstance(v, list | tuple) and len(v) == 3
              and all(isinstance(r, list | tuple) and len(r) == 3 and all(self._is_num(e) for e in r)
                      for r in v)):
            m = np.array(v, dtype=float)
        else:
            raise self.err(key, v, "a number, 3 numbers (diagonal), a 3x3 list of lists, "
                                   "or {scale: s, matrix: ...}")
        if not np.all(np.isfinite(m)):
            raise self.err(key, v, "finite numbers")
        return m

    def finish(self) -> None:
        unknown = [k for k in self.data if k not in self.used]
        if unknown:
            k = unknown[0]
            known = sorted(self.used)
            close = difflib.get_close_matches(k, known, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise self.err(k, self.data[k], f"one of the known keys {known}{hint}; unknown key")


# --------------------------------------------------------------------------------------------------
# Parsing
# --------------------------------------------------------------------------------------------------

_TOP_KEYS_DOC = (
    "name, description, seed, mass_kg, inertia, gravity, drag_n_per_mps, thrust_efficiency, "
    "torque_effectiveness, zeta_v, zeta_omega, wind, mass_changes, actuator, rate_controller, sensors, "
    "initial, ground, model, px4_params, estimator"
)


def _parse_disturbance(f: _Fields, key: str) -> Disturbance:
    sub = f.sub(key)
    const = sub.vec("constant", 0.0)
    sines_raw = sub.raw("sines", [])
    if not isinstance(sines_raw, list):
        raise sub.err("sines", sines_raw, "a list of {axis, amplitude, omega, phase}")
    sines = []
    for i, item in enumerate(sines_raw):
        s = _Fields(item, f"{sub.p('sines')}[{i}]", f.source)
        axis = s.integer("axis")
        if axis not in (0, 1, 2):
            raise s.err("axis", axis, "0, 1 or 2 (x, y, z)")
        amp = s.num("amplitude")
        om = s.num("omega", lo=0.0)
        ph = s.num("phase", 0.0)
        s.finish()
        sines.append(Sine(axis=axis, amplitude=amp, omega=om, phase=ph))
    sub.finish()
    return Disturbance(constant=_ro(const), sines=tuple(sines))


def _parse_wind(f: _Fields) -> WindParams:
    w = f.sub("wind")
    mean = w.vec("mean_mps", 0.0)
    sigma = w.vec("gust_sigma_mps", 0.0, lo=0.0)
    w.used.update(("gust_time_constant_s", "gust_length_scale_m", "gust_reference_speed_mps"))
    has_tau = w.has("gust_time_constant_s")
    has_l = w.has("gust_length_scale_m")
    if has_tau and has_l:
        raise w.err("gust_length_scale_m", w.data["gust_length_scale_m"],
                    "either gust_time_constant_s or gust_length_scale_m, not both")
    if has_l:
        length = w.vec("gust_length_scale_m", lo=0.0, lo_open=True)
        speed_default = max(float(np.linalg.norm(mean)), 1.0)
        speed = w.num("gust_reference_speed_mps", speed_default, lo=0.0, lo_open=True)
        tau = length / speed
    else:
        if w.has("gust_reference_speed_mps"):
            raise w.err("gust_reference_speed_mps", w.data["gust_reference_speed_mps"],
                        "only together with gust_length_scale_m")
        tau = w.vec("gust_time_constant_s", 2.0, lo=0.0, lo_open=True)
    w.finish()
    return WindParams(mean_mps=_ro(mean), gust_sigma_mps=_ro(sigma), gust_time_constant_s=_ro(tau))


def _parse_mass_changes(f: _Fields) -> tuple[tuple[float, float], ...]:
    raw = f.raw("mass_changes", [])
    if not isinstance(raw, list):
        raise f.err("mass_changes", raw, "a list of {t_s, mass_kg}")
    out = []
    for i, item in enumerate(raw):
        path = f"{f.p('mass_changes')}[{i}]"
        if isinstance(item, list | tuple):
            if len(item) != 2 or not all(_Fields._is_num(e) for e in item):
                raise ScenarioError(path, item, "[t_s, mass_kg] or {t_s, mass_kg}", f.source)
            item = {"t_s": item[0], "mass_kg": item[1]}
        s = _Fields(item, path, f.source)
        t = s.num("t_s", lo=0.0)
        m = s.num("mass_kg", lo=0.0, lo_open=True)
        s.finish()
        out.append((t, m))
    out.sort(key=lambda tm: tm[0])
    return tuple(out)


def _parse_actuator(f: _Fields) -> ActuatorParams:
    a = f.sub("actuator")
    res = ActuatorParams(
        thrust_max_n=a.num("thrust_max_n", 20.0, lo=0.0, lo_open=True),
        thr_mdl_fac=a.num("thr_mdl_fac", 0.0, lo=0.0, hi=1.0),
        motor_curve_fac=a.num("motor_curve_fac", 0.0, lo=0.0, hi=1.0),
        motor_tau_s=a.num("motor_tau_s", 0.0, lo=0.0),
        torque_max_nm=_ro(a.vec("torque_max_nm", 1.0, lo=0.0, lo_open=True)),
        torque_tau_s=a.num("torque_tau_s", 0.0, lo=0.0),
    )
    a.finish()
    return res


def _parse_rate_controller(f: _Fields, inertia: np.ndarray) -> RateControllerParams:
    r = f.sub("rate_controller")
    mode = r.text("mode", "pid", ("pid", "first_order"))
    hz = r.num("hz", 1000.0, lo=0.0, lo_open=True)
    p = r.vec("p", [40.0, 40.0, 20.0], lo=0.0)
    i = r.vec("i", [20.0, 20.0, 10.0], lo=0.0)
    d = r.vec("d", [0.2, 0.2, 0.0], lo=0.0)
    ff = r.vec("ff", 0.0, lo=0.0)
    i_limit = r.vec("i_limit", 50.0, lo=0.0)
    d_cut = r.num("d_cutoff_hz", 30.0, lo=0.0)
    if d_cut > 0 and d_cut >= hz / 2:
        raise r.err("d_cutoff_hz", d_cut, f"0 (no filter) or below the Nyquist rate hz/2 = {hz / 2:g} Hz")
    j_ctrl = r.mat3("inertia", inertia.tolist())
    _check_inertia(r, "inertia", j_ctrl)
    tau = r.num("tau_s", 0.02, lo=0.0, lo_open=True)
    r.finish()
    return RateControllerParams(mode=mode, hz=hz, p=_ro(p), i=_ro(i), d=_ro(d), ff=_ro(ff),
                                i_limit=_ro(i_limit), d_cutoff_hz=d_cut, inertia=_ro(j_ctrl), tau_s=tau)


def _parse_sensors(f: _Fields) -> SensorParams:
    s = f.sub("sensors")
    res = SensorParams(
        enabled=s.boolean("enabled", False),
        position_std_m=_ro(s.vec("position_std_m", 0.0, lo=0.0)),
        velocity_std_mps=_ro(s.vec("velocity_std_mps", 0.0, lo=0.0)),
        attitude_std_rad=_ro(s.vec("attitude_std_rad", 0.0, lo=0.0)),
        gyro_std_radps=_ro(s.vec("gyro_std_radps", 0.0, lo=0.0)),
        accel_std_mps2=_ro(s.vec("accel_std_mps2", 0.0, lo=0.0)),
        gyro_bias_radps=_ro(s.vec("gyro_bias_radps", 0.0)),
        accel_bias_mps2=_ro(s.vec("accel_bias_mps2", 0.0)),
        position_tau_s=s.num("position_tau_s", 0.0, lo=0.0),
        velocity_tau_s=s.num("velocity_tau_s", 0.0, lo=0.0),
        tilt_error_std_rad=_ro(s.vec("tilt_error_std_rad", 0.0, lo=0.0)),
        tilt_error_tau_s=s.num("tilt_error_tau_s", 1.0, lo=0.0, lo_open=True),
        velocity_error_tau_s=s.num("velocity_error_tau_s", 1.0, lo=0.0, lo_open=True),
        position_error_tau_s=s.num("position_error_tau_s", 1.0, lo=0.0, lo_open=True),
        integrate_velocity_error=s.boolean("integrate_velocity_error", False),
    )
    s.finish()
    return res


def quat_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """ZYX Euler angles (rad), R = Rz(yaw) Ry(pitch) Rx(roll) -> quaternion (w, x, y, z), body -> NED, (4,)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def _parse_initial(f: _Fields, hover_n: float, ground: GroundParams) -> InitialState:
    s = f.sub("initial")
    pos = s.vec("position", [0.0, 0.0, ground.z if ground.enabled else 0.0], scalar_ok=False)
    vel = s.vec("velocity", 0.0)
    if s.has("quaternion") and s.has("euler_deg"):
        raise s.err("euler_deg", s.data["euler_deg"], "either quaternion or euler_deg, not both")
    s.used.update(("quaternion", "euler_deg"))  # either may be given as null
    if s.has("euler_deg"):
        e = np.radians(s.vec("euler_deg", scalar_ok=False))
        q = quat_from_euler(*e)
    else:
        q = s.vec("quaternion", [1.0, 0.0, 0.0, 0.0], n=4, scalar_ok=False)
        nq = float(np.linalg.norm(q))
        if not nq > 1e-9:
            raise s.err("quaternion", q.tolist(), "a non-zero quaternion (w, x, y, z)")
        q = q / nq
    if q[0] < 0:
        q = -q
    rates = s.vec("body_rates", 0.0)
    landed = s.boolean("landed", False)
    thr_raw = s.raw("thrust_n", "hover")
    if thr_raw == "hover":
        thrust = 0.0 if landed else hover_n
    elif _Fields._is_num(thr_raw) and float(thr_raw) >= 0 and math.isfinite(float(thr_raw)):
        thrust = float(thr_raw)
    else:
        raise s.err("thrust_n", thr_raw, "a thrust >= 0 in N, or 'hover' (0 when landed)")
    s.finish()
    if landed:
        if not ground.enabled:
            raise ScenarioError(s.p("landed"), True, "false unless ground.enabled is true", f.source)
        if abs(pos[2] - ground.z) > 1e-9:
            raise ScenarioError(s.p("position"), pos.tolist(),
                                f"z == ground.z ({ground.z:g}) when initial.landed is true", f.source)
    elif ground.enabled and pos[2] > ground.z:
        raise ScenarioError(s.p("position"), pos.tolist(),
                            f"z <= ground.z ({ground.z:g}): NED z is down, so z > ground.z is underground",
                            f.source)
    return InitialState(position=_ro(pos), velocity=_ro(vel), quaternion=_ro(q), body_rates=_ro(rates),
                        landed=landed, thrust_n=thrust)


def _check_inertia(f: _Fields, key: str, j: np.ndarray) -> None:
    if not np.allclose(j, j.T, rtol=1e-9, atol=1e-12):
        raise f.err(key, j.tolist(), "a symmetric matrix")
    ev = np.linalg.eigvalsh(j)
    if not np.all(ev > 0):
        raise f.err(key, j.tolist(), "a positive definite inertia (kg m^2)")
    a, b, c = ev
    if c > a + b + 1e-12 * c:
        raise f.err(key, j.tolist(), "principal moments obeying the triangle inequality (a physical body)")


def _parse_px4_params(f: _Fields) -> dict[str, float]:
    """``px4_params``: PX4 parameter values for the ``px4_sih`` twin (NAME: number)."""
    raw = f.raw("px4_params", {})
    if raw is None:
        return {}
    if not isinstance(raw, Mapping):
        raise f.err("px4_params", raw, "a mapping of PX4 parameter names to numbers")
    out: dict[str, float] = {}
    for name, v in raw.items():
        if not (isinstance(name, str) and re.fullmatch(r"[A-Z0-9_]{1,16}", name)):
            raise f.err("px4_params", name, "PX4 parameter names (upper case, at most 16 characters)")
        if not (_Fields._is_num(v) and math.isfinite(float(v))):
            raise ScenarioError(f.p("px4_params") + "." + name, v, "a finite number", f.source)
        out[name] = float(v)
    return out


def _parse_estimator(f: _Fields) -> EstimatorParams:
    """``estimator``: {startup_s, attitude_startup_s, imu_hz, position_every_n_imu}, see EstimatorParams."""
    e = f.sub("estimator")
    startup = e.num("startup_s", 1.0, lo=0.0)
    att = None
    if e.has("attitude_startup_s"):
        att = e.num("attitude_startup_s", lo=0.0, hi=startup)
    e.used.add("attitude_startup_s")
    imu_hz = e.num("imu_hz", 250.0, lo=0.0, lo_open=True)
    every_n = None
    if e.has("position_every_n_imu"):
        every_n = e.integer("position_every_n_imu", lo=1)
    e.used.add("position_every_n_imu")
    e.finish()
    return EstimatorParams(startup_s=startup, attitude_startup_s=att, imu_hz=imu_hz, position_every_n_imu=every_n)


def scenario_from_dict(data: Mapping[str, Any], name: str = "custom", source: str | None = None) -> Scenario:
    """Validate a scenario given as a mapping (the parsed YAML) and build the :class:`Scenario`.

    Raises:
        ScenarioError: naming the first offending field.
    """
    f = _Fields(data, "", source)
    sc_name = f.text("name", name)
    desc = f.text("description", "")
    seed = f.integer("seed", 0, lo=0)
    mass = f.num("mass_kg", lo=0.0, lo_open=True)
    inertia = f.mat3("inertia")
    _check_inertia(f, "inertia", inertia)
    gravity = f.num("gravity", 9.81, lo=0.0)
    drag = f.vec("drag_n_per_mps", 0.0, lo=0.0)
    eta = f.num("thrust_efficiency", 1.0, lo=0.0, lo_open=True)
    e_mat = f.mat3("torque_effectiveness", 1.0)
    zeta_v = _parse_disturbance(f, "zeta_v")
    zeta_w = _parse_disturbance(f, "zeta_omega")
    wind = _parse_wind(f)
    mass_changes = _parse_mass_changes(f)
    actuator = _parse_actuator(f)
    rate = _parse_rate_controller(f, inertia)
    sensors = _parse_sensors(f)
    g = f.sub("ground")
    ground = GroundParams(enabled=g.boolean("enabled", False), z=g.num("z", 0.0))
    g.finish()
    initial = _parse_initial(f, gravity * mass / eta, ground)
    model = f.text("model", "generic", choices=("generic", "px4_sih"))
    px4_params = _parse_px4_params(f)
    if px4_params and model != "px4_sih":
        raise f.err("px4_params", dict(px4_params), "no PX4 parameters unless model is px4_sih (the SIH twin)")
    estimator = _parse_estimator(f)
    f.finish()

    # Cross-field checks: the rotors must be able to hover every mass the scenario uses.
    for m in (mass, *[mk for _, mk in mass_changes]):
        hover = gravity * m / eta
        if hover >= actuator.thrust_max_n:
            raise ScenarioError("actuator.thrust_max_n", actuator.thrust_max_n,
                                f"more than the hover thrust g m / eta = {hover:.3f} N (mass {m:g} kg)",
                                source)
    if initial.thrust_n > actuator.thrust_max_n:
        raise ScenarioError("initial.thrust_n", initial.thrust_n,
                            f"<= actuator.thrust_max_n ({actuator.thrust_max_n:g} N)", source)

    return Scenario(
        name=sc_name, description=desc, seed=seed, mass_kg=mass, inertia=_ro(inertia), gravity=gravity,
        drag_n_per_mps=_ro(drag), thrust_efficiency=eta, torque_effectiveness=_ro(e_mat), zeta_v=zeta_v,
        zeta_omega=zeta_w, wind=wind, mass_changes=mass_changes, actuator=actuator, rate_controller=rate,
        sensors=sensors, initial=initial, ground=ground, source=source, model=model, px4_params=px4_params,
        estimator=estimator,
    )


def list_scenarios() -> list[str]:
    """Names of the preset scenarios shipped in ``plant_emulator/scenarios``."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def _deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = _deep_merge(dict(out[k]), v)
        else:
            out[k] = copy.deepcopy(v)
    return out


MAX_FILE_BYTES = 1 << 20  # a scenario file is a few kB
MAX_YAML_NODES = 100_000  # values after alias expansion


def _too_many_values(data: Any, limit: int = MAX_YAML_NODES) -> bool:
    """Count the loaded document's values (aliases expanded), stopping at the limit."""
    n, stack = 0, [data]
    while stack:
        x = stack.pop()
        n += 1
        if n > limit:
            return True
        if isinstance(x, Mapping):
            stack.extend(x.keys())
            stack.extend(x.values())
        elif isinstance(x, list | tuple):
            stack.extend(x)
    return False


def load_scenario(name_or_path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Load a preset by name (``plant_emulator/scenarios/NAME.yaml``) or a YAML file by path.

    Args:
        name_or_path: preset name (see :func:`list_scenarios`) or path to a ``.yaml`` file.
        overrides: optional nested mapping merged over the file before validation, e.g.
            ``{"mass_kg": 0.5, "sensors": {"enabled": False}}``.

    Raises:
        ScenarioError: unknown preset (the message lists the presets), unreadable file, bad YAML, or a
            bad field (the message names it).
    """
    s = str(name_or_path)
    path = Path(s)
    looks_like_path = isinstance(name_or_path, Path) or "/" in s or "\\" in s or s.endswith((".yaml", ".yml"))
    if not looks_like_path:
        path = PRESET_DIR / f"{s}.yaml"
        if not path.is_file():
            raise ScenarioError("scenario", s, "a preset name (one of: " + ", ".join(list_scenarios())
                                + ") or a path to a YAML file")
    if not path.is_file():
        presets = ", ".join(list_scenarios())
        raise ScenarioError("scenario", s, f"an existing YAML file (or a preset: {presets})")
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError("<file>", f"{size} bytes", f"a scenario file of at most {MAX_FILE_BYTES} bytes",
                                str(path))
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError("<file>", str(path), f"valid YAML ({exc})") from exc
    except (UnicodeDecodeError, RecursionError) as exc:
        raise ScenarioError("<file>", str(path), f"a readable YAML text ({type(exc).__name__})") from exc
    if _too_many_values(data):
        raise ScenarioError("<file>", str(path), f"at most {MAX_YAML_NODES} values once its aliases are expanded "
                            "(a YAML bomb?)")
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ScenarioError("<root>", data, f"a mapping with keys {_TOP_KEYS_DOC}", str(path))
    if overrides:
        data = _deep_merge(dict(data), overrides)
    return scenario_from_dict(data, name=path.stem, source=str(path))
