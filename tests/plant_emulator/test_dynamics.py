"""dynamics: quaternion helpers, RK4 order, disturbance evaluation, Gauss-Markov gusts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant_emulator import dynamics as dyn
from plant_emulator.scenario import Disturbance, Sine, WindParams, load_scenario

angles = st.floats(min_value=-3.0, max_value=3.0, allow_nan=False)


@settings(max_examples=30, deadline=None)
@given(angles, st.floats(-1.5, 1.5), angles)
def test_quaternion_helpers_roundtrip(roll, pitch, yaw):
    q = dyn.quat_from_euler(roll, pitch, yaw)
    r = dyn.quat_to_rotmat(q)
    assert np.allclose(r.T @ r, np.eye(3), atol=1e-12) and np.linalg.det(r) == pytest.approx(1.0)
    # R = Rz Ry Rx
    cz, sz, cy, sy, cx, sx = (math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch), math.cos(roll),
                              math.sin(roll))
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    assert np.allclose(r, rz @ ry @ rx, atol=1e-12)
    assert np.allclose(dyn.rotmat_to_quat(r), dyn.quat_normalize(q), atol=1e-9)
    assert np.allclose(dyn.quat_to_euler(q), [roll, pitch, yaw], atol=1e-9)
    assert dyn.yaw_of_quaternion(*q) == pytest.approx(yaw, abs=1e-9)
    lw, lx, ly, lz = dyn.level_quaternion(*q)
    assert lx == 0.0 and ly == 0.0 and math.atan2(2 * lw * lz, 1 - 2 * lz * lz) == pytest.approx(yaw)


def test_quaternion_product_composes_rotations():
    a = dyn.quat_from_rotvec([0.3, -0.2, 0.5])
    b = dyn.quat_from_rotvec([-0.1, 0.4, 0.2])
    assert np.allclose(dyn.quat_to_rotmat(dyn.quat_multiply(a, b)), dyn.quat_to_rotmat(a) @ dyn.quat_to_rotmat(b))
    assert np.allclose(dyn.quat_multiply(a, dyn.quat_conjugate(a)), [1, 0, 0, 0])
    v = np.array([0.2, 0.0, 0.0])
    assert np.allclose(dyn.quat_to_rotmat(dyn.quat_from_rotvec(v)) @ [0, 1, 0], [0, math.cos(0.2), math.sin(0.2)])
    assert np.allclose(dyn.quat_from_rotvec(np.zeros(3)), [1, 0, 0, 0])


def test_sine_sum_matches_disturbance():
    d = Disturbance(constant=np.array([0.1, -0.2, 0.3]),
                    sines=(Sine(0, 1.0, 2.0, 0.5), Sine(2, -0.5, 7.0), Sine(0, 0.25, 1.0, -1.0)))
    f = dyn.SineSum(d)
    for t in (0.0, 0.3, 12.7):
        assert np.allclose(f(t), d(t))
        assert d(t)[0] == pytest.approx(0.1 + math.sin(2 * t + 0.5) + 0.25 * math.sin(t - 1.0))
    assert dyn.SineSum(Disturbance(constant=np.zeros(3)))(5.0) == (0.0, 0.0, 0.0)


def _rk4_error(h: float) -> float:
    """Error after 1 s of a thrust-free tumble with zeta_omega ~ sin: compared to a fine reference."""
    sc = load_scenario("paper_table1", overrides={"inertia": [0.01, 0.02, 0.03]})

    def run(hh: float) -> np.ndarray:
        body = dyn.RigidBody(sc)
        body.thrust_cmd = 3.0
        body.torque = (1e-3, 0.0, -1e-3)
        s = [0.0] * 14
        s[6], s[10], s[11], s[12] = 1.0, 1.0, 0.2, 2.0
        n = round(1.0 / hh)
        for k in range(n):
            s = body.step(k * hh, s, hh)
        return np.array(s)

    return float(np.max(np.abs(run(h) - run(h / 8))))


def test_rk4_is_fourth_order():
    e1, e2 = _rk4_error(0.02), _rk4_error(0.01)
    assert 12.0 < e1 / e2 < 20.0  # 2^4 = 16


def test_gust_process_statistics():
    h, tau, sigma = 0.01, 0.5, 0.8
    wind = WindParams(mean_mps=np.zeros(3), gust_sigma_mps=np.array([sigma, sigma, 0.0]),
                      gust_time_constant_s=np.array([tau, tau, tau]))
    g = dyn.GustProcess(wind, h, np.random.default_rng(1))
    xs = []
    for _ in range(100_000):
        g.step()
        xs.append(g.value[0:3])
    xs = np.array(xs)
    assert xs[:, 0].std() == pytest.approx(sigma, rel=0.05)
    assert np.all(xs[:, 2] == 0.0)
    lag = round(tau / h)  # autocorrelation e^-1 at one time constant
    x = xs[:, 1]
    rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert rho == pytest.approx(math.exp(-1.0), abs=0.05)


def test_gusts_off_are_exactly_zero():
    wind = WindParams(mean_mps=np.ones(3), gust_sigma_mps=np.zeros(3), gust_time_constant_s=np.ones(3))
    g = dyn.GustProcess(wind, 0.001, np.random.default_rng(0))
    g.step()
    assert g.value == [0.0, 0.0, 0.0] and not g.enabled


def test_rest_on_ground_levels_keeps_heading():
    q = dyn.quat_from_euler(0.3, -0.2, 1.0)
    s = [1.0, 2.0, 0.5, 1.0, 1.0, 3.0, *q, 1.0, 2.0, 3.0, 7.0]
    dyn.rest_on_ground(s, 0.0)
    assert s[:6] == [1.0, 2.0, 0.0, 0.0, 0.0, 0.0] and s[10:13] == [0.0, 0.0, 0.0] and s[13] == 7.0
    assert np.allclose(dyn.quat_to_euler(s[6:10]), [0.0, 0.0, 1.0])
