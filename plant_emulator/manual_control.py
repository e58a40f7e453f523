"""PX4's manual_control module (``src/modules/manual_control``: ``ManualControl.cpp``,
``ManualControlSelector.cpp``, ``MovingDiff.hpp``): the pilot's stick inputs become
``manual_control_setpoint``.

* Inputs (``manual_control_input``, one per source): a MAVLink joystick (MANUAL_CONTROL, decoded by
  :mod:`plant_emulator.mavlink_receiver` with data_source SOURCE_MAVLINK_0 + the link's instance id). The
  emulator has no RC receiver (SOURCE_RC never comes).
* Selection (``ManualControlSelector::isInputValid``): a sample is valid while younger than COM_RC_LOSS_T
  (``now - timestamp_sample < timeout``) and its source fits COM_RC_IN_MODE: 0 RC only, 1 MAVLink only,
  2 any, 3 the first valid source until reboot, 4 none. A new valid input replaces the chosen one only when
  that is invalid (or comes from the same source).
* Scheduling (``ManualControl::Run``): the module runs on each new sample of the chosen input and 200 ms
  after its last run (``ScheduleDelayed(200_ms)``), so a stream that stops is found invalid at the first run
  at least COM_RC_LOSS_T after its last sample, and a first input is picked up within 200 ms.
* Output: while the chosen input is valid each run publishes it (``timestamp`` = now) with
  ``sticks_moving`` (any stick's filtered rate of change, ``MovingDiff`` with a 0.1 s time constant, above
  COM_RC_STICK_OV % per second); once it is invalid one publication with ``valid`` false.
* Stick gestures (``processStickArming``, MAN_ARM_GESTURE): throttle low (< -0.8) and yaw right (> 0.9) with
  the right stick centred (|roll|, |pitch| < 0.1) held for COM_RC_ARM_HYST ms requests arming, yaw left
  (< -0.9) disarming (``action_request`` with SOURCE_RC_STICK_GESTURE, handled by commander). The kill
  gesture (MAN_KILL_GEST_T, disabled by default) and RC switches are not emulated.

Parameters: COM_RC_IN_MODE, COM_RC_LOSS_T, COM_RC_STICK_OV, MAN_ARM_GESTURE, COM_RC_ARM_HYST.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

from .mathlib import AlphaFilter, Hysteresis
from .mavlink_parameters import ParamStore
from .uorb import SOURCE_MAVLINK_0, SOURCE_RC, SOURCE_UNKNOWN, ManualControlSetpoint

__all__ = ["ACTION_ARM", "ACTION_DISARM", "ManualControl", "ManualControlSelector", "MovingDiff"]

#: action_request.action values (msg/ActionRequest.msg) the stick gestures send
ACTION_DISARM = 0
ACTION_ARM = 1
#: the manual_control module's schedule when no input triggers it
RUN_INTERVAL_S = 0.2
#: SOURCE_MAVLINK_0 .. SOURCE_MAVLINK_5
_MAVLINK_SOURCES = tuple(range(SOURCE_MAVLINK_0, SOURCE_MAVLINK_0 + 6))


class ManualControlSelector:
    """ManualControlSelector: picks the input that manual_control publishes (module docstring)."""

    def __init__(self) -> None:
        self.setpoint = ManualControlSetpoint()
        self.instance = -1
        self.first_valid_source = SOURCE_UNKNOWN
        self.rc_in_mode = 1
        self.timeout_s = 0.5

    def is_input_valid(self, inp: ManualControlSetpoint, now: float) -> bool:
        if not (now >= inp.timestamp_sample and now - inp.timestamp_sample < self.timeout_s and inp.valid):
            return False
        mode = self.rc_in_mode
        src = inp.data_source
        return ((mode == 0 and src == SOURCE_RC) or (mode == 1 and src in _MAVLINK_SOURCES) or mode == 2
                or (mode == 3 and (src == self.first_valid_source or self.first_valid_source == SOURCE_UNKNOWN)))

    def update_validity(self, now: float) -> None:
        if not self.is_input_valid(self.setpoint, now):
            self.setpoint.valid = False
            self.instance = -1

    def update_with_new_input(self, now: float, inp: ManualControlSetpoint, instance: int) -> None:
        self.update_validity(now)
        update_existing = self.setpoint.valid and inp.data_source == self.setpoint.data_source
        start_new = not self.setpoint.valid
        if self.is_input_valid(inp, now) and (update_existing or start_new):
            self.setpoint = replace(inp, valid=True, timestamp=now)
            self.instance = instance
            if self.first_valid_source == SOURCE_UNKNOWN:
                self.first_valid_source = inp.data_source


class MovingDiff:
    """MovingDiff: the rate of change of a stick, low-pass filtered (time constant 0.1 s)."""

    def __init__(self) -> None:
        self._filter = AlphaFilter()
        self._last = math.nan

    def update(self, value: float, dt: float) -> float:
        if not math.isfinite(value) or dt < 1.2e-7:
            return math.nan
        self._filter.set_parameters(dt, 0.1)
        if math.isfinite(self._last):
            self._filter.update((value - self._last) / dt)
        self._last = value
        return self._filter.state

    def reset(self) -> None:
        self._filter.reset(0.0)
        self._last = math.nan


class ManualControl:
    """The manual_control module (module docstring).

    Args:
        params: the parameter store (COM_RC_IN_MODE, COM_RC_LOSS_T, COM_RC_STICK_OV, MAN_ARM_GESTURE,
            COM_RC_ARM_HYST are read at each run, as PX4 applies ``parameter_update``).
        on_action: ``f(action, t)`` for an arm / disarm request of the stick gesture (ACTION_ARM /
            ACTION_DISARM), commander's ``executeActionRequest``.

    :attr:`setpoint` is the last published ``manual_control_setpoint`` and :attr:`generation` counts the
    publications (a subscriber's ``update()``).
    """

    def __init__(self, params: ParamStore, on_action: Callable[[int, float], None]) -> None:
        self.params = params
        self.on_action = on_action
        self.selector = ManualControlSelector()
        #: the latest manual_control_input per instance, with its publication counter
        self.inputs: dict[int, tuple[int, ManualControlSetpoint]] = {}
        self._seen: dict[int, int] = {}
        self.setpoint = ManualControlSetpoint()
        self.generation = 0
        self._published_invalid_once = False
        self._next_run = 0.0
        self._last_run = 0.0
        self._diffs = (MovingDiff(), MovingDiff(), MovingDiff(), MovingDiff())
        self._arm = Hysteresis()
        self._disarm = Hysteresis()

    def input(self, inp: ManualControlSetpoint, instance: int, t: float) -> None:
        """A new manual_control_input sample (MAVLink's handle_message_manual_control). A sample of the
        chosen input triggers a run at once (its subscription callback)."""
        gen = self.inputs.get(instance, (0, inp))[0] + 1
        self.inputs[instance] = (gen, inp)
        if instance == self.selector.instance:
            self.run(t)

    def update(self, t: float) -> None:
        """The module's own schedule: a run 200 ms after the last one."""
        if t >= self._next_run - 1e-9:
            self.run(t)

    def run(self, now: float) -> None:
        """ManualControl::processInput."""
        pv = self.params.values
        sel = self.selector
        sel.rc_in_mode = int(pv["COM_RC_IN_MODE"])
        sel.timeout_s = float(pv["COM_RC_LOSS_T"])
        hyst = max(0.0, float(pv["COM_RC_ARM_HYST"])) * 1e-3
        self._arm.time_from_false = self._disarm.time_from_false = hyst
        sel.update_validity(now)
        for instance, (gen, inp) in sorted(self.inputs.items()):
            if self._seen.get(instance) != gen:
                self._seen[instance] = gen
                sel.update_with_new_input(now, inp, instance)
        sp = sel.setpoint
        if sp.valid:
            self._published_invalid_once = False
            self._stick_arming(sp)
            dt = now - self._last_run
            thr = 0.01 * float(pv["COM_RC_STICK_OV"])
            moving = False
            for d, v in zip(self._diffs, (sp.roll, sp.pitch, sp.yaw, sp.throttle)):
                rate = d.update(v, dt)
                moving = moving or abs(rate) > thr  # NaN compares false, as fabsf(NAN) > x in C
            self.setpoint = replace(sp, sticks_moving=moving, timestamp=now)
            self.generation += 1
        else:
            if not self._published_invalid_once:
                self._published_invalid_once = True
                self.setpoint = replace(sp, valid=False)
                self.generation += 1
            for d in self._diffs:
                d.reset()
            self._arm.set_state_and_update(False, now)
            self._disarm.set_state_and_update(False, now)
        self._last_run = now
        self._next_run = now + RUN_INTERVAL_S

    def _stick_arming(self, inp: ManualControlSetpoint) -> None:
        """processStickArming: the arm and disarm gestures (module docstring)."""
        gesture = int(self.params.values["MAN_ARM_GESTURE"]) != 0
        centred = abs(inp.pitch) < 0.1 and abs(inp.roll) < 0.1
        low = inp.throttle < -0.8
        t = inp.timestamp
        was = self._arm.state
        self._arm.set_state_and_update(low and inp.yaw > 0.9 and centred, t)
        if gesture and not was and self._arm.state:
            self.on_action(ACTION_ARM, t)
        was = self._disarm.state
        self._disarm.set_state_and_update(low and inp.yaw < -0.9 and centred, t)
        if gesture and not was and self._disarm.state:
            self.on_action(ACTION_DISARM, t)
