"""The environment key: presets, figures over them, the checks, the seeded model errors."""

import math
import pathlib

import numpy as np
import pytest

from drake_vrb.environment.config import (
    EnvironmentConfig,
    ModelErrorConfig,
    MotorsConfig,
    PositionSensingConfig,
    SensingConfig,
    WindConfig,
    plant_model,
    resolve_environment,
    sensor_channels,
    turbulence_field,
    wake_model,
)
from drake_vrb.environment.presets import PRESETS, VEHICLES
from drake_vrb.environment.wind import mil_length_scales
from drake_vrb.quadrotor.params import QuadrotorParams

PARAMS = QuadrotorParams.drake_default()


def resolve(config, vehicle="drake_default", params=PARAMS, period=1 / 128, n=5):
    return resolve_environment(config, vehicle, params, 1.5, period, n)


@pytest.mark.parametrize("vehicle", sorted(VEHICLES))
@pytest.mark.parametrize("preset", PRESETS)
def test_presets_resolve(preset, vehicle):
    params = QuadrotorParams.preset(vehicle)
    env, ideal = resolve(EnvironmentConfig(preset=preset), vehicle, params)
    assert ideal == (preset == "ideal")
    if not ideal:
        model = plant_model(env, params, 5)
        assert model.aerodynamics.enabled and model.motors.time_constant == VEHICLES[vehicle]["motors"]["time_constant"]
        assert sensor_channels(env, 1 / 128) is not None and wake_model(env, params) is not None
    assert (turbulence_field(env) is not None) == (preset == "outdoor_gps")


def test_a_figure_over_a_preset_replaces_only_itself():
    env, _ = resolve(EnvironmentConfig(preset="outdoor_gps", wind=WindConfig(mean=[6.0, 0.0, 0.0]),
                                       sensing=SensingConfig(position=PositionSensingConfig(noise=[0.1, 0.1, 0.1]))))
    assert env.wind.mean == [6.0, 0.0, 0.0] and env.wind.turbulence == [0.59, 0.59, 0.3]
    assert env.sensing.position.noise == [0.1, 0.1, 0.1] and env.sensing.position.drift == [0.03, 0.03, 0.05]
    assert env.sensing.position.common_drift == [0.1, 0.1, 0.15]
    np.testing.assert_allclose(env.wind.length_scales, mil_length_scales(1.5))


def test_ideal_with_zero_figures_stays_ideal_and_a_figure_makes_it_not():
    _, ideal = resolve(EnvironmentConfig(wind=WindConfig(mean=[0.0, 0.0, 0.0]), motors=MotorsConfig(time_constant=0.0)))
    assert ideal
    env, ideal = resolve(EnvironmentConfig(model_error=ModelErrorConfig(mass_bias=0.1)))
    assert not ideal and sensor_channels(env, 1 / 128) is None
    model = plant_model(env, PARAMS, 4)
    np.testing.assert_allclose(model.mass, 1.1 * PARAMS.mass)  # a heavier battery on every quad


def test_model_errors_are_seeded_and_within_their_spread():
    config = EnvironmentConfig(preset="indoor_mocap", seed=11)
    a, b = (plant_model(resolve(config)[0], PARAMS, 200) for _ in range(2))
    np.testing.assert_array_equal(a.mass, b.mass)
    c = plant_model(resolve(EnvironmentConfig(preset="indoor_mocap", seed=12))[0], PARAMS, 200)
    assert not np.allclose(a.thrust_gain, c.thrust_gain)
    assert np.all(np.abs(a.mass / PARAMS.mass - 1) <= 0.03) and np.all(np.abs(a.thrust_gain - 1) <= 0.05)
    # Uniform errors over +-spread: the extremes are reached (200 draws: within 2 % of the ends).
    assert np.abs(a.thrust_gain - 1).max() > 0.049 and np.std(a.mass / PARAMS.mass) == pytest.approx(
        0.03 / math.sqrt(3), rel=0.15)


@pytest.mark.parametrize(("config", "message"), [
    (EnvironmentConfig(preset="windy"), "environment.preset"),
    (EnvironmentConfig(wind=WindConfig(turbulence=[1.0, 1.0, 1.0])), "carried by the mean wind"),
    (EnvironmentConfig(wind=WindConfig(mean=[3.0, 0.0, 0.0])), "through its aerodynamics"),
    (EnvironmentConfig(preset="outdoor_gps", wind=WindConfig(length_scales=[1.0, 2.0])), "length_scales"),
    (EnvironmentConfig(preset="outdoor_gps", wind=WindConfig(period=0.01)), "wind.period"),
    (EnvironmentConfig(preset="indoor_mocap", sensing=SensingConfig(position=PositionSensingConfig(latency=0.01))),
     "sensing.position.latency"),
    (EnvironmentConfig(preset="indoor_mocap", motors=MotorsConfig(max_speed=500.0)), "too little to hover"),
    (EnvironmentConfig(preset="indoor_mocap", motors=MotorsConfig(time_constant=0.0, noise=1.0)), "time_constant"),
    (EnvironmentConfig(model_error=ModelErrorConfig(mass_bias=-0.4, mass_spread=0.2)), "model_error.mass"),
])
def test_bad_figures_are_named(config, message):
    with pytest.raises(ValueError, match=message):
        resolve(config)


def test_the_scenario_names_the_file_and_refuses_other_plants(tmp_path):
    from drake_vrb.scenario import ScenarioError, load_scenario

    five = pathlib.Path(__file__).resolve().parents[2] / "formations" / "five_quads.yaml"
    path = tmp_path / "s.yaml"
    path.write_text(f"num_quads: 5\nformations: {five}\nplant: drake\nenvironment: {{preset: indoor_mocap}}\n")
    with pytest.raises(ScenarioError, match=r"s\.yaml: plant: .*swarm_rk4"):
        load_scenario(path)
    path.write_text(f"num_quads: 5\nformations: {five}\nenvironment: {{wind: {{modes: 2.5}}}}\n")
    with pytest.raises(ScenarioError, match=r"s\.yaml: 'environment\.wind\.modes': expected an integer"):
        load_scenario(path)
    path.write_text(f"num_quads: 5\nformations: {five}\nenvironment: {{downwash: {{enabled: 1}}}}\n")
    with pytest.raises(ScenarioError, match="expected true or false"):
        load_scenario(path)
