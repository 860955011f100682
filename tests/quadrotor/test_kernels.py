"""The compiled kernels against their numpy originals (drake_vrb.quadrotor.kernels).

Both evaluate the same formulas in another order (and numpy's sin and cos may differ from
libm's by an ulp or two), so their results differ by round-off: a few ulp of each quantity's
magnitude per operation that feeds it. The tolerances below (1e-13 of a state, 1e-12 of a
thrust: hundreds of ulp) follow from that, not from one CPU's sums."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_vrb.math import compiled
from drake_vrb.quadrotor.controller import FlatnessController, FlightFault, controller_step, controller_step_compiled
from drake_vrb.quadrotor.flatness import flat_to_reference
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant, rk4_step, rk4_step_compiled
from drake_vrb.quadrotor.se3 import ControllerGains, allocation_inverse, se3_control

PRESETS = [QuadrotorParams.drake_default(), QuadrotorParams.crazyflie()]


def random_flight(params, n, rng):
    """Flat references near hover (some aggressive) and states near them."""
    flat = rng.normal(size=(n, 5, 4)) * np.array([3.0, 1.0, 2.0, 5.0, 10.0])[:, None]
    flat[:, 0, 3] = rng.uniform(-np.pi, np.pi, n)
    state = np.zeros((n, 12))
    state[:, :3] = flat[:, 0, :3] + rng.normal(scale=0.05, size=(n, 3))
    state[:, 3:6] = rng.normal(scale=0.3, size=(n, 3))
    state[:, 5] += flat[:, 0, 3]
    state[:, 6:] = rng.normal(scale=0.5, size=(n, 6))
    return flat, state


@pytest.mark.parametrize("params", PRESETS, ids=["drake", "crazyflie"])
def test_rk4_kernel_equals_numpy_step(params):
    """One RK4 step: x + h/6 (k1 + 2 k2 + 2 k3 + k4) off by a few ulp of |x| (~10) and of h |k|,
    well inside 1e-13 (1 + |x|). With the kernels off both calls run the same numpy code on the
    same inputs, hence the same bits on any CPU."""
    rng = np.random.default_rng(1)
    _, state = random_flight(params, 300, rng)
    u = rng.uniform(0.0, params.max_rotor_thrust, (300, 4))
    for h in (1 / 64, 1 / 512):
        with compiled.use_kernels(True):
            fast = rk4_step_compiled(state, u, params, h)
        np.testing.assert_allclose(fast, rk4_step(state, u, params, h), rtol=1e-13, atol=1e-13)
        with compiled.use_kernels(False):
            np.testing.assert_array_equal(rk4_step_compiled(state, u, params, h), rk4_step(state, u, params, h))


@pytest.mark.parametrize("params", PRESETS, ids=["drake", "crazyflie"])
def test_controller_kernel_equals_numpy_step(params):
    """Rotor commands to 1e-12 of the largest thrust (round-off of ~100 operations). The clamp
    decisions agree because no unclamped command lies within 1e-9 of a rotor limit (asserted);
    ``weak`` is the same expression of the same inputs on both paths."""
    rng = np.random.default_rng(2)
    gains = ControllerGains(kp=[5.0, 6.0, 14.0])
    flat, state = random_flight(params, 400, rng)
    flat[:200, 2:] *= 0.05  # gentle half: mostly unclamped; the rest saturates some rotors
    with compiled.use_kernels(True):
        u_fast, clamped_fast, weak_fast = controller_step_compiled(flat, state, params, gains)
    u, clamped, weak = controller_step(flat, state, params, gains)
    unclamped = allocation_inverse(params) @ se3_control(state, flat_to_reference(flat, params), params, gains).T
    assert np.minimum(np.abs(unclamped), np.abs(unclamped - params.max_rotor_thrust)).min() > 1e-9
    assert 0 < clamped.sum() < len(clamped)
    np.testing.assert_array_equal(clamped_fast, clamped)
    np.testing.assert_array_equal(weak_fast, weak)
    np.testing.assert_allclose(u_fast, u, rtol=1e-12, atol=1e-12 * params.max_rotor_thrust)


def test_controller_kernel_refuses_as_numpy_does():
    params = QuadrotorParams.drake_default()
    flat, state = random_flight(params, 10, np.random.default_rng(3))
    flat[4, 2, :3] = [0.0, 0.0, -params.gravity]  # free fall: attitude undefined
    with compiled.use_kernels(True), pytest.raises(FlightFault, match=r"free fall\) for quads \[4\]"):
        controller_step_compiled(flat, state, params, ControllerGains())
    flat[4, 2, :3] = 0.0
    flat[7, 0, 0] = np.nan
    with compiled.use_kernels(True), pytest.raises(FlightFault, match=r"non-finite values for quads \[7\]"):
        controller_step_compiled(flat, state, params, ControllerGains())


def test_full_inertia_takes_the_numpy_path():
    """The kernels cover diagonal inertia only: a full one runs the numpy code, the very same
    calls as the reference here, so the bits agree on any CPU."""
    base = QuadrotorParams.drake_default()
    params = QuadrotorParams(inertia=((0.0015, 1e-4, 0.0), (1e-4, 0.0025, 0.0), (0.0, 0.0, 0.0035)))
    assert base.inertia != params.inertia
    flat, state = random_flight(params, 20, np.random.default_rng(4))
    u = np.full((20, 4), params.hover_rotor_thrust)
    with compiled.use_kernels(True):
        np.testing.assert_array_equal(rk4_step_compiled(state, u, params, 0.01), rk4_step(state, u, params, 0.01))
        fast = controller_step_compiled(flat, state, params, ControllerGains())
    np.testing.assert_array_equal(fast[0], controller_step(flat, state, params, ControllerGains())[0])


def test_systems_fly_the_same_with_and_without_kernels(kernels):
    """A closed loop (continuous controller + RK4 plant, as the swarm diagram's fast path) over
    200 steps from scattered starts: with either setting the states stay within round-off of a
    pure-numpy reference run. The loop is stable, so per-step differences (~1e-15 of |x| ~ 5)
    add up at most over the 200 steps: 1e-11 leaves a factor of ten. A rotor clamped on one
    path and not the other changes nothing beyond round-off (clipping is continuous)."""
    n, h = 30, 1 / 128
    params = QuadrotorParams.drake_default()
    rng = np.random.default_rng(5)
    flat = np.zeros((n, 5, 4))
    flat[:, 0, :3] = rng.uniform(-5, 5, (n, 3))

    start = np.zeros((n, 12))
    start[:, :3] = flat[:, 0, :3] + rng.normal(scale=0.5, size=(n, 3))

    def fly():
        builder = DiagramBuilder()
        source = builder.AddSystem(ConstantVectorSource(flat.reshape(-1)))
        controller = builder.AddSystem(FlatnessController(n, params, saturation_sample_period=h))
        plant = builder.AddSystem(SwarmQuadrotorPlant(n, params, time_step=h))
        builder.Connect(source.get_output_port(), controller.get_flat_reference_input_port())
        builder.Connect(plant.get_state_output_port(), controller.get_state_input_port())
        builder.Connect(controller.get_rotor_thrusts_output_port(), plant.get_rotor_thrusts_input_port())
        diagram = builder.Build()
        simulator = Simulator(diagram)
        plant.set_swarm_state(plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), start)
        simulator.AdvanceTo(200 * h)
        return plant.swarm_state(plant.GetMyContextFromRoot(simulator.get_context()))

    flown = fly()
    with compiled.use_kernels(False):
        reference = fly()
    np.testing.assert_allclose(flown, reference, rtol=0, atol=1e-11)
    # and it flew: halfway to the targets from 0.5 m off
    assert np.abs(flown[:, :3] - flat[:, 0, :3]).max() < 0.5 * np.abs(start[:, :3] - flat[:, 0, :3]).max()
