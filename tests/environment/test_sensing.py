"""The estimate: latency, sample hold, prediction between fixes, noise and drift statistics,
and seeded noise streams."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem

from drake_vrb.environment.noise import GaussianNoise, NoiseStream
from drake_vrb.environment.sensing import ONBOARD_COMPONENTS, POSITION_COMPONENTS, Channel, SwarmStateSensor

H = 1.0 / 64.0
N = 3


class Truth(LeafSystem):
    """A known true swarm state: component c of quad i at time t is ``i + c + t^2`` (so every
    tick's state differs)."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorOutputPort("state", BasicVector(12 * N), self._calc)

    @staticmethod
    def at(t):
        return np.arange(N)[:, None] + np.arange(12)[None, :] + t * t

    def _calc(self, context, output):
        output.SetFromVector(self.at(context.get_time()).reshape(-1))


def fly(position, onboard, ticks, seed=0):
    """``(times, estimates (T, N, 12))`` of the sensor over ``ticks`` control ticks, sampled
    at each tick as the controller reads it (before the tick's updates)."""
    builder = DiagramBuilder()
    truth = builder.AddSystem(Truth())
    sensor = builder.AddSystem(SwarmStateSensor(N, H, position, onboard, seed=seed))
    builder.Connect(truth.get_output_port(), sensor.get_state_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = sensor.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    sensor.set_initial_state(context, Truth.at(0.0))
    simulator.Initialize()
    estimates = []
    for k in range(ticks):
        if k:  # AdvanceTo(t_k) stops before the updates of t_k: the state every update at t_k reads
            simulator.AdvanceTo(k * H)
        estimates.append(sensor.get_estimated_state_output_port().Eval(context).reshape(N, 12))
    return np.arange(ticks) * H, np.array(estimates)


EXACT_ONBOARD = Channel(ONBOARD_COMPONENTS)


def test_exact_channels_pass_the_truth():
    times, estimates = fly(Channel(POSITION_COMPONENTS), EXACT_ONBOARD, 5)
    np.testing.assert_array_equal(estimates, [Truth.at(t) for t in times])


@pytest.mark.parametrize("delay", [0, 1, 3, 6])
def test_a_held_fix_is_seen_latency_late_and_held_between_fixes(delay):
    """Fixes every 4 ticks, ``delay`` ticks late (shorter and longer than the fix period), no
    noise: at tick k the position is the truth at the last fix tick at or before k - delay (the
    initial state before the first); the onboard part is the truth now."""
    _, estimates = fly(Channel(POSITION_COMPONENTS, 4, delay), EXACT_ONBOARD, 16)
    for k in range(16):
        fix = 4 * ((k - delay) // 4)
        expected = Truth.at(max(fix, 0) * H if k - delay >= 0 else 0.0)
        np.testing.assert_allclose(estimates[k, :, :3], expected[:, :3], atol=1e-12)
        np.testing.assert_allclose(estimates[k, :, 3:], Truth.at(k * H)[:, 3:], atol=1e-12)


def test_a_predicted_fix_is_the_truth_plus_the_latest_arrived_error():
    """Predicted fixes with white noise: the estimate minus the truth now is constant over a fix
    and changes when the next fix arrives (``delay`` ticks after it is taken)."""
    _, estimates = fly(Channel(POSITION_COMPONENTS, 4, 2, noise=(0.1, 0.1, 0.1), predicted=True), EXACT_ONBOARD, 20)
    errors = estimates[:, :, :3] - np.array([Truth.at(k * H)[:, :3] for k in range(20)])
    np.testing.assert_allclose(errors[:2], 0.0, atol=1e-12)  # before the first fix arrives
    for start in range(2, 20, 4):
        block = errors[start:start + 4]
        np.testing.assert_allclose(block, np.broadcast_to(block[0], block.shape), atol=1e-12)
        assert np.all(np.abs(block[0]) > 0)
    assert not np.allclose(errors[2], errors[6])


def test_white_noise_and_drift_have_their_statistics():
    """Position errors over 4000 fixes: the white part's standard deviation (chi statistics,
    relative standard error 1/sqrt(2 n)) and the drift's stationary deviation and lag-one
    correlation exp(-period / drift_time) (a Gauss-Markov process; its n/tau ~ 100
    independent stretches give a few-percent standard error, checked to 25 %)."""
    sigma, drift, tau, ticks = 0.02, 0.1, 0.5, 4000
    _, white = fly(Channel(POSITION_COMPONENTS, 1, 0, noise=(sigma,) * 3), EXACT_ONBOARD, ticks, seed=4)
    truth = np.array([Truth.at(k * H)[:, :3] for k in range(ticks)])
    e = (white[:, :, :3] - truth).reshape(-1)
    assert e.std() == pytest.approx(sigma, rel=4 / math.sqrt(2 * e.size))
    assert abs(e.mean()) < 4 * sigma / math.sqrt(e.size)
    _, drifting = fly(Channel(POSITION_COMPONENTS, 1, 0, drift=(drift,) * 3, drift_time=tau, predicted=True),
                      EXACT_ONBOARD, ticks, seed=5)
    d = drifting[:, :, :3] - truth
    assert d.std() == pytest.approx(drift, rel=0.25)
    lag = np.mean(d[1:] * d[:-1]) / np.mean(d * d)
    assert lag == pytest.approx(math.exp(-H / tau), abs=0.01)


def test_a_common_drift_is_shared_and_an_own_drift_is_not():
    """With only a shared drift every quad's error is the same, of the drift's deviation; with
    both, the error between two quads has only the own drifts' sqrt(2) sigma (the shared
    part cancels) while each quad's error has the sum of both variances."""
    ticks, tau = 3000, 0.5
    truth = np.array([Truth.at(k * H)[:, :3] for k in range(ticks)])
    _, shared = fly(Channel(POSITION_COMPONENTS, 1, 0, drift_time=tau, predicted=True, common_drift=(0.1,) * 3),
                    EXACT_ONBOARD, ticks, seed=6)
    d = shared[:, :, :3] - truth
    np.testing.assert_allclose(d, np.broadcast_to(d[:, :1], d.shape), atol=1e-12)
    assert d.std() == pytest.approx(0.1, rel=0.3)
    _, both = fly(Channel(POSITION_COMPONENTS, 1, 0, drift=(0.03,) * 3, drift_time=tau, predicted=True,
                          common_drift=(0.1,) * 3), EXACT_ONBOARD, ticks, seed=6)
    d = both[:, :, :3] - truth
    assert (d[:, 0] - d[:, 1]).std() == pytest.approx(math.sqrt(2) * 0.03, rel=0.3)
    assert d.std() == pytest.approx(math.hypot(0.1, 0.03), rel=0.3)


def test_onboard_noise_and_a_seed_reproduce_a_run():
    onboard = Channel(ONBOARD_COMPONENTS, noise=(0.004,) * 3 + (0.05,) * 3 + (0.004,) * 3)
    _, a = fly(Channel(POSITION_COMPONENTS), onboard, 10, seed=7)
    _, b = fly(Channel(POSITION_COMPONENTS), onboard, 10, seed=7)
    _, c = fly(Channel(POSITION_COMPONENTS), onboard, 10, seed=8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    error = a - np.array([Truth.at(k * H) for k in range(10)])
    np.testing.assert_array_equal(error[:, :, :3], 0.0)  # the position channel is exact
    assert 0.02 < np.abs(error[:, :, 6:9]).mean() < 0.08  # 0.05 m/s: mean |e| = 0.8 sigma


def test_noise_streams_are_functions_of_the_tick():
    """Any order, any block: tick k's samples are the same; streams and seeds differ; the
    samples are standard normal (moments within 4 standard errors)."""
    stream = NoiseStream(3, 1, 1000)
    later = stream.samples(stream.block_ticks + 5).copy()
    first = stream.samples(2).copy()
    np.testing.assert_array_equal(NoiseStream(3, 1, 1000).samples(2), first)
    np.testing.assert_array_equal(stream.samples(stream.block_ticks + 5), later)
    assert not np.allclose(NoiseStream(3, 2, 1000).samples(2), first)
    assert not np.allclose(NoiseStream(4, 1, 1000).samples(2), first)
    samples = np.concatenate([stream.samples(k) for k in range(200)])
    assert abs(samples.mean()) < 4 / math.sqrt(samples.size)
    assert samples.var() == pytest.approx(1.0, abs=4 * math.sqrt(2 / samples.size))


def test_gaussian_noise_holds_a_tick():
    source = GaussianNoise(4, 0.125, 1, 2)
    context = source.CreateDefaultContext()
    context.SetTime(0.3)
    np.testing.assert_array_equal(source.get_noise_output_port().Eval(context), NoiseStream(1, 2, 4).samples(2))


def test_channels_are_checked():
    with pytest.raises(ValueError, match="consecutive"):
        Channel((0, 2, 3))
    with pytest.raises(ValueError, match="non-negative"):
        Channel(POSITION_COMPONENTS, noise=(-1.0, 0, 0))
    with pytest.raises(ValueError, match="drift_time"):
        Channel(POSITION_COMPONENTS, drift=(0.1, 0, 0), drift_time=0.0)
