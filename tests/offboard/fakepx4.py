"""A tiny scripted PX4 stand-in for the link unit tests (not the emulator: no failsafes, few rules).

It speaks just enough MAVLink from sysid 1 / compid 1 to exercise :mod:`offboard.link`: heartbeats with
PX4's custom_mode layout, ATTITUDE_QUATERNION / LOCAL_POSITION_NED / HIGHRES_IMU / EXTENDED_SYS_STATE on
the simulated clock of a :class:`plant_emulator.vehicle.Vehicle`, COMMAND_ACKs, and SET_ATTITUDE_TARGET
applied in OFFBOARD. In lockstep it stops its clock after each attitude sample until a setpoint arrives
(or one period of wall time passes). Knobs let a test drop ACKs, inject NaN samples, malformed frames,
duplicates, or messages from other components; send LOCAL_POSITION_NED at a fraction of the attitude rate
(``pos_every``, as PX4's EKF2 does); boot like PX4 (heartbeats at once, attitude after ``boot_att_s``,
position after ``boot_pos_s`` of vehicle time); and answer HIL_STATE_QUATERNION requests like PX4 SIH
(``truth="send"``: ACCEPTED, then the true state with time_usec = 0) or like a vehicle without it
(``truth="unsupported"``).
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
    LAT0, LON0, ALT0 = 47.397742, 8.545594, 488.0  # PX4 SITL's origin
    R_EARTH = 6371000.0

    def __init__(self, port: int, scenario: str = "px4_sih_quadx", rate_hz: float = 250.0,
                 lockstep: bool = True, seed: int = 0, signing_key: bytes | None = None, pos_every: int = 1,
                 boot_att_s: float = 0.0, boot_pos_s: float = 0.0, truth: str = "silent",
                 answer_timeout_s: float | None = None) -> None:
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
        self.pos_every = max(1, int(pos_every))
        self.boot_att_s = boot_att_s
        self.boot_pos_s = boot_pos_s
        self.truth = truth  # "silent" (accept, never send) | "send" (PX4 SIH) | "unsupported"
        # lockstep: how long to wait for the setpoint of an attitude sample from a client that answered the
        # previous one (None: one period; a flight test on a loaded machine wants more, like the emulator's
        # 0.5 s, so that no sample is superseded); a client that does not answer lets the clock run
        self.answer_timeout_s = answer_timeout_s
        self._answering = False
        self.command_t: list[float] = []  # vehicle time of each entry of commands
        self.first_att_t: float | None = None
        self._step = 0
        self._next_truth = 0.0

    # ---- control
    def start(self) -> FakePX4:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.ident is not None:  # (a test may start it late, from a timer)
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
            self.command_t.append(t)
            if m.command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
                if int(p[0]) == mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION and self.truth == "unsupported":
                    self._ack(m.command, mav.MAV_RESULT_UNSUPPORTED)
                    return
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

    def _truth_send(self, t: float) -> None:
        """HIL_STATE_QUATERNION as PX4 SIH sends it: true state, lat/lon 1e7 deg, alt mm, cm/s, time_usec 0."""
        iv = self.intervals.get(mav.MAVLINK_MSG_ID_HIL_STATE_QUATERNION)
        if self.truth != "send" or iv is None or iv <= 0 or t + 1e-9 < self._next_truth:
            return
        self._next_truth = t + iv * 1e-6
        st = self.veh.state
        n, e, d = st.position.tolist()
        lat = self.LAT0 + math.degrees(n / self.R_EARTH)
        lon = self.LON0 + math.degrees(e / (self.R_EARTH * math.cos(math.radians(self.LAT0))))
        alt = self.ALT0 - d
        v = [int(round(c * 100.0)) for c in st.velocity.tolist()]
        self.conn.mav.hil_state_quaternion_send(0, st.quaternion.tolist(), *st.body_rates.tolist(),
                                                int(round(lat * 1e7)), int(round(lon * 1e7)),
                                                int(round(alt * 1000.0)), *v, 0, 0, 0, 0, 0)

    def _telemetry(self, t: float) -> None:
        if t + 1e-9 < self.boot_att_s:  # booting: heartbeats only (PX4's EKF2 has published nothing yet)
            return
        meas = self.veh.measure()
        ms = int(round(t * 1000))
        inj = self.inject
        q = meas.quaternion.tolist()
        w = meas.body_rates.tolist()
        pos, vel = meas.position.tolist(), meas.velocity.tolist()
        if "nan_pos" in inj:
            inj.remove("nan_pos")
            pos[0] = math.nan
        self._step += 1
        if t + 1e-9 >= self.boot_pos_s and self._step % self.pos_every == 0:
            self.conn.mav.local_position_ned_send(ms, *pos, *vel)
        f = meas.specific_force_body.tolist()
        self.conn.mav.highres_imu_send(int(round(t * 1e6)), *f, *w, 0, 0, 0, 0, 0, 0, 0, 0xFFFF)
        if self.first_att_t is None:
            self.first_att_t = t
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
        self._truth_send(t)  # after the attitude sample of its instant, which the link stamps it with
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
        hb_wall = time.perf_counter()
        next_ess = 0.0
        while not self._stop.is_set():
            t = self.veh.t
            if t >= next_hb or time.perf_counter() - hb_wall >= 1.0:  # (1 Hz of wall time too, should a loaded
                self._heartbeat()                                       # machine slow the simulated clock down)
                next_hb = t + 1.0
                hb_wall = time.perf_counter()
            if t >= next_ess:
                landed = 1 if self.veh.landed else 2
                self.conn.mav.extended_sys_state_send(0, landed)
                next_ess = t + 0.2
            self.got_sp.clear()
            self._telemetry(t)
            wait = dt
            if self.answer_timeout_s is not None and self._answering and t + 1e-9 >= self.boot_att_s:
                wait = self.answer_timeout_s
            deadline = time.perf_counter() + wait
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
            self._answering = answered
            if self.armed:
                self.veh.command_normalized(self.rates_sp, self.thrust)
            else:
                self.veh.command_normalized(np.zeros(3), 0.0)
            self.veh.advance(dt)
