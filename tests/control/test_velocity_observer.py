"""The velocity observer: learns a velocity bias, is transparent to a consistent estimate, handles bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from offboard.control.velocity_observer import VelocityBiasObserver, VelocityObserverConfig

DT = 0.008  # PX4's LOCAL_POSITION_NED at 125 Hz


def _run(obs: VelocityBiasObserver, p_of_t, v_of_t, seconds: float) -> list[np.ndarray]:
    out = []
    for k in range(int(round(seconds / DT)) + 1):
        t = k * DT
        out.append(obs.update(t, p_of_t(t), v_of_t(t)))
    return out


def test_a_constant_bias_is_learned_and_removed() -> None:
    obs = VelocityBiasObserver(VelocityObserverConfig(bandwidth_rad_s=1.0))
    bias = np.array([0.1, -0.15, 0.05])
    # the vehicle flies 0.3 m/s north; the estimator's velocity is off by `bias`
    true_v = np.array([0.3, 0.0, 0.0])
    out = _run(obs, lambda t: true_v * t, lambda t: true_v + bias, 15.0)
    assert obs.bias == pytest.approx(bias, abs=2e-3)
    assert out[-1] == pytest.approx(true_v, abs=2e-3)
    # second order with w = 1 rad/s, zeta 0.7: 63 % of the bias after about 1.5 s, not at once
    obs2 = VelocityBiasObserver(VelocityObserverConfig(bandwidth_rad_s=1.0))
    for i in range(int(round(1.5 / DT)) + 1):
        obs2.update(i * DT, np.zeros(3), bias)
    frac = obs2.bias / bias
    assert np.all((frac > 0.4) & (frac < 0.85)), frac


def test_transparent_when_position_and_velocity_agree() -> None:
    obs = VelocityBiasObserver(VelocityObserverConfig(bandwidth_rad_s=1.0))
    # a lively manoeuvre: 1 m circles at 1 rad/s plus a climb
    p = lambda t: np.array([math.cos(t), math.sin(t), -0.2 * t])  # noqa: E731
    v = lambda t: np.array([-math.sin(t), math.cos(t), -0.2])  # noqa: E731
    out = _run(obs, p, v, 20.0)
    assert np.max(np.abs(obs.bias)) < 2e-3
    worst = max(float(np.max(np.abs(o - v(k * DT)))) for k, o in enumerate(out))
    assert worst < 2e-3


def test_off_passes_the_velocity_through() -> None:
    obs = VelocityBiasObserver(VelocityObserverConfig())
    assert not obs.config.enabled
    v = np.array([1.0, 2.0, 3.0])
    for k in range(100):
        assert obs.update(k * DT, np.zeros(3), v + 0.5) == pytest.approx(v + 0.5)
    assert obs.correct(v) == pytest.approx(v)
    assert np.all(obs.bias == 0.0)


def test_the_down_axis_has_a_bandwidth_of_its_own() -> None:
    """w 5 rad/s horizontally, 1 rad/s down: after 0.6 s the horizontal bias is learned, the vertical one
    only partly; with the down axis off (0) its velocity passes unchanged and cannot restart the observer."""
    bias = np.array([0.1, -0.1, 0.1])
    fast = VelocityBiasObserver(VelocityObserverConfig(bandwidth_rad_s=5.0, vertical_bandwidth_rad_s=1.0))
    assert fast.config.bandwidths.tolist() == [5.0, 5.0, 1.0]
    for k in range(int(round(0.6 / DT)) + 1):
        fast.update(k * DT, np.zeros(3), bias)
    frac = fast.bias / bias
    assert np.all(frac[:2] > 0.9) and 0.05 < frac[2] < 0.4, frac
    off = VelocityBiasObserver(VelocityObserverConfig(bandwidth_rad_s=2.0, vertical_bandwidth_rad_s=0.0))
    out = _run(off, lambda t: np.zeros(3), lambda t: bias, 20.0)  # down: 0.1 m/s against a fixed position
    assert off.bias[2] == 0.0 and out[-1][2] == pytest.approx(0.1) and off.restarts == 0
    assert off.bias[:2] == pytest.approx(bias[:2], abs=2e-3)
    assert VelocityObserverConfig(vertical_bandwidth_rad_s=1.0).enabled  # the down axis alone


def _at_rest_with(bias: np.ndarray, n: int) -> VelocityBiasObserver:
    """An observer that has seen n samples of a vehicle at rest whose velocity reads ``bias``."""
    obs = VelocityBiasObserver(VelocityObserverConfig(bandwidth_rad_s=1.0))
    for k in range(n):
        obs.update(k * DT, np.zeros(3), bias)
    return obs


def test_nan_stale_and_gaps_change_nothing_or_restart() -> None:
    bias = np.array([0.2, 0.0, 0.0])
    obs = _at_rest_with(bias, 1000)
    b0 = obs.bias.copy()
    nan3 = np.full(3, np.nan)
    out = obs.update(1000 * DT, nan3, bias)  # a NaN position: ignored, the velocity still corrected
    assert np.all(np.isfinite(out)) and obs.bias == pytest.approx(b0)
    obs.update(1001 * DT, np.zeros(3), nan3)
    obs.update(math.nan, np.zeros(3), bias)
    assert np.all(np.isfinite(obs.bias)) and obs.bias == pytest.approx(b0)
    obs.update(500 * DT, np.zeros(3), bias)  # older than the last sample: ignored
    assert obs.bias == pytest.approx(b0)
    # a 2 s gap: the position restarts the observer, the bias is kept
    obs.update(1000 * DT + 2.0, np.array([5.0, 0.0, 0.0]), bias)
    assert obs.x_hat == pytest.approx([5.0, 0.0, 0.0]) and obs.bias == pytest.approx(b0)


def test_a_jump_of_the_estimate_restarts_without_touching_the_bias() -> None:
    """An EKF reset moves the position by 0.5 m at once: that is no velocity bias."""
    bias = np.array([0.0, 0.1, 0.0])
    obs = _at_rest_with(bias, 2000)
    b0 = obs.bias.copy()
    out = [obs.update((2000 + k) * DT, np.array([0.0, 0.0, 0.5]), bias) for k in range(500)]
    assert obs.restarts == 1
    assert np.max(np.abs(np.array(out) - (bias - b0))) < 0.01  # the corrected velocity barely moves


def test_the_bias_is_clamped() -> None:
    obs = VelocityBiasObserver(VelocityObserverConfig(bandwidth_rad_s=2.0, max_bias_mps=0.3))
    for k in range(3000):
        obs.update(k * DT, np.zeros(3), np.array([2.0, -2.0, 0.0]))
    assert obs.bias == pytest.approx([0.3, -0.3, 0.0], abs=1e-9)


@pytest.mark.parametrize("kw", [{"bandwidth_rad_s": -1.0}, {"bandwidth_rad_s": math.nan},
                                {"bandwidth_rad_s": 1.0, "damping": 0.0}, {"max_bias_mps": math.inf},
                                {"vertical_bandwidth_rad_s": -1.0}])
def test_bad_configuration_is_refused(kw) -> None:
    with pytest.raises(ValueError, match="velocity observer"):
        VelocityObserverConfig(**kw)
