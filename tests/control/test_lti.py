"""L1 norms, state-space algebra and bandwidths of offboard.control.lti, against closed forms."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.linalg import expm

from offboard.control.lti import (
    L1NormResult,
    StateSpace,
    bandwidth_3db,
    l1_norm,
    l1_norm_ss,
    phi,
    ss_blockdiag,
    zoh,
)


def oscillator(wn: float, zeta: float) -> StateSpace:
    """wn^2 / (s^2 + 2 zeta wn s + wn^2)."""
    A = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    return StateSpace(A, np.array([[0.0], [wn**2]]), np.array([[1.0, 0.0]]), np.zeros((1, 1)))


def oscillator_l1_exact(wn: float, zeta: float) -> float:
    """int_0^inf |wn^2/wd e^{-a t} sin(wd t)| dt summed over half periods in closed form:
    each half period [k pi/wd, (k+1) pi/wd] contributes (wn^2/wd) wd/(a^2 + wd^2) (e^{-a t_k} + e^{-a t_k+1})."""
    a = zeta * wn
    wd = wn * np.sqrt(1 - zeta**2)
    amp = wn**2 / wd
    # geometric series: sum_k (q^k + q^{k+1}) = (1 + q) / (1 - q), q = e^{-a pi / wd}
    q = np.exp(-a * np.pi / wd)
    return float(amp * wd / (a * a + wd * wd) * (1 + q) / (1 - q))


# ------------------------------------------------------------------------------------------------------
# closed forms
# ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("a", [0.01, 1.0, 60.0, 11529.4])
def test_first_order_lag_has_norm_one(a):
    r = l1_norm(np.array([[-a]]), np.array([[a]]), np.array([[1.0]]))
    assert isinstance(r, L1NormResult)
    assert r.value == pytest.approx(1.0, abs=1e-6)
    assert r.error_estimate < 1e-6
    assert r.per_row.shape == (1,)
    assert r.horizon_s > 10 / a  # the tail bound needs several time constants
    assert r.step_s <= 1 / a


@pytest.mark.parametrize("wn,zeta", [(2.0, 0.1), (30.0, 0.05), (1.0, 0.5), (100.0, 0.7)])
def test_underdamped_oscillator_matches_closed_form(wn, zeta):
    r = l1_norm_ss(oscillator(wn, zeta))
    exact = oscillator_l1_exact(wn, zeta)
    assert r.value == pytest.approx(exact, abs=1e-6, rel=1e-7)
    # the error estimate is honest: it bounds the actual error
    assert abs(r.value - exact) <= max(r.error_estimate, 1e-9)


def test_oscillator_against_fine_quadrature():
    # an independent reference: adaptive quadrature of |g| between the known zero crossings
    wn, zeta = 5.0, 0.2
    G = oscillator(wn, zeta)
    wd = wn * np.sqrt(1 - zeta**2)

    def g(t):
        return float((G.C @ expm(G.A * t) @ G.B)[0, 0])

    ref = sum(abs(quad(g, k * np.pi / wd, (k + 1) * np.pi / wd, epsabs=1e-13)[0]) for k in range(80))
    assert l1_norm_ss(G).value == pytest.approx(ref, abs=1e-7)


def test_static_gain_is_the_max_row_sum():
    D = np.array([[1.0, -2.0, 0.5], [-3.0, 0.25, 0.0]])
    r = l1_norm(np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((2, 0)), D)
    assert r.value == pytest.approx(3.5)
    np.testing.assert_allclose(r.per_row, [3.5, 3.25])
    assert r.error_estimate == 0.0
    assert l1_norm_ss(StateSpace.static(D)).value == pytest.approx(3.5)


def test_feedthrough_adds_to_the_integral():
    # s / (s + a) = 1 - a / (s + a): |D| + int |g| = 1 + 1
    a = 7.0
    r = l1_norm(np.array([[-a]]), np.array([[1.0]]), np.array([[-a]]), np.array([[1.0]]))
    assert r.value == pytest.approx(2.0, abs=1e-6)
    assert r.impulse_value == pytest.approx(1.0, abs=1e-6)


def test_mimo_row_sum_rule():
    # diag(a/(s+a), oscillator) plus a cross term: each row is the sum of the |channel| norms
    lag = StateSpace(np.array([[-3.0]]), np.array([[3.0]]), np.array([[1.0]]), np.zeros((1, 1)))
    osc = oscillator(4.0, 0.15)
    G = ss_blockdiag(lag, osc)  # 2 x 2
    cross = StateSpace(np.array([[-2.0]]), np.array([[0.0, 1.0]]), np.array([[-5.0], [0.0]]), np.zeros((2, 2)))
    H = G + cross  # row 0: lag + (-5/(s+2)) from input 1; row 1: the oscillator
    r = l1_norm_ss(H)
    row0 = 1.0 + 2.5
    row1 = oscillator_l1_exact(4.0, 0.15)
    np.testing.assert_allclose(r.per_row, [row0, row1], atol=1e-6)
    assert r.value == pytest.approx(max(row0, row1), abs=1e-6)


def test_sign_changing_channel_is_not_the_norm_of_the_sum():
    # 2/(s+1) - 3/(s+2) has g(t) = 2 e^{-t} - 3 e^{-2t}, one sign change at t = ln 1.5
    G = StateSpace(np.diag([-1.0, -2.0]), np.array([[2.0], [-3.0]]), np.array([[1.0, 1.0]]), np.zeros((1, 1)))
    t0 = np.log(1.5)
    exact = -(2 * (1 - np.exp(-t0)) - 1.5 * (1 - np.exp(-2 * t0))) + (2 * np.exp(-t0) - 1.5 * np.exp(-2 * t0))
    assert l1_norm_ss(G).value == pytest.approx(exact, abs=1e-8)


def test_fast_and_slow_poles_together_are_accurate_and_fast():
    # 11529 rad/s (C^_w of Table I) in series with a 0.5 rad/s lag: the norm is 1 (both positive impulse
    # responses, unit DC gain)
    fast = StateSpace(np.array([[-11529.4]]), np.array([[11529.4]]), np.array([[1.0]]), np.zeros((1, 1)))
    slow = StateSpace(np.array([[-0.5]]), np.array([[0.5]]), np.array([[1.0]]), np.zeros((1, 1)))
    t = time.perf_counter()
    r = l1_norm_ss(slow @ fast)
    assert time.perf_counter() - t < 1.0
    assert r.value == pytest.approx(1.0, abs=1e-6)
    assert r.step_s < 1e-4 and r.horizon_s > 40


def test_convergence_under_grid_refinement():
    G = ss_blockdiag(oscillator(50.0, 0.02), oscillator(0.7, 0.3))
    exact = max(oscillator_l1_exact(50.0, 0.02), oscillator_l1_exact(0.7, 0.3))
    errs = []
    for ppr in (2.0, 4.0, 8.0, 16.0):
        r = l1_norm(G.A, G.B, G.C, G.D, tol=1e-15, points_per_radian=ppr)
        errs.append(abs(r.value - exact))
        assert r.n_points > 0
    assert errs[-1] < 1e-8
    assert errs[-1] < errs[0]
    assert all(b <= a * 1.01 + 1e-12 for a, b in zip(errs, errs[1:]))


def test_unstable_system_is_rejected():
    with pytest.raises(ValueError, match="Hurwitz"):
        l1_norm(np.array([[0.1]]), np.array([[1.0]]), np.array([[1.0]]))


@settings(max_examples=25, deadline=None)
@given(
    a=st.floats(0.05, 500.0),
    k=st.floats(-10.0, 10.0).filter(lambda x: abs(x) > 1e-3),
    d=st.floats(-3.0, 3.0),
)
def test_first_order_with_gain_and_feedthrough(a, k, d):
    # k a/(s+a) + d: norm |k| + |d| (the impulse response keeps its sign)
    r = l1_norm(np.array([[-a]]), np.array([[a]]), np.array([[k]]), np.array([[d]]))
    assert r.value == pytest.approx(abs(k) + abs(d), rel=1e-7, abs=1e-6)


# ------------------------------------------------------------------------------------------------------
# algebra, frequency response, bandwidth, and the existing helpers
# ------------------------------------------------------------------------------------------------------


def test_series_parallel_and_times_s_match_frequency_response():
    rng = np.random.default_rng(1)
    G1 = StateSpace(-np.diag([1.0, 3.0]) + 0.1 * rng.standard_normal((2, 2)), rng.standard_normal((2, 2)),
                    rng.standard_normal((2, 2)), np.zeros((2, 2)))
    G2 = StateSpace(np.array([[-5.0]]), rng.standard_normal((1, 2)), rng.standard_normal((2, 1)),
                    rng.standard_normal((2, 2)))
    w = np.array([0.0, 0.3, 2.0, 17.0])
    F1, F2 = G1.freqresp(w), G2.freqresp(w)
    np.testing.assert_allclose((G1 @ G2).freqresp(w), F1 @ F2, atol=1e-12)
    np.testing.assert_allclose((G1 - G2).freqresp(w), F1 - F2, atol=1e-12)
    np.testing.assert_allclose(G1.times_s().freqresp(w), (1j * w)[:, None, None] * F1, atol=1e-12)
    K = rng.standard_normal((3, 2))
    np.testing.assert_allclose(G1.scaled_left(K).freqresp(w), K[None] @ F1, atol=1e-12)
    np.testing.assert_allclose(G1.dcgain(), F1[0].real, atol=1e-12)
    with pytest.raises(ValueError):
        G2.times_s()


def test_bandwidth_of_a_first_order_lag_and_of_a_third_order_filter():
    lag = StateSpace(np.array([[-16.0]]), np.array([[16.0]]), np.array([[1.0]]), np.zeros((1, 1)))
    assert bandwidth_3db(lag) == pytest.approx(16.0, rel=1e-8)
    # Table I's C^_v: kappa^ n / (s^3 + 96 s^2 + 3069 s + kappa^ n); -3 dB near 16 rad/s
    b = 18280 / 0.5625
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-b, -3069.0, -96.0]])
    C = StateSpace(A, np.array([[0.0], [0.0], [b]]), np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 1)))
    wb = bandwidth_3db(C)
    assert abs(C.freqresp(np.array([wb]))[0, 0, 0]) == pytest.approx(1 / np.sqrt(2), rel=1e-8)
    assert 15.5 < wb < 16.5
    assert bandwidth_3db(C, (0, 0)) == pytest.approx(wb)


def test_zoh_and_phi_are_consistent():
    A = np.array([[-3.0, 1.0], [0.0, -60.0]])
    Ts = 0.02
    Ad, Bd = zoh(A, np.eye(2), Ts)
    np.testing.assert_allclose(Ad, expm(A * Ts), atol=1e-14)
    np.testing.assert_allclose(phi(A, Ts), np.linalg.solve(A, expm(A * Ts) - np.eye(2)), atol=1e-14)
    np.testing.assert_allclose(Bd, phi(A, Ts), atol=1e-15)
