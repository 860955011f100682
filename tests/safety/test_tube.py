"""The tracking tube: the sampled error loop, its peak-to-peak gains, the two-level disturbance
bound, the white-noise response, and the tube of the presets."""

import dataclasses
import math
import warnings

import numpy as np
import pytest
from scipy.optimize import brentq

from drake_vrb.environment.config import DisturbanceConfig, EnvironmentConfig, resolve_environment
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.se3 import ControllerGains
from drake_vrb.safety.filter import BRAKE_PEAK, SafetyParams
from drake_vrb.safety.tube import (
    HORIZON,
    WINDOW,
    axis_loop,
    disturbance_gains,
    noise_rms,
    peak_gain,
    peak_gain_of,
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


# Per preset, README.md's table (Drake's default quadrotor, default gains): the tube between
# quads and to obstacles (cm), the separation S and the margin M (m) -- and with the stiffer
# gains kp 15, kv 9 on every axis, the tube between quads (cm).
README_TUBES = {"ideal": (3.8, 3.8, 0.6, 0.325, None), "indoor_mocap": (58, 58, 1.61, 0.80, 31),
                "outdoor_gps": (108, 166, 2.62, 1.89, 66)}


@pytest.mark.parametrize("preset", list(README_TUBES))
def test_the_tube_of_each_preset_is_the_readmes(preset):
    """The README's figures, each to half a unit of its last printed digit."""
    pair, obstacle, separation, margin, stiff = README_TUBES[preset]
    env, params = resolved(preset)
    tube = tracking_tube(env, ControllerGains(), SafetyParams(), params, H, 0.6)
    half = 0.05 if preset == "ideal" else 0.5
    assert 100 * tube.pair == pytest.approx(pair, abs=half)
    assert 100 * tube.obstacle == pytest.approx(obstacle, abs=half)
    assert tube.separation == pytest.approx(separation, abs=0.005)
    assert tube.margin == pytest.approx(margin, abs=0.0005 if preset == "ideal" else 0.005)
    if stiff is not None:
        gains = ControllerGains(kp=[15.0] * 3, kv=[9.0] * 3)
        assert 100 * tracking_tube(env, gains, SafetyParams(), params, H, 0.6).pair == pytest.approx(stiff, abs=0.5)


def test_the_estimate_bound_is_four_sigmas_of_the_drift_and_the_fixs_age_at_the_certified_speed():
    """Module docstring: four standard deviations of the drift per axis (horizontal: of the
    xy pair's norm), to obstacles with the drift every quad shares, plus the age of a fix --
    latency plus its period held, less the tick that reads it -- times the fastest speed the
    layer certifies (``SafetyParams.certifiable_speed``; vertically the smaller of the box's up
    and down over the brake's peak, BRAKE_PEAK brake_rate). Indoors a fix is 1 tick old and
    has no drift; outdoors the fix is predicted (no age) and drifts."""
    safety = SafetyParams()
    for preset, age in (("indoor_mocap", H), ("outdoor_gps", 0.0)):
        env, params = resolved(preset)
        tube = tracking_tube(env, ControllerGains(), safety, params, H, 0.6)
        speed = safety.certifiable_speed(params)
        vertical = min(safety.acceleration_box(params)[1:]) / (BRAKE_PEAK * safety.brake_rate)
        p = env.sensing.position
        for name, drifts in (("pair", [p.drift]), ("obstacle", [p.drift, p.common_drift])):
            sigma = np.sqrt(np.sum(np.square(drifts), axis=0))
            expected = (4 * math.hypot(sigma[0], sigma[1]) + age * speed, 4 * sigma[2] + age * vertical)
            np.testing.assert_allclose(tube.estimate[name], expected, rtol=1e-12)
    env, params = resolved("outdoor_gps")
    held = dataclasses.replace(env, sensing=dataclasses.replace(
        env.sensing, position=dataclasses.replace(env.sensing.position, predicted=False)))
    tube = tracking_tube(held, ControllerGains(), safety, params, H, 0.6)
    # a 1/8 s fix used 1/8 s late: 8 ticks of latency and 8 held, read on the first
    age = (8 + 8 - 1) * H
    assert tube.estimate["pair"][0] == pytest.approx(4 * math.hypot(0.03, 0.03) + age * speed, rel=1e-12)


def test_a_repeated_pole_takes_the_step_by_step_response():
    """Gains for which the sampled loop's two poles coincide (its eigenvectors are parallel,
    the eigenvalue route is ill-conditioned): the l1 gain is that of the response simulated
    tick by tick (summed over HORIZON, the tail beyond 1e-12 of it), and a held unit input
    settles at 1 / kp."""
    def discriminant(kv):
        A, _ = axis_loop(KP, kv, H)
        return np.trace(A) ** 2 - 4 * np.linalg.det(A)
    kv = brentq(discriminant, 2 * math.sqrt(KP) - 1.0, 2 * math.sqrt(KP) + 1.0, xtol=1e-15)
    A, B = axis_loop(KP, kv, H)
    assert np.linalg.cond(np.linalg.eig(A)[1]) > 1e6
    response = errors(A, B, np.r_[1.0, np.zeros(int(HORIZON / H) - 1)])
    assert peak_gain(A, B, H) == pytest.approx(np.abs(response).sum(), rel=1e-9)
    assert errors(A, B, np.ones(int(HORIZON / H)))[-1] == pytest.approx(1.0 / KP, rel=1e-9)


def test_different_loops_on_two_axes_combine_by_the_root_sum_of_squares():
    """A vector's l1 gain (``peak_gain_of``): the loop's own when every axis has the same loop
    (it acts on the vector's norm), the root sum of squares of the axes' gains when they differ."""
    loops = [axis_loop(KP, KV, H), axis_loop(KP, KV, H), axis_loop(15.0, 9.0, H)]
    gains = [peak_gain(A, B, H) for A, B in loops]
    assert peak_gain_of(loops, (0, 1), H) == gains[0]
    assert peak_gain_of(loops, (1, 2), H) == pytest.approx(math.hypot(gains[1], gains[2]), rel=1e-15)
    assert gains[2] < 0.5 * gains[0]


def test_a_mean_window_shorter_than_a_tick_holds_one_sample():
    """Averages over less than a tick are single samples: the bound is that of a one-tick window
    (every sample within d_mean): its peak gain is 0, its mean gain (summed by parts) at least
    the l1 gain."""
    A, B = axis_loop(KP, KV, H)
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # (no division by a window of zero ticks)
        short, one = disturbance_gains(A, B, H, window=0.4 * H), disturbance_gains(A, B, H, window=H)
    assert short == one and one[0] == 0.0 and one[1] >= peak_gain(A, B, H)


def impulse_response(A, B, steps):
    """``g_k``: the position error k ticks after a unit input at tick 0, simulated tick by tick."""
    return np.r_[0.0, errors(A, B, np.r_[1.0, np.zeros(steps - 2)])]


@pytest.mark.parametrize("window", [WINDOW, 3 * H, H])
def test_the_disturbance_gains_are_the_sum_by_parts_of_the_simulated_response(window):
    """Module docstring: e = sum_m (g_(m-1) - g_m) S_m with |S_m| <= (m - r) d_mean + r d_peak,
    r = m mod (window's ticks) the samples beyond whole windows; so G_peak = sum |g_(m-1) - g_m| r
    and G_mean = sum |g_(m-1) - g_m| (m - r), here from the response simulated tick by tick (its
    round-off is far below the 1e-9 allowed)."""
    A, B = axis_loop(KP, KV, H)
    g = impulse_response(A, B, int(HORIZON / H))[1:]
    steps = np.abs(np.diff(np.r_[g, 0.0]))
    m = np.arange(1, g.size + 1)
    r = m % int(round(window / H))
    g_peak, g_mean = disturbance_gains(A, B, H, window)
    assert g_peak == pytest.approx(np.sum(steps * r), rel=1e-9, abs=1e-15)
    assert g_mean == pytest.approx(np.sum(steps * (m - r)), rel=1e-9)


@pytest.mark.parametrize("hold", [1, 3, 8])
def test_the_noise_deviation_is_the_exact_sum_over_past_draws(hold):
    """The error's variance ``phase`` ticks into a draw is sigma^2 times the sum, over the draws
    before, of the squared response to a unit draw held ``hold`` ticks (independent draws),
    summed over 60 s (its tail is below 1e-20); noise_rms is its square root at the worst phase,
    to 1e-9 (round-off of the two computations)."""
    A, B = axis_loop(KP, KV, H)
    sigma = 0.03
    held = errors(A, KP * B, np.r_[np.ones(hold), np.zeros(int(HORIZON / H))])
    worst = max(np.sum(held[phase::hold] ** 2) for phase in range(hold))
    assert noise_rms(A, KP * B, sigma, hold) == pytest.approx(sigma * math.sqrt(worst), rel=1e-9)


def test_the_description_names_every_part_that_shows_at_a_millimetre():
    """``describe``: the radii in cm to one decimal, the pair radius's parts among them -- each
    part that prints as at least 0.1 cm, none that would print as 0.0."""
    env, params = resolved("indoor_mocap")
    tube = tracking_tube(env, ControllerGains(), SafetyParams(), params, H, 0.6)
    assert tube.describe() == (f"tracking tube {100 * tube.pair:.1f} cm between quads (disturbance "
                               f"{100 * tube.terms['disturbance']:.1f}, estimate {100 * tube.terms['estimate']:.1f}, "
                               f"noise {100 * tube.terms['noise']:.1f} cm), {100 * tube.obstacle:.1f} cm to obstacles")
    small = dataclasses.replace(tube, terms={"disturbance": 0.3, "estimate": 0.0007, "noise": 0.0004})
    assert "estimate 0.1" in small.describe() and "noise" not in small.describe()
    ideal = dataclasses.replace(small, terms={"disturbance": 0.0, "estimate": 0.0, "noise": 0.0})
    assert "(" not in ideal.describe()
