"""MAVSDK (the native ``mavsdk`` 4.x PyPI binding) flies the emulator in real time: connect, read
telemetry, arm, attitude-rate offboard climb, stop offboard into Hold."""

from __future__ import annotations

import asyncio
import math
import socket
import time

import pytest

from plant_emulator.server import EmulatorServer

mavsdk = pytest.importorskip("mavsdk", reason="the mavsdk package (native MAVSDK binding, >= 4) is not installed")

from mavsdk import log_subscribe  # noqa: E402
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import AttitudeRate, OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


async def _first(agen, pred=lambda x: True, timeout: float = 5.0):
    """First item of an async generator satisfying pred (the generator is closed afterwards)."""
    async def take():
        async for item in agen:
            if pred(item):
                return item
    try:
        return await asyncio.wait_for(take(), timeout)
    finally:
        await agen.aclose()


async def _until(getter, pred, timeout: float = 5.0, period: float = 0.1):
    deadline = time.monotonic() + timeout
    while True:
        value = await getter()
        if pred(value):
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"last value {value}")
        await asyncio.sleep(period)


async def _flow(srv: EmulatorServer, port: int) -> dict[str, object]:
    seen: dict[str, object] = {}
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER))
    try:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(10.0)
        assert system is not None, "MAVSDK found no autopilot"
        tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)

        pv = await _first(tel.subscribe_position_velocity_ned())
        seen["position_down"] = pv.position.down_m
        seen["velocity_down"] = pv.velocity.down_m_s
        q = await _first(tel.subscribe_attitude_quaternion())
        seen["q"] = (q.w, q.x, q.y, q.z)
        await tel.set_rate_imu(200.0)
        downs: list[float] = []  # averaged over 1 s: the SIH twin's accelerometer is noisy (1.7 m/s^2 in z)
        await _first(tel.subscribe_imu(), lambda i: downs.append(i.acceleration_frd.down_m_s2) or len(downs) >= 200)
        seen["imu_down"] = sum(downs) / len(downs)
        seen["armed0"] = await _first(tel.subscribe_armed())
        seen["mode0"] = await _first(tel.subscribe_flight_mode())
        seen["in_air0"] = await _first(tel.subscribe_in_air())

        await act.arm()
        seen["armed1"] = await _until(tel.armed, bool, 5.0)

        await off.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.62))  # must be set before start()
        await off.start()
        seen["mode1"] = await _until(tel.flight_mode, lambda m: m == FlightMode.OFFBOARD, 5.0)
        pv = await _until(tel.position_velocity_ned, lambda p: p.position.down_m < -1.5, 10.0, 0.05)
        await off.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.49))  # about hover
        seen["climbed_down"] = pv.position.down_m
        seen["in_air1"] = await _until(tel.in_air, bool, 5.0)

        await off.stop()
        seen["mode2"] = await _until(tel.flight_mode, lambda m: m == FlightMode.HOLD, 5.0)
        z0 = srv.status().position_ned[2]
        await asyncio.sleep(2.0)
        seen["hold_drift"] = abs(srv.status().position_ned[2] - z0)
        seen["armed2"] = await tel.armed()
    finally:
        sdk.destroy()
    return seen


def test_mavsdk_connect_arm_offboard_climb_hold() -> None:
    log_subscribe(lambda level, message, file, line: True)  # keep MAVSDK's console output quiet
    port = _free_udp_port()
    # real time: a 1 s EKF2 start-up instead of px4_sih_quadx's 36 s
    srv = EmulatorServer(bind=("127.0.0.1", 0), peer=("127.0.0.1", port), lockstep=False, speed=1.0, seed=0,
                         estimator_startup_s=1.0)
    srv.start()
    w0 = time.monotonic()
    try:
        seen = asyncio.run(asyncio.wait_for(_flow(srv, port), 35.0))
    finally:
        srv.stop()
    assert srv.error is None
    assert time.monotonic() - w0 < 40.0
    assert abs(seen["position_down"]) < 0.2 and abs(seen["velocity_down"]) < 0.3
    w, x, y, z = seen["q"]
    assert w == pytest.approx(1.0, abs=0.01) and math.isfinite(x)
    assert seen["imu_down"] == pytest.approx(-9.81, abs=0.5)  # FRD specific force at rest
    assert seen["armed0"] is False and seen["in_air0"] is False
    assert seen["mode0"] == FlightMode.HOLD
    assert seen["armed1"] is True
    assert seen["mode1"] == FlightMode.OFFBOARD
    assert seen["climbed_down"] < -1.5 and seen["in_air1"] is True
    assert seen["mode2"] == FlightMode.HOLD
    assert seen["hold_drift"] < 0.8 and seen["armed2"] is True
    # MAVSDK asked for AUTOPILOT_VERSION and streamed setpoints at its own rate
    assert srv.px4.counters["commands"] > 0 and srv.px4.counters["setpoints"] > 20
