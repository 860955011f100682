"""The environment's systems around a swarm plant, as the swarm diagram and the simulated
vehicles add them::

    plant.state ──> wind (WindField) ─────────┐
               ├──> downwash (DownwashField) ─┴─> air (Adder) ──> plant.wind_velocity
               │    ^ rotor_thrusts
               └──> sensor (SwarmStateSensor) ──> estimated_state (to the controller)
    motor_noise (GaussianNoise) ──> plant.motor_noise

Only the systems the environment needs are added (none under ``ideal``); each is a named
subsystem that a user can replace or leave out. The noise sources are seeded streams of
``environment.seed`` (``noise``); :func:`initialize_environment` starts the sensor at the
initial state.
"""

from pydrake.systems.primitives import Adder

from drake_vrb.environment.config import seeds, sensor_channels, turbulence_field, wake_model
from drake_vrb.environment.downwash import DownwashField
from drake_vrb.environment.noise import GaussianNoise
from drake_vrb.environment.sensing import SwarmStateSensor
from drake_vrb.environment.wind import WindField
from drake_vrb.math.layouts import ROTOR_COUNT, XYZ

# Indices of the sensing and motor noise's seeds in ``config.seeds`` (also the motor noise's stream).
SENSING_SEED, MOTOR_NOISE_STREAM = 2, 3


def add_environment(builder, env, num_quads, params, control_period, plant, state_port, rotor_thrusts_port):
    """Add the systems of ``env`` (a resolved EnvironmentConfig) around ``plant`` (a
    SwarmQuadrotorPlant or GroundedSwarmPlant built with the environment's plant model) whose
    true state is ``state_port`` and whose rotor command is ``rotor_thrusts_port``. Returns the
    output port of the estimated state (``state_port`` itself when it is exact)."""
    n = num_quads
    air = []
    field = turbulence_field(env)
    if field is not None or any(env.wind.mean):
        wind = builder.AddNamedSystem("wind", WindField(n, env.wind.mean, field, env.wind.period))
        builder.Connect(state_port, wind.get_state_input_port())
        air.append(wind.get_wind_velocity_output_port())
    wake = wake_model(env, params)
    if wake is not None:
        downwash = builder.AddNamedSystem("downwash", DownwashField(n, wake, params.force_constant, env.wind.period))
        builder.Connect(state_port, downwash.get_state_input_port())
        builder.Connect(rotor_thrusts_port, downwash.get_rotor_thrusts_input_port())
        air.append(downwash.get_wind_velocity_output_port())
    if len(air) == 2:
        adder = builder.AddNamedSystem("air", Adder(2, XYZ * n))
        for i, port in enumerate(air):
            builder.Connect(port, adder.get_input_port(i))
        air = [adder.get_output_port()]
    if air:
        builder.Connect(air[0], plant.get_wind_velocity_input_port())
    seed_list = seeds(env)
    if plant.get_motor_noise_input_port() is not None:
        source = builder.AddNamedSystem("motor_noise", GaussianNoise(
            ROTOR_COUNT * n, control_period, seed_list[MOTOR_NOISE_STREAM], MOTOR_NOISE_STREAM))
        builder.Connect(source.get_noise_output_port(), plant.get_motor_noise_input_port())
    channels = sensor_channels(env, control_period)
    if channels is None:
        return state_port
    sensor = builder.AddNamedSystem("sensor", SwarmStateSensor(n, control_period, *channels,
                                                               seed=seed_list[SENSING_SEED]))
    builder.Connect(state_port, sensor.get_state_input_port())
    return sensor.get_estimated_state_output_port()


def initialize_environment(diagram, root_context, initial_state):
    """Start the sensor of ``diagram`` (added by :func:`add_environment`), if any, at
    ``initial_state`` ``(N, 12)``."""
    if diagram.HasSubsystemNamed("sensor"):
        sensor = diagram.GetSubsystemByName("sensor")
        sensor.set_initial_state(sensor.GetMyMutableContextFromRoot(root_context), initial_state)
