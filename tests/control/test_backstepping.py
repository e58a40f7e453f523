from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.backstepping import L1OffboardController, L1OnboardController, m_inverse, m_matrix
from offboard.control.baselines import PX4CascadedController
from offboard.control.params import ControllerConfig, L1Gains, VerticalGains
from offboard.control.types import Reference, VehicleState, quat_to_rotmat, skew

finite = st.floats(-50, 50, allow_nan=False, allow_infinity=False)
vec3 = st.lists(finite, min_size=3, max_size=3)
quat = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.05)


@given(quat, st.floats(0.1, 30.0))
@settings(max_examples=60, deadline=None)
def test_m_times_m_inverse_is_identity(q, T):
    R = quat_to_rotmat(q)
    assert np.allclose(m_matrix(R, T) @ m_inverse(R, T), np.eye(3), atol=1e-10)
    assert np.allclose(m_inverse(R, T) @ m_matrix(R, T), np.eye(3), atol=1e-10)


def test_thrust_vector_kinematics_match_m():
    """T_vec = -T R e_z evolves as T_vec' = M(R, T) [w_x, w_y, T']' (the sign convention of the notes)."""
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.normal(size=4)
        R = quat_to_rotmat(q)
        w = rng.normal(size=3)
        T, T_dot, h = 5.0 + rng.random(), rng.normal(), 1e-6
        R2 = R @ (np.eye(3) + skew(w) * h + skew(w) @ skew(w) * h * h / 2)  # R' = R [w]x  (3)
        num = (-(T + T_dot * h) * R2[:, 2] - (-T * R[:, 2])) / h
        assert np.allclose(num, m_matrix(R, T) @ [w[0], w[1], T_dot], atol=1e-4)


def _hover_state(t=0.0, pos=(0, 0, 0)):
    return VehicleState(t, pos, [0, 0, 0], [1, 0, 0, 0], [0, 0, 0], [0, 0, 0])


@pytest.mark.parametrize("cls", [L1OffboardController, L1OnboardController, PX4CascadedController])
def test_nominal_hover_equilibrium(cls):
    """At rest on the reference, in the nominal model's equilibrium, nothing moves: zero rates and
    the nominal hover thrust, over many steps."""
    cfg = ControllerConfig(rate_hz=250.0 if cls is not L1OnboardController else 1000.0)
    c = cls(cfg)
    ref = Reference.hold([0, 0, 0])
    c.reset(_hover_state(), ref)
    for k in range(500):
        sp = c.update(_hover_state(k * cfg.Ts), ref)
        assert np.allclose(sp.body_rates, 0.0, atol=1e-9)
        assert sp.thrust_n == pytest.approx(cfg.nominal.hover_thrust_n, rel=1e-9)
        if sp.torque_nm is not None:
            assert np.allclose(sp.torque_nm, 0.0, atol=1e-9)


def test_position_error_commands_the_right_direction():
    """Vehicle north of and below its reference: it must pitch forward... i.e. tilt the thrust toward
    -x (pitch up, positive pitch rate in FRD) and increase thrust to climb."""
    c = L1OffboardController(ControllerConfig())
    ref = Reference.hold([0, 0, 0])
    c.reset(_hover_state(), ref)
    for k in range(5):
        sp = c.update(_hover_state(k * 0.004, pos=(0.5, 0.0, 0.3)), ref)
    assert sp.body_rates[1] > 0  # pitch up: thrust tilts backwards (toward -x)
    assert abs(sp.body_rates[0]) < 1e-9
    assert sp.thrust_n > ControllerConfig().nominal.hover_thrust_n


def _random_state(draw_vals):
    p, v, a, w, q = draw_vals
    return VehicleState(0.0, p, v, q, w, a)


@pytest.mark.parametrize("cls", [L1OffboardController, L1OnboardController, PX4CascadedController])
@given(data=st.data())
@settings(max_examples=40, deadline=None)
def test_finite_bounded_output_for_any_finite_input(cls, data):
    gains = L1Gains(max_body_rate=4.0)
    cfg = ControllerConfig(gains=gains, rate_hz=data.draw(st.sampled_from([50.0, 250.0, 1000.0])))
    c = cls(cfg)
    for k in range(data.draw(st.integers(1, 12))):
        s = _random_state([data.draw(vec3), data.draw(vec3), data.draw(vec3), data.draw(vec3), data.draw(quat)])
        s.t = k * cfg.Ts
        r = Reference(data.draw(vec3), data.draw(vec3), data.draw(vec3), data.draw(vec3), data.draw(vec3),
                      yaw_rate=data.draw(st.floats(-2, 2)))
        sp = c.update(s, r)
        assert sp.is_finite()
        assert cfg.nominal.thrust_min_n - 1e-9 <= sp.thrust_n <= cfg.nominal.thrust_max_n + 1e-9
        assert np.all(np.abs(sp.body_rates) <= max(4.0, 3.84) + 1e-9)


@pytest.mark.parametrize("cls", [L1OffboardController, L1OnboardController, PX4CascadedController])
def test_nan_input_gives_safe_output_and_keeps_state(cls):
    c = cls(ControllerConfig())
    ref = Reference.hold([0, 0, 0])
    c.reset(_hover_state(), ref)
    T0 = c.update(_hover_state(), ref).thrust_n
    bad = VehicleState(0.004, [np.nan, 0, 0], [0, 0, 0])
    sp = c.update(bad, ref)
    assert sp.is_finite() and np.allclose(sp.body_rates, 0)
    sp = c.update(_hover_state(0.008), Reference.hold([np.inf, 0, 0]))
    assert sp.is_finite()
    sp = c.update(_hover_state(0.012), ref)
    assert sp.thrust_n == pytest.approx(T0, rel=1e-6)


_BAD_FIELDS = [("state", f, v) for f in ("position", "velocity", "attitude", "body_rates", "acceleration")
               for v in (np.nan, np.inf)] + [("state", "t", np.nan), ("state", "attitude", 0.0)] + [
    ("reference", f, v) for f in ("position", "velocity", "acceleration", "jerk", "snap") for v in (np.nan, -np.inf)
] + [("reference", "yaw_rate", np.nan)]


@pytest.mark.parametrize("cls", [L1OffboardController, L1OnboardController])
@pytest.mark.parametrize("where,name,value", _BAD_FIELDS)
def test_each_bad_input_field_holds(cls, where, name, value):
    """A NaN or inf in any field of the state or the reference (or a zero quaternion) gives the hold
    output, leaves the thrust where it was, and the next good sample continues as if it had not come."""
    c = cls(ControllerConfig())
    ref = Reference.hold([0, 0, 0])
    c.reset(_hover_state(), ref)
    T0 = c.update(_hover_state(), ref).thrust_n
    s, r = _hover_state(0.004), Reference.hold([0, 0, 0])
    s.acceleration = np.zeros(3)
    obj = s if where == "state" else r
    if name in ("t", "yaw_rate"):
        setattr(obj, name, value)
    elif name == "attitude" and value == 0.0:
        s.attitude = np.zeros(4)
    else:
        getattr(obj, name)[1] = value
    sp = c.update(s, r)
    assert sp.is_finite() and np.array_equal(sp.body_rates, np.zeros(3)) and sp.thrust_n == T0
    assert c.diagnostics.saturated
    sp = c.update(_hover_state(0.008), ref)
    assert sp.is_finite() and sp.thrust_n == pytest.approx(T0, rel=1e-6)


def test_thrust_saturation_has_no_windup():
    """Asked for far more thrust than T_max for a while, the law sits at T_max and comes off it at once
    when the demand reverses (no integrator wind-up)."""
    cfg = ControllerConfig()
    c = L1OffboardController(cfg)
    ref = Reference.hold([0, 0, 0])
    c.reset(_hover_state(), ref)
    for k in range(400):  # 1.6 s far below the reference, falling
        sp = c.update(VehicleState(k * 0.004, [0, 0, 20.0], [0, 0, 5.0], [1, 0, 0, 0]), ref)
    assert sp.thrust_n == pytest.approx(cfg.nominal.thrust_max_n)
    # now far above and climbing: thrust must start dropping on the next step
    sp2 = c.update(VehicleState(1.6, [0, 0, -20.0], [0, 0, -5.0], [1, 0, 0, 0]), ref)
    sp3 = c.update(VehicleState(1.604, [0, 0, -20.0], [0, 0, -5.0], [1, 0, 0, 0]), ref)
    assert sp3.thrust_n < sp2.thrust_n <= cfg.nominal.thrust_max_n


def test_vertical_gains_change_the_down_axis_only():
    """gains.vertical: the same gains given as a vertical block change nothing; other vertical gains leave
    the horizontal commands of a horizontal error untouched and change the thrust answer to a height error."""
    base = L1Gains(A_x=-1.0, A_v=-1.5, A_t=-8.0, dv_num=507.8, dv_den=(24.0, 191.8, 0.0))
    echo = replace(base, vertical=VerticalGains(A_x=-1.0, A_v=-1.5, A_t=-8.0, dv_num=507.8, dv_den=(24.0, 191.8, 0.0)))
    fast = replace(base, vertical=VerticalGains(A_x=-2.0, A_v=-4.0, A_t=-30.0, dv_num=18280.0,
                                                 dv_den=(96.0, 3069.0, 0.0)))
    assert not echo.vertical_differs and fast.vertical_differs
    assert fast.per_axis("A_t").tolist() == [-8.0, -8.0, -30.0] and fast.for_axis("x") == base
    with pytest.raises(ValueError, match="vertical A_v"):
        VerticalGains(A_v=1.0)

    def fly(g: L1Gains, offset: np.ndarray) -> list:
        c = L1OffboardController(ControllerConfig(gains=g))
        s0 = VehicleState(t=0.0, position=np.zeros(3), velocity=np.zeros(3), attitude=np.array([1.0, 0, 0, 0]),
                          body_rates=np.zeros(3))
        c.reset(s0, Reference.hold(np.zeros(3)))
        out = []
        for k in range(50):
            s = VehicleState(t=k * 0.004, position=offset, velocity=np.zeros(3),
                             attitude=np.array([1.0, 0, 0, 0]), body_rates=np.zeros(3))
            sp = c.update(s, Reference.hold(np.zeros(3)))
            out.append((sp.body_rates.copy(), sp.thrust_n))
        return out

    north, down = np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.0, 0.1])
    a, b = fly(base, north), fly(echo, north)
    assert all(np.array_equal(x[0], y[0]) and x[1] == y[1] for x, y in zip(a, b))
    c = fly(fast, north)
    assert np.allclose([x[0] for x in a], [x[0] for x in c], atol=1e-12)  # horizontal: untouched
    t_base = [x[1] for x in fly(base, down)]
    t_fast = [x[1] for x in fly(fast, down)]
    assert abs(t_fast[-1] - t_fast[0]) > 2.0 * abs(t_base[-1] - t_base[0])  # 10 cm low: pushes up harder


def test_reference_feedforward_puts_the_known_acceleration_into_the_thrust_at_once():
    """gains.reference_feedforward: a step of the reference's acceleration reaches T_d (and so the thrust
    vector the law asks for) in the same update, where the paper's law passes it through C^_v; with no
    reference acceleration the two laws are the same law."""
    g = L1Gains(A_x=-1.5, A_v=-2.5, A_t=-8.0, dv_num=2961.4, dv_den=(43.2, 621.5, 0.0))
    s0 = VehicleState(t=0.0, position=np.zeros(3), velocity=np.zeros(3), attitude=np.array([1.0, 0, 0, 0]),
                      body_rates=np.zeros(3))

    def fly(ff: bool, accel: np.ndarray) -> tuple[list, L1OffboardController]:
        c = L1OffboardController(ControllerConfig(gains=replace(g, reference_feedforward=ff)))
        c.reset(s0, Reference.hold(np.zeros(3)))
        out = []
        for k in range(5):
            s = replace(s0, t=k * 0.004)
            r = Reference(position=np.zeros(3), velocity=np.zeros(3), acceleration=accel if k >= 2 else np.zeros(3))
            out.append(c.update(s, r))
        return out, c

    still_on, _ = fly(True, np.zeros(3))
    still_off, _ = fly(False, np.zeros(3))
    assert all(np.array_equal(a.body_rates, b.body_rates) and a.thrust_n == b.thrust_n
               for a, b in zip(still_on, still_off))
    step = np.array([0.5, 0.0, 0.0])  # 0.5 m/s^2 north from the third update on
    on, c_on = fly(True, step)
    off, c_off = fly(False, step)
    kv = c_on.kv
    # T_d = -(C (sigma^ - sigma_r) + sigma_r) / kappa^: the north component moves by a / kappa^ = +0.5 N at once
    td_on, td_off = c_on.diagnostics.thrust_vector_d, c_off.diagnostics.thrust_vector_d
    assert td_on[0] == pytest.approx(0.5 / kv, rel=0.05)
    assert abs(td_off[0]) < 0.05 * 0.5 / kv  # the paper's law: not yet through the filter
    assert on[2].body_rates[1] < -0.1 and abs(off[2].body_rates[1]) < 0.05  # it pitches forward now


def test_paper_law_has_no_reference_feedforward():
    from offboard.mission import build_controller

    cfg = ControllerConfig(gains=L1Gains(reference_feedforward=True))
    assert build_controller("l1", cfg).feedforward is True
    assert build_controller("l1-paper", cfg).feedforward is False


def test_max_tilt_bounds_the_thrust_vector_asked_for():
    """gains.max_tilt_deg: with the vehicle 0.5 m east and north of its reference the unbounded law asks
    for a thrust vector tilted well past 2.5 deg; the bounded one for at most 2.5 deg, in the same
    direction, and with the same vertical part; the bound leaves a hover inside it untouched."""
    def run(max_tilt, pos, steps=50):
        c = L1OffboardController(ControllerConfig(gains=L1Gains(max_tilt_deg=max_tilt)))
        ref = Reference.hold([0, 0, 0])
        c.reset(_hover_state(), ref)
        tilts, tds = [], []
        for k in range(steps):
            c.update(_hover_state(k * 0.004, pos=pos), ref)
            td = c.diagnostics.thrust_vector_d
            tilts.append(np.degrees(np.arctan2(np.hypot(td[0], td[1]), -td[2])))
            tds.append(td.copy())
        return np.array(tilts), np.array(tds)

    free, td_free = run(None, (0.5, 0.5, 0.0))
    capped, td_cap = run(2.5, (0.5, 0.5, 0.0))
    assert free.max() > 5.0
    assert capped.max() <= 2.5 + 1e-9 and capped[-1] == pytest.approx(2.5, abs=1e-9)
    # the same direction (both axes pushed back, south-west) and the same vertical component
    assert np.all(td_cap[-1, :2] < 0) and td_cap[-1, 0] == pytest.approx(td_cap[-1, 1])
    assert td_cap[:, 2] == pytest.approx(td_free[:, 2])
    # a small error stays inside the cone: bit-identical to the unbounded law
    a, _ = run(None, (0.01, 0.0, 0.0), steps=5)
    b, _ = run(2.5, (0.01, 0.0, 0.0), steps=5)
    assert np.array_equal(a, b) and a.max() < 2.5
    with pytest.raises(ValueError, match="max_tilt_deg"):
        L1Gains(max_tilt_deg=0.0)


def _hover_mission_law():
    from pathlib import Path

    from offboard.mission import load

    m = load(Path(__file__).resolve().parents[2] / "missions" / "hover.yaml")
    return m.build_controller("l1", 250.0), m.vehicle.nominal


@pytest.mark.parametrize("tilt_deg,thrust_ratio", [(0.0, 1.3), (6.0, 1.0), (4.0, 0.8)])
def test_shadow_warm_up_makes_the_switch_bumpless(tilt_deg, thrust_ratio):
    """Another controller holds the vehicle still, tilted against a steady wind and with a thrust the
    nominal model gets wrong (a heavier or lighter vehicle). The law in shadow, fed the applied thrust, takes
    over with the reference at the vehicle's state: its first setpoint continues that thrust (within 1 %) with
    rates near zero. A law started cold at the switch steps to the nominal hover thrust and levels the vehicle."""
    law, nom = _hover_mission_law()
    cold, _ = _hover_mission_law()
    h = np.radians(tilt_deg) / 2
    q = [np.cos(h), np.sin(h), 0.0, 0.0]  # rolled: the thrust vector leans east against a wind from the east
    applied = thrust_ratio * nom.hover_thrust_n / np.cos(np.radians(tilt_deg))
    Ts = 1.0 / 250.0
    for k in range(750):  # 3 s of shadow
        s = VehicleState(k * Ts, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], q, [0.0, 0.0, 0.0])
        law.shadow(s, applied)
    s = VehicleState(750 * Ts, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], q, [0.0, 0.0, 0.0])
    ref = Reference.hold([0.0, 0.0, 0.0])
    sp = law.update(s, ref)
    assert sp.thrust_n == pytest.approx(applied, rel=0.01)
    assert np.max(np.abs(sp.body_rates[:2])) < 0.02
    cold.reset(s, ref)
    sp_cold = cold.update(s, ref)
    step = abs(sp_cold.thrust_n - applied) / nom.hover_thrust_n
    assert step > 0.05 or np.max(np.abs(sp_cold.body_rates[:2])) > 0.1  # what the warm-up avoids


def test_shadow_ignores_a_non_finite_applied_thrust():
    law, nom = _hover_mission_law()
    s = _hover_state()
    sp = law.shadow(s, float("nan"))
    assert np.all(np.isfinite(sp.body_rates)) and np.isfinite(sp.thrust_n)
