"""PX4's land_detector module for multicopters (``src/modules/land_detector/MulticopterLandDetector.cpp``,
``LandDetector.cpp``), condensed, and the landed state EXTENDED_SYS_STATE reports from it
(``src/modules/mavlink/streams/EXTENDED_SYS_STATE.hpp``).

Three hysteresis stages, each true after LNDMC_TRIG_TIME / 3 of its raw condition and false at once:
ground contact (low thrust, vertical speed below LNDMC_Z_VEL_MAX, horizontal speed below
LNDMC_XY_VEL_MAX and, in climb-rate modes while in the air, a commanded descent: the trajectory setpoint's
vertical velocity at least 1.1 LNDMC_Z_VEL_MAX, ``_in_descend``), maybe landed (thrust at the minimum, tilt
rates below LNDMC_ROT_MAX, ground contact) and landed. The vertical speed and rotation limits grow by 2.5
while landed, as PX4's. Thrust thresholds from MPC_THR_MIN, the hover thrust and MPC_MANTHR_MIN: "low
thrust" is 30 % of the way from MPC_THR_MIN to the hover thrust, 60 % while the hover thrust estimate is
valid (MPC_USE_HTE 1; it stays valid through a descent that began with it valid; the estimate is valid if
one came within the last second, :mod:`plant_emulator.mc_hover_thrust_estimator`); the minimum thrust 10 %
in climb-rate modes, MPC_MANTHR_MIN + 0.01 otherwise. PX4 boots landed, and "when not armed, consider to
be landed". LNDMC_Z_VEL_MAX is 0.25 m/s in v1.15.2.

In Position mode with the throttle held down PX4 so lands in stages (SITL SIH, z = 250 from 2 m: touchdown,
the velocity integrator winds the thrust down from 0.41 to the low-thrust threshold 0.33, ground contact
3.8 s after the touchdown, then mc_pos_control's "flying but ground contact" gives MPC_THR_MIN, maybe landed
0.35 s and landed 0.34 s later; disarmed COM_DISARM_LAND after that).

Landed state (MAV_LANDED_STATE): ON_GROUND when landed; IN_AIR when not even maybe landed, TAKEOFF /
LANDING while the position setpoint is a take-off / landing one; unchanged while maybe landed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .mavlink_main import EPS_T, mavlink
from .mavlink_parameters import ParamStore

__all__ = ["LANDED_IN_AIR", "LANDED_LANDING", "LANDED_ON_GROUND", "LANDED_TAKEOFF", "LandDetector"]

# Landed states (MAV_LANDED_STATE)
LANDED_ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
LANDED_IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
LANDED_TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
LANDED_LANDING = mavlink.MAV_LANDED_STATE_LANDING


@dataclass
class LandDetector:
    """PX4's MulticopterLandDetector, condensed. States start landed (PX4 boots landed)."""

    ground_contact: bool = True
    maybe_landed: bool = True
    landed: bool = True
    #: EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE_*)
    landed_state: int = LANDED_ON_GROUND
    _gc_since: float | None = None
    _ml_since: float | None = None
    _l_since: float | None = None
    #: the land detector's _hover_thrust_estimate_valid and _in_descend (of its last update)
    _hte_valid: bool = False
    _in_descend: bool = False

    @staticmethod
    def _hyst(state: bool, raw: bool, since: float | None, t: float, delay: float) -> tuple[bool, float | None]:
        """false->true after `delay` of raw true; true->false immediately."""
        if raw == state:
            return state, None
        if not raw:
            return False, None
        if since is None:
            since = t
        if t - since >= delay - EPS_T:
            return True, None
        return state, since

    def force_landed(self) -> None:
        """Landed now (disarmed)."""
        self.ground_contact = self.maybe_landed = self.landed = True
        self._gc_since = self._ml_since = self._l_since = None
        self.landed_state = LANDED_ON_GROUND

    def update(self, t: float, params: ParamStore, thrust: float, vel: tuple[float, float, float],
               rates: tuple[float, float, float], climb_rate_mode: bool, in_descend: bool,
               hover_thrust_valid_t: float = -math.inf) -> None:
        """One run: ``thrust`` the collective thrust setpoint, ``in_descend`` the commanded descent (climb-rate
        modes), ``hover_thrust_valid_t`` the time of the last valid hover thrust estimate."""
        pv = params.values
        trig = max(0.0, pv["LNDMC_TRIG_TIME"]) / 3.0
        thr_min = pv["MPC_THR_MIN"]
        hover = pv["MPC_THR_HOVER"]
        maybe = self.maybe_landed
        landed = self.landed
        zmax = pv["LNDMC_Z_VEL_MAX"] * (2.5 if landed else 1.0)
        vertical = abs(vel[2]) > zmax
        horizontal = math.hypot(vel[0], vel[1]) > pv["LNDMC_XY_VEL_MAX"]
        hte_now = int(pv.get("MPC_USE_HTE", 1)) == 1 and t - hover_thrust_valid_t < 1.0
        if not self._in_descend or hte_now:  # "continue using valid hover thrust if it became invalid during descent"
            self._hte_valid = hte_now
        low_thrust = thrust <= thr_min + (hover - thr_min) * (0.6 if self._hte_valid else 0.3)
        gc = low_thrust
        self._in_descend = climb_rate_mode and in_descend
        if climb_rate_mode and not maybe and not landed:
            gc = gc and in_descend
        gc = gc and not horizontal and not vertical
        hyst = self._hyst
        self.ground_contact, self._gc_since = hyst(self.ground_contact, gc, self._gc_since, t, trig)
        if climb_rate_mode:
            min_thr = thr_min + (hover - thr_min) * 0.1
        else:
            min_thr = pv["MPC_MANTHR_MIN"] + 0.01
        rot_max = math.radians(pv["LNDMC_ROT_MAX"]) * (2.5 if landed else 1.0)
        ml = thrust <= min_thr and math.hypot(rates[0], rates[1]) <= rot_max and self.ground_contact
        self.maybe_landed, self._ml_since = hyst(maybe, ml, self._ml_since, t, trig)
        self.landed, self._l_since = hyst(self.landed, self.maybe_landed, self._l_since, t, trig)

    def update_landed_state(self, takeoff: bool, landing: bool) -> None:
        """EXTENDED_SYS_STATE's landed_state from the detector and the kind of position setpoint."""
        if self.landed:
            self.landed_state = LANDED_ON_GROUND
        elif not self.maybe_landed:
            ls = LANDED_IN_AIR
            if takeoff:
                ls = LANDED_TAKEOFF
            elif landing:
                ls = LANDED_LANDING
            self.landed_state = ls
