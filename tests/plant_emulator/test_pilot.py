"""The simulated pilot (plant_emulator.pilot) on the emulator's GCS link over UDP, in lockstep with a
companion on the onboard link: the GCS link's latch and streams, a take-off in Position mode, the flip to
OFFBOARD and back, the offboard-loss fallback and its return, stick loss; the recorder's view of it."""

from __future__ import annotations

import select
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from plant_emulator.cli import build_parser
from plant_emulator.pilot import Pilot
from plant_emulator.server import EmulatorServer

from .conftest import IGNORE_ALL, RATES_ONLY, M, MavClient

ACC = M.MAV_RESULT_ACCEPTED
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM


class Companion:
    """The onboard link's client, pumped in a thread: answers every ATTITUDE_QUATERNION (lockstep) with
    :attr:`setpoint` (``f(client) -> (type_mask, rates, thrust) | None``), by default IGNORE_ALL (releases
    the clock, no proof of life)."""

    def __init__(self, cli: MavClient) -> None:
        self.cli = cli
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self.cli.pump(0.01)

    def set(self, fn: Callable[[MavClient], Any]) -> None:
        self.cli.setpoint = fn

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


def altitude_hold(z_ref: float, hover: float) -> Callable[[MavClient], Any]:
    """Rate setpoints: level (zero rates) and an altitude P/D loop around the hover thrust."""
    def f(c: MavClient) -> Any:
        lp = c.last.get("LOCAL_POSITION_NED")
        thr = hover if lp is None else hover + 0.12 * (lp.z - z_ref) + 0.08 * lp.vz
        return RATES_ONLY, (0.0, 0.0, 0.0), min(max(thr, 0.0), 1.0)
    return f


@pytest.fixture
def flight() -> Iterator[Callable[..., tuple[EmulatorServer, Companion, Pilot]]]:
    """Factory: ``srv, comp, pilot = flight(**server_kw)``: the emulator in lockstep with a GCS link, its
    onboard client answering every sync point, and a started pilot on the GCS link."""
    made: list[tuple[EmulatorServer, Companion, Pilot, MavClient]] = []

    def make(**kw: Any) -> tuple[EmulatorServer, Companion, Pilot]:
        pilot = Pilot("udpin:127.0.0.1:0")
        cli = MavClient(0)
        kw.setdefault("lockstep", True)
        kw.setdefault("estimator_startup_s", 1.0)
        srv = EmulatorServer(bind=("127.0.0.1", 0), peer=("127.0.0.1", cli.port), gcs_bind=("127.0.0.1", 0),
                             gcs_peer=("127.0.0.1", pilot.port), **kw)
        cli.dest = ("127.0.0.1", srv.bound_port)
        srv.start()
        cli.connect()
        comp = Companion(cli)
        made.append((srv, comp, pilot, cli))
        pilot.start()
        return srv, comp, pilot

    yield make
    for srv, comp, pilot, cli in made:
        pilot.stop()
        comp.stop()
        srv.stop()
        cli.close()
        assert srv.error is None, f"emulator loop failed: {srv.error!r}"


def test_gcs_link_sends_to_its_peer_latches_the_gcs_and_answers_on_its_own_link() -> None:
    """PX4 SITL's GCS link: it sends to its configured partner until a GCS talks (then latches it); a
    SET_MESSAGE_INTERVAL there is answered there and changes only that link's stream."""
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    srv = EmulatorServer(bind=("127.0.0.1", 0), peer=None, lockstep=False, speed=5.0, estimator_startup_s=0.5,
                         gcs_bind=("127.0.0.1", 0), gcs_peer=("127.0.0.1", gcs.getsockname()[1])).start()
    try:
        assert select.select([gcs], [], [], 5.0)[0]
        data, addr = gcs.recvfrom(65535)
        assert addr[1] == srv.gcs_bound_port != srv.bound_port
        assert M.MAVLink(None).parse_buffer(data)[0].get_srcSystem() == 1
        assert srv.stats().gcs_client is None  # nobody has talked yet
        tx = M.MAVLink(None, srcSystem=255, srcComponent=190)
        gcs.sendto(tx.command_long_encode(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_TIMESYNC,
                                          50000, 0, 0, 0, 0, 0).pack(tx), ("127.0.0.1", srv.gcs_bound_port))
        rx = M.MAVLink(None)
        rx.robust_parsing = True
        ack = None
        deadline = time.monotonic() + 5.0
        while ack is None and time.monotonic() < deadline:
            if select.select([gcs], [], [], 0.1)[0]:
                for m in rx.parse_buffer(gcs.recvfrom(65535)[0]) or []:
                    if m.get_type() == "COMMAND_ACK":
                        ack = m
        assert ack is not None and ack.result == ACC and ack.target_system == 255
        assert srv.stats().gcs_client == gcs.getsockname()
        assert srv.px4.links["gcs"].streams.stream_interval("TIMESYNC") == pytest.approx(0.05)
        assert srv.px4.stream_interval("TIMESYNC") == pytest.approx(0.1)  # the onboard link's default
        assert [c.link for c in srv.record.commands()] == ["gcs"]
    finally:
        srv.stop()
        gcs.close()


def test_pilot_takes_off_flips_to_offboard_and_back(flight) -> None:
    """The CI flight: the pilot takes off in Position mode with the sticks and hovers, the companion streams
    rate setpoints, the pilot flips to OFFBOARD and back to POSCTL. In lockstep (10-20x real time) the pilot's
    stick stream never looks lost; the recorder shows the modes and that the companion never armed."""
    srv, comp, pilot = flight(params={"COM_OBL_RC_ACT": 0})
    assert pilot.mode == "HOLD"
    h = pilot.takeoff(2.0)
    assert 1.5 < h < 2.2 and pilot.mode == "POSCTL" and pilot.armed
    pilot.wait_vehicle_time(2.0)
    st = srv.status()
    assert st.altitude_m == pytest.approx(2.0, abs=0.25)
    comp.set(altitude_hold(st.position_ned[2], 0.49))
    pilot.wait_vehicle_time(1.0)
    assert pilot.set_mode("OFFBOARD") == ACC
    assert pilot.wait_mode("OFFBOARD", 5.0)
    t_ob = srv.sim_time
    pilot.wait_vehicle_time(2.0)
    assert srv.status().mode == "OFFBOARD" and not srv.status().failsafe
    assert pilot.set_mode("POSCTL") == ACC and pilot.wait_mode("POSCTL", 5.0)
    pilot.wait_vehicle_time(1.0)
    assert srv.status().altitude_m == pytest.approx(2.0, abs=0.4)
    assert pilot.max_stick_gap_s < 0.45  # kept up with the vehicle's clock (PX4: lost 0.5 s + a 0.1 s cycle later)
    assert pilot.stats().sticks_sent > 20 * (srv.sim_time - 2.0) * 0.8
    rec = srv.record
    modes = [r.mode for r in rec.mode_changes()]
    assert modes[-3:] == ["POSCTL", "OFFBOARD", "POSCTL"]
    change = next(r for r in rec.mode_changes() if r.mode == "OFFBOARD")
    assert t_ob - 1.1 < change.t <= t_ob + 1.0  # the first onboard HEARTBEAT showing OFFBOARD
    assert rec.commands(command=ARM, link="onboard") == []  # the companion never armed
    assert len(rec.commands(command=ARM, link="gcs", param1=1.0)) == 1
    assert len(rec.setpoints(change.t, change.t + 1.0, accepted=True)) > 40
    assert not srv.status().failsafe


def test_offboard_loss_falls_back_to_position_and_resumes_by_itself(flight) -> None:
    """A companion that stalls 2.5 s while engaged: Position after COM_OF_LOSS_T (the pilot's sticks present,
    COM_OBL_RC_ACT 0), back to OFFBOARD with the first setpoints, without the pilot (PX4 SITL measured the same:
    0.12 s after the setpoints resumed in CURRENT_MODE)."""
    srv, comp, pilot = flight(params={"COM_OBL_RC_ACT": 0})
    pilot.takeoff(2.0)
    pilot.wait_vehicle_time(2.0)
    hold = altitude_hold(srv.status().position_ned[2], 0.49)
    comp.set(hold)
    pilot.wait_vehicle_time(1.0)
    assert pilot.set_mode("OFFBOARD") == ACC and pilot.wait_mode("OFFBOARD", 5.0)
    pilot.wait_vehicle_time(1.0)
    comp.set(lambda c: (IGNORE_ALL, (0.0, 0.0, 0.0), 0.0))  # stalled: no proof of life, the clock runs on
    t_stall = srv.sim_time
    assert pilot.wait_for(lambda p: srv.status().mode == "POSCTL", 10.0)
    st = srv.status()
    assert st.failsafe and st.user_mode == "OFFBOARD"
    assert 0.95 < st.t - t_stall < 1.2
    pilot.wait_vehicle_time(1.5)
    comp.set(hold)
    t_resume = srv.sim_time
    assert pilot.wait_for(lambda p: srv.status().mode == "OFFBOARD", 10.0)
    assert srv.status().t - t_resume < 0.1 and not srv.status().failsafe
    hb = [r for r in srv.record.heartbeats(t_stall, srv.sim_time)]
    assert [r.system_status for r in hb if r.mode == "POSCTL"] and all(
        r.system_status == M.MAV_STATE_CRITICAL for r in hb if r.mode == "POSCTL")


def test_pilot_stick_loss_is_a_failsafe(flight) -> None:
    """release(): the stick stream stops; COM_RC_LOSS_T (plus manual_control's 200 ms run) later PX4 holds
    for COM_FAIL_ACT_T, then returns (NAV_RCL_ACT 2)."""
    srv, comp, pilot = flight(params={"COM_FAIL_ACT_T": 1.0})
    pilot.takeoff(1.5)
    pilot.wait_vehicle_time(1.0)
    assert srv.status().manual_control
    pilot.release()
    t_rel = srv.sim_time
    assert pilot.wait_mode("HOLD", 10.0)
    assert not srv.status().manual_control
    assert pilot.wait_mode("RTL", 10.0)
    assert srv.sim_time - t_rel > 1.5


def test_cli_gcs_flags() -> None:
    a = build_parser().parse_args(["--gcs-bind", "127.0.0.1:18570", "--gcs-peer", "127.0.0.1:14550"])
    assert a.gcs_bind == ("127.0.0.1", 18570) and a.gcs_peer == "127.0.0.1:14550"
    assert build_parser().parse_args([]).gcs_bind is None
