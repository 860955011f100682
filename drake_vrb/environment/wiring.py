"""The environment's systems around a swarm plant, as the swarm diagram and the simulated
vehicles add them::

    plant.state ──> wind (WindField) ─────────┐
               ├──> downwash (DownwashField) ─┴─> air (Adder) ──> plant.wind_velocity
               │    ^ rotor_thrusts
               └──> sensor (SwarmStateSensor) ──> estimated_state (to the controller)
                    ^ position_noise, onboard_noise (RandomSource)
    motor_noise (RandomSource) ──> plant.motor_noise

Only the systems the environment needs are added (none under ``ideal``); each is a named
subsystem that a user can replace or leave out. :func:`initialize_environment` seeds the noise
sources from ``environment.seed`` (Drake's ``RandomSource.SetRandomContext`` with a
``RandomGenerator`` per source) and starts the sensor at the initial state.
"""

from pydrake.common import RandomDistribution, RandomGenerator
from pydrake.systems.primitives import Adder, RandomSource

from drake_vrb.environment.config import seeds, sensor_channels, turbulence_field, wake_model
from drake_vrb.environment.downwash import DownwashField
from drake_vrb.environment.sensing import SwarmStateSensor
from drake_vrb.environment.wind import WindField
from drake_vrb.math.layouts import ROTOR_COUNT, XYZ

# Named subsystems of the environment and the seed (``config.seeds``) of each noise source.
NOISE_SOURCES = {"position_noise": 2, "onboard_noise": 3, "motor_noise": 4}


def add_environment(builder, env, num_quads, params, control_period, plant, state_port, rotor_thrusts_port):
    """Add the systems of ``env`` (a resolved EnvironmentConfig) around ``plant`` (a
    SwarmQuadrotorPlant or GroundedSwarmPlant built with the environment's plant model) whose
    true state is ``state_port`` and whose rotor command is ``rotor_thrusts_port``. Returns the
    output port of the estimated state (``state_port`` itself when it is exact)."""
    n = num_quads
    air = []
    field = turbulence_field(env)
    if field is not None or any(env.wind.mean):
        wind = builder.AddNamedSystem("wind", WindField(n, env.wind.mean, field))
        builder.Connect(state_port, wind.get_state_input_port())
        air.append(wind.get_wind_velocity_output_port())
    wake = wake_model(env, params)
    if wake is not None:
        downwash = builder.AddNamedSystem("downwash", DownwashField(n, wake, params.force_constant))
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
    if plant.get_motor_noise_input_port() is not None:
        source = builder.AddNamedSystem("motor_noise", RandomSource(
            RandomDistribution.kGaussian, ROTOR_COUNT * n, control_period))
        builder.Connect(source.get_output_port(), plant.get_motor_noise_input_port())
    channels = sensor_channels(env, control_period)
    if channels is None:
        return state_port
    sensor = builder.AddNamedSystem("sensor", SwarmStateSensor(n, control_period, *channels))
    builder.Connect(state_port, sensor.get_state_input_port())
    for name, channel, port in (("position_noise", channels[0], sensor.get_position_noise_input_port()),
                                ("onboard_noise", channels[1], sensor.get_onboard_noise_input_port())):
        if any(channel.noise) or channel.drifts:
            source = builder.AddNamedSystem(name, RandomSource(
                RandomDistribution.kGaussian, channel.noise_size(n), channel.sample_ticks * control_period))
            builder.Connect(source.get_output_port(), port)
    return sensor.get_estimated_state_output_port()


def initialize_environment(diagram, root_context, env, initial_state):
    """Seed the noise sources of ``diagram`` (added by :func:`add_environment`) from
    ``env.seed`` and start its sensor at ``initial_state`` ``(N, 12)``."""
    seed_list = seeds(env)
    for name, index in NOISE_SOURCES.items():
        if diagram.HasSubsystemNamed(name):
            source = diagram.GetSubsystemByName(name)
            source.SetRandomContext(source.GetMyMutableContextFromRoot(root_context), RandomGenerator(seed_list[index]))
    if diagram.HasSubsystemNamed("sensor"):
        sensor = diagram.GetSubsystemByName("sensor")
        sensor.set_initial_state(sensor.GetMyMutableContextFromRoot(root_context), initial_state)
