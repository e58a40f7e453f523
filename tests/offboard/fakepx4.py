"""A tiny scripted PX4 stand-in for the link unit tests (not the emulator: no failsafes, few rules).

It speaks just enough MAVLink from sysid 1 / compid 1 to exercise :mod:`offboard.link`: heartbeats with
PX4's custom_mode layout, ATTITUDE_QUATERNION / LOCAL_POSITION_NED / HIGHRES_IMU / EXTENDED_SYS_STATE on
the simulated clock of a :class:`plant_emulator.vehicle.Vehicle`, COMMAND_ACKs, and SET_ATTITUDE_TARGET
applied in OFFBOARD. In lockstep it stops its clock after each attitude sample until a setpoint arrives
(or one period of wall time passes). Knobs let a test drop ACKs, inject NaN samples, malformed frames,
duplicates, or messages from other components.
"""

from __future__ import annotations

import math
import os
import threading
import time

os.environ["MAVLINK20"] = "1"

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from plant_emulator.scenario import load_scenario  # noqa: E402
from plant_emulator.vehicle import Vehicle  # noqa: E402

mav = mavutil.mavlink


class FakePX4:
    def __init__(self, port: int, scenario: str = "px4_sih_quadx", rate_hz: float = 250.0,
                 lockstep: bool = True, seed: int = 0, signing_key: bytes | None = None) -> None:
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)
        if signing_key is not None:  # sign everything, accept only signed messages
            self.conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=None, link_id=1)
        self.veh = Vehicle(load_scenario(scenario), physics_hz=1000.0, seed=seed)
        self.rate_hz = rate_hz
        self.lockstep = lockstep
        self.main_mode, self.sub_mode = 4, 3  # AUTO.LOITER
        self.armed = False
        self.last_sp_t = -math.inf
        self.rates_sp = np.zeros(3)
        self.thrust = 0.0
        self.commands: list = []  # (command, confirmation, params)
        self.setpoints: list = []
        self.ack_drop = 0  # drop this many next ACKs
        self.arm_reject = 0  # answer TEMPORARILY_REJECTED this many times
        self.inject: list[str] = []  # one-shot injections: "nan_att", "nan_pos", "bad", "dup", "foreign"
        self.got_sp = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.intervals: dict[int, float] = {}
        self.setpoint_magic: list[int] = []  # first byte of each SET_ATTITUDE_TARGET frame (0xFD: MAVLink 2)
        self.heartbeats_rx: list[tuple[int, int, int, int]] = []  # (type, autopilot, sysid, compid)
        self.bad_rx = 0

    # ---- control
    def start(self) -> FakePX4:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.conn.close()

    def __enter__(self) -> FakePX4:
        return self.start()

    def __exit__(self, *a) -> None:
        self.stop()

    # ---- wire
    def _custom_mode(self) -> int:
        return (self.main_mode << 16) | (self.sub_mode << 24)

    def _heartbeat(self) -> None:
        base = mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mav.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, base, self._custom_mode(),
                                     mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY)

    def _ack(self, cmd: int, result: int) -> None:
        if self.ack_drop > 0:
            self.ack_drop -= 1
            return
        self.conn.mav.command_ack_send(cmd, result, 0, 0, 1, 191)

    def _handle(self, m, t: float) -> None:
        typ = m.get_type()
        if typ == "HEARTBEAT":
            self.heartbeats_rx.append((m.type, m.autopilot, m.get_srcSystem(), m.get_srcComponent()))
        elif typ == "SET_ATTITUDE_TARGET":
            self.setpoints.append((t, m.type_mask, m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust))
            self.setpoint_magic.append(m.get_msgbuf()[0])
            self.last_sp_t = t
            self.got_sp.set()
            if self.main_mode == 6:
                self.rates_sp = np.array([m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate])
                self.thrust = float(m.thrust)
        elif typ == "COMMAND_LONG":
            p = (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)
            self.commands.append((m.command, m.confirmation, p))
            if m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
                self.intervals[int(p[0])] = p[1]
                self._ack(m.command, mav.MAV_RESULT_ACCEPTED)
            elif m.command == mav.MAV_CMD_DO_SET_MODE:
                if int(p[1]) == 6 and t - self.last_sp_t > 0.5:
                    self._ack(m.command, mav.MAV_RESULT_TEMPORARILY_REJECTED)
                else:
                    self.main_mode, self.sub_mode = int(p[1]), int(p[2])
                    self._ack(m.command, mav.MAV_RESULT_ACCEPTED)
            elif m.command == mav.MAV_CMD_COMPONENT_ARM_DISARM:
                if p[0] == 1.0 and self.arm_reject > 0:
                    self.arm_reject -= 1
                    self._ack(m.command, mav.MAV_RESULT_TEMPORARILY_REJECTED)
                else:
                    self.armed = p[0] == 1.0
                    self._ack(m.command, mav.MAV_RESULT_ACCEPTED)
            else:
                self._ack(m.command, mav.MAV_RESULT_UNSUPPORTED)

    def _telemetry(self, t: float) -> None:
        meas = self.veh.measure()
        ms = int(round(t * 1000))
        inj = self.inject
        q = meas.quaternion.tolist()
        w = meas.body_rates.tolist()
        pos, vel = meas.position.tolist(), meas.velocity.tolist()
        if "nan_pos" in inj:
            inj.remove("nan_pos")
            pos[0] = math.nan
        self.conn.mav.local_position_ned_send(ms, *pos, *vel)
        f = meas.specific_force_body.tolist()
        self.conn.mav.highres_imu_send(int(round(t * 1e6)), *f, *w, 0, 0, 0, 0, 0, 0, 0, 0xFFFF)
        if "foreign" in inj:  # a camera (compid 100) and a GCS (sysid 255) on the same link
            inj.remove("foreign")
            for sysid, compid, typ in ((1, 100, mav.MAV_TYPE_CAMERA), (255, 190, mav.MAV_TYPE_GCS)):
                other = mavutil.mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
                self.conn.write(other.heartbeat_encode(typ, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(other))
                self.conn.write(other.attitude_quaternion_encode(ms + 1, 0.0, 1.0, 0.0, 0.0, 0, 0, 0).pack(other))
        if "bad" in inj:
            inj.remove("bad")
            self.conn.write(b"\xfd\x10\x00\x00garbage-not-mavlink")
        if "nan_att" in inj:
            inj.remove("nan_att")
            self.conn.mav.attitude_quaternion_send(ms, math.nan, 0, 0, 0, 0, 0, 0)
        self.conn.mav.attitude_quaternion_send(ms, *q, *w)
        if "dup" in inj:
            inj.remove("dup")
            self.conn.mav.attitude_quaternion_send(ms, *q, *w)

    def _send_as(self, sysid: int, compid: int, typ: int, autopilot: int) -> None:
        other = mavutil.mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.conn.write(other.heartbeat_encode(typ, autopilot, 0, 6 << 16, 0).pack(other))

    def _run(self) -> None:
        dt = 1.0 / self.rate_hz
        if "foreign_first" in self.inject:  # others speak before the autopilot
            self.inject.remove("foreign_first")
            self._send_as(255, 190, mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID)
            self._send_as(1, 154, mav.MAV_TYPE_GIMBAL, mav.MAV_AUTOPILOT_INVALID)
            self._send_as(1, 100, mav.MAV_TYPE_CAMERA, mav.MAV_AUTOPILOT_PX4)
            self._send_as(2, 1, mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4)
            time.sleep(0.05)
        next_hb = 0.0
        next_ess = 0.0
        while not self._stop.is_set():
            t = self.veh.t
            if t >= next_hb:
                self._heartbeat()
                next_hb = t + 1.0
            if t >= next_ess:
                landed = 1 if self.veh.landed else 2
                self.conn.mav.extended_sys_state_send(0, landed)
                next_ess = t + 0.2
            self.got_sp.clear()
            self._telemetry(t)
            deadline = time.perf_counter() + dt
            answered = False
            while True:
                while True:
                    m = self.conn.recv_msg()
                    if m is None:
                        break
                    if m.get_type() == "BAD_DATA":
                        self.bad_rx += 1
                        continue
                    self._handle(m, t)
                    if m.get_type() == "SET_ATTITUDE_TARGET":
                        answered = True
                rem = deadline - time.perf_counter()
                if (self.lockstep and answered) or rem <= 0:
                    break
                self.conn.select(min(rem, 0.002))
            if self.armed:
                self.veh.command_normalized(self.rates_sp, self.thrust)
            else:
                self.veh.command_normalized(np.zeros(3), 0.0)
            self.veh.advance(dt)
