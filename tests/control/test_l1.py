import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from offboard.control.l1 import PiecewiseConstantAdaptation, ThrustFilter, TorqueFilter
from offboard.control.lti import phi, zoh
from offboard.control.params import NominalModel


def test_zoh_matches_integration():
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    B = np.array([[0.0], [1.0]])
    Ad, Bd = zoh(A, B, 0.05)
    x0, u = np.array([0.3, -0.2]), 0.7
    sol = solve_ivp(lambda t, x: A @ x + B[:, 0] * u, (0, 0.05), x0, rtol=1e-12, atol=1e-12)
    assert np.allclose(Ad @ x0 + Bd[:, 0] * u, sol.y[:, -1], atol=1e-10)
    assert np.allclose(phi(np.diag([-3.0, -60.0]), 0.01), np.diag([(np.exp(-0.03) - 1) / -3, (np.exp(-0.6) - 1) / -60]))
    with pytest.raises(ValueError):
        zoh(A, B, 0.0)


def test_thrust_filter_dc_gain_and_poles():
    kv = NominalModel().kappa_v_hat
    f = ThrustFilter(kv, 18280.0, (96.0, 3069.0, 0.0), 0.004)
    assert f.dc_gain == pytest.approx(1.0)
    p = np.sort(np.abs(f.poles()))
    # C^_v's poles lie at 26-35 rad/s (docs/paper-readings.md)
    assert np.all(np.real(f.poles()) < 0) and 25.0 < p[0] and p[-1] < 36.0
    # step response: settles at the input; y' and y'' -> 0
    for _ in range(2000):
        f.step(np.array([1.0, -2.0, 12.6]))
    assert np.allclose(f.state[0], [1.0, -2.0, 12.6], atol=1e-9)
    assert np.allclose(f.state[1:], 0.0, atol=1e-9)


def test_thrust_filter_is_exact_zoh_of_the_continuous_filter():
    kv = NominalModel().kappa_v_hat
    Ts = 0.02
    f = ThrustFilter(kv, 18280.0, (96.0, 3069.0, 0.0), Ts)
    u = np.array([0.5, 0.0, 0.0])
    f.step(u)
    sol = solve_ivp(lambda t, x: f.A @ x + f.B[:, 0] * 0.5, (0, Ts), np.zeros(3), rtol=1e-12, atol=1e-14)
    assert np.allclose(f.state[:, 0], sol.y[:, -1], rtol=1e-8, atol=1e-12)
    # the state carries y, y', y'': y' is the derivative of y along the continuous solution
    sol2 = solve_ivp(lambda t, x: f.A @ x + f.B[:, 0], (0, 0.1), np.zeros(3), dense_output=True, rtol=1e-12)
    t = 0.05
    dy = (sol2.sol(t + 1e-6)[0] - sol2.sol(t - 1e-6)[0]) / 2e-6
    assert dy == pytest.approx(sol2.sol(t)[1], rel=1e-5)


def test_torque_filter_dc_gain():
    k = NominalModel().kappa_omega_hat
    f = TorqueFilter(k, 56.0, 1e-3)
    for _ in range(100):
        f.step(np.array([1.0, 2.0, 3.0]))
    assert np.allclose(f.state, [1.0, 2.0, 3.0])
    assert np.allclose(np.sort(-f.poles().real), np.sort(56.0 * np.diag(k)))


def test_predictor_matches_expm_reference():
    a = np.array([-3.0, -3.0, -3.0, -60.0, -60.0, -3.0])
    Ts = 0.004
    ad = PiecewiseConstantAdaptation(a, Ts)
    z0 = np.array([0.1, -0.2, 0.3, 0.05, -0.05, 0.01])
    w = np.array([1.0, 2.0, -1.0, 0.5, 0.1, -0.3])
    ad.reset(z0)
    ad.propagate(w)
    A = np.diag(a)
    Maug = np.zeros((7, 7))
    Maug[:6, :6] = A
    Maug[:6, 6] = w
    ref = (expm(Maug * Ts) @ np.concatenate([z0, [1.0]]))[:6]
    assert np.allclose(ad.z_hat, ref, atol=1e-13)
    assert np.allclose(ad.phi, np.diag(phi(A, Ts)))


@pytest.mark.parametrize("Ts", [1e-3, 4e-3, 2e-2])
def test_adaptation_steady_state(Ts):
    """Against z' = A_e z + sigma with constant sigma, the law settles at sigma^ = e^{A_e Ts} sigma
    (docs/paper-readings.md); e^{-A_e Ts} sigma^ removes that bias exactly."""
    a = np.array([-3.0, -3.0, -3.0])
    ad = PiecewiseConstantAdaptation(a, Ts)
    sigma = np.array([1.0, -0.5, 12.6])
    z = np.zeros(3)
    ad.reset(z)
    Ad, Bd = zoh(np.diag(a), np.eye(3), Ts)
    for _ in range(50):
        s_hat, z_tilde = ad.estimate(z)
        ad.propagate(s_hat)
        z = Ad @ z + Bd @ sigma
    s_hat, _ = ad.estimate(z)
    assert np.allclose(s_hat, np.exp(a * Ts) * sigma, rtol=1e-9)
    assert np.allclose(s_hat * ad.bias_correction, sigma, rtol=1e-9)
    # the bias the notes quote: about 3 Ts sigma
    assert np.allclose(sigma - s_hat, 3 * Ts * sigma, rtol=0.05)


def test_thrust_filter_with_a_down_axis_of_its_own():
    """A diagonal C^_v: N and E follow the first d_v, D the second; each column equals a filter built with
    that d_v alone, and the same d_v twice is the plain filter."""
    kv = NominalModel().kappa_v_hat
    slow, fast = (507.8, (24.0, 191.8, 0.0)), (18280.0, (96.0, 3069.0, 0.0))
    both = ThrustFilter(kv, *slow, 0.004, *fast)
    ref_h, ref_z = ThrustFilter(kv, *slow, 0.004), ThrustFilter(kv, *fast, 0.004)
    same = ThrustFilter(kv, *slow, 0.004, *slow)
    rng = np.random.default_rng(3)
    for _ in range(300):
        u = rng.normal(size=3)
        for f in (both, ref_h, ref_z, same):
            f.step(u)
    assert np.allclose(both.state[:, :2], ref_h.state[:, :2], atol=1e-12)
    assert np.allclose(both.state[:, 2], ref_z.state[:, 2], atol=1e-12)
    assert np.array_equal(same.state, ref_h.state) and len(same.poles()) == 3 and len(both.poles()) == 6
    both.set_steady(np.array([1.0, 2.0, 3.0]))
    assert np.allclose(both.state[0], [1.0, 2.0, 3.0])
