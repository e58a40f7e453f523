"""PX4's MAVLink receiver (``src/modules/mavlink/mavlink_receiver.cpp``): incoming messages, their
target checks, and where each goes.

* Messages from our own system and component (an echo or an id clash) are ignored, as PX4 does.
* SET_ATTITUDE_TARGET with PX4's type_mask rules (``handle_message_set_attitude_target``): attitude
  wins when ATTITUDE_IGNORE (bit 7) is clear (rates given too are ignored, except an unignored yaw
  rate as feed-forward); body rates need roll and pitch rates; a rate setpoint with THROTTLE_IGNORE is
  ignored (newer PX4); NaN in a used field ignores the message; thrust is clipped to 0..1 for
  multicopters and dropped for MAV_TYPE_GENERIC; nothing at all when MAV_FWDEXTSP is not 1.
* SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED (others answered by a STATUSTEXT), position /
  velocity / acceleration / yaw / yaw rate by type_mask; force setpoints refused.
* Every accepted setpoint is a proof of life for commander (offboard_control_mode), in any mode; the
  setpoint itself goes to the flight mode manager, which uses it only in OFFBOARD. Setpoint messages
  accept target 0 (broadcast).
* COMMAND_LONG / COMMAND_INT (``handle_message_command_both``): commands addressed to another system
  are ignored without an ack (PX4 >= 1.14); target_system 0 is accepted only for
  REQUEST_AUTOPILOT_CAPABILITIES and REQUEST_PROTOCOL_VERSION (``evaluate_target_ok``). The mavlink
  module answers SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE, GET_HOME_POSITION,
  REQUEST_AUTOPILOT_CAPABILITIES and REQUEST_PROTOCOL_VERSION itself; the rest goes to commander.
  COMMAND_INT with x = y = 0x7FF80000 (NaN sent as an int) is DENIED.
* MANUAL_CONTROL (``handle_message_manual_control``): addressed to this system or 0, it becomes a
  ``manual_control_input`` of source SOURCE_MAVLINK_0 + the link's instance id: pitch = x / 1000,
  roll = y / 1000, throttle = z / 1000 * 2 - 1 (z 0..1000, 500 centre), yaw = r / 1000, valid, stamped with the
  time it arrived; :mod:`plant_emulator.manual_control` decides what it is used for (COM_RC_IN_MODE). PX4
  takes it on any link.
* SET_MODE (the message) as DO_SET_MODE; TIMESYNC (``MavlinkTimesync``: answers requests with
  tc1 = our time) and PING (answered when addressed to all); the parameter and mission protocols
  (:mod:`plant_emulator.mavlink_parameters`, :mod:`plant_emulator.mavlink_mission`).

Parameters: MAV_FWDEXTSP, MAV_TYPE.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from .commander import Commander
from .manual_control import ManualControl
from .mavlink_main import (
    ACCEPTED,
    COMPID,
    DENIED,
    FAILED,
    NAN,
    SYSID,
    MavlinkOutput,
    c_int,
    lroundf,
    mavlink,
    to_float,
)
from .mavlink_mission import MavlinkMissionManager
from .mavlink_parameters import MavlinkParametersManager, ParamStore
from .mavlink_streams import MavlinkStreams
from .uorb import SOURCE_MAVLINK_0, ManualControlSetpoint, OffboardSetpoint

__all__ = ["MavlinkReceiver"]

_log = logging.getLogger("plant_emulator.px4")

#: MAV_TYPE values PX4 treats as multicopters (thrust from SET_ATTITUDE_TARGET is used)
_MULTICOPTER_TYPES = (2, 3, 4, 13, 14, 15)


class MavlinkReceiver:
    """Dispatches decoded messages (see the module docstring).

    Args:
        out: replies (acks, STATUSTEXTs, answers).
        params: the parameter store; params_manager / mission_manager / streams: the protocol parts.
        commander: modes, arming (commands it handles), proof of life.
        on_setpoint: ``f(setpoint, t)`` for each accepted offboard setpoint (after the proof of life).
        local_z_offset_m: the offset of reported local z, removed from SET_POSITION_TARGET_LOCAL_NED.z.
        accept_broadcast_commands: also accept ordinary commands with target_system 0 (PX4 does not).
        counters: the shared counters (rx, setpoints, setpoints_ignored, commands, bad_messages).
        manual_control: where MANUAL_CONTROL goes (None: ignored).
        instance_id: the MAVLink instance's id (manual_control_input's data_source SOURCE_MAVLINK_0 + it).
        link: the link's name in the recorder ("onboard", "gcs").
        recorder: ``record(kind, t, link, msg, accepted)`` for each SET_ATTITUDE_TARGET, COMMAND_LONG and
            COMMAND_INT received (kind "setpoint" / "command"), or None.
    """

    def __init__(self, out: MavlinkOutput, params: ParamStore, commander: Commander, streams: MavlinkStreams,
                 params_manager: MavlinkParametersManager, mission_manager: MavlinkMissionManager,
                 on_setpoint: Callable[[OffboardSetpoint, float], None], *, local_z_offset_m: float,
                 accept_broadcast_commands: bool, counters: dict[str, int], manual_control: ManualControl | None = None,
                 instance_id: int = 0, link: str = "onboard",
                 recorder: Callable[[str, float, str, Any, bool], None] | None = None) -> None:
        self.out = out
        self.params = params
        self.commander = commander
        self.streams = streams
        self.on_setpoint = on_setpoint
        self.local_z_offset_m = local_z_offset_m
        self.accept_broadcast_commands = accept_broadcast_commands
        self.counters = counters
        self.manual_control = manual_control
        self.instance_id = int(instance_id)
        self.link = link
        self.recorder = recorder
        M = mavlink
        pm, mm = params_manager, mission_manager
        self.handlers: dict[int, Callable[[Any, float, tuple[int, int]], None]] = {
            M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self.on_set_attitude_target,
            M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: self.on_set_position_target_local_ned,
            M.MAVLINK_MSG_ID_COMMAND_LONG: self.on_command_long,
            M.MAVLINK_MSG_ID_COMMAND_INT: self.on_command_int,
            M.MAVLINK_MSG_ID_SET_MODE: self.on_set_mode,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: pm.on_param_request_list,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: pm.on_param_request_read,
            M.MAVLINK_MSG_ID_PARAM_SET: pm.on_param_set,
            M.MAVLINK_MSG_ID_TIMESYNC: self.on_timesync,
            M.MAVLINK_MSG_ID_PING: self.on_ping,
            M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: mm.on_mission_request_list,
            M.MAVLINK_MSG_ID_MISSION_COUNT: mm.on_mission_count,
            M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: mm.on_mission_clear_all,
            M.MAVLINK_MSG_ID_MANUAL_CONTROL: self.on_manual_control,
        }

    def handle(self, msg: Any, t: float) -> None:
        """Process one decoded MAVLink message received at simulated time t. Never raises on bad
        content (malformed or absurd values are counted and ignored)."""
        self.counters["rx"] += 1
        try:
            mid = msg.get_msgId()
            if mid < 0:  # BAD_DATA / unknown
                self.counters["bad_messages"] += 1
                return
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if src == (SYSID, COMPID):
                return  # our own echo / a clash: PX4 ignores commands with its own ids
            h = self.handlers.get(mid)
            if h is not None:
                h(msg, t, src)
        except Exception:  # noqa: BLE001 - bad input must never take the emulator down
            self.counters["bad_messages"] += 1
            _log.debug("error handling %s", msg, exc_info=True)

    # -- setpoints ---------------------------------------------------------------------------------
    @staticmethod
    def _target_ok_setpoint(ts: int, tc: int) -> bool:
        return ts in (0, SYSID) and tc in (0, COMPID)

    def on_set_attitude_target(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        n = self.counters["setpoints"]
        self._set_attitude_target(msg, t)
        if self.recorder is not None:
            self.recorder("setpoint", t, self.link, msg, self.counters["setpoints"] != n)

    def _set_attitude_target(self, msg: Any, t: float) -> None:
        if self.params.values["MAV_FWDEXTSP"] != 1 or not self._target_ok_setpoint(msg.target_system,
                                                                                   msg.target_component):
            self.counters["setpoints_ignored"] += 1
            return
        tm = int(msg.type_mask)
        attitude = not (tm & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
        body_rates = (not (tm & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE)
                      and not (tm & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE))
        throttle_ignore = bool(tm & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE)
        if not (attitude or body_rates):
            self.counters["setpoints_ignored"] += 1
            return  # PX4 publishes nothing: not even a proof of life
        if body_rates and not attitude and throttle_ignore:
            # Newer PX4 ignores a rate setpoint without thrust (older ones applied zero thrust).
            self.counters["setpoints_ignored"] += 1
            return
        self.commander.proof_of_life(t, "attitude" if attitude else "rates")
        thrust = to_float(msg.thrust)
        multicopter = self.params.values["MAV_TYPE"] in _MULTICOPTER_TYPES
        if attitude:
            q = [to_float(c) for c in msg.q]
            n = math.sqrt(sum(c * c for c in q)) if all(math.isfinite(c) for c in q) else NAN
            if not (math.isfinite(n) and n > 0.5):
                self.counters["setpoints_ignored"] += 1
                return
            qd = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
            if throttle_ignore or not multicopter:
                thr = 0.0  # thrust_body stays zero (fill_thrust not called / GENERIC drops it)
            elif not math.isfinite(thrust):
                self.counters["setpoints_ignored"] += 1
                return
            else:
                thr = min(max(thrust, 0.0), 1.0)
            yr = None
            if not (tm & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE):
                yr = to_float(msg.body_yaw_rate)
                yr = yr if math.isfinite(yr) else None
            sp = OffboardSetpoint("attitude", t, q=qd, thrust=thr, yaw_rate=yr, type_mask=tm)
        else:
            r = to_float(msg.body_roll_rate)
            pch = to_float(msg.body_pitch_rate)
            y: float | None = None
            if not (tm & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE):
                y = to_float(msg.body_yaw_rate)
                if not math.isfinite(y):
                    self.counters["setpoints_ignored"] += 1
                    return
            if not (math.isfinite(r) and math.isfinite(pch) and math.isfinite(thrust)):
                self.counters["setpoints_ignored"] += 1
                return
            thr = min(max(thrust, 0.0), 1.0) if multicopter else 0.0
            sp = OffboardSetpoint("rates", t, rates=(r, pch, y), thrust=thr, type_mask=tm)
        self.counters["setpoints"] += 1
        self.on_setpoint(sp, t)

    def on_set_position_target_local_ned(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if int(self.params.get("MAV_FWDEXTSP", 1)) != 1 or not self._target_ok_setpoint(msg.target_system,
                                                                                        msg.target_component):
            self.counters["setpoints_ignored"] += 1
            return
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            self.out.statustext("SET_POSITION_TARGET_LOCAL_NED coordinate frame unsupported",
                                mavlink.MAV_SEVERITY_CRITICAL)
            self.counters["setpoints_ignored"] += 1
            return
        tm = int(msg.type_mask)

        def pick(bit: int, v: Any, offset: float = 0.0) -> float | None:
            if tm & bit:
                return None
            x = to_float(v)
            return x + offset if math.isfinite(x) else None

        zoff = self.local_z_offset_m
        pos = (pick(1, msg.x), pick(2, msg.y), pick(4, msg.z, -zoff))
        vel = (pick(8, msg.vx), pick(16, msg.vy), pick(32, msg.vz))
        acc = (pick(64, msg.afx), pick(128, msg.afy), pick(256, msg.afz))
        if acc != (None, None, None) and tm & 512:
            self.out.statustext("SET_POSITION_TARGET_LOCAL_NED force not supported\t", mavlink.MAV_SEVERITY_CRITICAL)
            return
        if pos == (None, None, None) and vel == (None, None, None) and acc == (None, None, None):
            self.out.statustext("SET_POSITION_TARGET_LOCAL_NED invalid\t", mavlink.MAV_SEVERITY_CRITICAL)
            self.counters["setpoints_ignored"] += 1
            return
        self.commander.proof_of_life(t, "local")
        self.counters["setpoints"] += 1
        yaw = pick(1024, msg.yaw)
        yr = pick(2048, msg.yaw_rate)
        sp = OffboardSetpoint("local", t, pos=pos, vel=vel, acc=acc, yaw=yaw, yaw_rate=yr, type_mask=tm)
        self.on_setpoint(sp, t)

    # -- commands ----------------------------------------------------------------------------------
    def on_command_long(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        f = to_float
        p = [f(msg.param1), f(msg.param2), f(msg.param3), f(msg.param4), f(msg.param5), f(msg.param6), f(msg.param7)]
        self.command(int(msg.command), p, int(msg.target_system), int(msg.target_component), t, src)

    def on_command_int(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        x, y = int(msg.x), int(msg.y)
        if x == 0x7FF80000 and y == 0x7FF80000:
            self.out.ack(int(msg.command), DENIED, src)  # NaN sent as int by accident (PX4 checks this)
            return
        p5 = NAN if (x == 2**31 - 1 and y == 2**31 - 1) else x / 1e7
        p6 = NAN if (x == 2**31 - 1 and y == 2**31 - 1) else y / 1e7
        f = to_float
        p = [f(msg.param1), f(msg.param2), f(msg.param3), f(msg.param4), p5, p6, f(msg.z)]
        self.command(int(msg.command), p, int(msg.target_system), int(msg.target_component), t, src)

    def command(self, cmd: int, p: list[float], ts: int, tc: int, t: float, src: tuple[int, int]) -> None:
        """PX4's handle_message_command_both: target check, the mavlink module's own commands, the rest
        to Commander::handle_command; the ack carries the result (no ack when there is none)."""
        self.counters["commands"] += 1
        if self.recorder is not None:
            self.recorder("command", t, self.link, (cmd, tuple(p), ts, tc, src), True)
        C = mavlink
        if cmd in (C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, C.MAV_CMD_REQUEST_PROTOCOL_VERSION):
            target_ok = ts in (0, SYSID)
        else:
            target_ok = (ts == SYSID or (ts == 0 and self.accept_broadcast_commands)) and tc in (
                COMPID, C.MAV_COMP_ID_ALL)
        if not target_ok:
            return  # PX4 >= 1.14: "Ignore command ..." (no ack)
        streams = self.streams
        res: int | None
        if cmd == C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            res = streams.request_message(C.MAVLINK_MSG_ID_AUTOPILOT_VERSION, t)
        elif cmd == C.MAV_CMD_REQUEST_PROTOCOL_VERSION:
            res = DENIED  # PROTOCOL_VERSION is not in this MAVLink dialect
        elif cmd == C.MAV_CMD_GET_HOME_POSITION:
            res = streams.request_message(C.MAVLINK_MSG_ID_HOME_POSITION, t)
        elif cmd == C.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = streams.set_message_interval(c_int(p[0] + 0.5) if math.isfinite(p[0]) else -1, p[1], c_int(p[2]))
            res = ACCEPTED if ok else FAILED
        elif cmd == C.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = c_int(p[0] + 0.5) if math.isfinite(p[0]) else 0
            self.out.send(self.out.mav.message_interval_encode(mid & 0xFFFF, streams.message_interval_us(mid)))
            res = ACCEPTED
        elif cmd == C.MAV_CMD_REQUEST_MESSAGE:
            mid = lroundf(p[0])
            res = DENIED if mid is None or not 0 <= mid <= 0xFFFF else streams.request_message(mid, t)
        else:
            res = self.commander.handle_command(cmd, p, t)
        if res is not None:
            self.out.ack(cmd, res, src)

    def on_set_mode(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if int(msg.target_system) not in (0, SYSID):
            return
        cm = int(msg.custom_mode)
        res = self.commander.do_set_mode(int(msg.base_mode) & 0xFF, (cm >> 16) & 0xFF, (cm >> 24) & 0xFF, t)
        self.out.ack(mavlink.MAV_CMD_DO_SET_MODE, res, src)

    # -- manual control ------------------------------------------------------------------------------
    def on_manual_control(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        """handle_message_manual_control."""
        if self.manual_control is None or int(msg.target) not in (0, SYSID):
            return
        inp = ManualControlSetpoint(roll=int(msg.y) / 1000.0, pitch=int(msg.x) / 1000.0, yaw=int(msg.r) / 1000.0,
                                    throttle=int(msg.z) / 1000.0 * 2.0 - 1.0, buttons=int(msg.buttons),
                                    data_source=SOURCE_MAVLINK_0 + self.instance_id, timestamp_sample=t, timestamp=t,
                                    valid=True)
        self.manual_control.input(inp, self.instance_id, t)

    # -- timesync / ping -----------------------------------------------------------------------------
    def on_timesync(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if int(msg.tc1) == 0:
            # tc1 = our time in ns; never 0, which would make the reply a request (PX4's clock is > 0)
            self.out.send(self.out.mav.timesync_encode(max(1, int(round(t * 1e9))), int(msg.ts1)))

    def on_ping(self, msg: Any, t: float, src: tuple[int, int]) -> None:
        if int(msg.target_system) == 0 and int(msg.target_component) == 0:
            self.out.send(self.out.mav.ping_encode(int(msg.time_usec), int(msg.seq), src[0], src[1]))
