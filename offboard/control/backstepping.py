"""The L1 adaptive backstepping position laws of the paper.

Sign convention (docs/paper-readings.md): thrust vector T_vec = -T R e_z with the magnitude T > 0, so that (2)
reads v' = f(v) + g e_z + kappa_v T_vec + zeta_v and (13)-(43) hold as printed, with
T_vec' = M(R, T) [w_x, w_y, T']',  M = R N(T),  N = [[0, -T, 0], [T, 0, 0], [0, 0, -1]],  M^-1 = N^-1 R'.

Two laws:

* :class:`L1OffboardController` is what the daemon flies: (8), (13)-(16), (23)-(24), the predictor (58)
  on the z_v rows and the adaptation (61)-(64). Its outputs are the body rates [w_xd, w_yd] of (23), the
  commanded yaw rate w_zd of (31) and the thrust magnitude T integrated from the T' of (23); PX4's rate
  loop closes the rest.
* :class:`L1OnboardController` is the full law (30)-(40) with the sigma_w adaptation and torque output, for
  reproducing Section IV in simulation.

``adaptive=False`` in the gains gives the paper's nonadaptive baseline: the same law with sigma computed
from the nominal model and never adapted.
"""

from __future__ import annotations

import math

import numpy as np

from .l1 import PiecewiseConstantAdaptation, ThrustFilter, TorqueFilter
from .params import ControllerConfig
from .types import (
    E_Z,
    Diagnostics,
    RateThrustSetpoint,
    Reference,
    VehicleState,
    quat_to_rotmat,
    rotmat_rows,
    skew,
    tilt_cone_scale,
)


def n_matrix(T: float) -> np.ndarray:
    """N(T) with M(R, T) = R N(T) (see the module docstring)."""
    return np.array([[0.0, -T, 0.0], [T, 0.0, 0.0], [0.0, 0.0, -1.0]])


def n_inverse(T: float) -> np.ndarray:
    """N(T)^-1, so that M^-1 = N^-1 R' (Remark 1, re-derived for T_vec = -T R e_z). T must be > 0."""
    return np.array([[0.0, 1.0 / T, 0.0], [-1.0 / T, 0.0, 0.0], [0.0, 0.0, -1.0]])


def m_matrix(R: np.ndarray, T: float) -> np.ndarray:
    """M(R, T) of (4) in our sign convention: T_vec' = M [w_x, w_y, T']'."""
    return R @ n_matrix(T)


def m_inverse(R: np.ndarray, T: float) -> np.ndarray:
    return n_inverse(T) @ R.T


def _finite_or(x: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    return x if np.all(np.isfinite(x)) else fallback


class _BacksteppingBase:
    """Shared pieces: error coordinates (8)-(9), the thrust filter (15)-(17), the thrust integrator."""

    def __init__(self, config: ControllerConfig | None = None):
        self.config = config or ControllerConfig()
        c, g = self.config, self.config.gains
        self.Ts = c.Ts
        self.kv = c.nominal.kappa_v_hat
        # diag(a, a, a_z) as (3,) arrays: the down axis may have gains of its own (gains.vertical)
        self.Ax, self.Av, self.At = g.per_axis("A_x"), g.per_axis("A_v"), g.per_axis("A_t")
        self.T_min, self.T_max = c.nominal.thrust_min_n, c.nominal.thrust_max_n
        self.drag_hat = np.asarray(c.nominal.drag_accel_per_mps, dtype=float)
        self._drag = np.broadcast_to(self.drag_hat, (3,)).tolist()  # D^ per axis, floats
        self.g = c.nominal.gravity
        self.adaptive = g.adaptive
        self.compensate = g.bias_compensation
        self.feedforward = g.reference_feedforward
        self.max_rate = g.max_body_rate
        gz = g.for_axis("z")
        self.filter_v = ThrustFilter(self.kv, g.dv_num, g.dv_den, self.Ts, gz.dv_num, gz.dv_den)
        self.diagnostics = Diagnostics()
        self.T = c.nominal.hover_thrust_n
        self._initialised = False

    # -- error coordinates ---------------------------------------------------------------------------
    def _errors(self, s: VehicleState, r: Reference):
        z_x = s.position - r.position
        v_d = r.velocity + self.Ax * z_x  # (8)
        z_v = s.velocity - v_d
        vd_dot = r.acceleration + self.Ax * (s.velocity - r.velocity)  # v_d' below (12)
        return z_x, z_v, vd_dot

    def _sigma_v_nominal(self, s: VehicleState, z_x, z_v, vd_dot) -> np.ndarray:
        """sigma_v of the nominal model (kappa = kappa^, zeta = 0, f = f^): the nonadaptive baseline's
        estimate, and the initial estimate of the adaptive law. In predictor form (58)
        z_v' = A_v z_v - z_x + kappa^ T_vec + sigma, so sigma_nom = f^(v) + g e_z - v_d' - A_v z_v + z_x."""
        return -self.drag_hat * s.velocity + self.g * E_Z - vd_dot - self.Av * z_v + z_x

    def _known_sigma(self, r: Reference) -> tuple[tuple[float, float, float], ...] | None:
        """The part of sigma_v the reference alone gives, and its two derivatives, with
        gains.reference_feedforward (None without it):
        sigma_r = f^(v_r) - a_r = -D^ v_r - a_r (sigma contains f(v) - v_d' with v_d' = a_r + A_x (v - v_r)).
        Each part as 3 floats (N, E, D)."""
        if not self.feedforward:
            return None
        d0, d1, d2 = self._drag
        v0, v1, v2 = r.velocity.tolist()
        a0, a1, a2 = r.acceleration.tolist()
        j0, j1, j2 = r.jerk.tolist()
        s0, s1, s2 = r.snap.tolist()
        return ((-d0 * v0 - a0, -d1 * v1 - a1, -d2 * v2 - a2), (-d0 * a0 - j0, -d1 * a1 - j1, -d2 * a2 - j2),
                (-d0 * j0 - s0, -d1 * j1 - s1, -d2 * j2 - s2))

    @staticmethod
    def _filter_input(sigma_in, known):
        """What C^_v filters: sigma^ (15) (3,), less its known part ``known`` (:meth:`_known_sigma`) if any."""
        if known is None:
            return sigma_in
        k = known[0]
        return sigma_in[0] - k[0], sigma_in[1] - k[1], sigma_in[2] - k[2]

    def _filter_outputs(self, known):
        """T_d (16), T_d' (24), T_d''. With the known part ``known`` (:meth:`_known_sigma`) the filter holds
        C^_v (sigma^ - sigma_r) and sigma_r is added back unfiltered,
        T_d = -(C^_v (sigma^ - sigma_r) + sigma_r) / kappa^: a manoeuvre's acceleration and nominal drag
        reach the thrust without the filter's lag, and only the unknown rest is filtered. Each as 3 floats."""
        y = self.filter_v.outputs()
        kv = self.kv
        if known is not None:
            return tuple((-(yk[0] + kk[0]) / kv, -(yk[1] + kk[1]) / kv, -(yk[2] + kk[2]) / kv)
                         for yk, kk in zip(y, known))
        return tuple((-yk[0] / kv, -yk[1] / kv, -yk[2] / kv) for yk in y)

    def _set_filter_steady(self, sigma0: np.ndarray, r: Reference) -> np.ndarray:
        """The filter at rest with sigma0; returns the T_d it then gives (16)."""
        known = self._known_sigma(r)
        self.filter_v.set_steady(self._filter_input(sigma0, known))
        return np.array(self._filter_outputs(known)[0])

    def _integrate_thrust(self, T_dot: float) -> tuple[float, bool]:
        """T <- T + Ts T', clamped to [T_min, T_max] (Remark 1) without wind-up: at a limit the
        outward rate is dropped, so T leaves the limit as soon as the law asks for it."""
        T = self.T + self.Ts * T_dot
        sat = False
        if T >= self.T_max:
            T, sat = self.T_max, True
        elif T <= self.T_min:
            T, sat = self.T_min, True
        self.T = T
        return T, sat

    @staticmethod
    def _seed_predictor(z: np.ndarray, sigma0: np.ndarray, adapt: PiecewiseConstantAdaptation,
                        compensate: bool) -> np.ndarray:
        """Start the predictor in the steady state of a constant sigma0: z~ = -Phi sigma0 (if the filter
        is fed e^{-A_e Ts} sigma^) so that the first estimate is the one the law settles at, and a plant
        that matches the nominal model stays exactly in equilibrium. Returns that first sigma^."""
        z_tilde = -adapt.phi * sigma0 if compensate else -adapt.phi * sigma0 / adapt.expA
        adapt.reset(z + z_tilde)
        return adapt.gain * z_tilde

    def _clamp_rates(self, w: np.ndarray) -> np.ndarray:
        return np.clip(w, -self.max_rate, self.max_rate)

    def _bad_input(self, state: VehicleState, reference: Reference) -> bool:
        """Any input NaN or inf, or a zero quaternion."""
        r = reference
        return not (state.is_finite() and r.is_finite())

    def _hold(self) -> RateThrustSetpoint:
        """Output for an input that cannot be used (NaN, zero quaternion): level the rates, keep the last
        thrust, leave every internal state untouched. The caller's safety logic decides what to do next."""
        self.diagnostics.saturated = True
        torque = np.zeros(3) if isinstance(self, L1OnboardController) else None
        return RateThrustSetpoint(body_rates=np.zeros(3), thrust_n=self.T, torque_nm=torque)


class L1OffboardController(_BacksteppingBase):
    """The L1 offboard law: body rates + collective thrust for PX4's rate loop.

    Per update (period Ts = config.Ts):
      z_x, z_v from (8)-(9); T_vec = -T R e_z with the commanded magnitude T; T_d, T_d' from the filter
      (16), (24); z_t = T_vec - T_d; [w_xd, w_yd, T'] = M^-1 (T_d' + A_t z_t - kappa^ z_v) (23);
      T <- T + Ts T' (clamped); sigma^ from the predictor error (62)-(64); the filter and predictor (58)
      advance one period.

    ``gains.bias_compensation`` feeds e^{-A_v Ts} sigma^ into the thrust filter: the piecewise-constant
    law settles at sigma^ = e^{A_v Ts} sigma, which at MAVLink rates leaves the vehicle ~9.7 Ts metres
    low; the correction removes that offset. With it off the law is the paper's, literally.
    """

    name = "l1"

    def __init__(self, config: ControllerConfig | None = None):
        super().__init__(config)
        self.adapt = PiecewiseConstantAdaptation(self.Av.copy(), self.Ts)
        self.sigma_hat = np.zeros(3)
        # the gains as Python floats for update()
        a = self.adapt
        self._Ax, self._Av, self._At = self.Ax.tolist(), self.Av.tolist(), self.At.tolist()
        self._gain, self._bias = a.gain.tolist(), a.bias_correction.tolist()
        self._expA, self._phi = a.expA.tolist(), a.phi.tolist()
        mt = self.config.gains.max_tilt_deg
        self._tan_tilt = math.tan(math.radians(mt)) if mt is not None else None

    def reset(self, state: VehicleState, reference: Reference | None = None) -> None:
        """Start at rest in the nominal hover equilibrium at ``state`` (filters at steady state with the
        nominal sigma, thrust at the nominal hover thrust, predictor equal to the measurement)."""
        ref = reference or Reference.hold(state.position)
        z_x, z_v, vd_dot = self._errors(state, ref)
        sigma0 = self._sigma_v_nominal(state, z_x, z_v, vd_dot)
        sigma0 = _finite_or(sigma0, self.g * E_Z)
        T_d = self._set_filter_steady(sigma0, ref)
        R = quat_to_rotmat(state.attitude) if state.is_finite() else np.eye(3)
        # thrust magnitude whose vector best matches T_d along the current body z
        self.T = float(np.clip(-T_d @ R[:, 2], self.T_min, self.T_max))
        z_v = z_v if np.all(np.isfinite(z_v)) else np.zeros(3)
        self.sigma_hat = self._seed_predictor(z_v, sigma0, self.adapt, self.compensate)
        self._initialised = True

    def update(self, state: VehicleState, reference: Reference) -> RateThrustSetpoint:
        """One period of the law. On Python floats, written out per NED axis (the hot path of the daemon and of
        every simulation: numpy's per-call cost on 3-vectors was most of the time); the arithmetic is the
        matrix form's, term for term."""
        if self._bad_input(state, reference):
            return self._hold()
        if not self._initialised:
            self.reset(state, reference)
        r = reference
        p0, p1, p2 = state.position.tolist()
        v0, v1, v2 = state.velocity.tolist()
        rp0, rp1, rp2 = r.position.tolist()
        rv0, rv1, rv2 = r.velocity.tolist()
        (R00, R01, R02), (R10, R11, R12), (R20, R21, R22) = rotmat_rows(state.attitude)
        (ax0, ax1, ax2), (at0, at1, at2), kv = self._Ax, self._At, self.kv
        zx0, zx1, zx2 = p0 - rp0, p1 - rp1, p2 - rp2
        zv0, zv1, zv2 = v0 - (rv0 + ax0 * zx0), v1 - (rv1 + ax1 * zx1), v2 - (rv2 + ax2 * zx2)  # (8), (9)

        # adaptation at this sample (62)-(64), or the nominal model for the nonadaptive baseline
        zh0, zh1, zh2 = self.adapt.z_hat.tolist()
        if self.adaptive:
            g0, g1, g2 = self._gain
            zt0, zt1, zt2 = zh0 - zv0, zh1 - zv1, zh2 - zv2
            s0, s1, s2 = g0 * zt0, g1 * zt1, g2 * zt2
            if self.compensate:
                b0, b1, b2 = self._bias
                si0, si1, si2 = s0 * b0, s1 * b1, s2 * b2
            else:
                si0, si1, si2 = s0, s1, s2
        else:
            s0, s1, s2 = self._sigma_v_nominal(state, *self._errors(state, r)).tolist()
            zt0 = zt1 = zt2 = 0.0
            si0, si1, si2 = s0, s1, s2

        # T_d (16), T_d' (24) from the filter; with the reference feedforward its known part sigma_r is added
        known = self._known_sigma(r)
        (td0, td1, td2), (tdd0, tdd1, tdd2), _ = self._filter_outputs(known)
        if self._tan_tilt is not None:  # gains.max_tilt_deg: T_d (and T_d') scaled back into the cone
            f = tilt_cone_scale(td0, td1, max(-td2, 0.0), self._tan_tilt)
            td0, td1, tdd0, tdd1 = td0 * f, td1 * f, tdd0 * f, tdd1 * f
        f_in = self._filter_input((si0, si1, si2), known)
        T = self.T
        tv0, tv1, tv2 = -T * R02, -T * R12, -T * R22  # T_vec = -T R e_z
        xi0 = tdd0 + at0 * (tv0 - td0) - kv * zv0
        xi1 = tdd1 + at1 * (tv1 - td1) - kv * zv1
        xi2 = tdd2 + at2 * (tv2 - td2) - kv * zv2
        # (23): [w_xd, w_yd, T'] = N(T)^-1 R' xi
        u0 = R00 * xi0 + R10 * xi1 + R20 * xi2
        u1 = R01 * xi0 + R11 * xi1 + R21 * xi2
        u2 = R02 * xi0 + R12 * xi1 + R22 * xi2
        m = self.max_rate
        rates = np.array((min(max(u1 / T, -m), m), min(max(-u0 / T, -m), m), min(max(float(r.yaw_rate), -m), m)))
        T_cmd, sat = self._integrate_thrust(-u2)

        # advance the filter (15) and the predictor (58) over [iTs, (i+1)Ts)
        self.filter_v.step(f_in)
        (e0, e1, e2), (h0, h1, h2) = self._expA, self._phi  # z^ <- e^{A_e Ts} z^ + Phi w (58), (63)
        self.adapt.z_hat = np.array((e0 * zh0 + h0 * (-zx0 + kv * tv0 + s0), e1 * zh1 + h1 * (-zx1 + kv * tv1 + s1),
                                     e2 * zh2 + h2 * (-zx2 + kv * tv2 + s2)))
        sigma_hat = np.array((s0, s1, s2))
        self.sigma_hat = sigma_hat

        d = self.diagnostics
        d.sigma_hat, d.z_tilde, d.thrust_vector_d, d.position_error, d.saturated = (
            sigma_hat, np.array((zt0, zt1, zt2)), np.array((td0, td1, td2)), np.array((zx0, zx1, zx2)), sat)
        return RateThrustSetpoint(body_rates=rates, thrust_n=T_cmd)

    def shadow(self, state: VehicleState, applied_thrust_n: float) -> RateThrustSetpoint:
        """One period in shadow: another controller (PX4's own, in Position mode) flies the vehicle and
        ``applied_thrust_n`` is the collective thrust it applies (N).

        The law runs on a reference that follows the vehicle (its position and velocity: z_x = z_v = 0) with
        its thrust magnitude T held at the applied thrust, so that T_vec = -T R e_z is the thrust vector
        the vehicle actually gets. The predictor (58) and the adaptation (61)-(64) then estimate the sigma
        that this thrust vector balances, and C^_v brings T_d (16) to it: when the law takes over, with the
        reference starting at the vehicle's state, z_t = T_vec - T_d is near zero and the first setpoint
        continues PX4's thrust and attitude instead of stepping. Returns the setpoint the law would send
        now: its rates (23) and the applied thrust advanced by one period of T' (23).
        """
        ref = Reference(position=state.position, velocity=state.velocity)
        if self._bad_input(state, ref) or not math.isfinite(applied_thrust_n):
            return self._hold()
        if not self._initialised:
            self.reset(state, ref)
        self.T = min(max(float(applied_thrust_n), self.T_min), self.T_max)
        return self.update(state, ref)


class L1OnboardController(_BacksteppingBase):
    """The full law of the paper, (8)-(40) with (58)-(64), commanding torques and the thrust magnitude.

    The thrust magnitude is the controller's dynamic extension T'' = u_T (6), integrated here; the output
    is (tau, T). Predictor states z^_p = [z^_v, z^_r12, z^_wz] with A_e = B'AB = diag(A_v I3, A_r I2, a_wz).
    For (30) the law needs z_v'; it uses the measured acceleration when the state has one and the
    predictor's model otherwise.
    """

    name = "l1-onboard"

    def __init__(self, config: ControllerConfig | None = None):
        super().__init__(config)
        g = self.config.gains
        self.Ar, self.awz = g.A_r, g.a_wz
        self.J_hat = np.asarray(self.config.nominal.inertia, dtype=float)
        self.kw = self.config.nominal.kappa_omega_hat  # kappa^_w = J^-1
        self.kw_inv = np.diag(self.J_hat)
        self.filter_w = TorqueFilter(self.kw, g.d_omega, self.Ts)
        a_e = np.array([*self.Av, self.Ar, self.Ar, self.awz])
        self.adapt = PiecewiseConstantAdaptation(a_e, self.Ts)
        self.T_dot = 0.0
        self.sigma_hat = np.zeros(6)

    def _sigma_w_nominal(self, w: np.ndarray, tau_bar: np.ndarray) -> np.ndarray:
        # (33) with the nominal model: J^-1 (J w x w) - tau_bar
        Jw = self.J_hat * w
        return np.cross(Jw, w) / self.J_hat - tau_bar

    def _common(self, s: VehicleState, r: Reference, R: np.ndarray, known):
        z_x, z_v, vd_dot = self._errors(s, r)
        T_d, T_d_dot, T_d_ddot = (np.array(v) for v in self._filter_outputs(known))
        T_vec = -self.T * R[:, 2]
        z_t = T_vec - T_d
        xi = T_d_dot + self.At * z_t - self.kv * z_v
        Minv = n_inverse(self.T) @ R.T
        cmd = Minv @ xi  # (23): [w_xd, w_yd, T'_d]
        return z_x, z_v, vd_dot, T_d, T_d_dot, T_d_ddot, T_vec, z_t, xi, Minv, cmd

    def reset(self, state: VehicleState, reference: Reference | None = None) -> None:
        ref = reference or Reference.hold(state.position)
        z_x, z_v, vd_dot = self._errors(state, ref)
        sigma0 = _finite_or(self._sigma_v_nominal(state, z_x, z_v, vd_dot), self.g * E_Z)
        T_d = self._set_filter_steady(sigma0, ref)
        R = quat_to_rotmat(state.attitude) if state.is_finite() else np.eye(3)
        self.T = float(np.clip(-T_d @ R[:, 2], self.T_min, self.T_max))
        self.T_dot = 0.0
        self.filter_w.state = np.zeros(3)
        *_, cmd = self._common(state, ref, R, self._known_sigma(ref))
        z_r = np.array([state.body_rates[0] - cmd[0], state.body_rates[1] - cmd[1], self.T_dot - cmd[2]])
        z_wz = state.body_rates[2] - ref.yaw_rate
        z_p = np.concatenate([z_v, z_r[:2], [z_wz]])
        sigma0_p = np.concatenate([sigma0, np.zeros(3)])
        self.sigma_hat = self._seed_predictor(np.where(np.isfinite(z_p), z_p, 0.0), sigma0_p, self.adapt,
                                              self.compensate)
        self._initialised = True

    def update(self, state: VehicleState, reference: Reference) -> RateThrustSetpoint:
        if self._bad_input(state, reference):
            return self._hold()
        if not self._initialised:
            self.reset(state, reference)
        R = quat_to_rotmat(state.attitude)
        w = state.body_rates
        known = self._known_sigma(reference)
        z_x, z_v, vd_dot, T_d, T_d_dot, T_d_ddot, T_vec, z_t, xi, Minv, cmd = self._common(state, reference, R, known)
        z_r = np.array([w[0] - cmd[0], w[1] - cmd[1], self.T_dot - cmd[2]])
        z_wz = w[2] - reference.yaw_rate
        z_p = np.array([z_v[0], z_v[1], z_v[2], z_r[0], z_r[1], z_wz])

        # derivatives needed by (30): z_t' from (4), z_v' measured or from the predictor model
        M = R @ n_matrix(self.T)
        Tvec_dot = M @ np.array([w[0], w[1], self.T_dot])
        zt_dot = Tvec_dot - T_d_dot
        if state.acceleration is not None:
            zv_dot = state.acceleration - vd_dot
        else:
            zv_dot = self.Av * z_v - z_x + self.kv * T_vec + self.sigma_hat[:3]
        xi_dot = T_d_ddot + self.At * zt_dot - self.kv * zv_dot
        T_safe = self.T
        dNinv = np.array([[0.0, -self.T_dot / T_safe**2, 0.0], [self.T_dot / T_safe**2, 0.0, 0.0], [0, 0, 0]])
        dMinv = dNinv @ R.T - n_inverse(T_safe) @ skew(w) @ R.T  # d/dt (N^-1 R'), R' ' = -[w]x R'
        cmd_dot = dMinv @ xi + Minv @ xi_dot  # [w'_xyd, T''_d]
        Mtz = M.T @ z_t
        v30 = cmd_dot + self.Ar * z_r - Mtz  # (30): [tau_bar_xy, u_T]
        tau_bar = np.array([v30[0], v30[1], self.awz * z_wz])  # (31)
        u_T = v30[2]

        if self.adaptive:
            sigma_hat, z_tilde = self.adapt.estimate(z_p)
            sigma_in = sigma_hat * self.adapt.bias_correction if self.compensate else sigma_hat
        else:
            sigma_hat = np.concatenate(
                [self._sigma_v_nominal(state, z_x, z_v, vd_dot), self._sigma_w_nominal(w, tau_bar)]
            )
            z_tilde = np.zeros(6)
            sigma_in = sigma_hat

        tau = -self.kw_inv @ self.filter_w.state  # (35): tau = -kappa^_w^-1 C^_w sigma^_w
        # predictor inputs (58) with C^ sigma^ = -kappa^ u: z_v rows and the z_r12, z_wz rows of (39), (40)
        kw_tau = self.kw @ tau
        w_pred = np.array(
            [
                -z_x[0] + self.kv * T_vec[0],
                -z_x[1] + self.kv * T_vec[1],
                -z_x[2] + self.kv * T_vec[2],
                -Mtz[0] + kw_tau[0],
                -Mtz[1] + kw_tau[1],
                kw_tau[2],
            ]
        )
        self.filter_v.step(self._filter_input(sigma_in[:3], known))
        self.filter_w.step(sigma_in[3:])
        self.adapt.propagate(w_pred + sigma_hat)
        self.sigma_hat = sigma_hat

        # dynamic extension (6): T'' = u_T
        T_new = self.T + self.Ts * self.T_dot + 0.5 * self.Ts**2 * u_T
        self.T_dot += self.Ts * u_T
        sat = False
        if T_new >= self.T_max or T_new <= self.T_min:
            T_new = min(max(T_new, self.T_min), self.T_max)
            self.T_dot, sat = 0.0, True
        self.T = T_new

        d = self.diagnostics
        d.sigma_hat, d.z_tilde, d.thrust_vector_d, d.position_error, d.saturated = (
            sigma_hat[:3],
            z_tilde,
            T_d,
            z_x,
            sat,
        )
        rates = self._clamp_rates(np.array([cmd[0], cmd[1], reference.yaw_rate]))
        return RateThrustSetpoint(body_rates=rates, thrust_n=self.T, torque_nm=tau)
