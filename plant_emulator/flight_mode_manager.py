"""PX4's flight_mode_manager (``src/modules/flight_mode_manager``: FlightTaskAuto, FlightTaskDescend, and the
manual tasks FlightTaskManualAltitude(SmoothVel), FlightTaskManualPosition, FlightTaskManualAcceleration
with ``tasks/Utility`` Sticks, StickYaw, StickTiltXY, StickAccelerationXY) with the navigator's Takeoff /
Loiter / Land / RTL behaviour it follows (``src/modules/navigator``), condensed: per navigation state, the
setpoint the built-in cascade of :mod:`plant_emulator.mc_pos_control` flies, and the offboard setpoints
(rates, attitude, local position) while in OFFBOARD.

Auto modes:

* Hold (AUTO_LOITER): the position where Hold was entered; on the ground the motors idle.
* Takeoff: climb at MPC_TKO_SPEED to MIS_TAKEOFF_ALT above home, then Hold.
* Land / Descend / Precland: the entry x, y; descent at MPC_Z_V_AUTO_DN above MPC_LAND_ALT1,
  MPC_LAND_SPEED below MPC_LAND_ALT2, linear in between.
* RTL: fly home at MPC_XY_CRUISE at the current altitude, then land.
* "If maybe_landed, mc_pos_control goes into idle" (except in Takeoff).

Offboard: rate setpoints go straight to the rate controller (an ignored yaw rate holds the measured
rate), attitude setpoints through mc_att_control, local setpoints through mc_pos_control.

Manual modes (the pilot's manual_control_setpoint, :mod:`plant_emulator.manual_control`):

* Sticks (``Sticks::checkAndUpdateStickInputs``): pitch, roll, -throttle, yaw in [-1, 1], each through
  ``expo_deadzone`` (MPC_XY_MAN_EXPO, MPC_Z_MAN_EXPO, MPC_YAW_EXPO; deadzone MPC_HOLD_DZ); without valid
  input the task cannot run: PX4's flight_mode_manager then publishes an empty setpoint and
  mc_pos_control flies its failsafe setpoint, zero velocity ("Failsafe: stop and wait").
* Vertical (FlightTaskManualAltitude): the stick gives a climb or sink rate up to MPC_Z_VEL_MAX_UP /
  MPC_Z_VEL_MAX_DN; the altitude is locked when the stick is centred and |vz| < MPC_HOLD_MAX_Z. With
  MPC_POS_MODE 4 (the default; FlightTaskManualAltitudeSmoothVel) the rate goes through
  :class:`~plant_emulator.motion_planning.ManualVelocitySmoothingZ` (MPC_JERK_MAX, MPC_ACC_UP_MAX,
  MPC_ACC_DOWN_MAX), which locks the altitude when it has stopped. The task wants to take off with the
  throttle stick above 65 %.
* Yaw (StickYaw): the yaw stick gives a yaw rate up to MPC_MAN_Y_MAX, filtered with MPC_MAN_Y_TAU; the
  heading is held when the rate is zero.
* Horizontal, Position mode: MPC_POS_MODE 4 (FlightTaskManualAcceleration, StickAccelerationXY): the sticks
  give an acceleration (2 MPC_ACC_HOR at full stick) against a drag that limits the speed to MPC_VEL_MANUAL
  and brakes harder with the sticks centred, jerk-limited by MPC_JERK_MAX and tilt-limited, integrated into
  a velocity setpoint; the position is locked once that velocity setpoint is zero. MPC_POS_MODE 0
  (FlightTaskManualPosition): the sticks give the velocity (MPC_VEL_MANUAL at full stick, MPC_VEL_MAN_SIDE /
  _BACK), and the position is locked with the sticks centred and the speed below MPC_HOLD_MAX_XY. (MPC_POS_MODE
  3, ManualPositionSmoothVel, is not emulated: it flies as 4.) The sticks are rotated into the heading.
* Horizontal, Altitude mode (StickTiltXY): the sticks give an acceleration up to g tan(MPC_MAN_TILT_MAX).
* Take-off and idle on the ground: :class:`~plant_emulator.mc_pos_control.TakeoffHandling`; while it is
  before its ramp-up the task is re-activated each cycle (FlightModeManager: the setpoints follow the
  vehicle on the ground).
* Stabilized / Manual: mc_att_control's attitude from the sticks
  (:class:`~plant_emulator.mc_att_control.ManualAttitude`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from .commander_mode_util import CLIMB_RATE_MODES, NavState
from .land_detector import LandDetector
from .manual_control import ManualControl
from .mathlib import AlphaFilter, SlewRate, constrain, euler, expo_deadzone, quat_from_yaw, sqrt_linear, wrap_pi
from .mavlink_parameters import ParamStore
from .mc_att_control import ManualAttitude, RateSetpointOutput, attitude_rates
from .mc_pos_control import IDLE_THRUST, PositionControl, TakeoffHandling, TakeoffState
from .motion_planning import ManualVelocitySmoothingZ
from .uorb import OffboardSetpoint, Sample

__all__ = ["FlightModeManager", "ManualTask", "StickAccelerationXY", "Sticks"]

#: Nav states whose position setpoint is a landing one (EXTENDED_SYS_STATE: LANDING).
_LANDING_NAVS = (NavState.AUTO_LAND, NavState.DESCEND, NavState.AUTO_PRECLAND)
#: Nav states flown by a manual position / altitude task.
_MANUAL_POSITION_NAVS = (NavState.POSCTL, NavState.ALTCTL)
#: Nav states flown by mc_att_control's stick attitude.
_STABILIZED_NAVS = (NavState.STAB, NavState.MANUAL)
_EPS = 1.1920929e-07  # FLT_EPSILON
_G = 9.81
_NAN = math.nan

Vec = list[float]


def _rotate_heading(v: tuple[float, float], yaw: float, yaw_sp: float) -> tuple[float, float]:
    """Sticks::rotateIntoHeadingFrameXY: into the local frame by the yaw setpoint (the yaw without one)."""
    a = yaw_sp if math.isfinite(yaw_sp) else yaw
    c, s = math.cos(a), math.sin(a)
    return c * v[0] - s * v[1], s * v[0] + c * v[1]


def _limit_unit(v: tuple[float, float]) -> tuple[float, float]:
    """Sticks::limitStickUnitLengthXY."""
    n = math.hypot(v[0], v[1])
    return (v[0] / n, v[1] / n) if n > 1.0 else v


def _sign(x: float) -> int:
    return (x > 0) - (x < 0)


class Sticks:
    """Sticks: the stick positions (pitch, roll, -throttle, yaw) and their expo / deadzone versions."""

    def __init__(self) -> None:
        self.positions = [0.0, 0.0, 0.0, 0.0]
        self.expo = [0.0, 0.0, 0.0, 0.0]
        self.available = False
        self._generation = -1

    def update(self, p: ParamStore, mc: ManualControl | None, manual_control_lost: bool) -> bool:
        """checkAndUpdateStickInputs: True if valid stick input is available."""
        if mc is not None and mc.generation != self._generation:
            self._generation = mc.generation
            sp = mc.setpoint
            pos = [sp.pitch, sp.roll, -sp.throttle, sp.yaw]
            self.positions = pos
            dz = p.get("MPC_HOLD_DZ", 0.1)
            xy, z, yaw = p.get("MPC_XY_MAN_EXPO", 0.6), p.get("MPC_Z_MAN_EXPO", 0.6), p.get("MPC_YAW_EXPO", 0.6)
            self.expo = [expo_deadzone(pos[0], xy, dz), expo_deadzone(pos[1], xy, dz), expo_deadzone(pos[2], z, dz),
                         expo_deadzone(pos[3], yaw, dz)]
            self.available = sp.valid and all(math.isfinite(c) for c in pos)
        elif manual_control_lost:
            self.available = False
        if not self.available:
            self.positions = [0.0, 0.0, 0.0, 0.0]
            self.expo = [0.0, 0.0, 0.0, 0.0]
        return self.available


class StickAccelerationXY:
    """StickAccelerationXY (module docstring): sticks -> horizontal acceleration, velocity and position
    lock."""

    def __init__(self) -> None:
        self.pos_sp: tuple[float, float] = (_NAN, _NAN)
        self.vel_sp: tuple[float, float] = (0.0, 0.0)
        self.acc_sp: tuple[float, float] = (0.0, 0.0)
        self._acc_prev: tuple[float, float] = (0.0, 0.0)
        self._slew = (SlewRate(), SlewRate())
        self._brake_boost = AlphaFilter(1.0)

    def reset(self, vel: tuple[float, float], acc: tuple[float, float] | None) -> None:
        """activate: position unlocked, velocity and acceleration from the last setpoint (or state)."""
        self.pos_sp = (_NAN, _NAN)
        if all(math.isfinite(c) for c in vel):
            self.vel_sp = vel
        if acc is not None and all(math.isfinite(c) for c in acc):
            self._slew[0].value, self._slew[1].value = acc

    def generate(self, p: ParamStore, stick: tuple[float, float], yaw: float, yaw_sp: float,
                 pos: tuple[float, float, float], vel_sp_fb: tuple[float, float], dt: float,
                 tilt_limit: float) -> None:
        v_man = p.get("MPC_VEL_MANUAL", 10.0)
        vel_sc = v_man
        acc_sc = p.get("MPC_ACC_HOR", 3.0) * (vel_sc / v_man) * 2.0  # "because of drag the average is half"
        sx, sy = _limit_unit(stick)
        side, back = p.get("MPC_VEL_MAN_SIDE", -1.0), p.get("MPC_VEL_MAN_BACK", -1.0)
        if side >= 0.0:
            sy *= side / v_man
        if back >= 0.0 and sx < 0.0:
            sx *= back / v_man
        sx, sy = _rotate_heading((sx, sy), yaw, yaw_sp)
        ax, ay = sx * acc_sc, sy * acc_sc
        # drag limits the speed and brakes
        bb = self._brake_boost
        bb.set_parameters(dt, 0.8)
        bb.update(max(2.0, math.sqrt(v_man)) if sx * sx + sy * sy < _EPS else 1.0)
        coeff = acc_sc / vel_sc * bb.state
        vx, vy = self.vel_sp
        vn = math.hypot(vx, vy)
        sq = sqrt_linear(vn)
        ux, uy = (vx / vn, vy / vn) if vn > 0 else (0.0, 0.0)
        brake = constrain(bb.state - 1.0, 0.0, 1.0)  # interpolate(state, 1, 2, 0, 1)
        dx = coeff * (brake * ux * sq + (1 - brake) * vx)
        dy = coeff * (brake * uy * sq + (1 - brake) * vy)
        px, py = self._acc_prev
        if ((ax * ax + ay * ay < _EPS or _sign(px) != _sign(ax) or _sign(py) != _sign(ay))
                and vx * vx + vy * vy < (dx * dx + dy * dy) * dt * dt):
            dx = dy = 0.0
            vx = vy = 0.0
        ax -= dx
        ay -= dy
        # jerk limit: each axis' slew rate scaled by the direction of the change
        jx, jy = ax - px, ay - py
        jn = math.hypot(jx, jy)
        jerk = p.get("MPC_JERK_MAX", 8.0)
        self._slew[0].slew_rate = abs(jx / jn) * jerk if jn > 0 else 0.0
        self._slew[1].slew_rate = abs(jy / jn) * jerk if jn > 0 else 0.0
        ax = self._slew[0].update(ax, dt)
        ay = self._slew[1].update(ay, dt)
        # tilt limit of the take-off status
        an = math.hypot(ax, ay)
        amax = math.tan(tilt_limit) * _G
        if an > amax:
            ax *= amax / an
            ay *= amax / an
        vx += ax * dt
        vy += ay * dt
        # lockPosition
        moving = vx * vx + vy * vy > _EPS
        locked = math.isfinite(self.pos_sp[0])
        if not moving and not locked:
            self.pos_sp = (pos[0], pos[1])
        if moving and locked:
            self.pos_sp = (_NAN, _NAN)
            if all(math.isfinite(c) for c in vel_sp_fb):
                vx, vy = vel_sp_fb
        self.vel_sp = (vx, vy)
        self.acc_sp = (ax, ay)
        self._acc_prev = (ax, ay)


class ManualTask:
    """FlightTaskManualAltitude and its children for one manual mode (module docstring).

    ``nav`` POSCTL or ALTCTL; ``pos_mode`` MPC_POS_MODE (4: smoothed vertical + StickAccelerationXY, 0: plain
    vertical + velocity sticks). Its setpoint: :attr:`pos_sp`, :attr:`vel_sp`, :attr:`acc_sp` (NaN: not set),
    :attr:`yaw_sp` (NaN: not held), :attr:`yawspeed_sp`, :attr:`want_takeoff`.
    """

    def __init__(self, nav: int, pos_mode: int) -> None:
        self.nav = nav
        self.smooth = pos_mode != 0
        self.pos_sp: Vec = [_NAN, _NAN, _NAN]
        self.vel_sp: Vec = [_NAN, _NAN, _NAN]
        self.acc_sp: Vec = [0.0, 0.0, _NAN]
        self.yaw_sp = _NAN
        self.yawspeed_sp = 0.0
        self.want_takeoff = False
        self._yawspeed_filter = AlphaFilter()
        self._tilt_filter = (AlphaFilter(), AlphaFilter())
        self._smoothing = ManualVelocitySmoothingZ()
        self._xy = StickAccelerationXY()

    def activate(self, p: ParamStore, m: Sample, last_vel: tuple[float, float, float] | None = None,
                 last_acc: tuple[float, float, float] | None = None,
                 last_pos_z: float = _NAN) -> None:
        """activate(last_setpoint): setpoints from the vehicle's state (or the last task's setpoint)."""
        self.pos_sp = [_NAN, _NAN, m.pos[2]]
        self.vel_sp = [_NAN, _NAN, 0.0]
        self.acc_sp = [0.0, 0.0, _NAN]
        self.yaw_sp = _NAN
        self.yawspeed_sp = 0.0
        lv = last_vel if last_vel is not None else (_NAN, _NAN, _NAN)
        la = last_acc if last_acc is not None else (_NAN, _NAN, _NAN)
        if self.smooth:
            self._smoothing.reset(la[2] if math.isfinite(la[2]) else 0.0,
                                  lv[2] if math.isfinite(lv[2]) else m.vel[2],
                                  last_pos_z if math.isfinite(last_pos_z) else m.pos[2])
        if self.nav == NavState.POSCTL:
            if self.smooth:
                vxy = (lv[0], lv[1]) if math.isfinite(lv[0]) and math.isfinite(lv[1]) else (m.vel[0], m.vel[1])
                self._xy.reset(vxy, (la[0], la[1]))
            else:
                self.pos_sp[0], self.pos_sp[1] = m.pos[0], m.pos[1]
                self.vel_sp[0] = self.vel_sp[1] = 0.0

    def reactivate(self, p: ParamStore, m: Sample) -> None:
        """FlightTask::reActivate: activate again, keeping the vertical velocity setpoint."""
        self.activate(p, m, (_NAN, _NAN, self.vel_sp[2]))

    def update(self, p: ParamStore, m: Sample, dt: float, sticks: Sticks, vel_sp_fb: list[float | None],
               tilt_limit: float) -> None:
        """One cycle of the task (update)."""
        yaw = euler(m.q)[2]
        st_e = sticks.expo
        # _scaleSticks: the vertical rate
        up, down = p.get("MPC_Z_VEL_MAX_UP", 3.0), p.get("MPC_Z_VEL_MAX_DN", 1.5)
        vz_target = (down if sticks.positions[2] > 0.0 else up) * st_e[2]
        self.vel_sp[2] = vz_target
        if self.nav == NavState.POSCTL and not self.smooth:
            self._scale_sticks_xy(p, st_e, yaw)
        # StickYaw
        f = self._yawspeed_filter
        f.set_parameters(dt, p.get("MPC_MAN_Y_TAU", 0.08))
        self.yawspeed_sp = f.update(st_e[3] * math.radians(p.get("MPC_MAN_Y_MAX", 150.0)))
        if abs(self.yawspeed_sp) > _EPS:
            self.yaw_sp = _NAN
        elif not math.isfinite(self.yaw_sp):
            self.yaw_sp = yaw
        # StickTiltXY (Altitude mode's horizontal acceleration)
        tilt = math.radians(constrain(p.get("MPC_MAN_TILT_MAX", 35.0), 0.0, 89.0))
        amax = constrain(math.tan(tilt), 0.02, 3.0) * _G
        sx, sy = _limit_unit((sticks.positions[0], sticks.positions[1]))
        tau = p.get("MC_MAN_TILT_TAU", 0.0)
        fx, fy = self._tilt_filter
        fx.set_parameters(dt, tau)
        fy.set_parameters(dt, tau)
        sx, sy = _rotate_heading((fx.update(sx), fy.update(sy)), yaw, self.yaw_sp)
        self.acc_sp[0], self.acc_sp[1] = sx * amax, sy * amax
        # _updateAltitudeLock (no distance sensor: altitude relative to the local origin)
        brake = abs(st_e[2]) <= _EPS
        hold_z = p.get("MPC_HOLD_MAX_Z", 0.6)
        stopped = hold_z < _EPS or abs(m.vel[2]) < hold_z
        if brake and stopped and not math.isfinite(self.pos_sp[2]):
            self.pos_sp[2] = m.pos[2]
        elif not (math.isfinite(self.pos_sp[2]) and brake):
            self.pos_sp[2] = _NAN
        if self.smooth:
            sm = self._smoothing
            sm.trajectory.max_jerk = p.get("MPC_JERK_MAX", 8.0)
            sm.max_accel_up, sm.max_vel_up = p.get("MPC_ACC_UP_MAX", 4.0), up
            sm.max_accel_down, sm.max_vel_down = p.get("MPC_ACC_DOWN_MAX", 3.0), down
            fbz = vel_sp_fb[2]
            sm.vel_sp_feedback = fbz if fbz is not None else _NAN
            sm.position_estimate = m.pos[2]
            sm.update(dt, vz_target)
            self.acc_sp[2] = sm.state.a
            self.vel_sp[2] = sm.state.v
            self.pos_sp[2] = sm.position_setpoint_locked
        if self.nav == NavState.POSCTL:
            if self.smooth:
                fb = (vel_sp_fb[0], vel_sp_fb[1])
                fb_xy = (fb[0], fb[1]) if fb[0] is not None and fb[1] is not None else (_NAN, _NAN)
                xy = self._xy
                xy.generate(p, (st_e[0], st_e[1]), yaw, self.yaw_sp, m.pos, fb_xy, dt, tilt_limit)  # type: ignore[arg-type]
                self.pos_sp[0], self.pos_sp[1] = xy.pos_sp
                self.vel_sp[0], self.vel_sp[1] = xy.vel_sp
                self.acc_sp[0], self.acc_sp[1] = xy.acc_sp
            else:
                self.acc_sp[0] = self.acc_sp[1] = _NAN
                self._update_xy_lock(p, m)
        # FlightTaskManualAltitude::_checkTakeoff: throttle stick above 65 %
        self.want_takeoff = sticks.positions[2] < -0.3

    def _scale_sticks_xy(self, p: ParamStore, st_e: list[float], yaw: float) -> None:
        """FlightTaskManualPosition::_scaleSticks: the sticks give the horizontal velocity."""
        v_man = p.get("MPC_VEL_MANUAL", 10.0)
        sx, sy = _limit_unit((st_e[0], st_e[1]))
        side, back = p.get("MPC_VEL_MAN_SIDE", -1.0), p.get("MPC_VEL_MAN_BACK", -1.0)
        if side >= 0.0:
            sy *= side / v_man
        if back >= 0.0 and sx < 0.0:
            sx *= back / v_man
        self.vel_sp[0], self.vel_sp[1] = _rotate_heading((sx * v_man, sy * v_man), yaw, self.yaw_sp)

    def _update_xy_lock(self, p: ParamStore, m: Sample) -> None:
        """FlightTaskManualPosition::_updateXYlock."""
        hold = p.get("MPC_HOLD_MAX_XY", 0.8)
        brake = math.hypot(self.vel_sp[0], self.vel_sp[1]) < _EPS
        stopped = hold < _EPS or math.hypot(m.vel[0], m.vel[1]) < hold
        if brake and stopped and not math.isfinite(self.pos_sp[0]):
            self.pos_sp[0], self.pos_sp[1] = m.pos[0], m.pos[1]
        elif not (math.isfinite(self.pos_sp[0]) and brake):
            self.pos_sp[0] = self.pos_sp[1] = _NAN


def _opt(v: float) -> float | None:
    return v if math.isfinite(v) else None


class FlightModeManager:
    """Setpoints per nav state, flown by :class:`PositionControl` into :class:`RateSetpointOutput`.

    Args:
        params: the parameter store (MPC_*, MIS_TAKEOFF_ALT, MC_*).
        land: the land detector (maybe landed: idle; landed: Hold idles on the ground).
        output: the rate setpoint / thrust output to the vehicle.
        ground_z: NED z of the ground (height above ground for the land speed).
        takeoff_complete: called when the take-off altitude is reached (commander continues in Hold).
        manual_control: the manual_control module (the pilot's sticks), None without one.
    """

    def __init__(self, params: ParamStore, land: LandDetector, output: RateSetpointOutput, ground_z: float,
                 takeoff_complete: Callable[[], None], manual_control: ManualControl | None = None) -> None:
        self.params = params
        self.land = land
        self.output = output
        self.ground_z = ground_z
        self.takeoff_complete = takeoff_complete
        self.manual_control = manual_control
        self.pc = PositionControl()
        #: the offboard setpoint in effect (None: none since OFFBOARD was entered)
        self.offboard_sp: OffboardSetpoint | None = None
        self.hold_target: tuple[float, float, float] = (0.0, 0.0, ground_z)
        self.hold_yaw = 0.0
        self.takeoff_target: tuple[float, float, float] | None = None
        self.rtl_phase = 0
        # manual modes
        self.sticks = Sticks()
        self.task: ManualTask | None = None
        self.takeoff = TakeoffHandling()
        self.manual_attitude = ManualAttitude()
        self._tilt_limit = SlewRate(math.radians(params.get("MPC_TILTMAX_AIR", 45.0)))
        self._tilt_limit.slew_rate = 0.2
        self._manual_descend = False
        #: the manual task that ran before the current manual mode was entered (its setpoint activates the next)
        self._last_task: ManualTask | None = None
        self._descend_yaw = 0.0

    def enter(self, nav: int, prev: int, m: Sample) -> None:
        """Initialise the flight task of a new nav state."""
        if nav in _MANUAL_POSITION_NAVS:
            # the task is switched to (and activated, if it can run) in the next cycle
            self._last_task = self.task
            self.task = None
            self._descend_yaw = euler(m.q)[2]
            return
        self.task = self._last_task = None
        if nav == NavState.OFFBOARD:
            self.offboard_sp = None
            return
        if nav in _STABILIZED_NAVS:
            self.manual_attitude.reset(euler(m.q)[2])
            return
        if nav in (NavState.AUTO_LOITER, NavState.AUTO_LAND, NavState.DESCEND, NavState.AUTO_RTL,
                   NavState.AUTO_PRECLAND, NavState.AUTO_TAKEOFF):
            if prev not in CLIMB_RATE_MODES:
                self.pc.reset()
            self.hold_target = m.pos
            self.hold_yaw = euler(m.q)[2]
            self.rtl_phase = 0
            if nav == NavState.AUTO_TAKEOFF:
                self.takeoff_target = None

    def setpoint_kind(self, nav: int) -> tuple[bool, bool]:
        """(take-off, landing): the type of the current position setpoint (position_setpoint_triplet)."""
        return (nav == NavState.AUTO_TAKEOFF,
                nav in _LANDING_NAVS or (nav == NavState.AUTO_RTL and self.rtl_phase == 1))

    # ---------------------------------------------------------------------------------------------
    # Offboard
    # ---------------------------------------------------------------------------------------------
    def on_offboard_setpoint(self, sp: OffboardSetpoint, nav: int, armed: bool, measure: Callable[[], Sample]) -> None:
        """An accepted offboard setpoint: in effect only in OFFBOARD (mavlink_receiver publishes the rate /
        attitude setpoint only then); a rate setpoint applies at once."""
        if nav != NavState.OFFBOARD:
            return
        if sp.kind == "local" and (self.offboard_sp is None or self.offboard_sp.kind != "local"):
            self.pc.reset()
        self.offboard_sp = sp
        out = self.output
        if sp.kind == "attitude":
            out.publish_attitude(sp.q, sp.thrust)
        if sp.kind == "rates":
            if armed:
                self.apply_rate_setpoint(sp, measure)
            else:
                r, pch, y = sp.rates
                out.publish_rates((r, pch, _NAN if y is None else y), sp.thrust)

    def apply_rate_setpoint(self, sp: OffboardSetpoint, measure: Callable[[], Sample]) -> None:
        r, p, y = sp.rates
        out = self.output
        if y is None:  # ignored axis: NaN in vehicle_rates_setpoint, the rate controller holds the measured rate
            out.publish_rates((r, p, _NAN), sp.thrust)
            out.command((r, p, measure().rates[2]), sp.thrust, sp.type_mask, publish=False)
        else:
            out.command((r, p, y), sp.thrust, sp.type_mask)

    # ---------------------------------------------------------------------------------------------
    # One control cycle
    # ---------------------------------------------------------------------------------------------
    def update_disarmed(self, nav: int, m: Sample) -> None:
        """Disarmed: mc_pos_control still runs in the position-controlled modes (its setpoint on the ground:
        level at the current heading, zero thrust) and mc_att_control tracks it; only the setpoints are
        published (ATTITUDE_TARGET reads them), the motors stay off."""
        self.takeoff.update_state(self.params, False, True, False, m.t)
        self.task = self._last_task = None
        if nav in _STABILIZED_NAVS or nav == NavState.OFFBOARD or nav == NavState.TERMINATION:
            return
        q = quat_from_yaw(euler(m.q)[2])
        out = self.output
        out.publish_attitude(q, IDLE_THRUST)
        out.publish_rates(attitude_rates(self.params, m.q, q), IDLE_THRUST)

    def update(self, t: float, dt: float, m: Sample, nav: int, home: tuple[float, float, float] | None,
               measure: Callable[[], Sample], manual_control_lost: bool = True) -> tuple[bool, bool]:
        """Run the built-in controller for the current nav state (armed). Returns (climb_rate_mode,
        in_descend) for the land detector."""
        self.manual_attitude.update_limits(self.params, dt, self.land.landed, self.takeoff.spooled_up(self.params, t))
        if nav in _MANUAL_POSITION_NAVS:
            return self._update_manual(t, dt, m, nav, manual_control_lost)
        if nav in _STABILIZED_NAVS:
            res = self._update_stabilized(t, dt, m, manual_control_lost)
        else:
            res = self._update_auto_offboard(dt, m, nav, home, measure)
        # mc_pos_control's take-off state in the other modes: skipped (flight while armed) without position
        # control, else wanting to take off with an upward velocity setpoint (FlightTask::_checkTakeoff)
        sp = self.offboard_sp
        skip = nav in _STABILIZED_NAVS or nav == NavState.TERMINATION or (
            nav == NavState.OFFBOARD and (sp is None or sp.kind != "local"))
        vz = self.pc.vel_sp[2]
        self.takeoff.update_state(self.params, True, self.land.landed, vz is not None and vz < -0.3, t, skip=skip)
        self.takeoff.update_ramp(self.params, dt, self.params.get("MPC_Z_VEL_MAX_UP", 3.0))
        return res

    def _update_auto_offboard(self, dt: float, m: Sample, nav: int, home: tuple[float, float, float] | None,
                              measure: Callable[[], Sample]) -> tuple[bool, bool]:
        p = self.params
        out = self.output
        if nav == NavState.OFFBOARD:
            sp = self.offboard_sp
            if sp is None:
                return False, False
            if sp.kind == "rates":
                if sp.rates[2] is None:
                    self.apply_rate_setpoint(sp, measure)
                return False, False
            if sp.kind == "attitude":
                rates = attitude_rates(p, m.q, sp.q, sp.yaw_rate or 0.0)
                out.command(rates, sp.thrust, sp.type_mask, sp.q)
                return False, False
            # local position / velocity / acceleration
            vsp = self.pc.velocity_setpoint(p, m, sp.pos, sp.vel)
            yaw = sp.yaw if sp.yaw is not None else self.hold_yaw
            if sp.yaw is None and sp.yaw_rate is not None:
                self.hold_yaw = yaw = wrap_pi(self.hold_yaw + sp.yaw_rate * dt)
            rates, thr = self.pc.update(p, m, dt, vsp, sp.acc, yaw, sp.yaw_rate or 0.0)
            if self.land.maybe_landed and not (vsp[2] is not None and vsp[2] < -0.1):
                rates, thr = (0.0, 0.0, 0.0), IDLE_THRUST
            out.publish_attitude(self.pc.q_sp, thr)
            out.command(rates, thr, 0)
            return True, vsp[2] is not None and vsp[2] > 0.3
        if nav == NavState.TERMINATION or nav in (NavState.AUTO_MISSION, NavState.AUTO_FOLLOW_TARGET, NavState.ACRO,
                                                  NavState.ORBIT):
            # cannot run armed (only reachable by a forced path): hold
            nav = NavState.AUTO_LOITER
        home = home or m.pos
        pos_sp: tuple[float | None, float | None, float | None]
        vel_ff: tuple[float | None, float | None, float | None] = (None, None, None)
        if nav == NavState.AUTO_LOITER:
            if self.land.landed:
                out.publish_attitude(quat_from_yaw(self.hold_yaw), IDLE_THRUST)
                out.command((0.0, 0.0, 0.0), IDLE_THRUST, 0)  # PX4 idles on the ground in auto modes
                self.hold_target = m.pos
                self.pc.reset()
                return True, False
            pos_sp = self.hold_target
        elif nav == NavState.AUTO_TAKEOFF:
            if self.takeoff_target is None:
                self.takeoff_target = (m.pos[0], m.pos[1], home[2] - max(0.5, p.get("MIS_TAKEOFF_ALT", 2.5)))
            tx, ty, tz = self.takeoff_target
            vz = -min(p.get("MPC_TKO_SPEED", 1.5), max(0.3, (m.pos[2] - tz) * p.get("MPC_Z_P", 1.0)))
            pos_sp = (tx, ty, None)
            vel_ff = (None, None, vz)
            if abs(m.pos[2] - tz) < 0.15:
                self.takeoff_complete()
                self.hold_target = self.takeoff_target
                pos_sp = self.takeoff_target
                vel_ff = (None, None, None)
        elif nav == NavState.AUTO_RTL and self.rtl_phase == 0:
            dx, dy = home[0] - m.pos[0], home[1] - m.pos[1]
            d = math.hypot(dx, dy)
            if d < 1.0:
                self.rtl_phase = 1
                self.hold_target = (home[0], home[1], m.pos[2])
                pos_sp = (home[0], home[1], None)
                vel_ff = (None, None, self.land_speed(m))
            else:
                v = min(p.get("MPC_XY_CRUISE", 5.0), d * p.get("MPC_XY_P", 0.95))
                pos_sp = (None, None, self.hold_target[2])
                vel_ff = (v * dx / d, v * dy / d, None)
        else:  # AUTO_LAND, DESCEND, PRECLAND, RTL landing phase
            pos_sp = (self.hold_target[0], self.hold_target[1], None)
            vel_ff = (None, None, self.land_speed(m))
        vsp = self.pc.velocity_setpoint(p, m, pos_sp, vel_ff)
        rates, thr = self.pc.update(p, m, dt, vsp, (None, None, None), self.hold_yaw, 0.0,
                                    integrate=not self.land.maybe_landed)
        in_descend = vsp[2] is not None and vsp[2] > 0.3
        if self.land.maybe_landed and nav != NavState.AUTO_TAKEOFF:
            rates, thr = (0.0, 0.0, 0.0), IDLE_THRUST  # "if maybe_landed, mc_pos_control goes into idle"
            out.publish_attitude(quat_from_yaw(self.hold_yaw), thr)
        else:
            out.publish_attitude(self.pc.q_sp, thr)
        out.command(rates, thr, 0)
        return True, in_descend

    def _update_manual(self, t: float, dt: float, m: Sample, nav: int, manual_control_lost: bool) -> tuple[bool, bool]:
        """Position / Altitude mode: the manual task's setpoint flown by mc_pos_control with its take-off
        handling (MulticopterPositionControl::Run)."""
        p = self.params
        out = self.output
        pc = self.pc
        to = self.takeoff
        available = self.sticks.update(p, self.manual_control, manual_control_lost)
        task = self.task
        if (task is None or task.nav != nav) and available:
            # FlightModeManager::switchTask: activate(last_setpoint) - the previous manual task's setpoint,
            # else (no task ran: offboard, auto modes here) the vehicle's state
            old = self._last_task if task is None else task
            task = ManualTask(nav, int(p.get("MPC_POS_MODE", 4)))
            if old is not None:
                task.activate(p, m, tuple(old.vel_sp), tuple(old.acc_sp), old.pos_sp[2])  # type: ignore[arg-type]
            else:
                task.activate(p, m)
            self.task = task
            self._last_task = None
        elif task is not None and task.nav != nav:
            task = self.task = None
        pos: list[float | None]
        vel: list[float | None]
        acc: list[float | None]
        if task is not None and available:
            task.update(p, m, dt, self.sticks, pc.vel_sp, self._tilt_limit.value)
            pos = [_opt(c) for c in task.pos_sp]
            vel = [_opt(c) for c in task.vel_sp]
            acc = [_opt(c) for c in task.acc_sp]
            yaw_sp, yawspeed, want_takeoff = task.yaw_sp, task.yawspeed_sp, task.want_takeoff
        elif task is not None:
            # the running task lost its sticks: an empty setpoint, mc_pos_control's failsafe (stop and wait)
            pos, vel, acc = [None, None, None], [0.0, 0.0, 0.0], [None, None, None]
            yaw_sp, yawspeed, want_takeoff = _NAN, 0.0, False
        else:
            # the manual tasks cannot activate without sticks: FlightTaskDescend (land speed, level, heading)
            pos, vel, acc = [None, None, None], [None, None, p.get("MPC_LAND_SPEED", 0.7)], [0.0, 0.0, None]
            yaw_sp, yawspeed, want_takeoff = self._descend_yaw, 0.0, False
        if task is not None and to.state < TakeoffState.RAMPUP:
            task.reactivate(p, m)  # FlightModeManager: "reactivate the task", the setpoint follows the vehicle
        to.update_state(p, True, self.land.landed, want_takeoff, t)
        flying = to.state >= TakeoffState.FLIGHT
        yaw = yaw_sp if math.isfinite(yaw_sp) else euler(m.q)[2]
        tilt_target = p.get("MPC_TILTMAX_LND", 12.0) if not flying else p.get("MPC_TILTMAX_AIR", 45.0)
        self._tilt_limit.update(math.radians(tilt_target), dt)
        speed_up = to.update_ramp(p, dt, p.get("MPC_Z_VEL_MAX_UP", 3.0))
        self._manual_descend = vel[2] is not None and vel[2] >= 1.1 * p.get("LNDMC_Z_VEL_MAX", 0.25)
        if to.state < TakeoffState.RAMPUP or (flying and self.land.ground_contact):
            # "we are not flying yet and need to avoid any corrections": level, no integrator, and a 100 m/s^2
            # downward acceleration, i.e. the least thrust: PositionControl's 10e-4 before the flight, MPC_THR_MIN
            # in it ("flying but ground contact": PX4 SITL 0.12 from ground contact to landed)
            pc.reset()
            q = quat_from_yaw(yaw)
            pc.vel_sp = [None, None, None]
            thr = max(p.get("MPC_THR_MIN", 0.12), IDLE_THRUST) if flying else IDLE_THRUST
            out.publish_attitude(q, thr)
            out.command(attitude_rates(p, m.q, q, 0.0), thr, 0)
            return True, self._manual_descend
        if to.state == TakeoffState.RAMPUP and vel[2] is not None:
            acc[2] = None
        limits = (p.get("MPC_XY_VEL_MAX", 12.0), min(speed_up, p.get("MPC_Z_VEL_MAX_UP", 3.0)),
                  max(p.get("MPC_Z_VEL_MAX_DN", 1.5), 0.0))
        vsp = pc.velocity_setpoint(p, m, tuple(pos), tuple(vel), limits)
        rates, thr = pc.update(p, m, dt, vsp, tuple(acc), yaw, yawspeed,
                               thrust_min=p.get("MPC_THR_MIN", 0.12) if flying else 0.0,
                               tilt_max_deg=math.degrees(self._tilt_limit.value))
        out.publish_attitude(pc.q_sp, thr)
        out.command(rates, thr, 0)
        return True, self._manual_descend

    def _update_stabilized(self, t: float, dt: float, m: Sample, manual_control_lost: bool) -> tuple[bool, bool]:
        """Stabilized / Manual: mc_att_control's attitude and thrust from the sticks."""
        p = self.params
        mc = self.manual_control
        sp = mc.setpoint if mc is not None and not manual_control_lost else None
        q, thr = self.manual_attitude.update(p, m, dt, sp)
        out = self.output
        out.publish_attitude(q, thr)
        out.command(attitude_rates(p, m.q, q, self.manual_attitude.yaw_rate_ff), thr, 0)
        return False, False

    def land_speed(self, m: Sample) -> float:
        """PX4's land descent speed: MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below
        MPC_LAND_ALT2, linear in between (height above the ground)."""
        p = self.params
        h = self.ground_z - m.pos[2]
        v_fast, v_slow = p.get("MPC_Z_V_AUTO_DN", 1.5), p.get("MPC_LAND_SPEED", 0.7)
        a1, a2 = p.get("MPC_LAND_ALT1", 10.0), p.get("MPC_LAND_ALT2", 5.0)
        if h >= a1:
            return v_fast
        if h <= a2 or a1 <= a2:
            return v_slow
        return v_slow + (v_fast - v_slow) * (h - a2) / (a1 - a2)
