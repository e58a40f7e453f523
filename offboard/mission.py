"""Mission and vehicle files: YAML schema, validation with field-named errors, and the controller factory.

A *mission* says what to fly (trajectory, controller, gains, rate, limits, take-off/landing, design
inputs) and which plant to simulate by default; a *vehicle* file says what the companion knows about the
airframe (nominal mass, inertia, drag, thrust model, thrust range). One mission flies different airframes.

Errors are :class:`MissionError` with the field path, the bad value and what was expected.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .control.backstepping import L1OffboardController, L1OnboardController
from .control.baselines import PX4CascadedController
from .control.design import DesignInputs, RateLoopModel
from .control.params import ControllerConfig, L1Gains, NominalModel, VerticalGains
from .control.trajectory import CircleTrajectory, FigureEightTrajectory, SetpointTrajectory, Trajectory
from .control.velocity_observer import VelocityObserverConfig

VEHICLE_DIR = Path(__file__).resolve().parent / "vehicles"
MISSION_DIR = Path(__file__).resolve().parents[1] / "missions"

CONTROLLERS = ("l1", "l1-paper", "l1-onboard", "backstepping", "pid")
#: what ``offboard serve`` does when an engaged mission's trajectory has ended (``offboard fly`` lands):
#: hold its last point until the pilot switches away, ask PX4 for Hold (AUTO.LOITER), or ask PX4 for Land
ON_END = ("hold", "px4_hold", "land")


class MissionError(ValueError):
    """A mission or vehicle file is wrong. ``field`` is the dotted path of the offending entry."""

    def __init__(self, field: str, message: str, source: str | None = None):
        self.field = field
        self.source = source
        self.message = message
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{field}: {message}")


# -- validation helpers ----------------------------------------------------------------------------------
class _Node:
    """A mapping being read, which remembers its path and complains about unknown keys."""

    def __init__(self, data: Any, path: str, source: str | None):
        if not isinstance(data, dict):
            raise MissionError(path or "(top level)", f"expected a mapping, got {_show(data)}", source)
        self.data, self.path, self.source = data, path, source
        self.used: set[str] = set()

    def _p(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def err(self, key: str, msg: str) -> MissionError:
        return MissionError(self._p(key), msg, self.source)

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = ...) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                raise self.err(key, "is required")
            return default
        return self.data[key]

    def node(self, key: str, required: bool = False) -> _Node:
        v = self.raw(key, ... if required else {})
        return _Node(v if v is not None else {}, self._p(key), self.source)

    def number(self, key: str, default: Any = ..., *, min: float | None = None, max: float | None = None,
               strict_min: bool = False, negative: bool = False) -> float:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.err(key, f"expected a number, got {_show(v)}")
        v = float(v)
        if not np.isfinite(v):
            raise self.err(key, f"expected a finite number, got {v}")
        if negative and not v < 0:
            raise self.err(key, f"expected a negative number (a Hurwitz gain), got {v}")
        if min is not None and (v < min or (strict_min and v == min)):
            raise self.err(key, f"expected a number {'>' if strict_min else '>='} {min}, got {v}")
        if max is not None and v > max:
            raise self.err(key, f"expected a number <= {max}, got {v}")
        return v

    def integer(self, key: str, default: Any = ..., *, min: int | None = None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(key, f"expected an integer, got {_show(v)}")
        if min is not None and v < min:
            raise self.err(key, f"expected an integer >= {min}, got {v}")
        return v

    def boolean(self, key: str, default: Any = ...) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.err(key, f"expected true or false, got {_show(v)}")
        return v

    def string(self, key: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.err(key, f"expected a string, got {_show(v)}")
        if choices is not None and v not in choices:
            raise self.err(key, f"expected one of {', '.join(choices)}, got {v!r}")
        return v

    def vector(self, key: str, n: int = 3, default: Any = ...) -> np.ndarray:
        v = self.raw(key, default)
        return _vector(v, n, self._p(key), self.source)

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise self.err(extra[0], f"unknown field (known here: {', '.join(sorted(self.used)) or 'none'})")


def _vector(v: Any, n: int, path: str, source: str | None) -> np.ndarray:
    ok = isinstance(v, list | tuple) and len(v) == n
    ok = ok and all(isinstance(x, int | float) and not isinstance(x, bool) for x in v)
    if not ok or not np.all(np.isfinite(np.asarray(v, dtype=float))):
        raise MissionError(path, f"expected a list of {n} finite numbers, got {_show(v)}", source)
    return np.asarray(v, dtype=float)


def _show(v: Any) -> str:
    s = repr(v)
    return s if len(s) < 60 else s[:57] + "..."


MAX_FILE_BYTES = 1 << 20  # a mission, vehicle or campaign file is a few kB; refuse anything above 1 MiB
MAX_YAML_NODES = 100_000  # values after alias expansion (a "billion laughs" file expands to far more)


def yaml_too_big(data: Any, limit: int = MAX_YAML_NODES) -> bool:
    """True when the loaded document holds more than ``limit`` values once its aliases are expanded.
    Stops counting at the limit, so a YAML bomb costs no more than a big honest file."""
    n = 0
    stack = [data]
    while stack:
        x = stack.pop()
        n += 1
        if n > limit:
            return True
        if isinstance(x, dict):
            stack.extend(x.keys())
            stack.extend(x.values())
        elif isinstance(x, list | tuple):
            stack.extend(x)
    return False


def read_yaml_text(path: Path, what: str = "file") -> Any:
    """A YAML file, bounded: at most MAX_FILE_BYTES and MAX_YAML_NODES values. Raises MissionError with
    the field "(file)" for anything unreadable, too large, or not YAML."""
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise MissionError("(file)", f"{size} bytes: too large for a {what} (at most {MAX_FILE_BYTES})", str(path))
        text = path.read_text()
    except OSError as e:
        raise MissionError("(file)", f"cannot read {path}: {e.strerror or e}") from e
    except UnicodeDecodeError as e:
        raise MissionError("(file)", f"not text (UTF-8): {e.reason} at byte {e.start}", str(path)) from e
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise MissionError("(file)", f"not valid YAML{where}: {getattr(e, 'problem', e)}", str(path)) from e
    except RecursionError as e:
        raise MissionError("(file)", "nested too deeply", str(path)) from e
    if yaml_too_big(data):
        raise MissionError("(file)", f"more than {MAX_YAML_NODES} values once its aliases are expanded "
                           "(a YAML bomb?)", str(path))
    return data


def _read_yaml(path: Path) -> Any:
    return read_yaml_text(path, "mission or vehicle file")


# -- vehicle files --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ThrustModel:
    """Newtons <-> PX4's normalized thrust (0..1), the mapping used only at the MAVLink edge.

    kind "linear": thrust_n = thrust_max_n * u.
    kind "px4_quadratic": PX4's THR_MDL_FAC curve, thrust_n = thrust_max_n * (f u^2 + (1 - f) u).
    kind "hover": linear through the measured hover point: thrust_n = (m^ g / hover_normalized) * u.
    """

    kind: str = "linear"
    thrust_max_n: float = 20.0
    thr_mdl_fac: float = 0.0
    hover_normalized: float = 0.5

    def full_scale_n(self, hover_thrust_n: float) -> float:
        if self.kind == "hover":
            return hover_thrust_n / self.hover_normalized
        return self.thrust_max_n

    def to_normalized(self, thrust_n: float, hover_thrust_n: float) -> float:
        """Thrust in N -> 0..1 (clipped). NaN maps to 0 (no thrust), never to a NaN setpoint."""
        if not np.isfinite(thrust_n):
            return 0.0
        r = min(max(thrust_n / self.full_scale_n(hover_thrust_n), 0.0), 1.0)
        f = self.thr_mdl_fac if self.kind == "px4_quadratic" else 0.0
        if f <= 0.0:
            return r
        # solve f u^2 + (1 - f) u = r for u in [0, 1]
        b = (1.0 - f) / (2.0 * f)
        return float(min(max(-b + np.sqrt(b * b + r / f), 0.0), 1.0))

    def to_newtons(self, u: float, hover_thrust_n: float) -> float:
        u = min(max(float(u), 0.0), 1.0)
        f = self.thr_mdl_fac if self.kind == "px4_quadratic" else 0.0
        return self.full_scale_n(hover_thrust_n) * (f * u * u + (1.0 - f) * u)


@dataclass(frozen=True)
class VehicleModel:
    """What the companion computer knows about the airframe.

    rate_loop: the autopilot's body-rate loop as seen from the companion (the design check's and the
    simulation's "fopdt" inner loop), or None when the vehicle file has no ``rate_loop`` block.
    rate_loop_px4_params: the PX4 parameters (name -> value; the MC_ROLLRATE_* / MC_PITCHRATE_* /
    MC_YAWRATE_* gains) PX4 had when ``rate_loop`` was fitted (``rate_loop.px4_params``), which
    ``offboard check`` compares with the vehicle's; None when the vehicle file does not say.
    velocity_observer: how the autopilot's velocity estimate is made consistent with its position before
    the law uses it (:mod:`offboard.control.velocity_observer`; the vehicle file's ``estimator`` block).
    Off by default.
    """

    name: str
    nominal: NominalModel
    thrust_model: ThrustModel
    description: str = ""
    rate_loop: RateLoopModel | None = None
    velocity_observer: VelocityObserverConfig = field(default_factory=VelocityObserverConfig)
    rate_loop_px4_params: dict[str, float] | None = None


def load_vehicle(name_or_path: str | Path) -> VehicleModel:
    """A vehicle by name (offboard/vehicles/NAME.yaml) or from a YAML file."""
    p = Path(name_or_path)
    if not p.suffix:
        p = VEHICLE_DIR / f"{name_or_path}.yaml"
        if not p.exists():
            known = ", ".join(sorted(x.stem for x in VEHICLE_DIR.glob("*.yaml")))
            raise MissionError("vehicle", f"no vehicle named {str(name_or_path)!r} (known: {known})")
    data = _read_yaml(p)
    return parse_vehicle(data, str(p))


def parse_vehicle(data: Any, source: str | None = None) -> VehicleModel:
    n = _Node(data, "", source)
    name = n.string("name")
    desc = n.string("description", "")
    mass = n.number("mass_kg", min=0.0, strict_min=True)
    inertia = n.vector("inertia")
    if np.any(inertia <= 0):
        raise n.err("inertia", f"expected 3 positive principal moments (kg m^2), got {inertia.tolist()}")
    drag = n.vector("drag_accel_per_mps", default=[0.0, 0.0, 0.0])
    if np.any(drag < 0):
        raise n.err("drag_accel_per_mps", f"expected non-negative coefficients, got {drag.tolist()}")
    g = n.number("gravity", 9.81, min=0.0, strict_min=True)
    t_min = n.number("thrust_min_n", min=0.0, strict_min=True)
    t_max = n.number("thrust_max_n", min=0.0, strict_min=True)
    if t_max <= t_min:
        raise n.err("thrust_max_n", f"expected more than thrust_min_n = {t_min}, got {t_max}")
    tm = n.node("thrust_model", required=True)
    kind = tm.string("type", choices=("linear", "px4_quadratic", "hover"))
    model = ThrustModel(
        kind=kind,
        thrust_max_n=tm.number("thrust_max_n", 20.0 if kind == "hover" else ..., min=0.0, strict_min=True),
        thr_mdl_fac=tm.number("thr_mdl_fac", 0.0, min=0.0, max=1.0),
        hover_normalized=tm.number("hover_normalized", 0.5, min=0.05, max=0.95),
    )
    tm.done()
    rate_loop, px4_params = _parse_rate_loop(n.node("rate_loop")) if n.has("rate_loop") else (None, None)
    vobs = _parse_estimator(n.node("estimator")) if n.has("estimator") else VelocityObserverConfig()
    n.done()
    nominal = NominalModel(
        mass_kg=mass,
        inertia=tuple(inertia.tolist()),
        drag_accel_per_mps=tuple(drag.tolist()),
        gravity=g,
        thrust_min_n=t_min,
        thrust_max_n=t_max,
    )
    if nominal.hover_thrust_n >= t_max:
        raise MissionError("thrust_max_n", f"{t_max} N cannot hover the nominal {mass} kg", source)
    return VehicleModel(name=name, nominal=nominal, thrust_model=model, description=desc, rate_loop=rate_loop,
                        velocity_observer=vobs, rate_loop_px4_params=px4_params)


def _parse_estimator(n: _Node, base: VelocityObserverConfig | None = None) -> VelocityObserverConfig:
    """An ``estimator`` block: what the companion does with the autopilot's estimate. In a vehicle file it
    describes the autopilot; in a mission it overrides the vehicle file's values for that flight (a key
    left out keeps the vehicle's value, given as ``base``).

    velocity_bias_bandwidth_rad_s (rad/s, >= 0; 0 = off): the velocity observer's bandwidth;
    velocity_bias_vertical_bandwidth_rad_s: the down axis's, if it differs (default: the same);
    velocity_bias_damping (default 0.7); velocity_bias_max_mps (default 0.5 m/s); source (text).
    """
    b = base or VelocityObserverConfig()
    cfg = replace(
        b,
        bandwidth_rad_s=n.number("velocity_bias_bandwidth_rad_s", b.bandwidth_rad_s, min=0.0, max=10.0),
        vertical_bandwidth_rad_s=(n.number("velocity_bias_vertical_bandwidth_rad_s", 0.0, min=0.0, max=10.0)
                                  if n.has("velocity_bias_vertical_bandwidth_rad_s") else b.vertical_bandwidth_rad_s),
        damping=n.number("velocity_bias_damping", b.damping, min=0.0, strict_min=True, max=5.0),
        max_bias_mps=n.number("velocity_bias_max_mps", b.max_bias_mps, min=0.0, max=5.0),
    )
    n.string("source", "")
    n.done()
    return cfg


RATE_LOOP_TYPES = ("fopdt", "first_order")


def _parse_rate_loop(n: _Node) -> tuple[RateLoopModel, dict[str, float] | None]:
    """The vehicle file's ``rate_loop`` block (see offboard/vehicles/px4_sih_quadx.yaml) and its
    ``px4_params`` (None when absent):

    type fopdt: tau_s [roll, pitch, yaw] (s, > 0), delay_s [roll, pitch, yaw] (s, >= 0, counted from the
    telemetry sample, so it holds the MAVLink transport), gain [roll, pitch, yaw] (default 1);
    type first_order: tau_s (s). Both: thrust_tau_s (s, the thrust lag; default: the plant's motor lag),
    thrust_delay_s (s, default 0), source (text: where the numbers come from), px4_params (PX4
    parameter name -> value when the loop was fitted, see :func:`_parse_px4_params`).
    """
    kind = n.string("type", choices=RATE_LOOP_TYPES)
    thrust_tau = n.number("thrust_tau_s", min=0.0) if n.has("thrust_tau_s") else None
    thrust_delay = n.number("thrust_delay_s", 0.0, min=0.0, max=1.0)
    source = n.string("source", "")
    px4_params = _parse_px4_params(n.node("px4_params")) if n.has("px4_params") else None
    if kind == "first_order":
        tau = n.number("tau_s", min=0.0, strict_min=True, max=5.0)
        n.done()
        return RateLoopModel(kind="first_order", tau_s=tau, thrust_tau_s=thrust_tau, thrust_delay_s=thrust_delay,
                             source=source), px4_params
    tau = n.vector("tau_s")
    if np.any(tau <= 0) or np.any(tau > 5.0):
        raise n.err("tau_s", f"expected 3 time constants in (0, 5] s (roll, pitch, yaw), got {tau.tolist()}")
    delay = n.vector("delay_s")
    if np.any(delay < 0) or np.any(delay > 1.0):
        raise n.err("delay_s", f"expected 3 dead times in [0, 1] s (roll, pitch, yaw), got {delay.tolist()}")
    gain = n.vector("gain", default=[1.0, 1.0, 1.0])
    if np.any(gain <= 0):
        raise n.err("gain", f"expected 3 positive gains, got {gain.tolist()}")
    n.done()
    return RateLoopModel.fopdt(tuple(tau.tolist()), tuple(delay.tolist()), tuple(gain.tolist()),
                               thrust_tau_s=thrust_tau, thrust_delay_s=thrust_delay, source=source), px4_params


PX4_PARAM_NAME = re.compile(r"[A-Z][A-Z0-9_]{0,15}")
#: the rate controller's gains (PX4's ideal form: K scales P, I and D; FF is added on top): never negative
RATE_GAIN_SUFFIXES = ("_P", "_I", "_D", "_K", "_FF")


def _parse_px4_params(n: _Node) -> dict[str, float]:
    """``rate_loop.px4_params``: PX4 parameter names (upper case, at most 16 characters, as PX4 spells
    them) -> finite numbers; a rate-controller gain (MC_*RATE_P/I/D/K/FF) must be >= 0, as PX4 has it."""
    if not n.data:
        raise MissionError(n.path, "expected a mapping of PX4 parameter names to values, got an empty one", n.source)
    out: dict[str, float] = {}
    for key in list(n.data):
        if not isinstance(key, str) or not PX4_PARAM_NAME.fullmatch(key):
            raise n.err(str(key), "not a PX4 parameter name (upper-case letters, digits and _, at most 16 "
                                  "characters, e.g. MC_ROLLRATE_P)")
        gain = key.startswith("MC_") and "RATE_" in key and key.endswith(RATE_GAIN_SUFFIXES)
        out[key] = n.number(key, min=0.0 if gain else None)
    n.done()
    return out


# -- missions -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Limits:
    """Safety limits the daemon enforces (and the simulation reports against)."""

    max_tilt_deg: float = 45.0
    max_body_rate_rad_s: float = 6.0
    geofence_min: np.ndarray = field(default_factory=lambda: np.array([-50.0, -50.0, -30.0]))
    geofence_max: np.ndarray = field(default_factory=lambda: np.array([50.0, 50.0, 1.0]))
    # |position - reference| during the mission (against the estimate): past the limit the daemon stops
    # commanding (safe action, exit 5); past the warning it says so once per excursion
    max_position_error_m: float = 1.5
    warn_position_error_m: float = 0.5


@dataclass(frozen=True)
class FlightPlan:
    """Take-off and landing legs flown by the daemon around the mission trajectory."""

    takeoff_altitude_m: float = 1.0  # climb above the arming position before the mission starts
    takeoff_duration_s: float = 4.0
    settle_s: float = 1.0
    land_speed_m_s: float = 0.5
    prestream_s: float = 1.5


@dataclass(frozen=True)
class Mission:
    name: str
    description: str
    trajectory: Trajectory
    rate_hz: float
    controller: str
    scenario: str
    vehicle: VehicleModel
    gains: L1Gains
    design: DesignInputs
    limits: Limits
    flight: FlightPlan
    source: str | None = None
    on_end: str = "hold"

    def controller_config(self, rate_hz: float | None = None) -> ControllerConfig:
        gains = replace(self.gains, max_body_rate=min(self.gains.max_body_rate, self.limits.max_body_rate_rad_s))
        return ControllerConfig(nominal=self.vehicle.nominal, gains=gains, rate_hz=rate_hz or self.rate_hz)

    def build_controller(self, name: str | None = None, rate_hz: float | None = None):
        return build_controller(name or self.controller, self.controller_config(rate_hz))

    def with_vehicle(self, vehicle: VehicleModel) -> Mission:
        return replace(self, vehicle=vehicle)


def law_gains(name: str, gains: L1Gains) -> L1Gains:
    """The gains the named law flies with: l1 adapts; l1-paper adapts without the two departures from the
    paper (bias compensation, reference feedforward); backstepping does not adapt; the others as given."""
    if name == "l1":
        return replace(gains, adaptive=True)
    if name == "l1-paper":
        return replace(gains, adaptive=True, bias_compensation=False, reference_feedforward=False)
    if name == "backstepping":
        return replace(gains, adaptive=False)
    return gains


def build_controller(name: str, config: ControllerConfig):
    """A controller by name: l1 | l1-paper | l1-onboard | backstepping | pid."""
    if name in ("l1", "l1-paper", "backstepping"):
        c = L1OffboardController(replace(config, gains=law_gains(name, config.gains)))
        c.name = name
        return c
    if name == "l1-onboard":
        return L1OnboardController(config)
    if name == "pid":
        return PX4CascadedController(config)
    raise MissionError("controller", f"expected one of {', '.join(CONTROLLERS)}, got {name!r}")


def resolve_mission_path(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.exists() or p.suffix:
        return p
    cand = MISSION_DIR / f"{name_or_path}.yaml"
    return cand if cand.exists() else p


def load(path: str | Path, vehicle: str | Path | None = None) -> Mission:
    """Load and validate a mission file (a path, or a name in missions/). ``vehicle`` overrides the
    mission's vehicle (a name in offboard/vehicles/ or a YAML path)."""
    p = resolve_mission_path(path)
    data = _read_yaml(p)
    return parse_mission(data, str(p), vehicle_override=vehicle)


def parse_mission(data: Any, source: str | None = None, vehicle_override: str | Path | None = None) -> Mission:
    n = _Node(data, "", source)
    name = n.string("name")
    desc = n.string("description", "")
    rate = n.number("rate_hz", 250.0, min=1.0, max=2000.0)
    ctrl = n.string("controller", "l1", choices=CONTROLLERS)
    scenario = n.string("scenario", "paper_table1")
    veh_name = n.string("vehicle", "paper")
    vehicle = load_vehicle(vehicle_override if vehicle_override is not None else veh_name)
    if n.has("estimator"):  # the mission's own observer settings for its manoeuvres (see _parse_estimator)
        vehicle = replace(vehicle, velocity_observer=_parse_estimator(n.node("estimator"), vehicle.velocity_observer))
    gains = _parse_gains(n.node("gains"))
    trajectory = _parse_trajectory(n.node("trajectory", required=True))
    design = _parse_dataclass(n.node("design"), DesignInputs)
    limits = _parse_limits(n.node("limits"))
    flight = _parse_dataclass(n.node("flight"), FlightPlan)
    on_end = n.string("on_end", "hold", choices=ON_END)
    n.done()
    _check_feasible(trajectory, limits, flight, vehicle.nominal, source)
    return Mission(name, desc, trajectory, rate, ctrl, scenario, vehicle, gains, design, limits, flight, source,
                   on_end)


def _check_feasible(traj: Trajectory, limits: Limits, flight: FlightPlan, nom: NominalModel,
                    source: str | None) -> None:
    """Refuse a trajectory that leaves the geofence or needs more thrust than the vehicle has: sampled
    every 20 ms (and at the end). The fence is around the arming point; the mission origin is
    ``flight.takeoff_altitude_m`` above it. Thrust: ``m^ |a - g e_z + d v|`` (the nominal model's drag)."""
    dur = float(traj.duration)
    n = max(2, int(math.ceil(dur / 0.02)) + 1)
    up = np.array([0.0, 0.0, -float(flight.takeoff_altitude_m)])
    lo, hi = np.asarray(limits.geofence_min, float), np.asarray(limits.geofence_max, float)
    drag = np.asarray(nom.drag_accel_per_mps, float)
    g = np.array([0.0, 0.0, nom.gravity])
    for k in range(n):
        t = min(dur, k * dur / (n - 1))
        r = traj.sample(t)
        rel = np.asarray(r.position, float) + up
        if np.any(rel < lo) or np.any(rel > hi):
            raise MissionError("trajectory", f"leaves the geofence at t = {t:.2f} s: {np.round(rel, 2).tolist()} m "
                               f"from the arming point, outside {lo.tolist()}..{hi.tolist()} (limits.geofence)",
                               source)
        need = nom.mass_kg * float(np.linalg.norm(np.asarray(r.acceleration, float) - g
                                                  + drag * np.asarray(r.velocity, float)))
        if need > nom.thrust_max_n:
            raise MissionError("trajectory", f"needs {need:.1f} N of thrust at t = {t:.2f} s, more than the "
                               f"vehicle's thrust_max_n {nom.thrust_max_n:g} N", source)


def _parse_gains(n: _Node) -> L1Gains:
    d = L1Gains()
    kw: dict[str, Any] = {}
    for k in ("A_x", "A_v", "A_t", "A_r", "a_wz"):
        kw[k] = n.number(k, getattr(d, k), negative=True)
    kw["dv_num"] = n.number("dv_num", d.dv_num, min=0.0, strict_min=True)
    kw["dv_den"] = _dv_den(n, d.dv_den)
    kw["d_omega"] = n.number("d_omega", d.d_omega, min=0.0, strict_min=True)
    kw["bias_compensation"] = n.boolean("bias_compensation", d.bias_compensation)
    kw["reference_feedforward"] = n.boolean("reference_feedforward", d.reference_feedforward)
    kw["max_body_rate"] = n.number("max_body_rate", d.max_body_rate, min=0.0, strict_min=True)
    if n.has("max_tilt_deg"):
        kw["max_tilt_deg"] = n.number("max_tilt_deg", 0.0, min=0.0, max=89.0, strict_min=True)
    if n.has("vertical"):
        kw["vertical"] = _parse_vertical_gains(n.node("vertical"))
    n.done()
    return L1Gains(**kw)


def _parse_vertical_gains(n: _Node) -> VerticalGains:
    """``gains.vertical``: the down axis's own A_x, A_v, A_t, dv_num, dv_den (each optional)."""
    kw: dict[str, Any] = {}
    for k in ("A_x", "A_v", "A_t"):
        if n.has(k):
            kw[k] = n.number(k, negative=True)
    if n.has("dv_num"):
        kw["dv_num"] = n.number("dv_num", min=0.0, strict_min=True)
    if n.has("dv_den"):
        kw["dv_den"] = _dv_den(n)
    n.done()
    return VerticalGains(**kw)


def _dv_den(n: _Node, default: Any = ...) -> tuple[float, float, float]:
    """``dv_den`` of a gains block: d_v's denominator [a2, a1, a0] of (15), 3 non-negative numbers."""
    den = tuple(_vector(n.raw("dv_den", list(default) if default is not ... else ...), 3, n._p("dv_den"),
                        n.source).tolist())
    if any(x < 0 for x in den):
        raise n.err("dv_den", f"expected non-negative coefficients [a2, a1, a0], got {list(den)}")
    return den


def _parse_dataclass(n: _Node, cls):
    d = cls()
    kw = {}
    for f in cls.__dataclass_fields__:
        kw[f] = n.number(f, getattr(d, f), min=0.0)
    n.done()
    return cls(**kw)


def _parse_limits(n: _Node) -> Limits:
    d = Limits()
    tilt = n.number("max_tilt_deg", d.max_tilt_deg, min=1.0, max=89.0)
    rate = n.number("max_body_rate_rad_s", d.max_body_rate_rad_s, min=0.0, strict_min=True)
    geo = n.node("geofence")
    gmin = geo.vector("min", default=d.geofence_min.tolist())
    gmax = geo.vector("max", default=d.geofence_max.tolist())
    if np.any(gmax <= gmin):
        raise geo.err("max", f"expected every entry larger than geofence.min {gmin.tolist()}, got {gmax.tolist()}")
    geo.done()
    err = n.number("max_position_error_m", d.max_position_error_m, min=0.0, strict_min=True)
    warn = n.number("warn_position_error_m", min(d.warn_position_error_m, err), min=0.0, strict_min=True)
    if warn > err:
        raise n.err("warn_position_error_m", f"expected at most max_position_error_m = {err:g}, got {warn:g}")
    n.done()
    return Limits(tilt, rate, gmin, gmax, err, warn)


def _parse_trajectory(n: _Node) -> Trajectory:
    kind = n.string("type", choices=("setpoints", "hover", "circle", "figure8"))
    yaw_rate = n.number("yaw_rate", 0.0, min=-3.0, max=3.0)
    try:
        if kind in ("setpoints", "hover"):
            f = n.node("filter")
            bw = f.number("bandwidth_rad_s", 2.0, min=0.0, strict_min=True)
            order = f.integer("order", 5, min=5)
            f.done()
            if kind == "hover":
                pos = n.vector("position", default=[0.0, 0.0, 0.0])
                dur = n.number("duration_s", min=0.0, strict_min=True)
                n.done()
                return SetpointTrajectory([(0.0, pos)], bw, order, dur, yaw_rate)
            raw = n.raw("setpoints")
            if not isinstance(raw, list) or not raw:
                raise n.err("setpoints", f"expected a non-empty list of {{t, position}}, got {_show(raw)}")
            sps = []
            for i, item in enumerate(raw):
                sp = _Node(item, n._p(f"setpoints[{i}]"), n.source)
                t = sp.number("t", min=0.0)
                pos = sp.vector("position")
                sp.done()
                if sps and t <= sps[-1][0]:
                    raise sp.err("t", f"expected a time after the previous set point ({sps[-1][0]} s), got {t}")
                if not sps and t != 0.0:
                    raise sp.err("t", f"the first set point must be at t = 0, got {t}")
                sps.append((t, pos))
            dur = n.number("duration_s", min=0.0, strict_min=True)
            if dur < sps[-1][0]:
                raise n.err("duration_s", f"expected at least the last set-point time {sps[-1][0]}, got {dur}")
            n.done()
            return SetpointTrajectory(sps, bw, order, dur, yaw_rate)
        # the ramped closed paths share period, laps, depth and ramp
        common = dict(
            period=n.number("period_s", 8.0 if kind == "circle" else 10.0, min=0.5),
            laps=n.number("laps", 2.0, min=0.0, strict_min=True),
            z=n.number("z_m", 0.0),
            ramp_s=n.number("ramp_s", 3.0, min=0.1),
            yaw_rate=yaw_rate,
        )
        if kind == "circle":
            t = CircleTrajectory(radius=n.number("radius_m", 1.0, min=0.0, strict_min=True), **common)
        else:
            t = FigureEightTrajectory(length=n.number("length_m", 2.0, min=0.0, strict_min=True),
                                      width=n.number("width_m", 1.0, min=0.0, strict_min=True), **common)
        n.done()
        return t
    except ValueError as e:
        if isinstance(e, MissionError):
            raise
        raise MissionError(n.path, str(e), n.source) from e
