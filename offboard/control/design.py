"""L1 design report: the quantities of Section III that can be checked before flying.

Everything here is pure computation on plain arguments (ControllerConfig / NominalModel / L1Gains, the true
gains as arrays, a hover thrust, a period Ts, :class:`DesignInputs`): no files, sockets or clocks, and no
dependence on the mission or scenario modules (the edge, :mod:`offboard.design`, builds the inputs).

Contents:

* the error system (43): A (13x13) with M_H = N(T_hover) at R = I, B (13x6, with the z_r block row
  [0, B_r] the print misses), B_f (13x6), H(s) = (sI - A)^-1, A_e = B'AB;
* C(s) = diag(C_v(s), C_w(s)) (17), (18), (36), (37) built with the nominal gains kappa^ ("nominal", C^)
  or the true gains kappa ("true", C), and the systems whose L1 norms enter (51), (53), (56), (65), (67);
* condition (53) with its margin and the bounds rho_in, rho_ur, gamma_1, gamma_2, rho, rho_u;
* poles and -3 dB bandwidths of the filters;
* Phi(Ts) (63), e^{A_e Ts}, the adaptation bias of the piecewise-constant law and the hover sag it causes;
* the sampled-data stability of the offboard loop (the law of
  :class:`offboard.control.backstepping.L1OffboardController`, linearised around hover, with a command
  delay and a model of PX4's rate loop), and the range of stable A_t.

State order of z: [z_x(3), z_v(3), z_t(3), z_r(3), z_wz(1)]; sigma = [sigma_v(3), sigma_w(3)].
Sign convention (docs/paper-readings.md): T_vec = -T R e_z, M(R, T) = R N(T), N = [[0, -T, 0], [T, 0, 0], [0, 0, -1]].
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from scipy.linalg import expm

from .l1 import thrust_filter_companion
from .lti import L1NormResult, StateSpace, bandwidth_3db, l1_norm, phi, ss_blockdiag, zoh
from .params import ControllerConfig, L1Gains, NominalModel

RHO_IN_READINGS = ("paper", "l1", "exact")
NORM_NAMES = ("G", "HBf", "sH", "kinvC", "HBCHe", "kinvCHe")
NORM_LABELS = {
    "G": "||G||_L1 = ||H B (I - C)||  (53)",
    "HBf": "||H B_f||_L1  (53)",
    "sH": "||s H||_L1  (51)",
    "kinvC": "||kappa^-1 C||_L1  (56)",
    "HBCHe": "||H B C H_e^-1||_L1  (65)",
    "kinvCHe": "||kappa^-1 C H_e^-1||_L1  (67)",
}


# ------------------------------------------------------------------------------------------------------
# Inputs
# ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DesignInputs:
    """The L1 design constants of Sections III-B, C and G (defaults: Table I).

    rho_0: bound on ||z(0)||_inf (50). rho_r: the reference-system bound of Lemma 1 (54).
    L_rho_r: the Lipschitz-type constant (47) at rho_r. b: the bound on ||sigma(t, 0)|| (III-B.1).
    gamma0_bar: the bound on the prediction error (66), (71). beta: the slack of (65).
    gamma1_bar: the margin of (47), (57). All in the units of z (mixed SI) and dimensionless gains.
    """

    rho_0: float = 0.3
    rho_r: float = 16.4
    L_rho_r: float = 4.8
    b: float = 13.6
    gamma0_bar: float = 0.01
    beta: float = 1e-4
    gamma1_bar: float = 0.172

    @classmethod
    def from_any(cls, obj: Any) -> DesignInputs:
        """Build from a mapping or any object with the same attribute names (e.g. the mission's design
        section); missing entries take Table I's values."""
        if obj is None:
            return cls()
        if isinstance(obj, cls):
            return obj
        kw = {}
        for f in fields(cls):
            if isinstance(obj, Mapping):
                if f.name in obj:
                    kw[f.name] = float(obj[f.name])
            elif hasattr(obj, f.name):
                kw[f.name] = float(getattr(obj, f.name))
        return cls(**kw)


def n_matrix(T: float) -> np.ndarray:
    """N(T) of M(R, T) = R N(T) (3, 3); T in N."""
    return np.array([[0.0, -T, 0.0], [T, 0.0, 0.0], [0.0, 0.0, -1.0]])


def input_gain(kappa_v: float, kappa_omega: np.ndarray) -> np.ndarray:
    """kappa = diag(kappa_v I3, kappa_w) (6, 6): kappa_v in 1/kg, kappa_w (3, 3) in 1/(kg m^2)."""
    K = np.zeros((6, 6))
    K[:3, :3] = float(kappa_v) * np.eye(3)
    K[3:, 3:] = np.asarray(kappa_omega, dtype=float).reshape(3, 3)
    return K


# ------------------------------------------------------------------------------------------------------
# The error system (43)
# ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ErrorSystem:
    """The linear part of (43) at hover.

    A (13, 13), B (13, 6), B_f (13, 6), M_H (3, 3) = N(hover_thrust_n) (R = I), A_e = B'AB (6, 6) of (60);
    hover_thrust_n in N; kappa_v_hat in 1/kg (the kappa^_v of the z_v and z_t rows).
    """

    A: np.ndarray
    B: np.ndarray
    B_f: np.ndarray
    M_H: np.ndarray
    A_e: np.ndarray
    hover_thrust_n: float
    kappa_v_hat: float

    def H(self) -> StateSpace:
        """H(s) = (sI - A)^-1 (13 x 13)."""
        return StateSpace(self.A, np.eye(13), np.eye(13), np.zeros((13, 13)))

    def is_hurwitz(self) -> bool:
        return bool(np.max(np.linalg.eigvals(self.A).real) < 0)


def error_system(gains: L1Gains, kappa_v_hat: float, hover_thrust_n: float) -> ErrorSystem:
    """(43) with M_H = M(I, T_hover) = N(T_hover), B with the z_r row [0, B_r] (docs/paper-readings.md)."""
    I3, kv = np.eye(3), float(kappa_v_hat)
    M_H = n_matrix(float(hover_thrust_n))
    A = np.zeros((13, 13))
    A[0:3, 0:3] = np.diag(gains.per_axis("A_x"))  # (9); diag(a, a, a_z) with gains.vertical
    A[0:3, 3:6] = I3
    A[3:6, 0:3] = -I3  # (19)
    A[3:6, 3:6] = np.diag(gains.per_axis("A_v"))
    A[3:6, 6:9] = kv * I3
    A[6:9, 3:6] = -kv * I3  # (25)
    A[6:9, 6:9] = np.diag(gains.per_axis("A_t"))
    A[6:9, 9:12] = M_H
    A[9:12, 6:9] = -M_H.T  # (39)
    A[9:12, 9:12] = gains.A_r * I3
    A[12, 12] = gains.a_wz  # (40)
    B = np.zeros((13, 6))
    B[3:6, 0:3] = I3  # sigma_v - eta_v enters z_v (19)
    B[9:12, 3:6] = np.diag([1.0, 1.0, 0.0])  # B_r of (39): the row the print of (43) misses
    B[12, 3:6] = [0.0, 0.0, 1.0]  # b_phi' of (40)
    B_f = np.zeros((13, 6))
    B_f[6:12, :] = np.eye(6)  # f = [M_delta z_r, -M_delta' z_t] enters z_t, z_r
    A_e = B.T @ A @ B  # (60)
    return ErrorSystem(A, B, B_f, M_H, A_e, float(hover_thrust_n), kv)


# ------------------------------------------------------------------------------------------------------
# The low-pass filters C(s)
# ------------------------------------------------------------------------------------------------------


def thrust_filter(gains: L1Gains, kappa_v: float) -> StateSpace:
    """C_v(s) = kappa_v d_v (I + d_v kappa_v)^-1 (17)/(18) for a scalar kappa_v (1/kg): per axis the
    3rd-order kappa_v n / (s^3 + a2 s^2 + a1 s + a0 + kappa_v n) in companion form (the down axis with
    its own d_v when gains.vertical sets one); 9 states, 3 x 3."""

    def one(g: L1Gains) -> StateSpace:
        Ac, Bc, _ = thrust_filter_companion(kappa_v, g.dv_num, g.dv_den)
        return StateSpace(Ac, Bc, np.array([[1.0, 0.0, 0.0]]), np.zeros((1, 1)))

    h = one(gains.for_axis("x"))
    return ss_blockdiag(h, h, one(gains.for_axis("z")))


def torque_filter(gains: L1Gains, kappa_omega: np.ndarray) -> StateSpace:
    """C_w(s) = kappa_w d_w (I + d_w kappa_w)^-1 = (sI + d kappa_w)^-1 d kappa_w (36)/(37) with
    d_w = d/s and a (3, 3) kappa_w: q' = -d kappa_w q + d kappa_w u, y = q; 3 states, 3 x 3."""
    K = float(gains.d_omega) * np.asarray(kappa_omega, dtype=float).reshape(3, 3)
    return StateSpace(-K, K, np.eye(3), np.zeros((3, 3)))


def l1_filter(gains: L1Gains, kappa_v: float, kappa_omega: np.ndarray) -> StateSpace:
    """C(s) = diag(C_v(s), C_w(s)) (12 states, 6 x 6)."""
    return ss_blockdiag(thrust_filter(gains, kappa_v), torque_filter(gains, kappa_omega))


def filter_times_He_inv(C: StateSpace, A_e: np.ndarray) -> StateSpace:
    """C(s) H_e^-1(s) = C(s) (sI - A_e) for a strictly proper C = (A_c, B_c, C_c, 0).

    s C(s) = C_c B_c + C_c (sI - A_c)^-1 A_c B_c, so C(s)(sI - A_e) has the realisation
    (A_c, A_c B_c - B_c A_e, C_c, C_c B_c): proper, with the feed-through C_c B_c (nonzero for C_w).
    """
    if np.any(C.D != 0):
        raise ValueError("C(s) must be strictly proper")
    return StateSpace(C.A, C.A @ C.B - C.B @ A_e, C.C, C.C @ C.B)


def bound_systems(es: ErrorSystem, C: StateSpace, kappa: np.ndarray) -> dict[str, StateSpace]:
    """The six systems whose L1 norms enter the bounds, for the filter C and the input gain kappa (6, 6).

    G = H B (I - C) (53); H B_f (53); s H = A H + I realised as (A, I, A, I) (51); kappa^-1 C (56);
    H B C H_e^-1 (65); kappa^-1 C H_e^-1 (67).
    """
    HB = StateSpace(es.A, es.B, np.eye(13), np.zeros((13, 6)))
    I_minus_C = StateSpace.static(np.eye(6)) - C
    CHe = filter_times_He_inv(C, es.A_e)
    kinv = np.linalg.inv(kappa)
    return {
        "G": HB @ I_minus_C,
        "HBf": StateSpace(es.A, es.B_f, np.eye(13), np.zeros((13, 6))),
        "sH": StateSpace(es.A, np.eye(13), es.A, np.eye(13)),
        "kinvC": C.scaled_left(kinv),
        "HBCHe": HB @ CHe,
        "kinvCHe": CHe.scaled_left(kinv),
    }


@dataclass(frozen=True)
class NormSet:
    """The L1 norms of :func:`bound_systems` for one choice of C and kappa.

    gains_used: "nominal" (C^ and kappa^, what the controller implements and the paper's Table I figures
    use) or "true" (C and kappa from the true plant, as Lemma 1 defines them).
    kappa_v (1/kg), kappa_omega (3, 3): the gains C and kappa were built with.
    norms: name -> L1NormResult, names as in NORM_NAMES.
    """

    gains_used: str
    kappa_v: float
    kappa_omega: np.ndarray
    norms: dict[str, L1NormResult]

    def value(self, name: str) -> float:
        return self.norms[name].value


def compute_norms(
    es: ErrorSystem, gains: L1Gains, kappa_v: float, kappa_omega: np.ndarray, gains_used: str, tol: float = 1e-6
) -> NormSet:
    """All six L1 norms with C(s) built from (kappa_v, kappa_omega) and kappa = diag(kappa_v I, kappa_w)."""
    C = l1_filter(gains, kappa_v, kappa_omega)
    kappa = input_gain(kappa_v, kappa_omega)
    systems = bound_systems(es, C, kappa)
    norms = {k: l1_norm(s.A, s.B, s.C, s.D, tol=tol) for k, s in systems.items()}
    return NormSet(gains_used, float(kappa_v), np.asarray(kappa_omega, dtype=float), norms)


def sup_expm_inf_norm(A: np.ndarray, points_per_radian: float = 20.0, max_points: int = 400_000) -> float:
    """sup_t ||e^{At}||_inf over t in [0, 40 / |Re lambda_slowest|], sampled with the step
    1 / (points_per_radian |lambda_fastest|) by exact stepping (e^{Ah} once, then products).

    For ||z_0||_inf <= rho_0 this times rho_0 is the exact bound on ||z_in||_inf of (50)."""
    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    ev = np.linalg.eigvals(A)
    t_hi = 40.0 / np.min(-ev.real)
    h = 1.0 / (points_per_radian * np.max(np.abs(ev)))
    steps = min(max_points, int(np.ceil(t_hi / h)))
    h = t_hi / steps
    Phi = expm(A * h)
    K = 64
    pw = np.empty((K, n, n))
    pw[0] = Phi
    for j in range(1, K):
        pw[j] = Phi @ pw[j - 1]
    X = np.eye(n)
    best = 1.0  # t = 0
    done = 0
    while done < steps:
        k = min(K, steps - done)
        Y = pw[:k] @ X
        best = max(best, float(np.abs(Y).sum(axis=2).max()))
        X = Y[-1]
        done += k
    return best


# ------------------------------------------------------------------------------------------------------
# Condition (53) and the bounds
# ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Condition53:
    """Condition (53): ||G|| + ||H B_f|| < (rho_r - rho_in) / (L_rho_r rho_r + b).

    lhs, rhs, margin = rhs - lhs (holds iff margin > 0), for the rho_in reading ``rho_in_reading``;
    ``by_reading`` gives (rho_in, rhs, margin) for every reading:
      "paper": rho_in = ||sH - I||_L1 rho_0, the impulse-response part of sH (what reproduces Table I's
               rho_in = 0.45: an impulse() call drops the feed-through I);
      "l1":    rho_in = ||sH||_L1 rho_0, (51) literally (with the feed-through I);
      "exact": rho_in = sup_t ||e^{At}||_inf rho_0, the exact bound of z_in = e^{At} z_0 (50).
    """

    gains_used: str
    lhs: float
    rhs: float
    margin: float
    holds: bool
    rho_in: float
    rho_in_reading: str
    by_reading: dict[str, dict[str, float]]


def condition_53(ns: NormSet, inputs: DesignInputs, sup_expm: float, rho_in_reading: str = "paper") -> Condition53:
    """(53) with its margin for the norms ``ns``; ``sup_expm`` = sup_t ||e^{At}||_inf."""
    if rho_in_reading not in RHO_IN_READINGS:
        raise ValueError(f"rho_in_reading must be one of {RHO_IN_READINGS}, got {rho_in_reading!r}")
    sH = ns.norms["sH"]
    lhs = ns.value("G") + ns.value("HBf")  # (53) left-hand side
    den = inputs.L_rho_r * inputs.rho_r + inputs.b
    readings = {
        "paper": sH.impulse_value * inputs.rho_0,
        "l1": sH.value * inputs.rho_0,  # (51)
        "exact": sup_expm * inputs.rho_0,
    }
    by = {}
    for k, rho_in in readings.items():
        rhs = (inputs.rho_r - rho_in) / den  # (53) right-hand side
        by[k] = {"rho_in": rho_in, "rhs": rhs, "margin": rhs - lhs}
    sel = by[rho_in_reading]
    return Condition53(
        ns.gains_used, lhs, sel["rhs"], sel["margin"], bool(sel["margin"] > 0), sel["rho_in"], rho_in_reading, by
    )


@dataclass(frozen=True)
class Bounds:
    """The bounds of Lemma 1 and Theorem 1 for one NormSet.

    rho_in (51), rho_ur (56), gamma_1 (65), gamma_2 (67), rho = rho_r + gamma1_bar (57),
    rho_u = rho_ur + gamma_2 (70); gamma1_ok: gamma_1 <= gamma1_bar (required by (65));
    loop_gain = (||G|| + ||H B_f||) L_rho_r, which must be < 1 for (65) to make sense.
    """

    gains_used: str
    rho_in: float
    rho_ur: float
    gamma_1: float
    gamma_2: float
    rho: float
    rho_u: float
    gamma1_ok: bool
    loop_gain: float


def performance_bounds(ns: NormSet, inputs: DesignInputs, cond: Condition53) -> Bounds:
    den = inputs.L_rho_r * inputs.rho_r + inputs.b
    rho_ur = ns.value("kinvC") * den  # (56)
    loop_gain = (ns.value("G") + ns.value("HBf")) * inputs.L_rho_r
    if loop_gain < 1:
        gamma_1 = ns.value("HBCHe") / (1.0 - loop_gain) * inputs.gamma0_bar + inputs.beta  # (65)
    else:
        gamma_1 = float("inf")
    gamma_2 = ns.value("kinvC") * inputs.L_rho_r * gamma_1 + ns.value("kinvCHe") * inputs.gamma0_bar  # (67)
    return Bounds(
        ns.gains_used,
        cond.rho_in,
        rho_ur,
        gamma_1,
        gamma_2,
        inputs.rho_r + inputs.gamma1_bar,  # (57)
        rho_ur + gamma_2,  # rho_u below (67)
        bool(gamma_1 <= inputs.gamma1_bar),
        loop_gain,
    )


# ------------------------------------------------------------------------------------------------------
# Filters: poles and bandwidths
# ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FilterSummary:
    """Poles (rad/s), DC gain and -3 dB bandwidths (rad/s) of one filter.

    bandwidth_sigma_max: where sigma_max(C(jw)) first falls 3 dB below sigma_max(C(0));
    bandwidth_per_channel: (3,) where each diagonal channel |C_ii(jw)| first falls 3 dB below |C_ii(0)|.
    """

    name: str
    gains_used: str
    poles: np.ndarray
    dc_gain: np.ndarray
    bandwidth_sigma_max: float
    bandwidth_per_channel: np.ndarray


def filter_summary(name: str, C: StateSpace, gains_used: str) -> FilterSummary:
    p = C.shape[0]
    return FilterSummary(
        name,
        gains_used,
        C.poles(),
        C.dcgain(),
        bandwidth_3db(C),
        np.array([bandwidth_3db(C, (i, i)) for i in range(p)]),
    )


def unique_poles(poles: np.ndarray, rtol: float = 1e-6) -> np.ndarray:
    """The distinct poles (repeated per-axis copies removed)."""
    out: list[complex] = []
    for z in poles:
        if not any(abs(z - w) <= rtol * max(1.0, abs(w)) for w in out):
            out.append(complex(z))
    return np.array(out)


# ------------------------------------------------------------------------------------------------------
# Sampling: Phi(Ts), e^{A_e Ts}, the adaptation bias and the hover sag
# ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SamplingSummary:
    """The piecewise-constant adaptation (61)-(64) at the period Ts (s).

    Phi (6, 6) = A_e^-1 (e^{A_e Ts} - I) (63); expAe (6, 6) = e^{A_e Ts}; gain (6, 6) = -Phi^-1 e^{A_e Ts}
    of (62), (64). In steady state the law settles at sigma^ = e^{A_e Ts} sigma, so the estimate is short by
    bias_factor (6,) = 1 - e^{a_e Ts} (elementwise on the diagonal); bias_factor_v ~ -A_v Ts.
    """

    Ts: float
    Phi: np.ndarray
    expAe: np.ndarray
    gain: np.ndarray
    bias_factor: np.ndarray
    bias_factor_v: float
    bias_factor_v_first_order: float


def sampling_summary(A_e: np.ndarray, A_v: float, Ts: float) -> SamplingSummary:
    E = expm(A_e * Ts)
    P = phi(A_e, Ts)  # (63)
    gain = -np.linalg.solve(P, E)  # (62), (64)
    return SamplingSummary(
        Ts, P, E, gain, 1.0 - np.diag(E), float(1.0 - np.exp(A_v * Ts)), float(-A_v * Ts)
    )


@dataclass(frozen=True)
class HoverSag:
    """The static hover error of the paper-literal law at the period Ts (m, positive = below, NED).

    With kappa^_v T_vec moved out, the lumped uncertainty at hover is sigma_vz = g kappa^_v / kappa_v
    (m/s^2). The law settles at sigma^ = E sigma, E = e^{A_v Ts}, and the steady state of (9), (19), (25)
    (z_t = kappa^_v z_v / A_t from (25), z_v = -A_x z_x from (9), sigma depending on z through (14)) gives

        z_x = (1 - E) sigma_vz / (E (1 + A_x A_v) + kappa^_v^2 A_x / A_t)            (exact, linear)
            ~ (-A_v Ts) sigma_vz / (1 + A_x A_v + kappa^_v^2 A_x / A_t)             (first order in Ts)

    coefficient_m_per_s: the first-order figure divided by Ts (docs/paper-readings.md quote "9.7 Ts" metres).
    residual_mps2: (1 - E) sigma_vz, the under-compensated part (m/s^2).
    compensated: the controller feeds e^{-A_v Ts} sigma^ to the filter (gains.bias_compensation), which
    removes the sag: expected_m is then 0, otherwise static_error_m.
    """

    Ts: float
    sigma_vz: float
    residual_mps2: float
    static_error_m: float
    first_order_m: float
    coefficient_m_per_s: float
    notes_estimate_m: float
    compensated: bool
    expected_m: float


def hover_sag(gains: L1Gains, kappa_v_hat: float, kappa_v: float, gravity: float, Ts: float) -> HoverSag:
    E = float(np.exp(gains.A_v * Ts))
    sigma = gravity * kappa_v_hat / kappa_v
    zt_term = kappa_v_hat**2 * gains.A_x / gains.A_t  # kappa^ z_t in (19) with z_t from (25), z_v = -A_x z_x
    exact = (1.0 - E) * sigma / (E * (1.0 + gains.A_x * gains.A_v) + zt_term)
    first = -gains.A_v * Ts * sigma / (1.0 + gains.A_x * gains.A_v + zt_term)
    comp = bool(gains.bias_compensation and gains.adaptive)
    return HoverSag(
        Ts, sigma, (1.0 - E) * sigma, exact, first, first / Ts, 9.7 * Ts, comp, 0.0 if comp else exact
    )


# ------------------------------------------------------------------------------------------------------
# Sampled-data stability of the offboard loop
# ------------------------------------------------------------------------------------------------------

RATE_LOOP_KINDS = ("first_order", "pid", "fopdt")


@dataclass(frozen=True)
class RateLoopModel:
    """The autopilot's body-rate loop under the offboard setpoints, per axis (roll, pitch, yaw).

    kind "first_order": w' = (w_sp - w) / tau_s.
    kind "pid": the discrete loop of plant_emulator.actuators.RatePID at ``hz``: alpha = P e + I sum(e) h
    - D dw_f + FF w_sp with e = w_sp - w, dw_f the backward difference of w low-passed at d_cutoff_hz,
    torque held over 1/hz, optionally through a first-order lag torque_tau_s; w' = accel_gain alpha
    (accel_gain = diag(J^-1 E J_ctrl), 1 when the loop knows the inertia and E = I). Units: P 1/s,
    I 1/s^2, D s.
    kind "fopdt": first order plus dead time, w = K e^{-L s} / (tau s + 1) w_sp per axis, with
    fopdt_tau_s, fopdt_delay_s, fopdt_gain = (roll, pitch, yaw); fitted from a recording of rate steps
    (offboard.control.ratefit). Its dead time L is counted from the telemetry sample the command was
    computed from, so it already holds the MAVLink transport: the loop analysis then adds no
    command delay of its own (:attr:`default_delay_steps` = 0).

    thrust_tau_s (s, None: the plant's motor_tau_s) and thrust_delay_s (s) describe the thrust path: a
    dead time, then a first-order lag (any kind). source: where the numbers come from (for the report).
    """

    kind: str = "first_order"
    tau_s: float = 0.025
    p: tuple[float, float, float] = (40.0, 40.0, 20.0)
    i: tuple[float, float, float] = (20.0, 20.0, 10.0)
    d: tuple[float, float, float] = (0.2, 0.2, 0.0)
    ff: tuple[float, float, float] = (0.0, 0.0, 0.0)
    hz: float = 1000.0
    d_cutoff_hz: float = 30.0
    accel_gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    torque_tau_s: float = 0.0
    fopdt_tau_s: tuple[float, float, float] = (0.025, 0.025, 0.025)
    fopdt_delay_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fopdt_gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    thrust_tau_s: float | None = None
    thrust_delay_s: float = 0.0
    source: str = ""

    def __post_init__(self) -> None:
        if self.kind not in RATE_LOOP_KINDS:
            raise ValueError(f"RateLoopModel.kind must be one of {RATE_LOOP_KINDS}, got {self.kind!r}")
        if self.kind == "first_order" and not self.tau_s > 0:
            raise ValueError("tau_s must be positive")
        if self.kind == "pid" and not self.hz > 0:
            raise ValueError("hz must be positive")
        if self.kind == "fopdt":
            for name in ("fopdt_tau_s", "fopdt_delay_s", "fopdt_gain"):
                v = getattr(self, name)
                if len(v) != 3 or not all(np.isfinite(x) for x in v):
                    raise ValueError(f"{name} must be 3 finite numbers (roll, pitch, yaw), got {v}")
            if min(self.fopdt_tau_s) <= 0 or min(self.fopdt_delay_s) < 0 or min(self.fopdt_gain) <= 0:
                raise ValueError("fopdt_tau_s and fopdt_gain must be positive, fopdt_delay_s >= 0")
        if self.thrust_tau_s is not None and self.thrust_tau_s < 0:
            raise ValueError("thrust_tau_s must be >= 0")
        if self.thrust_delay_s < 0:
            raise ValueError("thrust_delay_s must be >= 0")

    @classmethod
    def fopdt(
        cls,
        tau_s: tuple[float, float, float],
        delay_s: tuple[float, float, float],
        gain: tuple[float, float, float] = (1.0, 1.0, 1.0),
        *,
        thrust_tau_s: float | None = None,
        thrust_delay_s: float = 0.0,
        source: str = "",
    ) -> RateLoopModel:
        """A first-order-plus-dead-time model (per axis roll, pitch, yaw; s)."""
        f3 = lambda v: tuple(float(x) for x in v)  # noqa: E731
        return cls(kind="fopdt", fopdt_tau_s=f3(tau_s), fopdt_delay_s=f3(delay_s), fopdt_gain=f3(gain),
                   thrust_tau_s=thrust_tau_s, thrust_delay_s=float(thrust_delay_s), source=source)

    @property
    def default_delay_steps(self) -> int:
        """Command delay (control periods) the loop analysis adds by default: 1 (the one-sample MAVLink
        delay) except for "fopdt", whose fitted dead time already contains it."""
        return 0 if self.kind == "fopdt" else 1

    def describe(self) -> str:
        src = f" ({self.source})" if self.source else ""
        if self.kind == "first_order":
            return f"first-order rate loop, tau = {self.tau_s:g} s{src}"
        if self.kind == "fopdt":
            ms = lambda v: "/".join(f"{1e3 * x:.1f}" for x in v)  # noqa: E731
            th = "" if self.thrust_tau_s is None else f", thrust lag {1e3 * self.thrust_tau_s:.0f} ms"
            thd = f", thrust dead time {1e3 * self.thrust_delay_s:.1f} ms" if self.thrust_delay_s else ""
            return (f"FOPDT rate loop, tau = {ms(self.fopdt_tau_s)} ms, dead time = {ms(self.fopdt_delay_s)} ms "
                    f"(roll/pitch/yaw){th}{thd}{src}")
        return (
            f"PID rate loop at {self.hz:g} Hz, P={tuple(self.p)}, I={tuple(self.i)}, D={tuple(self.d)}, "
            f"D cutoff {self.d_cutoff_hz:g} Hz, accel gain {tuple(round(x, 3) for x in self.accel_gain)}"
            + (f", torque lag {self.torque_tau_s:g} s" if self.torque_tau_s else "") + src
        )


@dataclass(frozen=True)
class HoverPlant:
    """The true vehicle linearised at hover (R = I).

    kappa_v: thrust gain (1/kg); hover_thrust_n: g / kappa_v (N); drag_per_s: (3,) linear drag as an
    acceleration per m/s; motor_tau_s: first-order thrust lag (s, 0 = none); source: a label.
    Linearised: v_x' = -d v_x - kappa_v T_h theta, v_y' = -d v_y + kappa_v T_h phi,
    v_z' = -d v_z - kappa_v (T - T_h); theta' = w_y, phi' = w_x.
    """

    kappa_v: float
    hover_thrust_n: float
    drag_per_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    motor_tau_s: float = 0.0
    source: str = "nominal"

    @staticmethod
    def nominal(model: NominalModel, motor_tau_s: float = 0.0) -> HoverPlant:
        """The controller's own model as the plant (used when no scenario is given)."""
        return HoverPlant(
            model.kappa_v_hat, model.hover_thrust_n, tuple(float(x) for x in model.drag_accel_per_mps),
            float(motor_tau_s), "nominal model",
        )


AXES = ("x", "y", "z")


@dataclass(frozen=True)
class AxisLoop:
    """The linearised discrete closed loop of one axis: X(k + steps) = M X(k).

    state_names: names of the entries of X; M (n, n); eigenvalues (n,) complex of M; spectral_radius:
    per control period, max |eig M|^(1/steps); stable: spectral_radius < 1; steps: control periods M
    covers (position_every: the position is refreshed once per ``steps`` periods).
    """

    axis: str
    state_names: tuple[str, ...]
    M: np.ndarray
    eigenvalues: np.ndarray
    spectral_radius: float
    stable: bool
    steps: int = 1


def zoh_delayed(A: np.ndarray, B: np.ndarray, Ts: float, delay_s: float) -> tuple[np.ndarray, np.ndarray, int]:
    """Exact discretisation of x' = A x + B u(t - L) with u held over control periods [k Ts, (k+1) Ts).

    A (n, n), B (n, 1), L = delay_s >= 0. With L = d Ts + delta (0 <= delta < Ts) the input over a period
    is u(k-d-1) for its first delta seconds and u(k-d) for the rest, so
        x(k+1) = e^{A Ts} x(k) + e^{A (Ts - delta)} Gamma(delta) u(k-d-1) + Gamma(Ts - delta) u(k-d),
    Gamma(h) = int_0^h e^{A s} ds B. The state is augmented with the delay line [u(k-1), ..., u(k-D)],
    D = d + (delta > 0). Returns (F, G, D): X = [x, u(k-1), ..., u(k-D)], X(k+1) = F X(k) + G u(k).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(-1, 1)
    n = A.shape[0]
    if not (delay_s >= 0 and np.isfinite(delay_s)):
        raise ValueError(f"delay must be finite and >= 0, got {delay_s}")
    d = int(np.floor(delay_s / Ts + 1e-9))
    delta = delay_s - d * Ts
    if delta < 1e-9 * Ts:
        delta = 0.0
    Phi = expm(A * Ts)
    Ga = zoh(A, B, Ts - delta)[1]
    Gb = expm(A * (Ts - delta)) @ zoh(A, B, delta)[1] if delta > 0 else np.zeros((n, 1))
    D = d + (1 if delta > 0 else 0)
    N = n + D
    F = np.zeros((N, N))
    G = np.zeros((N, 1))
    F[:n, :n] = Phi
    if d == 0:
        G[:n] += Ga
    else:
        F[:n, n + d - 1 : n + d] += Ga
    if delta > 0:
        F[:n, n + d : n + d + 1] += Gb
    if D:
        G[n, 0] = 1.0  # u(k-1) <- u(k)
        for j in range(1, D):
            F[n + j, n + j - 1] = 1.0  # u(k-j-1) <- u(k-j)
    return F, G, D


def hover_plant_discrete(
    plant: HoverPlant, rate_loop: RateLoopModel, axis: str, Ts: float, extra_delay_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray, list[str], int, int, int | None]:
    """Discrete plant over one control period with the command held: x(k+1) = F x(k) + G u(k).

    u is the body-rate setpoint (rad/s) of the axis' attitude angle (x: pitch, y: roll) or the thrust
    deviation (N, z). Returns F, G (n, 1), state names and the indices of position, velocity, angle.
    extra_delay_s: an additional dead time at the input (s; "first_order", "fopdt" and the thrust path
    only), used for the delay margin.
    """
    i_ax = {"x": 0, "y": 1, "z": 2}[axis]
    d = float(plant.drag_per_s[i_ax])
    g_eff = plant.kappa_v * plant.hover_thrust_n
    if axis == "z":
        tm = plant.motor_tau_s if rate_loop.thrust_tau_s is None else rate_loop.thrust_tau_s
        if tm > 0:
            Ac = np.array([[0.0, 1.0, 0.0], [0.0, -d, -plant.kappa_v], [0.0, 0.0, -1.0 / tm]])
            Bc = np.array([[0.0], [0.0], [1.0 / tm]])
            names = ["z", "v_z", "T_actual"]
        else:
            Ac = np.array([[0.0, 1.0], [0.0, -d]])
            Bc = np.array([[0.0], [-plant.kappa_v]])
            names = ["z", "v_z"]
        F, G, D = zoh_delayed(Ac, Bc, Ts, rate_loop.thrust_delay_s + extra_delay_s)
        return F, G, names + [f"T_sp[k-{j}]" for j in range(1, D + 1)], 0, 1, None
    s = -1.0 if axis == "x" else 1.0  # v_x' = -kappa_v T theta, v_y' = +kappa_v T phi
    ang, rate = ("theta", "w_y") if axis == "x" else ("phi", "w_x")
    r_idx = 1 if axis == "x" else 0  # pitch / roll channel of the rate loop
    base = [axis, f"v_{axis}", ang, rate]
    if rate_loop.kind in ("first_order", "fopdt"):
        if rate_loop.kind == "first_order":
            tau, K, L = rate_loop.tau_s, 1.0, 0.0
        else:
            tau, K, L = rate_loop.fopdt_tau_s[r_idx], rate_loop.fopdt_gain[r_idx], rate_loop.fopdt_delay_s[r_idx]
        Ac = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, -d, s * g_eff, 0.0], [0.0, 0.0, 0.0, 1.0], [0, 0, 0, -1 / tau]])
        Bc = np.array([[0.0], [0.0], [0.0], [K / tau]])
        F, G, D = zoh_delayed(Ac, Bc, Ts, L + extra_delay_s)
        return F, G, base + [f"rate_sp[k-{j}]" for j in range(1, D + 1)], 0, 1, 2
    if extra_delay_s:
        raise ValueError("extra_delay_s is not supported with the 'pid' rate loop")
    # discrete PID at rate_loop.hz: N inner steps per control period
    N = max(1, int(round(Ts * rate_loop.hz)))
    h = Ts / N
    P, Ig, D = rate_loop.p[r_idx], rate_loop.i[r_idx], rate_loop.d[r_idx]
    FF, kg = rate_loop.ff[r_idx], rate_loop.accel_gain[r_idx]
    fc = rate_loop.d_cutoff_hz
    a = 1.0 if fc <= 0 else 1.0 - np.exp(-2.0 * np.pi * fc * h)
    lag = rate_loop.torque_tau_s > 0
    a_t = 1.0 - np.exp(-h / rate_loop.torque_tau_s) if lag else 1.0
    names = base + ["pid_integral", "pid_dw_filtered", "pid_w_prev"] + (["torque_lagged"] if lag else [])
    n = len(names)
    Ac = np.array([[0.0, 1.0, 0.0, 0.0], [0.0, -d, s * g_eff, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
    Bc = np.array([[0.0], [0.0], [0.0], [kg]])
    Fi, Gi = zoh(Ac, Bc, h)
    X = np.eye(n)
    e, e_u = -X[3], 1.0  # e = w_sp - w (rows over the state, and the coefficient of u)
    integ, integ_u = X[4] + Ig * h * e, Ig * h * e_u  # integrator updated first (RatePID.update)
    dw = (1.0 - a) * X[5] + a * (X[3] - X[6]) / h  # dw += a ((w - w_prev)/h - dw)
    alpha, alpha_u = P * e + integ - D * dw, P * e_u + integ_u + FF
    if lag:
        tq, tq_u = X[7] + a_t * (alpha - X[7]), a_t * alpha_u
    else:
        tq, tq_u = alpha, alpha_u
    S = np.zeros((n, n))
    Su = np.zeros(n)
    S[:4] = Fi @ X[:4] + np.outer(Gi[:, 0], tq)
    Su[:4] = Gi[:, 0] * tq_u
    S[4], Su[4] = integ, integ_u
    S[5] = dw
    S[6] = X[3]  # w_prev <- w
    if lag:
        S[7], Su[7] = tq, tq_u
    F, G = np.eye(n), np.zeros(n)
    for _ in range(N):
        F, G = S @ F, S @ G + Su
    return F, G.reshape(n, 1), names, 0, 1, 2


def _filter_zoh(config: ControllerConfig) -> tuple[np.ndarray, np.ndarray]:
    """C^_v (17) in companion form, ZOH over Ts (exact: sigma^ is held over the period (61))."""
    g = config.gains
    Af, Bf, _ = thrust_filter_companion(config.nominal.kappa_v_hat, g.dv_num, g.dv_den)
    return zoh(Af, Bf, config.Ts)


def _one_step(
    config: ControllerConfig,
    plant: HoverPlant,
    disc: tuple[np.ndarray, np.ndarray, list[str], int, int, int | None],
    axis: str,
    delay_steps: int,
    At: float,
    loop_gain: float,
    hold: bool,
    use_held: bool,
    filt: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[list[str], np.ndarray]:
    """One control period of the linearised loop (see :func:`offboard_loop`): (state names, M).

    hold: the state carries the last position/velocity sample (held_pos, held_vel); use_held: this period
    the law sees the held sample (no new position), otherwise a fresh one (stored into the hold)."""
    g = config.gains
    Ts = config.Ts
    kv = config.nominal.kappa_v_hat
    Ax, Av = g.A_x, g.A_v
    T0 = plant.hover_thrust_n
    F, G, pnames, ip, iv, ia = disc
    npl = F.shape[0]

    names = list(pnames) + ["filter_y", "filter_y'", "filter_y''"]
    iy = npl
    iz = None
    if g.adaptive:
        iz = len(names)
        names.append("z_hat_v")
    iT = None
    if axis == "z":
        iT = len(names)
        names.append("T_ctrl")
    ih = None
    if hold:
        ih = len(names)
        names += ["held_pos", "held_vel"]
    iq = len(names)
    names += [f"cmd[k-{j}]" for j in range(delay_steps, 0, -1)]
    n = len(names)
    X = np.eye(n)

    Fd, Gd = filt if filt is not None else _filter_zoh(config)
    E = float(np.exp(Av * Ts))
    Ph = (E - 1.0) / Av  # (63), scalar per axis
    gain = -E / Ph  # (62), (64)

    pos, vel = (X[ih], X[ih + 1]) if use_held else (X[ip], X[iv])
    z_x = pos
    z_v = vel - Ax * pos  # (8)-(9)
    if g.adaptive:
        sigma = gain * (X[iz] - z_v)
        sigma_in = sigma / E if g.bias_compensation else sigma
    else:
        d_hat = float(config.nominal.drag_accel_per_mps[AXES.index(axis)])
        sigma = -d_hat * vel - Ax * vel - Av * z_v + z_x  # nominal sigma (linear part)
        sigma_in = sigma
    T_d, T_d_dot = -X[iy] / kv, -X[iy + 1] / kv  # (16), (24)
    if axis == "z":
        T_vec = -X[iT]
    else:
        s = -1.0 if axis == "x" else 1.0
        T_vec = s * T0 * X[ia]
    z_t = T_vec - T_d
    xi = T_d_dot + At * z_t - kv * z_v  # (23)
    M = np.zeros((n, n))
    if axis == "z":
        T_new = X[iT] + Ts * (-xi)  # N^-1 row 3: T' = -xi_z; T <- T + Ts T'
        M[iT] = T_new
        cmd = T_new
    else:
        cmd = (-xi if axis == "x" else xi) / T0  # w_yd = -xi_x / T, w_xd = xi_y / T
    M[iy : iy + 3] = Fd @ X[iy : iy + 3] + np.outer(Gd[:, 0], sigma_in)
    if g.adaptive:
        M[iz] = E * X[iz] + Ph * (-z_x + kv * T_vec + sigma)  # (58)
    if hold:
        M[ih], M[ih + 1] = pos, vel  # a fresh sample is stored, a held one kept
    if delay_steps == 0:
        u = cmd
    else:
        u = X[iq]
        for j in range(delay_steps - 1):
            M[iq + j] = X[iq + j + 1]
        M[iq + delay_steps - 1] = cmd
    M[:npl] = F @ X[:npl] + np.outer(G[:, 0], loop_gain * u)
    return names, M


class _AxisModel:
    """The pieces of one axis' loop with the plant discretised once; M is affine in A_t (and in the loop
    gain) for each of the (fresh, held) periods, which the scans use."""

    def __init__(self, config: ControllerConfig, plant: HoverPlant, rate_loop: RateLoopModel, axis: str,
                 delay_steps: int, position_every: int, extra_delay_s: float = 0.0):
        if axis not in AXES:
            raise ValueError(f"axis must be one of {AXES}")
        if delay_steps < 0:
            raise ValueError("delay_steps must be >= 0")
        if position_every < 1:
            raise ValueError("position_every must be >= 1")
        # the axis' own gains (the down axis may have a vertical block); a vertical A_t stays fixed: the A_t
        # of the scans and margins is the horizontal axes' (the one that closes through the rate loop)
        v = config.gains.vertical
        self.At_fixed = v.A_t if axis == "z" and v is not None and v.A_t is not None else None
        config = replace(config, gains=config.gains.for_axis(axis))
        self.config, self.plant, self.axis = config, plant, axis
        self.delay_steps, self.N = int(delay_steps), int(position_every)
        self.disc = hover_plant_discrete(plant, rate_loop, axis, config.Ts, extra_delay_s)
        self.filt = _filter_zoh(config)

    def periods(self, At: float, k: float = 1.0) -> tuple[list[str], list[np.ndarray]]:
        """(names, [M_fresh] or [M_fresh, M_held]) at A_t = At (the down axis' own when it has one), loop
        gain k."""
        if self.At_fixed is not None:
            At = self.At_fixed
        hold = self.N > 1
        args = (self.config, self.plant, self.disc, self.axis, self.delay_steps, At, k, hold)
        names, Mf = _one_step(*args, False, self.filt)
        if not hold:
            return names, [Mf]
        _, Mh = _one_step(*args, True, self.filt)
        return names, [Mf, Mh]

    def monodromy(self, Ms: list[np.ndarray]) -> np.ndarray:
        M = Ms[0]
        for _ in range(self.N - 1):
            M = Ms[-1] @ M
        return M

    def rho(self, Ms: list[np.ndarray]) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(self.monodromy(Ms))))) ** (1.0 / self.N)

    def affine_in_A_t(self, k: float = 1.0) -> list[tuple[np.ndarray, np.ndarray]]:
        _, P0 = self.periods(0.0, k)
        _, P1 = self.periods(1.0, k)
        return [(a, b - a) for a, b in zip(P0, P1)]

    def affine_in_gain(self, At: float) -> list[tuple[np.ndarray, np.ndarray]]:
        _, P0 = self.periods(At, 0.0)
        _, P1 = self.periods(At, 1.0)
        return [(a, b - a) for a, b in zip(P0, P1)]

    def rho_affine(self, parts: list[tuple[np.ndarray, np.ndarray]], x: float) -> float:
        return self.rho([a + x * b for a, b in parts])


def offboard_loop(
    config: ControllerConfig,
    plant: HoverPlant,
    rate_loop: RateLoopModel,
    axis: str,
    delay_steps: int = 1,
    A_t: float | None = None,
    *,
    loop_gain: float = 1.0,
    position_every: int = 1,
) -> AxisLoop:
    """The linearised discrete closed loop of :class:`L1OffboardController` for one axis around hover.

    One control step (period Ts = config.Ts), in the controller's order:
      z_x = x, z_v = v - A_x x (8)-(9); z~ = z^ - z_v, sigma^ = -Phi^-1 e^{A_v Ts} z~ (62)-(64)
      (adaptive=False: the nominal sigma of the baseline); sigma_in = e^{-A_v Ts} sigma^ when
      bias_compensation; T_d = -y / kappa^, T_d' = -y' / kappa^ from the filter state (16), (24);
      T_vec = -T_h theta (x), +T_h phi (y), -T (z); z_t = T_vec - T_d;
      xi = T_d' + A_t z_t - kappa^ z_v, [w_xd, w_yd, T'] = N(T_h)^-1 xi (23) at R = I;
      z: T <- T + Ts T' (the command is the new T); filter y <- Ad y + Bd sigma_in (ZOH of C^_v);
      predictor z^ <- e^{A_v Ts} z^ + Phi (-z_x + kappa^ T_vec + sigma^) (58);
      the command enters the plant ``delay_steps`` periods later and is held over a period, times
      ``loop_gain`` (1: the loop as designed; the gain margin scans it).
    position_every = N > 1: the position and velocity (LOCAL_POSITION_NED) are refreshed only every N-th
    period and held in between while the attitude is fresh every period; M is then the N-period map.
    Horizontal axes: x uses pitch (theta, w_y), y roll (phi, w_x). Constant disturbances shift the
    equilibrium only and drop out. Saturations (rate clamp, thrust limits) are not modelled.
    """
    am = _AxisModel(config, plant, rate_loop, axis, delay_steps, position_every)
    At = config.gains.A_t if A_t is None else float(A_t)
    names, Ms = am.periods(At, loop_gain)
    M = am.monodromy(Ms)
    ev = np.linalg.eigvals(M)
    rho = float(np.max(np.abs(ev))) ** (1.0 / am.N)
    return AxisLoop(axis, tuple(names), M, ev, rho, bool(rho < 1.0), am.N)


@dataclass(frozen=True)
class LoopStability:
    """Sampled-data stability of the offboard loop at rate_hz with delay_steps and the rate-loop model.

    axes: x, y, z -> AxisLoop at the configured A_t; spectral_radius: the largest; stable: all < 1.
    A_t_stable_intervals: [(A_t_lo, A_t_hi)] (1/s, negative) where all axes are stable, searched over
    |A_t| in [A_t_search[0], A_t_search[1]]; A_t_most_negative_stable: the most negative stable A_t found
    (None if none); A_t_current_interval: the interval holding the configured A_t (None if unstable).
    gain_margin: axis -> (k_lo, k_hi), the factors on the command entering the plant (rate set point,
    thrust) between which the loop stays stable (None: none found within [1/GAIN_SEARCH, GAIN_SEARCH]);
    gain_margin_db: axis -> 20 log10 k_hi. delay_margin_s: axis -> the extra input dead time (s) that
    makes it unstable (None: not computed for a "pid" rate loop, or stable up to DELAY_SEARCH_S).
    position_every: position refreshed every N control periods.
    """

    rate_hz: float
    delay_steps: int
    rate_loop: str
    plant: str
    A_t: float
    axes: dict[str, AxisLoop]
    spectral_radius: float
    stable: bool
    worst_axis: str
    A_t_stable_intervals: list[tuple[float, float]]
    A_t_most_negative_stable: float | None
    A_t_current_interval: tuple[float, float] | None
    A_t_search: tuple[float, float]
    gain_margin: dict[str, tuple[float | None, float | None]] = field(default_factory=dict)
    gain_margin_db: dict[str, float | None] = field(default_factory=dict)
    delay_margin_s: dict[str, float | None] = field(default_factory=dict)
    position_every: int = 1
    A_t_axes: dict[str, float] = field(default_factory=dict)  # the A_t each axis flies (z: gains.vertical's)


GAIN_SEARCH = 100.0
DELAY_SEARCH_S = 0.25


def _boundary(rho, lo: float, hi: float, geometric: bool = True, tol: float = 1e-6) -> float:
    """Bisect the stability boundary between lo (stable) and hi (unstable) of the function rho(x), to the
    relative (geometric) or absolute tolerance tol."""
    for _ in range(60):
        mid = float(np.sqrt(lo * hi)) if geometric else 0.5 * (lo + hi)
        if rho(mid) < 1.0:
            lo = mid
        else:
            hi = mid
        if (geometric and abs(np.log(hi / lo)) < tol) or (not geometric and abs(hi - lo) < tol):
            break
    return float(np.sqrt(lo * hi)) if geometric else 0.5 * (lo + hi)


def _gain_margin(am: _AxisModel, At: float) -> tuple[float | None, float | None]:
    parts = am.affine_in_gain(At)
    rho = lambda k: am.rho_affine(parts, k)  # noqa: E731
    if rho(1.0) >= 1.0:
        return None, None
    out: list[float | None] = []
    for end in (1.0 / GAIN_SEARCH, GAIN_SEARCH):
        grid = np.geomspace(1.0, end, 41)[1:]
        prev, found = 1.0, None
        for k in grid:
            if rho(float(k)) >= 1.0:
                found = _boundary(rho, prev, float(k))
                break
            prev = float(k)
        out.append(found)
    return out[0], out[1]


def _delay_margin(config: ControllerConfig, plant: HoverPlant, rate_loop: RateLoopModel, axis: str,
                  delay_steps: int, position_every: int) -> float | None:
    if rate_loop.kind == "pid" and axis != "z":
        return None

    def rho(extra: float) -> float:
        am = _AxisModel(config, plant, rate_loop, axis, delay_steps, position_every, extra)
        return am.rho(am.periods(config.gains.A_t)[1])

    if rho(0.0) >= 1.0:
        return 0.0
    step = 0.02  # coarse scan (the loop's margins are tens of ms), then bisection to 0.1 ms
    prev = 0.0
    x = step
    while x <= DELAY_SEARCH_S + 1e-12:
        if rho(x) >= 1.0:
            return _boundary(rho, prev, x, geometric=False, tol=1e-4)
        prev, x = x, x + step
    return None


def stable_A_t_intervals(
    config: ControllerConfig,
    plant: HoverPlant,
    rate_loop: RateLoopModel,
    delay_steps: int = 1,
    search: tuple[float, float] = (0.1, 1000.0),
    n_grid: int = 160,
    position_every: int = 1,
) -> list[tuple[float, float]]:
    """Intervals of A_t (negative, 1/s) over which every axis of :func:`offboard_loop` is stable.

    The closed-loop matrix of a period is affine in A_t (M = M0 + A_t M1), so it is built twice per axis
    and period; the spectral radius is scanned on a log grid of |A_t| and each boundary refined by
    bisection (1e-6 relative). Returns [(most negative, least negative), ...] sorted from the least
    negative.
    """
    models = [_AxisModel(config, plant, rate_loop, a, delay_steps, position_every) for a in AXES]
    parts = [am.affine_in_A_t() for am in models]

    def rho_all(At: float) -> float:
        return max(am.rho_affine(p, At) for am, p in zip(models, parts))

    mags = np.geomspace(search[0], search[1], n_grid)
    ok = np.array([rho_all(-m) < 1.0 for m in mags])

    def refine(lo: float, hi: float, ok_lo: bool) -> float:
        for _ in range(60):
            mid = np.sqrt(lo * hi)
            if (rho_all(-mid) < 1.0) == ok_lo:
                lo = mid
            else:
                hi = mid
            if hi / lo - 1 < 1e-6:
                break
        return float(np.sqrt(lo * hi))

    intervals: list[tuple[float, float]] = []
    start = mags[0] if ok[0] else None
    for k in range(1, n_grid):
        if ok[k] and not ok[k - 1]:
            start = refine(mags[k - 1], mags[k], False)
        elif not ok[k] and ok[k - 1]:
            end = refine(mags[k - 1], mags[k], True)
            intervals.append((-end, -float(start)))
            start = None
    if start is not None:
        intervals.append((-float(mags[-1]), -float(start)))
    return intervals


def loop_stability(
    config: ControllerConfig,
    plant: HoverPlant,
    rate_loop: RateLoopModel,
    delay_steps: int | None = None,
    search: tuple[float, float] = (0.1, 1000.0),
    position_every: int = 1,
    margins: bool = True,
) -> LoopStability:
    """Eigenvalues of every axis at the configured A_t, the stable A_t intervals and (margins=True) the
    gain and delay margins per axis. delay_steps None: the rate loop's default (1, or 0 for "fopdt").
    With ``gains.vertical`` the z axis flies its own gains; A_t (and its intervals and margins) is then the
    horizontal axes', and z keeps the block's own A_t throughout when it sets one."""
    if delay_steps is None:
        delay_steps = rate_loop.default_delay_steps
    axes = {a: offboard_loop(config, plant, rate_loop, a, delay_steps, position_every=position_every) for a in AXES}
    worst = max(axes, key=lambda a: axes[a].spectral_radius)
    rho = axes[worst].spectral_radius
    intervals = stable_A_t_intervals(config, plant, rate_loop, delay_steps, search, position_every=position_every)
    At = config.gains.A_t
    current = next((iv for iv in intervals if iv[0] <= At <= iv[1]), None) if rho < 1 else None
    gm: dict[str, tuple[float | None, float | None]] = {}
    gm_db: dict[str, float | None] = {}
    dm: dict[str, float | None] = {}
    if margins:
        for a in AXES:
            am = _AxisModel(config, plant, rate_loop, a, delay_steps, position_every)
            gm[a] = _gain_margin(am, At)
            hi = gm[a][1]
            gm_db[a] = float(20 * np.log10(hi)) if hi is not None else None
            dm[a] = _delay_margin(config, plant, rate_loop, a, delay_steps, position_every)
    return LoopStability(
        rate_hz=config.rate_hz,
        delay_steps=delay_steps,
        rate_loop=rate_loop.describe(),
        plant=plant.source,
        A_t=At,
        axes=axes,
        spectral_radius=rho,
        stable=bool(rho < 1.0),
        worst_axis=worst,
        A_t_stable_intervals=intervals,
        A_t_most_negative_stable=min((iv[0] for iv in intervals), default=None),
        A_t_current_interval=current,
        A_t_search=search,
        gain_margin=gm,
        gain_margin_db=gm_db,
        delay_margin_s=dm,
        position_every=position_every,
        A_t_axes={a: config.gains.for_axis(a).A_t for a in AXES},
    )


# ------------------------------------------------------------------------------------------------------
# Everything together
# ------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DesignAnalysis:
    """All figures of the design report. ``norms``, ``condition``, ``bounds`` are keyed by gains_used
    ("nominal": C^ with kappa^; "true": C with the true kappa, present only when true gains are given).

    hover_thrust_n / hover_thrust_source: the T of M_H (the true hover thrust g / kappa_v when known,
    else the nominal g m^). filters: "C_v_hat", "C_w_hat" and, with true gains, "C_v", "C_w".
    """

    config: ControllerConfig
    inputs: DesignInputs
    error_system: ErrorSystem
    hover_thrust_source: str
    A_eigenvalues: np.ndarray
    A_hurwitz: bool
    sup_expm_inf: float
    norms: dict[str, NormSet]
    condition: dict[str, Condition53]
    bounds: dict[str, Bounds]
    filters: dict[str, FilterSummary]
    sampling: SamplingSummary
    sag: HoverSag
    loop: LoopStability | None
    notes: list[str] = field(default_factory=list)


def analyse(
    config: ControllerConfig,
    inputs: DesignInputs | None = None,
    *,
    kappa_v_true: float | None = None,
    kappa_omega_true: np.ndarray | None = None,
    hover_thrust_n: float | None = None,
    plant: HoverPlant | None = None,
    rate_loop: RateLoopModel | None = None,
    delay_steps: int | None = None,
    loop: bool = True,
    rho_in_reading: str = "paper",
    tol: float = 1e-6,
    position_every: int = 1,
    margins: bool = True,
) -> DesignAnalysis:
    """Compute the whole design report for ``config`` (its nominal model, gains and rate_hz).

    kappa_v_true (1/kg), kappa_omega_true (3, 3): the true gains; when both are given the "true" set
    (C and kappa of Lemma 1) is added. hover_thrust_n (N): the T of M_H, default g / kappa_v_true if
    known, else the nominal hover thrust. plant / rate_loop: the sampled-data model (default: the
    nominal model with a first-order 0.025 s rate loop). delay_steps: the command delay in periods (None:
    the rate loop's default, 1, or 0 for a fitted "fopdt" loop whose dead time holds the transport).
    position_every: the position refreshed every N periods. margins: compute the gain and delay margins.
    loop=False skips the sampled-data analysis.
    """
    inputs = inputs or DesignInputs()
    nom, gains = config.nominal, config.gains
    kvh, kwh = nom.kappa_v_hat, nom.kappa_omega_hat
    notes: list[str] = []
    if hover_thrust_n is None:
        if kappa_v_true is not None:
            hover_thrust_n, source = nom.gravity / kappa_v_true, "true hover thrust g / kappa_v"
        else:
            hover_thrust_n, source = nom.hover_thrust_n, "nominal hover thrust g m^ (no scenario)"
    else:
        source = "given"
    es = error_system(gains, kvh, hover_thrust_n)
    ev = np.linalg.eigvals(es.A)
    hurwitz = bool(np.max(ev.real) < 0)
    norms: dict[str, NormSet] = {}
    cond: dict[str, Condition53] = {}
    bnds: dict[str, Bounds] = {}
    filters: dict[str, FilterSummary] = {}
    sup = float("nan")
    sets = [("nominal", kvh, kwh)]
    if kappa_v_true is not None and kappa_omega_true is not None:
        sets.append(("true", float(kappa_v_true), np.asarray(kappa_omega_true, dtype=float).reshape(3, 3)))
    for label, kv_, kw_ in sets:
        hat = label == "nominal"
        filters["C_v_hat" if hat else "C_v"] = filter_summary("C_v_hat" if hat else "C_v", thrust_filter(gains, kv_),
                                                              label)
        filters["C_w_hat" if hat else "C_w"] = filter_summary("C_w_hat" if hat else "C_w", torque_filter(gains, kw_),
                                                              label)
    if hurwitz:
        sup = sup_expm_inf_norm(es.A)
        for label, kv_, kw_ in sets:
            ns = compute_norms(es, gains, kv_, kw_, label, tol)
            norms[label] = ns
            cond[label] = condition_53(ns, inputs, sup, rho_in_reading)
            bnds[label] = performance_bounds(ns, inputs, cond[label])
    else:
        notes.append("A is not Hurwitz: the L1 norms and bounds are undefined")
    gz = gains.for_axis("z")  # the sag is vertical: the down axis' gains
    samp = sampling_summary(es.A_e, gz.A_v, config.Ts)
    sag = hover_sag(gz, kvh, kappa_v_true if kappa_v_true is not None else kvh, nom.gravity, config.Ts)
    ls = None
    if loop:
        plant = plant or HoverPlant.nominal(nom)
        rate_loop = rate_loop or RateLoopModel()
        ratio = config.Ts * rate_loop.hz
        if rate_loop.kind == "pid" and abs(ratio - round(ratio)) > 1e-6:
            notes.append(
                f"the {rate_loop.hz:g} Hz rate loop does not divide the {config.rate_hz:g} Hz period: the loop model "
                f"runs {max(1, round(ratio))} PID steps of Ts/{max(1, round(ratio))} per period (approximation)"
            )
        ls = loop_stability(config, plant, rate_loop, delay_steps, position_every=position_every, margins=margins)
    return DesignAnalysis(
        config, inputs, es, source, ev, hurwitz, sup, norms, cond, bnds, filters, samp, sag, ls, notes
    )


# ------------------------------------------------------------------------------------------------------
# JSON-ready conversion
# ------------------------------------------------------------------------------------------------------


def _num(x: Any) -> Any:
    """float/int/bool/None, or None for non-finite floats (JSON has no inf/nan)."""
    if x is None or isinstance(x, bool | str):
        return x
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, complex | np.complexfloating):
        return [_num(float(np.real(x))), _num(float(np.imag(x)))]
    xf = float(x)
    return xf if np.isfinite(xf) else None


def to_jsonable(x: Any) -> Any:
    """Recursively convert arrays, complex numbers, tuples and dataclasses into JSON-serialisable data."""
    if isinstance(x, np.ndarray):
        return [to_jsonable(v) for v in x.tolist()] if x.ndim else _num(x.item())
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [to_jsonable(v) for v in x]
    if hasattr(x, "__dataclass_fields__"):
        return {f.name: to_jsonable(getattr(x, f.name)) for f in fields(x)}
    return _num(x)


def _norm_dict(r: L1NormResult) -> dict[str, Any]:
    return {
        "value": r.value,
        "error_estimate": r.error_estimate,
        "impulse_part": r.impulse_value,
        "feedthrough_in_max_row": r.value - float(r.impulse_per_row[int(np.argmax(r.per_row))]),
        "per_row": r.per_row,
        "horizon_s": r.horizon_s,
        "step_s": r.step_s,
        "n_points": r.n_points,
    }


def analysis_to_dict(a: DesignAnalysis) -> dict[str, Any]:
    """Every figure of ``a`` as JSON-serialisable data; each figure names the C it used."""
    g, nom = a.config.gains, a.config.nominal
    out: dict[str, Any] = {
        "rate_hz": a.config.rate_hz,
        "Ts_s": a.config.Ts,
        "gains": {f.name: getattr(g, f.name) for f in fields(g)},
        "nominal": {
            "mass_kg": nom.mass_kg,
            "inertia": nom.inertia,
            "kappa_v_hat": nom.kappa_v_hat,
            "kappa_omega_hat": nom.kappa_omega_hat,
            "hover_thrust_n": nom.hover_thrust_n,
        },
        "design_inputs": a.inputs,
        "error_system": {
            "M_H_thrust_n": a.error_system.hover_thrust_n,
            "M_H_source": a.hover_thrust_source,
            "M_H": a.error_system.M_H,
            "A": a.error_system.A,
            "B": a.error_system.B,
            "B_f": a.error_system.B_f,
            "A_e_diag": np.diag(a.error_system.A_e),
            "A_eigenvalues": np.asarray(a.A_eigenvalues, dtype=complex),
            "A_hurwitz": a.A_hurwitz,
            "sup_t_norm_expAt_inf": a.sup_expm_inf,
        },
        "norms": {},
        "condition_53": {},
        "bounds": {},
        "filters": {},
        "sampling": a.sampling,
        "hover_sag": a.sag,
        "loop": None,
        "notes": list(a.notes),
    }
    for label, ns in a.norms.items():
        out["norms"][label] = {
            "C_used": "C^ (nominal kappa^)" if label == "nominal" else "C (true kappa)",
            "kappa_v": ns.kappa_v,
            "kappa_omega": ns.kappa_omega,
            **{k: _norm_dict(r) for k, r in ns.norms.items()},
        }
    for label, c in a.condition.items():
        out["condition_53"][label] = c
    for label, b in a.bounds.items():
        out["bounds"][label] = b
    for k, f in a.filters.items():
        out["filters"][k] = {
            "C_used": f.gains_used,
            "poles": np.asarray(unique_poles(f.poles), dtype=complex),
            "dc_gain_diag": np.diag(f.dc_gain),
            "bandwidth_sigma_max_rad_s": f.bandwidth_sigma_max,
            "bandwidth_per_channel_rad_s": f.bandwidth_per_channel,
        }
    if a.loop is not None:
        ls = a.loop
        out["loop"] = {
            "rate_hz": ls.rate_hz,
            "delay_steps": ls.delay_steps,
            "rate_loop": ls.rate_loop,
            "plant": ls.plant,
            "A_t": ls.A_t,
            "A_t_axes": ls.A_t_axes,
            "stable": ls.stable,
            "spectral_radius": ls.spectral_radius,
            "worst_axis": ls.worst_axis,
            "axes": {
                k: {
                    "spectral_radius": v.spectral_radius,
                    "stable": v.stable,
                    "eigenvalues": np.asarray(v.eigenvalues[np.argsort(-np.abs(v.eigenvalues))], dtype=complex),
                    "state_names": v.state_names,
                    "periods_per_M": v.steps,
                }
                for k, v in ls.axes.items()
            },
            "A_t_stable_intervals": ls.A_t_stable_intervals,
            "A_t_most_negative_stable": ls.A_t_most_negative_stable,
            "A_t_current_interval": ls.A_t_current_interval,
            "A_t_search_abs": ls.A_t_search,
            "position_every": ls.position_every,
            "gain_margin": {k: list(v) for k, v in ls.gain_margin.items()},
            "gain_margin_db": ls.gain_margin_db,
            "delay_margin_s": ls.delay_margin_s,
            "gain_search": GAIN_SEARCH,
            "delay_search_s": DELAY_SEARCH_S,
        }
    return to_jsonable(out)


def with_A_t(config: ControllerConfig, A_t: float) -> ControllerConfig:
    """``config`` with another A_t (convenience for scans)."""
    return replace(config, gains=replace(config.gains, A_t=float(A_t)))
