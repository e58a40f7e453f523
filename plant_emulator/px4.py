"""PX4's behaviour as a companion computer sees it over MAVLink, on top of a simulated vehicle: the
composition of the emulated PX4 modules, laid out as PX4 is.

Written from PX4's source (v1.14/v1.15) and docs/px4-facts.md. No sockets and no clocks here: the
server feeds decoded messages and the simulated time in, and sends out the encoded bytes produced.

Module map (each module's docstring names the PX4 source and the parameters it imitates):

==================================================  ===========================================================
:mod:`~plant_emulator.commander`                    commander: health checks, user mode intention, arming and
                                                    its refusals (throttle checks), RC override, auto-disarm
:mod:`~plant_emulator.commander_mode_util`          commander/ModeUtil: nav states / custom_mode, mode
                                                    requirements, vehicle_control_mode, base_mode flags
:mod:`~plant_emulator.commander_failsafe`           commander/failsafe: the failsafe state machine (manual
                                                    control loss, offboard loss and mode fallbacks)
:mod:`~plant_emulator.manual_control`               manual_control: input selection (COM_RC_IN_MODE), loss
                                                    (COM_RC_LOSS_T), stick gestures
:mod:`~plant_emulator.land_detector`                land_detector (MulticopterLandDetector), landed state
:mod:`~plant_emulator.mc_hover_thrust_estimator`    mc_hover_thrust_estimator: when the estimate is valid
:mod:`~plant_emulator.estimator`                    ekf2's outputs: IMU, attitude and position publication
                                                    rates, start-up
:mod:`~plant_emulator.flight_mode_manager`          flight_mode_manager + navigator: Hold/Takeoff/Land/RTL,
                                                    the manual tasks (Position, Altitude), offboard setpoints
:mod:`~plant_emulator.mc_pos_control`               mc_pos_control (PositionControl, TakeoffHandling)
:mod:`~plant_emulator.mc_att_control`               mc_att_control (attitude P, MC_*RATE_MAX, Stabilized's stick
                                                    attitude), the setpoint topics and what the vehicle gets
:mod:`~plant_emulator.motion_planning`              lib/motion_planning: jerk-limited velocity smoothing
:mod:`~plant_emulator.mavlink_main`                 mavlink instance: identity, framing, replies, mavlink_log
:mod:`~plant_emulator.mavlink_receiver`             mavlink_receiver: setpoints, commands, MANUAL_CONTROL,
                                                    target checks
:mod:`~plant_emulator.mavlink_streams`              mavlink streams: scheduler, message builders, intervals,
                                                    onboard and normal (GCS) stream sets
:mod:`~plant_emulator.mavlink_parameters`           parameters (lib/parameters) and the param protocol
:mod:`~plant_emulator.mavlink_mission`              mavlink_mission (an empty plan)
:mod:`~plant_emulator.px4_parameters`               the parameter table (name, type, default)
:mod:`~plant_emulator.uorb`                         the messages between the modules (msg/*.msg), topics
:mod:`~plant_emulator.mathlib`                      quaternion / Euler helpers, filters, hysteresis (lib/matrix,
                                                    lib/mathlib, lib/hysteresis)
:mod:`~plant_emulator.recorder`                     not PX4: the tests' record of heartbeats, setpoints, commands
:mod:`~plant_emulator.pilot`                        not PX4: a simulated pilot (a GCS with a joystick)
==================================================  ===========================================================

Two MAVLink instances, as PX4 SITL has: the onboard link (``-m onboard``, the companion's) and, with
``Px4Config.gcs_link``, the GCS link (normal mode, SITL's stream rates), each with its own streams,
receiver, sequence counter and replies; both drive the same commander. STATUSTEXTs go to both.

The simulated vehicle (:class:`plant_emulator.vehicle.Vehicle` or PX4 SITL's SIH twin) flies the rate
setpoint and thrust handed to it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from .actuators import thrust_n_to_normalized
from .commander import (
    MAIN_MODE,
    Commander,
    NavState,
    custom_mode_of,
    mode_name,
    nav_state_from_custom_mode,
)
from .estimator import Ekf2, EstimatorConfig
from .flight_mode_manager import FlightModeManager
from .land_detector import LANDED_IN_AIR, LANDED_LANDING, LANDED_ON_GROUND, LANDED_TAKEOFF, LandDetector
from .manual_control import ManualControl
from .mavlink_main import (
    EPS_T,
    MSG_ATTITUDE_QUATERNION,
    MSG_SET_ATTITUDE_TARGET,
    FrameEncoder,
    MavlinkLog,
    MavlinkOutput,
    crc_x25,
    mavlink,
)
from .mavlink_mission import MavlinkMissionManager
from .mavlink_parameters import MavlinkParametersManager, ParamStore
from .mavlink_receiver import MavlinkReceiver
from .mavlink_streams import (
    NORMAL_STREAM_RATES,
    ONBOARD_STREAM_RATES,
    ONBOARD_UNEMULATED_BUDGET,
    SITL_GCS_STREAM_RATES,
    MavlinkStreams,
)
from .mc_att_control import RateSetpointOutput, attitude_rates
from .mc_hover_thrust_estimator import HoverThrustEstimator
from .uorb import OffboardSetpoint, Sample

__all__ = [
    "LANDED_IN_AIR",
    "LANDED_LANDING",
    "LANDED_ON_GROUND",
    "LANDED_TAKEOFF",
    "MAIN_MODE",
    "MSG_ATTITUDE_QUATERNION",
    "MSG_SET_ATTITUDE_TARGET",
    "FrameEncoder",
    "MavlinkInstance",
    "NavState",
    "ParamStore",
    "Px4",
    "Px4Config",
    "Px4Status",
    "EstimatorConfig",
    "attitude_rates",
    "crc_x25",
    "custom_mode_of",
    "estimator_config",
    "mavlink",
    "mode_name",
    "nav_state_from_custom_mode",
]


@dataclass
class Px4Config:
    """Emulator settings that are not PX4 parameters.

    estimator_startup_s: EKF2's start-up time (simulated s), overriding the scenario's
        ``estimator.startup_s`` (None: the scenario's). Before it: no estimator output (ATTITUDE,
        ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ODOMETRY, GLOBAL_POSITION_INT, ALTITUDE), arming
        TEMPORARILY_REJECTED. An earlier attitude start of the scenario stays (clipped to it).
    local_z_offset_m: added to the reported local z (LOCAL_POSITION_NED, ODOMETRY, HOME x/y/z); PX4
        SITL shows +1.0..+1.6 m at rest; 0 reports the simulator's z (ground at the scenario's ground z).
    origin_lat_deg, origin_lon_deg, origin_alt_m: the EKF origin (default PX4 SITL's Zurich origin).
    control_hz: rate of the autopilot's own loop (state machine, land detector, built-in controller).
    max_stream_hz: upper limit of SET_MESSAGE_INTERVAL (the physics rate).
    flight_sw_version: (major, minor, patch) reported in AUTOPILOT_VERSION.
    accept_broadcast_commands: also accept COMMAND_LONG / COMMAND_INT with target_system 0. PX4 does
        not (``evaluate_target_ok`` wants its own system id except for REQUEST_AUTOPILOT_CAPABILITIES and
        REQUEST_PROTOCOL_VERSION), so the default is False: a client that works here works on PX4.
    gcs_link: run the second MAVLink instance, the GCS link (normal mode).
    gcs_sitl_rates: the GCS link's streams as PX4 SITL's start script sets them (50 Hz attitude, position,
        ATTITUDE_TARGET), else the bare normal-mode defaults.
    onboard_data_rate_bytes_s: the onboard link's data rate (PX4's MAV_x_RATE, B/s), the budget its streams
        share (:mod:`plant_emulator.mavlink_streams`); None: unlimited (SITL's UDP links, -r 4000000).
    """

    estimator_startup_s: float | None = None
    local_z_offset_m: float = 0.0
    origin_lat_deg: float = 47.397742
    origin_lon_deg: float = 8.545594
    origin_alt_m: float = 488.0
    control_hz: float = 250.0
    max_stream_hz: float = 1000.0
    flight_sw_version: tuple[int, int, int] = (1, 15, 2)
    accept_broadcast_commands: bool = False
    gcs_link: bool = False
    gcs_sitl_rates: bool = True
    onboard_data_rate_bytes_s: float | None = None


@dataclass
class MavlinkInstance:
    """One MAVLink instance (``Mavlink`` of mavlink_main.cpp): its name ("onboard", "gcs"), PX4's instance id
    (SITL starts the GCS link first: 0, the onboard link 1), its sending side, streams, receiver and the
    datagrams produced but not yet taken by the server."""

    name: str
    instance_id: int
    out: MavlinkOutput
    streams: MavlinkStreams
    receiver: MavlinkReceiver
    params_manager: MavlinkParametersManager
    pending: list[tuple[int, bytes]]


@dataclass(frozen=True)
class Px4Status:
    """A snapshot of the autopilot state.

    mode: name of the reported nav state (HOLD, OFFBOARD, LAND, ...); user_mode: the user intention
    (differs from mode during a failsafe); altitude_m: height above the ground (m, up positive);
    manual_control: a pilot's sticks are present (commander's manual control check).
    """

    t: float
    mode: str
    nav_state: int
    custom_mode: int
    user_mode: str
    armed: bool
    landed_state: int
    failsafe: bool
    ready: bool
    altitude_m: float
    position_ned: tuple[float, float, float]
    velocity_ned: tuple[float, float, float]
    thrust: float
    offboard_age_s: float
    manual_control: bool = False


class Px4:
    """PX4 emulation around a simulated vehicle.

    Args:
        vehicle: the simulated airframe (its scenario gives MPC_THR_HOVER and THR_MDL_FAC).
        params: overrides of parameter defaults, ``{"COM_OBL_RC_ACT": 4, ...}`` (unknown names raise
            KeyError).
        config: emulator settings.
        stream_suppressed: ``f(stream_name, t) -> bool`` for sensor dropout windows.

    The server drives it: :meth:`handle` for each received message, :meth:`on_time` at each event
    instant (returns the datagrams due, each as ``(msgid, bytes)``), :meth:`next_event_time` for the
    scheduler, :meth:`take_outbox` for replies produced by :meth:`handle`.

    The modules are attributes: :attr:`commander`, :attr:`manual_control`, :attr:`land` (land detector),
    :attr:`ekf` (the estimator's outputs), :attr:`flight` (flight mode manager), :attr:`output` (rate
    setpoint and thrust to the vehicle), :attr:`streams`, :attr:`receiver` (the onboard link's),
    :attr:`links` (the MAVLink instances by name), :attr:`params` (with the vehicle's own PX4 parameters,
    :attr:`vehicle_params`).

    ``recorder``: a :class:`plant_emulator.recorder.Recorder` (onboard HEARTBEATs and SET_ATTITUDE_TARGETs,
    every link's commands), or None.
    """

    def __init__(self, vehicle: Any, params: Mapping[str, float] | None = None,
                 config: Px4Config | None = None,
                 stream_suppressed: Callable[[str, float], bool] | None = None, recorder: Any = None) -> None:
        self.vehicle = vehicle
        self.scenario = vehicle.scenario
        self.config = cfg = config or Px4Config()
        self.recorder = recorder
        self.mavlink_log = MavlinkLog()
        self.mavlink_out = out = MavlinkOutput(self.mavlink_log)
        self.mav = out.mav
        self.enc = out.enc
        self.params = ParamStore()
        act = self.scenario.actuator
        self.params.set("THR_MDL_FAC", act.thr_mdl_fac)
        self.params.set("MPC_THR_HOVER", float(thrust_n_to_normalized(self.scenario.hover_thrust_n, act)))
        #: the vehicle's own PX4 parameters (empty for the generic vehicle)
        self.vehicle_params = self._register_vehicle_params()
        for k, v in (params or {}).items():
            self.params.set(str(k), v)
        self._ground_z = float(self.scenario.ground.z)
        self.ekf = Ekf2(estimator_config(self.scenario, cfg.estimator_startup_s))
        self._m: Sample | None = None
        self._m_k = -1.0
        self.dt_ctrl = 1.0 / float(cfg.control_hz)
        self._next_tick = 0.0
        self._last_tick_t = 0.0
        self.counters: dict[str, int] = {"rx": 0, "setpoints": 0, "setpoints_ignored": 0, "commands": 0,
                                         "bad_messages": 0}
        # the modules
        self.land = LandDetector()
        self.hover_thrust = HoverThrustEstimator()
        self.output = RateSetpointOutput(vehicle, self.params)
        self.manual_control = ManualControl(self.params, self._on_action_request)
        self.commander = Commander(self.params, self.land, out, self.ready, self.measure,
                                   on_enter_nav=self._enter_nav, on_armed=self._on_armed,
                                   on_disarmed=self._on_disarmed, manual_control=self.manual_control)
        self.flight = FlightModeManager(self.params, self.land, self.output, self._ground_z,
                                        self.commander.takeoff_complete, manual_control=self.manual_control)
        self.links: dict[str, MavlinkInstance] = {}
        onboard = self._add_link("onboard", 1, out, ONBOARD_STREAM_RATES)
        if cfg.gcs_link:
            rates = dict(NORMAL_STREAM_RATES)
            if cfg.gcs_sitl_rates:
                rates.update(SITL_GCS_STREAM_RATES)
            self._add_link("gcs", 0, MavlinkOutput(self.mavlink_log), rates)
        self.streams = onboard.streams
        self.streams.suppressed = stream_suppressed
        self.receiver = onboard.receiver
        self.params_manager = onboard.params_manager
        self.vehicle.command_rates((0.0, 0.0, 0.0), 0.0)

    def _add_link(self, name: str, instance_id: int, out: MavlinkOutput, rates: Mapping[str, float]) -> MavlinkInstance:
        """A MAVLink instance with its streams, parameter / mission protocol and receiver."""
        cfg = self.config
        rec = self.recorder
        streams = MavlinkStreams(out, self.params, self.commander, self.land, self.output, self.ekf,
                                 lambda: self.vehicle.t, loop_dt=self.dt_ctrl, max_stream_hz=cfg.max_stream_hz,
                                 ground_z=self._ground_z, local_z_offset_m=cfg.local_z_offset_m,
                                 origin=(cfg.origin_lat_deg, cfg.origin_lon_deg, cfg.origin_alt_m),
                                 flight_sw_version=cfg.flight_sw_version, rates=rates,
                                 on_heartbeat=rec.heartbeat if rec is not None and name == "onboard" else None,
                                 data_rate_bytes_s=cfg.onboard_data_rate_bytes_s if name == "onboard" else None,
                                 budget_extra=ONBOARD_UNEMULATED_BUDGET if name == "onboard" else ())
        params_manager = MavlinkParametersManager(self.params, out)
        receiver = MavlinkReceiver(out, self.params, self.commander, streams, params_manager,
                                   MavlinkMissionManager(out), self._on_offboard_setpoint,
                                   local_z_offset_m=cfg.local_z_offset_m,
                                   accept_broadcast_commands=cfg.accept_broadcast_commands, counters=self.counters,
                                   manual_control=self.manual_control, instance_id=instance_id, link=name,
                                   recorder=rec.message if rec is not None else None)
        link = MavlinkInstance(name, instance_id, out, streams, receiver, params_manager, [])
        self.links[name] = link
        return link

    # ---------------------------------------------------------------------------------------------
    # State
    # ---------------------------------------------------------------------------------------------
    @property
    def armed(self) -> bool:
        return self.commander.armed

    @property
    def failsafe(self) -> bool:
        return self.commander.failsafe

    @property
    def user_nav(self) -> int:
        return self.commander.user_nav

    @property
    def nav_state(self) -> int:
        """The reported navigation state (the failsafe's while one is active)."""
        return self.commander.nav_state

    @property
    def mode(self) -> str:
        return mode_name(self.commander.nav_state)

    @property
    def landed_state(self) -> int:
        """EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE_*)."""
        return self.land.landed_state

    @property
    def home(self) -> tuple[float, float, float] | None:
        return self.commander.home

    @property
    def stream_suppressed(self) -> Callable[[str, float], bool] | None:
        """``f(stream_name, t) -> bool``: streams to drop (sensor dropout windows)."""
        return self.streams.suppressed

    @stream_suppressed.setter
    def stream_suppressed(self, fn: Callable[[str, float], bool] | None) -> None:
        self.streams.suppressed = fn

    def ready(self, t: float | None = None) -> bool:
        """The emulated estimator is ready: EKF2 has started, its position is valid."""
        return self.ekf.position_valid(self.vehicle.t if t is None else t)

    def offboard_available(self, t: float) -> bool:
        """offboardCheck: a proof of life younger than COM_OF_LOSS_T."""
        return self.commander.offboard_available(t)

    def can_run(self, nav: int, t: float) -> bool:
        """Whether a mode's requirements are met now."""
        return self.commander.can_run(nav, t)

    def request_nav(self, nav: int, t: float) -> bool:
        """Change the user's mode (UserModeIntention::change)."""
        return self.commander.request_nav(nav, t)

    def arm(self, t: float) -> int:
        """Arm (MAV_RESULT)."""
        return self.commander.arm(t)

    def disarm(self, t: float, forced: bool = False, reason: str = "external command") -> int:
        """Disarm (MAV_RESULT): refused in flight unless forced."""
        return self.commander.disarm(t, forced=forced, reason=reason)

    def status(self) -> Px4Status:
        """Snapshot; positions are the vehicle's true state (reading it draws no sensor noise, so
        calling this from another thread never changes a run)."""
        st = self.vehicle.state
        t = st.t
        cmd = self.commander
        nav = cmd.nav_state
        p = tuple(float(c) for c in st.position)
        v = tuple(float(c) for c in st.velocity)
        return Px4Status(t=t, mode=mode_name(nav), nav_state=nav, custom_mode=custom_mode_of(nav),
                         user_mode=mode_name(cmd.user_nav), armed=cmd.armed, landed_state=self.land.landed_state,
                         failsafe=cmd.failsafe, ready=self.ready(t), altitude_m=self._ground_z - p[2],
                         position_ned=p, velocity_ned=v, thrust=self.output.thrust01,  # type: ignore[arg-type]
                         offboard_age_s=t - cmd.last_proof_of_life, manual_control=cmd.manual_control_present(t))

    def measure(self) -> Sample:
        """The vehicle's measurement at the current simulated time (read once per instant)."""
        veh = self.vehicle
        k = veh.t
        if self._m is None or k != self._m_k:
            mm = veh.measure()
            p, v, q, w, f, a = (mm.position.tolist(), mm.velocity.tolist(), mm.quaternion.tolist(),
                                mm.body_rates.tolist(), mm.specific_force_body.tolist(), mm.acceleration_ned.tolist())
            self._m = Sample(mm.t, (p[0], p[1], p[2]), (v[0], v[1], v[2]), (q[0], q[1], q[2], q[3]),
                             (w[0], w[1], w[2]), (f[0], f[1], f[2]), (a[0], a[1], a[2]), bool(mm.landed))
            self._m_k = k
        return self._m

    # ---------------------------------------------------------------------------------------------
    # Messages
    # ---------------------------------------------------------------------------------------------
    def handle(self, msg: Any, t: float, link: str = "onboard") -> None:
        """Process one decoded MAVLink message received on a link at simulated time t. Never raises on bad
        content (malformed or absurd values are counted and ignored)."""
        self.links[link].receiver.handle(msg, t)

    def take_outbox(self, link: str = "onboard") -> list[tuple[int, bytes]]:
        """A link's replies produced by :meth:`handle` / state changes since the last call (and, for a link
        other than the onboard one, its telemetry produced by :meth:`on_time`)."""
        ln = self.links[link]
        if link == "onboard":
            return ln.out.take()
        out = ln.pending + ln.out.take()
        ln.pending = []
        return out

    def statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        """Queue a STATUSTEXT (truncated to 50 characters)."""
        self.mavlink_out.statustext(text, severity)

    @property
    def aq_interval(self) -> float:
        """Current ATTITUDE_QUATERNION interval (s; 0 = disabled): the lockstep sync period."""
        return self.streams.aq_interval

    def stream_interval(self, name_or_id: str | int) -> float:
        """Current interval (s) of a stream by name or message id (0 = disabled)."""
        return self.streams.stream_interval(name_or_id)

    def set_stream_rate(self, name_or_id: str | int, hz: float) -> None:
        """Set a stream's rate directly (Hz; 0 disables; capped at config.max_stream_hz)."""
        self.streams.set_stream_rate(name_or_id, hz)

    # ---------------------------------------------------------------------------------------------
    # Wiring between the modules
    # ---------------------------------------------------------------------------------------------
    def _register_vehicle_params(self) -> tuple[str, ...]:
        """The simulated vehicle's PX4 parameters (``vehicle.px4_params()``: the SIH twin's SIH_*,
        MC_*RATE_*, IMU_*, CA_*): those not already in the store are added with the vehicle's values
        and types, and every change of any of them (PARAM_SET, ``params=``, ``--param``) is passed to
        ``vehicle.set_px4_param``, as PX4's modules apply ``parameter_update``: setting MC_ROLLRATE_P
        changes the rate loop. A vehicle without ``px4_params`` (the generic one) has none."""
        get = getattr(self.vehicle, "px4_params", None)
        setter = getattr(self.vehicle, "set_px4_param", None)
        if get is None or setter is None:
            return ()
        names: list[str] = []
        for name, (typ, value) in dict(get()).items():
            if name not in self.params:
                self.params.add(str(name), int(typ), float(value))
            names.append(str(name))

        def apply(name: str, value: float | int) -> None:
            setter(name, float(value))

        self.params.subscribe(names, apply)
        return tuple(names)

    def _enter_nav(self, nav: int, prev: int, t: float) -> None:
        self.flight.enter(nav, prev, self.measure())

    def _on_armed(self, t: float, nav: int) -> None:
        self.output.start()
        fl = self.flight
        fl.pc.reset()
        if nav == NavState.OFFBOARD:
            sp = fl.offboard_sp
            if sp is not None and sp.kind == "rates":
                fl.apply_rate_setpoint(sp, self.measure)
        else:
            fl.enter(nav, nav, self.measure())
        for ln in self.links.values():
            ln.streams.send_home(t)

    def _on_disarmed(self) -> None:
        self.flight.offboard_sp = None
        self.output.stop()

    def _on_action_request(self, action: int, t: float) -> None:
        self.commander.execute_action_request(action, t)

    def _on_offboard_setpoint(self, sp: OffboardSetpoint, t: float) -> None:
        cmd = self.commander
        self.flight.on_offboard_setpoint(sp, cmd.nav_state, cmd.armed, self.measure)

    # ---------------------------------------------------------------------------------------------
    # Time
    # ---------------------------------------------------------------------------------------------
    def next_event_time(self) -> float:
        """The next simulated time at which :meth:`on_time` has something to do."""
        t = min(self._next_tick, self.streams.next_stream_t, self.ekf.next_sample_time())
        for ln in self.links.values():
            if ln.streams.next_stream_t < t:
                t = ln.streams.next_stream_t
        return t

    def on_time(self, t: float) -> list[tuple[int, bytes]]:
        """Run everything due at simulated time t; return the datagrams to send, in order (outbox
        first, then telemetry; ATTITUDE_QUATERNION last of its instant). The estimator publishes first,
        then the modules run, then the streams send."""
        self.ekf.update(t, self.measure)
        if t >= self._next_tick - EPS_T:
            dt = t - self._last_tick_t if t > self._last_tick_t else self.dt_ctrl
            self._last_tick_t = t
            self._tick(t, min(dt, 0.1))
            # the next tick on the loop's grid, k * dt (adding dt at each tick drifted off the grid by ~1e-9 s
            # after 500 s, past the server's tolerance: the clock then stopped at that instant)
            k = math.floor(t / self.dt_ctrl + 1e-6) + 1
            self._next_tick = k * self.dt_ctrl
        out = self.mavlink_out.take()
        if t >= self.streams.next_stream_t - EPS_T:
            self.streams.emit(t, out)
        for name, ln in self.links.items():
            if name != "onboard":
                ln.pending.extend(ln.out.take())
                if t >= ln.streams.next_stream_t - EPS_T:
                    ln.streams.emit(t, ln.pending)
        return out

    def _tick(self, t: float, dt: float) -> None:
        """One cycle of the autopilot's modules: commander's failsafes, the flight task and controllers,
        the land detector, then commander's take-off / landing bookkeeping and auto-disarm."""
        m = self.measure()
        cmd = self.commander
        land = self.land
        self.manual_control.update(t)
        cmd.update_failsafes(t)
        nav = cmd.nav_state
        climb_rate_mode = False
        in_descend = False
        if cmd.armed:
            climb_rate_mode, in_descend = self.flight.update(t, dt, m, nav, cmd.home, self.measure,
                                                             cmd.flags.manual_control_signal_lost)
        else:
            self.flight.update_disarmed(nav, m)
        was_landed = land.landed
        hte = self.hover_thrust
        hte.update(t, cmd.armed, was_landed, self._ground_z - m.pos[2])
        land.update(t, self.params, self.output.thrust01 if cmd.armed else 0.0, m.vel, m.rates, climb_rate_mode,
                    in_descend, hte.last_valid_t)
        if not cmd.armed:
            land.force_landed()
        takeoff, landing = self.flight.setpoint_kind(nav)
        land.update_landed_state(takeoff, landing)
        cmd.update_land_detected(t, was_landed)



def estimator_config(scenario: Any, startup_s: float | None = None) -> EstimatorConfig:
    """The estimator timing of a scenario (its ``estimator`` block; the defaults without one), with an
    optional start-up override."""
    est = getattr(scenario, "estimator", None)
    if est is None:
        cfg = EstimatorConfig()
    else:
        cfg = EstimatorConfig(startup_s=float(est.startup_s), attitude_startup_s=est.attitude_startup_s,
                              imu_hz=float(est.imu_hz), position_every_n_imu=est.position_every_n_imu)
    return cfg if startup_s is None else cfg.with_startup(startup_s)
