"""EKF2's output timing (plant_emulator.estimator) and what the streams make of it: no stream faster than
its uORB topic, nothing from the estimator before its start-up, PX4's default stream rates, the scenario's
``estimator`` block and the CLI's ``--estimator-startup-s``."""

from __future__ import annotations

import time

import pytest

from plant_emulator.cli import build_parser
from plant_emulator.estimator import Ekf2, EstimatorConfig, filter_update_every_n
from plant_emulator.px4 import estimator_config
from plant_emulator.scenario import ScenarioError, load_scenario
from plant_emulator.server import EmulatorServer

from .conftest import ACC, ARM, TMP, Harness, M, MavClient

AQ, LPN, ODOM, IMU = (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                      M.MAVLINK_MSG_ID_ODOMETRY, M.MAVLINK_MSG_ID_HIGHRES_IMU)


def _stamp(m) -> float:
    """The message's timestamp in s (time_boot_ms or time_usec)."""
    tb = getattr(m, "time_boot_ms", None)
    return tb / 1e3 if tb is not None else m.time_usec / 1e6


def _rates(h: Harness, t0: float, names: tuple[str, ...]) -> dict[str, float]:
    """Messages per simulated second of each type with a timestamp >= t0 (up to the harness' time)."""
    span = h.t - t0
    return {n: sum(1 for m in h.of_type(n) if _stamp(m) >= t0 - 1e-9) / span for n in names}


# --------------------------------------------------------------------------------------------------
# The topics' publication times
# --------------------------------------------------------------------------------------------------


def test_filter_update_period_from_ekf2_predict_us() -> None:
    # the down-sampler emits at >= EKF2_PREDICT_US - dt/2: 8 ms at 250 Hz, 10 ms at 200 Hz and 1 kHz
    assert filter_update_every_n(250.0) == 2
    assert filter_update_every_n(200.0) == 2
    assert filter_update_every_n(1000.0) == 10
    assert filter_update_every_n(100.0) == 1


def test_publication_schedule() -> None:
    ekf = Ekf2(EstimatorConfig(startup_s=0.1, attitude_startup_s=0.05, imu_hz=250.0))
    published: dict[str, list[float]] = {"sensor_combined": [], "vehicle_attitude": [], "vehicle_local_position": []}
    last = {k: 0 for k in published}
    topics = {"sensor_combined": ekf.sensor_combined, "vehicle_attitude": ekf.vehicle_attitude,
              "vehicle_local_position": ekf.vehicle_local_position}
    t = 0.0
    while t < 0.2:
        assert ekf.next_publication(ekf.vehicle_local_position) >= ekf.next_sample_time()
        ekf.update(t, lambda: None)  # type: ignore[arg-type, return-value]
        for k, tp in topics.items():
            if tp.generation != last[k]:
                last[k] = tp.generation
                published[k].append(round(tp.t, 6))
        t = ekf.next_sample_time()
    assert published["sensor_combined"][:3] == [0.0, 0.004, 0.008]
    assert published["vehicle_attitude"][0] == 0.052  # the first IMU sample at or after 50 ms
    assert {round(b - a, 6) for a, b in zip(published["vehicle_attitude"], published["vehicle_attitude"][1:])} \
        == {0.004}
    assert published["vehicle_local_position"][0] == 0.104  # the first filter update at or after 100 ms
    assert {round(b - a, 6) for a, b in zip(published["vehicle_local_position"],
                                            published["vehicle_local_position"][1:])} == {0.008}
    assert not ekf.position_valid(0.1) and ekf.position_valid(0.104)
    assert not ekf.attitude_valid(0.05) and ekf.attitude_valid(0.052)


def test_estimator_config_checks_and_override() -> None:
    with pytest.raises(ValueError, match="attitude_startup_s"):
        EstimatorConfig(startup_s=1.0, attitude_startup_s=2.0)
    with pytest.raises(ValueError, match="imu_hz"):
        EstimatorConfig(imu_hz=0.0)
    with pytest.raises(ValueError, match="position_every_n_imu"):
        EstimatorConfig(position_every_n_imu=0)
    sih = estimator_config(load_scenario("px4_sih_quadx"))
    assert (sih.startup_s, sih.attitude_start_s, sih.imu_hz, sih.filter_every_n) == (36.0, 36.0, 250.0, 2)
    assert estimator_config(load_scenario("px4_sih_quadx"), 2.0).attitude_start_s == 2.0  # follows
    paper = estimator_config(load_scenario("paper_table1_ground"), 5.0)
    assert (paper.startup_s, paper.attitude_start_s) == (5.0, 0.0)  # an earlier attitude start stays


# --------------------------------------------------------------------------------------------------
# Streams tied to the topics
# --------------------------------------------------------------------------------------------------


def test_no_stream_is_faster_than_its_topic(harness) -> None:
    h = harness()
    h.run(1.2)
    for mid in (AQ, LPN, ODOM, IMU):
        assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 4000) == ACC  # 250 Hz asked
    t0 = h.t
    h.run(2.0)
    r = _rates(h, t0, ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "HIGHRES_IMU"))
    assert r["ATTITUDE_QUATERNION"] == pytest.approx(250.0, rel=0.01)  # vehicle_attitude: every IMU sample
    assert r["HIGHRES_IMU"] == pytest.approx(250.0, rel=0.01)
    assert r["LOCAL_POSITION_NED"] == pytest.approx(125.0, rel=0.01)  # vehicle_local_position: every 2nd
    assert r["ODOMETRY"] == pytest.approx(125.0, rel=0.01)
    # each position sample is sent once, stamped with its publication time on the 8 ms filter grid
    stamps = [m.time_boot_ms for m in h.of_type("LOCAL_POSITION_NED") if m.time_boot_ms >= t0 * 1e3]
    assert len(stamps) == len(set(stamps))
    assert {b - a for a, b in zip(stamps, stamps[1:])} == {8}
    # 100 Hz asked of a 125 Hz topic: 100 Hz (the stream keeps its grid while each send has a new sample)
    assert h.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, LPN, 10000) == ACC
    t0 = h.t
    h.run(2.0)
    assert _rates(h, t0, ("LOCAL_POSITION_NED",))["LOCAL_POSITION_NED"] == pytest.approx(100.0, rel=0.01)


def test_default_stream_rates_match_px4_onboard(harness) -> None:
    """PX4 v1.15.2 SITL SIH, onboard link, delivered (Hz): the emulator sends the nominal rates, within
    2.5 % of what PX4 delivered (its scheduler's jitter loses 1-2 %)."""
    measured = {"ATTITUDE": 98.0, "HIGHRES_IMU": 49.5, "ATTITUDE_QUATERNION": 49.0, "GLOBAL_POSITION_INT": 49.0,
                "LOCAL_POSITION_NED": 29.5, "ODOMETRY": 29.5, "ATTITUDE_TARGET": 10.0, "EXTENDED_SYS_STATE": 5.0,
                "SYS_STATUS": 5.0, "HEARTBEAT": 1.0}
    h = harness()
    h.run(1.5)
    t0 = 2.0
    h.run(t0 + 10.0 - h.t)
    r = _rates(h, t0, tuple(n for n in measured if n not in ("ATTITUDE_TARGET", "EXTENDED_SYS_STATE",
                                                              "SYS_STATUS", "HEARTBEAT")))
    for name, hz in r.items():
        assert hz == pytest.approx(measured[name], rel=0.025), name
    # the streams without a timestamp: counted over the whole run after the start-up
    h2 = harness()
    h2.run(1.0)
    n0 = {n: len(h2.of_type(n)) for n in ("ATTITUDE_TARGET", "EXTENDED_SYS_STATE", "SYS_STATUS", "HEARTBEAT")}
    h2.run(10.0)
    for name, c0 in n0.items():
        assert (len(h2.of_type(name)) - c0) / 10.0 == pytest.approx(measured[name], rel=0.025), name


def test_nothing_from_the_estimator_before_its_start_up(harness) -> None:
    # the SIH scenario's attitude follows the start-up
    h = harness(estimator_startup_s=3.0)
    h.run(2.9)
    names = {m.get_type() for m in h.out}
    assert {"HEARTBEAT", "SYS_STATUS", "EXTENDED_SYS_STATE", "HIGHRES_IMU", "TIMESYNC"} <= names
    assert not names & {"ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ODOMETRY", "GLOBAL_POSITION_INT",
                        "ALTITUDE"}
    assert h.command(ARM, 1) == TMP
    assert h.command(M.MAV_CMD_REQUEST_MESSAGE, AQ) == M.MAV_RESULT_DENIED
    assert not h.last("SYS_STATUS").onboard_control_sensors_health & M.MAV_SYS_STATUS_AHRS
    h.run(0.2)
    first = min(_stamp(m) for m in h.of_type("ATTITUDE_QUATERNION"))
    assert first == pytest.approx(3.0, abs=1e-6)
    assert min(_stamp(m) for m in h.of_type("LOCAL_POSITION_NED")) == pytest.approx(3.0, abs=1e-6)
    assert h.command(ARM, 1) == ACC
    # the paper scenarios: attitude from boot, position (and arming) after 1 s
    p = harness("paper_table1_ground")
    p.run(0.9)
    assert p.of_type("ATTITUDE_QUATERNION") and not p.of_type("LOCAL_POSITION_NED")
    assert p.command(ARM, 1) == TMP
    p.run(0.3)
    assert p.of_type("LOCAL_POSITION_NED")
    assert p.command(ARM, 1) == ACC


def test_px4_sih_quadx_starts_like_sitl_in_lockstep() -> None:
    """The scenario's own 36 s start-up, flown in lockstep (no sync point before it: a few wall seconds)."""
    srv = EmulatorServer(scenario="px4_sih_quadx", bind=("127.0.0.1", 0), peer=None, lockstep=True).start()
    cli = MavClient(srv.bound_port)
    try:
        w0 = time.monotonic()
        cli.connect()
        assert cli.command(ARM, 1) == TMP  # estimator initialising
        seen_before: set[str] = set()
        cli.on_message = lambda c, m: seen_before.add(m.get_type()) if srv.sim_time < 35.9 else None
        assert cli.pump_until(lambda c: "ATTITUDE_QUATERNION" in c.last, 60.0)
        assert {"HEARTBEAT", "SYS_STATUS", "HIGHRES_IMU"} <= seen_before
        assert not seen_before & {"ATTITUDE_QUATERNION", "ATTITUDE", "LOCAL_POSITION_NED", "ODOMETRY"}
        assert cli.last["ATTITUDE_QUATERNION"].time_boot_ms == pytest.approx(36000, abs=20)
        assert cli.command(ARM, 1) == ACC
        assert time.monotonic() - w0 < 30.0
    finally:
        srv.stop()
        cli.close()
    assert srv.error is None


# --------------------------------------------------------------------------------------------------
# Scenario fields and the CLI flag
# --------------------------------------------------------------------------------------------------


def test_scenario_estimator_block() -> None:
    sc = load_scenario("paper_table1", {"estimator": {"startup_s": 4.0, "imu_hz": 500.0}})
    assert (sc.estimator.startup_s, sc.estimator.attitude_startup_s, sc.estimator.imu_hz) == (4.0, 0.0, 500.0)
    bad = {"estimator": {"startup_s": -1}}
    with pytest.raises(ScenarioError) as e:
        load_scenario("paper_table1", bad)
    assert e.value.field == "estimator.startup_s"
    for block, field in (({"attitude_startup_s": 5.0}, "estimator.attitude_startup_s"),
                         ({"imu_hz": 0}, "estimator.imu_hz"),
                         ({"position_every_n_imu": 1.5}, "estimator.position_every_n_imu"),
                         ({"position_every_n_imu": 0}, "estimator.position_every_n_imu"),
                         ({"startup": 3}, "estimator.startup")):
        with pytest.raises(ScenarioError) as e:
            load_scenario("paper_table1", {"estimator": block})
        assert e.value.field == field, block
    assert "did you mean 'startup_s'" in str(e.value)


def test_cli_estimator_startup_flag() -> None:
    ap = build_parser()
    assert ap.parse_args([]).estimator_startup_s is None
    assert ap.parse_args(["--estimator-startup-s", "2.5"]).estimator_startup_s == 2.5
    assert ap.parse_args(["--ready-delay", "3"]).estimator_startup_s == 3.0  # the old spelling
    with pytest.raises(SystemExit):
        ap.parse_args(["--estimator-startup-s", "-1"])
    srv = EmulatorServer(bind=("127.0.0.1", 0), peer=None, estimator_startup_s=2.5)
    assert srv.px4.ekf.t_position_valid == pytest.approx(2.504)  # the first filter update at or after 2.5 s
    assert EmulatorServer(bind=("127.0.0.1", 0), peer=None).px4.ekf.t_position_valid == pytest.approx(36.0)
