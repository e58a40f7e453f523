"""``offboard check``: each check at its threshold (pure), the bandwidth computation, and the whole check
against the in-thread emulator, misconfigured through its PX4 parameters and clean."""

from __future__ import annotations

import io
import math

import pytest

from offboard import check as ck
from offboard.check import CheckResult, EstimatorStatus, Level
from offboard.link import MavLink, mavlink
from offboard.mission import ThrustModel, load_vehicle
from offboard.session import bandwidth as bw

SIH = load_vehicle("px4_sih_quadx")
DEFAULT_GAINS = dict(SIH.rate_loop_px4_params)
AHRS = mavlink.MAV_SYS_STATUS_AHRS


def _is(r: CheckResult, level: Level, *words: str, fix: str | None = None) -> None:
    assert r.level == level, r.line()
    for w in words:
        assert w in r.line(), (w, r.line())
    if fix is not None:
        assert fix in r.fix, (fix, r.fix)


# ---- parameters, each at its threshold ----------------------------------------------------------------


def test_autopilot_and_mav_type():
    _is(ck.check_autopilot(12, 1, False, "POSCTL"), Level.PASS)
    _is(ck.check_autopilot(3, 1, False, "MAIN1"), Level.FAIL, "not PX4")
    _is(ck.check_autopilot(12, 1, True, "POSCTL"), Level.WARN, "ARMED")
    for t in (2, 13, 14, 15, 4, 3):  # PX4's fill_thrust maps these to body z
        _is(ck.check_mav_type(t, t), Level.PASS)
    _is(ck.check_mav_type(0, 0), Level.FAIL, "GENERIC", fix="param set MAV_TYPE 2")
    _is(ck.check_mav_type(1, 1), Level.FAIL, "FIXED_WING", fix="param set MAV_TYPE 2")
    _is(ck.check_mav_type(20, 20), Level.WARN, "VTOL")
    _is(ck.check_mav_type(None, 2), Level.PASS, "heartbeat")  # not answered: the heartbeat's type


def test_fwdextsp():
    _is(ck.check_fwdextsp(1), Level.PASS)
    _is(ck.check_fwdextsp(0), Level.FAIL, fix="param set MAV_FWDEXTSP 1")
    _is(ck.check_fwdextsp(None), Level.WARN, "did not answer")


@pytest.mark.parametrize("value, level", [
    (0.0, Level.FAIL), (-1.0, Level.FAIL), (math.nan, Level.FAIL), (0.09, Level.WARN), (0.1, Level.PASS),
    (0.5, Level.PASS), (1.0, Level.PASS), (1.01, Level.WARN), (2.0, Level.WARN), (2.01, Level.FAIL), (60.0, Level.FAIL),
])
def test_offboard_loss_timeout(value, level):
    r = ck.check_offboard_loss_timeout(value)
    _is(r, level)
    if level != Level.PASS:
        assert r.fix.startswith("param set COM_OF_LOSS_T ")


def test_offboard_loss_action_against_the_sticks():
    fix = "param set COM_OBL_RC_ACT 5"
    for v in (0, 1, 2):  # Position / Altitude / Manual need a pilot's sticks
        _is(ck.check_offboard_loss_action(v, False, 3), Level.FAIL, "descend", fix=fix)
        _is(ck.check_offboard_loss_action(v, None, 3), Level.FAIL, fix=fix)  # no SYS_STATUS: not known to be there
        _is(ck.check_offboard_loss_action(v, True, 4), Level.FAIL, "COM_RC_IN_MODE 4", fix=fix)  # sticks ignored
        _is(ck.check_offboard_loss_action(v, True, 3), Level.PASS)
    _is(ck.check_offboard_loss_action(0, True, 0), Level.PASS, "Position")
    for v in (3, 4, 5):
        _is(ck.check_offboard_loss_action(v, False, 4), Level.PASS)
        _is(ck.check_offboard_loss_action(v, True, 3), Level.PASS)
    for v in (6, 7):  # Terminate / Disarm: the vehicle falls
        _is(ck.check_offboard_loss_action(v, True, 3), Level.FAIL, "falls", fix=fix)
    _is(ck.check_offboard_loss_action(9, False, 4), Level.FAIL, "unknown", fix=fix)
    _is(ck.check_offboard_loss_action(None, False, 4), Level.WARN, "did not answer")


def test_rc_in_mode():
    _is(ck.check_rc_in_mode(4, False), Level.WARN, "no pilot can take over", fix="param set COM_RC_IN_MODE 0")
    for v in (0, 1, 2, 3):
        _is(ck.check_rc_in_mode(v, True), Level.PASS)
        _is(ck.check_rc_in_mode(v, False), Level.WARN, "No manual control input", fix="param set COM_RC_IN_MODE 4")
    _is(ck.check_rc_in_mode(0, False), Level.WARN, "joystick is ignored")
    _is(ck.check_rc_in_mode(1, None), Level.WARN, "no SYS_STATUS", "RC receiver is ignored")
    _is(ck.check_rc_in_mode(5, True), Level.FAIL)


def test_disarm_land():
    _is(ck.check_disarm_land(2.0), Level.PASS)
    _is(ck.check_disarm_land(0.1), Level.PASS)
    _is(ck.check_disarm_land(0.0), Level.WARN, "disabled", fix="param set COM_DISARM_LAND 2.0")
    _is(ck.check_disarm_land(-1.0), Level.WARN, fix="param set COM_DISARM_LAND 2.0")


def test_thr_mdl_fac_against_the_thrust_model():
    linear = ThrustModel(kind="linear", thrust_max_n=20.0)
    _is(ck.check_thr_mdl_fac(0.0, linear, "v"), Level.PASS)
    _is(ck.check_thr_mdl_fac(0.01, linear, "v"), Level.PASS)
    _is(ck.check_thr_mdl_fac(0.011, linear, "v"), Level.WARN, fix="param set THR_MDL_FAC 0")
    quad = ThrustModel(kind="px4_quadratic", thrust_max_n=20.0, thr_mdl_fac=0.3)
    _is(ck.check_thr_mdl_fac(0.30000001192, quad, "v"), Level.PASS)  # float32 as PX4 sends it
    _is(ck.check_thr_mdl_fac(0.0, quad, "v"), Level.WARN, "assumes 0.3", fix="param set THR_MDL_FAC 0.3")
    assert ck.expected_thr_mdl_fac(ThrustModel(kind="hover", thr_mdl_fac=0.5)) == 0.0  # linear through hover
    _is(ck.check_thr_mdl_fac(None, linear, "v"), Level.WARN, "did not answer")


def test_rate_gains_at_10_percent():
    _is(ck.check_rate_gains(DEFAULT_GAINS, DEFAULT_GAINS, True), Level.PASS, "15 parameters")
    f32 = {k: v * (1 + 3e-8) for k, v in DEFAULT_GAINS.items()}  # float32 read-back
    _is(ck.check_rate_gains(f32, DEFAULT_GAINS, True), Level.PASS)
    _is(ck.check_rate_gains({**DEFAULT_GAINS, "MC_ROLLRATE_P": 0.165}, DEFAULT_GAINS, True), Level.PASS)  # +10 %
    r = ck.check_rate_gains({**DEFAULT_GAINS, "MC_ROLLRATE_P": 0.1651}, DEFAULT_GAINS, True)
    _is(r, Level.WARN, "MC_ROLLRATE_P", "refit it or restore the gains", fix="param set MC_ROLLRATE_P 0.15")
    _is(ck.check_rate_gains({**DEFAULT_GAINS, "MC_PITCHRATE_I": 0.17}, DEFAULT_GAINS, True), Level.WARN,
        "-15 %", fix="param set MC_PITCHRATE_I 0.2")
    _is(ck.check_rate_gains({**DEFAULT_GAINS, "MC_YAWRATE_FF": 0.01}, DEFAULT_GAINS, True), Level.WARN,
        "fitted at 0", fix="param set MC_YAWRATE_FF 0")
    # the ideal form: K scales P, I and D; K 2 with P halved keeps P but doubles I and D
    r = ck.check_rate_gains({**DEFAULT_GAINS, "MC_ROLLRATE_K": 2.0, "MC_ROLLRATE_P": 0.075}, DEFAULT_GAINS, True)
    _is(r, Level.WARN, "MC_ROLLRATE_I", "MC_ROLLRATE_D", fix="param set MC_ROLLRATE_K 1")
    assert "MC_ROLLRATE_P 0.075" not in r.found
    _is(ck.check_rate_gains(DEFAULT_GAINS, None, True), Level.WARN, "cannot compare", fix="px4_params")
    _is(ck.check_rate_gains(DEFAULT_GAINS, None, False), Level.WARN, "no rate_loop")
    _is(ck.check_rate_gains({**DEFAULT_GAINS, "MC_YAWRATE_K": None}, DEFAULT_GAINS, True), Level.WARN,
        "not answered: MC_YAWRATE_K")
    partial = {k: v for k, v in DEFAULT_GAINS.items() if not k.startswith("MC_YAWRATE")}
    _is(ck.check_rate_gains(DEFAULT_GAINS, partial, True), Level.WARN, "not in the vehicle file: MC_YAWRATE_P")


# ---- streams, each at its threshold ------------------------------------------------------------------


def test_attitude_rate():
    _is(ck.check_attitude_rate(250, 225.0, 2.5), Level.PASS)  # 90 %
    _is(ck.check_attitude_rate(250, 224.9, 2.5), Level.WARN, "224.9 Hz", fix="--rate 225")
    _is(ck.check_attitude_rate(250, math.nan, 2.5), Level.FAIL, "none", fix="EKF2")
    _is(ck.check_attitude_rate(250, None, 2.5, "DENIED"), Level.FAIL, "DENIED")


def test_position_rate():
    _is(ck.check_position_rate(250, 125.0, 2.5), Level.PASS)  # PX4 SITL: EKF2's filter rate
    _is(ck.check_position_rate(250, 90.0, 2.5), Level.PASS)  # 90 % of EKF2's 100 Hz
    _is(ck.check_position_rate(250, 89.0, 2.5), Level.WARN)
    _is(ck.check_position_rate(50, 45.0, 2.5), Level.PASS)
    _is(ck.check_position_rate(50, 44.0, 2.5), Level.WARN)
    _is(ck.check_position_rate(20, 9.9, 2.5), Level.FAIL, "watchdog")
    _is(ck.check_position_rate(250, math.nan, 2.5), Level.FAIL, "none")


def test_imu_landed_state_attitude_target_current_mode_sys_status_rates():
    _is(ck.check_imu_rate(250, 200.0, 220.0, 2.5), Level.PASS)  # 90 % of the attitude's rate
    _is(ck.check_imu_rate(250, 197.0, 220.0, 2.5), Level.WARN)
    _is(ck.check_imu_rate(250, math.nan, 220.0, 2.5), Level.WARN, "held, not predicted")
    _is(ck.check_landed_state_rate(50, 45.0, 2.5), Level.PASS)
    _is(ck.check_landed_state_rate(50, 44.0, 2.5), Level.WARN)
    _is(ck.check_landed_state_rate(50, math.nan, 2.5), Level.WARN, "unknown")
    _is(ck.check_attitude_target_rate(50, 2.0, 2.5), Level.PASS)
    _is(ck.check_attitude_target_rate(50, 1.9, 2.5), Level.WARN)
    _is(ck.check_attitude_target_rate(50, math.nan, 2.5), Level.WARN, "serve cannot be engaged")
    _is(ck.check_current_mode_rate(10, 2.0, 2.5), Level.PASS)
    _is(ck.check_current_mode_rate(10, 1.0, 2.5), Level.PASS)
    _is(ck.check_current_mode_rate(10, 0.9, 2.5), Level.WARN)
    _is(ck.check_current_mode_rate(10, math.nan, 2.5), Level.WARN, "development dialect", "falls back to HEARTBEAT")
    _is(ck.check_current_mode_rate(10, math.nan, 2.5, mavlink1=True), Level.WARN, "MAVLink 1")
    _is(ck.check_sys_status_rate(5.0, 2.5), Level.PASS)
    _is(ck.check_sys_status_rate(1.0, 2.5), Level.PASS)
    _is(ck.check_sys_status_rate(0.9, 2.5), Level.WARN)
    _is(ck.check_sys_status_rate(math.nan, 2.5), Level.WARN, "assumes no sticks")


# ---- the link's bandwidth ----------------------------------------------------------------------------


def test_frame_sizes_are_mavlink2_payloads_plus_12():
    for name, size in bw.PAYLOAD_BYTES.items():
        assert getattr(mavlink, f"MAVLink_{name.lower()}_message").unpacker.size == size, name
    assert bw.FRAME_OVERHEAD_BYTES == 12
    # every stream the daemon reads has a size
    assert set(ck.daemon_streams(250)) <= set(bw.PAYLOAD_BYTES)


def test_stream_plan_is_the_daemons():
    plan = ck.requested_streams(250)
    assert {k: plan[k] for k in MavLink().stream_plan(250)} == MavLink().stream_plan(250)
    assert plan["ATTITUDE_TARGET"] == 50 and plan["CURRENT_MODE"] == 10
    assert ck.requested_streams(20)["ATTITUDE_TARGET"] == 20
    assert ck.daemon_streams(250)["SYS_STATUS"] == 5.0


def test_max_rate_for_link():
    # 250 Hz: attitude 60 B, position 40 B, IMU 75 B at 250 Hz; landed state 14 B, ATTITUDE_TARGET 49 B at 50 Hz;
    # CURRENT_MODE 21 B at 10 Hz, SYS_STATUS 55 B at 5 Hz, HEARTBEAT 21 B at 1 Hz
    assert ck.stream_bytes_per_s(ck.daemon_streams(250)) == 175 * 250 + 63 * 50 + 210 + 275 + 21 == 47406
    # 57600 baud, 5760 B/s on the wire: below 50 Hz everything but CURRENT_MODE/SYS_STATUS/HEARTBEAT scales
    assert ck.max_rate_for_link(57600) == 22 == math.floor((5760 - 506) / 238)
    assert ck.max_rate_for_link(57600, budget_bytes_s=ck.px4_serial_budget_bytes_s(57600)) == 9
    assert ck.max_rate_for_link(921600) == 505 == math.floor((92160 - 3656) / 175)
    assert ck.max_rate_for_link(921600, budget_bytes_s=ck.px4_serial_budget_bytes_s(921600)) == 242
    assert ck.max_rate_for_link(57600, ["ATTITUDE_QUATERNION"]) == 96  # 5760 / 60
    assert ck.max_rate_for_link(300) == 0
    assert ck.max_rate_for_link(10_000_000) == 2000
    assert ck.px4_serial_budget_bytes_s(57600) == 2880 and ck.px4_serial_budget_bytes_s(57600, 5000) == 5000
    with pytest.raises(ValueError, match="no frame size"):
        ck.stream_bytes_per_s({"GPS_RAW_INT": 5})


def test_serial_urls():
    assert ck.serial_link("/dev/ttyUSB0:57600") == ("/dev/ttyUSB0", 57600, True)
    assert ck.serial_link("serial:/dev/ttyS1:115200") == ("/dev/ttyS1", 115200, True)
    assert ck.serial_link("/dev/ttyUSB0") == ("/dev/ttyUSB0", 921600, False)
    assert ck.serial_link("COM3:57600") == ("COM3", 57600, True)
    for url in ("udpin:0.0.0.0:14540", "udpout:10.0.0.2:14580", "tcp:127.0.0.1:5760"):
        assert ck.serial_link(url) is None


def test_link_bandwidth():
    _is(ck.check_link_bandwidth("/dev/ttyUSB0:57600", 250), Level.FAIL,
        "a 57600-baud radio or serial link cannot carry 250 Hz", "at most 22 Hz",
        fix="param set SER_TEL2_BAUD 921600")
    assert "--rate 9" in ck.check_link_bandwidth("/dev/ttyUSB0:57600", 250).fix
    _is(ck.check_link_bandwidth("/dev/ttyUSB0:57600", 9), Level.PASS)
    _is(ck.check_link_bandwidth("/dev/ttyUSB0:57600", 10), Level.WARN, fix="param set MAV_1_RATE 5760")
    _is(ck.check_link_bandwidth("/dev/ttyUSB0:57600", 22), Level.WARN)
    _is(ck.check_link_bandwidth("/dev/ttyUSB0:57600", 23), Level.FAIL)
    # a 921600-baud TELEM2 carries 250 Hz, but PX4's default budget (MAV_1_RATE 0: baud/20) does not
    _is(ck.check_link_bandwidth("/dev/ttyUSB0:921600", 250), Level.WARN, "242 Hz", fix="param set MAV_1_RATE 92160")
    _is(ck.check_link_bandwidth("/dev/ttyUSB0:921600", 242), Level.PASS)
    _is(ck.check_link_bandwidth("/dev/ttyUSB0", 200), Level.PASS, "921600 assumed")
    _is(ck.check_link_bandwidth("/dev/ttyACM0", 250), Level.PASS, "USB")
    _is(ck.check_link_bandwidth("udpin:0.0.0.0:14540", 1000), Level.PASS, "no serial budget")


# ---- EKF2, MAVLink 2 ---------------------------------------------------------------------------------

GOOD_EKF = EstimatorStatus(flags=1 | 2 | 4 | 8 | 16 | 32 | 256 | 512, vel_ratio=0.1, pos_horiz_ratio=0.2,
                           pos_vert_ratio=0.3, mag_ratio=0.1)


def test_ekf():
    # without ESTIMATOR_STATUS: SYS_STATUS alone, which PX4 SITL showed healthy before EKF2 had an attitude
    _is(ck.check_ekf(True, AHRS, AHRS, AHRS, None), Level.WARN, "SYS_STATUS alone")
    _is(ck.check_ekf(True, AHRS, AHRS, AHRS, GOOD_EKF), Level.PASS, "test ratios < 1")
    _is(ck.check_ekf(True, AHRS, AHRS, 0, None), Level.FAIL, "unhealthy", fix="wait for EKF2")
    _is(ck.check_ekf(True, 0, 0, 0, None), Level.FAIL, "not present")
    _is(ck.check_ekf(False, 0, 0, 0, None), Level.WARN, "no SYS_STATUS", "unknown")
    _is(ck.check_ekf(False, 0, 0, 0, GOOD_EKF), Level.WARN, "no SYS_STATUS", "test ratios < 1")
    # PX4 SITL 8 s after boot: AHRS healthy, but EKF2 without attitude and horizontal position
    _is(ck.check_ekf(True, AHRS, AHRS, AHRS, EstimatorStatus(0xE4, 0, 0, 0, 0)), Level.FAIL,
        "missing ATTITUDE, VELOCITY_HORIZ, POS_HORIZ_REL", "CONST_POS_MODE")
    _is(ck.check_ekf(True, AHRS, AHRS, 0, EstimatorStatus(0xE4, 0, 0, 0, 0)), Level.FAIL, "unhealthy",
        "missing ATTITUDE")  # both sources said
    _is(ck.check_ekf(True, AHRS, AHRS, AHRS, EstimatorStatus(1 | 2 | 4 | 32, 0, 0, 0, 0)), Level.FAIL,
        "missing POS_HORIZ_REL")
    _is(ck.check_ekf(True, AHRS, AHRS, AHRS, EstimatorStatus(GOOD_EKF.flags | 1024, 0, 0, 0, 0)), Level.FAIL,
        "GPS_GLITCH")
    _is(ck.check_ekf(True, AHRS, AHRS, AHRS, EstimatorStatus(GOOD_EKF.flags, 0.1, 1.2, 0.1, 0.1)), Level.WARN,
        "pos_horiz 1.20")


def test_mavlink2():
    _is(ck.check_mavlink2(0, 5, 2), Level.PASS)
    _is(ck.check_mavlink2(2, 3, 0), Level.PASS, "switched to 2")
    _is(ck.check_mavlink2(5, 0, 1), Level.WARN, "MAVLink 1", fix="param set MAV_PROTO_VER 2")
    _is(ck.check_mavlink2(0, 5, 1), Level.WARN, "next boot", fix="param set MAV_PROTO_VER 2")


def test_result_line():
    r = CheckResult("X", Level.FAIL, "found", "param set X 1", "why")
    assert r.line() == "FAIL  X: found; why -> fix: param set X 1"
    assert CheckResult("X", Level.PASS, "found", "ignored").line() == "PASS  X: found"


# ---- against the emulator ----------------------------------------------------------------------------

MEASURE_S = 0.6


def _check(port: int, rate: float = 250.0, vehicle=SIH, **kw) -> ck.CheckReport:
    return ck.run_check(f"udpin:127.0.0.1:{port}", vehicle, rate, MEASURE_S, wait_s=20.0, param_timeout_s=0.6, **kw)


def _set(srv, **params) -> None:
    with srv.locked() as px4:
        for k, v in params.items():
            px4.params.set(k, v)


MISCONFIGURED = dict(MAV_TYPE=0, MAV_FWDEXTSP=0, COM_OF_LOSS_T=0.0, COM_OBL_RC_ACT=0, COM_RC_IN_MODE=4,
                     THR_MDL_FAC=0.3, MC_ROLLRATE_P=0.2, MC_YAWRATE_K=0.5, COM_DISARM_LAND=-1.0)
CLEAN = dict(MAV_TYPE=2, MAV_FWDEXTSP=1, COM_OF_LOSS_T=1.0, COM_OBL_RC_ACT=5, COM_RC_IN_MODE=4, THR_MDL_FAC=0.0,
             MC_ROLLRATE_P=0.15, MC_YAWRATE_K=1.0, COM_DISARM_LAND=2.0)


def _ekf_ok(r: CheckResult) -> None:
    """EKF2 healthy: PASS on ESTIMATOR_STATUS, or WARN on SYS_STATUS alone (an emulator that does not send it)."""
    assert "SYS_STATUS AHRS present, enabled, healthy" in r.found, r.line()
    assert r.level == Level.PASS or (r.level == Level.WARN and "SYS_STATUS alone" in r.found), r.line()


def test_emulator_misconfigured_then_clean(emulator, monkeypatch):
    """One emulator: nine misconfigurations at once (exit 1, each item with its level and fix), four more,
    then a clean configuration (exit 0). The check sends SET_MESSAGE_INTERVAL and PARAM_REQUEST_READ only:
    no mode change, no arming, no setpoint."""
    commands: list[int] = []
    real = MavLink.command_async

    def spy(self, command, *params, **kw):
        commands.append(int(command))
        return real(self, command, *params, **kw)

    monkeypatch.setattr(MavLink, "command_async", spy)
    monkeypatch.setattr(MavLink, "send_rates_thrust", lambda *a, **k: pytest.fail("a setpoint was sent"))
    srv, port = emulator(params=MISCONFIGURED, estimator_startup_s=0.5)
    mode0 = srv.status().mode

    rep = _check(port)
    assert rep.exit_code == 1
    _is(rep.by_name("MAV_TYPE"), Level.FAIL, "GENERIC", fix="param set MAV_TYPE 2")
    _is(rep.by_name("MAV_FWDEXTSP"), Level.FAIL, fix="param set MAV_FWDEXTSP 1")
    _is(rep.by_name("COM_OF_LOSS_T"), Level.FAIL, "0 s", fix="param set COM_OF_LOSS_T 1.0")
    _is(rep.by_name("COM_OBL_RC_ACT"), Level.FAIL, "0 (Position)", "COM_RC_IN_MODE 4",
        fix="param set COM_OBL_RC_ACT 5")
    _is(rep.by_name("COM_RC_IN_MODE"), Level.WARN, "stick input disabled", fix="param set COM_RC_IN_MODE 0")
    _is(rep.by_name("THR_MDL_FAC"), Level.WARN, "0.3", fix="param set THR_MDL_FAC 0")
    gains = rep.by_name("rate-loop gains")
    _is(gains, Level.WARN, "MC_ROLLRATE_P 0.2", "MC_YAWRATE_I", "refit it or restore the gains",
        fix="param set MC_ROLLRATE_P 0.15")
    assert "param set MC_YAWRATE_K 1" in gains.fix
    _is(rep.by_name("COM_DISARM_LAND"), Level.WARN, fix="param set COM_DISARM_LAND 2.0")
    _is(rep.by_name("ATTITUDE_QUATERNION"), Level.PASS)
    _is(rep.by_name("link bandwidth"), Level.PASS, "no serial budget")
    _ekf_ok(rep.by_name("EKF2"))
    _is(rep.by_name("MAVLink 2"), Level.PASS)
    assert 4.0 < rep.observation.delivered["SYS_STATUS"] < 6.0  # PX4's default 5 Hz, counted by the check

    _set(srv, COM_OF_LOSS_T=1.5, COM_OBL_RC_ACT=6, MAV_TYPE=20, COM_RC_IN_MODE=1)
    rep = _check(port, rate=600.0)  # the emulator's attitude stream stops at its 250 Hz control rate
    assert rep.exit_code == 1
    _is(rep.by_name("COM_OF_LOSS_T"), Level.WARN, "1.5 s", fix="param set COM_OF_LOSS_T 1.0")
    _is(rep.by_name("COM_OBL_RC_ACT"), Level.FAIL, "Terminate", "falls", fix="param set COM_OBL_RC_ACT 5")
    _is(rep.by_name("MAV_TYPE"), Level.WARN, "VTOL")
    _is(rep.by_name("COM_RC_IN_MODE"), Level.WARN, "joystick only", fix="param set COM_RC_IN_MODE 4")
    att = rep.by_name("ATTITUDE_QUATERNION")
    _is(att, Level.WARN, "asked 600 Hz")
    delivered = rep.observation.delivered["ATTITUDE_QUATERNION"]
    assert 200 < delivered < 270 and f"--rate {round(delivered)}" in att.fix

    _set(srv, **CLEAN)
    rep = _check(port)
    assert rep.exit_code == 0, [r.line() for r in rep.results if r.level != Level.PASS]
    assert not [r for r in rep.results if r.level == Level.FAIL]
    for name in ("MAV_TYPE", "MAV_FWDEXTSP", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_DISARM_LAND", "THR_MDL_FAC",
                 "rate-loop gains", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HIGHRES_IMU", "EXTENDED_SYS_STATE",
                 "ATTITUDE_TARGET", "SYS_STATUS", "link bandwidth", "MAVLink 2"):
        assert rep.by_name(name).level == Level.PASS, rep.by_name(name).line()
    _is(rep.by_name("COM_RC_IN_MODE"), Level.WARN, "stick input disabled")  # a companion-only bench
    _ekf_ok(rep.by_name("EKF2"))

    assert commands and set(commands) == {mavlink.MAV_CMD_SET_MESSAGE_INTERVAL}
    st = srv.status()
    assert not st.armed and st.mode == mode0


def test_emulator_with_a_pilots_sticks(emulator):
    """A pilot's MAVLink joystick on the GCS link (COM_RC_IN_MODE 1): SYS_STATUS's RC_RECEIVER is present, so
    Position as the offboard-loss action is what operators fly (PASS), and so are the stick inputs."""
    from plant_emulator.pilot import Pilot

    pilot = Pilot("udpin:127.0.0.1:0")
    srv, port = emulator(params={"COM_RC_IN_MODE": 1, "COM_OBL_RC_ACT": 0}, estimator_startup_s=0.5,
                         gcs_bind=("127.0.0.1", 0), gcs_peer=("127.0.0.1", pilot.port))
    try:
        pilot.start(20.0)
        pilot.sticks()  # centred
        assert pilot.wait_vehicle_time(3.0)  # PX4 reports the sticks in SYS_STATUS up to 2 s late
        rep = _check(port)
    finally:
        pilot.stop()
    assert rep.observation.rc_present is True
    _is(rep.by_name("COM_OBL_RC_ACT"), Level.PASS, "0 (Position) with a pilot's sticks present", "flies on")
    _is(rep.by_name("COM_RC_IN_MODE"), Level.PASS, "1 (joystick only), a pilot's sticks present")


def test_emulator_before_ekf2_is_up(emulator):
    """PX4 before its estimator runs: no attitude, no position, SYS_STATUS's AHRS unhealthy: FAIL."""
    srv, port = emulator(lockstep=False, estimator_startup_s=120.0)
    rep = ck.run_check(f"udpin:127.0.0.1:{port}", SIH, 250.0, 0.5, wait_s=1.5, param_timeout_s=0.6)
    assert rep.exit_code == 1
    _is(rep.by_name("ATTITUDE_QUATERNION"), Level.FAIL, "none", fix="wait for EKF2")
    _is(rep.by_name("LOCAL_POSITION_NED"), Level.FAIL, "none")
    _is(rep.by_name("EKF2"), Level.FAIL, "unhealthy", fix="wait for EKF2")
    _is(rep.by_name("MAV_FWDEXTSP"), Level.PASS)  # the parameters are read all the same
    # the streams without a timestamp of their own are timed on arrival, attitude or not
    assert 4.0 < rep.observation.delivered["SYS_STATUS"] < 6.0
    assert rep.observation.delivered["EXTENDED_SYS_STATE"] > 40.0


def _cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    ap = ck.argparse.ArgumentParser()
    ck.add_arguments(ap)
    rc = ck.check_main(ap.parse_args(list(argv)), out=out, err=err)
    return rc, out.getvalue(), err.getvalue()


def test_cli_on_the_built_in_emulator():
    """`offboard check` without --connect: the built-in emulator (here in a thread), misconfigured."""
    rc, out, err = _cli("--emulator", "thread", "--measure-s", "0.5", "--emulator-param", "COM_OBL_RC_ACT=0")
    assert rc == 1, err
    lines = out.splitlines()
    assert len(lines) == 19 and all(ln.split()[0] in ("PASS", "WARN", "FAIL") for ln in lines)
    line = next(ln for ln in lines if "COM_OBL_RC_ACT" in ln)
    assert line.startswith("FAIL") and line.endswith("-> fix: param set COM_OBL_RC_ACT 5 (Hold; 4 Land)")
    assert "built-in emulator" in err and "FAIL (exit 1)" in err


def test_cli_bad_arguments_and_no_autopilot(tmp_path):
    assert _cli("--rate", "5000")[0] == 2
    assert _cli("--vehicle", "no_such_vehicle")[0] == 2
    bad = tmp_path / "v.yaml"
    bad.write_text("name: x\n")
    rc, _, err = _cli("--vehicle", str(bad))
    assert rc == 2 and "mass_kg" in err
    assert _cli("--emulator-param", "COM_OBL_RC_ACT")[0] == 2
    assert _cli("--measure-s", "0")[0] == 2
    from offboard.fly import free_udp_port

    rc, out, err = _cli("--connect", f"udpin:127.0.0.1:{free_udp_port()}", "--wait-s", "0.3")
    assert rc == 3 and out == "" and "no autopilot heartbeat" in err
