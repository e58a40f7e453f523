"""PX4's flight_mode_manager (``src/modules/flight_mode_manager``: FlightTaskAuto, FlightTaskDescend)
with the navigator's Takeoff / Loiter / Land / RTL behaviour it follows (``src/modules/navigator``),
condensed: per navigation state, the setpoint the built-in cascade of
:mod:`plant_emulator.mc_pos_control` flies, and the offboard setpoints (rates, attitude, local position)
while in OFFBOARD.

* Hold (AUTO_LOITER): the position where Hold was entered; on the ground the motors idle.
* Takeoff: climb at MPC_TKO_SPEED to MIS_TAKEOFF_ALT above home, then Hold.
* Land / Descend / Precland: the entry x, y; descent at MPC_Z_V_AUTO_DN above MPC_LAND_ALT1,
  MPC_LAND_SPEED below MPC_LAND_ALT2, linear in between.
* RTL: fly home at MPC_XY_CRUISE at the current altitude, then land.
* "If maybe_landed, mc_pos_control goes into idle" (except in Takeoff).
* Offboard: rate setpoints go straight to the rate controller (an ignored yaw rate holds the measured
  rate), attitude setpoints through mc_att_control, local setpoints through mc_pos_control.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from .commander import CLIMB_RATE_MODES, NEEDS_RC, NavState
from .land_detector import LandDetector
from .mathlib import euler, wrap_pi
from .mavlink_parameters import ParamStore
from .mc_att_control import RateSetpointOutput, attitude_rates
from .mc_pos_control import PositionControl
from .uorb import OffboardSetpoint, Sample

__all__ = ["FlightModeManager"]

#: Nav states whose position setpoint is a landing one (EXTENDED_SYS_STATE: LANDING).
_LANDING_NAVS = (NavState.AUTO_LAND, NavState.DESCEND, NavState.AUTO_PRECLAND)


class FlightModeManager:
    """Setpoints per nav state, flown by :class:`PositionControl` into :class:`RateSetpointOutput`.

    Args:
        params: the parameter store (MPC_*, MIS_TAKEOFF_ALT, MC_*).
        land: the land detector (maybe landed: idle; landed: Hold idles on the ground).
        output: the rate setpoint / thrust output to the vehicle.
        ground_z: NED z of the ground (height above ground for the land speed).
        takeoff_complete: called when the take-off altitude is reached (commander continues in Hold).
    """

    def __init__(self, params: ParamStore, land: LandDetector, output: RateSetpointOutput, ground_z: float,
                 takeoff_complete: Callable[[], None]) -> None:
        self.params = params
        self.land = land
        self.output = output
        self.ground_z = ground_z
        self.takeoff_complete = takeoff_complete
        self.pc = PositionControl()
        #: the offboard setpoint in effect (None: none since OFFBOARD was entered)
        self.offboard_sp: OffboardSetpoint | None = None
        self.hold_target: tuple[float, float, float] = (0.0, 0.0, ground_z)
        self.hold_yaw = 0.0
        self.takeoff_target: tuple[float, float, float] | None = None
        self.rtl_phase = 0

    def enter(self, nav: int, prev: int, m: Sample) -> None:
        """Initialise the flight task of a new nav state."""
        if nav == NavState.OFFBOARD:
            self.offboard_sp = None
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
        """An accepted offboard setpoint: in effect only in OFFBOARD; a rate setpoint applies at once."""
        if nav != NavState.OFFBOARD:
            return
        if sp.kind == "local" and (self.offboard_sp is None or self.offboard_sp.kind != "local"):
            self.pc.reset()
        self.offboard_sp = sp
        if sp.kind == "rates" and armed:
            self.apply_rate_setpoint(sp, measure)

    def apply_rate_setpoint(self, sp: OffboardSetpoint, measure: Callable[[], Sample]) -> None:
        r, p, y = sp.rates
        if y is None:  # ignored axis: the rate controller holds the measured rate
            y = measure().rates[2]
        self.output.command((r, p, y), sp.thrust, sp.type_mask)

    # ---------------------------------------------------------------------------------------------
    # One control cycle
    # ---------------------------------------------------------------------------------------------
    def update(self, t: float, dt: float, m: Sample, nav: int, home: tuple[float, float, float] | None,
               measure: Callable[[], Sample]) -> tuple[bool, bool]:
        """Run the built-in controller for the current nav state (armed). Returns (climb_rate_mode,
        in_descend) for the land detector."""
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
                rates, thr = (0.0, 0.0, 0.0), 0.0
            out.command(rates, thr, 0)
            return True, vsp[2] is not None and vsp[2] > 0.3
        if nav == NavState.TERMINATION or nav in NEEDS_RC or nav in (NavState.AUTO_MISSION,
                                                                      NavState.AUTO_FOLLOW_TARGET):
            # cannot run armed (only reachable by a forced path): hold
            nav = NavState.AUTO_LOITER
        home = home or m.pos
        pos_sp: tuple[float | None, float | None, float | None]
        vel_ff: tuple[float | None, float | None, float | None] = (None, None, None)
        if nav == NavState.AUTO_LOITER:
            if self.land.landed:
                out.command((0.0, 0.0, 0.0), 0.0, 0)  # PX4 idles on the ground in auto modes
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
            rates, thr = (0.0, 0.0, 0.0), 0.0  # "if maybe_landed, mc_pos_control goes into idle"
        out.command(rates, thr, 0)
        return True, in_descend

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
