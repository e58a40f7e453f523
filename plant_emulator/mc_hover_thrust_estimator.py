"""PX4's mc_hover_thrust_estimator module (``src/modules/mc_hover_thrust_estimator/
MulticopterHoverThrustEstimator.cpp``), condensed to what its readers use: whether ``hover_thrust_estimate`` is
valid, and when it last was.

PX4 runs a one-state Kalman filter of the hover thrust from the vertical acceleration and the thrust setpoint,
only while armed and in the air: "in air" starts once the land detector says not landed and the height above
the ground (``dist_bottom``) is above 1 m, and ends when it says landed. The estimate is valid while its
variance is below 0.001 (and, to become valid, its innovation test ratio below 1), held for 2 s
(``_valid_hysteresis``). Out of the air it publishes one invalid estimate; disarmed it resets.

The emulator does not run the filter: its estimate is MPC_THR_HOVER, which the emulator sets to the simulated
vehicle's true hover thrust (PX4 SITL SIH: the estimate was 0.47-0.50 against SIH's 0.49). The filter's
variance falls below 0.001 within a fraction of a second of fusing (HTE_HT_ERR_INIT 0.1, variance 0.01 at the
start), so the estimate is taken as valid 2 s after the vehicle got into the air.

Readers (``MPC_USE_HTE`` 1): the land detector (:mod:`plant_emulator.land_detector`: its low-thrust threshold
is 60 % of the way from MPC_THR_MIN to the hover thrust while the estimate is valid, 30 % otherwise) and
mc_pos_control (its hover thrust; the same value here).
"""

from __future__ import annotations

import math

__all__ = ["HoverThrustEstimator"]

#: in the air above this height above the ground (dist_bottom), m
IN_AIR_HEIGHT_M = 1.0
#: _valid_hysteresis: valid after this long (s)
VALID_HYSTERESIS_S = 2.0


class HoverThrustEstimator:
    """mc_hover_thrust_estimator, condensed (module docstring)."""

    def __init__(self) -> None:
        self.in_air = False
        #: hover_thrust_estimate.valid
        self.valid = False
        #: the time of the last valid estimate (the land detector's _hover_thrust_estimate_last_valid)
        self.last_valid_t = -math.inf
        self._valid_since: float | None = None

    def update(self, t: float, armed: bool, landed: bool, height_m: float) -> None:
        """One run: ``landed`` the land detector's last state, ``height_m`` the height above the ground."""
        if landed:
            self.in_air = False
        elif height_m > IN_AIR_HEIGHT_M:
            self.in_air = True
        if armed and self.in_air:
            if self._valid_since is None:
                self._valid_since = t
            self.valid = t - self._valid_since >= VALID_HYSTERESIS_S - 1e-9
            if self.valid:
                self.last_valid_t = t
        else:
            self._valid_since = None
            self.valid = False
