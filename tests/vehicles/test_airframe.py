"""The vehicles' airframes: SwarmQuadrotorPlant's dynamics in the air (with or without an
environment's plant model), bit for bit, and a ground that stops a touchdown and holds a vehicle
whose rotors lift less than its weight."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_vrb.quadrotor.aerodynamics import Aerodynamics, Motors
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant
from drake_vrb.quadrotor.plant_model import PlantModel
from drake_vrb.vehicles.airframe import GroundedSwarmPlant, ground_contact

H = 1.0 / 128.0
PARAMS = QuadrotorParams()


def simulate(plant, rotors, initial, duration):
    builder = DiagramBuilder()
    builder.AddSystem(plant)
    source = builder.AddSystem(ConstantVectorSource(np.asarray(rotors, dtype=float).reshape(-1)))
    builder.Connect(source.get_output_port(), plant.get_rotor_thrusts_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    context.SetDiscreteState(np.asarray(initial, dtype=float).reshape(-1))
    simulator.AdvanceTo(duration)
    return context.get_discrete_state_vector().CopyToVector().reshape(-1, 12)


def test_in_the_air_it_is_swarm_quadrotor_plant():
    rng = np.random.default_rng(3)
    initial = np.zeros((3, 12))
    initial[:, :3] = rng.uniform([-2, -2, 5], [2, 2, 8], (3, 3))
    initial[:, 3:6] = rng.uniform(-0.3, 0.3, (3, 3))
    initial[:, 6:] = rng.uniform(-0.5, 0.5, (3, 6))
    rotors = PARAMS.hover_rotor_thrust * rng.uniform(0.95, 1.05, (3, 4))
    grounded = simulate(GroundedSwarmPlant(3, PARAMS, H, np.zeros((3, 3))), rotors, initial, 0.5)
    free = simulate(SwarmQuadrotorPlant(3, PARAMS, time_step=H), rotors, initial, 0.5)
    assert np.all(grounded[:, 2] > 1.0)
    np.testing.assert_array_equal(grounded, free)


def test_touchdown_stops_and_the_ground_holds_a_vehicle_with_too_little_thrust():
    initial = np.zeros((2, 12))
    initial[:, :3] = [[1.0, 2.0, 0.3], [3.0, 4.0, 0.0]]
    initial[0, 5], initial[0, 3], initial[0, 8] = 0.7, 0.05, -1.0  # falling, tilted a little
    rotors = np.full((2, 4), 0.5 * PARAMS.hover_rotor_thrust)  # half the weight
    state = simulate(GroundedSwarmPlant(2, PARAMS, H, [[1.0, 2.0, 0.0], [3.0, 4.0, 0.0]]), rotors, initial, 1.0)
    expected = np.zeros((2, 12))
    expected[:, :2] = state[:, :2]  # the tilted one drifted while it fell
    expected[0, 5] = 0.7  # heading kept, level on the ground, at rest
    np.testing.assert_array_equal(state, expected)
    np.testing.assert_allclose(state[:, :2], [[1.0, 2.0], [3.0, 4.0]], atol=0.01)


def test_more_thrust_than_weight_lifts_off():
    rotors = np.full((1, 4), 1.2 * PARAMS.hover_rotor_thrust)
    state = simulate(GroundedSwarmPlant(1, PARAMS, H, np.zeros((1, 3))), rotors, np.zeros((1, 12)), 1.0)
    # 0.2 g of net upward acceleration for 1 s, from rest on the ground.
    np.testing.assert_allclose(state[0, 2], 0.5 * 0.2 * PARAMS.gravity, rtol=2e-2)


def test_ground_contact_function():
    state = np.zeros((3, 12))
    state[:, 2] = [-0.01, 0.0, 0.01]
    state[:, 6:] = 1.0
    out, touching = ground_contact(state, 0.0)
    np.testing.assert_array_equal(touching, [True, True, False])
    assert np.all(out[:2, 6:] == 0) and np.all(out[:2, 2] == 0) and np.all(out[2] == state[2])


def test_in_the_air_with_a_plant_model_it_is_the_swarm_plants_model():
    """An environment's model (aerodynamics, motor lag, model error) and wind: the airframes
    step exactly as SwarmQuadrotorPlant(model=...) does (the same compiled step), speeds too."""
    rng = np.random.default_rng(4)
    aerodynamics = Aerodynamics((0.005, 0.005, 0.01), 1.19e-4, 2.32e-4)
    model = PlantModel(PARAMS, PARAMS.mass * rng.uniform(0.95, 1.05, 2),
                       np.tile(np.diag(PARAMS.inertia_matrix), (2, 1)), rng.uniform(0.95, 1.05, (2, 4)),
                       np.ones((2, 4)), aerodynamics, Motors(5.57e-6, 0.005, 0.0, 1500.0))
    initial = np.zeros((2, 12))
    initial[:, :3] = [[0.0, 0.0, 5.0], [3.0, 0.0, 6.0]]
    rotors = np.full(8, PARAMS.hover_rotor_thrust)
    results = []
    for plant in (GroundedSwarmPlant(2, PARAMS, H, np.zeros((2, 3)), model=model),
                  SwarmQuadrotorPlant(2, PARAMS, time_step=H, model=model)):
        builder = DiagramBuilder()
        builder.AddSystem(plant)
        for port, value in ((plant.get_rotor_thrusts_input_port(), rotors),
                            (plant.get_wind_velocity_input_port(), np.tile([3.0, -1.0, 0.2], 2))):
            builder.Connect(builder.AddSystem(ConstantVectorSource(value)).get_output_port(), port)
        simulator = Simulator(builder.Build())
        context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
        context.SetDiscreteState(0, initial.reshape(-1))
        context.SetDiscreteState(1, model.hover_speeds().reshape(-1))
        simulator.AdvanceTo(0.5)
        results.append([context.get_discrete_state(i).CopyToVector() for i in (0, 1)])
    (grounded, grounded_speeds), (free, free_speeds) = results
    assert np.all(grounded.reshape(2, 12)[:, 2] > 3.0) and abs(grounded.reshape(2, 12)[0, 6]) > 0.01  # blown
    np.testing.assert_array_equal(grounded, free)
    np.testing.assert_array_equal(grounded_speeds, free_speeds)
