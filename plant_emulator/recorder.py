"""A recorder for tests (the emulator's own probe; PX4 has none like it): what the emulated autopilot
showed and received, stamped with the simulated time.

* every HEARTBEAT built on the onboard link (the nav state it showed, custom_mode, base_mode,
  system_status), when it was produced (a downlink impairment may drop or delay it after that);
* every SET_ATTITUDE_TARGET the onboard link handled (after the uplink impairment, so what PX4 received),
  with its type_mask, body rates, thrust, quaternion, sender and whether it was accepted as a setpoint;
* every COMMAND_LONG / COMMAND_INT handled on any link: the link, the command id, its seven parameters
  (COMMAND_INT's x / y as PX4 reads them: / 1e7), target and sender.

Memory is bounded (each record kind is a deque of ``maxlen`` entries, the oldest dropped first). They are
kept as plain tuples of numbers and strings, which Python's cyclic garbage collector stops tracking, and
made records when read: a full collection does not grow with the record (kept as records it did, by 250
objects a second, until a full collection paused the wall-clock emulator's loop 112 ms after 5 min of
flight, and serve's 100 ms watchdog tripped). The
emulator thread appends; :meth:`Recorder.heartbeats`, :meth:`Recorder.setpoints`,
:meth:`Recorder.commands` return copies and may be called from any thread.

Typical assertions::

    rec = srv.record
    change = rec.mode_changes()[-1]                      # the first heartbeat that showed the new mode
    assert not rec.setpoints(change.t, change.t + hold_off)
    assert not rec.commands(command=MAV_CMD_COMPONENT_ARM_DISARM, link="onboard", param1=1.0)
"""

from __future__ import annotations

import math
import threading
from collections import deque
from typing import Any, NamedTuple

from .commander_mode_util import mode_name

__all__ = ["CommandRecord", "HeartbeatRecord", "Recorder", "SetpointRecord"]


class HeartbeatRecord(NamedTuple):
    """A HEARTBEAT sent on the onboard link."""

    t: float
    nav_state: int
    custom_mode: int
    base_mode: int
    system_status: int

    @property
    def mode(self) -> str:
        """The nav state's short name (HOLD, POSCTL, OFFBOARD, ...)."""
        return mode_name(self.nav_state)

    @property
    def armed(self) -> bool:
        return bool(self.base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED


class SetpointRecord(NamedTuple):
    """A SET_ATTITUDE_TARGET received on the onboard link."""

    t: float
    type_mask: int
    rates: tuple[float, float, float]
    thrust: float
    q: tuple[float, float, float, float]
    src: tuple[int, int]
    accepted: bool


class CommandRecord(NamedTuple):
    """A COMMAND_LONG / COMMAND_INT received on a link ("onboard" or "gcs")."""

    t: float
    link: str
    command: int
    params: tuple[float, ...]
    target: tuple[int, int]
    src: tuple[int, int]


class Recorder:
    """The records of a run (module docstring)."""

    def __init__(self, maxlen: int = 200_000) -> None:
        self.maxlen = int(maxlen)
        self._lock = threading.Lock()
        # plain tuples (module docstring), the fields of HeartbeatRecord, SetpointRecord, CommandRecord
        self._heartbeats: deque[tuple] = deque(maxlen=self.maxlen)
        self._setpoints: deque[tuple] = deque(maxlen=self.maxlen)
        self._commands: deque[tuple] = deque(maxlen=self.maxlen)

    # -- the emulator's side ------------------------------------------------------------------------
    def heartbeat(self, t: float, nav_state: int, custom_mode: int, base_mode: int, system_status: int) -> None:
        rec = (float(t), int(nav_state), int(custom_mode), int(base_mode), int(system_status))
        with self._lock:
            self._heartbeats.append(rec)

    def message(self, kind: str, t: float, link: str, msg: Any, accepted: bool) -> None:
        """A received SET_ATTITUDE_TARGET (kind "setpoint", the message) or command (kind "command",
        ``(command, params, target_system, target_component, src)``)."""
        if kind == "setpoint":
            if link != "onboard":
                return
            rec_s = (float(t), int(msg.type_mask),
                     (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate)),
                     float(msg.thrust), tuple(float(c) for c in msg.q),
                     (int(msg.get_srcSystem()), int(msg.get_srcComponent())), bool(accepted))
            with self._lock:
                self._setpoints.append(rec_s)
        elif kind == "command":
            cmd, params, ts, tc, src = msg
            rec_c = (float(t), str(link), int(cmd), tuple(float(p) for p in params), (int(ts), int(tc)),
                     (int(src[0]), int(src[1])))
            with self._lock:
                self._commands.append(rec_c)

    # -- the test's side -----------------------------------------------------------------------------
    def heartbeats(self, t0: float = -math.inf, t1: float = math.inf) -> list[HeartbeatRecord]:
        """The onboard link's HEARTBEATs with t0 <= t < t1."""
        with self._lock:
            return [HeartbeatRecord._make(r) for r in self._heartbeats if t0 <= r[0] < t1]

    def setpoints(self, t0: float = -math.inf, t1: float = math.inf,
                  accepted: bool | None = None) -> list[SetpointRecord]:
        """The SET_ATTITUDE_TARGETs received on the onboard link with t0 <= t < t1 (only the accepted
        ones or only the others with ``accepted`` True / False)."""
        with self._lock:
            return [SetpointRecord._make(r) for r in self._setpoints
                    if t0 <= r[0] < t1 and (accepted is None or r[6] == accepted)]

    def commands(self, command: int | None = None, link: str | None = None, t0: float = -math.inf,
                 t1: float = math.inf, param1: float | None = None) -> list[CommandRecord]:
        """The commands received with t0 <= t < t1, by id, link and param1 if given."""
        with self._lock:
            recs = [CommandRecord._make(r) for r in self._commands if t0 <= r[0] < t1]
        return [r for r in recs if (command is None or r.command == command) and (link is None or r.link == link)
                and (param1 is None or r.params[0] == param1)]

    def mode_changes(self) -> list[HeartbeatRecord]:
        """The onboard HEARTBEATs that showed a nav state or arming state different from the one before
        (the first one included)."""
        out: list[HeartbeatRecord] = []
        prev: tuple[int, bool] | None = None
        for r in self.heartbeats():
            key = (r.nav_state, r.armed)
            if key != prev:
                out.append(r)
                prev = key
        return out

    def clear(self) -> None:
        with self._lock:
            self._heartbeats.clear()
            self._setpoints.clear()
            self._commands.clear()
