"""Scenario files: the shipped ones load; each kind of mistake gives an error naming the key."""

import pathlib

import pytest

from drake_vrb.scenario import ScenarioError, load_scenario

REPO = pathlib.Path(__file__).resolve().parent.parent
SCENARIOS = sorted((REPO / "diagrams").glob("*.yaml"))

BASE = """
num_quads: 5
formations: {formations}
initial_formation: Trapezoid
initial_vrb: {{position: [0.0, 0.0, 1.5], yaw: 0.0}}
duration: 2.0
"""


def write(tmp_path, text, name="scenario.yaml"):
    path = tmp_path / name
    path.write_text(BASE.format(formations=REPO / "formations" / "five_quads.yaml") + text)
    return path


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_shipped_scenarios_load(path):
    scenario = load_scenario(path)
    assert scenario.num_quads == scenario.library.num_quads
    assert scenario.initial_formation in scenario.library.names


def test_paper_scenarios_are_shipped():
    names = {p.name for p in SCENARIOS}
    assert {"paper_exp1_five_quads.yaml", "paper_exp2_obstacles.yaml", "paper_200_msl.yaml"} <= names


def test_unknown_key_is_named_with_its_path(tmp_path):
    path = write(tmp_path, "controller: {kpp: [1, 2, 3]}\n")
    with pytest.raises(ScenarioError, match=r"scenario\.yaml.*unknown key 'controller\.kpp'"):
        load_scenario(path)


def test_unknown_top_level_key(tmp_path):
    path = write(tmp_path, "obstacle: []\n")
    with pytest.raises(ScenarioError, match=r"unknown key 'obstacle'.*obstacles"):
        load_scenario(path)


def test_num_quads_must_match_the_formation_file(tmp_path):
    path = write(tmp_path, "").read_text().replace("num_quads: 5", "num_quads: 7")
    (tmp_path / "bad.yaml").write_text(path)
    with pytest.raises(ScenarioError, match=r"bad\.yaml: num_quads: 7 does not match the formation file"):
        load_scenario(tmp_path / "bad.yaml")


def test_initial_formation_inside_an_obstacle(tmp_path):
    path = write(tmp_path, "obstacles:\n  - {center: [0.3, 0.0], radius: 0.5}\n")
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]: the initial formation 'Trapezoid'.*intersects"):
        load_scenario(path)


def test_non_finite_number_is_named(tmp_path):
    path = write(tmp_path, "obstacles:\n  - {center: [5.0, .nan], radius: 0.5}\n")
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.center\[1\]: expected a finite number"):
        load_scenario(path)


def test_unknown_formation_name(tmp_path):
    path = write(tmp_path, "").read_text().replace("initial_formation: Trapezoid", "initial_formation: Star")
    (tmp_path / "bad.yaml").write_text(path)
    with pytest.raises(ScenarioError, match=r"initial_formation: 'Star' is not in"):
        load_scenario(tmp_path / "bad.yaml")


def test_unknown_formation_in_a_request(tmp_path):
    path = write(tmp_path, "operator:\n  formation_requests: [{time: 1.0, formation: Star}]\n")
    with pytest.raises(ScenarioError, match=r"operator.*Star"):
        load_scenario(path)


def test_wrong_type_names_the_key(tmp_path):
    path = write(tmp_path, "obstacles:\n  - {center: [5.0, 1.0], radius: big}\n")
    with pytest.raises(ScenarioError, match=r"scenario\.yaml: 'obstacles\[0\]\.radius': expected a number, got 'big'"):
        load_scenario(path)


def test_gains_load_and_are_validated(tmp_path):
    scenario = load_scenario(write(tmp_path, "controller: {kp: [6.0, 6.0, 14.0]}\nfields: {obstacle_gain: 2.0}\n"))
    assert scenario.controller.kp == [6.0, 6.0, 14.0] and scenario.fields.obstacle_gain == 2.0
    with pytest.raises(ScenarioError, match=r"controller: ControllerGains\.kv: expected positive"):
        load_scenario(write(tmp_path, "controller: {kv: [4.0, -4.0, 9.0]}\n", "bad.yaml"))
    with pytest.raises(ScenarioError, match=r"fields: VectorFieldParams\.swarm_cutoff"):
        load_scenario(write(tmp_path, "fields: {swarm_cutoff: 0.1}\n", "bad2.yaml"))


def scenario_keys(cls, prefix=""):
    import dataclasses
    import typing

    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from scenario_keys(hints[f.name], f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}"


def test_reference_page_documents_every_key():
    from drake_vrb.scenario import Scenario

    page = (REPO / "docs" / "scenarios.md").read_text()
    missing = [key for key in scenario_keys(Scenario) if f"`{key}`" not in page]
    assert not missing


@pytest.mark.parametrize("text, message", [
    ("quadrotor: {overrides: 5}\n", r"'quadrotor\.overrides': expected a mapping"),
    ("transformation_duration: -2.0\n", r"transformation_duration: expected seconds > 0"),
    ("rates: {controller: 0.01}\n", r"rates\.planning .* must be a whole multiple of rates\.controller"),
    ("operator:\n  keyframes: [{time: 0.0, position: [0, 0, 1]}]\n", r"operator\.keyframes: .* at least 2"),
    ("plant: drake\nquadrotor: {overrides: {gravity: 9.0}}\n", r"quadrotor\.overrides\.gravity"),
    ("obstacles: [{center: [0, 0], radius: 1.0]\n", r"cannot read YAML"),
])
def test_more_mistakes_are_named(tmp_path, text, message):
    with pytest.raises(ScenarioError, match=message):
        load_scenario(write(tmp_path, text))


def test_keyframed_start_is_checked_against_obstacles(tmp_path):
    text = ("obstacles: [{center: [10.0, 0.0], radius: 0.5}]\noperator:\n  keyframes:\n"
            "    - {time: 0.0, position: [10.0, 0.0, 1.0]}\n    - {time: 2.0, position: [12.0, 0.0, 1.0]}\n")
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]: the initial formation"):
        load_scenario(write(tmp_path, text))
