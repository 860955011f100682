"""Endogenous transformation: finite-difference checks and an open-loop flight on Drake's plant."""

import numpy as np
import pytest
from pydrake.examples import QuadrotorPlant
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import ResetIntegratorFromFlags, Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.quadrotor.flatness import flat_to_reference, flat_to_reference_jets, flat_to_state_and_input
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import quadrotor_derivatives

PRESETS = {"drake_default": QuadrotorParams.drake_default(),
           "crazyflie": QuadrotorParams.crazyflie()}
FULL_INERTIA = QuadrotorParams(mass=1.3, arm_length=0.21,
                               inertia=((0.011, 0.0004, -0.0002), (0.0004, 0.013, 0.0003),
                                        (-0.0002, 0.0003, 0.021)),
                               force_constant=1.7, moment_constant=0.031, max_rotor_thrust=8.0)


class SinusoidTrajectory:
    """Flat outputs of N quads as sums of sinusoids (exact derivatives to any order).

    component(t) = offset + sum_j amp_j sin(freq_j t + phase_j), for [x, y, z, yaw].
    """

    def __init__(self, amplitudes, frequencies, phases, offsets):
        self.amp = np.asarray(amplitudes, float)   # (N, 4, J)
        self.freq = np.asarray(frequencies, float)
        self.phase = np.asarray(phases, float)
        self.offsets = np.asarray(offsets, float)  # (N, 4)

    def __call__(self, t):
        k = np.arange(5)[None, :, None, None]
        terms = (self.amp[:, None] * self.freq[:, None] ** k
                 * np.sin(self.freq[:, None] * t + self.phase[:, None] + k * np.pi / 2))
        flat = terms.sum(axis=-1)  # (N, 5, 4)
        flat[:, 0] += self.offsets
        return flat


def aggressive_trajectory(n=1, seed=0):
    rng = np.random.default_rng(seed)
    amp = np.array([[0.8, 0.3], [0.6, 0.2], [0.3, 0.1], [0.8, 0.4]])[None] * rng.uniform(0.9, 1.1, (n, 4, 2))
    freq = np.array([[2.2, 3.1], [2.6, 3.7], [1.9, 2.9], [1.3, 2.3]])[None] * np.ones((n, 1, 1))
    phase = rng.uniform(0, 2 * np.pi, (n, 4, 2))
    offsets = np.column_stack([rng.normal(size=(n, 2)), 1.5 + np.zeros(n), rng.normal(size=n)])
    return SinusoidTrajectory(amp, freq, phase, offsets)


def peak_acceleration(trajectory, duration, samples=2001):
    return max(np.linalg.norm(trajectory(t)[:, 2, :3], axis=1).max()
               for t in np.linspace(0, duration, samples))


@pytest.mark.parametrize("params", [PRESETS["drake_default"], FULL_INERTIA],
                         ids=["drake_default", "full_inertia"])
def test_fast_path_equals_generic_jets(params):
    trajectory = aggressive_trajectory(6, seed=1)
    for t in (0.0, 0.77, 1.9):
        a = flat_to_reference(trajectory(t), params)
        b = flat_to_reference_jets(trajectory(t), params)
        for name in a._fields:
            assert np.allclose(getattr(a, name), getattr(b, name), rtol=1e-12, atol=1e-12), name


@pytest.mark.parametrize("preset", PRESETS)
def test_rates_against_finite_differences(preset):
    params = PRESETS[preset]
    trajectory = aggressive_trajectory(4, seed=2)
    h = 1e-5
    t0 = 0.61
    times = t0 + h * np.arange(-2, 3)
    states, inputs = zip(*(flat_to_state_and_input(trajectory(t), params) for t in times))
    states = np.array(states)            # (5, N, 12)
    state, rotors = states[2], inputs[2]
    # Central differences (4th order) of the returned Euler angles and positions.
    def d(x):
        return (x[0] - 8 * x[1] + 8 * x[3] - x[4]) / (12 * h)
    assert np.allclose(d(states[:, :, 3:6]), state[:, 9:12], rtol=1e-7, atol=1e-7)
    assert np.allclose(d(states[:, :, 0:3]), state[:, 6:9], rtol=1e-8, atol=1e-8)
    # Yaw is the commanded yaw.
    assert np.allclose(state[:, 5], trajectory(t0)[:, 0, 3], rtol=0, atol=1e-12)
    # Body rates against R^T dR/dt, R built by Drake from the returned Euler angles.
    ref = flat_to_reference(trajectory(t0), params)
    for i in range(len(state)):
        R = [RotationMatrix(RollPitchYaw(s[i, 3:6])).matrix() for s in states]
        W = R[2].T @ d(np.array(R))
        assert np.allclose(W, -W.T, atol=1e-7)
        assert np.allclose([W[2, 1], W[0, 2], W[1, 0]], ref.body_rate[i], rtol=1e-7, atol=1e-7)
        assert np.allclose(R[2], ref.rotation[i], atol=1e-14)
    # Body angular acceleration against differences of the body rates.
    rates = np.array([flat_to_reference(trajectory(t), params).body_rate for t in times])
    assert np.allclose(d(rates), ref.body_rate_dot, rtol=1e-6, atol=1e-6)
    assert np.abs(ref.body_rate_dot).max() > 1.0  # the check is not vacuous
    # Drake's dynamics driven by the returned input reproduce the trajectory's derivatives.
    xdot = quadrotor_derivatives(state, rotors, params)
    assert np.allclose(xdot[:, 6:9], trajectory(t0)[:, 2, :3], rtol=1e-10, atol=1e-10)
    assert np.allclose(xdot[:, 9:12], d(states[:, :, 9:12]), rtol=1e-6, atol=1e-6)


def test_bad_flat_outputs():
    params = PRESETS["drake_default"]
    with pytest.raises(ValueError, match=r"\(N, 5, 4\)"):
        flat_to_reference(np.zeros((2, 4, 4)), params)
    flat = np.zeros((3, 5, 4))
    flat[1, 2, 2] = -params.gravity  # free fall
    with pytest.raises(ValueError, match=r"free fall\) for quads \[1\]"):
        flat_to_reference(flat, params)
    flat[1, 2, 2] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        flat_to_reference(flat, params)


def test_array_likes_are_read_as_floats():
    """Nested lists and integer arrays are flat outputs too: the same reference as the float
    array (the same arithmetic on the same values, so exactly)."""
    params = PRESETS["drake_default"]
    flat = np.zeros((2, 5, 4), dtype=int)
    flat[:, 0] = [[1, 2, 3, 0], [-4, 0, 2, 1]]
    flat[:, 2, 0] = [2, -1]
    expected = flat_to_reference(flat.astype(float), params)
    for given in (flat, flat.tolist()):
        got = flat_to_reference(given, params)
        for name in expected._fields:
            np.testing.assert_array_equal(getattr(got, name), getattr(expected, name), err_msg=name)


class FeedForwardSource(LeafSystem):
    """Rotor thrusts of flat_to_state_and_input evaluated at the context time."""

    def __init__(self, trajectory, params):
        super().__init__()
        self._trajectory, self._params = trajectory, params
        self.DeclareVectorOutputPort("rotor_thrusts", 4, self._calc)

    def _calc(self, context, output):
        _, rotors = flat_to_state_and_input(self._trajectory(context.get_time()), self._params)
        output.SetFromVector(rotors[0])


@pytest.mark.parametrize("preset", PRESETS)
def test_open_loop_feed_forward_flies_drakes_plant(preset):
    params = PRESETS[preset]
    trajectory = aggressive_trajectory(1, seed=3)
    duration = 2.0
    assert peak_acceleration(trajectory, duration) >= 5.0
    builder = DiagramBuilder()
    plant = builder.AddSystem(QuadrotorPlant(params.mass, params.arm_length, params.inertia_matrix,
                                             params.force_constant, params.moment_constant))
    source = builder.AddSystem(FeedForwardSource(trajectory, params))
    builder.Connect(source.get_output_port(0), plant.get_input_port(0))
    log = LogVectorOutput(plant.get_output_port(0), builder, publish_period=1.0 / 64)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    ResetIntegratorFromFlags(simulator, "runge_kutta5", 0.01)
    simulator.get_mutable_integrator().set_target_accuracy(1e-8)
    context = simulator.get_mutable_context()
    x0, _ = flat_to_state_and_input(trajectory(0.0), params)
    plant.GetMyMutableContextFromRoot(context).SetContinuousState(x0[0])
    simulator.AdvanceTo(duration)
    data = log.FindLog(context)
    errors = [np.linalg.norm(x[:3] - trajectory(t)[0, 0, :3])
              for t, x in zip(data.sample_times(), data.data().T)]
    assert data.sample_times()[-1] == pytest.approx(duration)
    print("open-loop max error", max(errors))
    assert max(errors) < 1e-3, max(errors)
