"""Link bandwidth (pure): the bytes per second of MAVLink 2 streams, what a serial link carries, and the
highest control rate whose streams fit it. ``offboard check`` reports it; ``offboard fly`` and ``serve`` fly
at the rate a serial link carries (:meth:`offboard.session.core.Session._fit_link`).

PX4 gives each MAVLink instance a budget in bytes per second (MAV_x_RATE; 0, the default, means half the
wire: baud / 20, mavlink_main.cpp) and slows every stream by one factor when the configured streams would
need more (Mavlink::update_rate_mult, never below 5 %). A frame is its payload plus 12 bytes (MAVLink 2, no
signature).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

from ..link import is_serial_url

__all__ = [
    "FRAME_OVERHEAD_BYTES",
    "PAYLOAD_BYTES",
    "PX4_KEPT_STREAMS",
    "THIN_LINK_OFF",
    "THIN_STATUSTEXT_HZ",
    "max_rate_for_link",
    "px4_serial_budget_bytes_s",
    "serial_link",
    "stream_bytes_per_s",
    "wire_bytes_per_s",
]

#: MAVLink 2 payload bytes with the extension fields (what PX4's streams count in get_size()); a frame
#: is the payload + FRAME_OVERHEAD_BYTES (10 header + 2 CRC, unsigned)
PAYLOAD_BYTES: dict[str, int] = {
    "HEARTBEAT": 9,
    "SYS_STATUS": 43,
    "ATTITUDE_QUATERNION": 48,
    "LOCAL_POSITION_NED": 28,
    "ODOMETRY": 233,
    "HIGHRES_IMU": 63,
    "EXTENDED_SYS_STATE": 2,
    "ATTITUDE_TARGET": 37,
    "CURRENT_MODE": 9,
    "ESTIMATOR_STATUS": 42,
    "HIL_STATE_QUATERNION": 64,
    "STATUSTEXT": 54,
    "OPEN_DRONE_ID_LOCATION": 59,
    "OPEN_DRONE_ID_SYSTEM": 54,
    "PING": 14,
}
FRAME_OVERHEAD_BYTES = 12


def stream_bytes_per_s(plan: Mapping[str, float]) -> float:
    """Bytes per second of MAVLink 2 frames for streams at these rates (name -> Hz)."""
    total = 0.0
    for name, hz in plan.items():
        if name not in PAYLOAD_BYTES:
            raise ValueError(f"no frame size known for {name} (known: {', '.join(sorted(PAYLOAD_BYTES))})")
        total += (PAYLOAD_BYTES[name] + FRAME_OVERHEAD_BYTES) * max(0.0, float(hz))
    return total


def wire_bytes_per_s(baud: int) -> float:
    """A serial link's capacity: 10 bits per byte (8N1)."""
    return baud / 10.0


def px4_serial_budget_bytes_s(baud: int, mav_rate_bytes_s: float = 0.0) -> float:
    """What PX4 lets its streams use on a serial link: MAV_x_RATE, or with MAV_x_RATE 0 (the default)
    half the wire, baud / 20 (mavlink_main.cpp); every stream is slowed by the same factor beyond it."""
    return float(mav_rate_bytes_s) if mav_rate_bytes_s > 0 else baud / 20.0


def max_rate_for_link(baud: int, messages: Callable[[float], Mapping[str, float]] | Iterable[str],
                      *, budget_bytes_s: float | None = None, max_rate_hz: int = 2000) -> int:
    """The highest control rate (whole Hz, 0 when not even 1 Hz fits) whose streams fit a serial link.

    messages: a plan (control rate -> {message: Hz}: the daemon's streams with their caps and fixed rates),
    or message names all sent at the control rate. budget_bytes_s:
    the bytes per second they may use (default the wire, baud / 10; PX4's own default budget is
    :func:`px4_serial_budget_bytes_s`, half that)."""
    if callable(messages):
        plan = messages
    else:
        names = tuple(messages)

        def plan(r: float) -> Mapping[str, float]:
            return {n: r for n in names}
    budget = wire_bytes_per_s(baud) if budget_bytes_s is None else float(budget_bytes_s)

    def fits(r: int) -> bool:
        return stream_bytes_per_s(plan(float(r))) <= budget

    if not fits(1):
        return 0
    if fits(max_rate_hz):
        return max_rate_hz
    lo, hi = 1, max_rate_hz  # fits(lo), not fits(hi): the bytes grow with the rate
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if fits(mid):
            lo = mid
        else:
            hi = mid
    return lo


def serial_link(url: str, default_baud: int = 921600) -> tuple[str, int, bool] | None:
    """(device, baud, baud_given) of a serial URL (``/dev/ttyUSB0:57600``, ``serial:/dev/ttyS1``,
    ``COM3:115200``, a pseudo-terminal's path), None for a network one."""
    u = url.removeprefix("serial:")
    if not is_serial_url(url):
        return None
    dev, _, b = u.rpartition(":")
    if dev and b.isdigit():
        return dev, int(b), True
    return u, int(default_baud), False


#: PX4's default onboard-link streams the daemon does not read (SITL: ATTITUDE 100 Hz, GLOBAL_POSITION_INT 50,
#: ODOMETRY 30, ALTITUDE and TIMESYNC 10, ...): on a link too thin for the control rate they are turned off
#: (MAV_CMD_SET_MESSAGE_INTERVAL -1), or PX4's one factor would slow the daemon's streams for them
THIN_LINK_OFF = ("ATTITUDE", "GLOBAL_POSITION_INT", "ODOMETRY", "ALTITUDE", "VFR_HUD", "TIMESYNC", "HIGHRES_IMU",
                 "ESTIMATOR_STATUS", "POSITION_TARGET_LOCAL_NED", "POSITION_TARGET_GLOBAL_INT", "SERVO_OUTPUT_RAW",
                 "BATTERY_STATUS", "ATTITUDE_TARGET", "DISTANCE_SENSOR", "GPS_GLOBAL_ORIGIN", "SCALED_PRESSURE",
                 "SYSTEM_TIME", "VIBRATION")  # (the ones in the daemon's own plan are asked for at its rates instead)

#: PX4's onboard streams the daemon keeps whatever the link: they count against the budget too (PX4 counts a
#: configured stream at its full size and rate: STATUSTEXT's 20 Hz of 66 B, slowed to 2 Hz on a thin link;
#: the Open Drone ID streams are left alone: Remote ID is not the daemon's to turn off)
PX4_KEPT_STREAMS = {"HEARTBEAT": 1.0, "SYS_STATUS": 5.0, "STATUSTEXT": 20.0, "OPEN_DRONE_ID_LOCATION": 1.0,
                    "OPEN_DRONE_ID_SYSTEM": 1.0, "PING": 1.0}
THIN_STATUSTEXT_HZ = 2.0
