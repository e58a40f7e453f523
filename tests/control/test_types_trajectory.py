import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.control.trajectory import CircleTrajectory, FigureEightTrajectory, SetpointTrajectory, smooth_move
from offboard.control.types import Reference, VehicleState, quat_to_rotmat, rotmat_to_quat, skew

quats = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)


@given(quats)
@settings(max_examples=50, deadline=None)
def test_quaternion_rotation_roundtrip(q):
    q = np.asarray(q) / np.linalg.norm(q)
    R = quat_to_rotmat(q)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    q2 = rotmat_to_quat(R)
    assert q2[0] >= 0 and (np.allclose(q2, q, atol=1e-9) or np.allclose(q2, -q, atol=1e-9))


def test_quaternion_convention_is_body_to_ned():
    # 90 deg yaw (w, x, y, z): body x (forward) points east
    q = np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert np.allclose(quat_to_rotmat(q) @ [1, 0, 0], [0, 1, 0])
    a, b = np.array([1.0, 2, 3]), np.array([-2.0, 0.5, 4])
    assert np.allclose(skew(a) @ b, np.cross(a, b))


def test_state_validation():
    with pytest.raises(ValueError, match="position"):
        VehicleState(0.0, [0, 0], [0, 0, 0])
    s = VehicleState(0.0, [0, 0, 0], [0, 0, 0], attitude=[0, 0, 0, 0])
    assert not s.is_finite()
    assert not VehicleState(0.0, [np.nan, 0, 0], [0, 0, 0]).is_finite()


def test_is_finite_with_fields_set_to_sequences_after_construction():
    s = VehicleState(0.0, [0, 0, 0], [0, 0, 0], acceleration=[0, 0, 0])
    s.velocity = [0.0, 1.0, 0.0]  # not an array: the checks take the general path
    assert s.is_finite()
    s.acceleration = (0.0, math.inf, 0.0)
    assert not s.is_finite()
    s.acceleration, s.attitude = None, (0.0, 0.0, 0.0, 0.0)
    assert not s.is_finite()  # finite, but a zero quaternion
    r = Reference(position=[1, 2, 3])
    r.jerk = [0.0, 0.0, 0.0]
    assert r.is_finite()
    r.snap = [0.0, math.nan, 0.0]
    assert not r.is_finite()


def _num_derivative(traj, t, h=1e-4):
    a, b = traj.sample(t - h), traj.sample(t + h)
    return [(getattr(b, f) - getattr(a, f)) / (2 * h) for f in ("position", "velocity", "acceleration", "jerk")]


@pytest.mark.parametrize(
    "traj",
    [
        SetpointTrajectory([(0.0, [0, 0, 0]), (1.0, [1, 1, -1]), (11.0, [2, 0, -2])], 2.0, 5, 25.0),
        CircleTrajectory(radius=1.5, period=6.0, laps=1.5, z=-1.0, ramp_s=2.0),
        FigureEightTrajectory(length=2.0, width=1.0, period=8.0, laps=1.0, ramp_s=2.0),
    ],
)
def test_derivatives_are_consistent(traj):
    """velocity .. snap are the time derivatives of position .. jerk (central differences)."""
    for t in np.linspace(0.3, traj.duration - 0.3, 23):
        r = traj.sample(t)
        d = _num_derivative(traj, t)
        for got, want, tol in zip(d, (r.velocity, r.acceleration, r.jerk, r.snap), (1e-6, 1e-5, 1e-4, 1e-3)):
            assert np.allclose(got, want, atol=tol * (1 + np.abs(want).max())), (t, got, want)


def test_setpoint_filter_is_c4_and_reaches_targets():
    traj = SetpointTrajectory([(0.0, [0, 0, 0]), (1.0, [1, 1, -1]), (11.0, [2, 0, -2])], 2.0, 5, 25.0)
    # continuity of x .. x^(4) across the set-point switch at t = 1 and 11
    for ts in (1.0, 11.0):
        a, b = traj.sample(ts - 1e-7), traj.sample(ts + 1e-7)
        for f in ("position", "velocity", "acceleration", "jerk", "snap"):
            assert np.allclose(getattr(a, f), getattr(b, f), atol=1e-4)
    assert np.allclose(traj.sample(10.99).position, [1, 1, -1], atol=2e-3)
    assert np.allclose(traj.sample(25.0).position, [2, 0, -2], atol=1e-4)
    # the filter omega^5/(s+omega)^5 has unit DC gain and no overshoot (critically damped)
    xs = np.array([traj.sample(t).position[0] for t in np.linspace(1, 11, 400)])
    assert xs.max() <= 1.0 + 1e-9 and np.all(np.diff(xs) >= -1e-12)


def test_parametric_paths_start_and_end_at_rest():
    for traj in (CircleTrajectory(), FigureEightTrajectory()):
        for t in (0.0, traj.duration):
            r = traj.sample(t)
            assert np.allclose(r.position[:2], 0.0, atol=1e-9)
            assert np.allclose(r.velocity, 0.0, atol=1e-9) and np.allclose(r.acceleration, 0.0, atol=1e-9)
        mid = traj.sample(traj.duration / 2)
        assert np.linalg.norm(mid.velocity) > 0.1
    c = CircleTrajectory(radius=2.0, period=8.0)
    r = c.sample(c.duration / 2)
    assert np.isclose(np.linalg.norm(r.position[:2] - [-2.0, 0.0]), 2.0)
    assert np.isclose(np.linalg.norm(r.velocity), 2.0 * 2 * np.pi / 8.0)


def test_smooth_move_arrives():
    m = smooth_move([0, 0, 0], [0, 0, -2], 4.0)
    assert np.allclose(m.sample(0).position, 0) and np.allclose(m.sample(0).velocity, 0)
    assert np.allclose(m.sample(4.0).position, [0, 0, -2], atol=0.01)


def test_bad_trajectories_raise():
    with pytest.raises(ValueError):
        SetpointTrajectory([(0.0, [0, 0, 0])], order=3)
    with pytest.raises(ValueError):
        SetpointTrajectory([(1.0, [0, 0, 0])])
    with pytest.raises(ValueError):
        CircleTrajectory(radius=-1)
    assert isinstance(SetpointTrajectory([(0.0, [0, 0, 0])]).sample(-1.0), Reference)


def test_setpoint_filter_closed_form_equals_expm():
    """The closed-form e^{A t} of SetpointTrajectory against scipy's general expm (an independent method)."""
    from scipy.linalg import expm

    tr = SetpointTrajectory(setpoints=[(0.0, np.zeros(3)), (1.0, np.array([1.0, -2.0, 0.5]))], bandwidth=2.5)
    for dt in (0.0, 1e-9, 0.004, 0.37, 3.0, 11.0):
        np.testing.assert_allclose(tr._expm(dt), expm(tr._A * dt), rtol=1e-10, atol=1e-12)
