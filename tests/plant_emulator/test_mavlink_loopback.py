"""The emulator over real UDP sockets (127.0.0.1, free ports), driven by a pymavlink client."""

from __future__ import annotations

import os
import select
import socket
import struct
import time

import pytest

from plant_emulator.px4 import mavlink
from plant_emulator.server import EmulatorServer

from .conftest import IGNORE_ALL, RATES_ONLY, MavClient

M = mavlink
ACC, TMP = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_TEMPORARILY_REJECTED
ARM, SET_MODE = M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE


def altitude_hold(target_alt: float):
    """A P/D altitude loop on LOCAL_POSITION_NED (rates zero): the setpoint function of MavClient."""
    def f(c: MavClient):
        lp = c.last.get("LOCAL_POSITION_NED")
        if lp is None:
            return RATES_ONLY, (0.0, 0.0, 0.0), 0.0
        thr = 0.49 + 0.12 * (lp.z + target_alt) + 0.08 * lp.vz
        return RATES_ONLY, (0.0, 0.0, 0.0), min(max(thr, 0.0), 1.0)
    return f


def fly_up(cli: MavClient, alt: float = 3.0, rate_hz: float = 250.0) -> None:
    for mid in (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                M.MAVLINK_MSG_ID_HIGHRES_IMU):
        assert cli.set_rate(mid, rate_hz) == ACC
    cli.setpoint = lambda c: (RATES_ONLY, (0.0, 0.0, 0.0), 0.0)  # proof of life, zero thrust
    cli.pump_until(lambda c: c.sim_t > 1.2)
    assert cli.command(SET_MODE, 1, 6) == ACC
    assert cli.command(ARM, 1) == ACC
    cli.setpoint = altitude_hold(alt)


def test_heartbeat_and_identity(emulator) -> None:
    srv, cli = emulator()
    assert srv.bound_port > 0
    hb = cli.last["HEARTBEAT"]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 1)
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.custom_mode == (4 << 16) | (3 << 24)
    # streams/HEARTBEAT.hpp: disarmed, STANDBY once the pre-flight checks pass (EKF2 up), UNINIT before
    assert hb.system_status in (M.MAV_STATE_UNINIT, M.MAV_STATE_STANDBY)
    assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 frame
    assert hb.get_signed() is False
    mark = len(cli.log)
    cli.pump_until(lambda c: c.sim_t > 1.1)
    assert cli.wait("HEARTBEAT", after=mark).system_status == M.MAV_STATE_STANDBY


def test_sends_to_the_configured_peer_before_anyone_talks() -> None:
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # like MAVSDK's udpin://0.0.0.0:PORT
    listener.bind(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    srv = EmulatorServer(bind=("127.0.0.1", 0), peer=("127.0.0.1", port), lockstep=False, speed=4.0).start()
    try:
        r, _, _ = select.select([listener], [], [], 5.0)
        assert r
        data, addr = listener.recvfrom(65535)
        assert addr[1] == srv.bound_port
        msgs = M.MAVLink(None).parse_buffer(data)
        assert msgs and msgs[0].get_srcSystem() == 1
    finally:
        srv.stop()
        listener.close()


def _rates(cli: MavClient, seconds: float) -> dict[str, float]:
    """Messages per simulated second over the next `seconds` of simulated time."""
    cli.pump_for_sim(0.3)
    c0, t0 = dict(cli.counts), cli.sim_t
    cli.pump_for_sim(seconds)
    dt = cli.sim_t - t0
    return {k: (v - c0.get(k, 0)) / dt for k, v in cli.counts.items()}


def test_default_stream_rates_and_set_message_interval(emulator) -> None:
    srv, cli = emulator()
    r = _rates(cli, 4.0)
    for name, hz in (("ATTITUDE", 100), ("ATTITUDE_QUATERNION", 50), ("HIGHRES_IMU", 50),
                     ("GLOBAL_POSITION_INT", 50), ("LOCAL_POSITION_NED", 30), ("ODOMETRY", 30), ("ALTITUDE", 10),
                     ("ATTITUDE_TARGET", 10), ("TIMESYNC", 10), ("SYS_STATUS", 5), ("EXTENDED_SYS_STATE", 5)):
        assert r.get(name, 0) == pytest.approx(hz, rel=0.12), name
    assert r["HEARTBEAT"] == pytest.approx(1.0, abs=0.35)
    assert cli.set_rate(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 250) == ACC
    assert cli.set_rate(M.MAVLINK_MSG_ID_HIGHRES_IMU, 200) == ACC
    assert cli.set_rate(M.MAVLINK_MSG_ID_ODOMETRY, -1) == ACC
    r = _rates(cli, 2.0)
    assert r["ATTITUDE_QUATERNION"] == pytest.approx(250, rel=0.05)
    assert r["HIGHRES_IMU"] == pytest.approx(200, rel=0.05)
    assert r.get("ODOMETRY", 0) == 0
    # timestamps are simulated time: consecutive ATTITUDE_QUATERNIONs 4 ms apart
    times = []
    cli.on_message = lambda c, m: times.append(m.time_boot_ms) if m.get_type() == "ATTITUDE_QUATERNION" else None
    cli.pump_for_sim(0.2)
    gaps = {b - a for a, b in zip(times, times[1:])}
    assert gaps == {4}


def test_request_message_over_the_wire(emulator) -> None:
    srv, cli = emulator()
    mark = len(cli.log)
    assert cli.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ACC
    av = cli.wait("AUTOPILOT_VERSION", after=mark)
    assert av.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    cli.pump_until(lambda c: c.sim_t > 1.1)
    assert cli.command(ARM, 1) == ACC
    mark = len(cli.log)
    assert cli.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION, use_int=True) == ACC
    home = cli.wait("HOME_POSITION", after=mark)
    assert home.latitude == pytest.approx(47.397742e7, abs=100)


def test_lockstep_runs_fast_with_a_client_and_at_real_time_without(emulator) -> None:
    srv, cli = emulator()
    cli.set_rate(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 100)
    t0, w0 = cli.sim_t, time.monotonic()
    cli.pump_for_sim(5.0)
    fast = (cli.sim_t - t0) / (time.monotonic() - w0)
    assert fast > 3.0
    st = srv.stats()
    assert st.lockstep_answered > 0.9 * st.lockstep_waits
    cli.setpoint = lambda c: None  # stop answering: one engaged wait (0.5 s), then about real time
    t0, w0 = cli.sim_t, time.monotonic()
    cli.pump_until(lambda c: time.monotonic() - w0 > 0.7)
    assert cli.sim_t - t0 < 0.35  # the engaged client was waited for before the clock moved on
    assert srv.stats().lockstep_timeouts >= 1
    t0, w0 = cli.sim_t, time.monotonic()
    cli.pump_until(lambda c: time.monotonic() - w0 > 0.8)
    slow = (cli.sim_t - t0) / (time.monotonic() - w0)
    assert 0.4 < slow < 1.3


#: SET_ATTITUDE_TARGET with the attitude and thrust only (roll, pitch and yaw rates ignored)
ATTITUDE_ONLY = 7


def test_lockstep_setpoint_applies_at_the_stopped_instant(emulator) -> None:
    """An offboard attitude setpoint answering the ATTITUDE_QUATERNION of instant t is in effect at t: PX4's
    ATTITUDE_TARGET carries vehicle_attitude_setpoint, which mavlink_receiver publishes as the message
    arrives, stamped then (time_boot_ms = t, thrust = the one answered at t): no extra period of delay."""
    srv, cli = emulator(lockstep_timeout_s=1.0)
    fly_up(cli, 1.0)
    cli.pump_for_sim(3.0)
    assert cli.set_rate(M.MAVLINK_MSG_ID_ATTITUDE_TARGET, 250) == ACC

    def code(t_ms: int) -> float:
        return 0.45 + 0.001 * ((t_ms // 4) % 50)

    cli.setpoint = lambda c: (ATTITUDE_ONLY, (0.0, 0.0, 0.0), code(c.last["ATTITUDE_QUATERNION"].time_boot_ms))
    seen: list[tuple[int, float, int]] = []
    cli.on_message = lambda c, m: seen.append((m.time_boot_ms, m.thrust, c.sim_t)) \
        if m.get_type() == "ATTITUDE_TARGET" else None
    cli.pump_for_sim(0.5)
    checked = 0
    for t_ms, thrust, _ in seen[5:]:
        assert thrust == pytest.approx(code(t_ms), abs=1e-6)
        checked += 1
    assert checked > 50


def test_offboard_climb_with_rate_setpoints(emulator) -> None:
    srv, cli = emulator()
    w0 = time.monotonic()
    fly_up(cli, 3.0)
    cli.pump_for_sim(7.0)
    zacc: list[float] = []
    cli.on_message = lambda c, m: zacc.append(m.zacc) if m.get_type() == "HIGHRES_IMU" else None
    cli.pump_for_sim(1.0)
    lp = cli.last["LOCAL_POSITION_NED"]
    assert -lp.z == pytest.approx(3.0, abs=0.15)
    assert abs(lp.vz) < 0.2
    armed, main, _ = cli.heartbeat_state()
    assert armed and main == 6
    assert cli.last["EXTENDED_SYS_STATE"].landed_state == M.MAV_LANDED_STATE_IN_AIR
    # hovering: specific force ~ -g in body z (averaged over 1 s: the SIH twin's accelerometer is noisy,
    # 1.7 m/s^2 in z)
    assert len(zacc) > 200
    assert sum(zacc) / len(zacc) == pytest.approx(-9.81, abs=0.45)
    assert time.monotonic() - w0 < 0.8 * cli.sim_t  # lockstep: faster than real time
    assert srv.status().mode == "OFFBOARD"


def test_link_cut_triggers_offboard_loss_and_hold(emulator) -> None:
    srv, cli = emulator()
    fly_up(cli, 3.0)
    cli.pump_for_sim(6.0)
    t_cut = cli.sim_t + 0.05
    srv.cut_link(t_cut, 2.5)
    z_before = srv.status().position_ned[2]
    st = srv.wait_for(lambda s: s.t > t_cut + 2.0, 20.0)
    assert st.failsafe and st.mode == "HOLD"
    assert abs(st.position_ned[2] - z_before) < 0.7
    # after the cut the setpoints flow again: the mode fallback clears with its condition
    # (ClearCondition::WhenConditionClears) and PX4 is back in OFFBOARD by itself, no longer in a failsafe
    cli.pump_until(lambda c: c.sim_t > t_cut + 3.5, 20.0)
    hb = cli.last["HEARTBEAT"]
    assert (hb.custom_mode >> 16) & 0xFF == 6
    assert hb.system_status == M.MAV_STATE_ACTIVE
    assert srv.stats().downlink["cut"] > 0


def test_malformed_input_does_not_break_the_server(emulator) -> None:
    srv, cli = emulator()
    assert cli.pump_until(lambda c: c.sim_t > 1.05)  # the estimator is up: telemetry carries the sim time
    rx0 = srv.stats().rx_datagrams
    rng = __import__("random").Random(1)
    for n in (0, 1, 2, 7, 30, 280, 1500, 65000):
        cli.send_raw(bytes(rng.getrandbits(8) for _ in range(n)))
    good = cli.tx.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(cli.tx)
    cli.send_raw(good[:-3])  # truncated frame
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    cli.send_raw(bytes(bad_crc))
    cli.send_raw(b"\xfd" + b"\xff" * 40)  # a header claiming a huge payload
    cli.send_raw(b"\xfe\x09\x00\xff\xbe\x00" + bytes(9) + b"\x00\x00")  # MAVLink 1 heartbeat with a bad CRC
    v1 = M.MAVLink(None, srcSystem=255, srcComponent=190)
    cli.send_raw(bytes(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(v1, force_mavlink1=True)))
    # a SET_ATTITUDE_TARGET with NaN everywhere and a COMMAND_LONG with NaN everywhere
    nan = float("nan")
    cli.send(cli.tx.set_attitude_target_encode(0, 1, 1, 0, [nan] * 4, nan, nan, nan, nan))
    cli.send(cli.tx.command_long_encode(1, 1, SET_MODE, 0, nan, nan, nan, nan, nan, nan, nan))
    # the server reads its socket on its own thread: wait until it has taken every datagram sent
    # (the empty one may or may not count), not for a sim-time interval that can pass before that
    assert cli.pump_until(lambda c: srv.stats().rx_datagrams >= rx0 + 14, 10.0), srv.stats()
    cli.pump_for_sim(0.5)
    assert srv.running and srv.error is None
    assert srv.stats().rx_bad > 0
    assert cli.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == ACC


def test_a_stray_sender_cannot_take_the_link(emulator) -> None:
    """PX4's client latch: 3000 fuzzed datagrams (and valid heartbeats) from another port after the client
    was latched do not redirect a single datagram; the client keeps its telemetry."""
    srv, cli = emulator()
    assert cli.pump_until(lambda c: c.sim_t > 1.05)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    stranger.setblocking(False)
    try:
        rng = __import__("random").Random(7)
        tx = M.MAVLink(None, srcSystem=42, srcComponent=190)
        hb0 = cli.counts.get("HEARTBEAT", 0)
        for k in range(3000):
            if k % 100 == 0:
                data = tx.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(tx)
            else:
                data = bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 300)))
            stranger.sendto(data, cli.dest)
            if k % 300 == 0:
                cli.pump(0.0)
        assert cli.pump_until(lambda c: srv.stats().rx_foreign >= 3000, 20.0), srv.stats()
        cli.pump_for_sim(2.5)
        st = srv.stats()
        assert st.client == ("127.0.0.1", cli.port) and st.rx_foreign >= 3000
        assert cli.counts.get("HEARTBEAT", 0) >= hb0 + 2  # still ours
        with pytest.raises(BlockingIOError):
            stranger.recvfrom(65535)  # not one datagram went to the stranger
    finally:
        stranger.close()


def test_timesync_and_params_over_the_wire(emulator) -> None:
    srv, cli = emulator()
    assert cli.pump_until(lambda c: c.sim_t > 1.05)  # the estimator is up: telemetry carries the sim time
    mark = len(cli.log)
    cli.send(cli.tx.timesync_encode(0, 123456789))
    ts = cli.wait("TIMESYNC", lambda m: m.tc1 != 0, after=mark)
    assert ts.ts1 == 123456789
    assert ts.tc1 == pytest.approx(cli.sim_t * 1e9, abs=0.2e9)
    mark = len(cli.log)
    cli.send(cli.tx.param_request_list_encode(1, 1))
    first = cli.wait("PARAM_VALUE", after=mark)
    count = first.param_count
    cli.pump_until(lambda c: sum(1 for _, m in c.log[mark:] if m.get_type() == "PARAM_VALUE") >= count, 5.0)
    names = {m.param_id for _, m in cli.log[mark:] if m.get_type() == "PARAM_VALUE"}
    assert len(names) == count
    mark = len(cli.log)
    cli.send(cli.tx.param_set_encode(1, 1, b"COM_OBL_RC_ACT", struct.unpack("<f", struct.pack("<i", 4))[0],
                                     M.MAV_PARAM_TYPE_INT32))
    pv = cli.wait("PARAM_VALUE", lambda m: m.param_id == "COM_OBL_RC_ACT", after=mark)
    assert struct.unpack("<i", struct.pack("<f", pv.param_value))[0] == 4
    assert srv.call(lambda px4: px4.params["COM_OBL_RC_ACT"]) == 4


def test_mode_switch_rejected_without_stream_over_the_wire(emulator) -> None:
    srv, cli = emulator()
    cli.pump_until(lambda c: c.sim_t > 1.1)
    assert cli.command(ARM, 1) == ACC
    assert cli.command(SET_MODE, 1, 6) == TMP  # the default answer (type_mask 0xFF) is no proof of life
    cli.setpoint = lambda c: (RATES_ONLY, (0.0, 0.0, 0.0), 0.0)
    cli.pump_for_sim(0.2)
    assert cli.command(SET_MODE, 1, 6) == ACC
    cli.setpoint = lambda c: (IGNORE_ALL, (0.0, 0.0, 0.0), 0.0)
    assert cli.command(ARM, 0) == ACC


def test_real_time_speed_factor(emulator) -> None:
    srv, cli = emulator(lockstep=False, speed=4.0)
    t0, w0 = srv.sim_time, time.monotonic()
    time.sleep(1.0)
    ratio = (srv.sim_time - t0) / (time.monotonic() - w0)
    assert 2.5 < ratio < 4.6  # a loaded machine can only fall behind (the clock re-anchors)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs a POSIX system")
def test_cli_runs_and_exits_cleanly_on_sigterm(tmp_path) -> None:
    import signal
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-m", "plant_emulator", "--lockstep", "--bind", "127.0.0.1:0",
                             "--peer", "none", "--param", "COM_OBL_RC_ACT=4"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(2.5)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "listening on 127.0.0.1:" in out and "HOLD" in out and "stopped at" in out
    bad = subprocess.run([sys.executable, "-m", "plant_emulator", "--param", "NOPE=1", "--duration", "0.1"],
                         capture_output=True, text=True, timeout=30)
    assert bad.returncode == 2 and "NOPE" in bad.stderr
    ok = subprocess.run([sys.executable, "-m", "plant_emulator", "--lockstep", "--duration", "0.5", "--bind",
                         "127.0.0.1:0", "--peer", "none"], capture_output=True, text=True, timeout=30)
    assert ok.returncode == 0 and "stopped at t=0.5" in ok.stdout
