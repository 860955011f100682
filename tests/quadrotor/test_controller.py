"""Closed-loop flights: FlatnessController with Drake's QuadrotorPlant and the swarm plant."""

import numpy as np
import pytest
from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, InitializeAutoDiff
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.math.layouts import DEFAULT_PERIOD
from drake_vrb.quadrotor.controller import (
    FlatnessController,
    FlatnessController_,
    FlatTrajectorySource,
    FlightFault,
    connect_drake_plants,
    controller_step,
)
from drake_vrb.quadrotor.flatness import flat_to_reference, flat_to_state_and_input
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant, hover_state
from drake_vrb.quadrotor.se3 import ControllerGains, allocate_rotors, se3_control


class FigureEight:
    """x = A sin(w t), y = B sin(2 w t), z = 1 + C sin(w t), yaw = Y sin(w t), per quad offsets."""

    def __init__(self, offsets, w=2.5, A=1.0, B=0.3, C=0.2, Y=0.5):
        self.offsets = np.atleast_2d(offsets)
        self.w, self.A, self.B, self.C, self.Y = w, A, B, C, Y

    def __call__(self, t):
        k = np.arange(5)
        s1 = self.w ** k * np.sin(self.w * t + k * np.pi / 2)
        s2 = (2 * self.w) ** k * np.sin(2 * self.w * t + k * np.pi / 2)
        jet = np.stack([self.A * s1, self.B * s2, self.C * s1, self.Y * s1], axis=1)
        flat = np.repeat(jet[None], len(self.offsets), axis=0)
        flat[:, 0, :3] += self.offsets
        flat[:, 0, 2] += 1.0
        return flat

    def peak_acceleration(self, duration):
        return max(np.linalg.norm(self(t)[:, 2, :3], axis=1).max()
                   for t in np.linspace(0, duration, 2001))


def fly(trajectory, params, num_quads, initial_offset, duration, period, swarm_plant=False,
        plant_time_step=None, accuracy=1e-8):
    builder = DiagramBuilder()
    controller = builder.AddSystem(FlatnessController(num_quads, params, period=period))
    source = builder.AddSystem(FlatTrajectorySource(num_quads, trajectory))
    builder.Connect(source.get_output_port(0), controller.get_flat_reference_input_port())
    if swarm_plant:
        plant = builder.AddSystem(SwarmQuadrotorPlant(num_quads, params, time_step=plant_time_step))
        builder.Connect(controller.get_output_port(0), plant.get_input_port(0))
        builder.Connect(plant.get_output_port(0), controller.get_state_input_port())
        state_port = plant.get_output_port(0)
    else:
        state_port, plants = connect_drake_plants(builder, controller)
    log = LogVectorOutput(state_port, builder, publish_period=1.0 / 64)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    if accuracy is not None:
        simulator.get_mutable_integrator().set_target_accuracy(accuracy)
    context = simulator.get_mutable_context()
    x0, _ = flat_to_state_and_input(trajectory(0.0), params)
    x0[:, :3] += initial_offset
    if swarm_plant:
        plant.set_swarm_state(plant.GetMyMutableContextFromRoot(context), x0)
    else:
        for plant_i, x in zip(plants, x0):
            plant_i.GetMyMutableContextFromRoot(context).SetContinuousState(x)
    simulator.AdvanceTo(duration)
    data = log.FindLog(context)
    times = data.sample_times()
    states = data.data().T.reshape(len(times), num_quads, 12)
    errors = np.array([np.linalg.norm(s[:, :3] - trajectory(t)[:, 0, :3], axis=1)
                       for t, s in zip(times, states)])
    return times, states, errors, controller, controller.GetMyContextFromRoot(context)


@pytest.mark.parametrize("preset", ["drake_default", "crazyflie"])
@pytest.mark.parametrize("period", [None, DEFAULT_PERIOD, 1.0 / 256],
                         ids=["continuous", "discrete_default", "discrete_256"])
def test_figure_eight_from_offset_with_drake_plant(preset, period):
    params = QuadrotorParams.preset(preset)
    trajectory = FigureEight(np.zeros((1, 3)))
    assert trajectory.peak_acceleration(6.0) >= 5.0
    # Default integrator accuracy: the tolerance here is about the controller, not round-off.
    times, _, errors, _, _ = fly(trajectory, params, 1, [0.5, 0.0, 0.0], 6.0, period,
                                 accuracy=None)
    assert errors[0, 0] == pytest.approx(0.5)
    after = times >= 3.0
    rms = np.sqrt(np.mean(errors[after] ** 2))
    assert rms < 0.02, rms
    assert errors[-1, 0] < 0.01


def test_swarm_plant_flies_like_drake_plants():
    params = QuadrotorParams.drake_default()
    offsets = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.5], [-1.0, 1.5, 0.0]])
    trajectory = FigureEight(offsets)
    initial = np.array([[0.3, 0.0, 0.0], [0.0, -0.2, 0.1], [0.1, 0.1, -0.1]])
    _, drake_states, drake_errors, _, _ = fly(trajectory, params, 3, initial, 2.0, DEFAULT_PERIOD)
    _, swarm_states, _, _, _ = fly(trajectory, params, 3, initial, 2.0, DEFAULT_PERIOD,
                                   swarm_plant=True)
    assert drake_errors[0].min() > 0.15           # they did have to move
    assert np.abs(drake_states - swarm_states).max() < 1e-5
    # Fast path: discrete RK4 plant with a feedthrough controller evaluated at every plant
    # step is the same zero-order-hold loop, up to the RK4 step error.
    _, rk4_states, _, _, _ = fly(trajectory, params, 3, initial, 2.0, None,
                                 swarm_plant=True, plant_time_step=DEFAULT_PERIOD)
    assert np.abs(drake_states[:, :, :3] - rk4_states[:, :, :3]).max() < 1e-4


def test_saturation_is_counted():
    params = QuadrotorParams.drake_default()
    gentle = FigureEight(np.zeros((1, 3)), w=1.0, A=0.3, B=0.1, C=0.0, Y=0.0)
    *_, controller, context = fly(gentle, params, 1, [0.0, 0.0, 0.0], 1.0, DEFAULT_PERIOD,
                                  swarm_plant=True)
    assert controller.saturation_count(context) == 0
    # A 3 m step in z: the position loop asks for ~45 m/s^2 > the 2.5 thrust-to-weight limit.
    step = FigureEight(np.array([[0.0, 0.0, 3.0]]), w=1.0, A=0.0, B=0.0, C=0.0, Y=0.0)
    *_, controller, context = fly(step, params, 1, [0.0, 0.0, -3.0], 1.0, DEFAULT_PERIOD,
                                  swarm_plant=True)
    count = controller.saturation_count(context)
    assert 0 < count < 1.0 / DEFAULT_PERIOD  # saturated for a while, not the whole second
    assert controller.clamped_steps(context).tolist() == [count]


def test_continuous_controller_counts_only_when_sampling():
    controller = FlatnessController(2)
    with pytest.raises(RuntimeError, match="saturation_sample_period"):
        controller.saturation_count(controller.CreateDefaultContext())
    sampled = FlatnessController(2, saturation_sample_period=DEFAULT_PERIOD)
    assert sampled.saturation_count(sampled.CreateDefaultContext()) == 0


def test_ports_and_feedthrough():
    continuous, discrete = FlatnessController(3), FlatnessController(3, period=DEFAULT_PERIOD)
    for c in (continuous, discrete):
        assert c.get_input_port(0).get_name() == "flat_reference" and c.get_input_port(0).size() == 60
        assert c.get_input_port(1).get_name() == "state" and c.get_input_port(1).size() == 36
        assert c.get_output_port(0).get_name() == "rotor_thrusts" and c.get_output_port(0).size() == 12
    assert continuous.HasDirectFeedthrough(1, 0)
    assert not discrete.HasAnyDirectFeedthrough()


def test_autodiff_instance_and_reference_derivatives():
    """Derivatives with respect to the reference (AutoDiffXd) against central differences of the
    float controller: step 1e-6 on an O(1) smooth map, so truncation ~1e-12 and round-off
    ~1e-10 relative to the largest entry (~20)."""
    params = QuadrotorParams.drake_default()
    controller = FlatnessController(1, params).ToAutoDiffXd()
    assert isinstance(controller, FlatnessController_[AutoDiffXd])
    context = controller.CreateDefaultContext()
    flat = np.zeros(20)
    flat[2] = 1.0
    controller.get_input_port(0).FixValue(context, flat.astype(object) * AutoDiffXd(1.0))
    state = InitializeAutoDiff(hover_state([[0.0, 0.0, 1.0]])[0]).ravel()
    controller.get_input_port(1).FixValue(context, state)
    out = controller.get_output_port(0).Eval(context)
    assert np.allclose([x.value() for x in out], params.hover_rotor_thrust)
    flat[[4, 8, 12, 7]] = [0.5, 0.3, -0.2, 0.1]  # moving, accelerating, turning
    controller.get_input_port(0).FixValue(context, InitializeAutoDiff(flat).ravel())
    controller.get_input_port(1).FixValue(context, hover_state([[0.0, 0.0, 1.0]])[0].astype(object) * AutoDiffXd(1.0))
    gradient = ExtractGradient(controller.get_output_port(0).Eval(context))
    plain = FlatnessController(1, params)
    plain_context = plain.CreateDefaultContext()
    plain.get_input_port(1).FixValue(plain_context, hover_state([[0.0, 0.0, 1.0]])[0])

    def command(values):
        plain.get_input_port(0).FixValue(plain_context, values)
        return plain.get_output_port(0).Eval(plain_context).copy()

    h = 1e-6
    numeric = np.column_stack([(command(flat + h * e) - command(flat - h * e)) / (2 * h) for e in np.eye(20)])
    assert np.abs(gradient - numeric).max() < 1e-8 * np.abs(numeric).max()


def test_bad_arguments():
    with pytest.raises(ValueError, match="num_quads"):
        FlatnessController(-1)
    with pytest.raises(ValueError, match="period"):
        FlatnessController(1, period=0.0)
    with pytest.raises(TypeError, match="gains"):
        FlatnessController(1, gains={"kp": 1})


def test_fast_path_counts_saturation_with_one_evaluation_per_step():
    params = QuadrotorParams.drake_default()
    h = DEFAULT_PERIOD
    builder = DiagramBuilder()
    controller = builder.AddSystem(FlatnessController(1, params, saturation_sample_period=h))
    plant = builder.AddSystem(SwarmQuadrotorPlant(1, params, time_step=h))
    step = FigureEight(np.array([[0.0, 0.0, 3.0]]), w=1.0, A=0.0, B=0.0, C=0.0, Y=0.0)
    source = builder.AddSystem(FlatTrajectorySource(1, step))
    builder.Connect(source.get_output_port(0), controller.get_flat_reference_input_port())
    builder.Connect(plant.get_output_port(0), controller.get_state_input_port())
    builder.Connect(controller.get_output_port(0), plant.get_input_port(0))
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    plant.set_swarm_state(plant.GetMyMutableContextFromRoot(context), hover_state([[0.0, 0.0, 1.0]]))
    evaluations = []
    original = controller._step
    controller._step = lambda ctx: evaluations.append(ctx.get_time()) or original(ctx)
    simulator.AdvanceTo(1.0)
    steps = round(1.0 / h)  # updates at t = 0, h, ..., 1 - h (t = 1 is the next step)
    assert len(evaluations) == steps
    count = controller.saturation_count(controller.GetMyContextFromRoot(context))
    assert 0 < count < steps
    final = plant.swarm_state(plant.GetMyContextFromRoot(context))
    assert final[0, 2] > 2.0  # it climbed towards z = 4


@pytest.mark.parametrize("preset", ["drake_default", "crazyflie"])
def test_controller_step_equals_the_public_functions(preset):
    # controller_step stays component-major end to end (its own fast path); it must give the
    # rotor commands and clamp flags of flat_to_reference -> se3_control -> allocate_rotors.
    params, gains = QuadrotorParams.preset(preset), ControllerGains(kp=(5.0, 6.0, 14.0))
    rng = np.random.default_rng(9)
    flat = rng.normal(size=(50, 5, 4)) * np.array([1.0, 1.0, 2.0, 3.0, 5.0])[None, :, None]
    state, _ = flat_to_state_and_input(flat, params)
    state = state + 0.1 * rng.normal(size=state.shape)
    ours, clamped, _ = controller_step(flat, state, params, gains)
    theirs, clamped_ref = allocate_rotors(se3_control(state, flat_to_reference(flat, params),
                                                      params, gains), params)
    assert 0 < clamped.sum() < len(flat)  # both branches of the clamp are exercised
    assert np.array_equal(clamped, clamped_ref)
    assert np.allclose(ours, theirs, rtol=1e-12, atol=1e-12 * params.max_rotor_thrust)


def test_flight_core_refuses_free_fall_and_non_finite_commands_and_counts_weak_thrust():
    params = QuadrotorParams.drake_default()
    gains = ControllerGains()
    state = hover_state(np.zeros((3, 3)) + [0.0, 0.0, 1.0])
    flat = np.zeros((3, 5, 4))
    flat[:, 0, 2] = 1.0
    flat[1, 2, 2] = -0.9 * params.gravity  # nearly free fall: a_z + g = 0.1 g
    _, _, weak = controller_step(flat, state, params, gains)
    assert weak.tolist() == [False, True, False]
    flat[2, 2, 2] = -params.gravity  # free fall: no attitude to fly
    with pytest.raises(FlightFault, match=r"free fall\) for quads \[2\]"):
        controller_step(flat, state, params, gains)
    flat[2, 2, 2] = 0.0
    state[0, 4] = np.nan
    with pytest.raises(FlightFault, match=r"non-finite rotor command for quads \[0\]: their state is not finite"):
        controller_step(flat, state, params, gains)


def test_weak_thrust_references_are_counted_in_the_context():
    params = QuadrotorParams.drake_default()
    flat = np.zeros((2, 5, 4))
    flat[:, 0, 2] = 1.0
    flat[0, 2, 2] = -0.85 * params.gravity
    controller = FlatnessController(2, params, period=DEFAULT_PERIOD)
    context = controller.CreateDefaultContext()
    controller.get_flat_reference_input_port().FixValue(context, flat.reshape(-1))
    controller.get_state_input_port().FixValue(context, hover_state([[0, 0, 1.0], [0, 0, 1.0]]).reshape(-1))
    simulator = Simulator(controller, context)
    simulator.AdvanceTo(10 * DEFAULT_PERIOD - 1e-9)  # updates at 0, h, ..., 9 h
    assert controller.weak_thrust_count(simulator.get_context()) == 10
