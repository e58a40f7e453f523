"""L1 adaptive elements: the low-pass filters C^(s), the state predictor (58) and the piecewise-constant
adaptation law (61)-(64), all discretised exactly for a sampling period Ts.

The adaptive estimate is held constant over each period (61), so a zero-order-hold discretisation of the
filters and of the predictor is exact, not an approximation.
"""

from __future__ import annotations

import numpy as np

from .lti import zoh


def thrust_filter_companion(kappa_v_hat: float, num: float, den) -> tuple[np.ndarray, np.ndarray, float]:
    """One axis of C^_v (17): kappa^_v n / (s^3 + a2 s^2 + a1 s + a0 + kappa^_v n) with d_v = n / (s^3 + a2 s^2
    + a1 s + a0) of (15), den = (a2, a1, a0). Returns the companion form A (3, 3), B (3, 1) (state
    [y, y', y'']) and the DC gain."""
    a2, a1, a0 = (float(x) for x in den)
    b = float(kappa_v_hat) * float(num)
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-(a0 + b), -a1, -a2]])
    return A, np.array([[0.0], [0.0], [b]]), b / (a0 + b)


class ThrustFilter:
    """C^_v(s) = kappa^_v d_v(s) (1 + d_v(s) kappa^_v)^-1 of (17), one copy per NED axis.

    With d_v(s) = n / (s^3 + a2 s^2 + a1 s + a0) this is the 3rd-order low-pass
    kappa^_v n / (s^3 + a2 s^2 + a1 s + a0 + kappa^_v n). Its state is [y, y', y''] per axis with
    y = C^_v sigma^ (companion form), so T_d = -y / kappa^_v (16), T_d' = -y' / kappa^_v (24) and
    T_d'' = -y'' / kappa^_v (the s^2 C^_v term of (30)) are read off the state.
    ``num_z``, ``den_z``: the down axis's own d_v (a diagonal C^_v), None: the same as N and E.

    Attributes: Ad (3, 3), Bd (3, 1): the exact ZOH discretisation of the N/E filter (Ad_z, bd_z: the down
    axis's); state (3, 3): rows y, y', y'', columns the axes N, E, D.
    """

    def __init__(self, kappa_v_hat: float, num: float, den: tuple[float, float, float], Ts: float,
                 num_z: float | None = None, den_z: tuple[float, float, float] | None = None):
        self.A, self.B, self.dc_gain = thrust_filter_companion(kappa_v_hat, num, den)
        self.Ad, self.Bd = zoh(self.A, self.B, Ts)
        self._bd = self.Bd[:, 0].copy()
        self._split = (num_z is not None and num_z != num) or (den_z is not None and tuple(den_z) != tuple(den))
        if self._split:
            self.A_z, B_z, dc_z = thrust_filter_companion(kappa_v_hat, num if num_z is None else num_z,
                                                          den if den_z is None else den_z)
            self.Ad_z, Bd_z = zoh(self.A_z, B_z, Ts)
            self.bd_z = Bd_z[:, 0].copy()
        else:
            self.A_z, self.Ad_z, self.bd_z, dc_z = self.A, self.Ad, self._bd, self.dc_gain
        self.dc_gains = np.array([self.dc_gain, self.dc_gain, dc_z])
        # the step on Python floats (a hot path: 3 x 3 numpy products cost more than the arithmetic):
        # per axis (N, E, D) the discrete matrix's rows and input column (N and E always share theirs)
        ad_h, ad_z = tuple(map(tuple, self.Ad.tolist())), tuple(map(tuple, self.Ad_z.tolist()))
        bd_h, bd_z = tuple(self._bd.tolist()), tuple(self.bd_z.tolist())
        self._axes = ((ad_h, bd_h), (ad_h, bd_h), (ad_z, bd_z))
        self._y = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]  # rows y, y', y''; columns N, E, D

    @property
    def state(self) -> np.ndarray:
        """(3, 3): rows y, y', y'', columns the axes N, E, D (a copy)."""
        return np.array(self._y)

    @state.setter
    def state(self, value) -> None:
        a = np.asarray(value, dtype=float)
        if a.shape != (3, 3):
            raise ValueError(f"filter state must be (3, 3), got {a.shape}")
        self._y = a.tolist()

    def outputs(self) -> tuple[list[float], list[float], list[float]]:
        """(y, y', y'') per axis, as lists of floats (not copies: do not modify)."""
        y = self._y
        return y[0], y[1], y[2]

    def set_steady(self, u: np.ndarray) -> None:
        """Put the filter at rest with constant input u (3,): y = DC gain * u, y' = y'' = 0."""
        self._y = [(self.dc_gains * np.asarray(u, dtype=float)).tolist(), [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]

    def step(self, u) -> None:
        """Advance one period with the input u (3,) held: x <- Ad x + Bd u per axis."""
        (x00, x01, x02), (x10, x11, x12), (x20, x21, x22) = self._y
        u0, u1, u2 = float(u[0]), float(u[1]), float(u[2])
        ((a00, a01, a02), (a10, a11, a12), (a20, a21, a22)), (b0, b1, b2) = self._axes[0]
        n0 = [a00 * x00 + a01 * x10 + a02 * x20 + b0 * u0, a00 * x01 + a01 * x11 + a02 * x21 + b0 * u1, 0.0]
        n1 = [a10 * x00 + a11 * x10 + a12 * x20 + b1 * u0, a10 * x01 + a11 * x11 + a12 * x21 + b1 * u1, 0.0]
        n2 = [a20 * x00 + a21 * x10 + a22 * x20 + b2 * u0, a20 * x01 + a21 * x11 + a22 * x21 + b2 * u1, 0.0]
        ((a00, a01, a02), (a10, a11, a12), (a20, a21, a22)), (b0, b1, b2) = self._axes[2]  # the down axis's
        n0[2] = a00 * x02 + a01 * x12 + a02 * x22 + b0 * u2
        n1[2] = a10 * x02 + a11 * x12 + a12 * x22 + b1 * u2
        n2[2] = a20 * x02 + a21 * x12 + a22 * x22 + b2 * u2
        self._y = [n0, n1, n2]

    def poles(self) -> np.ndarray:
        p = np.linalg.eigvals(self.A)
        return np.concatenate([p, np.linalg.eigvals(self.A_z)]) if self._split else p


class TorqueFilter:
    """C^_w(s) = kappa^_w d_w(s) (I + d_w(s) kappa^_w)^-1 of (36) with d_w(s) = d / s:
    q' = -d kappa^_w q + d kappa^_w u, output q = C^_w sigma^_w (3,)."""

    def __init__(self, kappa_omega_hat: np.ndarray, d: float, Ts: float):
        K = d * np.asarray(kappa_omega_hat, dtype=float)
        self.A = -K
        self.B = K
        self.Ad, self.Bd = zoh(self.A, self.B, Ts)
        self.state = np.zeros(3)

    def step(self, u: np.ndarray) -> None:
        self.state = self.Ad @ self.state + self.Bd @ u

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)


class PiecewiseConstantAdaptation:
    """State predictor (58) and adaptation law (61)-(64) for a diagonal A_e = B'AB.

    The predictor propagates z^' = A_e z^ + w with w held over a period, exactly:
    z^(i+1) = e^{A_e Ts} z^(i) + Phi(Ts) w(i), Phi(Ts) = A_e^-1 (e^{A_e Ts} - I) (63).
    The law sets sigma^(iTs) = -Phi^-1(Ts) e^{A_e Ts} z~(iTs) (62), (64) with z~ = z^ - z.

    a_e: (n,) diagonal of A_e (all negative). ``w`` passed to :meth:`propagate` must already contain
    sigma^ (the predictor's input is the model part plus sigma^).
    """

    def __init__(self, a_e: np.ndarray, Ts: float):
        a = np.asarray(a_e, dtype=float)
        if np.any(a >= 0):
            raise ValueError("A_e must be Hurwitz (negative diagonal)")
        self.a_e = a
        self.Ts = float(Ts)
        self.expA = np.exp(a * Ts)  # e^{A_e Ts}
        self.phi = (self.expA - 1.0) / a  # Phi(Ts) (63)
        self.gain = -self.expA / self.phi  # -Phi^-1 e^{A_e Ts} (62), (64)
        self.bias_correction = 1.0 / self.expA  # e^{-A_e Ts}: see docs/paper-readings.md
        self.z_hat = np.zeros(a.shape)

    def reset(self, z: np.ndarray) -> None:
        self.z_hat = np.array(z, dtype=float)

    def estimate(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(sigma^, z~) at this sample from the measured z (n,)."""
        z_tilde = self.z_hat - z
        return self.gain * z_tilde, z_tilde  # (62)-(64)

    def propagate(self, w: np.ndarray) -> None:
        """z^ <- e^{A_e Ts} z^ + Phi w: the predictor (58) over one period with w held."""
        self.z_hat = self.expA * self.z_hat + self.phi * w
