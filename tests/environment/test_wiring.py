"""The environment in the swarm diagram: nothing under ideal, the named systems of each preset,
a seed that reproduces a flight, and downwash that pushes the quad below down."""

import dataclasses
import pathlib

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_vrb.diagram import build_swarm_diagram, initialize_context
from drake_vrb.environment.config import (
    EnvironmentConfig,
    ModelErrorConfig,
    OnboardSensingConfig,
    PositionSensingConfig,
    SensingConfig,
    plant_model,
    resolve_environment,
)
from drake_vrb.environment.wiring import add_environment
from drake_vrb.quadrotor.controller import FlatnessController
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.quadrotor.plant import SwarmQuadrotorPlant, hover_state
from drake_vrb.scenario import load_scenario, resolve_scenario

REPO = pathlib.Path(__file__).resolve().parents[2]
EXP2 = REPO / "diagrams" / "paper_exp2_obstacles.yaml"


def with_environment(scenario, **environment):
    """The scenario in an environment, started 3 m up (outdoor_gps's tracking tube keeps the
    references 1.75 m off the ground)."""
    start = dataclasses.replace(scenario.config.initial_vrb, position=[*scenario.config.initial_vrb.position[:2], 3.0])
    config = dataclasses.replace(scenario.config, environment=EnvironmentConfig(**environment), initial_vrb=start)
    return resolve_scenario(config, scenario.source, scenario.base_dir)


def subsystem_names(diagram):
    return sorted(system.get_name() for system in diagram.GetSystems())


def test_ideal_adds_nothing_and_the_estimate_is_the_state():
    base = load_scenario(EXP2)
    plain, ideal = build_swarm_diagram(base), build_swarm_diagram(with_environment(base, preset="ideal", seed=5))
    assert subsystem_names(plain) == subsystem_names(ideal)
    context = ideal.CreateDefaultContext()
    initialize_context(ideal, context, base)
    np.testing.assert_array_equal(ideal.GetOutputPort("estimated_state").Eval(context),
                                  ideal.GetOutputPort("state").Eval(context))


@pytest.mark.parametrize(("preset", "added"), [("indoor_mocap", {"downwash", "sensor"}),
                                               ("outdoor_gps", {"air", "downwash", "sensor", "wind"})])
def test_each_preset_adds_its_systems(preset, added):
    base = load_scenario(EXP2)
    diagram = build_swarm_diagram(with_environment(base, preset=preset))
    assert set(subsystem_names(diagram)) - set(subsystem_names(build_swarm_diagram(base))) == added


def flight(scenario, duration=1.0):
    diagram = build_swarm_diagram(scenario)
    simulator = Simulator(diagram)
    initialize_context(diagram, simulator.get_mutable_context(), scenario)
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    return diagram.GetOutputPort("state").Eval(context), diagram.GetOutputPort("estimated_state").Eval(context)


@pytest.mark.slow
def test_a_seed_reproduces_a_flight_in_wind_and_gnss_noise():
    """outdoor_gps: the same seed flies the same states bit for bit; another seed other gusts,
    errors and noise; the estimate differs from the truth by GNSS-sized errors."""
    base = load_scenario(EXP2)
    a, a_estimate = flight(with_environment(base, preset="outdoor_gps", seed=3))
    b, _ = flight(with_environment(base, preset="outdoor_gps", seed=3))
    c, _ = flight(with_environment(base, preset="outdoor_gps", seed=4))
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c, atol=1e-3)
    error = np.linalg.norm((a_estimate - a).reshape(-1, 12)[:, :3], axis=1)
    assert 0.01 < error.mean() < 0.6  # drifts of 0.1-0.15 m (shared) and 0.03-0.05 m per axis, 0.02 m noise


def test_downwash_pushes_the_quad_below_down():
    """Two of Drake's quadrotors hovering on one vertical line 1 m apart, with indoor_mocap's
    aerodynamics and downwash but exact sensing: the lower one settles below its reference by
    about the wake's force over m kp (its inflow drag 4 k_z W u at the hover speed W; checked
    within a factor 2, the thrust and the wake shift as it sinks), the upper one stays."""
    params = QuadrotorParams.drake_default()
    zero = [0.0, 0.0, 0.0]
    config = EnvironmentConfig(
        preset="indoor_mocap", model_error=ModelErrorConfig(mass_spread=0, inertia_spread=0, thrust_spread=0,
                                                            torque_spread=0),
        sensing=SensingConfig(PositionSensingConfig(period=0, latency=0, noise=zero),
                              OnboardSensingConfig(velocity_noise=zero, attitude_noise=zero, rate_noise=zero)))
    env, _ = resolve_environment(config, "drake_default", params, 2.0, 1 / 128, 2)
    positions = np.array([[0.0, 0.0, 3.0], [0.0, 0.0, 2.0]])
    builder = DiagramBuilder()
    model = plant_model(env, params, 2)
    plant = builder.AddSystem(SwarmQuadrotorPlant(2, params, time_step=1 / 128, model=model))
    controller = builder.AddSystem(FlatnessController(2, params, saturation_sample_period=1 / 128))
    flat = np.zeros((2, 5, 4))
    flat[:, 0, :3] = positions
    reference = builder.AddSystem(ConstantVectorSource(flat.reshape(-1)))
    builder.Connect(reference.get_output_port(), controller.get_flat_reference_input_port())
    builder.Connect(controller.get_rotor_thrusts_output_port(), plant.get_rotor_thrusts_input_port())
    estimate = add_environment(builder, env, 2, params, 1 / 128, plant, plant.get_state_output_port(),
                               controller.get_rotor_thrusts_output_port())
    builder.Connect(estimate, controller.get_state_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    plant.set_swarm_state(context, hover_state(positions))
    simulator.AdvanceTo(4.0)
    z = plant.swarm_state(context)[:, 2]
    downwash = diagram.GetSubsystemByName("downwash").get_wind_velocity_output_port().Eval(
        diagram.GetSubsystemByName("downwash").GetMyContextFromRoot(simulator.get_context()))
    speed = -downwash[5]
    W = model.hover_speeds()[1, 0]
    expected = 4 * env.aerodynamics.inflow * W * speed / (params.mass * 15.0)
    assert abs(z[0] - 3.0) < 1e-3
    assert 0.5 * expected < 2.0 - z[1] < 2.0 * expected and 2.0 - z[1] > 0.05
