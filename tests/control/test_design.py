"""The design computations of offboard.control.design: Table I's figures, the filters, the bounds, and a
check that the linearised sampled-data loop is exactly the discrete law of L1OffboardController."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy.linalg import expm

from offboard.control.backstepping import L1OffboardController, m_inverse, m_matrix
from offboard.control.design import (
    AXES,
    DesignInputs,
    HoverPlant,
    RateLoopModel,
    analyse,
    analysis_to_dict,
    bound_systems,
    compute_norms,
    condition_53,
    error_system,
    filter_times_He_inv,
    hover_plant_discrete,
    hover_sag,
    l1_filter,
    loop_stability,
    offboard_loop,
    performance_bounds,
    sampling_summary,
    stable_A_t_intervals,
    sup_expm_inf_norm,
    thrust_filter,
    torque_filter,
    with_A_t,
)
from offboard.control.params import ControllerConfig, L1Gains, NominalModel
from offboard.control.types import Reference, VehicleState, rotmat_to_quat

NOM = NominalModel()
GAINS = L1Gains()
KV_HAT = NOM.kappa_v_hat
KW_HAT = NOM.kappa_omega_hat
KV_TRUE = 0.78 * KV_HAT  # Table I's printed kappa_v
R_TABLE = np.array([[0.75, 0.0, 0.42], [0.0, 0.74, 0.04], [0.01, 0.0, 0.80]])
KW_TRUE = R_TABLE * np.diag(KW_HAT)[:, None]  # kappa_w,ij = r_ij kappa^_w,ii
T_HOVER_TRUE = NOM.gravity / KV_TRUE  # 7.07 N
PID = RateLoopModel(kind="pid", accel_gain=(1.05, 1.036, 1.12))  # the paper_table1 scenario's rate loop
TABLE_PLANT = HoverPlant(KV_TRUE, T_HOVER_TRUE, (0.36, 0.36, 0.36))


@pytest.fixture(scope="module")
def table1():
    es = error_system(GAINS, KV_HAT, T_HOVER_TRUE)
    nominal = compute_norms(es, GAINS, KV_HAT, KW_HAT, "nominal")
    true = compute_norms(es, GAINS, KV_TRUE, KW_TRUE, "true")
    return es, nominal, true


# ------------------------------------------------------------------------------------------------------
# the error system (43)
# ------------------------------------------------------------------------------------------------------


def test_error_system_structure():
    es = error_system(GAINS, KV_HAT, T_HOVER_TRUE)
    A, B, Bf = es.A, es.B, es.B_f
    assert A.shape == (13, 13) and B.shape == (13, 6) and Bf.shape == (13, 6)
    # M_H = M(I, T_hover) of the sign convention T_vec = -T R e_z, and M M^-1 = I
    np.testing.assert_allclose(es.M_H, m_matrix(np.eye(3), T_HOVER_TRUE))
    np.testing.assert_allclose(es.M_H @ m_inverse(np.eye(3), T_HOVER_TRUE), np.eye(3), atol=1e-15)
    # the z_r row [0, B_r] of (39) that the print of (43) misses
    np.testing.assert_array_equal(B[9:12, 3:6], np.diag([1.0, 1.0, 0.0]))
    np.testing.assert_array_equal(B[3:6, 0:3], np.eye(3))
    np.testing.assert_array_equal(B[12], [0, 0, 0, 0, 0, 1])
    np.testing.assert_array_equal(Bf[6:12], np.eye(6))
    # A = diag(negative gains) + a skew coupling: Hurwitz for any negative gains (the backstepping design)
    S = A - np.diag(np.diag(A))
    S[6:9, 6:9] = 0
    np.testing.assert_allclose(S, -S.T, atol=1e-15)
    assert es.is_hurwitz()
    np.testing.assert_allclose(np.diag(es.A_e), [-3, -3, -3, -60, -60, -3])
    # hence ||e^{At}||_inf never exceeds its value 1 at t = 0 (the exact rho_in reading is rho_0)
    assert sup_expm_inf_norm(A) == pytest.approx(1.0, abs=1e-12)


def test_filters_poles_and_feedthrough_products():
    Cv = thrust_filter(GAINS, KV_HAT)
    poles = Cv.poles()
    assert np.all((np.abs(poles) > 26) & (np.abs(poles) < 35.5))  # 26.2 and 34.9 +- 4.7j rad/s
    np.testing.assert_allclose(Cv.dcgain(), np.eye(3), atol=1e-12)
    Cw = torque_filter(GAINS, KW_HAT)
    np.testing.assert_allclose(np.sort(-Cw.poles().real), [7000.0, 11529.41, 11529.41], rtol=1e-5)
    # C(s) (sI - A_e) realised as a proper system equals the product of the frequency responses
    es = error_system(GAINS, KV_HAT, T_HOVER_TRUE)
    C = l1_filter(GAINS, KV_TRUE, KW_TRUE)
    CHe = filter_times_He_inv(C, es.A_e)
    w = np.array([0.0, 1.0, 30.0, 5000.0])
    ref = C.freqresp(w) @ (1j * w[:, None, None] * np.eye(6) - es.A_e)
    np.testing.assert_allclose(CHe.freqresp(w), ref, rtol=1e-9, atol=1e-9)
    # G = H B (I - C) likewise
    G = bound_systems(es, C, np.eye(6))["G"]
    H = np.linalg.inv(1j * w[:, None, None] * np.eye(13) - es.A)
    np.testing.assert_allclose(G.freqresp(w), H @ es.B @ (np.eye(6) - C.freqresp(w)), atol=1e-12)


# ------------------------------------------------------------------------------------------------------
# Table I (the numbers the paper prints, where it is consistent; docs/paper-readings.md)
# ------------------------------------------------------------------------------------------------------


def test_table1_norms_with_nominal_C(table1):
    es, nominal, _ = table1
    assert nominal.value("G") == pytest.approx(0.1366, abs=0.001)  # Table I: ||G|| <= 0.136
    assert nominal.value("HBf") == pytest.approx(0.0365, abs=0.0005)  # Table I: 0.0365 (M_H at 7.07 N)
    for r in nominal.norms.values():
        assert r.error_estimate < 1e-6
    # sH = A H + I: the feed-through I is part of the L1 norm; Table I's rho_in = 0.45 = 1.5 x 0.3 is the
    # impulse-response part alone
    assert nominal.norms["sH"].value == pytest.approx(nominal.norms["sH"].impulse_value + 1.0, abs=1e-9)
    assert nominal.norms["sH"].impulse_value * 0.3 == pytest.approx(0.45, abs=0.005)
    # kappa^-1 C: the v rows are m^ ||C^_v|| = m^ (C^_v has no overshoot)
    assert nominal.value("kinvC") == pytest.approx(NOM.mass_kg, rel=1e-6)


def test_hbf_depends_on_which_hover_thrust():
    es_nom = error_system(GAINS, KV_HAT, NOM.hover_thrust_n)  # 5.52 N
    es_true = error_system(GAINS, KV_HAT, T_HOVER_TRUE)  # 7.07 N
    hbf = lambda es: compute_norms(es, GAINS, KV_HAT, KW_HAT, "nominal").value("HBf")  # noqa: E731
    assert hbf(es_true) == pytest.approx(0.0365, abs=0.0005)
    assert hbf(es_nom) < 0.0362  # the nominal hover thrust does not reproduce Table I


def test_table1_condition_53_margin(table1):
    _, nominal, true = table1
    inputs = DesignInputs()
    sup = 1.0
    c = condition_53(nominal, inputs, sup)  # rho_in reading "paper" (Table I's 0.45)
    assert c.rho_in == pytest.approx(0.4535, abs=1e-3)
    assert -5e-4 < c.margin < -2e-4  # fails by about 3e-4
    assert not c.holds
    assert c.margin == pytest.approx(c.rhs - c.lhs)
    # the other readings of rho_in, reported alongside
    assert c.by_reading["l1"]["margin"] == pytest.approx(-3.59e-3, abs=2e-5)  # (51) literally
    assert c.by_reading["exact"]["margin"] == pytest.approx(1.33e-3, abs=2e-5)  # rho_in = rho_0: holds
    # with the true-gain C of Lemma 1, ||G|| = 0.157 and (53) fails clearly
    assert true.value("G") == pytest.approx(0.157, abs=0.001)
    ct = condition_53(true, inputs, sup)
    assert ct.margin < -0.015
    with pytest.raises(ValueError):
        condition_53(true, inputs, sup, "bogus")


def test_table1_bounds(table1):
    _, nominal, true = table1
    inputs = DesignInputs()
    b = performance_bounds(nominal, inputs, condition_53(nominal, inputs, 1.0))
    den = inputs.L_rho_r * inputs.rho_r + inputs.b
    assert b.rho == pytest.approx(16.572)  # (57); Table I: 16.6
    assert b.rho_ur == pytest.approx(nominal.value("kinvC") * den)  # (56)
    lhs = nominal.value("G") + nominal.value("HBf")
    assert b.loop_gain == pytest.approx(lhs * inputs.L_rho_r)
    g1 = nominal.value("HBCHe") * inputs.gamma0_bar / (1 - b.loop_gain) + inputs.beta  # (65)
    assert b.gamma_1 == pytest.approx(g1)
    assert 0.07 < b.gamma_1 < 0.085 and b.gamma1_ok  # Table I: gamma_1 = 0.076 <= 0.172
    g2 = nominal.value("kinvC") * inputs.L_rho_r * g1 + nominal.value("kinvCHe") * inputs.gamma0_bar  # (67)
    assert b.gamma_2 == pytest.approx(g2)
    assert b.rho_u == pytest.approx(b.rho_ur + b.gamma_2)
    # Table I's rho_ur = 41.5 is 0.45 x (L rho_r + b): kappa_v = 1/m = 1/0.45 with C^ (docs/paper-readings.md)
    assert 0.45 * den == pytest.approx(41.5, abs=0.1)
    bt = performance_bounds(true, inputs, condition_53(true, inputs, 1.0))
    assert bt.rho_ur == pytest.approx(den / KV_TRUE, rel=1e-6)  # ||C_v|| = 1 with the true gain too
    assert not bt.gamma1_ok


def test_design_inputs_from_mapping_and_objects():
    d = DesignInputs.from_any({"rho_0": 0.5, "b": 10})
    assert d.rho_0 == 0.5 and d.b == 10.0 and d.rho_r == 16.4
    assert DesignInputs.from_any(None) == DesignInputs()
    assert DesignInputs.from_any(d) is d
    assert DesignInputs.from_any(replace(d, beta=1e-3)).beta == 1e-3


# ------------------------------------------------------------------------------------------------------
# sampling, bias and sag
# ------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("rate", [50.0, 250.0])
def test_sampling_matrices_and_bias(rate):
    Ts = 1 / rate
    es = error_system(GAINS, KV_HAT, T_HOVER_TRUE)
    s = sampling_summary(es.A_e, GAINS.A_v, Ts)
    a = np.diag(es.A_e)
    np.testing.assert_allclose(np.diag(s.Phi), (np.exp(a * Ts) - 1) / a, rtol=1e-12)  # (63)
    np.testing.assert_allclose(s.expAe, expm(es.A_e * Ts), rtol=1e-12)
    np.testing.assert_allclose(s.gain @ s.Phi, -s.expAe, atol=1e-12)  # (62), (64)
    assert s.bias_factor_v == pytest.approx(3 * Ts, rel=0.05)  # ~ 3 Ts for A_v = -3


def test_hover_sag_formula():
    sag = hover_sag(replace(GAINS, bias_compensation=False), KV_HAT, KV_TRUE, NOM.gravity, 0.02)
    assert sag.sigma_vz == pytest.approx(12.58, abs=0.01)  # g kappa^/kappa_v
    assert sag.static_error_m == pytest.approx(0.189, abs=0.001)  # ~ 20 cm at 50 Hz
    assert sag.coefficient_m_per_s == pytest.approx(9.19, abs=0.01)  # the notes say 9.7
    assert not sag.compensated and sag.expected_m == sag.static_error_m
    comp = hover_sag(GAINS, KV_HAT, KV_TRUE, NOM.gravity, 0.02)
    assert comp.compensated and comp.expected_m == 0.0


def test_hover_sag_is_the_steady_state_of_the_real_controller():
    """Fly L1OffboardController (paper-literal) on an exact discrete vertical plant with gravity until
    it settles: the static error is the formula's."""
    rate = 50.0
    cfg = ControllerConfig(gains=replace(GAINS, bias_compensation=False), rate_hz=rate)
    Ts = cfg.Ts
    d = 0.36
    from offboard.control.lti import zoh

    F, G = zoh(np.array([[0.0, 1.0], [0.0, -d]]), np.array([[0.0], [1.0]]), Ts)  # input: acceleration
    x = np.zeros(2)
    ctrl = L1OffboardController(cfg)
    ref = Reference.hold(np.zeros(3))
    u_prev = T_HOVER_TRUE
    for k in range(1500):
        st = VehicleState(t=k * Ts, position=[0, 0, x[0]], velocity=[0, 0, x[1]])
        sp = ctrl.update(st, ref)
        acc = NOM.gravity - KV_TRUE * u_prev
        u_prev = sp.thrust_n
        x = F @ x + G[:, 0] * acc
    sag = hover_sag(cfg.gains, KV_HAT, KV_TRUE, NOM.gravity, Ts)
    assert x[0] == pytest.approx(sag.static_error_m, rel=1e-4)


# ------------------------------------------------------------------------------------------------------
# the sampled-data loop is the controller's discrete law, linearised
# ------------------------------------------------------------------------------------------------------


def _fly_linear_plant(cfg, plant, rate_loop, delay, kick, steps, settle=400):
    """The real controller on the discrete linear plant of each axis; the plant positions after a kick
    (added to the positions once the loop has settled at hover)."""
    from scipy.spatial.transform import Rotation

    pl = {a: hover_plant_discrete(plant, rate_loop, a, cfg.Ts) for a in AXES}
    xp = {a: np.zeros(pl[a][0].shape[0]) for a in AXES}
    ctrl = L1OffboardController(cfg)
    ref = Reference.hold(np.zeros(3))
    queue = [(np.zeros(3), plant.hover_thrust_n)] * delay
    out = []
    for k in range(settle + steps):
        if k == settle:
            for i, a in enumerate(AXES):
                xp[a][0] += kick[i]
        pos = np.array([xp[a][0] for a in AXES])
        vel = np.array([xp[a][1] for a in AXES])
        R = Rotation.from_euler("ZYX", [0.0, xp["x"][2], xp["y"][2]]).as_matrix()
        st = VehicleState(t=k * cfg.Ts, position=pos, velocity=vel, attitude=rotmat_to_quat(R),
                          body_rates=[xp["y"][3], xp["x"][3], 0.0])
        sp = ctrl.update(st, ref)
        queue.append((sp.body_rates.copy(), sp.thrust_n))
        rates, thrust = queue.pop(0)
        if k >= settle:
            out.append(pos)
        for a in AXES:
            F, G = pl[a][0], pl[a][1]
            u = {"x": rates[1], "y": rates[0], "z": thrust - plant.hover_thrust_n}[a]
            xp[a] = F @ xp[a] + G[:, 0] * u
    return np.array(out)


@pytest.mark.parametrize(
    "rate,kind,A_t,delay,comp,steps",
    [
        (50, "pid", -30, 1, True, 150),
        (50, "first_order", -20, 1, True, 150),
        (50, "pid", -30, 1, False, 150),
        (50, "pid", -45, 1, True, 60),  # unstable: compared over the first 60 steps
        (50, "pid", -30, 2, True, 60),  # unstable with two samples of delay
        (100, "pid", -30, 0, True, 150),
    ],
)
def test_linear_loop_matches_the_controller(rate, kind, A_t, delay, comp, steps):
    """The difference between a kicked and an unkicked flight of the real controller equals the
    linear model's response M^k X_kick (to first order in the kick)."""
    cfg = ControllerConfig(gains=replace(GAINS, A_t=A_t, bias_compensation=comp), rate_hz=rate)
    plant = HoverPlant(0.9 * KV_HAT, NOM.hover_thrust_n / 0.9, (0.36, 0.36, 0.36))  # not the nominal model
    rl = RateLoopModel(kind=kind) if kind == "first_order" else PID
    kick = np.array([1e-4, -8e-5, 6e-5])
    diff = _fly_linear_plant(cfg, plant, rl, delay, kick, steps) - _fly_linear_plant(cfg, plant, rl, delay,
                                                                                      0 * kick, steps)
    for i, a in enumerate(AXES):
        L = offboard_loop(cfg, plant, rl, a, delay)
        x = np.zeros(L.M.shape[0])
        x[0] = kick[i]
        lin = []
        for _ in range(steps):
            lin.append(x[0])
            x = L.M @ x
        lin = np.array(lin)
        scale = np.abs(lin).max()
        # z couples to a growing horizontal oscillation at second order (T R e_z), so it is compared
        # loosely when the horizontal loop is unstable
        horizontal_stable = offboard_loop(cfg, plant, rl, "x", delay).stable
        tol = 2e-3 if (a != "z" or horizontal_stable) else 2e-2
        assert np.abs(diff[:, i] - lin).max() < tol * scale, a


def test_A_t_intervals_bracket_the_boundary():
    cfg = ControllerConfig(rate_hz=50)
    iv = stable_A_t_intervals(cfg, TABLE_PLANT, PID, 1)
    assert len(iv) == 1
    lo, hi = iv[0]
    assert -40 < lo < -30 < -20 < hi  # Table I's -30 is stable at 50 Hz with one sample of delay
    rho = lambda At: max(offboard_loop(with_A_t(cfg, At), TABLE_PLANT, PID, a, 1).spectral_radius  # noqa: E731
                         for a in AXES)
    assert rho(lo * 0.999) < 1.0 < rho(lo * 1.001)
    ls = loop_stability(cfg, TABLE_PLANT, PID, 1)
    assert ls.stable and ls.A_t_current_interval == iv[0] and ls.A_t_most_negative_stable == lo
    # two samples of delay: -30 is unstable, the boundary moves to about -25
    ls2 = loop_stability(cfg, TABLE_PLANT, PID, 2)
    assert not ls2.stable and ls2.worst_axis in ("x", "y")
    assert -30 < ls2.A_t_most_negative_stable < -20
    # faster loops admit faster A_t
    b100 = stable_A_t_intervals(ControllerConfig(rate_hz=100), TABLE_PLANT, PID, 1)[0][0]
    assert b100 < 1.5 * lo


def test_analyse_is_json_ready_and_names_its_C():
    a = analyse(ControllerConfig(rate_hz=50), kappa_v_true=KV_TRUE, kappa_omega_true=KW_TRUE,
                plant=TABLE_PLANT, rate_loop=PID)
    d = analysis_to_dict(a)
    json.dumps(d, allow_nan=False)
    assert set(d["norms"]) == {"nominal", "true"}
    assert d["norms"]["nominal"]["C_used"].startswith("C^")
    assert d["condition_53"]["true"]["gains_used"] == "true"
    assert d["error_system"]["M_H_thrust_n"] == pytest.approx(T_HOVER_TRUE)
    assert d["filters"]["C_v_hat"]["bandwidth_sigma_max_rad_s"] == pytest.approx(16.15, abs=0.01)
    assert d["loop"]["stable"] is True
    # without true gains there is only the nominal set, and M_H uses the nominal hover thrust
    a2 = analyse(ControllerConfig(rate_hz=250), loop=False)
    assert set(a2.norms) == {"nominal"} and a2.loop is None
    assert a2.error_system.hover_thrust_n == pytest.approx(NOM.hover_thrust_n)


def test_nonadaptive_baseline_loop_is_modelled():
    cfg = ControllerConfig(gains=replace(GAINS, adaptive=False), rate_hz=50)
    L = offboard_loop(cfg, TABLE_PLANT, PID, "x", 1)
    assert "z_hat_v" not in L.state_names
    assert np.isfinite(L.spectral_radius)


# ------------------------------------------------------------------------------------------------------
# the rate loop with dead time (FOPDT), position held between samples, gain and delay margins
# ------------------------------------------------------------------------------------------------------

SIH_NOM = NominalModel(mass_kg=1.0, inertia=(0.025, 0.025, 0.030), drag_accel_per_mps=(1.0, 1.0, 1.0),
                       thrust_min_n=1.0, thrust_max_n=19.0)
SIH_PLANT = HoverPlant(1.0, 9.81, (1.0, 1.0, 1.0), 0.05, "SIH")
# offboard/vehicles/px4_sih_quadx.yaml's fit of PX4 v1.15.2 SITL (tests/control/test_ratefit.py)
PX4_FOPDT = RateLoopModel.fopdt((0.0464, 0.0492, 0.3609), (0.0477, 0.0444, 0.0399), thrust_tau_s=0.05,
                                thrust_delay_s=0.005)
SIH_GAINS = L1Gains(A_x=-1.3, A_v=-2.0, A_t=-8.0, dv_num=1393.4, dv_den=(33.6, 375.9, 0.0))  # missions/hover.yaml


def test_zoh_delayed_is_the_exact_sampled_delay():
    """Against a fine integration of x' = A x + B u(t - L) with u piecewise constant over Ts."""
    from offboard.control.design import zoh_delayed

    A = np.array([[0.0, 1.0, 0.0], [0.0, -0.5, 2.0], [0.0, 0.0, -1 / 0.04]])
    B = np.array([[0.0], [0.0], [1 / 0.04]])
    Ts = 0.01
    rng = np.random.default_rng(1)
    u = rng.standard_normal(30)
    for L in (0.0, 0.004, 0.01, 0.0237, 0.05):
        F, G, D = zoh_delayed(A, B, Ts, L)
        assert D == int(np.ceil(L / Ts - 1e-9))
        X = np.zeros(F.shape[0])
        xs = []
        for k in range(30):
            xs.append(X[:3].copy())
            X = F @ X + G[:, 0] * u[k]
        # reference: exact steps of h = Ts / 400 with the delayed input
        h = Ts / 400
        Eh = expm(A * h)
        x = np.zeros(3)
        ref = []
        for j in range(30 * 400):
            if j % 400 == 0:
                ref.append(x.copy())
            tq = (j + 0.5) * h - L
            uk = u[int(np.floor(tq / Ts))] if tq >= 0 else 0.0
            x = Eh @ x + h * (B[:, 0] * uk)  # midpoint input; h^2 error
        assert np.max(np.abs(np.array(xs) - np.array(ref))) < 2e-3 * np.max(np.abs(ref)), L


def test_fopdt_without_dead_time_is_the_first_order_loop():
    fo = RateLoopModel(kind="first_order", tau_s=0.03)
    fd = RateLoopModel.fopdt((0.03, 0.03, 0.2), (0.0, 0.0, 0.0))
    for a in ("x", "y"):
        F1, G1, *_ = hover_plant_discrete(SIH_PLANT, fo, a, 0.004)
        F2, G2, *_ = hover_plant_discrete(SIH_PLANT, fd, a, 0.004)
        assert np.allclose(F1, F2) and np.allclose(G1, G2)
    assert fd.default_delay_steps == 0 and fo.default_delay_steps == 1
    with pytest.raises(ValueError):
        RateLoopModel.fopdt((0.03, -1.0, 0.2), (0.0, 0.0, 0.0))


def _fly_linear_plant_held(cfg, plant, rate_loop, delay, kick, steps, every, settle=400):
    """As _fly_linear_plant, with the position and velocity refreshed every ``every`` steps."""
    from scipy.spatial.transform import Rotation

    pl = {a: hover_plant_discrete(plant, rate_loop, a, cfg.Ts) for a in AXES}
    xp = {a: np.zeros(pl[a][0].shape[0]) for a in AXES}
    ctrl = L1OffboardController(cfg)
    ref = Reference.hold(np.zeros(3))
    queue = [(np.zeros(3), plant.hover_thrust_n)] * delay
    out = []
    held = (np.zeros(3), np.zeros(3))
    for k in range(settle + steps):
        if k == settle:
            for i, a in enumerate(AXES):
                xp[a][0] += kick[i]
        pos = np.array([xp[a][0] for a in AXES])
        vel = np.array([xp[a][1] for a in AXES])
        if k % every == 0:
            held = (pos, vel)
        R = Rotation.from_euler("ZYX", [0.0, xp["x"][2], xp["y"][2]]).as_matrix()
        st = VehicleState(t=k * cfg.Ts, position=held[0], velocity=held[1], attitude=rotmat_to_quat(R),
                          body_rates=[xp["y"][3], xp["x"][3], 0.0])
        sp = ctrl.update(st, ref)
        queue.append((sp.body_rates.copy(), sp.thrust_n))
        rates, thrust = queue.pop(0)
        if k >= settle:
            out.append(pos)
        for a in AXES:
            F, G = pl[a][0], pl[a][1]
            u = {"x": rates[1], "y": rates[0], "z": thrust - plant.hover_thrust_n}[a]
            xp[a] = F @ xp[a] + G[:, 0] * u
    return np.array(out)


@pytest.mark.parametrize(
    "rate,gains,every,steps",
    [
        (250, SIH_GAINS, 1, 300),
        (100, SIH_GAINS, 1, 200),
        (250, SIH_GAINS, 2, 300),  # PX4 at 250 Hz: position at 125 Hz
        (100, L1Gains(), 1, 120),  # Table I's gains: unstable on PX4's loop (compared while still small)
    ],
)
def test_fopdt_loop_matches_the_controller(rate, gains, every, steps):
    """The linear model with PX4's fitted dead time (0 command delay: the dead time holds the transport)
    and the held position is the real controller's loop on the same linear plant."""
    cfg = ControllerConfig(nominal=SIH_NOM, gains=gains, rate_hz=rate)
    kick = np.array([1e-4, -8e-5, 6e-5])
    diff = (_fly_linear_plant_held(cfg, SIH_PLANT, PX4_FOPDT, 0, kick, steps, every)
            - _fly_linear_plant_held(cfg, SIH_PLANT, PX4_FOPDT, 0, 0 * kick, steps, every))
    horizontal_stable = offboard_loop(cfg, SIH_PLANT, PX4_FOPDT, "x", 0, position_every=every).stable
    for i, a in enumerate(AXES):
        L = offboard_loop(cfg, SIH_PLANT, PX4_FOPDT, a, 0, position_every=every)
        assert L.steps == every
        x = np.zeros(L.M.shape[0])
        x[0] = kick[i]
        lin = []
        for _ in range(steps // every):
            lin.append(x[0])
            x = L.M @ x
        lin = np.array(lin)
        tol = 2e-3 if (a != "z" or horizontal_stable) else 2e-2
        assert np.abs(diff[::every, i][: len(lin)] - lin).max() < tol * np.abs(lin).max(), a


def test_table1_gains_are_unstable_on_px4s_loop_and_the_sih_gains_have_margin():
    """The design check's verdicts on PX4's fitted rate loop (what the PX4 SITL flights showed: Table I's
    gains limit-cycle at 250 Hz and 100 Hz)."""
    for rate, every in ((250, 1), (250, 2), (100, 1), (50, 1)):
        old = loop_stability(ControllerConfig(nominal=SIH_NOM, gains=L1Gains(), rate_hz=rate), SIH_PLANT,
                             PX4_FOPDT, position_every=every)
        assert old.delay_steps == 0 and not old.stable and old.worst_axis in ("x", "y")
        assert -25.0 < old.A_t_most_negative_stable < -19.0  # -30 lies outside the stable range
        assert all(v == (None, None) for a, v in old.gain_margin.items() if a != "z")
        new = loop_stability(ControllerConfig(nominal=SIH_NOM, gains=SIH_GAINS, rate_hz=rate), SIH_PLANT,
                             PX4_FOPDT, position_every=every)
        assert new.stable and new.A_t_current_interval is not None
        for a in AXES:
            k_lo, k_hi = new.gain_margin[a]
            assert k_hi > 2.4 and k_lo < 0.2, (rate, a)  # more than 7.6 dB both ways
            assert new.delay_margin_s[a] > 0.09, (rate, a)
    # the unstable mode of Table I's gains: a few hertz (PX4's saturated limit cycle was at ~2 Hz)
    L = offboard_loop(ControllerConfig(nominal=SIH_NOM, gains=L1Gains(), rate_hz=250), SIH_PLANT, PX4_FOPDT, "y", 0)
    top = L.eigenvalues[np.argmax(np.abs(L.eigenvalues))]
    assert 1.5 < abs(np.angle(top)) * 250 / (2 * np.pi) < 4.0


def test_gain_and_delay_margins_are_the_stability_boundaries():
    cfg = ControllerConfig(nominal=SIH_NOM, gains=SIH_GAINS, rate_hz=100)
    ls = loop_stability(cfg, SIH_PLANT, PX4_FOPDT)
    for a in AXES:
        k_lo, k_hi = ls.gain_margin[a]
        rho = lambda k, a=a: offboard_loop(cfg, SIH_PLANT, PX4_FOPDT, a, 0, loop_gain=k).spectral_radius  # noqa: E731
        assert rho(k_hi * 0.999) < 1.0 < rho(k_hi * 1.001)
        assert rho(k_lo * 1.001) < 1.0 < rho(k_lo * 0.999)
        dm = ls.delay_margin_s[a]
        i = {"x": 1, "y": 0, "z": None}[a]

        def slower(extra: float, i=i) -> RateLoopModel:
            if i is None:
                return replace(PX4_FOPDT, thrust_delay_s=PX4_FOPDT.thrust_delay_s + extra)
            d = list(PX4_FOPDT.fopdt_delay_s)
            d[i] += extra
            return replace(PX4_FOPDT, fopdt_delay_s=tuple(d))

        assert offboard_loop(cfg, SIH_PLANT, slower(dm - 1e-4), a, 0).stable
        assert not offboard_loop(cfg, SIH_PLANT, slower(dm + 1e-4), a, 0).stable
    d = analysis_to_dict(analyse(cfg, plant=SIH_PLANT, rate_loop=PX4_FOPDT))
    json.dumps(d, allow_nan=False)
    assert d["loop"]["delay_steps"] == 0 and set(d["loop"]["gain_margin"]) == set(AXES)
    assert d["loop"]["gain_margin_db"]["x"] == pytest.approx(20 * np.log10(ls.gain_margin["x"][1]))
