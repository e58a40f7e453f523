"""Wire: UDP endpoint, the serial link (pty, wire rate), clocks, seeded link impairment, link cuts, sensor dropout."""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from plant_emulator.cli import build_parser
from plant_emulator.px4 import mavlink
from plant_emulator.server import EmulatorServer
from plant_emulator.wire import (
    DirectionImpairment,
    ImpairedChannel,
    Impairment,
    LockstepGate,
    PtyEndpoint,
    RealTimeClock,
    SerialWire,
    UdpEndpoint,
    Window,
    make_channels,
    parse_hostport,
)

from .conftest import RATES_ONLY, MavClient, SerialClient

M = mavlink


def channel(seed: int = 0, **kw: float) -> ImpairedChannel:
    imp = Impairment(downlink=DirectionImpairment(**kw))
    return make_channels(imp, seed)[1]


def test_parse_hostport() -> None:
    assert parse_hostport("127.0.0.1:14580") == ("127.0.0.1", 14580)
    assert parse_hostport(":14540") == ("127.0.0.1", 14540)
    assert parse_hostport("14540") == ("127.0.0.1", 14540)
    assert parse_hostport("udpin://0.0.0.0:14540") == ("0.0.0.0", 14540)
    for bad in ("host:port", "1.2.3.4:70000", ""):
        with pytest.raises(ValueError):
            parse_hostport(bad)


def test_impairment_validation_and_from_dict() -> None:
    with pytest.raises(ValueError):
        DirectionImpairment(loss=1.5)
    with pytest.raises(ValueError):
        DirectionImpairment(latency_s=-0.1)
    with pytest.raises(ValueError):
        DirectionImpairment(jitter_s=float("nan"))
    imp = Impairment.from_dict({"uplink": {"latency_s": 0.01, "loss": 0.1}, "downlink": {"duplicate": 0.2},
                                "cuts": [{"start_s": 1, "duration_s": 2}],
                                "sensor_dropouts": [{"stream": "local_position_ned", "start_s": 3, "duration_s": 1}],
                                "seed": 4})
    assert imp.uplink.latency_s == 0.01 and imp.downlink.duplicate == 0.2 and imp.seed == 4
    assert imp.is_cut(1.5) and not imp.is_cut(3.0) and not imp.is_cut(0.99)
    assert imp.stream_dropped("LOCAL_POSITION_NED", 3.5) and not imp.stream_dropped("LOCAL_POSITION_NED", 4.0)
    with pytest.raises(ValueError):
        Impairment.from_dict({"uplink": {"lossy": 1}})
    with pytest.raises(ValueError):
        Impairment.from_dict({"downlinks": {}})
    assert Window(1.0, 0.5).contains(1.2) and not Window(1.0, 0.5).contains(1.5)


def test_passthrough_when_nothing_is_configured() -> None:
    ch = channel()
    assert ch.passthrough
    assert ch.submit(0.0, b"x", 7) == [(b"x", 7)]


def test_loss_statistics_and_replay_from_seed() -> None:
    n = 20000
    fates = []
    for seed in (1, 1, 2):
        ch = channel(seed, loss=0.2)
        fates.append([bool(ch.submit(i * 0.001, b"p")) for i in range(n)])
        assert ch.stats.lost + ch.stats.delivered == n
    delivered = np.mean(fates[0])
    assert delivered == pytest.approx(0.8, abs=0.012)
    assert fates[0] == fates[1]  # same seed: same fate for every packet
    assert fates[0] != fates[2]


def test_duplication() -> None:
    ch = channel(3, duplicate=0.25)
    out = [len(ch.submit(i * 0.001, b"p")) for i in range(10000)]
    assert set(out) == {1, 2}
    assert np.mean(np.array(out) == 2) == pytest.approx(0.25, abs=0.015)
    assert ch.stats.duplicated == sum(1 for k in out if k == 2)


def test_latency_and_jitter() -> None:
    ch = channel(5, latency_s=0.05, jitter_s=0.02)
    for i in range(1000):
        assert ch.submit(i * 0.001, i.to_bytes(4, "little")) == []
    assert ch.next_release() >= 0.05
    released = []
    t = 0.0
    while t < 1.2:
        for payload, _ in ch.due(t):
            released.append((t, int.from_bytes(payload, "little")))
        t += 0.0005
    assert len(released) == 1000
    delays = np.array([tr - i * 0.001 for tr, i in released])
    assert delays.min() >= 0.05 - 1e-9 and delays.max() <= 0.0705 + 1e-9
    assert delays.mean() == pytest.approx(0.06, abs=0.003)
    order = [i for _, i in released]
    assert order != sorted(order)  # jitter reorders


def test_cut_window_drops_both_new_and_queued_packets() -> None:
    imp = Impairment(downlink=DirectionImpairment(latency_s=0.1), cuts=[Window(1.0, 0.5)])
    ch = make_channels(imp, 0)[1]
    assert ch.submit(1.2, b"in the cut") == [] and ch.last_dropped
    assert ch.submit(0.95, b"released in the cut") == [] and not ch.last_dropped
    assert ch.due(1.06) == []
    assert ch.stats.cut == 2
    ch.submit(1.6, b"after")
    assert ch.due(1.7) == [(b"after", -1)]
    up = make_channels(imp, 0)[0]
    assert up.submit(1.2, b"x") == []  # uplink cut too


def test_udp_endpoint_latches_its_first_client_like_px4() -> None:
    """PX4 mavlink_receiver.cpp: with a localhost partner the first sender is latched at once, for good;
    later senders are still read (parsed) but never answered."""
    ep = UdpEndpoint(("127.0.0.1", 0), None)
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert ep.bound_port > 0 and ep.destination is None
        ep.send(b"nobody")  # no destination yet: silently nothing
        for s_ in (a, b):
            s_.bind(("127.0.0.1", 0))
            s_.settimeout(2.0)
        a.sendto(b"hello", ("127.0.0.1", ep.bound_port))
        assert ep.wait_readable(1.0)
        assert ep.recv_all(now_s=0.0) == [b"hello"]
        assert ep.client == a.getsockname() and ep.destination == a.getsockname()
        ep.send(b"back")
        assert a.recvfrom(100)[0] == b"back"
        assert ep.recv_all() == []
        b.sendto(b"stranger", ("127.0.0.1", ep.bound_port))  # a second sender does not take the link
        assert ep.wait_readable(1.0)
        assert ep.recv_all(now_s=10.0) == [b"stranger"]
        assert ep.client == a.getsockname() and ep.rx_foreign == 1
        ep.send(b"still yours")
        assert a.recvfrom(100)[0] == b"still yours"
        b.settimeout(0.2)
        with pytest.raises(TimeoutError):
            b.recvfrom(100)
    finally:
        a.close()
        b.close()
        ep.close()


def test_udp_endpoint_waits_3_s_before_latching_a_remote_partner() -> None:
    """A non-localhost partner: PX4 drops what arrives in the link's first 3 s, then latches."""
    ep = UdpEndpoint(("127.0.0.1", 0), ("192.0.2.1", 14540))  # TEST-NET-1: sends go nowhere
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        a.bind(("127.0.0.1", 0))
        a.sendto(b"early", ("127.0.0.1", ep.bound_port))
        assert ep.wait_readable(1.0)
        assert ep.recv_all(now_s=2.9) == [] and ep.rx_unlatched == 1 and ep.client is None
        assert ep.destination == ("192.0.2.1", 14540)
        a.sendto(b"late", ("127.0.0.1", ep.bound_port))
        assert ep.wait_readable(1.0)
        assert ep.recv_all(now_s=3.1) == [b"late"] and ep.client == a.getsockname()
    finally:
        a.close()
        ep.close()


def test_clocks() -> None:
    c = RealTimeClock(speed=10.0)
    c.reset(5.0)
    time.sleep(0.1)
    assert c.target() == pytest.approx(6.0, abs=0.3)
    assert c.wall_until(c.target() + 1.0) == pytest.approx(0.1, abs=0.02)
    c.check_lag(0.0)  # far behind: re-anchored
    assert c.overruns == 1 and c.target() == pytest.approx(0.0, abs=0.05)
    with pytest.raises(ValueError):
        RealTimeClock(speed=0)
    g = LockstepGate()
    g.arm(0.05)
    assert g.armed and g.remaining() > 0
    g.release()
    assert not g.armed and g.answered == 1
    g.arm(0.01)
    time.sleep(0.02)
    assert g.remaining() == 0.0 and not g.armed and g.timeouts == 1


# --------------------------------------------------------------------------------------------------
# Through the server
# --------------------------------------------------------------------------------------------------


def _aq_times(cli: MavClient, sim_s: float) -> list[int]:
    times: list[int] = []
    cli.on_message = lambda c, m: times.append(m.time_boot_ms) if m.get_type() == "ATTITUDE_QUATERNION" else None
    cli.pump_for_sim(sim_s)
    cli.on_message = None
    return times


def test_downlink_loss_fraction_in_lockstep(emulator) -> None:
    srv, cli = emulator(impairment={"downlink": {"loss": 0.3}}, lockstep_timeout_s=0.02)
    cli.pump_for_sim(0.5)
    times = _aq_times(cli, 6.0)
    span = (times[-1] - times[0]) / 1000.0
    received = len(times) / (span * 50.0)  # AQ at 50 Hz
    assert received == pytest.approx(0.7, abs=0.06)
    st = srv.stats()
    assert st.downlink["lost"] / st.downlink["submitted"] == pytest.approx(0.3, abs=0.04)


def test_duplication_through_the_server(emulator) -> None:
    srv, cli = emulator(impairment={"downlink": {"duplicate": 0.3}})
    cli.pump_for_sim(0.5)
    times = _aq_times(cli, 3.0)
    dup = len(times) - len(set(times))
    assert dup / len(set(times)) == pytest.approx(0.3, abs=0.08)


def test_uplink_latency_delays_setpoints(emulator) -> None:
    srv, cli = emulator(impairment={"uplink": {"latency_s": 0.1}}, lockstep_timeout_s=1.0)
    cli.setpoint = lambda c: (RATES_ONLY, (0.0, 0.0, 0.0), 0.0)
    cli.pump_until(lambda c: c.sim_t > 1.2, 20)
    assert cli.command(M.MAV_CMD_DO_SET_MODE, 1, 6) == M.MAV_RESULT_ACCEPTED
    assert cli.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert cli.set_rate(M.MAVLINK_MSG_ID_ATTITUDE_TARGET, 250) == M.MAV_RESULT_ACCEPTED
    cli.setpoint = lambda c: (7, (0.0, 0.0, 0.0), 0.0)  # attitude only: ATTITUDE_TARGET carries its thrust
    cli.pump_for_sim(0.3)
    t_step = cli.sim_t
    cli.setpoint = lambda c: (7, (0.0, 0.0, 0.0), 0.2)
    seen: list[tuple[float, float]] = []
    cli.on_message = lambda c, m: seen.append((m.time_boot_ms / 1000, m.thrust)) if m.get_type() == "ATTITUDE_TARGET" \
        else None
    cli.pump_for_sim(0.4)
    first = min(t for t, thr in seen if thr > 0.1)
    assert first - t_step == pytest.approx(0.1, abs=0.03)


def test_sensor_dropout_stops_a_stream(emulator) -> None:
    srv, cli = emulator()
    cli.pump_until(lambda c: c.sim_t > 1.2)
    t0 = cli.sim_t + 0.2
    srv.drop_stream("LOCAL_POSITION_NED", t0, 1.0)
    seen: list[int] = []
    cli.on_message = lambda c, m: seen.append(m.time_boot_ms) if m.get_type() == "LOCAL_POSITION_NED" else None
    cli.pump_for_sim(2.0)
    ts = np.array(seen) / 1000.0
    assert not np.any((ts >= t0) & (ts < t0 + 1.0))
    assert np.any(ts >= t0 + 1.0) and np.any(ts < t0)


def test_impaired_run_replays_from_its_seed(emulator) -> None:
    """Same impairment seed, same flight: uplink losses of setpoints and downlink jitter happen at the
    same simulated times. The client sends its commands while the lockstep clock is stopped (before
    answering an ATTITUDE_QUATERNION), so nothing depends on the wall clock."""
    def run(imp_seed: int) -> dict[int, float]:
        # EKF2 up at once: ATTITUDE_QUATERNION (and with it the lockstep pacing) from t = 0, so that the
        # client's connection (its heartbeats are uplink packets too) does not race a free-running start-up
        srv, cli = emulator(seed=0, lockstep_timeout_s=0.5, estimator_startup_s=0.0,
                            impairment={"uplink": {"loss": 0.3}, "downlink": {"jitter_s": 0.003}, "seed": imp_seed})
        state = {"offboard": False, "armed": False}
        zs: dict[int, float] = {}

        def on_msg(c: MavClient, m) -> None:
            if m.get_type() == "COMMAND_ACK" and m.result == 0:
                state["offboard"] |= m.command == M.MAV_CMD_DO_SET_MODE
                state["armed"] |= m.command == M.MAV_CMD_COMPONENT_ARM_DISARM
            if m.get_type() != "ATTITUDE_QUATERNION":
                return
            if m.time_boot_ms >= 1200 and m.time_boot_ms % 100 == 0:  # retry on a lossy uplink
                if not state["offboard"]:
                    c.send(c.tx.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0))
                elif not state["armed"]:
                    c.send(c.tx.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
            lp = c.last.get("LOCAL_POSITION_NED")
            if lp is not None and 2000 <= m.time_boot_ms <= 4000:
                zs[m.time_boot_ms] = lp.z

        def sp(c: MavClient):
            lp = c.last.get("LOCAL_POSITION_NED")
            z = lp.z if lp is not None else 0.0
            thr = min(max(0.49 + 0.12 * (z + 2.0), 0.0), 1.0) if state["armed"] else 0.0
            return RATES_ONLY, (0.0, 0.0, 0.0), thr
        cli.on_message = on_msg
        cli.setpoint = sp
        assert cli.pump_until(lambda c: c.sim_t > 4.1, 30)
        assert srv.stats().lockstep_timeouts <= 2  # only before the client is known (telemetry to nobody)
        assert srv.stats().uplink["lost"] > 50
        srv.stop()
        return zs
    a, b, c = run(7), run(7), run(8)
    assert len(a) > 50 and min(a.values()) < -0.5  # it flew
    assert a == b
    assert a != c


# --------------------------------------------------------------------------------------------------
# The serial link
# --------------------------------------------------------------------------------------------------


def test_serial_wire_holds_back_what_exceeds_baud_over_10() -> None:
    """8N1: 10 bit times a byte. A frame is out when its last byte is; one offered while the wire is busy waits."""
    w = SerialWire(57600)
    assert w.bytes_per_s == 5760.0
    assert w.submit(1.0, b"a", 60) == pytest.approx(1.0 + 60 / 5760)
    assert w.submit(1.0, b"b", 40) == pytest.approx(1.0 + 100 / 5760)  # behind the first
    assert w.submit(2.0, b"c", 10) == pytest.approx(2.0 + 10 / 5760)  # the wire was idle again
    assert w.due(1.0 + 99 / 5760) == [(b"a", -1)]
    assert w.next_release() == pytest.approx(1.0 + 100 / 5760)
    assert [d for d, _ in w.due(3.0)] == [b"b", b"c"] and w.next_release() == float("inf")
    assert w.max_wait_s == pytest.approx(60 / 5760)
    with pytest.raises(ValueError):
        SerialWire(0)


def test_pty_endpoint_symlink_bytes_and_cleanup(tmp_path: Path) -> None:
    """The slave's symlink replaces a stale one, never another file, and goes with close(); bytes pass both ways."""
    link = tmp_path / "ttyAMA0"
    link.symlink_to("/nonexistent/pts")  # stale
    ep = PtyEndpoint(str(link), 57600)
    try:
        assert os.readlink(link) == ep.slave_path and ep.slave_path.startswith("/dev/")
        fd = os.open(link, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        try:
            os.write(fd, b"\xfd\x00\x01")
            assert ep.wait_readable(1.0) and ep.read() == b"\xfd\x00\x01"  # raw: no echo, no line editing
            ep.write(b"\x0a\x0d\x00")
            assert os.read(fd, 16) == b"\x0a\x0d\x00"
        finally:
            os.close(fd)
    finally:
        ep.close()
    assert not os.path.lexists(link)
    other = tmp_path / "file"
    other.write_text("x")
    with pytest.raises(FileExistsError):
        PtyEndpoint(str(other))


def test_serial_link_end_to_end_in_lockstep(tmp_path: Path) -> None:
    """The onboard link on a pty at 921600 baud: commands are answered, the client's SET_ATTITUDE_TARGETs release
    the lockstep clock, frames split across reads are parsed, and the wire never carried more than baud / 10 bytes in
    any second of simulated time."""
    path = str(tmp_path / "ttyS")
    srv = EmulatorServer(serial=path, serial_baud=921600, lockstep=True, estimator_startup_s=1.0)
    with pytest.raises(RuntimeError):
        _ = srv.bound_port
    srv.start()
    cli = SerialClient(path)
    try:
        assert srv.serial_path == os.readlink(path) and srv.onboard_data_rate == 921600 / 20
        cli.heartbeat()
        assert cli.pump_until(lambda c: "ATTITUDE_QUATERNION" in c.last, 10.0)
        assert cli.set_rate(M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 100) == M.MAV_RESULT_ACCEPTED
        frame = cli.tx.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(cli.tx)
        cli.send_raw(frame[:5])  # a frame in two writes: a byte stream, no datagrams
        time.sleep(0.01)
        cli.send_raw(frame[5:])
        cli.pump_for_sim(3.0)
        st = srv.stats()
        assert st.lockstep_answered > 200 and st.rx_bad == 0 and st.serial_rx_bytes > 0
        assert st.rx_messages >= st.lockstep_answered + 2
        hist = list(srv._tx_wire.history)  # type: ignore[union-attr]
        assert sum(n for _, n in hist) == st.serial_tx_bytes + sum(len(d) for d, _ in srv._tx_wire._q)  # type: ignore
        ends = [e for e, _ in hist]
        k = 0
        for i, (e, _) in enumerate(hist):
            while ends[k] <= e - 1.0:
                k += 1
            assert sum(n for _, n in hist[k:i + 1]) <= 92160 + 300  # one frame's rounding at most
    finally:
        srv.stop()
        cli.close()
    assert srv.error is None and not os.path.lexists(path)


def test_cli_serial_flags() -> None:
    a = build_parser().parse_args(["--serial", "/tmp/ttyAMA0", "--baud", "57600", "--data-rate", "1200"])
    assert (a.serial, a.baud, a.data_rate) == ("/tmp/ttyAMA0", 57600, 1200.0)
    a = build_parser().parse_args([])
    assert a.serial is None and a.baud == 921600 and a.data_rate is None
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--baud", "0"])
