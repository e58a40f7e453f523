"""Properties of the daemon's telemetry -> setpoint path, behind the link's own filters.

The link drops non-finite telemetry (tests/reliability/test_fuzz.py), so the flight session's own checks
are a second line that no well-formed flight reaches. Here the session is fed ticks directly, through a
stub link that records what would go on the wire, with seeded random states: plausible ones, and ones
with NaN, +-inf or huge values in any field. Over every tick:

* every setpoint sent is finite, its body rates within ``limits.max_body_rate_rad_s`` and its thrust
  within 0..1;
* a tick whose state is not finite sends nothing and stops commanding with the non-finite reason;
* a finite but absurd state (1e30 or 1e200 in a field) is either stopped by a limit (tilt, body rate,
  geofence) or flown with a clipped, finite setpoint (the law saturates; the link itself drops such
  values, see test_link);
* a controller that returns NaN (a bug) sends nothing and stops commanding with its reason.
"""

from __future__ import annotations

import math
import random
import time

import numpy as np

from offboard.control.types import RateThrustSetpoint, VehicleState
from offboard.link import LinkConfig, LinkStats, PendingCommand, Tick, VehicleStatus
from offboard.mission import load
from offboard.programs.takeoff_land import FlySession as FlightSession
from offboard.programs.takeoff_land import Phase
from offboard.session.config import SessionConfig
from tests.offboard.test_flight import ROOT

N_TICKS = 20_000
ABSURD = [math.nan, math.inf, -math.inf, 1e30, -1e30, 1e200, -1e200]


class StubLink:
    """What the session uses of :class:`offboard.link.MavLink` in flight: it records the setpoints."""

    def __init__(self) -> None:
        self.status = VehicleStatus(armed=True, heartbeats=1, heartbeat_rx=time.perf_counter(), heartbeat_seq=1)
        self.stats = LinkStats()
        self.sent: list[tuple[np.ndarray, float]] = []
        self.modes: list = []
        self.predict_max_s = 0.1
        self.last_reboot = None

    def send_rates_thrust(self, rates, thrust) -> float:
        self.sent.append((np.array(rates, dtype=float), float(thrust)))
        return time.perf_counter()

    def set_mode_async(self, mode) -> PendingCommand:
        self.modes.append(mode)
        return PendingCommand(176, (), 0.5, 3)


def _armed_session(mission) -> tuple[FlightSession, StubLink]:
    sess = FlightSession(mission, LinkConfig(), SessionConfig(install_signal_handlers=False))
    link = StubLink()
    sess.link = link
    sess.controller = mission.build_controller(sess.controller_name, sess.rate_hz)
    rest = VehicleState(t=10.0, position=np.zeros(3), velocity=np.zeros(3), acceleration=np.zeros(3))
    sess._t_now = 10.0
    sess._start_takeoff(Tick(rest, 10.0, time.perf_counter(), 0.0, 0.0, math.nan))
    return sess, link


def _state(rng: random.Random, t: float) -> tuple[VehicleState, bool]:
    """A state near the take-off path, each field made absurd with some probability."""
    pos = [rng.gauss(0, 0.2), rng.gauss(0, 0.2), rng.uniform(-1.2, 0.0)]
    vel = [rng.gauss(0, 0.3) for _ in range(3)]
    axis = np.array([rng.gauss(0, 1) for _ in range(3)])
    ang = rng.uniform(0, math.radians(20))
    q = [math.cos(ang / 2), *(math.sin(ang / 2) * axis / max(np.linalg.norm(axis), 1e-9))]
    w = [rng.gauss(0, 0.5) for _ in range(3)]
    acc = [rng.gauss(0, 1.0) for _ in range(3)]
    fields = [pos, vel, q, w, acc]
    if rng.random() < 0.3:
        f = rng.choice(fields)
        f[rng.randrange(len(f))] = rng.choice(ABSURD)
    s = VehicleState.__new__(VehicleState)  # bypass validation: what a broken link would hand over
    s.t, s.position, s.velocity = t, np.array(pos), np.array(vel)
    s.attitude, s.body_rates, s.acceleration = np.array(q), np.array(w), np.array(acc)
    finite = all(math.isfinite(v) for f in fields for v in f)
    return s, finite


def test_no_setpoint_from_a_bad_state_and_none_out_of_limits():
    mission = load(ROOT / "missions" / "hover.yaml")
    max_rate = float(mission.limits.max_body_rate_rad_s)
    rng = random.Random(20261215)
    sess, link = _armed_session(mission)
    t = 10.0
    sent = nonfinite = limit_stops = sessions = 0
    with np.errstate(over="ignore", invalid="ignore"):  # 1e200 squared, on purpose
        for _ in range(N_TICKS):
            t += 0.004
            s, finite = _state(rng, t)
            before = len(link.sent)
            sess._t_now = t
            sess._on_tick(Tick(s, t, time.perf_counter(), 0.0, 0.0, 0.004, position_source="new"))
            new = link.sent[before:]
            for rates, u in new:
                assert np.all(np.isfinite(rates)) and math.isfinite(u), (rates, u)
                assert np.all(np.abs(rates) <= max_rate + 1e-12) and 0.0 <= u <= 1.0, (rates, u)
            sent += len(new)
            if not finite:
                assert not new, "a setpoint was sent from a non-finite state"
                assert sess._stop_commanding and sess._failsafe == "non-finite state (NaN/inf in telemetry)"
                nonfinite += 1
            elif sess._stop_commanding:
                assert not new
                assert sess._failsafe.startswith(("controller output not finite", "controller error", "limit: ")), \
                    sess._failsafe
                limit_stops += 1
            if sess._stop_commanding or sess.phase != Phase.TAKEOFF:  # a fresh armed session for the next tick
                sess, link = _armed_session(mission)
                sessions += 1
                t = 10.0
    print(f"\n{N_TICKS} ticks: {sent} setpoints sent, all finite and within limits; {nonfinite} non-finite "
          f"states stopped, {limit_stops} absurd finite states stopped by a limit, {sessions} sessions")
    assert sent > N_TICKS // 2 and nonfinite > 1000


class NanController:
    """A controller with a bug: NaN out."""

    def reset(self, *_a) -> None:
        pass

    def update(self, *_a) -> RateThrustSetpoint:
        return RateThrustSetpoint(np.array([math.nan, 0.0, 0.0]), 10.0)


def test_a_nan_controller_output_is_never_sent():
    sess, link = _armed_session(load(ROOT / "missions" / "hover.yaml"))
    sess.controller = NanController()
    s = VehicleState(t=10.004, position=np.zeros(3), velocity=np.zeros(3), acceleration=np.zeros(3))
    sess._on_tick(Tick(s, 10.004, time.perf_counter(), 0.0, 0.0, 0.004, position_source="new"))
    assert link.sent == []
    assert sess._failsafe == "controller output not finite (NaN/inf): stopped commanding"
    assert sess.phase == Phase.ABORT and link.modes  # and the safe mode was asked for
