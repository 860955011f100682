"""The tracking tube: the sampled error loop, its peak-to-peak gains, the two-level disturbance
bound, the white-noise response, and the tube of the presets."""

import math

import numpy as np
import pytest

from drake_vrb.environment.config import DisturbanceConfig, EnvironmentConfig, resolve_environment
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.se3 import ControllerGains
from drake_vrb.safety.filter import SafetyParams
from drake_vrb.safety.tube import (
    WINDOW,
    axis_loop,
    disturbance_gains,
    noise_rms,
    peak_gain,
    tracking_tube,
)

H = 1.0 / 64.0
KP, KV = 6.5, 4.0


def errors(A, B, inputs):
    """Position errors of the loop ``(A, B)`` from rest under the input sequence."""
    x, out = np.zeros(2), []
    for u in inputs:
        x = A @ x + B[:, 0] * u
        out.append(x[0])
    return np.array(out)


def test_the_sampled_loop_is_the_double_integrator_under_held_feedback():
    """One tick of ``axis_loop`` is the exact solution of e'' = u held over the tick with
    u = -kp e - kv e' + d sampled at the tick's start (checked against a fine Euler
    integration, whose error is O(step))."""
    A, B = axis_loop(KP, KV, H)
    x, d = np.array([0.3, -0.2]), 0.7
    u = -KP * x[0] - KV * x[1] + d
    fine = x.copy()
    for _ in range(10000):
        fine = fine + (H / 10000) * np.array([fine[1], u])
    np.testing.assert_allclose(A @ x + B[:, 0] * d, fine, atol=1e-5)


def test_the_peak_gain_is_reached_by_the_worst_input():
    """The l1 norm is attained by the input that follows the sign of the impulse response
    backwards in time (truncated at the loop's horizon, whose tail is below 1e-9)."""
    A, B = axis_loop(KP, KV, H)
    gain = peak_gain(A, B, H)
    response = errors(A, B, np.r_[1.0, np.zeros(4000)])
    worst = np.sign(response[::-1])
    assert errors(A, B, worst)[-1] == pytest.approx(gain, rel=1e-6)
    rng = np.random.default_rng(0)
    for _ in range(20):
        assert np.max(np.abs(errors(A, B, rng.uniform(-1, 1, 2000)))) <= gain


def test_the_two_level_bound_holds_for_spikes_and_steady_pushes():
    """Random disturbances with samples within d_peak and every WINDOW average within d_mean
    (spikes on a slow push) never take the error past G_peak d_peak + G_mean d_mean; a
    steady push at d_mean reaches d_mean / kp, within the bound; spikes of zero mean cost
    far less than their peak times the l1 gain."""
    A, B = axis_loop(KP, KV, H)
    g_peak, g_mean = disturbance_gains(A, B, H)
    window = int(round(WINDOW / H))
    rng = np.random.default_rng(1)
    d_peak, d_mean = 3.0, 1.0
    for _ in range(30):
        # a push held over each window (its averages within d_mean), plus alternating spikes
        # (every window of them sums to zero; window is even) up to the peak
        slow = np.repeat(rng.uniform(-d_mean, d_mean, 200), window)
        spikes = (d_peak - d_mean) * rng.choice([-1.0, 1.0]) * (-1.0) ** np.arange(slow.size)
        d = slow + spikes
        assert np.abs(np.convolve(d, np.ones(window) / window, mode="valid")).max() <= d_mean + 1e-12
        assert np.max(np.abs(errors(A, B, d))) <= g_peak * d_peak + g_mean * d_mean
    steady = errors(A, B, np.full(3000, d_mean))
    assert steady[-1] == pytest.approx(d_mean / KP, rel=1e-6)
    assert steady[-1] <= g_peak * d_mean + g_mean * d_mean
    assert g_peak < 0.3 * peak_gain(A, B, H)


def test_the_noise_response_has_the_computed_deviation():
    """White draws held for 8 ticks (a GNSS fix) through kp B: the simulated error's standard
    deviation (40000 ticks, about 5000 independent draws: a few-percent standard error,
    checked to 10 %) matches the Lyapunov figure at the worst phase."""
    A, B = axis_loop(KP, KV, H)
    sigma, hold = 0.02, 8
    rng = np.random.default_rng(2)
    draws = np.repeat(rng.standard_normal(5000) * sigma, hold)
    e = errors(A, KP * B, draws)[1000:]
    predicted = noise_rms(A, KP * B, sigma, hold)
    assert e.std() == pytest.approx(predicted, rel=0.1)
    assert noise_rms(A, B, 0.0) == 0.0


def resolved(preset, **changes):
    params = QuadrotorParams.drake_default()
    env, _ = resolve_environment(EnvironmentConfig(preset=preset, **changes), "drake_default", params, 3.0, H, 5)
    return env, params


@pytest.mark.parametrize("preset", ["ideal", "indoor_mocap", "outdoor_gps"])
def test_the_tube_of_each_preset(preset):
    """Ideal: a tube within the default allowances (the separation and margin unchanged);
    the real-world presets widen the separation to 2 R + 2 rho; the tube to obstacles holds
    the drift every quad shares, which the pair's leaves out."""
    env, params = resolved(preset)
    safety = SafetyParams()
    tube = tracking_tube(env, ControllerGains(), safety, params, H, 0.6)
    assert tube.obstacle >= tube.pair > 0.0
    if preset == "ideal":
        assert tube.separation == 0.6 and tube.margin == params.radius + safety.obstacle_margin
    else:
        assert tube.separation == pytest.approx(2 * params.radius + 2 * tube.pair)
        assert tube.margin == pytest.approx(params.radius + tube.obstacle)
    if preset == "outdoor_gps":
        assert tube.obstacle - tube.pair > 0.3   # 4 sigma of a 0.1-0.15 m shared drift
    else:
        assert tube.obstacle == pytest.approx(tube.pair)


def test_the_tube_grows_with_the_disturbance_and_the_drift():
    env, params = resolved("indoor_mocap")
    base = tracking_tube(env, ControllerGains(), SafetyParams(), params, H, 0.6)
    pushed, _ = resolved("indoor_mocap", disturbance=DisturbanceConfig(peak=[4.0, 4.0], mean=[2.0, 2.0]))
    assert tracking_tube(pushed, ControllerGains(), SafetyParams(), params, H, 0.6).pair > base.pair
    steady = pushed.disturbance.mean[0] / KP
    assert tracking_tube(pushed, ControllerGains(), SafetyParams(), params, H, 0.6).terms["disturbance"] > steady
    assert math.isclose(base.terms["noise"], tracking_tube(env, ControllerGains(), SafetyParams(), params, H,
                                                           0.6).terms["noise"])
