"""A sweep's runs: the grid's values land in each run's resolved scenario, sessions are the
seeded sessions of that grid point, keys follow the resolved scenario and nothing else, and
values the scenario or its systems reject are errors naming the sweep file and the grid point."""

import dataclasses
import shutil

import pytest

from drake_vrb.scenario import load_scenario
from drake_vrb.studies.plan import expand, scenario_key
from drake_vrb.studies.sessions import SessionParams, random_session
from drake_vrb.studies.sweep_file import SweepError, load_sweep

BASE = """
num_quads: 5
formations: {formations}
obstacles: [{{center: [6.0, 0.0], radius: 0.5}}]
operator: {{joystick: [[0.0, 0.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.8, 0.0, 0.0]]}}
duration: 3.0
"""


@pytest.fixture
def folder(tmp_path, repo):
    (tmp_path / "base.yaml").write_text(BASE.format(formations=repo / "formations" / "five_quads.yaml"))
    return tmp_path


def sweep_of(folder, text):
    (folder / "sweep.yaml").write_text(text)
    return load_sweep(folder / "sweep.yaml")


def test_grid_values_land_in_each_runs_scenario(folder):
    runs = expand(sweep_of(folder, """
scenario: base.yaml
grid:
  vrb_dynamics.e1: [3, 6.0]
  "obstacles[0].radius": [0.4, 0.6, 0.8]
  quadrotor.preset: [drake_default, crazyflie]
"""))
    assert len(runs) == 12 and len({run.key for run in runs}) == 12
    assert [run.params["obstacles[0].radius"] for run in runs[:6]] == [0.4, 0.4, 0.6, 0.6, 0.8, 0.8]
    for run in runs:
        config = run.scenario.config
        assert config.vrb_dynamics.e1 == run.params["vrb_dynamics.e1"]
        assert run.scenario.obstacles[0, 2] == run.params["obstacles[0].radius"]
        assert config.quadrotor.preset == run.params["quadrotor.preset"]
        assert run.scenario.params.mass == (0.034 if run.params["quadrotor.preset"] == "crazyflie" else 0.775)
        assert config.duration == 3.0 and run.seed is None and run.session == {}


def test_sessions_are_the_seeded_sessions_of_their_grid_point(folder):
    runs = expand(sweep_of(folder, """
scenario: base.yaml
grid: {vrb_dynamics.e1: [3.0, 6.0]}
sessions: {count: 2, first_seed: 5, duration: 6.0, num_cylinders: [1, 2]}
repetitions: 2
"""))
    assert [(run.params["vrb_dynamics.e1"], run.seed, run.repetition) for run in runs] == [
        (e1, seed, r) for e1 in (3.0, 6.0) for seed in (5, 6) for r in (0, 1)]
    assert len({run.key for run in runs}) == 8
    params = SessionParams(duration=6.0, num_cylinders=(1, 2))
    for run in runs[::2]:
        point = load_scenario(folder / "base.yaml")
        vrb = dataclasses.replace(point.config.vrb_dynamics, e1=run.params["vrb_dynamics.e1"])
        point = dataclasses.replace(point, config=dataclasses.replace(point.config, vrb_dynamics=vrb))
        expected = random_session(point, run.seed, params)
        assert run.scenario.config.operator == expected.operator
        assert run.scenario.config.obstacles == expected.obstacles
        assert run.session == {"cylinders": len(expected.obstacles),
                               "formation_requests": len(expected.operator.formation_requests)}
    # The same seed at a faster top speed flies farther: its cylinders are placed elsewhere.
    assert runs[0].scenario.config.obstacles != runs[4].scenario.config.obstacles


def test_keys_follow_the_resolved_scenario_not_the_files(folder, tmp_path_factory, repo):
    text = "scenario: base.yaml\ngrid: {vrb_dynamics.e1: [3.0, 4.0]}\n"
    keys = [run.key for run in expand(sweep_of(folder, text))]
    assert keys == [run.key for run in expand(sweep_of(folder, text))]  # deterministic
    # The same sweep elsewhere, with a copy of the formation library under another name.
    other = tmp_path_factory.mktemp("elsewhere")
    shutil.copy(repo / "formations" / "five_quads.yaml", other / "copy.yaml")
    (other / "base.yaml").write_text(BASE.format(formations="copy.yaml"))
    assert keys == [run.key for run in expand(sweep_of(other, text))]
    # A changed formation changes every key; so does any scenario value.
    library = (other / "copy.yaml").read_text()
    (other / "copy.yaml").write_text(library.replace("safety_diameter: 0.6", "safety_diameter: 0.5"))
    assert not set(keys) & {run.key for run in expand(sweep_of(other, text))}
    run = expand(sweep_of(folder, text))[0]
    changed = dataclasses.replace(run.scenario, config=dataclasses.replace(run.scenario.config, duration=3.0 + 1e-9))
    assert scenario_key(changed) != run.key and scenario_key(run.scenario, 1) != run.key


@pytest.mark.parametrize("grid, message", [
    ("{vrb_dynamics.e1: [3.0, -1.0]}",
     "grid point vrb_dynamics.e1 = -1.0: vrb_dynamics.e1: expected a value in [0, 1000]"),
    ("{plant: [swarm, jet]}", "grid point plant = 'jet': plant: expected one of"),
    ('{"obstacles[0].center[0]": [0.0]}', "obstacles[0]: the initial formation"),
    ("{vrb_dynamics.e1: [1.5]}",
     "grid point vrb_dynamics.e1 = 1.5: vrb_dynamics.obstacle_field.gain: 0.6 m/s must be below"),
    ("{initial_formation: [Pyramid, Circle]}", "initial_formation: 'Circle' is not in"),
])
def test_values_the_scenario_rejects_name_the_sweep_and_the_grid_point(folder, grid, message):
    sweep = sweep_of(folder, f"scenario: base.yaml\ngrid: {grid}\n")
    with pytest.raises(SweepError) as error:
        expand(sweep)
    assert str(error.value).startswith(f"{folder / 'sweep.yaml'}: family 'base', grid point"), error.value
    assert message in str(error.value), error.value


def test_automatic_settings_are_resolved_for_each_runs_environment(folder):
    """fault_detection.error 0 (automatic) is resolved per run: the ideal world's 0.5 m, the
    outdoor one's tracking tube (what a healthy estimate may trail its reference by) -- not the
    base scenario's ideal value carried into the outdoor runs."""
    runs = expand(sweep_of(folder, """
scenario: base.yaml
grid:
  environment.preset: [ideal, outdoor_gps]
  "initial_vrb.position[2]": [4.0]
  "obstacles[0].center[0]": [40.0]
"""))
    detection = {run.params["environment.preset"]: run.scenario.fault_detection for run in runs}
    tube = next(run.scenario.tube for run in runs if run.params["environment.preset"] == "outdoor_gps")
    assert detection["ideal"].error == 0.5
    assert detection["outdoor_gps"].error == pytest.approx(tube.terms["disturbance"] + tube.terms["noise"], rel=1e-12)
    assert detection["outdoor_gps"].error > 0.8 and all(run.scenario.config.fault_detection.error == 0 for run in runs)
