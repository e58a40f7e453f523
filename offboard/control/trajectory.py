"""Reference trajectories x_T in C^4 with derivatives up to the 4th (the paper needs x_T in C^4).

Every trajectory is a pure function of time: ``sample(t) -> Reference`` (NED, metres, relative to the
mission origin), with ``duration`` in seconds. Past ``duration`` a trajectory holds its final point.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import comb, cos, exp, pi, sin
from typing import Protocol

import numpy as np

from .types import Reference


class Trajectory(Protocol):
    duration: float

    def sample(self, t: float) -> Reference: ...


def _filter_matrix(order: int, bandwidth: float) -> np.ndarray:
    """Companion matrix of omega^n / (s + omega)^n with state [x, x', ..., x^(n-1)]."""
    A = np.zeros((order, order))
    A[:-1, 1:] = np.eye(order - 1)
    # (s + w)^n = sum_k C(n, k) w^(n-k) s^k
    A[-1, :] = [-comb(order, k) * bandwidth ** (order - k) for k in range(order)]
    return A


@dataclass
class SetpointTrajectory:
    """Set points x_C smoothed by an n-th order critically damped filter omega^n / (s + omega)^n.

    This is Section IV's "desired trajectory x_T in C^4 by way of a linear filter". Each axis is filtered
    separately; the filter starts at rest at the first set point. Evaluation is exact (matrix exponential
    from the last set-point change), so ``sample`` may be called at any t in any order. The filter's
    companion matrix A has the single eigenvalue -omega, so (A + omega I)^n = 0 and
    e^{A t} = e^{-omega t} sum_{k<n} t^k (A + omega I)^k / k! in closed form (a few microseconds, where a
    general expm costs milliseconds on the control loop's hot path).

    setpoints: list of (t_s, (3,) position m), times strictly increasing, the first at t = 0.
    bandwidth: omega in rad/s; order: n >= 5 so that x, ..., x^(4) are continuous.
    start: (3,) where the filter rests at t = 0 (default: the first set point).
    start_velocity: (3,) the filter's velocity at t = 0 (default: at rest); its higher derivatives start at
    zero. A reference that takes over a moving vehicle starts from its velocity.
    """

    setpoints: list[tuple[float, np.ndarray]]
    bandwidth: float = 2.0
    order: int = 5
    duration: float = 10.0
    yaw_rate: float = 0.0
    start: np.ndarray | None = None
    start_velocity: np.ndarray | None = None
    _times: np.ndarray = field(init=False, repr=False)
    _targets: np.ndarray = field(init=False, repr=False)
    _A: np.ndarray = field(init=False, repr=False)
    _terms: list[np.ndarray] = field(init=False, repr=False)
    _segments: list[list[np.ndarray]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.order < 5:
            raise ValueError(f"order must be >= 5 for a C^4 reference, got {self.order}")
        if not self.bandwidth > 0:
            raise ValueError(f"bandwidth must be positive, got {self.bandwidth}")
        if not self.setpoints:
            raise ValueError("at least one set point is needed")
        times = np.array([float(t) for t, _ in self.setpoints])
        if times[0] != 0.0 or np.any(np.diff(times) <= 0):
            raise ValueError("set-point times must start at 0 and increase strictly")
        self._times = times
        self._targets = np.array([np.asarray(p, dtype=float).reshape(3) for _, p in self.setpoints])
        self._A = _filter_matrix(self.order, self.bandwidth)
        nil = self._A + self.bandwidth * np.eye(self.order)  # nilpotent: (A + omega I)^order = 0
        terms = [np.eye(self.order)]
        for k in range(1, self.order):
            terms.append(terms[-1] @ nil / k)
        self._terms = terms
        # filter state (order x 3) at each set-point change; rest at the first set point
        s = np.zeros((self.order, 3))
        s[0] = self._targets[0] if self.start is None else np.asarray(self.start, dtype=float).reshape(3)
        if self.start_velocity is not None:
            s[1] = np.asarray(self.start_velocity, dtype=float).reshape(3)
        starts = [s]
        for k in range(1, len(times)):
            s = self._propagate(starts[-1], self._targets[k - 1], times[k] - times[k - 1])
            starts.append(s)
        # per segment k, the terms of its response e^{A dt} (s_k - [x_C, 0, ...]) = e^{-omega dt} sum_j dt^j V_kj
        # with V_kj = terms_j (s_k - [x_C, 0, ...]) (order x 3 each), for sample()'s Horner in dt
        self._segments = []
        for s0, target in zip(starts, self._targets):
            e = s0.copy()
            e[0] -= target
            self._segments.append([m @ e for m in terms])

    def _expm(self, dt: float) -> np.ndarray:
        """e^{A dt} by the closed form of the class docstring (Horner in dt)."""
        acc = self._terms[-1]
        for m in reversed(self._terms[:-1]):
            acc = acc * dt + m
        return exp(-self.bandwidth * dt) * acc

    def _propagate(self, s0: np.ndarray, target: np.ndarray, dt: float) -> np.ndarray:
        # the equilibrium for a constant input x_C is [x_C, 0, ..., 0]
        e = s0.copy()
        e[0] -= target
        e = self._expm(dt) @ e
        e[0] += target
        return e

    def sample(self, t: float) -> Reference:
        t = max(0.0, float(t))
        k = int(np.searchsorted(self._times, t, side="right") - 1)
        dt = t - float(self._times[k])
        v = self._segments[k]
        acc = v[-1]
        for m in v[-2::-1]:
            acc = acc * dt + m
        s = exp(-self.bandwidth * dt) * acc
        s[0] += self._targets[k]
        return Reference.trusted(s[0], s[1], s[2], s[3], s[4], float(self.yaw_rate))


_HALF_PI = tuple(k * pi / 2 for k in range(5))  # k pi / 2 (the phase of the k-th derivative of sin)


def _smoothstep_c3(u: float) -> tuple[float, float, float, float, float]:
    """h(u) = 35u^4 - 84u^5 + 70u^6 - 20u^7 on [0, 1] and its integral and first 3 derivatives.

    Returns (H, h, h', h'', h''') with H(u) = int_0^u h. h rises from 0 to 1 with h', h'', h''' zero at
    both ends, so a rate ramped by h keeps the 4th derivative of the path bounded.
    """
    u = min(max(u, 0.0), 1.0)
    H = 7 * u**5 - 14 * u**6 + 10 * u**7 - 2.5 * u**8
    h = 35 * u**4 - 84 * u**5 + 70 * u**6 - 20 * u**7
    h1 = 140 * u**3 - 420 * u**4 + 420 * u**5 - 140 * u**6
    h2 = 420 * u**2 - 1680 * u**3 + 2100 * u**4 - 840 * u**5
    h3 = 840 * u - 5040 * u**2 + 8400 * u**3 - 4200 * u**4
    return H, h, h1, h2, h3


@dataclass
class _PhaseProfile:
    """theta(t): rate omega ramped up over ramp_s from rest, cruised, and ramped down to rest at duration."""

    omega: float
    duration: float
    ramp_s: float

    def __post_init__(self) -> None:
        if not (self.ramp_s > 0 and self.duration >= 2 * self.ramp_s):
            raise ValueError("duration must be at least twice the ramp time, and the ramp positive")

    def derivatives(self, t: float) -> tuple[float, float, float, float, float]:
        """(theta, theta', theta'', theta''', theta'''') at t (rad, rad/s, ...)."""
        w, Tr, Tf = self.omega, self.ramp_s, self.duration
        t = min(max(t, 0.0), Tf)
        cruise = Tf - 2 * Tr
        if t < Tr:
            H, h, h1, h2, h3 = _smoothstep_c3(t / Tr)
            return (w * Tr * H, w * h, w * h1 / Tr, w * h2 / Tr**2, w * h3 / Tr**3)
        theta_up = w * Tr * 0.5  # int_0^1 h = 1/2
        if t <= Tr + cruise:
            return (theta_up + w * (t - Tr), w, 0.0, 0.0, 0.0)
        # ramp down: mirror image of the ramp up
        r = Tf - t
        H, h, h1, h2, h3 = _smoothstep_c3(r / Tr)
        total = 2 * theta_up + w * cruise
        return (total - w * Tr * H, w * h, -w * h1 / Tr, w * h2 / Tr**2, -w * h3 / Tr**3)


def _chain(p, th) -> list[np.ndarray]:
    """Faa di Bruno up to order 4: derivatives of p(theta(t)) from d^k p / d theta^k (p: 5 triples of
    floats) and theta^(k) (th: 5 floats), each returned as a (3,) array:

    d1 = p1 t1, d2 = p2 t1^2 + p1 t2, d3 = p3 t1^3 + 3 p2 t1 t2 + p1 t3,
    d4 = p4 t1^4 + 6 p3 t1^2 t2 + p2 (3 t2^2 + 4 t1 t3) + p1 t4 (on floats: a hot path)."""
    t1, t2, t3, t4 = float(th[1]), float(th[2]), float(th[3]), float(th[4])
    t11, c32, c33 = t1 * t1, 3.0 * t1 * t2, t1**3
    c42, c43, c44 = 3.0 * t2 * t2 + 4.0 * t1 * t3, 6.0 * t1 * t1 * t2, t1**4
    p0, (a0, a1, a2), (b0, b1, b2), (c0, c1, c2), (e0, e1, e2) = p
    return [np.array(p0, dtype=float),
            np.array((t1 * a0, t1 * a1, t1 * a2)),
            np.array((t2 * a0 + t11 * b0, t2 * a1 + t11 * b1, t2 * a2 + t11 * b2)),
            np.array((t3 * a0 + c32 * b0 + c33 * c0, t3 * a1 + c32 * b1 + c33 * c1, t3 * a2 + c32 * b2 + c33 * c2)),
            np.array((t4 * a0 + c42 * b0 + c43 * c0 + c44 * e0, t4 * a1 + c42 * b1 + c43 * c1 + c44 * e1,
                      t4 * a2 + c42 * b2 + c43 * c2 + c44 * e2))]


class _RampedPath:
    """A closed path p(theta) flown ``laps`` times at ``period`` s per lap, its rate ramped in and out over
    ``ramp_s`` (C^3 smoothstep) so that x_T is C^4 and starts and ends at rest. Subclasses give the path's
    theta-derivatives."""

    period: float
    laps: float
    ramp_s: float
    yaw_rate: float

    def _setup(self) -> None:
        if not (self.period > 0 and self.laps > 0):
            raise ValueError("period and laps must be positive")
        omega = 2 * np.pi / self.period
        # the total angle omega * (duration - ramp_s) is 2 pi laps
        self.duration = 2 * np.pi * self.laps / omega + self.ramp_s
        self._phase = _PhaseProfile(omega, self.duration, self.ramp_s)

    def _path(self, theta: float) -> list[tuple[float, float, float]]:
        """[p, dp/dtheta, ..., d^4p/dtheta^4] at theta, each a triple of floats."""
        raise NotImplementedError

    def sample(self, t: float) -> Reference:
        th = self._phase.derivatives(t)
        d = _chain(self._path(th[0]), th)
        return Reference.trusted(d[0], d[1], d[2], d[3], d[4], float(self.yaw_rate))


@dataclass
class CircleTrajectory(_RampedPath):
    """Horizontal circle of ``radius`` (m) flown ``laps`` times in ``period`` s per lap, at depth ``z`` (m, NED).

    Starts and ends at rest at the origin (the centre is at (-radius, 0)); the angular rate is ramped in and
    out over ``ramp_s`` with a C^3 smoothstep so that all derivatives up to the 4th are continuous.
    """

    radius: float = 1.0
    period: float = 8.0
    laps: float = 2.0
    z: float = 0.0
    ramp_s: float = 3.0
    yaw_rate: float = 0.0
    duration: float = field(init=False)

    def __post_init__(self) -> None:
        if not self.radius > 0:
            raise ValueError("radius must be positive")
        self._setup()

    def _path(self, theta: float) -> list[tuple[float, float, float]]:
        r = self.radius
        p = [(r * cos(theta + k * pi / 2), r * sin(theta + k * pi / 2), 0.0) for k in range(5)]
        p[0] = (p[0][0] + -r, p[0][1] + 0.0, 0.0 + self.z)
        return p


@dataclass
class FigureEightTrajectory(_RampedPath):
    """Figure eight (lemniscate of Gerono): x = a sin(theta), y = (b/2) sin(2 theta), at depth z.

    ``period`` s per loop, ``laps`` loops, ramped in and out like :class:`CircleTrajectory`; starts and ends
    at rest at the origin.
    """

    length: float = 2.0  # a: half-extent along x (m)
    width: float = 1.0  # b: half-extent along y (m)
    period: float = 10.0
    laps: float = 2.0
    z: float = 0.0
    ramp_s: float = 3.0
    yaw_rate: float = 0.0
    duration: float = field(init=False)

    def __post_init__(self) -> None:
        if not (self.length > 0 and self.width > 0):
            raise ValueError("length and width must be positive")
        self._setup()

    def _path(self, theta: float) -> list[tuple[float, float, float]]:
        a, b = self.length, self.width
        h, th2 = 0.5 * b, 2 * theta  # the k-th derivative: sin(theta + k pi / 2), 2^k sin(2 theta + k pi / 2)
        return [(a * sin(theta) + 0.0, h * 1 * sin(th2) + 0.0, 0.0 + self.z),
                (a * sin(theta + _HALF_PI[1]), h * 2 * sin(th2 + _HALF_PI[1]), 0.0),
                (a * sin(theta + _HALF_PI[2]), h * 4 * sin(th2 + _HALF_PI[2]), 0.0),
                (a * sin(theta + _HALF_PI[3]), h * 8 * sin(th2 + _HALF_PI[3]), 0.0),
                (a * sin(theta + _HALF_PI[4]), h * 16 * sin(th2 + _HALF_PI[4]), 0.0)]


@dataclass
class ShiftedTrajectory:
    """Another trajectory delayed by ``t0`` s and offset by ``offset`` m (holding its start before t0)."""

    inner: Trajectory
    t0: float = 0.0
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def duration(self) -> float:
        return self.t0 + self.inner.duration

    def sample(self, t: float) -> Reference:
        r = self.inner.sample(max(0.0, t - self.t0))
        r.position = r.position + self.offset
        return r


def smooth_move(start, end, duration: float) -> SetpointTrajectory:
    """A C^4 point-to-point move (used for take-off and landing legs): a set point filtered so that it
    arrives within 0.4 % at ``duration`` (bandwidth 13 / duration for the 5th-order filter)."""
    start = np.asarray(start, dtype=float)
    end = np.asarray(end, dtype=float)
    bw = 13.0 / max(duration, 1e-3)
    return SetpointTrajectory([(0.0, end)], bandwidth=bw, duration=duration, start=start)


__all__ = [
    "CircleTrajectory",
    "FigureEightTrajectory",
    "SetpointTrajectory",
    "ShiftedTrajectory",
    "Trajectory",
    "smooth_move",
]
