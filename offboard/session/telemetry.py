"""Telemetry assembly: from the link to the state the law sees.

:class:`Telemetry` owns the MAVLink link (:class:`offboard.link.MavLink`), the stream requests and their
delivered rates, the velocity observer (the vehicle file's ``estimator`` block: EKF2's velocity made
consistent with its position), the mission frame, and the words of the wait ("waiting for ...").
Every flight program reads the vehicle through it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ..control.types import VehicleState
from ..control.velocity_observer import VelocityBiasObserver, VelocityObserverConfig
from ..link import LinkConfig, MavLink, Tick
from .safety import tilt_deg

__all__ = ["Telemetry", "rate_or_none"]


def rate_or_none(x: float) -> float | None:
    return round(float(x), 2) if math.isfinite(x) else None


class Telemetry:
    """The link, its streams and the state assembly for one session.

    ``open()`` opens the link (raises :class:`offboard.link.LinkBusyError` / :class:`~offboard.link.LinkError`);
    ``poll`` returns the next :class:`~offboard.link.Tick`; ``observe`` feeds the velocity observer with every new
    position sample; ``mission_frame`` gives the state the law sees.
    """

    def __init__(self, link_config: LinkConfig, observer: VelocityObserverConfig,
                 on_statustext: Callable[[int, str], None] | None = None) -> None:
        self.config = link_config
        self.link: MavLink | None = None
        self._on_statustext = on_statustext
        self.vobs = VelocityBiasObserver(observer)
        self.vbias_max = 0.0
        self.plan: dict[str, float] = {}
        self.results: dict[str, str] = {}

    # ---- the link ----------------------------------------------------------------------------------
    def open(self) -> MavLink:
        link = MavLink(self.config, on_statustext=self._on_statustext)
        link.open()
        self.link = link
        return link

    def close(self) -> None:
        if self.link is not None:
            self.link.close()

    def poll(self, timeout_s: float) -> Tick | None:
        return self.link.poll(timeout_s)

    # ---- streams -----------------------------------------------------------------------------------
    def stream_plan(self, rate_hz: float, extra: dict[str, float] | None = None) -> dict[str, float]:
        plan = dict(self.link.stream_plan(rate_hz))
        if extra:
            plan.update(extra)
        return plan

    def request_stream(self, name: str, hz: float, on_tick: Callable[[Tick], None] | None) -> str:
        """MAV_CMD_SET_MESSAGE_INTERVAL for one stream (waits for its ACK, answering ticks meanwhile);
        returns the result's name."""
        res = self.link.request_streams(hz, {name: hz}, on_tick=on_tick)[name]
        self.plan[name] = hz
        self.results[name] = res.name
        return res.name

    def request_stream_off(self, name: str) -> str:
        """MAV_CMD_SET_MESSAGE_INTERVAL -1 (stop the stream); the result's name."""
        from ..link import mavlink

        msg_id = getattr(mavlink, f"MAVLINK_MSG_ID_{name}", None)
        if msg_id is None:
            return "UNKNOWN MESSAGE"
        res = self.link.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1.0, 0, 0, 0, 0, 0)
        return res.name

    def measured_rates(self) -> dict[str, float]:
        """Delivered rate of every stream asked for (vehicle time; nan: fewer than 2 samples)."""
        return {name: self.link.delivered_rate_hz(name) for name in self.plan}

    def rates_summary(self) -> dict[str, float | None]:
        return {k: rate_or_none(v) for k, v in self.measured_rates().items()}

    # ---- state -------------------------------------------------------------------------------------
    def observe(self, tick: Tick) -> None:
        """Feed the velocity observer with each position sample not used before (every tick, before arming
        or engaging too, so that the bias is known when the flight starts)."""
        s = tick.state
        if s is not None and tick.position_source == "new" and s.is_finite():
            self.vobs.update(tick.t, s.position, s.velocity)
            self.vbias_max = max(self.vbias_max, float(np.max(np.abs(self.vobs.bias))))

    def mission_frame(self, s: VehicleState, origin: np.ndarray) -> VehicleState:
        """The state the law sees: mission-frame position, and the velocity less the observer's bias."""
        return VehicleState(t=s.t, position=s.position - origin, velocity=self.vobs.correct(s.velocity),
                            attitude=s.attitude, body_rates=s.body_rates, acceleration=s.acceleration)

    def observer_summary(self) -> dict:
        vc = self.vobs.config
        return {"velocity_observer_rad_s": vc.bandwidths.tolist() if vc.enabled else None,  # [N, E, D]
                "velocity_bias_final_mps": self.vobs.bias.round(4).tolist() if vc.enabled else None,
                "velocity_bias_max_mps": rate_or_none(self.vbias_max) if vc.enabled else None}

    @staticmethod
    def problem(tick: Tick, stale_limit_s: float, at_rest: bool = True) -> str:
        """Why this sample's telemetry is not usable ('' when it is): no position, stale, non-finite, and
        (``at_rest``: before a take-off) moving, accelerating or tilted on the ground."""
        s = tick.state
        if s is None:
            return "no LOCAL_POSITION_NED/ODOMETRY sample yet"
        if tick.position_age_s > stale_limit_s:
            return f"position sample {tick.position_age_s * 1e3:.0f} ms old"
        if not s.is_finite():
            return "non-finite state"
        if not at_rest:
            return ""
        if float(np.linalg.norm(s.velocity)) > 0.5:
            return f"vehicle moving ({np.linalg.norm(s.velocity):.2f} m/s)"
        if s.acceleration is not None and float(np.linalg.norm(s.acceleration)) > 3.0:
            return f"acceleration {np.linalg.norm(s.acceleration):.1f} m/s^2 at rest (IMU or attitude wrong)"
        if tilt_deg(s) > 30.0:
            return f"tilted {tilt_deg(s):.0f} deg on the ground"
        return ""

    def waiting_for(self, requesting: bool, why_not_ready: str, last_problem: str, good_s: float) -> str:
        """What the wait is waiting for, in words."""
        link = self.link
        if link is None or link.status.heartbeats == 0:
            return f"the autopilot's heartbeat on {self.config.url}"
        if requesting:
            return "the stream requests to be answered"
        pos = link.position_msg
        if link.last_attitude_t is None:
            has_pos = link.last_position_t is not None
            return f"attitude telemetry (ATTITUDE_QUATERNION; {pos} {'arriving' if has_pos else 'none yet'})"
        quiet = time.perf_counter() - link.last_rx
        if quiet > 1.0:
            return f"attitude telemetry (no ATTITUDE_QUATERNION for {quiet:.0f} s)"
        if why_not_ready:
            return f"valid telemetry ({why_not_ready})"
        last = f"; last problem: {last_problem}" if last_problem else ""
        return f"telemetry to stay valid for {good_s:g} s{last}"
